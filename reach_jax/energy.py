"""Simplified pelvis-task torques r_i (eq. 2.14) and the energy integral E_T (eq. 2.13–2.15).

The simplified model of Fig. 2 as point masses (all heights in metres, world
frame, ``C = (0, 0, θ1 + θ01)`` the pelvis point, ``R = R_y(θ2) R_z(θ3)`` the
torso orientation of eq. 2.4):

* the trunk, ``m_upper − n·m_arm`` at ``C + R (0, 0, trunk_com·lb)`` (the arm
  that does not reach is lumped with it);
* each reaching arm, ``m_arm`` at ``P + R (arm_com·v)``, where P is its
  shoulder (eq. 2.6) and v the shoulder-to-hand vector in the torso frame;
* the payload (the obstacle, split between the hands) at ``P + R v``;
* the legs, ``leg_lift·(m_total − m_upper)`` at C: the share of the leg mass
  that rises and falls with the pelvis when the knees bend.

The arm is held in its final configuration relative to the torso for the
whole motion: v is fixed at the end posture, ``v = R(Θ)ᵀ (T − P(Θ))``, so
that ‖v‖ = l0 on the constraint 2.7.2.

The generalised forces the pelvis tasks must supply to hold a posture are the
gradient of the potential, ``r(Θ) = ∂V/∂Θ`` with ``V = g Σ m_k z_k(Θ)``
(eq. 2.14): r_1 is a force (N) along the height task, r_2 and r_3 are
torques (N·m) about the pitch and yaw axes. Accelerations, joint friction and
the arm's own joints are neglected, as the paper does ("simplified torque
equations ... only associated with the posture").

With the torso-frame first moments (X, Y, Z) = Σ m_k p_k of the carried
masses (p_k relative to C) and M the mass that moves with θ1, the height of a
torso point is z = θ1 + θ01 + (−s2(c3 x − s3 y) + c2 z), so in closed form

    V  = g [M (θ1 + θ01) − s2 (c3 X − s3 Y) + c2 Z]
    r1 = g M,   r2 = −g [c2 (c3 X − s3 Y) + s2 Z],   r3 = g s2 (s3 X + c3 Y).

Energy measures of a motion Θ(t) from Θa to Θb over T seconds, with
``Θ(t) = Θa + s(t/T)(Θb − Θa)`` and s a time scaling (ramp: s(u) = u, the
paper; sinusoid: s(u) = (1 − cos πu)/2, the experiments of §4.1):

* ``"signed"``: ∫ Σ r_i θ̇_i dt (eq. 2.13/2.14). Since r = ∇V this is exactly
  V(Θb) − V(Θa), whatever the path or profile (docs/derivations.md#signed-positive-and-squared-work);
* ``"positive"``: ∫ Σ_i max(r_i θ̇_i, 0) dt, motors that do not recover energy.
  It does not depend on the profile either (s is monotone). It is an L1-like
  cost (r_1 = gM is constant, so the height term is gM|Δθ1| on the way up),
  with a kink wherever a task does not move; ``smoothing`` ε replaces
  max(p, 0) by (p + √(p² + ε²))/2 ≥ max(p, 0) per node so that the KKT–LM
  solver sees a smooth function (it overestimates by at most 3ε/2 per motion);
  ε = 0 is the exact, non-smooth measure;
* ``"squared"``: ∫ Σ_i r_i² dt, a copper-loss proxy (N²·s and N²·m²·s summed);
  the only one of the three that depends on T and on the profile.

The integral is the midpoint rule with N nodes in u = t/T (eq. 2.15, whose
printed form has an extra factor T/N and sums from k = 0 to N, docs/derivations.md#eq-215-energy-integral; the
paper's left sum is first order, the midpoint rule second order).
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp

from reach_jax.errors import InvalidParameterError, UnknownNameError
from reach_jax.kinematics import pelvis_rotation
from reach_jax.robot import HumanoidModel

GRAVITY = 9.81
"""m/s²."""

MEASURES = ("signed", "positive", "squared")
PROFILES = ("ramp", "sinusoid")
CYCLES = ("reach", "round_trip")


@dataclasses.dataclass(frozen=True)
class EnergyOptions:
    """Static settings of the energy model and integral (hashable; changing one recompiles).

    Attributes:
        measure: "signed" (the paper), "positive" or "squared" (module docstring).
        profile: time scaling of the motion, "ramp" (the paper, eq. 2.15) or
            "sinusoid" (§4.1).
        cycle: "reach", the motion Θ0 → Θ with the payload in the hand; or
            "round_trip", Θ0 → Θ empty-handed then Θ → Θ0 carrying the
            payload (reach, grasp, lift: the obstacle removal of §4.1).
        n_steps: midpoint nodes N of eq. 2.15 per motion.
        duration: motion time T (s) of each leg; only "squared" depends on it.
        trunk_com: trunk COM height above the hip-pitch axis as a fraction of lb.
        arm_com: arm COM position along the shoulder-to-hand vector (fraction).
        leg_lift: fraction of the leg mass (m_total − m_upper) that moves with θ1.
        smoothing: ε (J) of the smoothed positive part for "positive"; 0 is
            exact. A larger ε lets more lanes converge and blurs the kink more
            (2 J: about 5 mm of height or 1.5° of pitch); figures:
            benchmarks/RESULTS.md, "Why the defaults".
    """

    measure: str = "positive"
    profile: str = "sinusoid"
    cycle: str = "round_trip"
    n_steps: int = 16
    duration: float = 2.0
    trunk_com: float = 0.5
    arm_com: float = 0.4
    leg_lift: float = 0.5
    smoothing: float = 2.0

    def __post_init__(self):
        for name, allowed in (("measure", MEASURES), ("profile", PROFILES), ("cycle", CYCLES)):
            if getattr(self, name) not in allowed:
                raise UnknownNameError(f"EnergyOptions.{name}: {getattr(self, name)!r} is not one of {allowed}")
        if int(self.n_steps) != self.n_steps or self.n_steps < 1:
            raise InvalidParameterError(f"EnergyOptions.n_steps must be a positive integer, got {self.n_steps!r}")
        if not self.duration > 0:
            raise InvalidParameterError(f"EnergyOptions.duration must be > 0 s, got {self.duration!r}")
        if not self.smoothing >= 0:
            raise InvalidParameterError(f"EnergyOptions.smoothing must be ≥ 0 J, got {self.smoothing!r}")
        for name in ("trunk_com", "arm_com", "leg_lift"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise InvalidParameterError(f"EnergyOptions.{name} must lie in [0, 1], got {v!r}")

    def scale(self, robot: HumanoidModel) -> jax.Array:
        """The energy unit of the solver's objective: J for work (m_total·g·1 m), N²·s for "squared"."""
        w = robot.m_total * GRAVITY
        return w * w * 1.0 if self.measure == "squared" else w


