"""``reach-jax balance | tune | identify``: the cooperative balancing controller from the command line."""

from __future__ import annotations

import json
import pathlib
import sys


def add_parsers(sub) -> None:
    b = sub.add_parser("balance", help="roll out a disturbance scenario with the balance controller (MJX)")
    b.add_argument("--scenario", default="lift", help="push, collision, lift, release or lift-release")
    b.add_argument("--mass", type=float, default=5.0, help="payload for lift/release, kg (default 5)")
    b.add_argument("--force", type=float, default=60.0, help="push/collision force at the hand, N (default 60)")
    b.add_argument("--duration", type=float, default=5.0, help="seconds simulated (default 5)")
    b.add_argument("--controller", default="paper", help="paper, lqr or open-loop (ignored with --gains)")
    b.add_argument("--gains", type=pathlib.Path, help="gains JSON written by `reach-jax tune --out`")
    b.add_argument("--noise", type=float, default=0.0, help="ZMP sensor noise (std, m)")
    b.add_argument("--plot", type=pathlib.Path, help="save the ZMP, COM reference and hand force to this image")
    b.add_argument("--json", action="store_true", help="print JSON")

    t = sub.add_parser("tune", help="tune the balance gains by gradient through the MJX rollout (optax adam)")
    t.add_argument("--steps", type=int, default=20, help="adam steps (default 20)")
    t.add_argument("--out", type=pathlib.Path, help="write the tuned gains to this JSON file")
    t.add_argument("--train", type=int, default=6, help="training scenarios (random, default 6)")
    t.add_argument("--heldout", type=int, default=16, help="held-out scenarios (random, default 16)")
    t.add_argument("--duration", type=float, default=1.0, help="training horizon, s (default 1)")
    t.add_argument("--eval-duration", type=float, default=3.0, help="held-out horizon, s (default 3)")
    t.add_argument("--lr", type=float, default=0.03, help="adam learning rate on the log-parameters")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--json", action="store_true", help="print JSON")

    i = sub.add_parser("identify", help="identify a, ω_n, ξ (eq. 3.4) from a frequency sweep of the MJX model")
    i.add_argument("--duration", type=float, default=20.0, help="sweep length, s (default 20)")
    i.add_argument("--f0", type=float, default=0.2, help="start frequency, Hz")
    i.add_argument("--f1", type=float, default=4.0, help="end frequency, Hz")
    i.add_argument("--amplitude", type=float, default=0.002, help="COM reference amplitude, m")
    i.add_argument("--json", action="store_true", help="print JSON")


def _controller(args, sim):
    from reach_jax.balance import tune as T
    from reach_jax.errors import UnknownNameError

    if args.gains is not None:
        if not args.gains.is_file():
            from reach_jax.errors import InvalidParameterError

            raise InvalidParameterError(f"gains file {args.gains} does not exist")
        return "file:" + args.gains.name, T.gains_from_json(args.gains.read_text(), sim)
    names = {"paper": "paper", "lqr": "lqr", "open-loop": "open loop"}
    if args.controller not in names:
        raise UnknownNameError(f"unknown controller {args.controller!r}: expected one of {tuple(names)}")
    name = names[args.controller]
    return args.controller, T.baseline_controllers(sim, names=(name,))[name]


def balance(args) -> int:
    import dataclasses

    import numpy as np

    from reach_jax.balance import metrics, model, rollout, scenario
    from reach_jax.errors import InvalidParameterError

    if not (args.noise >= 0 and np.isfinite(args.noise)):
        raise InvalidParameterError(f"--noise {args.noise} must be a non-negative number")
    if not (0 < args.mass <= 50):
        raise InvalidParameterError(f"--mass {args.mass} kg must be in (0, 50]")
    sim = model.make_sim()
    name, ctrl = _controller(args, sim)
    s = scenario.preset(args.scenario, mass=args.mass, force=args.force)
    s = dataclasses.replace(s, noise_std=np.float32(args.noise))
    traj = rollout.rollout(sim, ctrl, s, args.duration)
    out = metrics.as_dict(metrics.outcome(traj, rollout.canonical_scenarios(s, traj.zmp.dtype), sim.spec))
    out = {"scenario": args.scenario, "mass_kg": args.mass, "controller": name, "duration_s": args.duration, **out}
    if args.plot:
        _plot_balance(traj, sim, args.plot, f"{args.scenario} ({name})")
        out["plot"] = str(args.plot)
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        for k, v in out.items():
            print(f"{k:>22}: {v:.4g}" if isinstance(v, float) else f"{k:>22}: {v}")
    return 0


