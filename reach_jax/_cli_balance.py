"""``reach-jax balance | tune | identify``: the cooperative balancing controller from the command line."""

from __future__ import annotations

import hashlib
import math
import pathlib
import sys

from reach_jax._cli_common import note, print_json
from reach_jax.errors import InvalidParameterError

SCENARIOS = ("push", "collision", "lift", "release", "lift-release", "fig15")
"""``reach_jax.balance.scenario.PRESETS``, spelled out so that building the parser imports no JAX."""
CONTROLLERS = ("paper", "lqr", "open-loop")
"""``reach_jax.balance.tune.BASELINES``, spelled out so that building the parser imports no JAX."""
MC_CONTROLLERS = ("open-loop", "pi", "damping", "paper", "lqr")
"""What ``--monte-carlo`` compares: ``reach_jax.balance.presets.CONTROLLERS``, spelled out likewise."""
MAX_LANES = 10_000_000
MAX_DURATION = 3600.0
"""Longest simulated horizon accepted (s): 9·10⁵ control ticks."""


def add_parsers(sub) -> None:
    b = sub.add_parser("balance", help="roll out a disturbance scenario with the balance controller (MJX)",
                       description="Exit status 1 when the simulation diverged (printed first).")  # fmt: skip
    b.add_argument("--scenario", choices=SCENARIOS, default="lift", help="disturbance (default lift)")
    b.add_argument("--mass", type=float, default=5.0, help="payload for lift/release, kg (default 5)")
    b.add_argument("--force", type=float, default=60.0, help="push/collision force at the hand, N (default 60)")
    b.add_argument("--duration", type=float, help="seconds simulated (default 5; 45 for fig15, the paper's timeline)")
    b.add_argument("--controller", choices=CONTROLLERS, default="paper",
                   help="baseline controller (default paper; ignored with --gains)")  # fmt: skip
    b.add_argument("--gains", type=pathlib.Path, help="gains JSON written by `reach-jax tune --out`")
    b.add_argument("--noise", type=float, help="ZMP sensor noise (std, m; default 0, 0.002 with --monte-carlo)")
    b.add_argument("--plot", type=pathlib.Path, help="save the ZMP, COM reference and hand force to this image "
                   "(--monte-carlo: the distribution of support margins per controller)")  # fmt: skip
    b.add_argument("--json", action="store_true", help="print JSON")
    b.add_argument("--monte-carlo", type=int, metavar="N",
                   help="instead of one scenario: N random pushes, collisions, lifts and releases on plants "
                        "whose m, K, b are off by up to --spread, for every controller (and --gains)")  # fmt: skip
    b.add_argument("--spread", type=float, default=0.3, help="--monte-carlo: plant factors in 1 ± spread (default 0.3)")
    b.add_argument("--seed", type=int, default=0, help="--monte-carlo: seed of the scenarios and plants")

    t = sub.add_parser("tune", help="tune the balance gains by gradient through the MJX rollout (optax adam)")
    t.add_argument("--steps", type=int, default=20, help="adam steps, at least 1 (default 20)")
    t.add_argument("--out", type=pathlib.Path, help="write the tuned gains to this JSON file")
    t.add_argument("--train", type=int, default=6, help="training scenarios (random, default 6)")
    t.add_argument("--heldout", type=int, default=16, help="held-out scenarios (random, default 16)")
    t.add_argument("--duration", type=float, default=1.0, help="training horizon, s (default 1)")
    t.add_argument("--eval-duration", type=float, default=3.0, help="held-out horizon, s (default 3)")
    t.add_argument("--lr", type=float, default=0.03, help="adam learning rate on the log-parameters, > 0")
    t.add_argument("--seed", type=int, default=0, help="seed of the random training and held-out scenarios")
    t.add_argument("--json", action="store_true", help="print JSON")

    i = sub.add_parser("identify", help="identify a, ω_n, ξ (eq. 3.4) from a frequency sweep of the MJX model")
    i.add_argument("--duration", type=float, default=20.0, help="sweep length, s (default 20)")
    i.add_argument("--f0", type=float, default=0.2, help="start frequency, Hz (0 < f0 < f1)")
    i.add_argument("--f1", type=float, default=4.0, help="end frequency, Hz (below a quarter of the physics rate)")
    i.add_argument("--amplitude", type=float, default=0.002, help="COM reference amplitude, m (> 0)")
    i.add_argument("--json", action="store_true", help="print JSON")


