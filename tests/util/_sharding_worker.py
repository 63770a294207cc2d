"""Run by tests/util/test_sharding.py in a fresh process with 8 simulated CPU devices (XLA_FLAGS set by the caller).

Prints one JSON object: for each entry point and batch size, whether the sharded results equal the
single-device results (float64): integers, statuses and NaN positions exactly, floats to 1e-12, and the
largest difference seen. Not bit for bit: XLA:CPU can compute a lane in a vectorised loop's remainder
with another rounding, so one device alone may give a lane a last-bit difference when the batch size
changes (``batch_size_moves_bits`` records whether it did here; it did for lane 12 of 13 against a batch
of 16 on the development machine).
"""

import json
import sys

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)

import reach_jax as rj  # noqa: E402
from reach_jax.table import build_table  # noqa: E402

DIFFS: dict = {}


def same(a, b, name: str = "") -> bool:
    """Integers, statuses and NaN positions exactly; floats to 1e-12 (relative, and absolute for values near 0).

    The largest float difference is recorded in DIFFS[name]."""
    la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
    if len(la) != len(lb):
        return False
    worst = 0.0
    for x, y in zip(la, lb):
        x, y = np.asarray(x), np.asarray(y)
        if x.shape != y.shape or x.dtype != y.dtype:
            return False
        if not np.issubdtype(x.dtype, np.inexact):
            if not np.array_equal(x, y):
                return False
            continue
        if not np.array_equal(np.isnan(x), np.isnan(y)):
            return False
        ok = np.isfinite(x)
        if ok.any():
            worst = max(worst, float(np.max(np.abs(x[ok] - y[ok]))))
        if not np.allclose(x[ok], y[ok], rtol=1e-12, atol=1e-12):
            return False
    DIFFS[name] = max(DIFFS.get(name, 0.0), worst)
    return True


def bitwise(a, b) -> bool:
    pairs = zip(jax.tree.leaves(a), jax.tree.leaves(b))
    return all(np.array_equal(np.asarray(x), np.asarray(y), equal_nan=True) for x, y in pairs)


def targets(n: int, rng) -> tuple[np.ndarray, np.ndarray]:
    t = np.array([-0.40, -0.25, 0.10]) + rng.normal(0.0, 0.08, (n, 3))
    l0 = rng.uniform(0.35, 0.70, n)
    if n > 2:
        t[1] = np.nan  # a poisoned lane
        t[2] = [4.0, 4.0, 4.0]  # an unreachable one
    return t, l0


def main(which: str) -> dict:
    out = {"devices": len(jax.devices())}
    rng = np.random.default_rng(0)
    robot = rj.drc_hubo()
    if which in ("posture", "all"):
        for n in (1, 13):  # one lane; an odd batch padded for 8 devices and for 3
            t, l0 = targets(n, rng)
            ref = rj.solve_pelvis(t, l0, robot=robot)
            got = {d: rj.solve_pelvis(t, l0, robot=robot, devices=d) for d in ("all", 3)}
            out[f"solve_pelvis_{n}"] = all(same(ref, g, "solve_pelvis") for g in got.values())
            out[f"solve_pelvis_{n}_shape"] = list(np.asarray(got["all"].theta).shape)
        t, l0 = targets(13, rng)
        one = rj.solve_pelvis(t, l0, robot=robot, options=rj.SolverOptions(starts=1))
        more = rj.solve_pelvis(np.concatenate([t, t[:3]]), np.concatenate([l0, l0[:3]]), robot=robot,
                               options=rj.SolverOptions(starts=1))  # fmt: skip
        out["batch_size_moves_bits"] = not bitwise(one, jax.tree.map(lambda x: x[:13], more))
        kw = dict(distances=np.linspace(0.30, 0.70, 5), angles=np.linspace(-0.4, 0.4, 3), progress=False, chunk=64)
        table = build_table(robot, "right", **kw)
        # the table is float32 and its arm IK can settle on another, equally good solution from a last-bit
        # change: the same cells are reached, with the same manipulability to float32 rounding
        sharded = build_table(robot, "right", devices="all", **kw)
        mm_a, mm_b = np.asarray(table.mm), np.asarray(sharded.mm)
        out["build_table"] = bool(np.array_equal(mm_a > 0, mm_b > 0) and np.allclose(mm_a, mm_b, rtol=1e-5, atol=1e-7))
        for n in (19,):  # padded to 24 on 8 devices (one compile per shape: select_postures is the dear one)
            t, _ = targets(n, rng)
            ref = rj.select_postures(t, 0.04, robot, table=table)
            got = rj.select_postures(t, 0.04, robot, table=table, devices="all")
            # statuses exactly; the floats are recorded, not asserted: through the arm IK a last-bit change can
            # move θ beyond 1e-12 (5 lanes, one a device: not within 1e-12; 19 lanes: equal)
            out[f"select_postures_{n}"] = bool(np.array_equal(np.asarray(ref.status), np.asarray(got.status)))
            th = np.abs(np.asarray(ref.theta) - np.asarray(got.theta))
            DIFFS[f"select_postures_theta_{n}"] = float(np.max(th[np.isfinite(th)], initial=0.0))
        from reach_jax.bench import scaling

        res = scaling.bench_devices("posture", 64, repeat=1, log=lambda *a: None)
        out["bench_device_counts"] = [r["devices"] for r in res["rows"]] == [1, 2, 4, 8] and not scaling.check(res)
    if which in ("rollout", "all"):
        from reach_jax.balance import model, rollout, scenario, tune

        sim = model.make_sim()
        ctrl = tune.baseline_controllers(sim, names=("paper",))["paper"]
        for n in (11,):  # padded to 16 on 8 devices
            scs = scenario.random_scenarios(jax.random.PRNGKey(n), n, 0.2)
            ref = rollout.rollout(sim, ctrl, scs, duration=0.2, chunk=None)
            got = rollout.rollout(sim, ctrl, scs, duration=0.2, chunk=None, devices="all")
            out[f"rollout_{n}"] = same(ref, got, "rollout")
    out["max_float_difference"] = DIFFS
    return out


if __name__ == "__main__":
    print(json.dumps(main(sys.argv[1] if len(sys.argv) > 1 else "all")))
