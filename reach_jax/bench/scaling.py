"""``reach-jax bench posture|rollout --devices all``: throughput per device count, and the scaling efficiency.

The batch is split over 1, 2, 4, … of the local devices (:mod:`reach_jax._util.sharding`);
for each count the eager entry point (:func:`reach_jax.solve_pelvis`, single start,
or the balance :func:`~reach_jax.balance.rollout.rollout`) is timed as
:func:`~reach_jax.bench.timing.time_eager` does: one warm-up call (the compile
is the first call less the median run), then ``repeat`` calls ended by
``block_until_ready``. Efficiency = (per_s(k) / k) / per_s(1).

On simulated CPU devices (``--xla_force_host_platform_device_count``) the
devices share the host's cores, so the figures test the machinery, not the
scaling; quote them from a machine with several accelerators.
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

from reach_jax.bench.timing import environment, row_from_times, time_eager


def device_counts(available: int, counts=None) -> tuple[int, ...]:
    """1, 2, 4, … up to ``available`` (and ``available`` itself), or the given ``counts`` that fit."""
    if counts is not None:
        return tuple(sorted({int(c) for c in counts if 1 <= int(c) <= available}))
    out, k = [], 1
    while k <= available:
        out.append(k)
        k *= 2
    if out[-1] != available:
        out.append(available)
    return tuple(out)


def bench_devices(what: str, batch: int, repeat: int = 3, counts=None, duration: float = 0.1, dtype="float32",
                  log=print) -> dict:  # fmt: skip
    """Time ``what`` ("posture" or "rollout") on ``batch`` lanes over each device count; rows and efficiencies."""
    import reach_jax as rj
    from reach_jax.bench.targets import reachable_targets

    n_dev = len(jax.local_devices())
    ks = device_counts(n_dev, counts)
    if what == "posture":
        robot = rj.drc_hubo()
        t, l0 = reachable_targets(robot, batch, seed=1)
        t, l0 = t.astype(dtype), l0.astype(dtype)
        opts = rj.SolverOptions(starts=1)

        def fn(k):
            return lambda: rj.solve_pelvis(t, l0, robot=robot, options=opts, devices=k).theta

        work, unit = batch, "targets/s"
    elif what == "rollout":
        from reach_jax.balance import model, rollout, scenario, tune

        sim = model.make_sim()
        ctrl = tune.baseline_controllers(sim, names=("paper",))["paper"]
        scs = scenario.random_scenarios(jax.random.PRNGKey(0), batch, duration)
        steps = rollout.n_ticks_for(sim, duration) * rollout.DECIMATION

        def fn(k):
            return lambda: rollout.rollout(sim, ctrl, scs, duration, chunk=None, devices=k).zmp

        work, unit = batch * steps, "steps/s"
    else:
        from reach_jax.errors import InvalidParameterError

        raise InvalidParameterError(f"--devices: benchmark {what!r} is not sharded (posture or rollout)")
    rows = []
    for k in ks:
        times, _, first = time_eager(fn(k), repeat)
        row = row_from_times(f"{what}, {k} device(s)", batch, max(first - float(np.median(times)), 0.0), times,
                             work=work, unit=unit, group=f"{what}-devices")  # fmt: skip
        rows.append(dataclasses.asdict(row) | {"devices": k})
        log(f"  {k} device(s): {row.per_s:.3g} {unit} (compile ~{row.compile_s:.1f} s, run {row.median_s:.4f} s)")
    base = rows[0]["per_s"]
    for r in rows:
        r["efficiency"] = r["per_s"] / (r["devices"] * base)
    return {"rows": rows, "batch": batch, "device_kind": jax.local_devices()[0].device_kind, "env": environment()}


def check(res: dict) -> list[str]:
    """Problems with a device-scaling result: a missing or non-finite figure."""
    rows = res.get("rows") or []
    if not rows:
        return ["no device count was timed"]
    bad = [r["devices"] for r in rows if not (np.isfinite(r["per_s"]) and r["per_s"] > 0)]
    return [f"throughput at {k} device(s) is missing or not finite" for k in bad]
