"""Whole-body posture: the selected pelvis tasks Θ and arm angles as a full MuJoCo ``qpos``.

A weighted Gauss–Newton (Levenberg–Marquardt damped) whole-body IK in JAX
on MJX's forward kinematics (``mjx.kinematics``, ``mjx.com_pos``), a fixed
iteration budget, vmapped over lanes. Its tasks, in decreasing weight (the
weighted form of the task-priority IK of the paper's §1):

1. both feet where they were (position and orientation of the sole sites);
2. the palm at the target;
3. the COM's floor projection at the centre of the support polygon;
4. the torso at the pose the simplified model gives it: F at
   Trans_z(θ01 + θ1) R_y(θ2) R_z(θ3) (eq. 2.4), the torso rigid with F;
5. the palm orientation the posture selection chose, and a small pull of
   every joint toward its seed (the keyframe; the selected arm angles).

The COM and the torso tasks conflict when the robot leans far: the weights
let the torso give way (the hips move back), and :func:`verify` reports what
was achieved, measured with C MuJoCo (``mj_kinematics``): palm error,
manipulability √det(JJᵀ) of the arm at the result (eq. 2.1), foot drift and
the COM's margin inside the support polygon.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from reach_jax._util import mjx as _mjx
from reach_jax._util.linalg import full_precision
from reach_jax.balance.zmp import polygon_margin
from reach_jax.humanoid.rig import Rig, rig
from reach_jax.kinematics import arm_fk, pelvis_rotation
from reach_jax.robot import HumanoidModel, check_hand


@dataclasses.dataclass(frozen=True)
class WholeBodyOptions:
    """Static settings of the whole-body IK (weights are per task row, dimensionless)."""

    n_iter: int = 60
    damping: float = 1e-2
    w_foot: float = 300.0
    w_hand: float = 300.0
    w_com: float = 300.0
    w_torso_pos: float = 1.0
    w_torso_rot: float = 1.0
    w_hand_rot: float = 0.3
    w_posture: float = 0.05
    max_step: float = 0.2


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class WholeBodyPosture:
    """A whole-body posture; leading axes are lanes.

    Attributes:
        qpos: (..., nq) MuJoCo joint positions.
        hand_error: (...,) palm-to-target distance (m) by MJX's kinematics.
        foot_drift: (...,) largest foot-site displacement from the reference (m).
        com_margin: (...,) COM floor projection's distance inside the support polygon (m, > 0 inside).
        torso_error: (...,) torso position error from eq. 2.4's pose (m).
    """

    qpos: jax.Array
    hand_error: jax.Array
    foot_drift: jax.Array
    com_margin: jax.Array
    torso_error: jax.Array


def _quat_mul(a, b):
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return jnp.stack(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )


def _quat_exp(w):
    """Unit quaternion of the rotation vector ``w`` (3,), smooth at 0."""
    a2 = jnp.sum(w * w)
    a = jnp.sqrt(a2 + 1e-30)
    s = jnp.where(a2 > 1e-12, jnp.sin(0.5 * a) / a, 0.5 - a2 / 48.0)
    return jnp.concatenate([jnp.cos(0.5 * a)[None], s * w])


def _rot_error(R, R_target):
    """(3,) ½ Σ_i r_i × r_t,i: the orientation error (rad for small errors), world frame."""
    return 0.5 * jnp.sum(jnp.cross(R.T, R_target.T), axis=0)


def _integrate(rg: Rig, qpos, delta):
    """qpos ⊕ delta: root position += δp, root quaternion ∘ exp(δω) (body frame), hinges += δq, clipped."""
    a = rg.root_qadr
    quat = _quat_mul(qpos[a + 3 : a + 7], _quat_exp(delta[3:6]))
    quat = quat / jnp.linalg.norm(quat)
    q = qpos.at[a : a + 3].add(delta[:3]).at[a + 3 : a + 7].set(quat)
    idx = jnp.asarray(rg.joint_qadr)
    lo, hi = jnp.asarray(rg.joint_range[:, 0], q.dtype), jnp.asarray(rg.joint_range[:, 1], q.dtype)
    return q.at[idx].set(jnp.clip(q[idx] + delta[6:], lo, hi))


def targets_of(rg: Rig, theta, q_arm, target, hand: str):
    """World targets of the torso pose, the palm point and the palm orientation for one lane."""
    dtype = theta.dtype
    R = pelvis_rotation(theta)
    o = jnp.asarray(rg.origin, dtype)
    F = jnp.stack([o[0], o[1], rg.robot.theta01.astype(dtype) + theta[0]])
    torso_pos = F + R @ jnp.asarray(rg.torso_pos_F, dtype)
    torso_R = R @ jnp.asarray(rg.torso_R_F, dtype)
    _, R_chain = arm_fk(q_arm, rg.robot.astype(dtype).arm_for(hand))
    palm_R = R @ R_chain @ jnp.asarray(rg.R_palm0[hand], dtype)
    palm = target + jnp.stack([o[0], o[1], jnp.zeros((), dtype)])
    return torso_pos, torso_R, palm, palm_R


def seed_qpos(rg: Rig, q_arm, hand: str):
    """(nq,) the keyframe pose with ``hand``'s arm at the selected angles (MJCF convention)."""
    q = jnp.asarray(rg.qpos_home, q_arm.dtype)
    mj = jnp.asarray(rg.arm_sign[hand], q_arm.dtype) * q_arm + jnp.asarray(rg.arm_offset[hand], q_arm.dtype)
    return q.at[jnp.asarray(rg.arm_qadr[hand])].set(mj)


