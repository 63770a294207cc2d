"""The ``reach-jax`` command: solve, motion, table, bench, and the balance commands.

Bad input ends in a one-line ``reach-jax: error: ...`` on stderr and exit
status 2; nothing prints a traceback for a user's mistake.
"""

from __future__ import annotations

import argparse
import csv
import functools
import json
import math
import pathlib
import sys
import time

import numpy as np

from reach_jax.errors import ReachJaxError

CHUNK = 65_536


class CLIError(ReachJaxError):
    """A command-line input error (file missing, bad columns)."""


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="reach-jax", description="Humanoid reaching-posture selection and balance control (Lee & Oh) in JAX."
    )
    sub = p.add_subparsers(dest="cmd", required=True)

    s = sub.add_parser("solve", help="select the posture for one target or a CSV of targets")
    src = s.add_mutually_exclusive_group(required=True)
    src.add_argument("--target", nargs=3, type=float, metavar=("X", "Y", "Z"), help="reaching point (m)")
    src.add_argument("--targets", type=pathlib.Path, help="CSV with columns x,y,z (m), header optional")
    _posture_args(s)
    s.add_argument("--out", type=pathlib.Path, help="write results to this CSV (batch)")

    mo = sub.add_parser("motion", help="the reaching motion to the selected posture (sinusoidal, Fig. 5-6)")
    mo.add_argument("--target", nargs=3, type=float, metavar=("X", "Y", "Z"), required=True, help="reaching point (m)")
    _posture_args(mo)
    mo.add_argument("--duration", type=float, default=2.0, help="requested motion time (s); stretched to speed limits")
    mo.add_argument("--samples", type=int, default=11, help="time samples printed, ends included (default 11)")
    mo.add_argument("--plot", type=pathlib.Path, help="save manipulability and pelvis tasks over time (PNG)")

    t = sub.add_parser("table", help="build (or load from cache) the reach table g of eq. 2.3")
    t.add_argument("--hand", default="right")
    t.add_argument("--out", type=pathlib.Path, help="also save it to this .npz")
    t.add_argument("--rebuild", action="store_true", help="ignore the cache")
    t.add_argument("--json", action="store_true")

    b = sub.add_parser("bench", help="benchmarks (posture, energy, rollout)")
    b.add_argument("what", choices=["posture", "energy", "rollout"], help="which benchmark")
    b.add_argument("--rollout-batch", type=int, nargs="+", default=[1, 256, 4096], help="rollout batches")
    b.add_argument("--duration", type=float, default=0.5, help="rollout horizon, s")
    b.add_argument("--batch", type=int, nargs="+", default=[1, 1_000, 100_000, 1_000_000])
    b.add_argument("--full-batch", type=int, nargs="*", default=[1, 1_000])
    b.add_argument("--dtype", choices=["float32", "float64"], default="float32")
    b.add_argument("--repeat", type=int, default=5)
    b.add_argument("--slsqp", type=int, default=100, help="targets for the SciPy SLSQP peer (0: skip)")
    b.add_argument("--naive-batch", type=int, default=100_000, help="batch for the naive jit(vmap) peer (0: skip)")
    b.add_argument("--energy-targets", type=int, default=1000, help="targets of the energy comparison")
    b.add_argument("--plot", type=pathlib.Path, help="energy: save the per-target scatter (PNG)")
    b.add_argument("--quick", action="store_true", help="small batches, for CI")
    b.add_argument("--output", choices=["text", "json"], default="text")

    from reach_jax import _cli_balance

    _cli_balance.add_parsers(sub)
    return p


