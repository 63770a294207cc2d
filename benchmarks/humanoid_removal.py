"""Obstacle removal on the G1 over a grid of box positions and masses: success rate, ZMP margin, MJX steps/s.

    python benchmarks/humanoid_removal.py --positions 16 --masses 1 3 5 --save benchmarks/results/x.json

Times the batched MJX rollout apart from its compile (``bench.timing.time_compiled``: ``lower().compile()``,
one warm-up call, then ``--repeat`` runs, ``block_until_ready`` before each clock read); the key postures (posture
selection + whole-body IK) are timed apart too.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import jax
import jax.numpy as jnp
import numpy as np


def main(argv=None) -> dict:
    p = argparse.ArgumentParser()
    p.add_argument("--robot", default="g1")
    p.add_argument("--positions", type=int, default=16, help="box positions on a grid in front of the right hand")
    p.add_argument("--masses", type=float, nargs="+", default=[1.0, 3.0, 5.0])
    p.add_argument("--segment", type=float, default=1.5)
    p.add_argument("--place", default="search", help="where the box is set down: search or fixed (RemovalOptions)")
    p.add_argument("--controllers", nargs="+", default=["open-loop", "paper"])
    p.add_argument("--tune-steps", type=int, default=0, help="also tune the design by gradient and evaluate it")
    p.add_argument("--tune-lanes", type=int, default=8)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--save")
    args = p.parse_args(argv)

    from reach_jax import Status, humanoid
    from reach_jax.bench.timing import environment, time_compiled
    from reach_jax.humanoid import removal
    from reach_jax.humanoid import sequence as hseq
    from reach_jax.humanoid import sim as hsim

    robot = humanoid.PRESETS[args.robot]()
    sim = hsim.make_sim(robot, options=hsim.RemovalOptions(segment=args.segment, place=args.place))
    k = int(np.ceil(np.sqrt(args.positions)))
    xs, ys = np.meshgrid(np.linspace(0.26, 0.34, k), np.linspace(-0.20, -0.10, k), indexing="ij")
    pos = np.stack([xs.ravel(), ys.ravel()], -1)[: args.positions]
    at = np.repeat(pos, len(args.masses), axis=0)
    masses = np.tile(np.asarray(args.masses), len(pos))
    n = at.shape[0]

    t0 = time.perf_counter()
    keys, ff, xy = removal.prepare(sim, at, masses)
    t_keys = time.perf_counter() - t0

    f32 = lambda a: jnp.asarray(a, jnp.float32)  # noqa: E731
    fn = hseq.batched_rollout(sim)

    def run(c) -> dict:
        inputs = (hsim.mjx_model(sim), c, f32(keys.qpos), ff, f32(xy), f32(masses))
        t_compile, runs, trace = time_compiled(fn, inputs, args.repeat)
        tr = jax.tree.map(np.asarray, trace)
        res = removal.summarize(sim, at, tr, keys)
        ok = res.success
        why = removal.failure_class(res)
        return {
            "failures": {k: int(np.sum(why == k)) for k in removal.FAILURES if k != "ok" and np.any(why == k)},
            "failures_by_mass": {
                f"{m:g}": {
                    k: int(np.sum((why == k) & (masses == m)))
                    for k in removal.FAILURES[1:]
                    if np.any((why == k) & (masses == m))
                }
                for m in args.masses
            },  # fmt: skip
            "lanes": {
                "at": at.tolist(),
                "mass": masses.tolist(),
                "class": why.tolist(),
                "peak_zmp_margin_m": np.round(res.peak_zmp_margin, 4).tolist(),
                "keys_valid": Status.is_ok(keys.status).sum(1).tolist(),
            },  # fmt: skip
            "compile_s": t_compile,
            "run_s_median": float(np.median(runs)),
            "run_s": runs,
            "steps_per_s": n * sim.n_steps / float(np.median(runs)),
            "success_rate": float(np.mean(ok)),
            "success_by_mass": {f"{m:g}": float(np.mean(ok[masses == m])) for m in args.masses},
            "fell_rate": float(np.mean(res.fell)),
            "peak_zmp_margin_m": {
                "median": float(np.median(res.peak_zmp_margin)),
                "min": float(np.min(res.peak_zmp_margin)),
                "median_of_successes": float(np.median(res.peak_zmp_margin[ok])) if ok.any() else None,
            },
            "max_foot_lift_m_median": float(np.median(res.max_foot_lift)),
            "max_slip_m_median": float(np.median(res.max_slip)),
        }

    out = {
        "robot": robot.name,
        "lanes": n,
        "positions": args.positions,
        "masses": args.masses,
        "steps_per_lane": sim.n_steps,
        "sim_seconds": sim.options.duration,
        "key_postures_s": t_keys,
        "key_posture_status_ok": float(np.mean(Status.is_ok(keys.status))),  # REFINED counts
        "identified": [dataclasses.asdict(f) for f in sim.fits],
        "controllers": {},
        "environment": environment(),
        "options": dataclasses.asdict(sim.options),
    }
    for name in args.controllers:
        out["controllers"][name] = run(removal.named_controller(sim, name))
        print(name, json.dumps(out["controllers"][name]), flush=True)
        _save(args.save, out)
    if args.tune_steps:
        from reach_jax.humanoid import tune as ht

        pick = np.linspace(0, n - 1, min(args.tune_lanes, n)).astype(int)
        t0 = time.perf_counter()
        tr = ht.tune(sim, at[pick], masses[pick], steps=args.tune_steps, progress=False)
        out["tune"] = {
            "lanes": int(pick.size),
            "steps": args.tune_steps,
            "compile_s": tr.compile_seconds,
            "seconds": tr.seconds,
            "wall_s": time.perf_counter() - t0,
            "loss": tr.history.tolist(),
            "design": {k: np.asarray(v).tolist() for k, v in dataclasses.asdict(tr.design).items()},
        }
        print("tune", json.dumps(out["tune"]), flush=True)
        out["controllers"]["tuned"] = run(removal.controller(sim, tr.design))
        print("tuned", json.dumps(out["controllers"]["tuned"]), flush=True)
        _save(args.save, out)
    return out


def _save(path, out) -> None:
    if path:
        with open(path, "w") as f:
            json.dump(out, f, indent=2, default=str)


if __name__ == "__main__":
    main()
