"""The differentiable balance rollout: ``lax.scan`` over ``mjx.step`` with the Fig. 10 controller in the loop.

Per control tick (sample time dt·decimation):

1. the ZMP is measured from the foot sensors (eq. 3.3) of the last physics
   step, plus the scenario's sensor noise;
2. the controller (:mod:`reach_jax.balance.controller`) returns the COM
   reference u (m) for both planes; the ankle servos get u_θ = u / l;
3. ``decimation`` physics steps run with u held, the scenario's hand force
   (:func:`reach_jax.balance.scenario.hand_force`) applied at the hand site as
   an ``xfrc_applied`` wrench on the body.

Sensors are those computed inside the last ``mjx.step`` (the state at the
start of that step): the measurement lags the state by one physics step, as
a real sensor pipeline does. :func:`rollout_one` is a pure single-scenario
function; :func:`rollout` is the validated, jitted, vmapped entry point.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from reach_jax._util import mjx as _mjx
from reach_jax._util import sharding
from reach_jax._util.linalg import full_precision
from reach_jax._util.sharding import Devices
from reach_jax.balance.controller import ControllerGains, ControllerState, controller_step, validate_gains
from reach_jax.balance.model import BalanceSim, PlantScale, import_mjx, scaled_model, validate_plants
from reach_jax.balance.plant import StateSpace, discretize, state_space
from reach_jax.balance.scenario import Scenario, hand_force
from reach_jax.balance.trace import Trace
from reach_jax.balance.zmp import polygon_margin, rectangle, zmp_of_data
from reach_jax.errors import InvalidParameterError, ShapeError

DECIMATION = 2
"""Default physics steps per control tick: 2 ms physics, a 4 ms (250 Hz) controller."""


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class BalanceController:
    """The controller's plant model (both planes' discrete (A, B, C, D) stacked) and its gains."""

    plant_d: StateSpace
    gains: ControllerGains


def controller_plant(sim: BalanceSim, decimation: int = DECIMATION, spec_plants=None) -> StateSpace:
    """Both planes' ZOH plants at the control sample time dt·decimation, stacked on axis 0.

    By default the plants the model was built with (the controller knows the
    identified model); pass ``spec_plants`` (two PendulumParams) to design on
    another, e.g. an identified one.
    """
    plants = spec_plants or (sim.spec.plant(0), sim.spec.plant(1))
    ds = [discretize(state_space(p), sim.dt * decimation) for p in plants]
    return jax.tree.map(lambda *xs: jnp.stack(xs), *ds)


@full_precision
def initial_data(sim: BalanceSim, mx):
    """The settled rest state as ``mjx.Data`` (built by make_data + forward: keeps x64 carry dtypes stable)."""
    mjx = import_mjx()
    d = mjx.make_data(mx)
    dtype = d.qpos.dtype
    d = d.replace(qpos=jnp.asarray(sim.qpos0, dtype), qvel=jnp.asarray(sim.qvel0, dtype))
    return mjx.forward(mx, d)


@full_precision
def physics_step(sim: BalanceSim, mx, d, ctrl: jax.Array, force: jax.Array):
    """One ``mjx.step`` with ankle set points ``ctrl`` (2,) rad and ``force`` (3,) N at the hand site."""
    mjx = import_mjx()
    arm = d.site_xpos[sim.hand_site] - d.xipos[sim.body_id]
    wrench = jnp.concatenate([force, jnp.cross(arm, force)])
    d = d.replace(ctrl=ctrl, xfrc_applied=jnp.zeros_like(d.xfrc_applied).at[sim.body_id].set(wrench))
    return mjx.step(mx, d)


@full_precision
def rollout_one(
    sim: BalanceSim, mx, controller: BalanceController, s: Scenario, n_ticks: int, decimation: int = DECIMATION
):
    """One scenario for ``n_ticks`` control ticks → :class:`~reach_jax.balance.trace.Trace`. Pure; vmap over ``s``."""
    d0 = initial_data(sim, mx)
    dtype = d0.qpos.dtype
    controller = jax.tree.map(lambda x: jnp.asarray(x, dtype), controller)
    corners = jnp.asarray(sim.corner_sites)
    corner_z0 = jnp.asarray(sim.corner_z0, dtype)
    base_xy0 = jnp.asarray(sim.qpos0[:2], dtype)
    support = jnp.asarray(rectangle(*sim.spec.support_polygon()), dtype)
    l = jnp.asarray(sim.spec.l, dtype)
    g = sim.spec.g
    key = jax.random.wrap_key_data(s.key)

    def physics(d, ctrl):
        f = hand_force(s, d.time, g).astype(dtype)
        return physics_step(sim, mx, d, ctrl, f), f

    def tick(carry, k):
        d, cs = carry
        zmp, fz = zmp_of_data(sim, d)
        noise = s.noise_std * jax.random.normal(jax.random.fold_in(key, k), (2,), dtype)
        t = d.time
        u, cs = controller_step(controller.plant_d, controller.gains, cs, zmp + noise)
        ctrl = u / l
        d, f = jax.lax.scan(lambda dd, _: physics(dd, ctrl), d, None, length=decimation)
        lift = jnp.max(d.site_xpos[corners, 2] - corner_z0)
        slip = jnp.linalg.norm(d.qpos[:2] - base_xy0)
        margin = polygon_margin(zmp, support)
        return (d, cs), Trace(t=t, zmp=zmp, u=u, fz=fz, margin=margin, foot_lift=lift, slip=slip, force=f[-1])

    _, traj = jax.lax.scan(tick, (d0, ControllerState.zeros(dtype)), jnp.arange(n_ticks))
    return traj


@functools.partial(_mjx.jit, static_argnames=("sim", "n_ticks", "decimation"))
def _rollout_batch(sim, mx, controller, scenarios, n_ticks, decimation, plants=None):
    def one(s, p):  # the lane's own (wrong) plant where given; the controller keeps its nominal model
        return rollout_one(sim, scaled_model(sim, mx, p), controller, s, n_ticks, decimation)

    return jax.vmap(one)(scenarios, plants)


def canonical_scenarios(s: Scenario, dtype) -> Scenario:
    """Cast a scenario's float leaves to ``dtype`` (strong types: one compilation per shape)."""
    return jax.tree.map(
        lambda x: jnp.asarray(np.asarray(x), dtype) if jnp.issubdtype(jnp.asarray(x).dtype, jnp.floating) else x, s
    )