def _posture_args(s: argparse.ArgumentParser) -> None:
    """Options shared by ``solve`` and ``motion``."""
    s.add_argument("--mm", type=float, default=0.04, help="desired manipulability √det(JJᵀ) (default 0.04)")
    s.add_argument("--hand", default="right", help="right or left")
    s.add_argument("--orientation", nargs=3, type=float, default=(0.0, 0.0, 0.0), metavar=("RX", "RY", "RZ"),
                   help="hand orientation in the reach frame (degrees)")  # fmt: skip
    s.add_argument("--theta0", nargs=3, type=float, default=(0.0, 0.0, 0.0), metavar=("H", "PITCH", "YAW"),
                   help="initial posture: height offset (m), pitch, yaw (degrees)")  # fmt: skip
    s.add_argument("--weights", nargs=3, type=float, default=(1.0, 1.0, 1.0), metavar=("W1", "W2", "W3"),
                   help="W_S of eq. 2.17")  # fmt: skip
    s.add_argument("--table", type=pathlib.Path, help="reach table .npz (default: cached, built on first use)")
    s.add_argument("--json", action="store_true", help="print JSON")
    s.add_argument("--float64", action="store_true", help="solve in float64")
    s.add_argument("--objective", choices=["displacement", "energy", "weighted"], default="displacement",
                   help="minimise pelvis displacement (eq. 2.17), energy (§2.3), or their sum")  # fmt: skip
    s.add_argument("--payload", type=float, default=0.0, help="obstacle mass in the hand, kg (energy objective)")
    s.add_argument("--energy-measure", choices=["positive", "signed", "squared"], default="positive",
                   help="energy measure: positive work (default), signed work (the paper), or ∫τ² dt")  # fmt: skip
    s.add_argument("--energy-weight", type=float, default=1.0, help="weight of the energy term for 'weighted'")


# ----------------------------------------------------------------------------- solve


def _read_targets(path: pathlib.Path) -> np.ndarray:
    if not path.exists():
        raise CLIError(f"{path}: no such file")
    with path.open(newline="") as f:
        rows = [r for r in csv.reader(f) if r and any(c.strip() for c in r)]
    if not rows:
        raise CLIError(f"{path}: empty file")
    first = 1
    if [c.strip().lower() for c in rows[0]] == ["x", "y", "z"]:
        rows, first = rows[1:], 2
    elif any(not _is_number(c) for c in rows[0]):
        raise CLIError(f"{path}: header must be x,y,z (got {','.join(rows[0])})")
    if not rows:
        raise CLIError(f"{path}: no targets after the header")
    out = np.empty((len(rows), 3))
    for i, r in enumerate(rows):
        if len(r) != 3:
            raise CLIError(f"{path}: line {i + first}: expected 3 columns x,y,z, got {len(r)}")
        for j, c in enumerate(r):
            if not _is_number(c):
                raise CLIError(f"{path}: line {i + first}: not a number: {c.strip()!r}")
            out[i, j] = float(c)
    return out


