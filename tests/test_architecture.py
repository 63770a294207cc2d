"""The house rules of docs/architecture.md, checked on the source (docs/import_graph.py; nothing is run)."""

import pathlib
import sys

import pytest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent / "docs"))
import import_graph as G  # noqa: E402


@pytest.fixture(scope="module")
def graph():
    return G.imports()


def test_no_import_cycle(graph):
    assert G.cycles(graph) == []


def test_the_cycle_check_finds_one():
    """The check can fail: two modules that import each other are one cycle, a chain is none."""
    assert G.cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert G.cycles({"a": {"b"}, "b": {"c"}, "c": set()}) == []


def test_no_private_name_crosses_a_module():
    assert G.private_uses() == []


def test_mjx_rooms_compile_through_the_one_mjx_jit(tmp_path):
    """Every program of balance/ and humanoid/ is compiled by ``_util.mjx.jit``; the check finds a plain one."""
    assert G.plain_jits() == []
    fake = tmp_path / "reach_jax" / "humanoid" / "fake.py"
    fake.parent.mkdir(parents=True)
    fake.write_text("import jax\n\n\n@jax.jit\ndef f(x):\n    return x\n")
    root = G.ROOT
    try:
        G.ROOT = tmp_path
        assert G.plain_jits({"reach_jax.humanoid.fake": fake}) == ["reach_jax/humanoid/fake.py:4"]
    finally:
        G.ROOT = root


def test_core_does_not_import_the_halves(graph):
    """The posture core never reaches into balance/, humanoid/, bench/, the viewer or the CLI."""
    rooms = ("balance", "humanoid", "bench", "cli", "viewer")
    core = [m for m in graph if m != "reach_jax" and G.room(m) not in rooms]
    assert "reach_jax.selection" in core and "reach_jax.balance.tune" not in core
    bad = {m: sorted(d) for m in core for d in [{x for x in graph[m] if G.room(x) in rooms}] if d}
    assert bad == {}


def test_architecture_graph_is_current():
    assert not G.stale(), "run: python docs/import_graph.py --write"