@full_precision
def whole_body_one(rg: Rig, mx, theta, q_arm, target, hand: str = "right", options=WholeBodyOptions(), payload=0.0):
    """One lane: Θ (3,), arm angles (7,) in ``robot.arm_for(hand)``'s convention, target (3,) m → WholeBodyPosture.

    ``payload`` (kg) held at the palm joins the COM task: the COM of robot and
    payload goes over the support polygon's centre.
    """
    mjx = _mjx.mjx()

    check_hand(hand)
    dtype = theta.dtype
    torso_pos, torso_R, palm, palm_R = targets_of(rg, theta, q_arm, target, hand)
    q_seed = seed_qpos(rg, q_arm, hand)
    feet = jnp.asarray(rg.foot_sites)
    foot_p0, foot_R0 = jnp.asarray(rg.foot_pos0, dtype), jnp.asarray(rg.foot_R0, dtype)
    support = jnp.asarray(rg.support, dtype)
    centre = jnp.mean(support, axis=0)
    site = rg.palm_site[hand]
    d0 = mjx.make_data(mx)
    o = options
    w = jnp.concatenate(
        [
            jnp.full(12, o.w_foot),
            jnp.full(3, o.w_hand),
            jnp.full(2, o.w_com),
            jnp.full(3, o.w_torso_pos),
            jnp.full(3, o.w_torso_rot),
            jnp.full(3, o.w_hand_rot),
            jnp.full(rg.joint_qadr.size, o.w_posture),
        ]
    ).astype(dtype)
    idx = jnp.asarray(rg.joint_qadr)
    m_robot = float(np.sum(rg.m.body_mass))

    def com_with(d, palm_pos):
        return (m_robot * d.subtree_com[rg.root_body] + payload * palm_pos) / (m_robot + payload)

    def tasks(qpos):
        d = mjx.kinematics(mx, d0.replace(qpos=qpos))
        d = mjx.com_pos(mx, d)
        fp = d.site_xpos[feet]
        fR = d.site_xmat[feet].reshape(2, 3, 3)
        e_feet = jnp.concatenate([(fp - foot_p0).ravel(), jax.vmap(_rot_error)(fR, foot_R0).ravel()])
        e_hand = d.site_xpos[site] - palm
        e_com = com_with(d, d.site_xpos[site])[:2] - centre
        e_tp = d.xpos[rg.torso_body] - torso_pos
        e_tr = _rot_error(d.xmat[rg.torso_body].reshape(3, 3), torso_R)
        e_hr = _rot_error(d.site_xmat[site].reshape(3, 3), palm_R)
        return jnp.concatenate([e_feet, e_hand, e_com, e_tp, -e_tr, -e_hr, qpos[idx] - q_seed[idx]]), d

    def step(qpos, _):
        def r_of(delta):
            return tasks(_integrate(rg, qpos, delta))[0]

        zero = jnp.zeros(6 + idx.size, dtype)
        r = r_of(zero)
        J = jax.jacfwd(r_of)(zero)
        Jw = J * w[:, None]
        H = J.T @ Jw + o.damping * jnp.eye(zero.size, dtype=dtype)
        delta = -jnp.linalg.solve(H, Jw.T @ r)
        delta = delta * jnp.minimum(1.0, o.max_step / jnp.maximum(jnp.max(jnp.abs(delta)), 1e-12))
        return _integrate(rg, qpos, delta), None

    qpos, _ = jax.lax.scan(step, q_seed, None, length=o.n_iter)
    r, d = tasks(qpos)
    drift = jnp.max(jnp.linalg.norm(d.site_xpos[feet] - foot_p0, axis=-1))
    return WholeBodyPosture(
        qpos=qpos,
        hand_error=jnp.linalg.norm(r[12:15]),
        foot_drift=drift,
        com_margin=polygon_margin(com_with(d, d.site_xpos[site])[:2], support),
        torso_error=jnp.linalg.norm(r[17:20]),
    )


