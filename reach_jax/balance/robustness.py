"""Robustness to a wrong plant: random plants, the ankle strategy's physical limit, and a Monte-Carlo study.

The controller is designed on the nominal model (its ``plant_d``); each simulated lane runs a plant whose
m, K and b (eq. 3.1) are off by a factor (:class:`~reach_jax.balance.model.PlantScale`), under a random
disturbance (:func:`~reach_jax.balance.scenario.random_scenarios`) with ZMP sensor noise. A lane is *held*
when the ZMP stayed inside the support polygon and no foot lifted (nor did the simulation diverge).

Some disturbances no ankle strategy can hold, whatever the controller. :func:`ankle_limit` decides this in
closed form on the linear inverted pendulum of the sensed ZMP (derivation: ``docs/derivations.md``,
"The ankle strategy's limit"): with the body at rest when the first hand force arrives, a ZMP that stays
in [lo, hi] exists iff the capture point's bounded solution can start at zero, i.e. iff

    ∫_{t1}^∞ ω e^{−ω(s−t1)} (lo − d(s)) / κ(s) ds  ≤  0  ≤  ∫_{t1}^∞ ω e^{−ω(s−t1)} (hi − d(s)) / κ(s) ds,

with ω = √(g/l), d(s) the hand force's own ZMP offset and κ(s) = m g / (m g − F_z(s)). The test is
granted knowledge of the whole disturbance from its onset, so within that model it is a necessary condition
for any real (causal) controller: a lane it rejects is beyond the ankle strategy; a lane it accepts may still be
beyond a causal one. The model's approximations (docs/derivations.md lists them): the hand fixed at its rest
position, the base lumped with the body, and boundedness forever where a rollout is judged over its horizon
(``MonteCarlo.summary`` counts lanes held beyond the limit; a nonzero count is one that ends before the fall).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import optax

from reach_jax._util import mjx as _mjx
from reach_jax._util.progress import progress_bar
from reach_jax.balance import metrics
from reach_jax.balance import tune as T
from reach_jax.balance.controller import DesignParams, design_gains
from reach_jax.balance.model import BASE_MASS, BalanceModelSpec, BalanceSim, PlantScale, scaled_plants
from reach_jax.balance.rollout import DECIMATION, BalanceController, controller_plant, resolve_chunk, rollout
from reach_jax.balance.scenario import Scenario, hand_force, random_scenarios
from reach_jax.errors import InvalidParameterError


def random_plants(key, n: int, spread: float = 0.3) -> PlantScale:
    """``n`` plants with m, K (two planes) and b (two planes) each scaled by an independent factor, uniform in
    [1 − spread, 1 + spread]."""
    if not (0 <= spread < 1):
        raise InvalidParameterError(f"spread={spread!r} must be in [0, 1): a factor 1 ± spread on m, K and b")
    u = jax.random.uniform(key, (n, 5), minval=1 - spread, maxval=1 + spread)
    return PlantScale(mass=u[:, 0], stiffness=u[:, 1:3], damping=u[:, 3:5])


def plant_box(key, n: int, spread: float = 0.3) -> PlantScale:
    """Plants to tune a design over the box 1 ± ``spread``: its 8 :func:`corner_plants`, then ``n`` − 8
    :func:`random_plants` (``n`` ≥ 8)."""
    if n < 8:
        raise InvalidParameterError(f"n={n!r} must be at least 8 (the box's corners)")
    corners = corner_plants(spread)
    inside = random_plants(key, n - 8, spread)
    return jax.tree.map(lambda a, b: jnp.concatenate([a.astype(b.dtype), b]), corners, inside)


def corner_plants(spread: float = 0.3) -> PlantScale:
    """The 8 corners of the box m, K, b × {1 − spread, 1 + spread} (both planes' K alike, b alike)."""
    c = np.array(np.meshgrid(*[[1 - spread, 1 + spread]] * 3, indexing="ij")).reshape(3, -1).T
    return PlantScale(mass=jnp.asarray(c[:, 0]), stiffness=jnp.asarray(np.repeat(c[:, 1:2], 2, 1)),
                      damping=jnp.asarray(np.repeat(c[:, 2:3], 2, 1)))  # fmt: skip


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class AnkleLimit:
    """The ankle strategy's verdict on one disturbance (a leading batch axis under vmap).

    Attributes:
        feasible: some ZMP history inside the support polygon holds the linear inverted pendulum.
        slack: (2,) per axis (x, y), how far inside the condition holds, m (negative: by how much no ZMP
            inside the polygon suffices): min(−I_lo, I_hi) of the module docstring.
        peak_offset: (2,) the largest |d| per axis, m: the ZMP shift of the hand force alone.
    """

    feasible: jax.Array
    slack: jax.Array
    peak_offset: jax.Array


def ankle_limit(s: Scenario, spec: BalanceModelSpec, duration: float, dt: float = 0.004, scale=None) -> AnkleLimit:
    """:class:`AnkleLimit` of one scenario on the plant ``spec`` (its mass times ``scale.mass`` when given).

    The hand force is sampled every ``dt`` seconds over [0, duration) and held at its last value after.
    Pure; vmap over ``s`` (and ``scale``).
    """
    n = max(2, int(round(duration / dt)))
    t = jnp.arange(n) * dt
    f = jax.vmap(lambda tt: hand_force(s, tt, spec.g))(t)  # (n, 3)
    mass = spec.m * (1.0 if scale is None else scale.mass) + BASE_MASS
    weight = mass * spec.g - f[:, 2]  # the load on the soles' sensors
    weight = jnp.where(weight > 0, weight, jnp.nan)  # a hand that lifts the whole body: no ZMP, never feasible
    hx, hy, hz = spec.hand
    d = jnp.stack([hz * f[:, 0] - hx * f[:, 2], hz * f[:, 1] - hy * f[:, 2]], -1) / weight[:, None]
    kappa = (mass * spec.g / weight)[:, None]
    active = jnp.any(f != 0, axis=-1)
    t1 = jnp.where(jnp.any(active), t[jnp.argmax(active)], t[-1])
    omega = jnp.sqrt(spec.g / spec.l)
    w = jnp.where(t >= t1, jnp.exp(-omega * (t - t1)) * (1 - jnp.exp(-omega * dt)), 0.0)
    tail = jnp.exp(-omega * (t[-1] + dt - t1))
    lo_b, hi_b, lo_y, hi_y = spec.support_polygon()
    lo, hi = jnp.asarray([lo_b, lo_y]), jnp.asarray([hi_b, hi_y])

    def integral(bound):
        c = (bound - d) / kappa
        return jnp.sum(w[:, None] * c, axis=0) + tail * c[-1]

    slack = jnp.minimum(-integral(lo), integral(hi))
    slack = jnp.where(jnp.any(active), slack, jnp.minimum(-lo, hi))
    return AnkleLimit(feasible=jnp.all(slack >= 0), slack=slack, peak_offset=jnp.max(jnp.abs(d), axis=0))


def loop_spectral_radius(sim: BalanceSim, controller: BalanceController, plants: PlantScale,
                         decimation: int = DECIMATION) -> np.ndarray:  # fmt: skip
    """(n, 2) spectral radius of the linear loop of ``controller`` (its nominal model) on each of ``plants`` (batched),
    per plane, by numpy's eigenvalues: ≥ 1 is unstable. Eager, for reports; the differentiable (conservative)
    counterpart is :func:`~reach_jax.balance.tune.true_decay_rates`. An unused integrator (k_i = 0) is left out."""
    pd, g = controller.plant_d, controller.gains

    def loops(scale):
        true = controller_plant(sim, decimation, spec_plants=scaled_plants(sim.spec, scale))
        return jax.vmap(T.closed_loop_modes)(pd, g.K, g.L, g.kp, g.ki, true)

    M = np.asarray(_mjx.jit(jax.vmap(loops))(plants))
    return np.max(np.abs(np.linalg.eigvals(M)), axis=-1)


def robust_design(
    sim: BalanceSim,
    plants: PlantScale,
    init: DesignParams | None = None,
    *,
    steps: int = 300,
    lr: float = 0.05,
    min_decay: float = 1.0,
    stay: float = 0.01,
    decimation: int = DECIMATION,
) -> tuple[DesignParams, np.ndarray]:
    """A pole design whose linear loop is stable on every plant of ``plants``: adam (optax) on the 12 log design
    parameters of :data:`~reach_jax.balance.tune.TUNED`, within :data:`~reach_jax.balance.tune.BOUNDS`.

    The loss is the mean over plants and planes of relu(``min_decay`` − r)², r the decay rate (s⁻¹) of the
    controller's loop on that plant (:func:`~reach_jax.balance.tune.true_decay_rates`, conservative), plus
    ``stay`` · ‖θ − θ_init‖² to keep the rest of the design (default ``init``: the paper's). Domain
    randomisation by gradient on the linear model of eq. 3.2, which costs a fraction of a second a step on a
    CPU; :func:`reach_jax.balance.tune.tune` with ``plants=`` does the same through the MJX rollout. Returns the
    design and the loss per step.
    """
    if steps < 1:
        raise InvalidParameterError(f"steps={steps!r} must be at least 1")
    init = init or T.paper_design(sim)
    pd = controller_plant(sim, decimation)
    theta0 = T.design_to_params(init)
    lo, hi = T.log_bounds(theta0.dtype)

    def loss(theta):
        c = BalanceController(pd, design_gains(pd, T.params_to_design(theta, init.u_max)))
        r = jax.vmap(lambda p: T.true_decay_rates(sim, c, p, decimation))(plants)
        return jnp.mean(jax.nn.relu(min_decay - r) ** 2) + stay * jnp.sum((theta - theta0) ** 2)

    opt = optax.adam(lr)

    @_mjx.jit
    def step(theta, state):
        v, g = jax.value_and_grad(loss)(theta)
        upd, state = opt.update(g, state, theta)
        return jnp.clip(optax.apply_updates(theta, upd), lo, hi), state, v

    theta, state, history = jnp.clip(theta0, lo, hi), opt.init(theta0), []
    for _ in range(steps):
        theta, state, v = step(theta, state)
        history.append(v)
    return T.params_to_design(theta, init.u_max), np.asarray(jax.device_get(history))


def held(o: metrics.Outcome) -> jax.Array:
    """The pass rule of the study: the ZMP stayed inside the support polygon and no foot lifted (NaN fails)."""
    return o.inside_support & ~o.foot_lifted & ~o.diverged


@dataclasses.dataclass(frozen=True)
class MonteCarlo:
    """A Monte-Carlo study: the lanes' scenarios and plants, the ankle limit, and per controller the outcomes.

    ``held[name]`` and ``outcome[name]`` have one entry per lane; ``limit`` is :class:`AnkleLimit` per lane.
    """

    scenarios: Scenario
    plants: PlantScale
    limit: AnkleLimit
    outcome: dict[str, metrics.Outcome]
    held: dict[str, np.ndarray]
    duration: float
    spread: float
    noise_std: float

    @property
    def n(self) -> int:
        return int(np.shape(self.limit.feasible)[0])

    def summary(self) -> dict:
        """JSON-ready: per controller the share held, held among the lanes within the ankle limit, and its
        failures split into beyond the limit and within it (the controller's own), its falls, the median of the
        lanes' smallest ZMP margin (m; a fall counts as −∞, which JSON writes as null); the lanes any of the
        controllers holds; and how many lanes each controller misses that another one holds."""
        feasible = np.asarray(self.limit.feasible)
        anyone = np.any(np.stack(list(self.held.values())), axis=0)
        margin = {name: np.asarray(o.min_margin, float) for name, o in self.outcome.items()}
        out = {"lanes": self.n, "spread": self.spread, "noise_std_m": self.noise_std, "duration_s": self.duration,
               "within_ankle_limit": int(feasible.sum()), "held_by_any": int(anyone.sum()),
               "controllers": {}}  # fmt: skip
        for name, h in self.held.items():
            h = np.asarray(h)
            fail = ~h
            out["controllers"][name] = {
                "held": int(h.sum()),
                "held_share": float(h.mean()),
                "held_within_limit_share": float(h[feasible].mean()) if feasible.any() else None,
                "failures_beyond_limit": int((fail & ~feasible).sum()),
                "failures_within_limit": int((fail & feasible).sum()),
                "held_beyond_limit": int((h & ~feasible).sum()),  # 0 unless the horizon ends before the fall
                "misses_held_by_another": int((fail & anyone).sum()),
                "falls": int(np.sum(np.isneginf(margin[name]))),  # the soles lost their load: no ZMP, margin −∞
                "median_min_margin_m": float(np.nanmedian(margin[name])),  # falls count as −∞, diverged lanes skip
            }  # fmt: skip
        return out


def monte_carlo(
    sim: BalanceSim,
    controllers: dict[str, BalanceController],
    n: int,
    key,
    *,
    spread: float = 0.3,
    duration: float = 5.0,
    noise_std: float = 0.002,
    max_mass: float = 5.0,
    max_push: float = 50.0,
    chunk: int | None | str = "auto",
    progress: bool = False,
) -> MonteCarlo:
    """Roll every controller out on the same ``n`` random (scenario, plant) lanes; see the module docstring.

    Scenarios: :func:`~reach_jax.balance.scenario.random_scenarios` (pushes up to ``max_push`` N, collisions,
    lifts and releases of 1 to ``max_mass`` kg, ZMP noise of ``noise_std`` m); plants: :func:`random_plants`
    (``spread``). Lanes run in chunks of ``chunk`` (``"auto"``: :data:`~reach_jax.balance.rollout.CHUNK` on the CPU,
    4096 on an accelerator; None: all at once) and only the outcomes are kept (a trace of 10⁴ lanes on the CPU would
    take gigabytes). ``progress``: a bar over the chunks.
    """
    if not isinstance(n, int) or n < 1:
        raise InvalidParameterError(f"n={n!r} must be a positive number of lanes")
    if not controllers:
        raise InvalidParameterError("monte_carlo needs at least one controller")
    if not (np.isfinite(noise_std) and noise_std >= 0):
        raise InvalidParameterError(f"noise_std={noise_std!r} must be a finite number ≥ 0 (m)")
    if not (np.isfinite(duration) and duration > 0):
        raise InvalidParameterError(f"duration={duration!r} must be a positive number of seconds")
    if not (np.isfinite(max_mass) and max_mass >= 1 and np.isfinite(max_push) and max_push >= 0):
        raise InvalidParameterError(f"max_mass={max_mass!r} kg must be ≥ 1 and max_push={max_push!r} N ≥ 0")
    k_s, k_p = jax.random.split(key)
    scen = random_scenarios(k_s, n, duration, max_mass=max_mass, max_push=max_push, noise_std=noise_std)
    plants = random_plants(k_p, n, spread)
    limit_of = _mjx.jit(jax.vmap(lambda s, p: ankle_limit(s, sim.spec, duration, scale=p)))
    if chunk == "auto":
        chunk = resolve_chunk("auto") or 4096  # CHUNK lanes on the CPU, 4096 elsewhere
    chunk = n if chunk is None else min(resolve_chunk(chunk), n)
    pad = (-n) % chunk
    idx = np.concatenate([np.arange(n), np.full(pad, n - 1)])
    parts, limits = {name: [] for name in controllers}, []
    starts = list(range(0, n + pad, chunk))
    with progress_bar(len(starts) * len(controllers), "monte carlo", enabled=progress) as bar:
        for start in starts:
            sl = idx[start : start + chunk]
            s_part, p_part = (jax.tree.map(lambda x, sl=sl: x[sl], tree) for tree in (scen, plants))
            limits.append(jax.tree.map(np.asarray, limit_of(s_part, p_part)))
            for name, c in controllers.items():
                traj = rollout(sim, c, s_part, duration, chunk=None, plants=p_part)
                parts[name].append(jax.tree.map(np.asarray, metrics.outcomes(traj, s_part, sim.spec)))
                bar.advance()
    cat = lambda ps: jax.tree.map(lambda *xs: np.concatenate(xs)[:n], *ps)  # noqa: E731
    outcome = {name: cat(ps) for name, ps in parts.items()}
    return MonteCarlo(
        scenarios=scen, plants=plants, limit=cat(limits), outcome=outcome,
        held={name: np.asarray(held(o)) for name, o in outcome.items()}, duration=float(duration),
        spread=float(spread), noise_std=float(noise_std),
    )  # fmt: skip
