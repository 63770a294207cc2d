"""``reach-jax bench rollout``: the vmapped MJX balance rollout next to C MuJoCo on the same model.

Figures are physics steps per second (one step = 2 ms of simulated time) of
:func:`reach_jax.balance.rollout.rollout`: two feet on the floor (8 contact
spheres), the paper-style controller in the loop every 2 physics steps, random
scenarios (push, collision, lift, release). Compile time (the first call less
a median run, so each shape compiles once) is reported apart from run time;
every clock read follows ``block_until_ready``.

Peers on the same ``MjModel``: C MuJoCo's ``mj_step`` in a Python loop (one
thread, constant command and hand force: no controller), and the multithreaded
``mujoco.rollout`` (open loop, all cores). Agreement: one lane of the timed
MJX batch replayed in C MuJoCo with the same commands and forces, ZMP against ZMP.
"""

from __future__ import annotations

import time

import jax
import mujoco
import numpy as np

from reach_jax.balance import model, rollout, scenario
from reach_jax.balance import tune as T
from reach_jax.bench.timing import environment, fmt_row, row_from_times, time_eager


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


def _c_rollout_steps_per_s(sim, batch: int, n_steps: int) -> tuple[float | None, int]:
    """(steps/s, threads) of ``mujoco.rollout`` (multithreaded C) over ``batch`` initial states, open loop."""
    try:
        from mujoco import rollout as mrollout
    except ImportError:
        return None, 0
    import os

    m = sim.mj_model
    d = mujoco.MjData(m)
    state_size = mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    state = np.zeros(state_size)
    d.qpos[:] = sim.qpos0
    mujoco.mj_getState(m, d, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    init = np.tile(state, (batch, 1))
    ctrl = np.full((batch, n_steps, m.nu), 0.01)
    threads = os.cpu_count() or 1
    datas = [mujoco.MjData(m) for _ in range(threads)]
    with mrollout.Rollout(nthread=threads) as r:
        r.rollout([m] * batch, datas, init, ctrl)
        t0 = time.perf_counter()
        r.rollout([m] * batch, datas, init, ctrl)
        return batch * n_steps / (time.perf_counter() - t0), threads


def agreement(sim, traj, scenarios, lane: int = 0) -> dict:
    """Replay one lane of a timed MJX rollout in C MuJoCo (``mj_step``): max |ΔZMP| (m) over the run.

    The C loop applies the MJX run's recorded ankle commands (one per control
    tick) and the scenario's hand force (evaluated at C's own time, as a wrench
    at the body's COM, as :func:`reach_jax.balance.rollout.physics_step` does),
    and reads the ZMP with the same eq. 3.3 (:func:`reach_jax.balance.zmp.zmp_of_data`).
    """
    from reach_jax.balance import zmp

    m = sim.mj_model
    s = jax.tree.map(lambda x: x[lane], scenarios)
    u = np.asarray(traj.u[lane], np.float64)
    z_mjx = np.asarray(traj.zmp[lane], np.float64)
    d = mujoco.MjData(m)
    d.qpos[:] = sim.qpos0
    d.qvel[:] = sim.qvel0
    mujoco.mj_forward(m, d)
    z_c = np.empty_like(z_mjx)
    for k in range(u.shape[0]):
        z_c[k] = np.asarray(zmp.zmp_of_data(sim, d)[0])
        d.ctrl[:] = u[k] / sim.spec.l
        for _ in range(rollout.DECIMATION):
            f = np.asarray(scenario.hand_force(s, d.time), np.float64)
            arm = d.site_xpos[sim.hand_site] - d.xipos[sim.body_id]
            d.xfrc_applied[:] = 0.0
            d.xfrc_applied[sim.body_id] = np.concatenate([f, np.cross(arm, f)])
            mujoco.mj_step(m, d)
    diff = np.abs(z_c - z_mjx)
    return {"lane": lane, "ticks": int(u.shape[0]), "max_abs_dzmp_m": float(diff.max()),
            "max_abs_zmp_m": float(np.abs(z_c).max()), "dtype": str(traj.zmp.dtype)}  # fmt: skip


def bench_rollout(batches=(1, 256, 4096), duration: float = 0.5, repeat: int = 3, chunk="auto", c_steps=20_000,
                  log=print) -> dict:  # fmt: skip
    """Steps/s of the vmapped rollout (paper controller, random scenarios) per batch size, plus C MuJoCo."""
    sim = model.make_sim()
    ctrl = T.design_controller(sim, T.paper_design(sim))
    n_ticks = rollout.n_ticks_for(sim, duration)
    steps = n_ticks * rollout.DECIMATION
    rows = []
    for b in batches:
        dtype = sim.mjx_model.opt.timestep.dtype
        scs = rollout.canonical_scenarios(scenario.random_scenarios(jax.random.key(b), b, duration), dtype)
        lanes = min(b, rollout.resolve_chunk(chunk) or b)
        t0 = time.perf_counter()
        traj = rollout.rollout(sim, ctrl, scs, duration, chunk=chunk)  # compiles this shape, then runs it once
        jax.block_until_ready(traj)
        t_first = time.perf_counter() - t0
        times, traj, _ = time_eager(lambda scs=scs: rollout.rollout(sim, ctrl, scs, duration, chunk=chunk), repeat)
        t_compile = max(t_first - float(np.median(times)), 0.0)
        finite = bool(np.all(np.isfinite(np.asarray(traj.zmp))))
        note = f"chunks of {lanes}, {steps} steps, ZMP finite {finite}"
        rows.append(row_from_times("MJX rollout, vmapped", b, t_compile, times, work=b * steps, unit="steps/s",
                                   note=note, group="rollout"))  # fmt: skip
        log(fmt_row(rows[-1]))
    c1 = _c_mujoco_steps_per_s(sim, c_steps)
    rows.append(row_from_times("C MuJoCo mj_step loop", 1, None, [c_steps / c1], work=c_steps, unit="steps/s",
                               note="1 thread, open loop", group="rollout", peer=True))  # fmt: skip
    log(fmt_row(rows[-1]))
    cr, threads = _c_rollout_steps_per_s(sim, max(batches), steps)
    if cr is not None:
        work = max(batches) * steps
        rows.append(row_from_times("C mujoco.rollout", max(batches), None, [work / cr], work=work, unit="steps/s",
                                   note=f"{threads} threads, open loop", group="rollout", peer=True))  # fmt: skip
        log(fmt_row(rows[-1]))
    agree = agreement(sim, traj, scs)
    log(f"    agreement, batch {max(batches)} lane 0 replayed in C mj_step ({agree['ticks']} ticks): max |ΔZMP| "
        f"{agree['max_abs_dzmp_m']:.2e} m (|ZMP| up to {agree['max_abs_zmp_m']:.3f} m)")  # fmt: skip
    mine = max((r for r in rows if not r.peer), key=lambda r: r.per_s)
    ratios = {f"MJX@{mine.batch} / {r.name}@{r.batch}": mine.per_s / r.per_s for r in rows if r.peer}
    for k, v in ratios.items():
        log(f"  ratio {k}: {v:.3g}x")
    env = {**environment(), "dtype": str(sim.mjx_model.opt.timestep.dtype), "duration_s": duration}
    import dataclasses

    return {"env": env, "rows": [dataclasses.asdict(r) for r in rows], "ratios": ratios, "agreement": agree}