def n_ticks_for(sim: BalanceSim, duration: float, decimation: int = DECIMATION) -> int:
    """Control ticks in ``duration`` seconds (at least 1); raises on a non-positive duration."""
    if not (np.isfinite(duration) and duration > 0):
        raise InvalidParameterError(f"duration={duration!r} s must be positive")
    return max(1, int(round(duration / (sim.dt * decimation))))


CHUNK = 256
"""Lanes per compiled call of :func:`rollout` on a CPU (``chunk="auto"``): on the 2-core CPU batch 256 ran fastest
and a batch of thousands took minutes to compile, so big batches run as chunks there (figures: benchmarks/RESULTS.md,
Why the defaults). On an accelerator ``"auto"`` runs the whole batch in one call."""


def resolve_chunk(chunk) -> int | None:
    """``"auto"`` → :data:`CHUNK` on the CPU backend, None (no chunking) elsewhere; ints and None pass through."""
    if chunk == "auto":
        return CHUNK if jax.default_backend() == "cpu" else None
    if chunk is not None and (not isinstance(chunk, int) or chunk < 1):
        raise InvalidParameterError(f"chunk={chunk!r} must be a positive integer, None or 'auto'")
    return chunk


def rollout(
    sim: BalanceSim,
    controller: BalanceController,
    scenarios: Scenario,
    duration: float,
    decimation: int = DECIMATION,
    chunk: int | None | str = "auto",
    devices: Devices = None,
    plants: PlantScale | None = None,
) -> Trace:
    """Roll out a batch of scenarios (leading axis of ``scenarios``) for ``duration`` seconds.

    Validates eagerly, then runs the jitted, vmapped :func:`rollout_one`;
    returns a :class:`~reach_jax.balance.trace.Trace` with a leading batch axis. A single (unbatched)
    scenario is accepted and returns an unbatched trajectory. Batches larger
    than ``chunk`` lanes run as equal chunks of one compiled shape (the last one
    padded by repeating its final lane, the padding dropped); ``chunk=None``
    runs the whole batch in one call; ``"auto"`` chunks on the CPU only (:data:`CHUNK`).
    ``devices`` splits each call's lanes over several devices (:mod:`reach_jax._util.sharding`; ``chunk``
    then counts lanes per call over all devices). ``plants``: one :class:`~reach_jax.balance.model.PlantScale`
    per scenario (same batch shape): each lane simulates its own scaled plant while the controller keeps the
    nominal model it was designed on (:mod:`reach_jax.balance.robustness`).
    """
    sharding.resolve_devices(devices)
    if not isinstance(decimation, int) or decimation < 1:
        raise InvalidParameterError(f"decimation={decimation!r} must be a positive integer")
    validate_gains(controller.gains, sim.dt * decimation)
    batch = scenarios.batch_shape
    if len(batch) > 1:
        raise ShapeError(f"scenarios must have at most one batch axis, got batch shape {batch}")
    dtype = sim.mjx_model.opt.timestep.dtype
    controller = jax.tree.map(lambda x: jnp.asarray(np.asarray(x), dtype), controller)
    scenarios = canonical_scenarios(scenarios, dtype)
    if plants is not None:
        plants = validate_plants(plants, batch, dtype)
    single = len(batch) == 0
    if single:
        scenarios = jax.tree.map(lambda x: x[None], scenarios)
        plants = None if plants is None else jax.tree.map(lambda x: x[None], plants)
    chunk = resolve_chunk(chunk)
    n_ticks = n_ticks_for(sim, duration, decimation)
    n = scenarios.batch_shape[0]

    def batch(part, plant):
        if plant is None:
            run = lambda s, mx, c: _rollout_batch(sim, mx, c, s, n_ticks, decimation)  # noqa: E731
            lanes = [part]
        else:
            run = lambda s, p, mx, c: _rollout_batch(sim, mx, c, s, n_ticks, decimation, p)  # noqa: E731
            lanes = [part, plant]
        with _mjx.inline_lapack():  # also when sharding.call wraps it in a jit of its own (devices=)
            return sharding.call(run, lanes, [sim.mjx_model, controller], devices)

    if chunk is None or n <= chunk:
        traj = batch(scenarios, plants)
    else:
        pad = (-n) % chunk
        idx = np.concatenate([np.arange(n), np.full(pad, n - 1)])
        parts = []
        for start in range(0, n + pad, chunk):
            sl = idx[start : start + chunk]
            take = lambda tree, sl=sl: None if tree is None else jax.tree.map(lambda x: x[sl], tree)  # noqa: E731
            parts.append(batch(take(scenarios), take(plants)))
        traj = jax.tree.map(lambda *xs: jnp.concatenate(xs)[:n], *parts)
    return jax.tree.map(lambda x: x[0], traj) if single else traj
