"""``reach-jax humanoid | remove-obstacle``: Menagerie robots from the command line."""

from __future__ import annotations

import pathlib
import sys

import numpy as np

from reach_jax._cli_common import print_json
from reach_jax.errors import ReachJaxError

CONTROLLERS = ("open-loop", "pi", "damping", "paper")
"""``reach_jax.humanoid.removal.CONTROLLERS``, spelled out so that building the parser imports no JAX."""
PLACES = ("search", "fixed")
"""``reach_jax.humanoid.sim.PLACES``, spelled out for the same reason."""


def add_parsers(sub) -> None:
    h = sub.add_parser("humanoid", help="select and pose a whole-body reaching posture on a Menagerie robot")
    h.add_argument("--robot", choices=("g1", "apollo"), default="g1", help="Menagerie robot (default g1)")
    h.add_argument("--target", nargs=3, type=float, metavar=("X", "Y", "Z"), required=True,
                   help="reaching point (m), origin on the floor below the pelvis")  # fmt: skip
    h.add_argument("--mm", type=float, help="desired manipulability (default: 70 %% of the reach table's best)")
    h.add_argument("--hand", choices=("right", "left"), default="right", help="which arm (default right)")
    h.add_argument("--render", type=pathlib.Path, help="save a picture of the posture (PNG)")
    h.add_argument("--json", action="store_true", help="print the result as JSON")

    r = sub.add_parser("remove-obstacle", help="reach, grasp, lift, carry aside and release a box in MJX (§4)")
    r.add_argument("--robot", choices=("g1", "apollo"), default="g1", help="Menagerie robot (default g1)")
    r.add_argument("--at", nargs=2, type=float, metavar=("X", "Y"), required=True, help="box position on the floor (m)")
    r.add_argument("--mass", type=float, default=3.0, help="box mass (kg), default 3")
    r.add_argument("--hand", choices=("right", "left"), default="right", help="which arm (default right)")
    r.add_argument("--segment", type=float, default=1.5, help="seconds per motion segment (default 1.5)")
    r.add_argument("--place", choices=PLACES, default=PLACES[0],
                   help="where the box is set down: chosen by the posture query (default) or 25 cm aside")  # fmt: skip
    r.add_argument("--controller", choices=CONTROLLERS, default="paper",
                   help="balance correction (default paper: the damping loop and PI of Fig. 10 on the "
                        "identified plant; open-loop: the key postures' feedforward only)")  # fmt: skip
    r.add_argument("--frame", type=pathlib.Path, help="save one simulated frame, at the lift (PNG)")
    r.add_argument("--video", type=pathlib.Path, help="save the sequence as MP4 (or GIF)")
    r.add_argument("--plot", type=pathlib.Path, help="save ZMP, margin and box height over time (PNG)")
    r.add_argument("--replay", type=pathlib.Path, help="save the run to play back in `reach-jax view --play` (.npz)")
    r.add_argument("--json", action="store_true", help="print the result as JSON")


def _robot(name: str):
    from reach_jax import humanoid

    return humanoid.PRESETS[name]()


def _gl(path) -> None:
    if path is not None:
        from reach_jax.humanoid.render import ensure_gl

        ensure_gl()  # before mujoco is imported: picks MUJOCO_GL


