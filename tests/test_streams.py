"""The named random streams (prefstudy.core.streams): one key per name unless SHARED says why,
and every draw of the package goes through them."""

from pathlib import Path

import numpy as np

from prefstudy.core.streams import SHARED, STREAMS, name_keys, rng

PACKAGE = Path(__file__).resolve().parent.parent / "prefstudy"


def overlap(a: tuple[int, ...], b: tuple[int, ...]) -> bool:
    """Two keys can give the same seed: equal, or one the start of the other."""
    return a[: len(b)] == b[: len(a)]


def test_every_stream_has_a_key_of_its_own_unless_shared_says_why():
    names = list(STREAMS)
    overlapping = {frozenset({a, b}) for i, a in enumerate(names) for b in names[i + 1:] if overlap(STREAMS[a], STREAMS[b])}
    assert overlapping == set(SHARED)  # and no declaration is stale


def test_every_draw_of_the_package_goes_through_a_named_stream():
    assert [p.name for p in PACKAGE.rglob("*.py") if "SeedSequence" in p.read_text() and p.name != "streams.py"] == []


def test_a_stream_is_the_seed_its_key_and_the_callers_keys():
    assert np.array_equal(rng(3, "answers", 1, 2).random(4), np.random.default_rng(np.random.SeedSequence([3, 3, 4, 1, 2])).random(4))
    assert not np.array_equal(rng(3, "answers", 1, 2).random(4), rng(3, "answers", 2, 1).random(4))
    assert name_keys("single_10") == (9, sum(map(ord, "single_10")))
