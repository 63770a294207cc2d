"""The ``reach-jax`` command: solve, motion, table, bench, the balance commands and the viewer.

Bad input ends in a one-line ``reach-jax: error: ...`` on stderr and exit
status 2; nothing prints a traceback for a user's mistake.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import functools
import json
import math
import os
import pathlib
import sys
import time

import numpy as np

from reach_jax._cli_common import CLIError, finite_or_none, note, plural, print_json
from reach_jax.errors import ReachJaxError
from reach_jax.viewer.query import ROBOTS

HANDS = ("right", "left")
# every option that names a file to write
OUTPUT_OPTIONS = ("out", "plot", "save", "render", "frame", "video", "replay")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="reach-jax", description="Humanoid reaching-posture selection and balance control (Lee & Oh) in JAX."
    )
    p.add_argument("--version", action="version", version=f"reach-jax {_version()}")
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

    from reach_jax import _cli_humanoid

    _cli_humanoid.add_parsers(sub)

    t = sub.add_parser("table", help="build (or load from cache) the reach table g of eq. 2.3")
    t.add_argument("--hand", choices=HANDS, default="right", help="which arm (default right)")
    t.add_argument("--out", type=pathlib.Path, help="also save it to this file (NumPy .npz format, name as given)")
    t.add_argument("--rebuild", action="store_true", help="ignore the cache")
    t.add_argument("--json", action="store_true", help="print JSON")

    b = sub.add_parser("bench", help="benchmarks: posture, full, table, rollout, tune, energy, view, all",
                       description="Compile and run time apart, median [min–max] of --repeat calls, peers side by "
                                   "side. Figures and how they were taken: benchmarks/RESULTS.md.")  # fmt: skip
    b.add_argument("what", choices=["posture", "full", "table", "rollout", "tune", "energy", "view", "all"],
                   help="which benchmark (all: every one in turn but view, which needs [viewer])")  # fmt: skip
    b.add_argument("--batch", type=int, nargs="+", help="batch sizes (posture, full, rollout); default per benchmark")
    b.add_argument("--dtype", choices=["float32", "float64"], default="float32", help="float type (default float32)")
    b.add_argument("--device", choices=["cpu", "gpu"], help="run on this JAX backend (default: JAX's default)")
    b.add_argument("--devices", help="posture, rollout: split the batch over 1, 2, 4, … local devices up to N "
                                     "('all' or N); report throughput and scaling efficiency per count")  # fmt: skip
    b.add_argument("--repeat", type=int, help="timed calls per figure (default 5 posture/full, 3 others)")
    b.add_argument("--output", choices=["text", "json"], default="text", help="json: the results on stdout")
    b.add_argument("--save", type=pathlib.Path, help="also write the JSON results to this file")
    b.add_argument("--plot", type=pathlib.Path, help="save throughput vs batch (PNG); energy: the per-target scatter")
    b.add_argument("--quick", action="store_true", help="CI sizes: every figure, small and fast; checked, not quoted")
    g = b.add_argument_group("peers (posture)")
    g.add_argument("--slsqp", type=int, help="targets for the SciPy SLSQP loop (0: skip; default 100)")
    g.add_argument("--least-squares", type=int, help="targets for the SciPy least_squares loop (0: skip; default 100)")
    g.add_argument("--optimistix-batch", type=int, nargs="*", help="batches for optimistix's LM (none: skip)")
    g.add_argument("--naive-batch", type=int, nargs="*", help="batches for the naive jit(vmap) LM (none: skip)")
    g.add_argument("--brute-batch", type=int, help="targets for brute-force sampling (0: skip; default 10000)")
    g.add_argument("--brute-density", type=int, nargs="*", help="grid points per pelvis angle (default 16 64 256)")
    g.add_argument("--no-floor", action="store_true", help="skip the flop/byte floor")
    g = b.add_argument_group("rollout, tune, energy")
    g.add_argument("--duration", type=float, help="rollout / tuning horizon, s (default 0.5 / 1)")
    g.add_argument("--chunk", type=int, help="rollout: lanes per compiled call (default: 256 on CPU, all on GPU)")
    g.add_argument("--steps", type=int, help="tune: adam steps (default 20)")
    g.add_argument("--train", type=int, help="tune: training scenarios (default 6)")
    g.add_argument("--energy-targets", type=int, help="energy: targets (default 1000)")
    g = b.add_argument_group("view")
    g.add_argument("--robot", choices=ROBOTS, help="view: the robot dragged (default drc-hubo)")
    b.add_argument("--rollout-batch", type=int, nargs="+", help=argparse.SUPPRESS)  # old name of --batch for rollout

    from reach_jax import _cli_balance, _cli_view

    _cli_balance.add_parsers(sub)
    _cli_view.add_parser(sub)
    return p


def _posture_args(s: argparse.ArgumentParser) -> None:
    """Options shared by ``solve`` and ``motion``."""
    s.add_argument("--mm", type=float, default=0.04, help="desired manipulability √det(JJᵀ) (default 0.04)")
    s.add_argument("--hand", choices=HANDS, default="right", help="which arm (default right)")
    s.add_argument("--orientation", nargs=3, type=float, default=(0.0, 0.0, 0.0), metavar=("RX", "RY", "RZ"),
                   help="hand orientation in the reach frame (degrees)")  # fmt: skip
    s.add_argument("--theta0", nargs=3, type=float, default=(0.0, 0.0, 0.0), metavar=("H", "PITCH", "YAW"),
                   help="initial posture: height offset (m), pitch, yaw (degrees)")  # fmt: skip
    s.add_argument("--weights", nargs=3, type=float, default=(1.0, 1.0, 1.0), metavar=("W1", "W2", "W3"),
                   help="W_S of eq. 2.17")  # fmt: skip
    s.add_argument("--reach", choices=("band", "paper"), default="band",
                   help="shoulder distance: anywhere in the table's band of distances with enough manipulability "
                        "(default; standing still where standing reaches), or the paper's far end")  # fmt: skip
    s.add_argument("--refine", choices=("auto", "off", "failed", "all"), default="auto",
                   help="joint refinement of pelvis and arm (beyond the paper): decided per arm (default: none on "
                        "an S-R-S arm like DRC-Hubo's), none, for the targets the two stages leave without a "
                        "posture, or for every target")  # fmt: skip
    s.add_argument("--table", type=pathlib.Path, help="reach table .npz (default: cached, built on first use)")
    s.add_argument("--json", action="store_true", help="print JSON")
    s.add_argument("--float64", action="store_true", help="solve in float64")
    s.add_argument("--objective", choices=["displacement", "energy", "weighted"], default="displacement",
                   help="minimise pelvis displacement (eq. 2.17), energy (§2.3), or their sum")  # fmt: skip
    s.add_argument("--payload", type=float, default=0.0, help="obstacle mass in the hand, kg (energy objective)")
    s.add_argument("--energy-measure", choices=["positive", "signed", "squared"], default="positive",
                   help="energy measure: positive work (default), signed work (the paper), or ∫τ² dt")  # fmt: skip
    s.add_argument("--energy-weight", type=float, default=1.0, help="weight (≥ 0) of the energy term for 'weighted'")


# ----------------------------------------------------------------------------- solve


def _read_targets(path: pathlib.Path) -> np.ndarray:
    """(N, 3) targets from a CSV of x,y,z (m); header optional; a UTF-8 byte-order mark (Excel) is fine."""
    if path.is_dir():
        raise CLIError(f"{path}: is a folder, not a CSV file")
    if not path.exists():
        raise CLIError(f"{path}: no such file")
    try:
        with path.open(newline="", encoding="utf-8-sig") as f:
            rows = [r for r in csv.reader(f) if r and any(c.strip() for c in r)]
    except (UnicodeDecodeError, csv.Error) as e:
        raise CLIError(f"{path}: not a UTF-8 text CSV file ({type(e).__name__})") from None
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
    """SolverOptions from the objective flags, validated; the notes on stderr print once per command."""
    from reach_jax.energy import EnergyOptions
    from reach_jax.solver import SolverOptions

    if not np.isfinite(args.payload) or args.payload < 0:
        raise CLIError(f"--payload must be a finite mass ≥ 0 kg, got {args.payload:g}")
    if not np.isfinite(args.energy_weight) or args.energy_weight < 0:
        raise CLIError(f"--energy-weight must be a finite number ≥ 0, got {args.energy_weight:g}")
    if args.refine not in ("auto", "off") and args.objective != "displacement":
        raise CLIError(f"--refine {args.refine} needs --objective displacement, not {args.objective}")
    if args.objective == "displacement" and args.payload:
        note("--payload only changes the posture with --objective energy or weighted")
    if args.energy_measure == "signed" and args.objective == "energy":
        note("signed work is the change of potential energy; minimising it lowers the pelvis as far as the bounds "
              "allow")  # fmt: skip
    energy = EnergyOptions(measure=args.energy_measure)
    return SolverOptions(objective=args.objective, energy_weight=args.energy_weight, energy=energy)


def _theta0(args) -> np.ndarray:
    """Θ0 from ``--theta0 H PITCH YAW`` (m, degrees, degrees), in m and radians."""
    return np.array([args.theta0[0], math.radians(args.theta0[1]), math.radians(args.theta0[2])])


def _energies(targets, sol, args, robot, options) -> np.ndarray:
    """Exact energy (J, or N²·s for "squared") of each selected posture under the chosen measure and payload."""

    import jax.numpy as jnp

    from reach_jax.posture import energies_of_postures

    opts = dataclasses.replace(options.energy, smoothing=0.0)
    dt = np.asarray(sol.theta).dtype
    theta = np.where(np.isfinite(sol.theta), sol.theta, 0.0)
    to = functools.partial(jnp.asarray, dtype=dt)
    e = np.asarray(
        energies_of_postures(
            to(theta), to(targets), to(_theta0(args)), to(args.payload), robot.astype(dt), args.hand, opts
        )
    )
    return np.where(np.all(np.isfinite(sol.theta), axis=-1), e, np.nan)


def _select(args, targets, options):
    """Run select_postures; return (solution as NumPy, robot, elapsed seconds)."""
    import jax

    if args.float64:
        jax.config.update("jax_enable_x64", True)
    import reach_jax as rj

    rj.robot.check_hand(args.hand)
    robot = rj.drc_hubo()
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
        reach=args.reach,
        refine=args.refine,
    )
    t0 = time.perf_counter()
    sol = rj.select_postures(targets.astype(dtype), args.mm, **kw, progress=True)
    sol = jax.tree_util.tree_map(np.asarray, sol)
    return sol, robot, time.perf_counter() - t0


def _solve(args) -> int:
    """Exit status 0 when every target got a valid posture, 1 when some did not (the summary says which)."""
    import reach_jax as rj

    targets = np.array([args.target]) if args.target is not None else _read_targets(args.targets)
    options = _options(args)
    sol, robot, elapsed = _select(args, targets, options)
    n = targets.shape[0]
    energy = _energies(targets, sol, args, robot, options)
    records = [_record(targets[i], sol, i, args, energy[i]) for i in range(n)]
    if args.out is not None:
        _write_csv(args.out, records)
    failed = [i for i, r in enumerate(records) if not r["ok"]]
    if args.json:
        print_json(records[0] if n == 1 and args.targets is None else records)
    elif args.target is not None and args.out is None:
        print(_pretty(records[0], robot))
    else:
        counts = rj.Status.counts(sol.status)
        print(f"{plural(n, 'target')} in {elapsed:.2f} s: " + ", ".join(f"{k} {v}" for k, v in counts.items()))
        if args.out is not None:
            print(f"wrote {args.out}")
    if failed:
        rows = ", ".join(str(i + 1) for i in failed[:20]) + (", …" if len(failed) > 20 else "")
        where = "the target" if n == 1 else f"{plural(len(failed), 'target')} of {n} (rows {rows})"
        print(f"reach-jax: {where}: no valid posture (see status)", file=sys.stderr)
    return 1 if failed else 0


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
        "refine": args.refine,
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
    import reach_jax as rj

    th = r["theta"]
    deg = [None if v is None else math.degrees(v) for v in th[1:]]
    lines = [
        f"target          {r['target_m'][0]:+.3f} {r['target_m'][1]:+.3f} {r['target_m'][2]:+.3f} m   "
        f"({r['hand']} hand, desired manipulability {r['mm_des']:.4f})",
        f"status          {r['status']}: {rj.Status[r['status']].meaning}",
    ]
    if r["ok"]:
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
    """Exit status 1 when the target has no valid posture (no motion, no plot)."""
    import reach_jax as rj
    from reach_jax.motion import MotionOptions, reaching_motions

    if args.samples < 2:
        raise CLIError(f"--samples must be ≥ 2, got {args.samples}")
    if not (np.isfinite(args.duration) and args.duration > 0):
        raise CLIError(f"--duration must be > 0 s, got {args.duration:g}")
    target = np.array([args.target])
    sol, robot, _ = _select(args, target, _options(args))
    status = rj.Status(int(sol.status[0]))
    th0 = _theta0(args).astype(np.asarray(sol.theta).dtype)

    def motion(samples):
        opts = MotionOptions(samples=samples, duration=args.duration)
        m = reaching_motions(sol, theta0=th0, robot=robot, hand=args.hand, options=opts)
        return {k: np.asarray(v)[0] for k, v in vars(m).items()}

    def f(x):
        return [None if not np.isfinite(v) else round(float(v), 6) for v in np.atleast_1d(x)]

    out = {"target_m": [float(v) for v in args.target], "status": status.name, "ok": bool(rj.Status.is_ok(status))}
    if out["ok"]:
        m = motion(args.samples)
        out["duration_s"] = f(m["duration"])[0]
        out["stretched"] = bool(m["stretched"])
        out["timeline"] = [
            {
                "t_s": f(m["t"][k])[0],
                "theta": f(m["theta"][k]),
                "q_arm_rad": f(m["q_arm"][k]),
                "mm": f(m["mm"][k])[0],
                "hand_m": f(m["hand"][k]),
            }  # fmt: skip
            for k in range(args.samples)
        ]
        if args.plot is not None:  # dense, whatever --samples is: a coarse polyline hides near-singular dips
            from reach_jax.plotting import plot_motion

            plot_motion(args.plot, motion(PLOT_SAMPLES), m)
            out["plot"] = str(args.plot)
    if args.json:
        print_json(out)
    else:
        print(f"target {args.target[0]:+.3f} {args.target[1]:+.3f} {args.target[2]:+.3f} m: {status.name}"
              + ("" if out["ok"] else f" ({status.meaning})"))  # fmt: skip
        if out["ok"]:
            note = " (stretched to respect the speed limits)" if out["stretched"] else ""
            print(f"sinusoidal reaching motion over {out['duration_s']:.2f} s{note}")
            print("   t (s)   θ1 (m)  θ2 (°)  θ3 (°)     MM    hand x, y, z (m)")
            for row in out["timeline"]:
                th, h = row["theta"], row["hand_m"]
                print(f"  {row['t_s']:6.2f}  {th[0]:+.3f}  {math.degrees(th[1]):+6.1f}  {math.degrees(th[2]):+6.1f}  "
                      f"{row['mm']:.4f}   {h[0]:+.3f} {h[1]:+.3f} {h[2]:+.3f}")  # fmt: skip
            if args.plot is not None:
                print(f"wrote {args.plot}")
    if not out["ok"]:
        extra = " and no plot was written" if args.plot is not None else ""
        print(f"reach-jax: the target has no valid posture ({status.name}){extra}", file=sys.stderr)
        return 1
    return 0


PLOT_SAMPLES = 401


# ----------------------------------------------------------------------------- table, bench


def _table(args) -> int:
    import reach_jax as rj

    robot = rj.drc_hubo()
    t0 = time.perf_counter()
    table = rj.build_table(robot, args.hand) if args.rebuild else rj.reach_table(robot, args.hand)
    el = time.perf_counter() - t0
    written = rj.save_table(table, args.out) if args.out is not None else None
    info = {
        "hand": args.hand,
        "distances_m": [float(table.distances[0]), float(table.distances[-1]), int(table.distances.size)],
        "angles_deg": [float(np.rad2deg(table.angles[0])), float(np.rad2deg(table.angles[-1])), int(table.angles.size)],
        "cells": int(table.mm.size),
        "reachable_fraction": float(np.mean(np.asarray(table.mm) > 0)),
        "mm_max": table.mm_max,
        "seconds": el,
        "cache_dir": str(rj.table.cache_dir()),
        "out": None if written is None else str(written),
    }
    if args.json:
        print_json(info)
    else:
        print(
            f"reach table ({args.hand} hand): {info['cells']} cells, distances {info['distances_m'][0]:.2f}–"
            f"{info['distances_m'][1]:.2f} m, orientations ±{info['angles_deg'][1]:.0f}° on x, y, z; "
            f"{info['reachable_fraction']:.0%} reachable, max manipulability {info['mm_max']:.4f}; {el:.1f} s"
        )
        if written is not None:
            print(f"wrote {written}")
    return 0


def _bench(args) -> int:
    import jax

    if args.device == "cpu":
        jax.config.update("jax_platforms", "cpu")  # before any backend starts: the GPU stays untouched
    elif args.device == "gpu":
        try:
            jax.devices("gpu")
        except RuntimeError as e:
            raise CLIError(f"--device gpu: JAX finds no GPU here ({e})") from None
        if jax.default_backend() != "gpu":
            raise CLIError(f"--device gpu: JAX's default backend is {jax.default_backend()!r}, not the GPU")
    if args.dtype == "float64":
        jax.config.update("jax_enable_x64", True)
    from reach_jax.bench import suite

    log = print if args.output == "text" else (lambda *a: print(*a, file=sys.stderr))
    for name in ("repeat", "slsqp", "least_squares", "brute_batch", "steps", "train", "energy_targets", "chunk"):
        v = getattr(args, name)
        if v is not None and v < (1 if name in ("repeat", "steps", "train", "energy_targets", "chunk") else 0):
            raise CLIError(f"--{name.replace('_', '-')} {v}: too small")
    if any(b < 1 for b in (args.batch or []) + (args.rollout_batch or [])):
        raise CLIError("--batch: batch sizes must be positive")
    if args.duration is not None and not args.duration > 0:
        raise CLIError(f"--duration {args.duration}: must be positive")
    if args.devices is not None:
        return _bench_devices(args, log)
    whats = suite.BENCHMARKS if args.what == "all" else (args.what,)
    results = {}
    for what in whats:
        if len(whats) > 1:
            log(f"== bench {what}{' (quick)' if args.quick else ''}")
        results[what] = suite.run(what, quick=args.quick, dtype=args.dtype, repeat=args.repeat,
                                  batches=_batches_for(what, args), log=log, **_bench_kw(what, args))  # fmt: skip
        if args.output == "text":
            env = results[what]["env"]
            log("  " + ", ".join(f"{k} {env[k]}" for k in ("device", "jax", "mujoco", "date") if k in env))
    problems = [p for what, r in results.items() for p in suite.check(what, r)]
    if args.plot is not None and args.what != "energy":
        from reach_jax.plotting import plot_scaling

        plot_scaling({"": results}, args.plot)
        log(f"wrote {args.plot}")
    return _bench_report(args, results, problems, log)


def _bench_report(args, results: dict, problems: list, log) -> int:
    """Save (``--save``) and print (``--output json``) the results with the command, without local paths;
    report the failed checks; exit status 1 if any."""
    argv = [pathlib.Path(a).name if pathlib.Path(a).is_absolute() else a for a in sys.argv[1:]]  # no local paths
    out = {"command": "reach-jax " + " ".join(argv) if argv else None, "results": results, "problems": problems}
    if args.save is not None:
        args.save.write_text(json.dumps(finite_or_none(out), indent=2, allow_nan=False))
        log(f"wrote {args.save}")
    if args.output == "json":
        print_json(out)
    for p in problems:
        print(f"reach-jax bench: check failed: {p}", file=sys.stderr)
    return 1 if problems else 0


def _bench_devices(args, log) -> int:
    import jax

    from reach_jax.bench import scaling

    if args.what not in ("posture", "rollout"):
        raise CLIError(f"--devices: only posture and rollout are sharded, not {args.what!r}")
    n = len(jax.local_devices())
    if args.devices != "all" and not (args.devices.isdigit() and 1 <= int(args.devices) <= n):
        raise CLIError(f"--devices {args.devices}: expected 'all' or a count from 1 to {n} (local devices)")
    top = n if args.devices == "all" else int(args.devices)
    batch = (args.batch or [1_000_000 if args.what == "posture" else 1024])[0]
    log(f"== bench {args.what} over 1..{top} of {n} local device(s), batch {batch}")
    res = scaling.bench_devices(args.what, batch, repeat=args.repeat or 3, counts=scaling.device_counts(top),
                                duration=args.duration or 0.1, dtype=args.dtype, log=log)  # fmt: skip
    for r in res["rows"]:
        log(f"  {r['devices']:>3} device(s)  {r['per_s']:.3g} {r['unit']}  efficiency {r['efficiency']:.2f}")
    return _bench_report(args, {f"{args.what}-devices": res}, scaling.check(res), log)


def _batches_for(what: str, args):
    if what == "rollout" and args.rollout_batch:
        return tuple(args.rollout_batch)
    return tuple(args.batch) if args.batch and what in ("posture", "full", "rollout") else None


def _bench_kw(what: str, args) -> dict:
    """The benchmark-specific options the user gave (None: the benchmark's default)."""
    kw = {}
    if what == "view" and args.robot is not None:
        kw["robot"] = args.robot
    if what == "posture":
        from reach_jax.bench.posture import PeerPlan

        plan = PeerPlan.quick() if args.quick else PeerPlan()
        over = {"slsqp": args.slsqp, "least_squares": args.least_squares, "brute_batch": args.brute_batch,
                "optimistix": _tuple(args.optimistix_batch), "naive": _tuple(args.naive_batch),
                "brute_densities": _tuple(args.brute_density)}  # fmt: skip
        kw["plan"] = dataclasses.replace(plan, **{k: v for k, v in over.items() if v is not None})
    if what in ("posture", "full"):
        kw["floor"] = not args.no_floor
    if what == "rollout":
        if args.duration is not None:
            kw["duration"] = args.duration
        if args.chunk is not None:
            kw["chunk"] = args.chunk
    if what == "tune":
        for k in ("duration", "steps", "train"):
            if getattr(args, k) is not None:
                kw[k] = getattr(args, k)
    if what == "energy":
        if args.energy_targets is not None:
            kw["n"] = args.energy_targets
        if args.plot is not None:
            kw["plot"] = args.plot
    return kw


def _tuple(x):
    return None if x is None else tuple(x)


def _check_outputs(args) -> None:
    """Every output file named on the command line must be writable, checked before any work starts."""
    for name in OUTPUT_OPTIONS:
        path = getattr(args, name, None)
        if path is None:
            continue
        flag = "--" + name
        parent = path.parent if str(path.parent) else pathlib.Path(".")
        if path.is_dir():
            raise CLIError(f"{flag} {path}: is a folder; give a file name")
        if not parent.is_dir():
            raise CLIError(f"{flag} {path}: folder {parent} does not exist")
        if not os.access(parent, os.W_OK) or (path.exists() and not os.access(path, os.W_OK)):
            raise CLIError(f"{flag} {path}: not writable")


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("reach_jax")
    except PackageNotFoundError:
        return "unknown"


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    try:
        _check_outputs(args)
        if args.cmd != "bench":  # bench measures compile times: it must compile, not load
            from reach_jax._util.cache import enable_compilation_cache

            enable_compilation_cache()  # a second call skips the compile (and, for balance, the tracing: ~5 s)
        from reach_jax import _cli_balance as cb
        from reach_jax import _cli_humanoid as ch
        from reach_jax import _cli_view as cv

        handlers = {"solve": _solve, "motion": _motion, "table": _table, "bench": _bench, "balance": cb.balance,
                    "tune": cb.tune, "identify": cb.identify, "humanoid": ch.humanoid_cmd,
                    "remove-obstacle": ch.remove_cmd, "view": cv.view}  # fmt: skip
        return handlers[args.cmd](args)
    except ReachJaxError as e:
        print(f"reach-jax: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:  # a file the checks above could not foresee (disk full, removed meanwhile)
        print(f"reach-jax: error: {e.filename or ''}: {e.strerror or e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