# ----------------------------------------------------------------------------- the simplified body


def body_points(theta, hand_offsets, payload, robot: HumanoidModel, d12s, options: EnergyOptions = EnergyOptions()):
    """Point masses of the simplified model at posture Θ (module docstring).

    Args:
        theta: (3,) pelvis tasks (m, rad, rad).
        hand_offsets: (n, 3) shoulder-to-hand vectors v_j in the torso frame (m), one per reaching hand.
        payload: payload mass (kg), split equally between the hands.
        d12s: (n,) signed shoulder offsets of the reaching hands (m).

    Returns:
        ``(masses (K,), positions (K, 3))`` in kg and m, K = 2 + 2n.
    """
    n = hand_offsets.shape[0]
    dt = theta.dtype
    C = jnp.stack([jnp.zeros((), dt), jnp.zeros((), dt), theta[0] + robot.theta01])
    R = pelvis_rotation(theta)
    z = jnp.zeros((), dt)
    masses = [options.leg_lift * (robot.m_total - robot.m_upper), robot.m_upper - n * robot.m_arm]
    points = [C, C + R @ jnp.stack([z, z, options.trunk_com * robot.lb])]
    for j in range(n):
        P = C + R @ jnp.stack([z, d12s[j], robot.lb + z])
        v = R @ hand_offsets[j]
        masses += [robot.m_arm, payload / n]
        points += [P + options.arm_com * v, P + v]
    return jnp.stack([jnp.asarray(m, dt) for m in masses]), jnp.stack(points)


def potential(theta, hand_offsets, payload, robot: HumanoidModel, d12s, options: EnergyOptions = EnergyOptions()):
    """Gravitational potential V(Θ) = g Σ m_k z_k (J) of the simplified model; scalar."""
    m, p = body_points(theta, hand_offsets, payload, robot, d12s, options)
    return GRAVITY * jnp.sum(m * p[:, 2])


def carried_moments(hand_offsets, payload, robot: HumanoidModel, d12s, options: EnergyOptions = EnergyOptions()):
    """(M, X, Y, Z): the mass that moves with θ1 (kg) and the torso-frame first moments (kg·m) about C.

    These are fixed during a motion (the arm is held, module docstring), so
    r(Θ) along the motion costs a few sines and cosines per node.
    """
    m, p = body_points(jnp.zeros(3, hand_offsets.dtype), hand_offsets, payload, robot, d12s, options)
    p = p - jnp.stack([0.0, 0.0, robot.theta01]).astype(p.dtype)  # relative to C at Θ = 0 (torso frame)
    first = jnp.sum(m[:, None] * p, axis=0)
    return jnp.sum(m), first[0], first[1], first[2]