def _duration(flag: str, v: float) -> None:
    if not (math.isfinite(v) and 0 < v <= MAX_DURATION):
        raise InvalidParameterError(f"{flag} {v:g}: must be a number of seconds in (0, {MAX_DURATION:g}]")


def _positive(flag: str, v: float, what: str) -> None:
    if not (math.isfinite(v) and v > 0):
        raise InvalidParameterError(f"{flag} {v:g}: must be a finite number > 0 ({what})")


def _controller(args, sim):
    from reach_jax.balance import tune as T

    if args.gains is not None:
        if not args.gains.is_file():
            raise InvalidParameterError(f"gains file {args.gains} does not exist")
        return "file:" + args.gains.name, T.gains_from_json(args.gains.read_text(), sim)
    name = args.controller
    if name == "paper":  # one jitted program (a persistent-cache hit) instead of ~75 eager ones: 0.4 s, not 2 s
        import jax

        from reach_jax.balance.rollout import DECIMATION

        design = jax.jit(T.design_controller, static_argnums=(0, 2))
        return args.controller, design(sim, T.paper_design(sim), DECIMATION)
    return args.controller, T.baseline_controllers(sim, names=(name,))[name]


def simulate(sim, controller, s, duration: float):
    """One scenario's :class:`~reach_jax.balance.trace.Trace` and :class:`~reach_jax.balance.metrics.Outcome`.

    The rollout and its metrics run as one program, exported to disk (:func:`reach_jax._util.cache.exported_call`)
    so that a second call with the same model, horizon and dtypes skips the 10–15 s of tracing; the compile
    is then a hit of the persistent XLA cache. Validates like :func:`reach_jax.balance.rollout.rollout`.
    """
    import dataclasses
    from importlib.metadata import version

    import jax
    import jax.numpy as jnp
    import mujoco
    import numpy as np

    from reach_jax._util.cache import exported_call
    from reach_jax.balance import metrics, rollout
    from reach_jax.balance.controller import validate_gains
    from reach_jax.balance.trace import Trace

    dec = rollout.DECIMATION
    validate_gains(controller.gains, sim.dt * dec)
    n = rollout.n_ticks_for(sim, duration, dec)
    dtype = sim.mjx_model.opt.timestep.dtype
    controller = jax.tree.map(lambda x: jnp.asarray(np.asarray(x), dtype), controller)
    s = rollout.canonical_scenarios(s, dtype)
    fields = lambda o: {f.name: getattr(o, f.name) for f in dataclasses.fields(o) if getattr(o, f.name) is not None}  # noqa: E731

    def run(mx, c, sc):
        tr = rollout.rollout_one(sim, mx, c, sc, n, dec)
        return fields(tr), fields(metrics.outcome(tr, sc, sim.spec))

    # what the program closes over: the model (spec, mujoco), its rest state and indices, the horizon
    digest = lambda a: hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()  # noqa: E731
    key = repr((repr(sim.spec), mujoco.__version__, version("mujoco-mjx"), digest(sim.qpos0), digest(sim.qvel0),
                digest(sim.corner_z0), sim.body_id, sim.hand_site, sim.ft_sites, sim.ft_sensors, sim.corner_sites,
                n, dec))  # fmt: skip
    tr, out = exported_call("balance-simulate", run, (sim.mjx_model, controller, s), key)
    return Trace(**tr), metrics.Outcome(**out)


