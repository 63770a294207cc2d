"""Gain design baselines and gradient tuning through the MJX rollout (paper §3.2; issue: optax tuning).

Four controllers, compared on the same scenarios by :func:`compare`:

- **open-loop**: no controller (the COM reference stays 0);
- **paper**: the Fig. 9–10 design: the plant's pole pair moved to ζ = 0.7 at
  the same ω_n, an observer three times faster, and hand-picked PI gains;
- **lqr**: discrete LQR on the plant augmented with the ZMP integral
  (python-control), i.e. state feedback + integral action;
- **tuned**: the pole-placement parameters (ω_n, ζ of the controller and of
  the observer, k_p, k_i per plane) optimised by adam with gradient clipping
  (optax) on a training set of scenarios, gradients by forward-mode autodiff
  (``jax.jacfwd``) through ``mjx.step``: reverse mode fails on the constraint
  solver's while loop (MJX notes), and forward mode costs one tangent per
  parameter (12 here).
"""

from __future__ import annotations

import dataclasses
import json
import time

import jax
import jax.numpy as jnp
import numpy as np
import optax

from reach_jax._util import mjx as _mjx
from reach_jax._util.linalg import full_precision
from reach_jax._util.progress import progress_bar
from reach_jax.balance.controller import ControllerGains, DesignParams, design_gains
from reach_jax.balance.design import lqr_integral
from reach_jax.balance.metrics import outcomes
from reach_jax.balance.model import BalanceSim, PlantScale, scaled_model, scaled_plants, validate_plants
from reach_jax.balance.plant import identified_fit
from reach_jax.balance.presets import named_controller, pole_design
from reach_jax.balance.rollout import (
    DECIMATION,
    BalanceController,
    canonical_scenarios,
    controller_plant,
    n_ticks_for,
    rollout,
    rollout_one,
)
from reach_jax.balance.scenario import Scenario
from reach_jax.balance.trace import Trace
from reach_jax.errors import InvalidParameterError, UnknownNameError

GAINS_FORMAT = "reach_jax.balance.gains/1"


@dataclasses.dataclass(frozen=True)
class LossWeights:
    """Weights of the tuning loss (per scenario, averaged over control ticks).

    ZMP term (‖ZMP‖/zmp_scale)²·(1 + late·t/T) (later errors weigh more: settling),
    COM-rate term rate·(|u̇|/rate_scale)², and a support penalty
    support·(relu(margin_target − margin)/zmp_scale)², a foot-lift term
    lift·(foot_lift/lift_scale)². Added once per batch:
    stability·relu(min_decay − r)² with r (s⁻¹) the slowest decay rate of the
    linear closed loop (:func:`closed_loop_decay_rate`), because a short
    training horizon cannot see a slowly growing mode (without it, gains tuned
    on 1 s horizons fell over on 3 s held-out scenarios).
    """

    zmp_scale: float = 0.01
    late: float = 2.0
    rate: float = 0.5
    rate_scale: float = 0.2
    lift: float = 10.0
    lift_scale: float = 0.002
    support: float = 10.0
    margin_target: float = 0.02
    stability: float = 100.0
    min_decay: float = 0.5


def scenario_loss(traj: Trace, sim: BalanceSim, w: LossWeights = LossWeights()) -> jax.Array:
    """Tuning loss of one trajectory (dimensionless)."""
    T = traj.t.shape[0]
    frac = jnp.arange(T) / T
    zmp = jnp.sum((traj.zmp / w.zmp_scale) ** 2, axis=-1) * (1 + w.late * frac)
    dt = traj.t[1] - traj.t[0]
    du = jnp.diff(traj.u, axis=0, prepend=traj.u[:1]) / dt
    rate = w.rate * jnp.sum((du / w.rate_scale) ** 2, axis=-1)
    supp = w.support * (jax.nn.relu(w.margin_target - traj.margin) / w.zmp_scale) ** 2
    lift = w.lift * (traj.foot_lift / w.lift_scale) ** 2
    return jnp.mean(zmp + rate + supp + lift)