def _plot_balance(traj, sim, path, title) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    t = np.asarray(traj.t)
    x0, x1, _, _ = sim.spec.support_polygon()
    fig, ax = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for i, lab in enumerate(("x (sagittal)", "y (lateral)")):
        ax[0].plot(t, 1e3 * np.asarray(traj.zmp[:, i]), label=f"ZMP {lab}")
    ax[0].axhline(1e3 * x1, color="k", lw=0.5, ls="--")
    ax[0].axhline(1e3 * x0, color="k", lw=0.5, ls="--", label="sole edges (x)")
    ax[0].set_ylabel("ZMP (mm)")
    ax[0].legend(fontsize=8)
    ax[1].plot(t, 1e3 * np.asarray(traj.u))
    ax[1].set_ylabel("COM reference u (mm)")
    ax[1].legend(["x", "y"], fontsize=8)
    ax[2].plot(t, np.asarray(traj.force))
    ax[2].set_ylabel("hand force (N)")
    ax[2].legend(["x", "y", "z"], fontsize=8)
    ax[2].set_xlabel("time (s)")
    ax[0].set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def tune(args) -> int:
    import jax

    from reach_jax.balance import model, scenario
    from reach_jax.balance import tune as T
    from reach_jax.errors import InvalidParameterError

    if args.train < 1 or args.heldout < 1:
        raise InvalidParameterError("--train and --heldout must be at least 1")
    sim = model.make_sim()
    k_train, k_test = jax.random.split(jax.random.key(args.seed))
    train = scenario.random_scenarios(k_train, args.train, args.duration)
    test = scenario.random_scenarios(k_test, args.heldout, args.eval_duration)
    log = (lambda *a: print(*a, file=sys.stderr)) if args.json else print
    log(f"tuning on {args.train} scenarios of {args.duration} s ({args.steps} adam steps; compiling first) ...")
    res = T.tune(sim, train, steps=args.steps, duration=args.duration, lr=args.lr, progress=True)
    log(f"compile {res.compile_seconds:.1f} s, {len(res.history)} steps in {res.seconds:.1f} s; "
        f"train loss {res.history[0]:.4g} -> {res.history.min():.4g}")  # fmt: skip
    ctrls = T.baseline_controllers(sim)
    ctrls["tuned"] = res.controller
    table = T.compare(sim, ctrls, test, args.eval_duration)
    if args.out:
        args.out.write_text(T.gains_to_json(res.controller, res.design, train_loss=res.history.tolist()))
    out = {"steps": len(res.history), "compile_s": res.compile_seconds, "tune_s": res.seconds,
           "train_loss": res.history.tolist(), "heldout": table,
           "out": str(args.out) if args.out else None}  # fmt: skip
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        cols = ("loss", "peak_zmp_m", "rms_zmp_m", "final_zmp_m", "settled", "inside_support", "foot_lifted")
        print(f"held-out ({args.heldout} scenarios, {args.eval_duration} s):")
        print(f"{'controller':>10} " + " ".join(f"{c:>14}" for c in cols))
        for name, row in table.items():
            print(f"{name:>10} " + " ".join(f"{row[c]:>14.4g}" for c in cols))
        if args.out:
            print(f"gains written to {args.out}")
    return 0


def identify(args) -> int:
    from reach_jax.balance import model, plant, sysid

    sim = model.make_sim()
    res = sysid.identify(sim, duration=args.duration, f0=args.f0, f1=args.f1, amplitude=args.amplitude)
    truth = dict(zip(("a", "wn", "xi"), (float(v) for v in plant.identified_fit(sim.spec.plant(0)))))
    paper = dict(zip(("a", "wn", "xi"), plant.PAPER_FIT))
    out = {"identified": [r.as_dict() for r in res], "model": truth, "paper": paper}
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print(f"{'plane':>9} {'a':>9} {'ω_n':>9} {'ξ':>9} {'√(g/l)':>9}")
        for r in res:
            print(f"{r.plane:>9} {r.a:>9.4f} {r.wn:>9.4f} {r.xi:>9.5f} {r.zero:>9.4f}")
        print(f"{'paper':>9} {plant.PAPER_FIT[0]:>9.4f} {plant.PAPER_FIT[1]:>9.4f} {plant.PAPER_FIT[2]:>9.5f}")
    return 0
