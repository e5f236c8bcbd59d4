"""The named random streams (prefstudy.core.streams): one key per name unless SHARED says why,
and every generator of the package is one of them, or declared with its seed and why (OUTSIDE_STREAMS)."""

import ast
from pathlib import Path

import pytest

from prefstudy.core.streams import SHARED, STREAMS

PACKAGE = Path(__file__).resolve().parent.parent / "prefstudy"


def overlap(a: tuple[int, ...], b: tuple[int, ...]) -> bool:
    """Two keys can give the same seed: equal, or one the start of the other."""
    return a[: len(b)] == b[: len(a)]


def test_every_stream_has_a_key_of_its_own_unless_shared_says_why():
    names = list(STREAMS)
    overlapping = {frozenset({a, b}) for i, a in enumerate(names) for b in names[i + 1:] if overlap(STREAMS[a], STREAMS[b])}
    assert overlapping == set(SHARED)  # and no declaration is stale


# The package's generators made outside core/streams.py, each seeded from its caller's explicit
# seed or key, and why it is not a named stream. Moving one onto a stream would change the bytes
# of every result downstream of it (the episodes: the whole chain), so each stays, declared here.
OUTSIDE_STREAMS = {
    ("planning/kitchen.py", "default_rng"): "the episodes' generator, from episodes.seed: its draws define every committed episode",
    ("evaluation/scaling.py", "default_rng"): "the training sample scored per scale, from the caller's seed",
    ("session/chooser.py", "default_rng"): "the sides' order, from the SHA-256 of the session id: the same when a session resumes",
    ("session/page.py", "default_rng"): "a new session's id: from the OS's entropy for a participant (seed -1), from the notebook's seed in tests",
    ("data/posterior.py", "default_rng"): "a tied MAP's pick, from the SHA-256 of the sequence's key: the page and stage 06 agree",
    ("session/assumed_beta.py", "default_rng"): "the simulated participants of the assumed-beta table, from the caller's seed",
    ("learning/train.py", "manual_seed"): "torch's initialisation and batch order have no generator argument; seeded from training.seed",
}
SEEDERS = {"default_rng", "SeedSequence", "manual_seed", "seed", "RandomState"}


def random_calls(source: str) -> list[tuple[str, int, bool]]:
    """Every call in ``source`` that makes or seeds a generator, or draws from a global one:
    (the call's last name, its line, whether it is given a seed). ``np.random.<draw>(...)`` and the
    ``random`` module's functions draw from global state, so they count as unseeded."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import) and any(a.name == "random" for a in node.names):
            found.append(("import random", node.lineno, False))
        if not isinstance(node, ast.Call) or not isinstance(node.func, (ast.Attribute, ast.Name)):
            continue
        name = node.func.attr if isinstance(node.func, ast.Attribute) else node.func.id
        owner = ast.unparse(node.func.value) if isinstance(node.func, ast.Attribute) else ""
        seeded = bool(node.args or node.keywords)
        if name in SEEDERS and (owner.endswith("random") or owner in ("torch", "") and name in ("default_rng", "manual_seed")):
            found.append((name, node.lineno, seeded))
        elif owner in ("np.random", "numpy.random", "random") and name not in ("Generator",):
            found.append((f"{owner}.{name}", node.lineno, False))
    return found


def undeclared(where: str, source: str) -> list[str]:
    """The generator calls of module ``where`` (its path in the package) that are neither declared
    in OUTSIDE_STREAMS nor given a seed."""
    return [f"{where}:{line} {name}({'seed' if seeded else ''})" for name, line, seeded in random_calls(source)
            if (where, name) not in OUTSIDE_STREAMS or not seeded]


def test_every_generator_of_the_package_is_a_named_stream_or_declared_with_its_seed():
    modules = {p.relative_to(PACKAGE).as_posix(): p.read_text() for p in sorted(PACKAGE.rglob("*.py"))}
    assert [line for where, source in modules.items() if where != "core/streams.py" for line in undeclared(where, source)] == []
    used = {(where, name) for where, source in modules.items() for name, _, _ in random_calls(source)}
    assert set(OUTSIDE_STREAMS) <= used  # no stale declaration


@pytest.mark.parametrize("source", [
    "rng = np.random.default_rng()\n",  # unseeded, where a seeded one is declared
    "x = np.random.rand(3)\n",  # numpy's global state
    "np.random.seed(0)\n",
    "import random\n",
    "g = np.random.default_rng(np.random.SeedSequence([1, 2]))\n",  # a stream made outside streams.py
    "torch.manual_seed(0)\n",  # declared for the training code only
])
def test_each_way_round_the_streams_is_seen(source):
    assert undeclared("planning/kitchen.py", source) != []


def test_a_declared_generator_with_its_seed_is_allowed():
    assert undeclared("planning/kitchen.py", "rng = np.random.default_rng(seed)\n") == []