@full_precision
def closed_loop_matrix(pd, K, L, kp, ki, plant=None) -> jax.Array:
    """The (6, 6) linear closed loop of one plane: state [x (2), x̂ (2), z, u_prev], as the rollout runs it.

    The controller's model is ``pd``; the plant it runs on is ``plant`` (default ``pd``: the model is right;
    another discrete plant of the same sample time: a wrong model, as :mod:`reach_jax.balance.robustness`
    studies). With the plant (A', B', C', D'):

    y_k = C' x_k + D' u_{k−1}; u_k = −k_p y_k − k_i z_k − K x̂_k (unsaturated);
    x' = A' x + B' u; x̂' = A x̂ + B u + L (y − C x̂ − D u_{k−1}); z' = z + dt·y; u_prev' = u.
    """
    A, B, C, D, dt = pd.A, pd.B, pd.C, pd.D, pd.dt
    At, Bt, Ct, Dt = (pd.A, pd.B, pd.C, pd.D) if plant is None else (plant.A, plant.B, plant.C, plant.D)
    z2 = jnp.zeros((2,), A.dtype)
    z1 = jnp.zeros((1,), A.dtype)
    # u_k as a row over the state
    y_row = jnp.concatenate([Ct, z2, z1, Dt[None]])
    u_row = -kp * y_row + jnp.concatenate([z2, -K, -ki[None], z1])
    top = jnp.concatenate([At, jnp.zeros((2, 4), A.dtype)], axis=1) + jnp.outer(Bt, u_row)
    col = jnp.zeros((2, 1), A.dtype)
    innov = jnp.concatenate([jnp.outer(L, Ct), -jnp.outer(L, C), col, (L * (Dt - D))[:, None]], axis=1)
    mid = jnp.concatenate([jnp.zeros((2, 2), A.dtype), A, jnp.zeros((2, 2), A.dtype)], axis=1) + innov
    mid = mid + jnp.outer(B, u_row)
    zrow = dt * y_row + jnp.zeros((6,), A.dtype).at[4].set(1.0)
    return jnp.concatenate([top, mid, zrow[None], u_row[None]], axis=0)


def closed_loop_modes(pd, K, L, kp, ki, plant=None) -> jax.Array:
    """:func:`closed_loop_matrix` with an unused integrator left out: where k_i = 0 the ZMP integral feeds nothing
    back, so its unit eigenvalue is no mode of the loop (its diagonal entry is set to 0). Vmap over planes."""
    M = closed_loop_matrix(pd, K, L, kp, ki, plant)
    return M.at[..., 4, 4].set(jnp.where(ki == 0, 0.0, M[..., 4, 4]))


@full_precision
def closed_loop_decay_rate(pd, K, L, kp, ki, log2_n: int = 12, *, plant=None) -> jax.Array:
    """Slowest decay rate (s⁻¹) of :func:`closed_loop_matrix`: −log ρ / dt, ρ ≈ ‖M^N‖^{1/N}, N = 2^log2_n.
    ``plant``: the discrete plant the controller runs on, when it is not its model ``pd``. Where k_i = 0 the
    integrator state feeds nothing back; its unit eigenvalue is left out (before 2026-12-18 it made such loops
    read 0 s⁻¹, e.g. open loop and damping only).

    Repeated squaring with renormalisation (no eigen-decomposition), so it is
    smooth and differentiable; negative when the linear closed loop is unstable. Conservative: ‖M^N‖ ≥ ρ(M)^N,
    so it never exceeds the eigenvalues' rate, short of it by the log of the loop's transient gain over N ticks.
    """
    M = closed_loop_modes(pd, K, L, kp, ki, plant)
    log_norm = jnp.zeros((), M.dtype)
    for i in range(log2_n):
        nrm = jnp.linalg.norm(M)
        M = M / nrm
        log_norm = log_norm + jnp.log(nrm) * 2.0 ** (log2_n - i)
        M = M @ M
    log_norm = log_norm + jnp.log(jnp.linalg.norm(M))
    return -(log_norm / 2.0**log2_n) / pd.dt


def paper_design(
    sim: BalanceSim, kp: float = 0.05, ki: float = 0.7, zeta: float = 0.7, obs_factor: float = 3.0, u_max: float = 0.1
) -> DesignParams:
    """The paper-style design: poles at ζ = ``zeta`` with the plant's ω_n, observer ``obs_factor``× faster.

    The PI gains are hand-picked as in the paper ("a heuristic process"):
    k_p is kept well below 1/|D| ≈ 0.26, where the ZMP feedthrough of the
    non-minimum-phase plant closes an algebraic loop, and k_i keeps the
    integral crossover below the right-half-plane zero √(g/l) ≈ 3.1 rad/s.
    """
    wn = np.array([float(identified_fit(sim.spec.plant(p))[1]) for p in (0, 1)])
    return pole_design(wn, zeta=zeta, obs_factor=obs_factor, kp=kp, ki=ki, u_max=u_max)


def design_controller(sim: BalanceSim, design: DesignParams, decimation: int = DECIMATION) -> BalanceController:
    pd = controller_plant(sim, decimation)
    return BalanceController(pd, design_gains(pd, design))


