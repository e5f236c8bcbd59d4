"""Print uv's flags for the package sources pip is configured with (``pip config list``:
find-links, index-url, extra-index-url, constraint), so that ``make env`` installs with uv from
exactly the sources pip would use. pip weighs every source alike; uv then must too
(``--index-strategy unsafe-best-match``).

    python tools/uv_sources.py
"""

from __future__ import annotations

import shlex
import subprocess
import sys

FLAGS = {"find-links": "--find-links", "index-url": "--index-url", "extra-index-url": "--extra-index-url",
         "constraint": "--constraint"}


def main() -> None:
    listed = subprocess.run([sys.executable, "-m", "pip", "config", "list"], capture_output=True, text=True, check=True).stdout
    values: dict[str, list[str]] = {}
    for line in listed.splitlines():
        key, _, value = line.partition("=")
        name = key.rpartition(".")[2]
        if name in FLAGS:
            for item in shlex.split(value.strip())[0].split() if value.strip() else []:
                if item not in values.setdefault(name, []):
                    values[name].append(item)
    flags = ["--index-strategy", "unsafe-best-match"]
    for name, items in values.items():
        flags += [part for item in items for part in (FLAGS[name], item)]
    print(" ".join(shlex.quote(f) for f in flags))


if __name__ == "__main__":
    main()
