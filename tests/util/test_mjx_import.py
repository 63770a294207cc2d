"""``mujoco.mjx`` is imported in one place, and importing it leaves stdout clean (``--json`` stays JSON)."""

import pathlib
import re
import subprocess
import sys

PACKAGE = pathlib.Path(__file__).resolve().parents[2] / "reach_jax"


def test_only_one_module_imports_mjx():
    pattern = re.compile(r"^\s*(from mujoco import mjx|import mujoco\.mjx|from mujoco\.mjx import)", re.M)
    hits = [str(p.relative_to(PACKAGE)) for p in PACKAGE.rglob("*.py") if pattern.search(p.read_text())]
    assert hits == ["_util/mjx.py"], f"import mujoco.mjx through reach_jax._util.mjx.mjx(), not directly: {hits}"


def test_first_mjx_use_prints_nothing_on_stdout():
    """In a fresh interpreter (the import's chatter happens once per process), through the humanoid path
    that ``reach-jax humanoid --json`` takes first (its stdout started with "Failed to import warp")."""
    code = (
        "from reach_jax import humanoid\n"
        "from reach_jax.humanoid import rig, whole_body\n"
        "assert whole_body._mjx_model(rig.rig(humanoid.g1())) is not None\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout == "", f"stdout must stay empty for --json commands, got: {out.stdout[:300]!r}"