def lqr_controller(sim: BalanceSim, decimation: int = DECIMATION, u_max: float = 0.1, **weights) -> BalanceController:
    """The LQR baseline (:func:`reach_jax.balance.design.lqr_integral`) with the paper design's observer."""
    pd = controller_plant(sim, decimation)
    K, ki = [], []
    for p in (0, 1):
        plane = jax.tree.map(lambda x, p=p: x[p], pd)
        k, i = lqr_integral(plane, **weights)
        K.append(k)
        ki.append(i)
    L = design_gains(pd, paper_design(sim)).L
    z = jnp.zeros((2,))
    gains = ControllerGains(
        K=jnp.asarray(np.array(K)), L=L, kp=z, ki=jnp.asarray(np.array(ki)), u_max=z + u_max, dt=pd.dt
    )
    return BalanceController(pd, gains)


BASELINES = ("open-loop", "paper", "lqr")


def baseline_controllers(
    sim: BalanceSim, decimation: int = DECIMATION, names=BASELINES
) -> dict[str, BalanceController]:
    """The named baselines for ``sim``: names of :data:`BASELINES` (default all; spelled as in
    :data:`reach_jax.balance.presets.CONTROLLERS`); builds only those asked for."""
    builders = {
        "open-loop": lambda: named_controller("open-loop", controller_plant(sim, decimation), paper_design(sim)),
        "paper": lambda: design_controller(sim, paper_design(sim), decimation),
        "lqr": lambda: lqr_controller(sim, decimation),
    }
    unknown = [n for n in names if n not in builders]
    if unknown:
        raise UnknownNameError(f"unknown baseline controller(s) {unknown}: expected names from {BASELINES}")
    return {n: builders[n]() for n in names}


TUNED = ("wn", "zeta", "wn_obs", "zeta_obs", "kp", "ki")
"""The fields of :class:`DesignParams` a tuner moves (two planes each), in the order of its parameter vector."""
BOUNDS = {"wn": (2.0, 9.0), "zeta": (0.3, 1.5), "wn_obs": (4.0, 30.0), "zeta_obs": (0.5, 1.5), "kp": (1e-4, 0.15),
          "ki": (1e-3, 5.0)}  # fmt: skip
"""Box the tuner projects onto (k_p below 1/|D| ≈ 0.26, where the ZMP feedthrough closes an algebraic loop)."""


def log_bounds(dtype, bounds: dict | None = None) -> tuple[jax.Array, jax.Array]:
    """(lo, hi), each (12,): ``bounds`` ({field: (lo, hi)} for every field of :data:`TUNED`; default
    :data:`BOUNDS`) as bounds on the log-parameters of :func:`design_to_params`, both planes alike."""
    bounds = BOUNDS if bounds is None else bounds
    return tuple(jnp.log(jnp.asarray([bounds[f][i] for f in TUNED for _ in range(2)], dtype)) for i in (0, 1))


def design_to_params(d: DesignParams) -> jax.Array:
    """log of the tuned design fields, (12,) = 6 fields × 2 planes."""
    return jnp.log(jnp.concatenate([jnp.asarray(getattr(d, f)) for f in TUNED]))


def params_to_design(theta: jax.Array, u_max: jax.Array) -> DesignParams:
    v = jnp.exp(theta).reshape(len(TUNED), 2)
    return DesignParams(**{f: v[i] for i, f in enumerate(TUNED)}, u_max=u_max)


@full_precision
def batch_loss(theta, sim, mx, scenarios, n_ticks, decimation, u_max, weights, plants=None):
    """Mean tuning loss over a batch of scenarios for log-design ``theta`` (12,). Pure. ``plants``: one
    :class:`~reach_jax.balance.model.PlantScale` per scenario, the plant that lane simulates (the design stays
    on the nominal model): tuning over perturbed plants, domain randomisation by gradient."""
    pd = controller_plant(sim, decimation)
    gains = design_gains(pd, params_to_design(theta, u_max))
    ctrl = BalanceController(pd, gains)

    def one(s, p):
        return scenario_loss(rollout_one(sim, scaled_model(sim, mx, p), ctrl, s, n_ticks, decimation), sim, weights)

    losses = jax.vmap(one)(scenarios, plants)
    if plants is None:
        rate = jax.vmap(closed_loop_decay_rate)(pd, gains.K, gains.L, gains.kp, gains.ki)
        return jnp.mean(losses) + weights.stability * jnp.sum(jax.nn.relu(weights.min_decay - rate) ** 2)
    rate = jax.vmap(lambda p: true_decay_rates(sim, ctrl, p, decimation))(plants)  # (lanes, 2): every lane's plant
    return jnp.mean(losses) + weights.stability * jnp.mean(jnp.sum(jax.nn.relu(weights.min_decay - rate) ** 2, -1))