def balance(args) -> int:
    """Exit status 1 when the simulation diverged (non-finite state), after printing the outcome."""
    import dataclasses

    import numpy as np

    from reach_jax.balance import metrics, model, scenario

    if args.noise is None:
        args.noise = 0.002 if args.monte_carlo is not None else 0.0
    if not (math.isfinite(args.noise) and args.noise >= 0):
        raise InvalidParameterError(f"--noise {args.noise:g}: must be a finite ZMP noise std ≥ 0 m")
    if args.monte_carlo is not None:
        return monte_carlo(args)
    if not (0 < args.mass <= 50):
        raise InvalidParameterError(f"--mass {args.mass:g} kg must be in (0, 50]")
    if not math.isfinite(args.force):
        raise InvalidParameterError(f"--force {args.force:g}: must be a finite force in N")
    timeline = args.scenario == "fig15"
    if args.duration is None:
        args.duration = scenario.FIG15_DURATION if timeline else 5.0
    _duration("--duration", args.duration)
    sim = model.make_sim()
    name, ctrl = _controller(args, sim)
    s = scenario.preset(args.scenario, mass=args.mass, force=args.force)
    s = dataclasses.replace(s, noise_std=np.float32(args.noise))
    traj, o = simulate(sim, ctrl, s, args.duration)
    out = metrics.as_dict(o)
    out = {"scenario": args.scenario, "mass_kg": args.mass, "controller": name, "duration_s": args.duration, **out}
    events = [e for e in scenario.FIG15_EVENTS if e[1] < args.duration] if timeline else []
    if events:
        out["events"] = metrics.event_responses(traj.t, traj.zmp, events, args.duration)
    if args.plot:
        from reach_jax.plotting import plot_balance

        plot_balance(traj, sim, args.plot, f"{args.scenario} ({name})", events=events)
        out["plot"] = str(args.plot)
    if args.json:
        print_json(out)
    else:
        for k, v in out.items():
            if k != "events":
                print(f"{k:>22}: {v:.4g}" if isinstance(v, float) else f"{k:>22}: {v}")
        for e in out.get("events", []):
            back = "never" if math.isnan(e["settled_s"]) else f"after {e['settled_s']:.2f} s"
            print(f"{e['event']:>10} at {e['t_s']:4.1f} s: peak ZMP {1e3 * e['peak_m']:5.1f} mm after "
                  f"{e['t_peak_s']:.2f} s, back within 3 mm {back}, ends at {1e3 * e['final_m']:.2f} mm")  # fmt: skip
    if out["diverged"]:
        print("reach-jax: the simulation diverged (a non-finite state): no outcome is valid", file=sys.stderr)
        return 1
    return 0


def monte_carlo(args) -> int:
    """``reach-jax balance --monte-carlo N``: :func:`reach_jax.balance.robustness.monte_carlo` from the command line."""
    import jax

    from reach_jax.balance import model, presets, robustness
    from reach_jax.balance import tune as T
    from reach_jax.balance.rollout import controller_plant

    if not (1 <= args.monte_carlo <= MAX_LANES):
        raise InvalidParameterError(f"--monte-carlo {args.monte_carlo}: must be a number of lanes in [1, {MAX_LANES}]")
    if not (math.isfinite(args.spread) and 0 <= args.spread < 1):
        raise InvalidParameterError(f"--spread {args.spread:g}: must be in [0, 1) (plant factors 1 ± spread)")
    log = (lambda *a: print(*a, file=sys.stderr)) if args.json else print
    if args.scenario != "lift" or args.controller != "paper":
        note("--monte-carlo draws its own scenarios and runs every controller: --scenario/--controller are ignored")
    duration = 5.0 if args.duration is None else args.duration
    _duration("--duration", duration)
    sim = model.make_sim()
    pd = controller_plant(sim)
    design = T.paper_design(sim)
    log(f"tuning the 'robust' design over 256 plants with m, K, b in 1 ± {args.spread:g} ...")
    ctrls = {n: presets.named_controller(n, pd, design) for n in MC_CONTROLLERS if n != "lqr"}
    ctrls["lqr"] = T.lqr_controller(sim)
    # the paper's loop with its poles tuned by gradient to be stable over the plant box (other plants than the lanes')
    box = robustness.plant_box(jax.random.fold_in(jax.random.key(args.seed), 1), 256, args.spread)
    robust = robustness.robust_design(sim, box)[0]
    ctrls["robust"] = presets.named_controller("paper", pd, robust)
    if args.gains is not None:
        name, ctrls_file = _controller(args, sim)
        ctrls[name] = ctrls_file
    log(f"{args.monte_carlo} random scenarios of {duration:g} s on plants with m, K, b in 1 ± {args.spread:g}, "
        f"ZMP noise {args.noise:g} m; {len(ctrls)} controllers ...")  # fmt: skip
    mc = robustness.monte_carlo(sim, ctrls, args.monte_carlo, jax.random.key(args.seed), spread=args.spread,
                                duration=duration, noise_std=args.noise, progress=True)  # fmt: skip
    out = mc.summary()
    if args.plot is not None:
        from reach_jax.plotting import plot_monte_carlo

        plot_monte_carlo(mc, args.plot)
        out["plot"] = str(args.plot)
    if args.json:
        print_json(out)
        return 0
    print(f"{out['within_ankle_limit']} of {out['lanes']} lanes within the ankle strategy's limit; "
          f"{out['held_by_any']} held by some controller")  # fmt: skip
    cols = ("held", "held %", "fails beyond limit", "fails within", "misses another holds", "median margin mm")
    print(f"{'controller':>12} " + " ".join(f"{c:>20}" for c in cols))
    for name, r in out["controllers"].items():
        vals = (r["held"], 100 * r["held_share"], r["failures_beyond_limit"], r["failures_within_limit"],
                r["misses_held_by_another"], 1e3 * r["median_min_margin_m"])  # fmt: skip
        print(f"{name:>12} " + " ".join(f"{v:>20.4g}" for v in vals))
    if args.plot is not None:
        print(f"plot written to {args.plot}")
    return 0


