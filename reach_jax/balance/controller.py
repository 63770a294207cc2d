"""The cooperative balancing controller of Fig. 10: observer, damping state feedback, PI ZMP compensator.

One control tick for one plane (sagittal or lateral), in the prediction-form
observer convention:

1. measure y_k, the ZMP (metres) from the foot sensors (eq. 3.3), which
   reflects the set point u_{k−1} held since the last tick;
2. PI compensator around the zero reference: r_k = −k_p y_k − k_i z_k with
   z_k = Σ dt·y (integral of the ZMP, m·s);
3. damping state feedback on the estimate: u_k = clip(r_k − K x̂_k, ±u_max), the
   COM reference in metres (the bound on the COM shift);
4. observer: x̂_{k+1} = A_d x̂_k + B_d u_k + L (y_k − C x̂_k − D u_{k−1}).

The integral is frozen while the command saturates (conditional integration,
a standard anti-windup). The tick is a pure function of one plane; the rollout
vmaps it over the two planes.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from reach_jax._util.linalg import full_precision
from reach_jax.balance.design import observer_gain, state_feedback_gain
from reach_jax.balance.plant import StateSpace
from reach_jax.errors import InvalidParameterError, ShapeError

PLANES = ("sagittal", "lateral")
"""Plane order of every (2, ...) array in the balance package: x (forward), y (left)."""


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ControllerGains:
    """Gains of the Fig. 10 controller, one row per plane (sagittal, lateral).

    Attributes:
        K: (2, 2) state-feedback gains on x̂ = [θ, θ̇], metres per (rad, rad/s).
        L: (2, 2) observer gains, (rad, rad/s) per metre of ZMP innovation.
        kp: (2,) proportional ZMP gain (m of COM per m of ZMP).
        ki: (2,) integral ZMP gain (m of COM per m·s of ZMP).
        u_max: (2,) bound on the COM shift (metres).
        dt: control sample time (s) the gains were designed for (static).
    """

    K: jax.Array
    L: jax.Array
    kp: jax.Array
    ki: jax.Array
    u_max: jax.Array
    dt: float = dataclasses.field(metadata=dict(static=True), default=0.004)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ControllerState:
    """Per-plane controller memory: x̂ (2, 2), ZMP integral z (2,), last command u (2,) in metres."""

    xhat: jax.Array
    z: jax.Array
    u: jax.Array

    @staticmethod
    def zeros(dtype=None) -> ControllerState:
        return ControllerState(jnp.zeros((2, 2), dtype), jnp.zeros((2,), dtype), jnp.zeros((2,), dtype))


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class DesignParams:
    """Pole-placement design of Fig. 9–10, per plane (arrays of shape (2,)).

    Attributes:
        wn, zeta: natural frequency (rad/s) and damping ratio of the damped
            closed-loop pole pair (the paper's "improved damped" poles).
        wn_obs, zeta_obs: the observer's pole pair.
        kp, ki: PI ZMP compensator gains.
        u_max: bound on the COM shift (metres).
    """

    wn: jax.Array
    zeta: jax.Array
    wn_obs: jax.Array
    zeta_obs: jax.Array
    kp: jax.Array
    ki: jax.Array
    u_max: jax.Array


@full_precision
def design_gains(plant_d: StateSpace, design: DesignParams) -> ControllerGains:
    """Ackermann gains for both planes from a pole design; differentiable in ``design``.

    ``plant_d`` holds both planes' discrete plants stacked on a leading axis of
    2 (A (2, 2, 2), B/C (2, 2), D (2,)).
    """
    K = jax.vmap(state_feedback_gain, in_axes=(0, 0, 0))(plant_d, design.wn, design.zeta)
    L = jax.vmap(observer_gain, in_axes=(0, 0, 0))(plant_d, design.wn_obs, design.zeta_obs)
    return ControllerGains(K=K, L=L, kp=design.kp, ki=design.ki, u_max=design.u_max, dt=plant_d.dt)


def open_loop_gains(u_max=0.1, dt: float = 0.004) -> ControllerGains:
    """All gains zero: the COM reference stays at 0 (the uncontrolled robot). ``u_max``: m, scalar or (2,)."""
    z = jnp.zeros((2,))
    return ControllerGains(K=jnp.zeros((2, 2)), L=jnp.zeros((2, 2)), kp=z, ki=z, u_max=z + u_max, dt=dt)


@full_precision
def plane_step(plant_d: StateSpace, K, L, kp, ki, u_max, xhat, z, u_prev, y):
    """One control tick for one plane (see the module docstring). Returns (u, xhat', z')."""
    dt = plant_d.dt
    r = -kp * y - ki * z
    u_raw = r - K @ xhat
    u = jnp.clip(u_raw, -u_max, u_max)
    saturated = jnp.abs(u_raw) > u_max
    z_new = jnp.where(saturated, z, z + dt * y)
    innov = y - plant_d.C @ xhat - plant_d.D * u_prev
    xhat_new = plant_d.A @ xhat + plant_d.B * u + L * innov
    return u, xhat_new, z_new


@full_precision
def controller_step(plant_d: StateSpace, gains: ControllerGains, state: ControllerState, y: jax.Array):
    """One tick for both planes: ``y`` (2,) measured ZMP (m) → (u (2,) COM reference in m, new state)."""
    u, xhat, z = jax.vmap(plane_step)(
        plant_d, gains.K, gains.L, gains.kp, gains.ki, gains.u_max, state.xhat, state.z, state.u, y
    )
    return u, ControllerState(xhat=xhat, z=z, u=u)


def validate_gains(gains: ControllerGains, dt: float) -> ControllerGains:
    """Eager check of shapes, finiteness and sample time; raise a ReachJaxError subclass."""
    shapes = {"K": (2, 2), "L": (2, 2), "kp": (2,), "ki": (2,), "u_max": (2,)}
    for name, shape in shapes.items():
        v = np.asarray(getattr(gains, name))
        if v.shape != shape:
            raise ShapeError(f"ControllerGains.{name} has shape {v.shape}, expected {shape}")
        if not np.all(np.isfinite(v)):
            raise InvalidParameterError(f"ControllerGains.{name} is not finite: {v.tolist()}")
    if np.any(np.asarray(gains.u_max) <= 0):
        raise InvalidParameterError("ControllerGains.u_max must be positive")
    if abs(gains.dt - dt) > 1e-12:
        raise InvalidParameterError(f"gains were designed for dt={gains.dt} s but the controller runs at dt={dt} s")
    return gains
