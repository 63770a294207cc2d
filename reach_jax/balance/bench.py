"""Throughput of the balance rollout: vmapped MJX (controller in the loop) next to C MuJoCo on the same model.

Figures are physics steps per second (one step = 2 ms of simulated time);
compile time (the first call less a median run, so the shape compiles once) is
reported apart from run time, every clock read follows ``block_until_ready``.
"""

from __future__ import annotations

import time

import jax
import mujoco
import numpy as np

from reach_jax.balance import model, rollout, scenario
from reach_jax.balance import tune as T
from reach_jax.bench import _time_eager


def _c_mujoco_steps_per_s(sim, n_steps: int) -> float:
    """C MuJoCo ``mj_step`` loop, one thread, same model, constant command and a hand force."""
    m = sim.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = sim.qpos0
    mujoco.mj_forward(m, d)
    d.ctrl[:] = [0.01, 0.0]
    d.xfrc_applied[sim.body_id, 2] = -20.0
    t0 = time.perf_counter()
    for _ in range(n_steps):
        mujoco.mj_step(m, d)
    return n_steps / (time.perf_counter() - t0)


def _c_rollout_steps_per_s(sim, batch: int, n_steps: int) -> float | None:
    """``mujoco.rollout`` (multithreaded C) over ``batch`` initial states, open loop."""
    try:
        from mujoco import rollout as mrollout
    except ImportError:
        return None
    m = sim.mj_model
    d = mujoco.MjData(m)
    state_size = mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    state = np.zeros(state_size)
    d.qpos[:] = sim.qpos0
    mujoco.mj_getState(m, d, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    init = np.tile(state, (batch, 1))
    ctrl = np.full((batch, n_steps, m.nu), 0.01)
    import os

    threads = os.cpu_count() or 1
    datas = [mujoco.MjData(m) for _ in range(threads)]
    with mrollout.Rollout(nthread=threads) as r:
        r.rollout([m] * batch, datas, init, ctrl)
        t0 = time.perf_counter()
        r.rollout([m] * batch, datas, init, ctrl)
        return batch * n_steps / (time.perf_counter() - t0)


def bench_rollout(batches=(1, 256, 4096), duration: float = 0.5, repeat: int = 3, log=print) -> dict:
    """Steps/s of the vmapped rollout (paper controller, random scenarios) per batch size, plus C MuJoCo."""
    sim = model.make_sim()
    ctrl = T.design_controller(sim, T.paper_design(sim))
    n_ticks = rollout.n_ticks_for(sim, duration)
    steps = n_ticks * rollout.DECIMATION
    rows = []
    for b in batches:
        dtype = sim.mjx_model.opt.timestep.dtype
        scs = rollout.canonical_scenarios(scenario.random_scenarios(jax.random.key(b), b, duration), dtype)
        lanes = min(b, rollout.resolve_chunk("auto") or b)
        t0 = time.perf_counter()
        jax.block_until_ready(rollout.rollout(sim, ctrl, scs, duration))  # compiles this shape, then runs it once
        t_first = time.perf_counter() - t0
        times, _, _ = _time_eager(lambda scs=scs: rollout.rollout(sim, ctrl, scs, duration), repeat)
        med = float(np.median(times))
        t_compile = max(t_first - med, 0.0)  # the first call's compile: first call minus a median run
        row = {"batch": b, "chunk": lanes, "steps": steps, "compile_s": t_compile, "run_s_median": med,
               "run_s_min": float(min(times)), "steps_per_s": b * steps / med}  # fmt: skip
        rows.append(row)
        log(f"  MJX rollout batch {b:>6} (chunks of {lanes}): {row['steps_per_s']:.3g} steps/s "
            f"(compile {t_compile:.1f} s, run {med:.3f} s)")  # fmt: skip
    c1 = _c_mujoco_steps_per_s(sim, 20_000)
    log(f"  C MuJoCo mj_step, 1 thread: {c1:.3g} steps/s")
    cr = _c_rollout_steps_per_s(sim, max(batches), steps)
    if cr is not None:
        log(f"  C mujoco.rollout, batch {max(batches)}, all threads: {cr:.3g} steps/s")
    env = {"device": str(jax.devices()[0]), "jax": jax.__version__, "mujoco": mujoco.__version__,
           "dtype": str(sim.mjx_model.opt.timestep.dtype), "duration_s": duration}  # fmt: skip
    return {"env": env, "mjx": rows, "c_mj_step_1thread": c1, "c_rollout_all_threads": cr}
