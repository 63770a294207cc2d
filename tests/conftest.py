"""Shared fixtures. x64 is enabled for the whole session so oracle tests can run in float64;
float32 tests pass float32 arrays explicitly (reach_jax picks the dtype from its inputs)."""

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
