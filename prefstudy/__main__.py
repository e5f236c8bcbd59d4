import sys

from .chain.runner import main

sys.exit(main())