@full_precision
def true_decay_rates(sim: BalanceSim, controller: BalanceController, plant: PlantScale, decimation: int = DECIMATION):
    """(2,) slowest decay rate (s⁻¹, per plane; negative: unstable) of the linear loop of ``controller`` (its own
    nominal model) running on the scaled ``plant``. Pure; vmap over ``plant``."""
    true = controller_plant(sim, decimation, spec_plants=scaled_plants(sim.spec, plant))
    g = controller.gains
    pd = controller.plant_d
    return jax.vmap(lambda m, t, K, L, kp, ki: closed_loop_decay_rate(m, K, L, kp, ki, plant=t))(
        pd, true, g.K, g.L, g.kp, g.ki
    )


def _value_and_grad_fwd(theta, sim, mx, scenarios, n_ticks, decimation, u_max, weights, plants=None):
    f = lambda th: batch_loss(th, sim, mx, scenarios, n_ticks, decimation, u_max, weights, plants)  # noqa: E731
    g, v = jax.jacfwd(lambda th: (f(th), f(th)), has_aux=True)(theta)
    return v, g


_value_and_grad = _mjx.jit(_value_and_grad_fwd, static_argnames=("sim", "n_ticks", "decimation", "weights"))


@dataclasses.dataclass(frozen=True, kw_only=True)
class TuneResult:
    """What a tuning run returns, the pendulum's (:func:`tune`) and a humanoid's
    (:func:`reach_jax.humanoid.tune.tune`): the tuned design, the train loss per step, the seconds spent
    descending and compiling, and the controller built from the design (None: the caller builds it on its
    own plant, as the humanoid's :func:`~reach_jax.humanoid.removal.controller`)."""

    design: DesignParams
    history: np.ndarray
    seconds: float
    compile_seconds: float
    controller: BalanceController | None = None


def tune(
    sim: BalanceSim,
    train: Scenario,
    steps: int = 30,
    duration: float = 2.0,
    lr: float = 0.05,
    clip: float = 1.0,
    init: DesignParams | None = None,
    decimation: int = DECIMATION,
    weights: LossWeights = LossWeights(),
    progress: bool = True,
    plants: PlantScale | None = None,
) -> TuneResult:
    """Tune the pole-placement design by adam (optax) on the mean loss over ``train`` scenarios.

    Parameters are the logs of (ω_n, ζ, ω_obs, ζ_obs, k_p, k_i) per plane, so
    all stay positive, projected onto :data:`BOUNDS` after each step; updates
    are clipped by global norm ``clip``. The best
    iterate (lowest training loss seen) is returned, so a noisy last step
    never makes the result worse than the start. ``plants`` (one per training scenario): each lane simulates
    its own scaled plant (:func:`batch_loss`), so the gains are tuned for a family of wrong plants.
    """
    if steps < 1:
        raise InvalidParameterError(f"steps={steps!r} must be at least 1")
    init = init or paper_design(sim)
    dtype = sim.mjx_model.opt.timestep.dtype
    train = canonical_scenarios(train, dtype)
    n_ticks = n_ticks_for(sim, duration, decimation)
    theta = design_to_params(init).astype(dtype)
    u_max = jnp.asarray(init.u_max, dtype)
    opt = optax.chain(optax.clip_by_global_norm(clip), optax.adam(lr))
    lo, hi = log_bounds(dtype)
    theta = jnp.clip(theta, lo, hi)
    if plants is not None:
        plants = validate_plants(plants, train.batch_shape, dtype)
    args = (sim, sim.mjx_model, train, n_ticks, decimation, u_max, weights, plants)
    t0 = time.perf_counter()
    compiled = _value_and_grad.lower(theta, *args).compile()
    t_compile = time.perf_counter() - t0
    best, history, seconds = descend(
        lambda th: compiled(th, sim.mjx_model, train, u_max, plants), theta, opt, lo, hi, steps, "tuning gains",
        progress,
    )  # fmt: skip
    design = params_to_design(best, u_max)
    controller = design_controller(sim, design, decimation)
    return TuneResult(design=design, history=history, seconds=seconds, compile_seconds=t_compile, controller=controller)


