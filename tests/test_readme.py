"""Every ```python block of README.md runs on its own, as written, in a fresh interpreter.

Each block is executed by ``sys.executable -c`` in a new process (JAX_PLATFORMS=cpu), so it must carry
its own imports and inputs: a name the block uses but never defines fails it. The processes share the
session's REACH_JAX_CACHE (reach tables built once; see tests/conftest.py).
"""

import ast
import builtins
import os
import pathlib
import re
import subprocess
import sys
import time

import pytest

README = pathlib.Path(__file__).resolve().parents[1] / "README.md"
FENCE = re.compile(r"^```python[ \t]*\n(.*?)^```[ \t]*$", re.M | re.S)

SLOW = {
    "# Balance rollouts in MJX: a 5 kg lift and a 60 N push, their metrics, identification of eq. 3.4": 65,
    "# Gain tuning by gradient through the MJX rollout (optax adam, forward-mode jacfwd)": 100,
    "# The Unitree G1: posture selection, whole-body IK in MJX, a check in C MuJoCo": 70,
    "# The G1 removes two boxes from the floor (MJX rollout with the cooperative balance controller)": 170,
}
"""Blocks (by first line) measured above 60 s on the 2-core CPU, cold caches, and their seconds: marked slow. Almost
all of it is XLA compiling, whatever the sizes: the MJX rollout and the chirp (~30 s each), the forward-mode gradient
(~90 s), the G1's reach table, posture and whole-body IK (~20 + 15 + 35 s), its key postures and removal rollout.
The other blocks take 30-50 s."""
TIMEOUT_S = 900


def _check_g1(stdout: str) -> None:
    """The G1 example selects a valid posture, and MuJoCo measures the manipulability it asked for (0.009)."""
    assert re.search(r"^(CONVERGED|BOUND_LIMITED)$", stdout, re.M), stdout
    found = re.search(r"hand error ([0-9.]+) mm, MM ([0-9.]+)", stdout)
    assert found, stdout
    assert float(found[1]) < 3.0 and abs(float(found[2]) / 0.009 - 1) < 0.1, stdout


def _check_two_hands(stdout: str) -> None:
    assert re.search(r"^(CONVERGED|BOUND_LIMITED)$", stdout, re.M), stdout


CHECKS = {
    "# The Unitree G1: posture selection, whole-body IK in MJX, a check in C MuJoCo": _check_g1,
    "# Two-hand reaching (Fig. 7c): one pelvis posture, each hand on its point": _check_two_hands,
}
"""What some blocks must print (by first line), beyond exiting with status 0."""


def python_blocks(text: str) -> list[str]:
    return [m.group(1) for m in FENCE.finditer(text)]


BLOCKS = python_blocks(README.read_text(encoding="utf-8"))


def _first_line(code: str) -> str:
    return next((ln.strip() for ln in code.splitlines() if ln.strip()), "")


def _block_id(i: int, code: str) -> str:
    words = re.sub(r"[^A-Za-z0-9_.]+", "-", _first_line(code)).strip("-")
    return f"{i}-{words[:48]}"


def undefined_names(code: str) -> set[str]:
    """Names a block loads that it never binds (imports, assignments, defs, loops, comprehensions, lambdas)."""
    tree = ast.parse(code)
    bound = set(dir(builtins))
    loaded = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Name):
            (loaded if isinstance(node.ctx, ast.Load) else bound).add(node.id)
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            bound.update((a.asname or a.name).split(".")[0] for a in node.names)
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            bound.add(node.name)
        elif isinstance(node, ast.arg):
            bound.add(node.arg)
        elif isinstance(node, ast.ExceptHandler) and node.name:
            bound.add(node.name)
    return loaded - bound


def _params(mark_slow: bool):
    out = []
    for i, code in enumerate(BLOCKS):
        marks = [pytest.mark.slow] if mark_slow and _first_line(code) in SLOW else []
        out.append(pytest.param(code, id=_block_id(i, code), marks=marks))
    return out


def test_readme_has_python_blocks():
    assert len(BLOCKS) >= 4, f"expected the README's python examples, found {len(BLOCKS)} blocks"
    firsts = [_first_line(b) for b in BLOCKS]
    assert len(set(firsts)) == len(firsts), "two README blocks start with the same line: their test ids collide"
    for name, table in (("SLOW", SLOW), ("CHECKS", CHECKS)):
        assert set(table) <= set(firsts), f"{name} names blocks the README lacks: {sorted(set(table) - set(firsts))}"


@pytest.mark.parametrize("code", _params(mark_slow=False))
def test_readme_block_names_are_defined(code):
    """Each block defines (or imports) every name it uses: no input left to the reader's imagination."""
    assert not undefined_names(code), f"names used but never defined: {sorted(undefined_names(code))}"


@pytest.mark.parametrize("code", _params(mark_slow=True))
def test_readme_block_runs(code, tmp_path):
    # REACH_JAX_CACHE is inherited: the session's cache (conftest.py), so the blocks share tables and programs
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-c", code],
        env=env,
        cwd=tmp_path,  # files a block writes land here, not in the checkout
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
    )
    seconds = time.perf_counter() - t0
    print(f"README block {_first_line(code)!r}: {seconds:.1f} s")
    assert proc.returncode == 0, (
        f"README block failed (exit {proc.returncode}, {seconds:.0f} s):\n{code}\n--- stderr ---\n{proc.stderr}"
    )
    if _first_line(code) in CHECKS:
        CHECKS[_first_line(code)](proc.stdout)
