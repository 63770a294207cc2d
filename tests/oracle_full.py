"""An independent float64 oracle for full posture selection (pelvis Θ and right-arm q together).

NumPy and SciPy only: nothing here imports reach_jax's kinematics, arm, solver, selection or table
code. The robot's numbers are read off a ``reach_jax.HumanoidModel`` (``d12, lb, theta01,
theta_min, theta_max, arm.axes, arm.offsets, arm.q_min, arm.q_max``) with ``np.asarray``.

The problem (right hand), written from its statement:

* Θ = (θ1 height offset, θ2 pitch, θ3 yaw) ∈ [theta_min, theta_max]; q ∈ [q_min, q_max] (7,).
* R_P = R_y(θ2) R_z(θ3); shoulder P = (0, 0, θ01 + θ1) + R_P (0, −d12, lb).
* Arm FK in the torso frame: R = I, p = 0; for each joint p += R off_i, p_i = p, a_i = R axis_i,
  R = R Rot(axis_i, q_i); palm p + R off_7, R_palm = R. Jacobian column i = [a_i × (p − p_i); a_i],
  MM = √det(J Jᵀ).
* T_local = R_Pᵀ (T − P), u = T_local / |T_local|, R_target = R_y(a) R_x(b) R_x(r) R_y(p) R_z(y) with
  b = asin(u_y), a = atan2(−u_x, −u_z).
* min Σ W_k (Θ_k − Θ0_k)² s.t. p_palm(q) = T_local, R_palm(q) = R_target, MM(q) ≥ mm_des, bounds.

Method (all targets at once):

1. Certified early exit: |p_palm(q)| ≤ Σ|offsets| (triangle inequality) and the hand must sit at
   |T_local| = |T − P(Θ)|, so a target whose shoulder distance exceeds the straight reach for every Θ
   in bounds is infeasible. The lower bound on min_Θ |T − P(Θ)| is rigorous: the larger of
   (a) dist(T, hip segment) − |s| (P lies on a sphere of radius |s| about the hip point) and (b) the
   minimum over a Θ grid minus a Lipschitz slack (|∂P/∂θ1| = 1, |∂P/∂θ2|, |∂P/∂θ3| ≤ |s|).
2. Starts: pelvis guesses (Θ0; for several shoulder distances l* the grid Θ nearest Θ0 with
   |T − P(Θ)| ≈ l*; for l* = 0.75 reach also the nearest in each quarter of the pelvis box, crouched
   or tall × leaning back or forwards) × arm seeds (q = 0, random q in the middle half of the limits,
   two over 95 % of them; the quarter guesses get the first four).
3. Batched feasibility stage (every start of every target in one NumPy batch): projected
   Levenberg–Marquardt on the pose error (position and R − R_target), a hinge on MM ≥ 1.15 mm_des
   and a weak pull towards the pelvis guess; the Θ0 starts keep Θ = Θ0 (arm-only IK). A target
   solved at Θ0 has objective 0, the global minimum, and stops there.
4. Batched penalty stage on the distinct end points: the same LM on √W (Θ − Θ0) plus ρ·(pose error,
   MM hinge) for ρ = 10, 100, 1000.
5. SciPy SLSQP (float64; analytic derivatives in q and Θ; 6 equalities, MM / mm_des − 1 ≥ 0, bounds)
   on the full problem from each target's best verified candidate, or, where none verified, from its
   two least violated ones. The best verified posture of all stages is the answer.

A target where no start ends verified is reported "no_start_feasible": not a proof of infeasibility.
A posture counts as feasible only if :func:`check_postures` accepts it: hand error ≤ 1e-4 m,
orientation error ≤ 1e-3 rad, MM ≥ mm_des (1 − 1e-6), every bound (1e-9 slack).

``python3 tests/oracle_full.py`` prints the recall report of ``reach_jax.select_postures`` against
this oracle (reach_jax is used there only for the robot's numbers and ``select_postures``).
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time

import numpy as np
from scipy.optimize import minimize

HAND_TOL = 1e-4  # m
ORI_TOL = 1e-3  # rad
MM_RTOL = 1e-6
BOUND_SLACK = 1e-9


# ----------------------------------------------------------------------------- robot numbers


@dataclasses.dataclass(frozen=True)
class Robot:
    """The numbers of a humanoid as plain float64 arrays (right arm)."""

    d12: float
    lb: float
    theta01: float
    theta_min: np.ndarray
    theta_max: np.ndarray
    axes: np.ndarray  # (7, 3) unit vectors
    offsets: np.ndarray  # (8, 3)
    q_min: np.ndarray
    q_max: np.ndarray

    @classmethod
    def of(cls, model) -> Robot:
        f = lambda x: np.array(np.asarray(x), dtype=np.float64)  # noqa: E731
        axes = f(model.arm.axes)
        return cls(
            d12=float(np.asarray(model.d12)), lb=float(np.asarray(model.lb)),
            theta01=float(np.asarray(model.theta01)), theta_min=f(model.theta_min), theta_max=f(model.theta_max),
            axes=axes / np.linalg.norm(axes, axis=1, keepdims=True), offsets=f(model.arm.offsets),
            q_min=f(model.arm.q_min), q_max=f(model.arm.q_max),
        )  # fmt: skip

    @property
    def reach(self) -> float:
        """Straight reach Σ |offsets_i|: an upper bound on |p_palm(q)| (triangle inequality)."""
        return float(np.sum(np.linalg.norm(self.offsets, axis=1)))

    @property
    def s(self) -> np.ndarray:
        """The right shoulder in the torso frame, from the hip-pitch point."""
        return np.array([0.0, -self.d12, self.lb])

    @property
    def lo(self) -> np.ndarray:
        return np.concatenate([self.theta_min, self.q_min])

    @property
    def hi(self) -> np.ndarray:
        return np.concatenate([self.theta_max, self.q_max])


def as_robot(robot) -> Robot:
    return robot if isinstance(robot, Robot) else Robot.of(robot)


# ----------------------------------------------------------------------------- rotations


def rx(t):
    c, s = math.cos(t), math.sin(t)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def ry(t):
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rz(t):
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rot_batch(t, i, j):
    """(L, 3, 3) rotations by angles t (L,) in the (i, j) coordinate plane: R[i,i]=R[j,j]=c, R[j,i]=s."""
    c, s = np.cos(t), np.sin(t)
    R = np.zeros(t.shape + (3, 3))
    k = 3 - i - j
    R[..., k, k] = 1.0
    R[..., i, i], R[..., j, j], R[..., j, i], R[..., i, j] = c, c, s, -s
    return R


def rx_batch(t):
    return _rot_batch(t, 1, 2)


def ry_batch(t):
    return _rot_batch(t, 2, 0)


def rz_batch(t):
    return _rot_batch(t, 0, 1)


def cross(a, b):
    """a × b over the last axis, broadcasting (np.cross is slow on small arrays)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def skew(v):
    """(..., 3, 3) skew matrices [v]× of (..., 3) vectors."""
    v = np.asarray(v, float)
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2], S[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    S[..., 1, 0], S[..., 2, 0], S[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    return S


def vee_asym(m):
    """vee(½ (M − Mᵀ)) over leading axes: sin(angle)·axis of a rotation M."""
    return 0.5 * np.stack([m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], -1)


def rotation_angle(m):
    """The angle (rad, in [0, π]) of rotation matrices (..., 3, 3), robust near 0 and π."""
    return np.arctan2(np.linalg.norm(vee_asym(m), axis=-1), 0.5 * (np.trace(m, axis1=-2, axis2=-1) - 1.0))


_SKEW_X, _SKEW_Y = skew(np.array([1.0, 0.0, 0.0])), skew(np.array([0.0, 1.0, 0.0]))


def orientation_matrix(orientation) -> np.ndarray:
    r, p, y = (float(v) for v in np.asarray(orientation, float))
    return rx(r) @ ry(p) @ rz(y)


# ----------------------------------------------------------------------------- kinematics (batched)


class Arm:
    """Forward kinematics, Jacobian and manipulability of the 7-joint chain in the torso frame.

    Every method takes q of shape (7,) or (L, 7) and works on the leading axis in one NumPy batch.
    """

    def __init__(self, rb: Robot):
        self.rb = rb
        self.K = skew(rb.axes)  # (7, 3, 3)
        self.K2 = self.K @ self.K

    def frames(self, q):
        """(p_palm (L,3), R_palm (L,3,3), joint points (L,7,3), joint axes (L,7,3))."""
        q = np.atleast_2d(np.asarray(q, float))
        s, c = np.sin(q)[..., None, None], np.cos(q)[..., None, None]
        rots = np.eye(3) + s * self.K + (1.0 - c) * self.K2  # Rodrigues: Rot(axis_i, q_i), (L, 7, 3, 3)
        Rs = np.empty((q.shape[0], 8, 3, 3))
        Rs[:, 0] = np.eye(3)
        for i in range(7):
            Rs[:, i + 1] = Rs[:, i] @ rots[:, i]
        steps = (Rs @ self.rb.offsets[:, :, None])[..., 0]  # offsets[i] rotated by R before joint i
        pts = np.cumsum(steps, axis=1)
        az = (Rs[:, :7] @ self.rb.axes[:, :, None])[..., 0]
        return pts[:, 7], Rs[:, 7], pts[:, :7], az

    def fk(self, q):
        p, R, _, _ = self.frames(q)
        return (p[0], R[0]) if np.ndim(q) == 1 else (p, R)

    def jacobian(self, q):
        p, R, ps, az = self.frames(q)
        J = np.concatenate([cross(az, p[:, None] - ps), az], axis=2).transpose(0, 2, 1)
        return J[0] if np.ndim(q) == 1 else J

    def kin1(self, q):
        """:meth:`kin` for one q (7,), written for speed (SLSQP's calls): p, R, J (6,7), MM, dMM/dq, [a_i]×."""
        s, c = np.sin(q), np.cos(q)
        rots = np.eye(3) + s[:, None, None] * self.K + (1.0 - c)[:, None, None] * self.K2
        Rs = np.empty((8, 3, 3))
        Rs[0] = np.eye(3)
        for i in range(7):
            Rs[i + 1] = Rs[i] @ rots[i]
        pts = np.cumsum((Rs @ self.rb.offsets[:, :, None])[..., 0], axis=0)
        az = (Rs[:7] @ self.rb.axes[:, :, None])[..., 0]
        p, R = pts[7], Rs[7]
        S = skew(az)
        Jv = (S @ (p - pts[:7])[:, :, None])[..., 0]
        J = np.concatenate([Jv, az], axis=1).T
        A = J @ J.T
        det = np.linalg.det(A)
        mm = math.sqrt(max(det, 0.0))
        G = np.linalg.solve(A, J) if det > 1e-14 else np.linalg.pinv(A) @ J
        dmm = self._dmm1(Jv, az, G, mm)
        return p, R, J, mm, dmm, S

    @staticmethod
    def _dmm1(Jv, az, G, mm):
        """:meth:`_dmm` for one lane."""
        g, h = G[:3].T, G[3:].T
        M = cross(Jv, g) + cross(az, h)
        suffix = np.cumsum(M[::-1], axis=0)[::-1] - M
        prefix = np.cumsum(cross(g, az), axis=0)
        return mm * (np.sum(az * suffix, -1) + np.sum(Jv * prefix, -1))

    def manipulability(self, q):
        """√det(J Jᵀ): a float for q (7,), an array for q (L, 7)."""
        J = self.jacobian(q)
        m = np.sqrt(np.maximum(np.linalg.det(J @ np.swapaxes(J, -1, -2)), 0.0))
        return float(m) if np.ndim(q) == 1 else m

    def kin(self, q, need=None):
        """p (L,3), R (L,3,3), J (L,6,7), MM (L,), dMM/dq (L,7), [a_i]× (L,7,3,3); dMM only on the lanes
        of the boolean mask ``need`` (zeros elsewhere), all lanes by default."""
        p, R, ps, az = self.frames(q)
        L = p.shape[0]
        S = skew(az)
        Jv = cross(az, p[:, None] - ps)  # (L, 7, 3): a_i × (p − p_i)
        J = np.concatenate([Jv, az], axis=2).transpose(0, 2, 1)  # (L, 6, 7)
        A = J @ J.transpose(0, 2, 1)
        det = np.linalg.det(A)
        mm = np.sqrt(np.maximum(det, 0.0))
        dmm = np.zeros((L, 7))
        sel = np.arange(L) if need is None else np.flatnonzero(need)
        if sel.size:
            dmm[sel] = self._dmm(S[sel], J[sel], Jv[sel], az[sel], A[sel], det[sel], mm[sel])
        return p, R, J, mm, dmm, S

    @staticmethod
    def _dmm(S, J, Jv, az, A, det, mm):
        """dMM/dq_k = MM · tr(A⁻¹ J ∂Jᵀ/∂q_k), A = J Jᵀ. With G = A⁻¹ J (columns [g_i; h_i]) and ∂J/∂q_k
        column i = a_k × col_i for k < i, [a_i × Jv_k; 0] for k ≥ i, the triple product g·(a × v) = a·(v × g)
        gives tr(·) = a_k · Σ_{i>k} (Jv_i × g_i + a_i × h_i) + Jv_k · Σ_{i≤k} (g_i × a_i)."""
        G = np.empty_like(J)
        good = det > 1e-14
        G[good] = np.linalg.solve(A[good], J[good])
        if not good.all():
            G[~good] = np.linalg.pinv(A[~good]) @ J[~good]
        g, h = G[:, :3].transpose(0, 2, 1), G[:, 3:].transpose(0, 2, 1)  # (L, 7, 3)
        M = cross(Jv, g) + cross(az, h)
        suffix = np.cumsum(M[:, ::-1], axis=1)[:, ::-1] - M  # Σ_{i>k}
        prefix = np.cumsum(cross(g, az), axis=1)  # Σ_{i≤k}
        return mm[:, None] * (np.sum(az * suffix, -1) + np.sum(Jv * prefix, -1))


def target_pose1(theta, T, rb: Robot, R_ori):
    """:func:`target_pose` with derivatives for one Θ (3,) and T (3,), written for speed."""
    t1, t2, t3 = float(theta[0]), float(theta[1]), float(theta[2])
    c2, s2, c3, s3 = math.cos(t2), math.sin(t2), math.cos(t3), math.sin(t3)
    vx, vy, vz = T[0], T[1], T[2] - rb.theta01 - t1
    wx, wy, wz = c2 * vx - s2 * vz, vy, s2 * vx + c2 * vz
    X, Y, Z = c3 * wx + s3 * wy, -s3 * wx + c3 * wy, wz
    dtl = np.array([[s2 * c3, -c3 * wz, Y], [-s2 * s3, s3 * wz, -X], [-c2, wx, 0.0]])
    x, y, z = X - rb.s[0], Y - rb.s[1], Z - rb.s[2]
    tl = np.array([x, y, z])
    rho2 = x * x + z * z
    n2 = rho2 + y * y
    a = math.atan2(-x, -z)
    b = math.asin(max(-1.0, min(1.0, y / math.sqrt(n2))))
    Ra, Rb = ry(a), rx(b)
    RaRb = Ra @ Rb
    da = (z * dtl[0] - x * dtl[2]) / rho2
    db = (dtl[1] - y * (tl @ dtl) / n2) / math.sqrt(rho2)
    Ma = Ra @ _SKEW_Y @ Rb @ R_ori
    Mb = RaRb @ _SKEW_X @ R_ori
    return tl, RaRb @ R_ori, dtl, Ma[None] * da[:, None, None] + Mb[None] * db[:, None, None]


def shoulder(theta, rb: Robot):
    """World position of the right shoulder (…, 3) for pelvis postures (…, 3)."""
    theta = np.asarray(theta, float)
    t1, t2, t3 = theta[..., 0], theta[..., 1], theta[..., 2]
    x, y, z = rb.d12 * np.sin(t3), -rb.d12 * np.cos(t3), rb.lb  # R_z(θ3) s, s = (0, −d12, lb)
    return np.stack([np.cos(t2) * x + np.sin(t2) * z, y, rb.theta01 + t1 - np.sin(t2) * x + np.cos(t2) * z], -1)


def target_pose(theta, T, rb: Robot, R_ori, derivatives: bool = False):
    """T_local (L,3) and R_target (L,3,3) in the torso frame for pelvis postures (L,3) and targets (L,3);
    with ``derivatives`` also ∂T_local/∂Θ (L,3,3) [row, k] and ∂R_target/∂Θ_k (L,3,3,3) [k, ...]."""
    theta, T = np.atleast_2d(theta), np.atleast_2d(T)
    t1, t2, t3 = theta[:, 0], theta[:, 1], theta[:, 2]
    c2, s2, c3, s3 = np.cos(t2), np.sin(t2), np.cos(t3), np.sin(t3)
    vx, vy, vz = T[:, 0], T[:, 1], T[:, 2] - rb.theta01 - t1  # v = T − (0, 0, θ01 + θ1)
    wx, wy, wz = c2 * vx - s2 * vz, vy, s2 * vx + c2 * vz  # w = R_y(θ2)ᵀ v
    X, Y, Z = c3 * wx + s3 * wy, -s3 * wx + c3 * wy, wz  # R_z(θ3)ᵀ w = T_local + s
    x, y, z = X - rb.s[0], Y - rb.s[1], Z - rb.s[2]
    tl = np.stack([x, y, z], -1)
    if not derivatives:
        return tl, reach_frame(tl, R_ori)
    zero = np.zeros_like(t1)
    # columns: ∂/∂θ1 = −R_Pᵀ e_z, ∂/∂θ2 = −R_zᵀ (e_y × w), ∂/∂θ3 = −e_z × (T_local + s)
    dtl = np.stack([
        np.stack([s2 * c3, -c3 * wz, Y], -1),
        np.stack([-s2 * s3, s3 * wz, -X], -1),
        np.stack([-c2, wx, zero], -1),
    ], 1)  # fmt: skip
    Rt, dR_dtl = reach_frame(tl, R_ori, derivatives=True)
    return tl, Rt, dtl, np.einsum("ljab,ljk->lkab", dR_dtl, dtl)


def reach_frame(tl, R_ori, derivatives: bool = False):
    """R_target = R_y(a) R_x(b) R_ori for torso-frame targets tl (L, 3), a = atan2(−x, −z), b = asin(y/|t|);
    with ``derivatives`` also ∂R_target/∂tl_j (L, 3, 3, 3) [j, ...]."""
    x, y, z = tl[:, 0], tl[:, 1], tl[:, 2]
    rho2 = x * x + z * z
    n2 = rho2 + y * y
    a = np.arctan2(-x, -z)
    b = np.arcsin(np.clip(y / np.sqrt(n2), -1.0, 1.0))
    Ra, Rb = ry_batch(a), rx_batch(b)
    RaRb = Ra @ Rb
    Rt = RaRb @ R_ori
    if not derivatives:
        return Rt
    zero = np.zeros_like(x)
    da = np.stack([z, zero, -x], -1) / rho2[:, None]
    db = (np.stack([zero, np.ones_like(x), zero], -1) - y[:, None] * tl / n2[:, None]) / np.sqrt(rho2)[:, None]
    Ma = Ra @ _SKEW_Y @ Rb @ R_ori
    Mb = RaRb @ _SKEW_X @ R_ori
    return Rt, Ma[:, None] * da[:, :, None, None] + Mb[:, None] * db[:, :, None, None]


# ----------------------------------------------------------------------------- verdict


def check_postures(theta, q, T, mm_des, rb, R_ori=None, arm: Arm | None = None) -> dict:
    """This oracle's own verdict on full postures (Θ (L,3), q (L,7)) for targets T (L,3): arrays of
    ok, hand_error (m), ori_error (rad), mm, in_bounds. NaN postures are not ok."""
    rb = as_robot(rb)
    arm = arm or Arm(rb)
    R_ori = np.eye(3) if R_ori is None else R_ori
    theta, q, T = np.atleast_2d(theta).astype(float), np.atleast_2d(q).astype(float), np.atleast_2d(T).astype(float)
    mm_des = np.broadcast_to(np.asarray(mm_des, float), theta.shape[:1])
    finite = np.isfinite(theta).all(1) & np.isfinite(q).all(1)
    th, qq = np.where(finite[:, None], theta, 0.0), np.where(finite[:, None], q, 0.0)
    tl, Rt = target_pose(th, T, rb, R_ori)
    p, R, _, _ = arm.frames(qq)
    J = arm.jacobian(qq)
    mm = np.sqrt(np.maximum(np.linalg.det(J @ J.transpose(0, 2, 1)), 0.0))
    herr = np.linalg.norm(p - tl, axis=1)
    oerr = rotation_angle(np.swapaxes(Rt, 1, 2) @ R)
    in_bounds = (np.all(th >= rb.theta_min - BOUND_SLACK, 1) & np.all(th <= rb.theta_max + BOUND_SLACK, 1)
                 & np.all(qq >= rb.q_min - BOUND_SLACK, 1) & np.all(qq <= rb.q_max + BOUND_SLACK, 1))  # fmt: skip
    ok = finite & (herr <= HAND_TOL) & (oerr <= ORI_TOL) & (mm >= mm_des * (1 - MM_RTOL)) & in_bounds
    nan = lambda v: np.where(finite, v, np.nan)  # noqa: E731
    return dict(ok=ok, hand_error=nan(herr), ori_error=nan(oerr), mm=nan(mm), in_bounds=in_bounds & finite)


# ----------------------------------------------------------------------------- batched least squares


class Batch:
    """Residuals r(x) and Jacobians for L lanes x = (Θ, q) (L, 10), each lane with its own target.

    r = [w_f √W (Θ − Θ0) (3); w_p (p − T_local) (3); w_o (R − R_target) (9); w_m max(0, 1 − MM/mm_goal) (1);
         w_g (Θ − guess) (3); w_q (q − q_ref) (7)]
    """

    def __init__(self, T, mm_goal, guess, rb: Robot, arm: Arm, R_ori, theta0, weights):
        self.T, self.mm_goal, self.guess = T, mm_goal, guess
        self.rb, self.arm, self.R_ori, self.theta0, self.sw = rb, arm, R_ori, theta0, np.sqrt(weights)
        self.q_ref = np.zeros((T.shape[0], 7))
        self.set_weights(0.0, 1.0, 0.3, 1.0, 0.05, 0.0)

    def set_weights(self, w_f, w_p, w_o, w_m, w_g, w_q):
        self.wts = (w_f, w_p, w_o, w_m, w_g, w_q)

    def __call__(self, x, idx):
        """r (n, 26), J (n, 26, 10) for the lanes idx."""
        w_f, w_p, w_o, w_m, w_g, w_q = self.wts
        th, q = x[:, :3], x[:, 3:]
        n = x.shape[0]
        tl, Rt, dtl, dRt = target_pose(th, self.T[idx], self.rb, self.R_ori, derivatives=True)
        p, R, ps, az = self.arm.frames(q)
        S = skew(az)
        Jv = cross(az, p[:, None] - ps)
        J = np.concatenate([Jv, az], axis=2).transpose(0, 2, 1)
        A = J @ J.transpose(0, 2, 1)
        det = np.linalg.det(A)
        mm = np.sqrt(np.maximum(det, 0.0))
        r = np.zeros((n, 26))
        Jr = np.zeros((n, 26, 10))
        r[:, :3] = w_f * self.sw * (th - self.theta0)
        Jr[:, :3, :3] = w_f * np.diag(self.sw)
        r[:, 3:6] = w_p * (p - tl)
        Jr[:, 3:6, :3] = -w_p * dtl
        Jr[:, 3:6, 3:] = w_p * J[:, :3]
        r[:, 6:15] = w_o * (R - Rt).reshape(n, 9)
        Jr[:, 6:15, :3] = -w_o * dRt.reshape(n, 3, 9).transpose(0, 2, 1)
        Jr[:, 6:15, 3:] = w_o * (S @ R[:, None]).reshape(n, 7, 9).transpose(0, 2, 1)  # ∂R/∂q_i = [a_i]× R
        goal = self.mm_goal[idx]
        h = 1.0 - mm / goal
        act = np.flatnonzero(h > 0)  # the hinge's active lanes: only they need dMM/dq
        r[act, 15] = w_m * h[act]
        if act.size:
            dmm = self.arm._dmm(S[act], J[act], Jv[act], az[act], A[act], det[act], mm[act])
            Jr[act, 15, 3:] = -w_m * dmm / goal[act, None]
        r[:, 16:19] = w_g * (th - self.guess[idx])
        Jr[:, 16:19, :3] = w_g * np.eye(3)
        r[:, 19:] = w_q * (q - self.q_ref[idx])
        Jr[:, 19:, 3:] = w_q * np.eye(7)
        return r, Jr


def batched_lm(x, fun, lo, hi, iters: int, lam0: float = 1e-2, rtol: float = 1e-10):
    """Projected Levenberg–Marquardt on every lane of x (L, 10) at once, lane bounds lo, hi (L, 10).

    ``fun(x, idx)`` returns the residuals (n, m) and Jacobians (n, m, 10) of lanes idx at x (n, 10).
    Variables on a bound whose gradient pushes outwards are frozen for the step. A lane stops once an
    accepted step lowers its cost by less than rtol (relative), or after ten rejections in a row.
    Returns the improved x and the final cost Σ r² per lane.
    """
    x = np.clip(x, lo, hi)
    L = x.shape[0]
    act = np.arange(L)
    r, Jr = fun(x, act)
    cost = np.einsum("lm,lm->l", r, r)
    cost_all = cost.copy()
    lam = np.full(L, lam0)
    fails = np.zeros(L, int)
    eye = np.eye(x.shape[1])
    for _ in range(iters):
        if act.size == 0:
            break
        xa, la, ha = x[act], lo[act], hi[act]
        JrT = Jr.transpose(0, 2, 1)
        g = (JrT @ r[..., None])[..., 0]
        H = JrT @ Jr
        frozen = ((xa <= la + 1e-12) & (g > 0)) | ((xa >= ha - 1e-12) & (g < 0))
        keep = ~frozen
        H = H * (keep[:, :, None] & keep[:, None, :]) + eye * frozen[:, :, None]
        g = np.where(frozen, 0.0, g)
        diag = np.einsum("lii->li", H)
        Hd = H + (lam[act][:, None] * (diag + 1e-9))[:, :, None] * eye
        dx = -np.linalg.solve(Hd, g[..., None])[..., 0]
        xn = np.clip(xa + dx, la, ha)
        rn, Jn = fun(xn, act)
        cn = np.einsum("lm,lm->l", rn, rn)
        acc = cn < cost
        x[act[acc]] = xn[acc]
        r[acc], Jr[acc], cost[acc] = rn[acc], Jn[acc], cn[acc]
        lam[act] = np.clip(np.where(acc, lam[act] * 0.3, lam[act] * 5.0), 1e-9, 1e9)
        fails[act] = np.where(acc, 0, fails[act] + 1)
        small = acc & (cost_all[act] - cn <= rtol * cost_all[act] + 1e-24)
        cost_all[act[acc]] = cn[acc]
        done = small | (fails[act] >= 10)
        if done.any():
            live = ~done
            act, r, Jr, cost = act[live], r[live], Jr[live], cost[live]
    return x, cost_all


# ----------------------------------------------------------------------------- SLSQP on one target


class Problem:
    """The full posture problem for one target, for SciPy SLSQP: objective, 6 equality constraints
    (position; vee(asym(R_targetᵀ R_palm)) ), 1 inequality (MM / mm_des − 1 ≥ 0), analytic Jacobians."""

    def __init__(self, T, mm_des, rb: Robot, arm: Arm, R_ori, theta0, weights, q_ref=None, eps=1e-5):
        self.T, self.mm_des, self.rb, self.arm, self.R_ori = np.asarray(T, float), float(mm_des), rb, arm, R_ori
        self.theta0, self.w = theta0, weights
        self.q_ref, self.eps = (np.zeros(7) if q_ref is None else q_ref), eps
        self._key = None

    def eval(self, x):
        """Cache everything at x (SLSQP asks for f, g and their gradients at the same points)."""
        key = x.tobytes()
        if key != self._key:
            tl, Rt, dtl, dRt = target_pose1(x[:3], self.T, self.rb, self.R_ori)
            p, R, J, mm, dmm, S = self.arm.kin1(x[3:])
            self._c = dict(tl=tl, Rt=Rt, dtl=dtl, dRt=dRt, p=p, R=R, J=J, mm=mm, dmm=dmm, S=S)
            self._key = key
        return self._c

    def eq(self, x):
        c = self.eval(x)
        return np.concatenate([c["p"] - c["tl"], vee_asym(c["Rt"].T @ c["R"])])

    def eq_jac(self, x):
        c = self.eval(x)
        out = np.empty((6, 10))
        out[:3, :3] = -c["dtl"]
        out[:3, 3:] = c["J"][:3]
        out[3:, :3] = vee_asym(np.swapaxes(c["dRt"], 1, 2) @ c["R"]).T
        out[3:, 3:] = vee_asym(c["Rt"].T @ (c["S"] @ c["R"])).T  # ∂R/∂q_i = [a_i]× R
        return out

    def ineq(self, x):
        return np.array([self.eval(x)["mm"] / self.mm_des - 1.0])

    def ineq_jac(self, x):
        out = np.zeros((1, 10))
        out[0, 3:] = self.eval(x)["dmm"] / self.mm_des
        return out

    def f(self, x):
        """The true objective Σ W (Θ − Θ0)²."""
        d = x[:3] - self.theta0
        return float(np.sum(self.w * d * d))

    # SLSQP minimises f + eps |q − q_ref|²: a tiny proximal term pinning the arm's directions of no effect
    # (aligned shoulder-yaw and wrist-yaw axes, for one), along which SLSQP otherwise drifts off feasibility
    def f_reg(self, x):
        e = x[3:] - self.q_ref
        return self.f(x) + self.eps * float(e @ e)

    def f_reg_grad(self, x):
        g = np.empty(10)
        g[:3] = 2.0 * self.w * (x[:3] - self.theta0)
        g[3:] = 2.0 * self.eps * (x[3:] - self.q_ref)
        return g


def slsqp_polish(x0, T, mm_des, rb, arm, R_ori, theta0, weights, maxiter=40):
    """SLSQP from x0; returns (objective, x) of the best verified iterate, or None."""
    pr = Problem(T, mm_des, rb, arm, R_ori, theta0, weights, q_ref=x0[3:].copy())
    cons = [dict(type="eq", fun=pr.eq, jac=pr.eq_jac), dict(type="ineq", fun=pr.ineq, jac=pr.ineq_jac)]
    seen = []

    def keep(xk):
        seen.append(np.clip(xk, rb.lo, rb.hi))

    res = minimize(pr.f_reg, x0, jac=pr.f_reg_grad, method="SLSQP", bounds=list(zip(rb.lo, rb.hi)), constraints=cons,
                   options=dict(maxiter=maxiter, ftol=1e-10), callback=keep)  # fmt: skip
    keep(res.x)
    X = np.array(seen[-12:])  # the last iterates: SLSQP may end just off the feasible set
    chk = check_postures(X[:, :3], X[:, 3:], np.broadcast_to(T, (len(X), 3)), mm_des, rb, R_ori, arm)
    if not chk["ok"].any():
        return None
    f = np.where(chk["ok"], np.sum(weights * (X[:, :3] - theta0) ** 2, 1), np.inf)
    i = int(np.argmin(f))
    return float(f[i]), X[i]


# ----------------------------------------------------------------------------- early exit, starts


def pelvis_grid(rb: Robot, n=(23, 49, 61)):
    g = [np.linspace(rb.theta_min[k], rb.theta_max[k], m) for k, m in enumerate(n)]
    grid = np.stack(np.meshgrid(*g, indexing="ij"), -1).reshape(-1, 3)
    r = float(np.linalg.norm(rb.s))
    h = (rb.theta_max - rb.theta_min) / (np.asarray(n) - 1)
    slack = 0.5 * (h[0] + r * h[1] + r * h[2])  # |P(Θ) − P(Θ')| ≤ |Δθ1| + |s| |Δθ2| + |s| |Δθ3|
    return grid, slack


def shoulder_distance_lower_bound(T, rb: Robot, grid, slack):
    """A rigorous lower bound on min over Θ in bounds of |T − P(Θ)| for targets T (n, 3), and the
    grid minimum itself (an upper bound)."""
    T = np.atleast_2d(T)
    gp = shoulder(grid, rb)
    dmin = np.empty(len(T))
    for i in range(0, len(T), 64):
        dmin[i : i + 64] = np.sqrt(np.min(np.sum((T[i : i + 64, None] - gp[None]) ** 2, -1), 1))
    # P is on the sphere of radius |s| about the hip point (0, 0, θ01 + θ1), θ1 in its bounds
    hz = np.clip(T[:, 2], rb.theta01 + rb.theta_min[0], rb.theta01 + rb.theta_max[0])
    seg = np.sqrt(T[:, 0] ** 2 + T[:, 1] ** 2 + (T[:, 2] - hz) ** 2) - float(np.linalg.norm(rb.s))
    return np.maximum(dmin - slack, seg), dmin


def pelvis_guesses(T, rb: Robot, theta0, w, grid, lengths, sector_lengths=(), tol=0.015):
    """Pelvis guesses for targets T (n, 3): (n, 1 + len(lengths), 3) main ones, Θ0 then for each shoulder
    distance l* the grid posture closest to Θ0 (W-norm) with | |T − P(Θ)| − l* | < tol; and
    (n, 4 len(sector_lengths), 3) extra ones, the same per sector of the pelvis box (θ1 above or below
    the middle of its range × θ2 ≥ or < 0's side of its middle): the shell |T − P(Θ)| = l* can have a
    minimum per basin (crouching or standing tall, leaning forwards or back). Θ0 where none is."""
    T = np.atleast_2d(T)
    gp = shoulder(grid, rb)
    cost = np.sum(w * (grid - theta0) ** 2, 1)
    mid = 0.5 * (rb.theta_min + rb.theta_max)
    up, fwd = grid[:, 0] >= mid[0], grid[:, 1] >= mid[1]
    sectors = [(up == a) & (fwd == b) for a in (False, True) for b in (False, True)]
    main = np.empty((len(T), 1 + len(lengths), 3))
    main[:, 0] = theta0
    extra = np.empty((len(T), 4 * len(sector_lengths), 3))

    def nearest(near):
        c = np.where(near, cost, np.inf)
        k = int(np.argmin(c))
        return grid[k] if np.isfinite(c[k]) else theta0

    for i, t in enumerate(T):
        d = np.linalg.norm(gp - t, axis=1)
        for j, l in enumerate(lengths):
            main[i, 1 + j] = nearest(np.abs(d - l) < tol)
        for j, l in enumerate(sector_lengths):
            for k, g in enumerate(sectors):
                extra[i, 4 * j + k] = nearest((np.abs(d - l) < tol) & g)
    return main, extra


# ----------------------------------------------------------------------------- the oracle


@dataclasses.dataclass
class OracleResult:
    """The oracle's answers for n targets (arrays over targets)."""

    feasible: np.ndarray  # (n,) bool: a verified posture was found
    objective: np.ndarray  # (n,) Σ W (Θ − Θ0)² of the best verified posture; inf where infeasible
    theta: np.ndarray  # (n, 3), NaN where infeasible
    q: np.ndarray  # (n, 7)
    mm: np.ndarray  # (n,)
    hand_error: np.ndarray  # (n,) m
    ori_error: np.ndarray  # (n,) rad
    reason: np.ndarray  # (n,) str: "solved", "beyond_reach" (certified), "no_start_feasible"
    seconds: float
    mm_des: float


def full_posture_oracle(targets, mm_des, robot, orientation=np.zeros(3), starts: int = 8, seed: int = 0,
                        theta0=None, weights=(1.0, 1.0, 1.0), lengths=(0.5, 0.6, 0.7, 0.8, 0.9), polish: int = 1,
                        warm=None, spread: float = 0.5, wide: int = 2, iters=(60, 40, 40, 50),
                        sector_lengths=(0.75,), sector_seeds: int = 4,
                        verbose: bool = False) -> OracleResult:  # fmt: skip
    """Best verified full posture per target (see the module docstring for the method).

    Args:
        targets: (n, 3) world points (m). mm_des: scalar desired manipulability.
        robot: a reach_jax.HumanoidModel (its numbers only) or a :class:`Robot`.
        orientation: (3,) hand orientation (r, p, y) in the reach frame.
        starts: arm seeds per pelvis guess: q = 0 and starts − 1 random ones in the middle
            ``spread`` of the joint ranges, plus ``wide`` random ones over 95 % of them (from ``seed``).
        lengths: shoulder distances of the pelvis guesses besides Θ0, as fractions of the straight reach;
            sector_lengths: those that also get one guess per quarter of the pelvis box, each with the
            first sector_seeds arm seeds.
        polish: SLSQP runs per target, from its best distinct candidates.
        iters: LM iterations of the feasibility stage and of the three penalty rounds.
        warm: optional (Θ (n, 3), q (n, 7)) postures, NaN where none (e.g. the answers for a higher
            mm_des): a warm posture that passes the check here is a candidate; at objective 0 it ends
            that target's search (0 is the objective's lower bound).
    """
    t_start = time.perf_counter()
    rb = as_robot(robot)
    arm = Arm(rb)
    T = np.atleast_2d(np.asarray(targets, float))
    n = len(T)
    mm_des = float(mm_des)
    R_ori = orientation_matrix(orientation)
    th0 = np.clip(np.zeros(3) if theta0 is None else np.asarray(theta0, float), rb.theta_min, rb.theta_max)
    w = np.asarray(weights, float)
    best_f = np.full(n, np.inf)
    best_x = np.full((n, 10), np.nan)

    # 1. certified early exit
    grid, slack = pelvis_grid(rb)
    lower, _ = shoulder_distance_lower_bound(T, rb, grid, slack)
    beyond = lower > rb.reach
    zero = np.zeros(n, bool)  # targets solved at objective 0 (the global minimum)
    if warm is not None:
        wx = np.concatenate([np.asarray(warm[0], float), np.asarray(warm[1], float)], 1)
        wchk = check_postures(wx[:, :3], wx[:, 3:], T, mm_des, rb, R_ori, arm)
        wf = np.where(wchk["ok"], np.sum(w * (wx[:, :3] - th0) ** 2, 1), np.inf)
        best_f[wchk["ok"]], best_x[wchk["ok"]] = wf[wchk["ok"]], wx[wchk["ok"]]
        zero |= wf <= 1e-12
    todo = np.flatnonzero(~beyond & ~zero)

    # 2. starts: lanes = target × pelvis guess × arm seed
    rng = np.random.default_rng(seed)
    mid, half = 0.5 * (rb.q_min + rb.q_max), 0.5 * (rb.q_max - rb.q_min)
    seeds = np.concatenate([np.clip(np.zeros((1, 7)), rb.q_min, rb.q_max),
                            mid + spread * half * rng.uniform(-1, 1, (starts - 1, 7)),
                            mid + 0.95 * half * rng.uniform(-1, 1, (wide, 7))])  # fmt: skip
    main, extra = pelvis_guesses(T[todo], rb, th0, w, grid, np.asarray(lengths) * rb.reach,
                                 np.asarray(sector_lengths) * rb.reach)  # fmt: skip
    guesses = np.concatenate([main, extra], 1)
    m, S = len(todo), len(seeds)
    # the main guesses get every arm seed, the sector guesses the first sector_seeds
    pairs = [(j, s) for j in range(main.shape[1]) for s in range(S)]
    pairs += [(j, s) for j in range(main.shape[1], guesses.shape[1]) for s in range(min(sector_seeds, S))]
    gi, si = np.array(pairs).T
    lane_t = np.repeat(todo, len(pairs))
    lane_g = guesses[:, gi].reshape(-1, 3)
    x = np.concatenate([lane_g, np.tile(seeds[si], (m, 1))], 1)
    lo, hi = np.tile(rb.lo, (len(x), 1)), np.tile(rb.hi, (len(x), 1))
    at_theta0 = np.tile(gi == 0, m)
    lo[at_theta0, :3] = hi[at_theta0, :3] = th0  # the Θ0 lanes: arm-only IK at Θ0

    # 3. feasibility
    t0 = time.perf_counter()
    fun = Batch(T[lane_t], np.full(len(x), 1.15 * mm_des), lane_g, rb, arm, R_ori, th0, w)
    x, _ = batched_lm(x, fun, lo, hi, iters[0])
    chk = check_postures(x[:, :3], x[:, 3:], T[lane_t], mm_des, rb, R_ori, arm)
    for k in np.flatnonzero(chk["ok"] & at_theta0):  # feasible at Θ0: objective 0, the global minimum
        if not zero[lane_t[k]]:
            zero[lane_t[k]] = True
            best_f[lane_t[k]], best_x[lane_t[k]] = 0.0, x[k]
    # keep the lanes of the other targets, one per distinct end point, dropping the worst when a target has
    # lanes that reached the hand pose
    pose_err = chk["hand_error"] / HAND_TOL + chk["ori_error"] / ORI_TOL
    keep = np.zeros(len(x), bool)
    for ti in todo[~zero[todo]]:
        ls = np.flatnonzero(lane_t == ti)
        ls = ls[np.argsort(pose_err[ls])]
        picked = []
        for i in ls:
            if all(np.max(np.abs(x[i] - x[p])) > 1e-3 for p in picked):
                picked.append(i)
        good = [i for i in picked if pose_err[i] < 10]
        keep[good if len(good) >= 4 else picked[: max(4, len(good))]] = True
    sel = np.flatnonzero(keep)
    x, lane_t = x[sel], lane_t[sel]
    warm_t = np.flatnonzero(np.isfinite(best_f) & ~zero & ~beyond)  # warm postures join as lanes
    x, lane_t = np.concatenate([x, best_x[warm_t]]), np.concatenate([lane_t, warm_t])
    lo, hi = np.tile(rb.lo, (len(x), 1)), np.tile(rb.hi, (len(x), 1))
    t1 = time.perf_counter()

    # 4. penalty stage
    fun = Batch(T[lane_t], np.full(len(x), mm_des * (1 + 1e-4)), np.zeros((len(x), 3)), rb, arm, R_ori, th0, w)
    fun.q_ref = x[:, 3:].copy()
    for rho, it in zip((10.0, 100.0, 1000.0), iters[1:]):
        fun.set_weights(1.0, rho, 0.3 * rho, rho, 0.0, 1e-3)
        x, _ = batched_lm(x, fun, lo, hi, it)
    t2 = time.perf_counter()
    chk = check_postures(x[:, :3], x[:, 3:], T[lane_t], mm_des, rb, R_ori, arm)
    f_lane = np.where(chk["ok"], np.sum(w * (x[:, :3] - th0) ** 2, 1), np.inf)
    viol = chk["hand_error"] / HAND_TOL + chk["ori_error"] / ORI_TOL + np.maximum(0, 1 - chk["mm"] / mm_des) * 1e3

    # 5. SLSQP from the best candidates
    n_slsqp = 0
    for ti in np.unique(lane_t):
        ls = np.flatnonzero(lane_t == ti)
        fl = f_lane[ls]
        if np.isfinite(fl).any():
            k = ls[np.argmin(fl)]
            if f_lane[k] < best_f[ti]:
                best_f[ti], best_x[ti] = f_lane[k], x[k]
            cands = list(ls[np.argsort(fl)][: int(np.isfinite(fl).sum())])
        else:  # nothing verified: SLSQP from the least violated lanes before declaring infeasibility
            cands = list(ls[np.argsort(viol[ls])])
        n_pick = polish if np.isfinite(fl).any() else max(polish, 2)
        picked = []
        for i in cands:  # distinct candidates (pelvis apart by > 0.02 or arm apart by > 0.1)
            if len(picked) >= n_pick:
                break
            if all(np.max(np.abs(x[i, :3] - x[p, :3])) > 0.02 or np.max(np.abs(x[i, 3:] - x[p, 3:])) > 0.1
                   for p in picked):  # fmt: skip
                picked.append(i)
        for i in picked:
            n_slsqp += 1
            out = slsqp_polish(x[i].copy(), T[ti], mm_des, rb, arm, R_ori, th0, w)
            if out is not None and out[0] < best_f[ti]:
                best_f[ti], best_x[ti] = out
    t3 = time.perf_counter()

    feasible = np.isfinite(best_f)
    fin = check_postures(best_x[:, :3], best_x[:, 3:], T, mm_des, rb, R_ori, arm)
    assert np.array_equal(fin["ok"], feasible)
    reason = np.where(beyond, "beyond_reach", np.where(feasible, "solved", "no_start_feasible"))
    if verbose:
        print(f"oracle mm_des={mm_des}: {n} targets, {int(beyond.sum())} beyond reach, {int(zero.sum())} feasible "
              f"at Θ0, {m * len(pairs)} lanes, {len(x)} to the penalty stage; feasibility {t1 - t0:.1f}s, "
              f"penalty {t2 - t1:.1f}s, "
              f"{n_slsqp} SLSQP {t3 - t2:.1f}s")  # fmt: skip
    return OracleResult(feasible, best_f, best_x[:, :3], best_x[:, 3:], fin["mm"], fin["hand_error"],
                        fin["ori_error"], reason, time.perf_counter() - t_start, mm_des)  # fmt: skip


# ----------------------------------------------------------------------------- targets


def box_targets(n: int, rng, lo=(-0.1, -0.9, 0.2), hi=(0.9, 0.3, 1.5)) -> np.ndarray:
    """(n, 3) targets uniform in a box around the right shoulder (≈ (0, −0.23, 1.17) for DRC-Hubo at Θ = 0)."""
    return rng.uniform(lo, hi, (n, 3))


def constructed_targets(robot, n: int, mm_min: float, rng, orientation=np.zeros(3)):
    """n targets reachable by construction, with their witness postures: random Θ in bounds and an arm
    posture q with MM ≥ mm_min whose palm orientation is the one the reach frame asks for at its own
    palm point (random q in limits, then LM on that orientation residual and a hinge on MM), T = FK.

    Returns T (n, 3), Θ (n, 3), q (n, 7); each (Θ, q) passes :func:`check_postures` at mm_min.
    """
    rb = as_robot(robot)
    arm = Arm(rb)
    R_ori = orientation_matrix(orientation)
    L = 6 * n
    q0 = rng.uniform(rb.q_min, rb.q_max, (L, 7))
    goal = 1.05 * mm_min

    def fun(q, idx):
        p, R, J, mm, dmm, S = arm.kin(q)
        Rt, dR = reach_frame(p, R_ori, derivatives=True)  # R_target at the palm's own point
        dRt_dq = np.einsum("ljab,lji->liab", dR, J[:, :3])
        r = np.concatenate([0.3 * (R - Rt).reshape(-1, 9), np.maximum(0.0, 1.0 - mm / goal)[:, None]], 1)
        Jr = np.concatenate([0.3 * ((S @ R[:, None]) - dRt_dq).reshape(-1, 7, 9).transpose(0, 2, 1),
                             np.where((mm < goal)[:, None], -dmm / goal, 0.0)[:, None]], 1)  # fmt: skip
        return r, Jr

    q, _ = batched_lm(q0, fun, np.tile(rb.q_min, (L, 1)), np.tile(rb.q_max, (L, 1)), 80)
    theta = rng.uniform(rb.theta_min, rb.theta_max, (L, 3))
    p, R = arm.fk(q)
    P = shoulder(theta, rb)
    RP = ry_batch(theta[:, 1]) @ rz_batch(theta[:, 2])
    T = P + (RP @ p[:, :, None])[..., 0]
    chk = check_postures(theta, q, T, mm_min, rb, R_ori, arm)
    good = np.flatnonzero(chk["ok"] & (chk["ori_error"] < 1e-7) & (chk["hand_error"] < 1e-9))
    if len(good) < n:
        raise RuntimeError(f"only {len(good)} of {n} constructed targets")
    good = good[:n]
    return T[good], theta[good], q[good]


def recall_targets(robot, seed: int = 0, n_box: int = 200, n_built: int = 100, mm_built: float = 0.05):
    """The recall set: n_box box targets then n_built constructed ones (MM ≥ mm_built at the witness).
    Returns (T (n, 3), kind (n,) "box" | "built", witness Θ (n, 3), witness q (n, 7); NaN for box)."""
    rng = np.random.default_rng(seed)
    tb = box_targets(n_box, rng)
    tc, th, q = constructed_targets(robot, n_built, mm_built, rng)
    T = np.concatenate([tb, tc])
    kind = np.array(["box"] * n_box + ["built"] * n_built)
    wth = np.concatenate([np.full((n_box, 3), np.nan), th])
    wq = np.concatenate([np.full((n_box, 7), np.nan), q])
    return T, kind, wth, wq


def run_oracles(T, robot, mm_values, verbose: bool = False, **kw) -> dict:
    """{mm_des: OracleResult}, highest mm_des first, each warm-started from the one above it (a posture
    with MM ≥ a higher mm_des is feasible for a lower one)."""
    out, warm = {}, None
    for mm in sorted(mm_values, reverse=True):
        out[mm] = full_posture_oracle(T, mm, robot, warm=warm, verbose=verbose, **kw)
        warm = (out[mm].theta, out[mm].q)
    return out


# ----------------------------------------------------------------------------- comparison with a solver


def compare(ok, status, theta, q, T, mm_des, robot, orc: OracleResult, mm_rtol: float, status_name=str,
            hand_tol: float = 1e-3, weights=(1.0, 1.0, 1.0), theta0=None) -> dict:  # fmt: skip
    """Recall and precision of a solver's answers (valid mask ok, status codes, Θ, q) against the oracle;
    the solver's postures are checked with this module's kinematics."""
    rb = as_robot(robot)
    ok = np.asarray(ok, bool)
    status = np.asarray(status)
    theta, q = np.asarray(theta, float), np.asarray(q, float)
    chk = check_postures(np.where(ok[:, None], theta, np.nan), np.where(ok[:, None], q, np.nan), T, mm_des, rb)
    good = ok & (chk["hand_error"] <= hand_tol) & (chk["mm"] >= mm_des * (1 - mm_rtol)) & chk["in_bounds"]
    low_mm = ok & (chk["mm"] < mm_des * (1 - 1e-3))
    feas = orc.feasible
    hit = feas & ok
    miss = np.flatnonzero(feas & ~ok)
    names = [status_name(s) for s in status[miss]]
    th0 = np.clip(np.zeros(3) if theta0 is None else np.asarray(theta0, float), rb.theta_min, rb.theta_max)
    f_sel = np.sum(np.asarray(weights) * (theta - th0) ** 2, 1)
    gap = (f_sel - orc.objective)[hit]
    return dict(
        mm_des=mm_des, n=len(T), n_feasible=int(feas.sum()), n_valid=int(ok.sum()),
        recall=float(hit.sum() / max(feas.sum(), 1)),
        miss=miss, miss_status=dict(sorted({k: names.count(k) for k in set(names)}.items())),
        valid_not_oracle=np.flatnonzero(ok & ~feas), precision=good[ok].mean() if ok.any() else 1.0,
        bad=np.flatnonzero(ok & ~good), low_mm=np.flatnonzero(low_mm),
        hand_error_max=float(np.nanmax(chk["hand_error"][ok])) if ok.any() else 0.0,
        ori_error_max=float(np.nanmax(chk["ori_error"][ok])) if ok.any() else 0.0,
        mm_ratio_min=float(np.nanmin(chk["mm"][ok] / mm_des)) if ok.any() else np.nan,
        gap=gap, gap_idx=np.flatnonzero(hit), check=chk, theta=theta,
    )  # fmt: skip


def format_report(c: dict, orc: OracleResult, T, kind=None, status=None, status_name=str, examples: int = 3) -> str:
    """A compact, printable report of :func:`compare`'s figures."""
    lines = [f"--- mm_des = {c['mm_des']}: {c['n']} targets, oracle feasible {c['n_feasible']} "
             f"({', '.join(f'{k} {int((orc.reason == k).sum())}' for k in np.unique(orc.reason))}; "
             f"{orc.seconds:.1f} s), solver valid {c['n_valid']}"]  # fmt: skip
    rec = f"recall {c['recall']:.4f} ({c['n_feasible'] - len(c['miss'])}/{c['n_feasible']})"
    if kind is not None:
        for k in np.unique(kind):
            f = orc.feasible & (kind == k)
            rec += f"; {k} {(f & np.isin(np.arange(len(T)), c['miss'], invert=True)).sum()}/{f.sum()}"
    lines.append(rec)
    lines.append(f"misses by status: {c['miss_status']}")
    lines.append(f"valid where the oracle found nothing: {len(c['valid_not_oracle'])}")
    lines.append(f"precision {c['precision']:.4f} (failing {len(c['bad'])}); "
                 f"max hand error {c['hand_error_max']:.2e} m, "
                 f"max orientation error {c['ori_error_max']:.2e} rad, min MM/mm_des {c['mm_ratio_min']:.5f}; "
                 f"valid with MM < mm_des(1-1e-3): {len(c['low_mm'])}")  # fmt: skip
    g = c["gap"]
    if len(g):
        lines.append(f"objective gap (solver − oracle) on {len(g)} lanes: min {g.min():.2e} median {np.median(g):.2e} "
                     f"max {g.max():.2e}; > 1e-3: {(g > 1e-3).sum()}, > 1e-2: {(g > 1e-2).sum()}, "
                     f"solver better by > 1e-6: {(g < -1e-6).sum()}, by > 1e-4: {(g < -1e-4).sum()}")  # fmt: skip
    low = c["gap"] < -1e-4  # the solver beat the oracle: where the oracle's search fell short
    for i, gi in sorted(zip(c["gap_idx"][low], c["gap"][low]), key=lambda t: t[1])[:examples]:
        lines.append(f"  solver better by {-gi:.4f} at {i}: T {np.round(T[i], 4).tolist()} "
                     f"solver Θ {np.round(c['theta'][i], 4).tolist()} "
                     f"oracle Θ {np.round(orc.theta[i], 4).tolist()}")  # fmt: skip
    for i in c["miss"][:examples]:
        st = "" if status is None else f" status {status_name(status[i])}"
        lines.append(f"  miss {i}: T {np.round(T[i], 4).tolist()} oracle Θ {np.round(orc.theta[i], 4).tolist()} "
                     f"q {np.round(orc.q[i], 3).tolist()} MM {orc.mm[i]:.4f} "
                     f"obj {orc.objective[i]:.4f}{st}")  # fmt: skip
    return "\n".join(lines)


def main(argv=None) -> int:
    """Print the recall report of reach_jax.select_postures against this oracle."""
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--n-box", type=int, default=200)
    ap.add_argument("--n-built", type=int, default=100)
    ap.add_argument("--mm", type=float, nargs="+", default=[0.02, 0.04])
    args = ap.parse_args(argv)

    import inspect

    import jax

    jax.config.update("jax_enable_x64", True)
    import reach_jax as rj

    robot = rj.drc_hubo()
    T, kind, _, _ = recall_targets(robot, args.seed, args.n_box, args.n_built)
    t = time.perf_counter()
    orcs = run_oracles(T, robot, args.mm, verbose=True)
    print(f"oracle: {time.perf_counter() - t:.1f} s for {len(T)} targets × {len(args.mm)} mm_des")
    t = time.perf_counter()
    rj.reach_table(robot, "right", progress=False)
    print(f"reach table (built or loaded from the cache): {time.perf_counter() - t:.1f} s")
    mm_rtol = inspect.signature(rj.select_postures).parameters["mm_rtol"].default
    name = lambda s: rj.Status(int(s)).name  # noqa: E731
    for mm in args.mm:
        t = time.perf_counter()
        sol = rj.select_postures(T, mm, robot)
        status = np.asarray(sol.status)
        print(f"select_postures mm_des={mm}: {time.perf_counter() - t:.1f} s")
        c = compare(sol.ok, status, sol.theta, sol.q_arm, T, mm, robot, orcs[mm], mm_rtol, name)
        print(format_report(c, orcs[mm], T, kind, status, name))
    return 0


if __name__ == "__main__":
    sys.exit(main())