def _is_number(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False


def _options(args):
    """SolverOptions from the objective flags (validated)."""
    from reach_jax.energy import EnergyOptions
    from reach_jax.solver import SolverOptions

    if not np.isfinite(args.payload) or args.payload < 0:
        raise CLIError(f"--payload must be a finite mass ≥ 0 kg, got {args.payload}")
    if args.objective == "displacement" and args.payload:
        print(
            "reach-jax: note: --payload only changes the posture with --objective energy or weighted", file=sys.stderr
        )
    if args.energy_measure == "signed" and args.objective == "energy":
        print("reach-jax: note: signed work is the change of potential energy; minimising it lowers the pelvis "
              "as far as the bounds allow", file=sys.stderr)  # fmt: skip
    energy = EnergyOptions(measure=args.energy_measure)
    return SolverOptions(objective=args.objective, energy_weight=args.energy_weight, energy=energy)


def _theta0(args) -> np.ndarray:
    """Θ0 from ``--theta0 H PITCH YAW`` (m, degrees, degrees), in m and radians."""
    return np.array([args.theta0[0], math.radians(args.theta0[1]), math.radians(args.theta0[2])])


def _energies(targets, sol, args, robot) -> np.ndarray:
    """Exact energy (J, or N²·s for "squared") of each selected posture under the chosen measure and payload."""
    import dataclasses

    import jax.numpy as jnp

    from reach_jax.posture import energies_of_postures

    opts = dataclasses.replace(_options(args).energy, smoothing=0.0)
    dt = np.asarray(sol.theta).dtype
    theta = np.where(np.isfinite(sol.theta), sol.theta, 0.0)
    to = functools.partial(jnp.asarray, dtype=dt)
    e = np.asarray(
        energies_of_postures(
            to(theta), to(targets), to(_theta0(args)), to(args.payload), robot.astype(dt), args.hand, opts
        )
    )
    return np.where(np.all(np.isfinite(sol.theta), axis=-1), e, np.nan)


def _select(args, targets):
    """Run select_postures in chunks; return (solution as NumPy, robot, elapsed seconds)."""
    import jax

    if args.float64:
        jax.config.update("jax_enable_x64", True)
    import reach_jax as rj

    rj.robot.check_hand(args.hand)
    robot = rj.drc_hubo()
    options = _options(args)
    if args.table is not None:
        if not args.table.exists():
            raise CLIError(f"{args.table}: no such file")
        table = rj.load_table(args.table)
    else:
        table = rj.reach_table(robot, args.hand)
    dtype = np.float64 if args.float64 else np.float32
    kw = dict(
        robot=robot,
        hand=args.hand,
        table=table,
        orientation=np.deg2rad(args.orientation),
        theta0=_theta0(args),
        weights=np.array(args.weights),
        options=options,
        payload=args.payload,
    )
    n = targets.shape[0]
    parts = []
    from reach_jax._progress import progress_bar

    t0 = time.perf_counter()
    with progress_bar(total=n, description="solving", enabled=n > CHUNK) as bar:
        for s in range(0, n, CHUNK):
            chunk = targets[s : s + CHUNK].astype(dtype)
            if chunk.shape[0] < CHUNK and n > CHUNK:  # keep one compiled shape: pad the last chunk
                pad = np.repeat(chunk[-1:], CHUNK - chunk.shape[0], 0)
                sol = rj.select_postures(np.concatenate([chunk, pad]), args.mm, **kw)
                sol = jax.tree_util.tree_map(lambda x, k=chunk.shape[0]: x[:k], sol)
            else:
                sol = rj.select_postures(chunk, args.mm, **kw)
            parts.append(jax.tree_util.tree_map(np.asarray, sol))
            bar.advance(chunk.shape[0])
    sol = jax.tree_util.tree_map(lambda *x: np.concatenate(x), *parts)
    return sol, robot, time.perf_counter() - t0


def _solve(args) -> int:
    import reach_jax as rj

    targets = np.array([args.target]) if args.target is not None else _read_targets(args.targets)
    sol, robot, elapsed = _select(args, targets)
    n = targets.shape[0]
    energy = _energies(targets, sol, args, robot)
    records = [_record(targets[i], sol, i, args, energy[i]) for i in range(n)]
    if args.out is not None:
        _write_csv(args.out, records)
    if args.json:
        print(json.dumps(records[0] if n == 1 and args.targets is None else records, indent=2))
    elif n == 1 and args.out is None:
        print(_pretty(records[0], robot))
    else:
        counts = rj.Status.counts(sol.status)
        print(f"{n} targets in {elapsed:.2f} s: " + ", ".join(f"{k} {v}" for k, v in counts.items()))
        if args.out is not None:
            print(f"wrote {args.out}")
    return 0


def _record(target, sol, i, args, energy=float("nan")) -> dict:
    import reach_jax as rj

    def f(x):
        return [None if not np.isfinite(v) else float(v) for v in np.atleast_1d(x)]

    return {
        "target_m": [float(v) for v in target],
        "hand": args.hand,
        "mm_des": args.mm,
        "status": rj.Status(int(sol.status[i])).name,
        "ok": bool(rj.Status.is_ok(sol.status[i])),
        "theta": f(sol.theta[i]),
        "l0_m": f(sol.l0[i])[0],
        "q_arm_rad": f(sol.q_arm[i]),
        "mm": f(sol.mm[i])[0],
        "hand_error_m": f(sol.hand_error[i])[0],
        "iterations": int(sol.iterations[i]),
        "objective": args.objective,
        "payload_kg": args.payload,
        "energy_measure": args.energy_measure,
        "energy": None if not np.isfinite(energy) else float(energy),
    }


def _write_csv(path: pathlib.Path, records: list[dict]) -> None:
    cols = ["x", "y", "z", "status", "theta1_m", "theta2_rad", "theta3_rad", "l0_m", "mm", "hand_error_m"]
    cols += [f"q{i + 1}_rad" for i in range(7)]
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for r in records:
            w.writerow(
                r["target_m"] + [r["status"]] + r["theta"] + [r["l0_m"], r["mm"], r["hand_error_m"]] + r["q_arm_rad"]
            )


def _pretty(r: dict, robot) -> str:
    th = r["theta"]
    deg = [None if v is None else math.degrees(v) for v in th[1:]]
    lines = [
        f"target          {r['target_m'][0]:+.3f} {r['target_m'][1]:+.3f} {r['target_m'][2]:+.3f} m   "
        f"({r['hand']} hand, desired manipulability {r['mm_des']:.4f})",
        f"status          {r['status']}",
    ]
    if th[0] is not None:
        lines += [
            f"pelvis height   θ1 = {th[0]:+.3f} m  (hip {float(robot.theta01) + th[0]:.3f} m above the floor)",
            f"pelvis pitch    θ2 = {deg[0]:+.1f}°",
            f"pelvis yaw      θ3 = {deg[1]:+.1f}°",
            f"shoulder–hand   l0 = {r['l0_m']:.3f} m",
            "arm joints      " + " ".join(f"{math.degrees(q):+.1f}°" for q in r["q_arm_rad"]),
            f"manipulability  {r['mm']:.4f}   hand position error {r['hand_error_m'] * 1e3:.3f} mm",
        ]
        if r["energy"] is not None:
            unit = "N²·s" if r["energy_measure"] == "squared" else "J"
            trip = "reach and lift back" if r["payload_kg"] else "reach and return"
            lines.append(
                f"energy          {r['energy']:.1f} {unit}  ({r['energy_measure']} work, {trip}, "
                f"payload {r['payload_kg']:g} kg; objective {r['objective']})"
            )
    return "\n".join(lines)


# ----------------------------------------------------------------------------- motion


def _motion(args) -> int:
    import reach_jax as rj
    from reach_jax.motion import MotionOptions, reaching_motions

    if args.samples < 2:
        raise CLIError(f"--samples must be ≥ 2, got {args.samples}")
    target = np.array([args.target])
    sol, robot, _ = _select(args, target)
    status = rj.Status(int(sol.status[0]))
    th0 = _theta0(args)
    opts = MotionOptions(samples=args.samples, duration=args.duration)
    m = reaching_motions(sol, theta0=th0.astype(np.asarray(sol.theta).dtype), robot=robot, hand=args.hand, options=opts)
    m = {k: np.asarray(v)[0] for k, v in vars(m).items()}

    def f(x):
        return [None if not np.isfinite(v) else round(float(v), 6) for v in np.atleast_1d(x)]

    out = {
        "target_m": [float(v) for v in args.target],
        "status": status.name,
        "ok": bool(rj.Status.is_ok(status)),
        "duration_s": f(m["duration"])[0],
        "stretched": bool(m["stretched"]),
        "timeline": [
            {
                "t_s": f(m["t"][k])[0],
                "theta": f(m["theta"][k]),
                "q_arm_rad": f(m["q_arm"][k]),
                "mm": f(m["mm"][k])[0],
                "hand_m": f(m["hand"][k]),
            }  # fmt: skip
            for k in range(args.samples)
        ],
    }
    if args.plot is not None and out["ok"]:
        _plot_motion(args.plot, m)
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(f"target {args.target[0]:+.3f} {args.target[1]:+.3f} {args.target[2]:+.3f} m: {status.name}")
    if not out["ok"]:
        return 0
    note = " (stretched to respect the speed limits)" if out["stretched"] else ""
    print(f"sinusoidal reaching motion over {out['duration_s']:.2f} s{note}")
    print("   t (s)   θ1 (m)  θ2 (°)  θ3 (°)     MM    hand x, y, z (m)")
    for row in out["timeline"]:
        th, h = row["theta"], row["hand_m"]
        print(f"  {row['t_s']:6.2f}  {th[0]:+.3f}  {math.degrees(th[1]):+6.1f}  {math.degrees(th[2]):+6.1f}  "
              f"{row['mm']:.4f}   {h[0]:+.3f} {h[1]:+.3f} {h[2]:+.3f}")  # fmt: skip
    if args.plot is not None:
        print(f"wrote {args.plot}")
    return 0


def _plot_motion(path: pathlib.Path, m: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(2, 1, figsize=(6, 5), sharex=True)
    a.plot(m["t"], m["mm"], color="k")
    a.set_ylabel("manipulability √det(JJᵀ)")
    a.set_title("Reaching motion (cf. Fig. 6)")
    b.plot(m["t"], m["theta"][:, 0], label="θ1 height (m)")
    b.plot(m["t"], m["theta"][:, 1], label="θ2 pitch (rad)")
    b.plot(m["t"], m["theta"][:, 2], label="θ3 yaw (rad)")
    b.set_xlabel("t (s)")
    b.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ----------------------------------------------------------------------------- table, bench


def _table(args) -> int:
    import reach_jax as rj

    robot = rj.drc_hubo()
    t0 = time.perf_counter()
    table = rj.build_table(robot, args.hand) if args.rebuild else rj.reach_table(robot, args.hand)
    el = time.perf_counter() - t0
    if args.out is not None:
        rj.save_table(table, args.out)
    info = {
        "hand": args.hand,
        "distances_m": [float(table.distances[0]), float(table.distances[-1]), int(table.distances.size)],
        "angles_deg": [float(np.rad2deg(table.angles[0])), float(np.rad2deg(table.angles[-1])), int(table.angles.size)],
        "cells": int(table.mm.size),
        "reachable_fraction": float(np.mean(np.asarray(table.mm) > 0)),
        "mm_max": table.mm_max,
        "seconds": el,
        "cache_dir": str(rj.table.cache_dir()),
    }
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        print(
            f"reach table ({args.hand} hand): {info['cells']} cells, distances {info['distances_m'][0]:.2f}–"
            f"{info['distances_m'][1]:.2f} m, orientations ±{info['angles_deg'][1]:.0f}° on x, y, z; "
            f"{info['reachable_fraction']:.0%} reachable, max manipulability {info['mm_max']:.4f}; {el:.1f} s"
        )
    return 0


def _bench(args) -> int:
    import jax

    if args.dtype == "float64":
        jax.config.update("jax_enable_x64", True)
    from reach_jax.bench import bench_posture

    log = print if args.output == "text" else (lambda *a: print(*a, file=sys.stderr))
    if args.what == "rollout":
        from reach_jax.balance.bench import bench_rollout

        if args.quick:
            args.rollout_batch, args.duration, args.repeat = [1, 4], 0.1, 1
        res = bench_rollout(tuple(args.rollout_batch), duration=args.duration, repeat=args.repeat, log=log)
        if args.output == "json":
            print(json.dumps(res, indent=2))
        else:
            print("  " + ", ".join(f"{k} {v}" for k, v in res["env"].items()))
        return 0
    if args.what == "energy":
        from reach_jax.bench_energy import bench_energy

        n, grad, repeat = (args.energy_targets, 1000, args.repeat) if not args.quick else (16, 16, 1)
        res = bench_energy(n=n, dtype=args.dtype, repeat=repeat, grad_batch=grad, plot=args.plot, log=log)
        if args.output == "json":
            print(json.dumps(res, indent=2))
        else:
            print("  " + ", ".join(f"{k} {v}" for k, v in res["env"].items()))
        return 0
    if args.quick:
        args.batch, args.full_batch, args.slsqp, args.naive_batch, args.repeat = [1, 1000], [1], 10, 1000, 2
    res = bench_posture(
        batches=tuple(args.batch),
        full_batches=tuple(args.full_batch),
        dtype=args.dtype,
        repeat=args.repeat,
        slsqp_n=args.slsqp,
        naive_batch=args.naive_batch,
        log=log,
    )
    if args.output == "json":
        print(json.dumps(res, indent=2))
    else:
        print("  " + ", ".join(f"{k} {v}" for k, v in res["env"].items()))
    return 0


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    if args.cmd != "bench":  # bench measures compile times: it must compile, not load
        from reach_jax.cache import enable_compilation_cache

        enable_compilation_cache()  # a second call skips the compile (~25 s solve, ~1 min balance)
    try:
        from reach_jax import _cli_balance as cb

        handlers = {"solve": _solve, "motion": _motion, "table": _table, "bench": _bench, "balance": cb.balance,
                    "tune": cb.tune, "identify": cb.identify}  # fmt: skip
        return handlers[args.cmd](args)
    except ReachJaxError as e:
        print(f"reach-jax: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