@functools.cache
def _batched(rg: Rig, hand: str, options: WholeBodyOptions):
    return _mjx.jit(
        jax.vmap(lambda mx, t, q, p, w: whole_body_one(rg, mx, t, q, p, hand, options, w), (None, 0, 0, 0, 0))
    )


@functools.cache
def _mjx_model(rg: Rig):
    mjx = _mjx.mjx()

    return mjx.put_model(rg.m)


def whole_body_posture(
    robot: HumanoidModel,
    theta,
    q_arm,
    targets,
    hand: str = "right",
    options: WholeBodyOptions = WholeBodyOptions(),
    payload=0.0,
) -> WholeBodyPosture:
    """Full postures for a batch of selected postures (the one batching boundary).

    Args:
        robot: a model from an MJCF (:func:`reach_jax.humanoid.g1`, ...).
        theta: (N, 3) pelvis tasks; q_arm: (N, 7) arm angles in
            ``robot.arm_for(hand)``'s convention (``PostureSolution.q_arm``);
            targets: (N, 3) reaching points in the posture frame (m).
        payload: scalar or (N,) kg held at the palm (counted in the COM task).
    """
    from reach_jax._util import validate

    check_hand(hand)
    rg = rig(robot)
    targets = validate.points(targets)
    n = targets.shape[0]
    dtype = validate.float_dtype(theta, q_arm, targets)
    theta = jnp.asarray(validate.per_lane(theta, n, "theta", 3), dtype)
    q_arm = jnp.asarray(validate.per_lane(q_arm, n, "q_arm", 7), dtype)
    targets = jnp.asarray(targets, dtype)
    payload = jnp.asarray(validate.per_lane(payload, n, "payload"), dtype)
    validate.nonnegative(payload, "payload")
    mx = jax.tree.map(lambda x: x.astype(dtype) if jnp.issubdtype(x.dtype, jnp.floating) else x, _mjx_model(rg))
    return _batched(rg, hand, options)(mx, theta, q_arm, targets, payload)


@dataclasses.dataclass(frozen=True)
class Verification:
    """A whole-body posture measured by C MuJoCo (``mj_kinematics``, ``mj_jacSite``); numpy, per lane.

    Attributes:
        hand_error: palm-to-target distance (m).
        mm: the arm's manipulability √det(JJᵀ) at the posture (eq. 2.1), J the
            palm's 6×7 Jacobian in the arm's joints.
        foot_drift: largest foot-site displacement (m) and foot_tilt: largest
            sole rotation (rad) from the reference.
        com_margin: COM floor projection inside the support polygon (m).
    """

    hand_error: np.ndarray
    mm: np.ndarray
    foot_drift: np.ndarray
    foot_tilt: np.ndarray
    com_margin: np.ndarray


def verify(robot: HumanoidModel, qpos, targets, hand: str = "right", payload=0.0) -> Verification:
    """Measure (N, nq) whole-body postures with C MuJoCo's own kinematics against (N, 3) targets.

    ``payload`` (kg, scalar or (N,)) at the palm is counted in the COM margin, as in the IK.
    """
    rg = rig(robot)
    qpos = np.atleast_2d(np.asarray(qpos, np.float64))
    targets = np.atleast_2d(np.asarray(targets, np.float64))
    m = rg.m
    d = mujoco.MjData(m)
    site = rg.palm_site[hand]
    dofs = np.array([m.jnt_dofadr[m.jnt_qposadr.tolist().index(a)] for a in rg.arm_qadr[hand]])
    out = {k: [] for k in ("hand_error", "mm", "foot_drift", "foot_tilt", "com_margin")}
    loads = np.broadcast_to(np.asarray(payload, np.float64), (qpos.shape[0],))
    m_robot = float(np.sum(m.body_mass))
    for q, t, load in zip(qpos, targets, loads):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        mujoco.mj_jacSite(m, d, jp, jr, site)
        J = np.concatenate([jp, jr])[:, dofs]
        out["hand_error"].append(np.linalg.norm(d.site_xpos[site] - rg.to_world(t)))
        out["mm"].append(np.sqrt(max(np.linalg.det(J @ J.T), 0.0)))
        fp = d.site_xpos[rg.foot_sites]
        out["foot_drift"].append(np.max(np.linalg.norm(fp - rg.foot_pos0, axis=-1)))
        tilt = [
            np.arccos(np.clip((np.trace(R0.T @ d.site_xmat[s].reshape(3, 3)) - 1) / 2, -1, 1))
            for s, R0 in zip(rg.foot_sites, rg.foot_R0)
        ]
        out["foot_tilt"].append(max(tilt))
        com = (m_robot * d.subtree_com[rg.root_body] + load * d.site_xpos[site]) / (m_robot + load)
        out["com_margin"].append(float(polygon_margin(com[:2], rg.support)))
    return Verification(**{k: np.asarray(v) for k, v in out.items()})
