"""Shared fixtures. x64 is enabled for the whole session so oracle tests can run in float64;
float32 tests pass float32 arrays explicitly (reach_jax picks the dtype from its inputs)."""

import gc
import os
import sys
from ctypes.util import find_library

# Headless MuJoCo rendering (test_humanoid_render.py): mujoco reads MUJOCO_GL once, when first imported. Only where
# the EGL and GL libraries exist: without them `import mujoco` itself fails (OSError) under MUJOCO_GL=egl.
if "MUJOCO_GL" not in os.environ and sys.platform.startswith("linux") and find_library("EGL"):
    if find_library("OpenGL") or find_library("GL"):
        os.environ["MUJOCO_GL"] = "egl"

import jax
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)

import reach_jax as rj  # noqa: E402

SMALL_DISTANCES = tuple(np.round(np.arange(0.30, 0.7401, 0.04), 4).tolist())
SMALL_ANGLES = tuple(np.deg2rad([-60.0, 0.0, 60.0]).tolist())


MAP_BUDGET = 30_000
"""Memory maps a test process may hold before its compiled programs are dropped (Linux caps a process at
``vm.max_map_count``, 65,530 by default)."""


def _memory_maps() -> int | None:
    try:
        with open("/proc/self/maps") as f:
            return sum(1 for _ in f)
    except OSError:  # not Linux
        return None


@pytest.fixture(scope="module", autouse=True)
def _bounded_memory_maps():
    """Drop JAX's compiled programs after a test module once the process holds more than :data:`MAP_BUDGET`
    memory maps. Each XLA CPU executable keeps about six maps for as long as JAX caches it, and an xdist
    worker runs hundreds of modules: one had 39,000 maps when the next big compile (the humanoid tuner's
    float64 forward-mode program) hit the kernel's 65,530 and XLA aborted the worker ("Fatal Python error:
    Aborted" in backend_compile_and_load, twice in CI-like runs). Programs a later module needs compile again."""
    yield
    n = _memory_maps()
    if n is not None and n > MAP_BUDGET:
        jax.clear_caches()
        gc.collect()


@pytest.fixture(scope="session")
def robot():
    return rj.drc_hubo()


@pytest.fixture(scope="session", autouse=True)
def _cache_dir(tmp_path_factory):
    """One reach-table cache for the whole test run, out of the user's, shared by both xdist workers (their
    base temp folders have one parent) and every subprocess the tests start (notebooks, README blocks).

    JAX's persistent compilation cache stays off in the tests (REACH_JAX_NO_COMPILATION_CACHE, which
    ``rj.enable_compilation_cache`` honours, also in notebooks and CLI calls): writing one of the MJX
    humanoid programs to it crashed a worker with a segmentation fault inside jax's cache write
    (``put_executable_and_time``, jax 0.10.2, CPU).
    """
    base = tmp_path_factory.getbasetemp()
    root = (base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base) / "reach_jax_cache"
    root.mkdir(exist_ok=True)
    os.environ["REACH_JAX_CACHE"] = str(root)
    os.environ["REACH_JAX_NO_COMPILATION_CACHE"] = "1"


@pytest.fixture(scope="session")
def small_table(robot):
    """A coarse reach table (3 angles per axis, 12 distances) for the right hand: a few seconds to build."""
    return rj.build_table(robot, "right", distances=SMALL_DISTANCES, angles=SMALL_ANGLES, progress=False)


@pytest.fixture(scope="session")
def small_table_left(robot):
    return rj.build_table(robot, "left", distances=SMALL_DISTANCES, angles=SMALL_ANGLES, progress=False)
