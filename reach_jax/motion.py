"""Reaching motions: joint-space trajectories from the initial to the selected posture (§2.3, §4.1, Fig. 5–6).

Every joint, the three pelvis tasks and the seven arm joints, follows the same
sinusoidal time scaling (§4.1: "a simple sinusoidal function")

    x(t) = x0 + s(t/T) (x1 − x0),   s(u) = (1 − cos πu)/2,

so velocities are zero at both ends and the peak speed of joint i is
π|Δx_i|/(2T). The duration is stretched past the requested T where a joint
would exceed its speed limit: T = max(T_req, max_i π|Δx_i|/(2 v_i)). Joint
limits hold along the motion because each joint moves monotonically between
two values inside its box. The manipulability of the arm (eq. 2.1) along the
motion is Fig. 6.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from reach_jax._util import validate as V
from reach_jax.energy import time_scaling
from reach_jax.errors import InvalidParameterError, ShapeError
from reach_jax.kinematics import arm_fk, pelvis_rotation, shoulder_position
from reach_jax.manipulability import manipulability
from reach_jax.robot import Hand, HumanoidModel, check_hand, drc_hubo
from reach_jax.status import Status


@dataclasses.dataclass(frozen=True)
class MotionOptions:
    """Static settings of a reaching motion (hashable).

    Attributes:
        samples: time samples K along the motion, ends included (≥ 2).
        duration: requested motion time T (s); stretched where a speed limit requires.
        pelvis_speed: speed limits of (θ1 [m/s], θ2 [rad/s], θ3 [rad/s]).
        arm_speed: speed limit of each arm joint (rad/s): one value or seven.
            The defaults are estimates for a DRC-Hubo-sized robot moving
            carefully, not its motors' maxima.
    """

    samples: int = 51
    duration: float = 2.0
    pelvis_speed: tuple[float, float, float] = (0.15, 0.5, 0.5)
    arm_speed: float | tuple[float, ...] = 1.0

    def __post_init__(self):
        if int(self.samples) != self.samples or self.samples < 2:
            raise InvalidParameterError(f"MotionOptions.samples must be an integer ≥ 2, got {self.samples!r}")
        if not self.duration > 0:
            raise InvalidParameterError(f"MotionOptions.duration must be > 0 s, got {self.duration!r}")
        speeds = self.speed_limits()
        if speeds.shape != (10,) or not np.all(speeds > 0):
            raise InvalidParameterError("MotionOptions: speed limits must be 3 pelvis and 1 or 7 arm values, all > 0")

    def speed_limits(self) -> np.ndarray:
        """(10,) limits of (θ1, θ2, θ3, q1..q7)."""
        arm = np.asarray(self.arm_speed, float)
        if arm.ndim == 0:
            arm = np.full(7, float(arm))
        pelvis = np.asarray(self.pelvis_speed, float)
        if arm.shape != (7,) or pelvis.shape != (3,):
            return np.zeros(0)
        return np.concatenate([pelvis, arm])


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Motion:
    """A reaching motion; leading axes are the batch (absent for one motion).

    Attributes:
        t: (..., K) time (s), from 0 to ``duration``.
        theta: (..., K, 3) pelvis tasks (m, rad, rad). theta_dot: (..., K, 3) their rates.
        q_arm: (..., K, 7) arm joints (rad). q_dot: (..., K, 7) rad/s.
        mm: (..., K) arm manipulability √det(JJᵀ) (eq. 2.1) along the motion (Fig. 6).
        hand: (..., K, 3) palm position in the world frame (m).
        duration: (...,) T (s). stretched: (...,) True where a speed limit lengthened T.
        status: (...,) the posture's :class:`Status`; motions to invalid postures are NaN.
    """

    t: jax.Array
    theta: jax.Array
    theta_dot: jax.Array
    q_arm: jax.Array
    q_dot: jax.Array
    mm: jax.Array
    hand: jax.Array
    duration: jax.Array
    stretched: jax.Array
    status: jax.Array


def motion_duration(delta: jax.Array, limits: jax.Array, requested: float) -> jax.Array:
    """T = max(T_req, max_i π|Δx_i|/(2 v_i)) (s): the sinusoid's peak speed is π|Δx|/(2T)."""
    return jnp.maximum(requested, jnp.max(0.5 * math.pi * jnp.abs(delta) / limits))