def descend(value_and_grad, theta, opt, lo, hi, steps: int, description: str, progress: bool = True):
    """``steps`` optax steps of ``opt`` on ``value_and_grad(θ) → (loss, grad)``, θ clipped to [lo, hi].

    Stops early at a non-finite gradient. Returns ``(best θ, loss history (numpy), seconds)``: the
    iterate of the lowest finite loss seen.
    """
    state = opt.init(theta)
    history, best = [], (np.inf, theta)
    t0 = time.perf_counter()
    with progress_bar(steps, description, enabled=progress) as bar:
        for _ in range(steps):
            v, g = value_and_grad(theta)
            v = float(v)
            history.append(v)
            if np.isfinite(v) and v < best[0]:
                best = (v, theta)
            if not np.all(np.isfinite(np.asarray(g))):
                break
            upd, state = opt.update(g, state, theta)
            theta = jnp.clip(optax.apply_updates(theta, upd), lo, hi)
            bar.advance()
    return best[1], np.array(history), time.perf_counter() - t0


def evaluate(
    sim: BalanceSim,
    controller: BalanceController,
    scenarios: Scenario,
    duration: float,
    decimation: int = DECIMATION,
    weights: LossWeights = LossWeights(),
) -> dict:
    """Loss and outcome summary of a controller on a batch of scenarios (eager).

    Fractions (settled, inside_support, foot_lifted, diverged) count a diverged lane as failed; the loss and
    the ZMP figures are NaN (no number, never a good one) when any lane diverged. ``median_settling_s`` is
    over the lanes that settled (None if none did).
    """
    traj = rollout(sim, controller, scenarios, duration, decimation)
    dtype = sim.mjx_model.opt.timestep.dtype
    s = canonical_scenarios(scenarios, dtype)
    o = jax.tree.map(np.asarray, outcomes(traj, s, sim.spec))
    bad = o.diverged
    loss = np.where(bad, np.nan, np.asarray(jax.vmap(lambda tr: scenario_loss(tr, sim, weights))(traj)))
    settle = o.settling_time
    return {
        "loss": float(np.mean(loss)),
        "peak_zmp_m": float(np.max(o.peak_zmp)),
        "rms_zmp_m": float(np.mean(o.rms_zmp)),
        "final_zmp_m": float(np.mean(o.final_zmp)),
        "settled": float(np.mean(o.settled)),
        "median_settling_s": float(np.nanmedian(settle)) if np.any(np.isfinite(settle)) else None,
        "inside_support": float(np.mean(o.inside_support)),
        "foot_lifted": float(np.mean(o.foot_lifted)),
        "diverged": float(np.mean(bad)),
    }


def compare(
    sim: BalanceSim,
    controllers: dict[str, BalanceController],
    scenarios: Scenario,
    duration: float,
    decimation: int = DECIMATION,
) -> dict[str, dict]:
    """:func:`evaluate` for each named controller on the same scenarios."""
    return {name: evaluate(sim, c, scenarios, duration, decimation) for name, c in controllers.items()}


def gains_to_json(controller: BalanceController, design: DesignParams | None = None, **meta) -> str:
    """Serialise a controller's gains (and its design, if any) for ``--gains FILE``."""
    g = controller.gains
    out = {
        "format": GAINS_FORMAT,
        "dt": g.dt,
        "K": np.asarray(g.K).tolist(),
        "L": np.asarray(g.L).tolist(),
        "kp": np.asarray(g.kp).tolist(),
        "ki": np.asarray(g.ki).tolist(),
        "u_max": np.asarray(g.u_max).tolist(),
    }
    if design is not None:
        out["design"] = {f: np.asarray(getattr(design, f)).tolist() for f in (*TUNED, "u_max")}
    out.update(meta)
    return json.dumps(out, indent=2)


def gains_from_json(text: str, sim: BalanceSim, decimation: int = DECIMATION) -> BalanceController:
    """Inverse of :func:`gains_to_json`; validates format, shapes and sample time."""
    from reach_jax.balance.controller import validate_gains

    try:
        d = json.loads(text)
    except json.JSONDecodeError as e:
        raise InvalidParameterError(f"gains file is not JSON: {e}") from None
    if not isinstance(d, dict) or d.get("format") != GAINS_FORMAT:
        raise InvalidParameterError(f"gains file has no 'format': {GAINS_FORMAT!r} entry")
    try:
        gains = ControllerGains(
            K=jnp.asarray(d["K"], float),
            L=jnp.asarray(d["L"], float),
            kp=jnp.asarray(d["kp"], float),
            ki=jnp.asarray(d["ki"], float),
            u_max=jnp.asarray(d["u_max"], float),
            dt=float(d["dt"]),
        )
    except (KeyError, TypeError, ValueError) as e:
        raise InvalidParameterError(f"gains file is missing or has a bad entry: {e}") from None
    validate_gains(gains, sim.dt * decimation)
    return BalanceController(controller_plant(sim, decimation), gains)
