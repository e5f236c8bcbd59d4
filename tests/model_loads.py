"""Model loads for the model server's test, in a module the server imports by its name (pytest
imports test modules under other names)."""

import os

LOADS_ENV = "PREFSTUDY_TEST_LOADS"


def counted_adder(offset: float):
    """A load that notes itself in $PREFSTUDY_TEST_LOADS; predict(q, c) = q + c + offset."""
    with open(os.environ[LOADS_ENV], "a") as loads:
        loads.write(f"{offset}\n")
    return lambda queries, choices: queries + choices + offset


def failing_load():
    raise ValueError("no model here")