def torques_from_moments(theta, moments):
    """r(Θ) (3,) from :func:`carried_moments` (closed form, module docstring): N, N·m, N·m."""
    M, X, Y, Z = moments
    s2, c2, s3, c3 = jnp.sin(theta[1]), jnp.cos(theta[1]), jnp.sin(theta[2]), jnp.cos(theta[2])
    r1 = GRAVITY * M * jnp.ones_like(s2)
    r2 = -GRAVITY * (c2 * (c3 * X - s3 * Y) + s2 * Z)
    r3 = GRAVITY * s2 * (s3 * X + c3 * Y)
    return jnp.stack([r1, r2, r3])


def pelvis_torques(theta, hand_offsets, payload, robot: HumanoidModel, d12s, options: EnergyOptions = EnergyOptions()):
    """r(Θ) of eq. 2.14: (3,) generalised gravity forces the pelvis tasks hold, ∂V/∂Θ, closed form.

    r_1 in N (height), r_2 and r_3 in N·m (pitch, yaw). Static: accelerations
    of the masses are neglected. Equal to ``jax.grad(potential)`` (tested).
    """
    return torques_from_moments(theta, carried_moments(hand_offsets, payload, robot, d12s, options))


def hand_offsets(theta, targets, robot: HumanoidModel, d12s) -> jax.Array:
    """(n, 3) v_j = R(Θ)ᵀ (T_j − P_j(Θ)): the hands' positions relative to their shoulders, torso frame (m)."""
    dt = theta.dtype
    z = jnp.zeros((), dt)
    C = jnp.stack([z, z, theta[0] + robot.theta01])
    R = pelvis_rotation(theta)
    return jnp.stack([R.T @ (targets[j] - C) - jnp.stack([z, d12s[j], robot.lb + z]) for j in range(targets.shape[0])])


# ----------------------------------------------------------------------------- the integral


def time_scaling(u, profile: str):
    """(s(u), ds/du) of the motion profile at normalised time u = t/T ∈ [0, 1]."""
    if profile == "ramp":
        return u, jnp.ones_like(u)
    if profile == "sinusoid":
        return 0.5 * (1.0 - jnp.cos(math.pi * u)), 0.5 * math.pi * jnp.sin(math.pi * u)
    raise UnknownNameError(f"unknown profile {profile!r}: expected one of {PROFILES}")


def motion_energy(
    theta_a, theta_b, hand_offsets, payload, robot: HumanoidModel, d12s, options: EnergyOptions = EnergyOptions()
):
    """E_T of one motion Θa → Θb (eq. 2.13–2.15, corrected), by the midpoint rule.

    Args:
        theta_a, theta_b: (3,) start and end pelvis tasks.
        hand_offsets: (n, 3) torso-frame hand vectors, held for the whole motion.
        payload: kg at the hands. d12s: (n,) signed shoulder offsets (m).

    Returns:
        Scalar: J for "signed" and "positive", N²·s (mixed with N²·m²·s) for "squared".
    """
    N = options.n_steps
    u = (jnp.arange(N, dtype=theta_a.dtype) + 0.5) / N
    s, ds = time_scaling(u, options.profile)
    delta = theta_b - theta_a
    thetas = theta_a[None, :] + s[:, None] * delta[None, :]
    moments = carried_moments(hand_offsets, payload, robot, d12s, options)
    r = jax.vmap(torques_from_moments, in_axes=(0, None))(thetas, moments)  # (N, 3)
    if options.measure == "squared":
        return options.duration * jnp.sum(r * r) / N
    power = r * delta[None, :] * ds[:, None]  # r_i θ̇_i · T, per unit u (J)
    if options.measure == "positive":
        eps = options.smoothing
        power = jnp.maximum(power, 0.0) if eps == 0 else 0.5 * (power + jnp.sqrt(power * power + eps * eps))
    return jnp.sum(power) / N


def posture_energy(
    theta, targets, theta0, payload, robot: HumanoidModel, d12s, options: EnergyOptions = EnergyOptions()
):
    """Energy of reaching posture Θ from Θ0 for targets T (m, 3): the objective term of the solver.

    ``cycle="reach"``: E(Θ0 → Θ) with the payload in the hands.
    ``cycle="round_trip"``: E(Θ0 → Θ, empty) + E(Θ → Θ0, payload).
    The arms are held at their final torso-frame configuration,
    ``v = hand_offsets(Θ, T)``, throughout.
    """
    v = hand_offsets(theta, targets, robot, d12s)
    if options.cycle == "reach":
        return motion_energy(theta0, theta, v, payload, robot, d12s, options)
    empty = jnp.zeros_like(jnp.asarray(payload, theta.dtype))
    go = motion_energy(theta0, theta, v, empty, robot, d12s, options)
    back = motion_energy(theta, theta0, v, payload, robot, d12s, options)
    return go + back
