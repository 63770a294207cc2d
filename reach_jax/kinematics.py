"""Shoulder position (eq. 2.4–2.6), arm forward kinematics and Jacobian.

All functions are single-instance and pure; leading batch dimensions are
handled by ``jax.vmap`` at the caller (``shoulder_position`` also broadcasts).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from reach_jax._util.linalg import full_precision
from reach_jax.robot import ArmChain, Hand, HumanoidModel


def rot_x(a: jax.Array) -> jax.Array:
    """(3, 3) rotation about x by ``a`` radians."""
    c, s = jnp.cos(a), jnp.sin(a)
    o, z = jnp.ones_like(a), jnp.zeros_like(a)
    return jnp.stack([jnp.stack([o, z, z]), jnp.stack([z, c, -s]), jnp.stack([z, s, c])])


def rot_y(a: jax.Array) -> jax.Array:
    """(3, 3) rotation about y by ``a`` radians."""
    c, s = jnp.cos(a), jnp.sin(a)
    o, z = jnp.ones_like(a), jnp.zeros_like(a)
    return jnp.stack([jnp.stack([c, z, s]), jnp.stack([z, o, z]), jnp.stack([-s, z, c])])


def rot_z(a: jax.Array) -> jax.Array:
    """(3, 3) rotation about z by ``a`` radians."""
    c, s = jnp.cos(a), jnp.sin(a)
    o, z = jnp.ones_like(a), jnp.zeros_like(a)
    return jnp.stack([jnp.stack([c, -s, z]), jnp.stack([s, c, z]), jnp.stack([z, z, o])])


@full_precision
def rot_xyz(rpy: jax.Array) -> jax.Array:
    """(3, 3) rotation R_x(r) R_y(p) R_z(y) for ``rpy`` = (r, p, y) radians (hand orientation)."""
    return rot_x(rpy[0]) @ rot_y(rpy[1]) @ rot_z(rpy[2])


@full_precision
def axis_angle(axis: jax.Array, q: jax.Array) -> jax.Array:
    """(3, 3) rotation by ``q`` radians about the unit ``axis`` (3,) (Rodrigues)."""
    k = jnp.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]], dtype=q.dtype)
    return jnp.eye(3, dtype=q.dtype) + jnp.sin(q) * k + (1.0 - jnp.cos(q)) * (k @ k)


@full_precision
def shoulder_position(theta: jax.Array, robot: HumanoidModel, hand: Hand = "right") -> jax.Array:
    """Shoulder position P^O (metres) of eq. 2.6.1–2.6.3, closed form.

    Args:
        theta: (..., 3) pelvis tasks (θ1 [m], θ2 [rad], θ3 [rad]).
        robot: the model; ``hand`` picks the sign of d12.

    Returns:
        (..., 3) shoulder position in the world frame.
    """
    d12 = robot.d12_signed(hand)
    t1, t2, t3 = theta[..., 0], theta[..., 1], theta[..., 2]
    s2, c2, s3, c3 = jnp.sin(t2), jnp.cos(t2), jnp.sin(t3), jnp.cos(t3)
    px = robot.lb * s2 - d12 * c2 * s3
    py = d12 * c3
    pz = t1 + robot.theta01 + robot.lb * c2 + d12 * s2 * s3
    return jnp.stack([px, py, pz], axis=-1)


@full_precision
def pelvis_rotation(theta: jax.Array) -> jax.Array:
    """(3, 3) torso orientation R_y(θ2) R_z(θ3) of eq. 2.4 (world from torso)."""
    return rot_y(theta[1]) @ rot_z(theta[2])


@full_precision
def shoulder_transform(theta: jax.Array, robot: HumanoidModel, hand: Hand = "right") -> jax.Array:
    """(4, 4) T_world_shoulder by the transform chain of eq. 2.4.

    Trans_z(θ1 + θ01) · R_y(θ2) · R_z(θ3) · Trans_y(d12) · Trans_z(lb), with the
    standing height θ01 folded into the first translation (docs/derivations.md#eq-24-shoulder-position).
    """
    dtype = theta.dtype

    def trans(v):
        return jnp.eye(4, dtype=dtype).at[:3, 3].set(v)

    def rot(r):
        return jnp.eye(4, dtype=dtype).at[:3, :3].set(r)

    zero = jnp.zeros((), dtype)
    d12 = jnp.asarray(robot.d12_signed(hand), dtype)
    return (
        trans(jnp.stack([zero, zero, theta[0] + robot.theta01]))
        @ rot(rot_y(theta[1]))
        @ rot(rot_z(theta[2]))
        @ trans(jnp.stack([zero, d12, zero]))
        @ trans(jnp.stack([zero, zero, jnp.asarray(robot.lb, dtype)]))
    )


@full_precision
def arm_frames(q: jax.Array, arm: ArmChain) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
    """Joint positions and axes of the arm, and the palm pose, in the shoulder frame.

    Args:
        q: (7,) joint angles (radians).

    Returns:
        ``(p_joints (7, 3), a_joints (7, 3), p_palm (3,), R_palm (3, 3))``; lengths in metres.
    """
    dtype = q.dtype
    axes = jnp.asarray(arm.axes, dtype)
    offsets = jnp.asarray(arm.offsets, dtype)
    R = jnp.eye(3, dtype=dtype)
    p = jnp.zeros(3, dtype)
    ps, as_ = [], []
    for i in range(7):
        p = p + R @ offsets[i]
        a = R @ axes[i]
        ps.append(p)
        as_.append(a)
        R = R @ axis_angle(axes[i], q[i])
    p = p + R @ offsets[7]
    return jnp.stack(ps), jnp.stack(as_), p, R


@full_precision
def arm_fk(q: jax.Array, arm: ArmChain) -> tuple[jax.Array, jax.Array]:
    """Palm position (3,) in metres and orientation (3, 3) in the shoulder frame for joints ``q`` (7,)."""
    _, _, p, R = arm_frames(q, arm)
    return p, R


@full_precision
def arm_jacobian(q: jax.Array, arm: ArmChain) -> jax.Array:
    """(6, 7) geometric Jacobian of the palm in the shoulder frame.

    Rows 0–2: linear velocity of the palm point (m/rad); rows 3–5: angular
    velocity (rad/rad). Column i is [a_i × (p_palm − p_i); a_i].
    """
    ps, as_, p, _ = arm_frames(q, arm)
    lin = jnp.cross(as_, p[None, :] - ps)
    return jnp.concatenate([lin, as_], axis=1).T