def humanoid_cmd(args) -> int:
    _gl(args.render)
    import reach_jax as rj
    from reach_jax.humanoid import whole_body as wb

    robot = _robot(args.robot)
    table = rj.reach_table(robot, args.hand, progress=sys.stderr.isatty())
    mm = args.mm if args.mm is not None else 0.7 * float(np.max(np.asarray(table.mm)))
    target = np.asarray([args.target], np.float32)
    sol = rj.select_postures(target, mm, robot, args.hand, table=table)
    status = rj.Status(int(sol.status[0]))
    out = {"robot": robot.name, "target_m": list(args.target), "mm_des": mm, "status": status.name}
    if not rj.Status.is_ok(status):  # no posture to pose, render or verify
        if args.json:
            print_json(out)
        else:
            print(f"{robot.name}: target {args.target} m, status {status.name}: {status.meaning}")
        print(f"reach-jax: no valid posture for the target ({status.name})", file=sys.stderr)
        return 1
    post = wb.whole_body_posture(robot, sol.theta, sol.q_arm, target, args.hand)
    v = wb.verify(robot, post.qpos, target, args.hand)
    out |= {
        "theta": [float(x) for x in np.asarray(sol.theta[0])],
        "mm_selected": float(sol.mm[0]),
        "mujoco": {k: float(getattr(v, k)[0]) for k in ("hand_error", "mm", "foot_drift", "foot_tilt", "com_margin")},
        "qpos": [float(x) for x in np.asarray(post.qpos[0])],
    }
    if args.render is not None:
        from reach_jax.humanoid import render
        from reach_jax.humanoid.rig import rig

        rg = rig(robot)
        img = render.render_frame(rg.m, np.asarray(post.qpos[0], np.float64),
                                  markers=[(rg.to_world(target[0]), 0.03, (1.0, 0.1, 0.1, 1.0))])  # fmt: skip
        out["render"] = str(render.save_png(args.render, img))
    if args.json:
        print_json(out)
    else:
        t = out["theta"]
        mj = out["mujoco"]
        print(f"{robot.name}: target {args.target} m, status {out['status']}")
        print(f"  pelvis: height {t[0]:+.3f} m, pitch {np.degrees(t[1]):+.1f} deg, yaw {np.degrees(t[2]):+.1f} deg")
        print(f"  MuJoCo check: hand error {mj['hand_error'] * 1e3:.1f} mm, MM {mj['mm']:.4f} (asked {mm:.4f}), "
              f"foot drift {mj['foot_drift'] * 1e3:.1f} mm, COM margin {mj['com_margin'] * 1e3:.0f} mm")  # fmt: skip
        if "render" in out:
            print(f"  picture: {out['render']}")
    return 0


def remove_cmd(args) -> int:
    _gl(args.video or args.frame)
    import dataclasses

    from reach_jax.humanoid import removal
    from reach_jax.humanoid import sim as hsim
    from reach_jax.plotting import plot_removal

    if not (np.isfinite(args.mass) and args.mass > 0 and np.isfinite(args.segment) and args.segment > 0):
        raise ReachJaxError(f"--mass ({args.mass:g} kg) and --segment ({args.segment:g} s) must be > 0")
    robot = _robot(args.robot)
    opts = dataclasses.replace(hsim.RemovalOptions(), segment=args.segment, place=args.place)
    sim = hsim.make_sim(robot, args.hand, opts)
    balance = removal.named_controller(sim, args.controller)
    res = removal.remove_obstacles(robot, [args.at], [args.mass], args.hand, opts, sim=sim, balance=balance)
    out = {
        "robot": robot.name,
        "at_m": list(args.at),
        "mass_kg": args.mass,
        "controller": args.controller,
        "success": bool(res.success[0]),
        "outcome": str(removal.failure_class(res)[0]),
        "place": args.place,
        "fell": bool(res.fell[0]),
        "diverged": bool(res.diverged[0]),
        "box_final_m": [float(x) for x in res.box_final[0]],
        "box_lifted_m": float(res.lifted[0]),
        "peak_zmp_margin_m": float(res.peak_zmp_margin[0]),
        "max_foot_lift_m": float(res.max_foot_lift[0]),
        "max_slip_m": float(res.max_slip[0]),
        "key_status": res.keys.status[0].tolist(),
    }
    if args.plot is not None:
        out["plot"] = str(plot_removal(res, args.plot))
    if args.frame is not None:
        t_lift = opts.settle + 3.0 * opts.segment
        out["frame"] = str(removal.save_frame(res, args.frame, t_lift))
    if args.video is not None:
        out["video"] = str(removal.save_video(res, args.video))
    if args.replay is not None:
        from reach_jax.humanoid import replay

        out["replay"] = str(replay.save_replay(args.replay, replay.from_result(res, 0, args.mass)))
    if args.json:
        print_json(out)
    else:
        verdict = (
            "removed"
            if out["success"]
            else ("DIVERGED" if out["diverged"] else "FELL" if out["fell"] else "NOT removed")
        )
        print(f"{robot.name}: {args.mass:g} kg box at {args.at} m: {verdict}")
        print(f"  box ends at {np.round(out['box_final_m'], 3).tolist()} m, lifted {out['box_lifted_m'] * 100:.1f} cm")
        print(f"  peak ZMP margin {out['peak_zmp_margin_m'] * 1e3:.0f} mm, foot lift "
              f"{out['max_foot_lift_m'] * 1e3:.1f} mm, slip {out['max_slip_m'] * 1e3:.1f} mm")  # fmt: skip
    return 0 if out["success"] else 1
