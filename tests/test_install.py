"""The installed environment: a MuJoCo / MJX pair that works together, the tested set, pip's own check.

A mismatched pair fails far from its cause (``mjx.put_model``: "MjModel has no attribute geom_solmix"
for mujoco 4.1 with mujoco-mjx 3.17), so these tests say it in one line.
"""

import pathlib
import re
import subprocess
import sys
from importlib.metadata import version

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _release(v: str) -> tuple[str, str]:
    return tuple(v.split(".")[:2])


def test_mujoco_and_mjx_are_a_matching_pair():
    mj, mjx = version("mujoco"), version("mujoco-mjx")
    assert _release(mj) == _release(mjx), (
        f"mujoco {mj} with mujoco-mjx {mjx}: MJX only works with the MuJoCo release it was built for; "
        'install the tested pair: pip install -c constraints.txt -e ".[test]"'
    )


def _constraints() -> dict[str, str]:
    pins = {}
    for line in (ROOT / "constraints.txt").read_text().splitlines():
        m = re.fullmatch(r"([A-Za-z0-9_.\-]+)==([^\s;#]+)", line.strip())
        if m:
            pins[m.group(1).lower().replace("_", "-")] = m.group(2)
    return pins


def test_constraints_pin_a_matching_pair_that_pyproject_allows():
    pins = _constraints()
    assert pins["mujoco"] == pins["mujoco-mjx"] == pins["mujoco-core"], {k: pins[k] for k in ("mujoco", "mujoco-mjx")}
    text = (ROOT / "pyproject.toml").read_text()
    for name in ("mujoco", "mujoco-mjx"):
        spec = re.search(rf'"{name}==([0-9.]+)\.\*"', text)
        assert spec, f"pyproject.toml must pin {name} to one release (==X.Y.*), so pip cannot pick a mismatched pair"
        assert _release(pins[name]) == tuple(spec.group(1).split(".")), (name, pins[name], spec.group(1))


def test_installed_core_packages_are_the_tested_set():
    """jax, jaxlib, mujoco, mujoco-mjx and optax as constraints.txt says (drift shows here, not as a crash)."""
    pins = _constraints()
    drift = {
        n: (version(n), pins[n]) for n in ("jax", "jaxlib", "mujoco", "mujoco-mjx", "optax") if version(n) != pins[n]
    }
    assert not drift, f"installed (got, tested): {drift}; install the tested set with -c constraints.txt"


def test_pip_check():
    out = subprocess.run([sys.executable, "-m", "pip", "check"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr


def test_readme_test_command_is_what_ci_runs():
    """The README's second quickstart command is the one .ci/run runs (python3 there, python in the README)."""
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    block = re.search(r"## Quickstart\n+```bash\n(.*?)```", readme, re.S).group(1).strip().splitlines()
    assert len(block) == 2, block  # exactly two commands: the demo, the tests
    assert all("-c constraints.txt" in line for line in block)
    ci = [ln for ln in (ROOT / ".ci" / "run").read_text().splitlines() if "pytest" in ln and not ln.startswith("#")]
    assert len(ci) == 1
    norm = ci[0].replace("python3 -m pip install --quiet", "pip install").replace("python3 ", "python ")
    assert norm == block[1]