def tune(args) -> int:
    import jax

    from reach_jax.balance import model, scenario
    from reach_jax.balance import tune as T

    if args.train < 1 or args.heldout < 1:
        raise InvalidParameterError("--train and --heldout must be at least 1")
    if args.steps < 1:
        raise InvalidParameterError(f"--steps {args.steps}: must be at least 1")
    _positive("--lr", args.lr, "adam's learning rate")
    _duration("--duration", args.duration)
    _duration("--eval-duration", args.eval_duration)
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
        print_json(out)
    else:
        cols = ("loss", "peak_zmp_m", "rms_zmp_m", "final_zmp_m", "settled", "inside_support", "foot_lifted",
                "diverged")  # fmt: skip
        print(f"held-out ({args.heldout} scenarios, {args.eval_duration} s):")
        print(f"{'controller':>10} " + " ".join(f"{c:>14}" for c in cols))
        for name, row in table.items():
            print(f"{name:>10} " + " ".join(f"{row[c]:>14.4g}" for c in cols))
        if args.out:
            print(f"gains written to {args.out}")
    if any(row["diverged"] for row in table.values()):
        note("some held-out simulations diverged: their loss and ZMP figures are NaN")
    return 0


def identify(args) -> int:
    from reach_jax.balance import model, plant, sysid

    _duration("--duration", args.duration)
    f_max = 0.25 / model.BalanceModelSpec().dt  # sysid.identify's limit for the default model
    if not (math.isfinite(args.f0) and math.isfinite(args.f1) and 0 < args.f0 < args.f1 < f_max):
        raise InvalidParameterError(f"--f0 {args.f0:g} --f1 {args.f1:g}: need 0 < f0 < f1 < {f_max:g} Hz "
                                    "(a quarter of the physics rate)")  # fmt: skip
    _positive("--amplitude", args.amplitude, "COM reference amplitude, m")
    sim = model.make_sim()
    res = sysid.identify(sim, duration=args.duration, f0=args.f0, f1=args.f1, amplitude=args.amplitude)
    truth = dict(zip(("a", "wn", "xi"), (float(v) for v in plant.identified_fit(sim.spec.plant(0)))))
    paper = dict(zip(("a", "wn", "xi"), plant.PAPER_FIT))
    out = {"identified": [r.as_dict() for r in res], "model": truth, "paper": paper}
    if args.json:
        print_json(out)
    else:
        print(f"{'plane':>9} {'a':>9} {'ω_n':>9} {'ξ':>9} {'√(g/l)':>9}")
        for r in res:
            print(f"{r.plane:>9} {r.a:>9.4f} {r.wn:>9.4f} {r.xi:>9.5f} {r.zero:>9.4f}")
        print(f"{'paper':>9} {plant.PAPER_FIT[0]:>9.4f} {plant.PAPER_FIT[1]:>9.4f} {plant.PAPER_FIT[2]:>9.5f}")
    return 0