def reaching_motion(
    theta0: jax.Array,
    theta1: jax.Array,
    q0: jax.Array,
    q1: jax.Array,
    robot: HumanoidModel,
    hand: Hand = "right",
    options: MotionOptions = MotionOptions(),
    status: jax.Array | int = Status.CONVERGED,
) -> Motion:
    """One reaching motion (Θ0, q0) → (Θ1, q1) with sinusoidal time scaling (§4.1).

    Args:
        theta0, theta1: (3,) initial and selected pelvis tasks. q0, q1: (7,) arm joints (rad).
        status: the selected posture's status; an invalid one gives a NaN motion.
    """
    dt = theta1.dtype
    x0, x1 = jnp.concatenate([theta0, q0]), jnp.concatenate([theta1, q1])
    delta = x1 - x0
    limits = jnp.asarray(options.speed_limits(), dt)
    T = motion_duration(delta, limits, options.duration)
    u = jnp.linspace(0.0, 1.0, options.samples, dtype=dt)
    s, ds = time_scaling(u, "sinusoid")
    ds = ds / T
    x = x0[None, :] + s[:, None] * delta[None, :]
    xd = ds[:, None] * delta[None, :]
    arm = jax.tree_util.tree_map(lambda a: jnp.asarray(a, dt), robot.arm_for(hand))
    r = robot.astype(dt)

    def at(xk):
        th, q = xk[:3], xk[3:]
        palm, _ = arm_fk(q, arm)
        return manipulability(q, arm), shoulder_position(th, r, hand) + pelvis_rotation(th) @ palm

    mm, palm = jax.vmap(at)(x)
    ok = Status.is_ok_jax(jnp.asarray(status)) & jnp.all(jnp.isfinite(delta))
    nan = jnp.asarray(jnp.nan, dt)

    def mask(a):
        return jnp.where(ok, a, nan)

    return Motion(
        t=mask(u * T),
        theta=mask(x[:, :3]),
        theta_dot=mask(xd[:, :3]),
        q_arm=mask(x[:, 3:]),
        q_dot=mask(xd[:, 3:]),
        mm=mask(mm),
        hand=mask(palm),
        duration=mask(T),
        stretched=ok & (T > options.duration),
        status=jnp.asarray(status, jnp.int32),
    )


@functools.partial(jax.jit, static_argnames=("hand", "options"))
def _motions_batch(theta0, theta1, q0, q1, status, robot, hand, options):
    def one(a, b, c, d, s):
        return reaching_motion(a, b, c, d, robot, hand, options, s)

    return jax.vmap(one)(theta0, theta1, q0, q1, status)


def reaching_motions(
    solution,
    theta0=None,
    q0=None,
    robot: HumanoidModel | None = None,
    hand: Hand = "right",
    options: MotionOptions | None = None,
) -> Motion:
    """Reaching motions to a batch of selected postures (Fig. 5–6), jitted and vmapped.

    Args:
        solution: a :class:`reach_jax.PostureSolution` from :func:`reach_jax.select_postures`
            (one hand; it must carry ``q_arm``).
        theta0: (3,) or (N, 3) initial pelvis tasks; default standing (zeros).
        q0: (7,) or (N, 7) initial arm joints (rad); default zeros (the arm
            hanging straight down).
        robot: default :func:`reach_jax.drc_hubo`.

    Returns:
        :class:`Motion` with leading axis N.
    """
    check_hand(hand)
    robot = (robot if robot is not None else drc_hubo()).validate()
    options = options or MotionOptions()
    if solution.q_arm is None:
        raise ShapeError("solution has no arm angles: use select_postures (not solve_pelvis) to get q_arm")
    th1 = np.asarray(solution.theta)
    q1 = np.asarray(solution.q_arm)
    if th1.ndim == 1:
        th1, q1, status = th1[None], q1[None], np.asarray(solution.status)[None]
    else:
        status = np.asarray(solution.status)
    if th1.ndim != 2 or th1.shape[-1] != 3 or q1.shape != (th1.shape[0], 7):
        raise ShapeError(f"solution: expected theta (N, 3) and q_arm (N, 7) (one hand), got {th1.shape}, {q1.shape}")
    n = th1.shape[0]
    th0 = V.per_lane(theta0, n, "theta0", 3, default=np.zeros(3))
    qa0 = V.per_lane(q0, n, "q0", 7, default=np.zeros(7))
    lo, hi = np.asarray(robot.theta_min), np.asarray(robot.theta_max)
    qlo, qhi = np.asarray(robot.arm.q_min), np.asarray(robot.arm.q_max)
    if np.any((th0 < lo - 1e-9) | (th0 > hi + 1e-9)):
        raise InvalidParameterError("theta0: outside the robot's pelvis bounds theta_min/theta_max")
    if np.any((qa0 < qlo - 1e-9) | (qa0 > qhi + 1e-9)):
        raise InvalidParameterError("q0: outside the arm's joint limits")
    dt = th1.dtype if th1.dtype in (np.float32, np.float64) else np.float32
    to = functools.partial(V.to_jax, dtype=dt)
    return _motions_batch(
        to(th0), to(th1), to(qa0), to(q1), jnp.asarray(status, jnp.int32), robot.astype(dt), hand, options
    )
