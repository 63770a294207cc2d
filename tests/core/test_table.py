"""The reach table of eq. 2.3 against an independent, dense multi-seed oracle.

The table stores, per cell (r, p, y, l), the best manipulability √det(J Jᵀ) (eq. 2.1) over the arm's
self-motion within its joint limits, for the palm at (0, 0, −l) in the shoulder frame with orientation
R_x(r) R_y(p) R_z(y) (docs/derivations.md#eq-23-reach-table). The oracle here is NumPy and SciPy only:
nothing of reach_jax's kinematics, arm or table code is used, only the robot's numbers
(``arm.axes, arm.offsets, arm.q_min, arm.q_max``) read with ``np.asarray``.

Oracle, per cell:

1. seeds: ``N_SEEDS`` joint vectors uniform within the limits, plus the table's own q (so that the
   oracle can only be stricter than a search that ignores it);
2. batched Levenberg–Marquardt onto the pose, on the residual [2 (p − p_t); R − R_t] (zero only on the
   pose): first without limits, then with the limits as penalties of growing weight (so that a
   solution outside them slides along the self-motion into them), then with steps clipped to the
   limits; a seed counts as on the pose at ≤ 1e-9 m and ≤ 1e-8 rad;
3. batched null-space ascent of log MM from every seed on the pose (analytic gradient, each step
   followed by two Newton corrections back onto the pose);
4. SciPy SLSQP, maximising log MM subject to the six pose equalities and the joint bounds
   (analytic gradients), from the best few distinct ascent results;
5. the best MM among the results that pass the pose check.

A random-seed search can miss a part of the self-motion, so the oracle is a lower bound on the true
best (in development, 160 seeds found the same best MM as 1,200 on 30 cells). The table must be
within 2 % of it (table ≥ 0.98 oracle) in ≥ 99 % of the sampled cells. The other direction is checked
on the table's own joint angles: they must put the palm on the pose (this file's FK) within the
limits and give the MM the table stores, and since the oracle starts from them it is never below the
table by more than the tolerance of that pose check.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from scipy.optimize import minimize

import reach_jax as rj

N_CELLS = 120  # reachable cells sampled from the default table
N_UNREACHABLE = 24  # unreachable cells sampled
N_SEEDS = 160
POS_TOL, ROT_TOL = 1e-9, 1e-8  # the oracle's own pose check (m, rad)


# ----------------------------------------------------------------------------- kinematics


def _cross(u, v):
    """u × v over the last axis, broadcasting (np.cross without its axis shuffling)."""
    u0, u1, u2 = u[..., 0], u[..., 1], u[..., 2]
    v0, v1, v2 = v[..., 0], v[..., 1], v[..., 2]
    return np.stack([u1 * v2 - u2 * v1, u2 * v0 - u0 * v2, u0 * v1 - u1 * v0], -1)


def _skew(v):
    z = np.zeros(v.shape[:-1])
    return np.stack(
        [
            np.stack([z, -v[..., 2], v[..., 1]], -1),
            np.stack([v[..., 2], z, -v[..., 0]], -1),
            np.stack([-v[..., 1], v[..., 0], z], -1),
        ],
        -2,
    )


def rot_xyz(r, p, y):
    """R_x(r) R_y(p) R_z(y)."""
    cx, sx, cy, sy, cz, sz = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return Rx @ Ry @ Rz


class Kin:
    """The arm's frames at q (..., 7): joint positions ps and axes a (..., 7, 3), palm p (..., 3) and
    R (..., 3, 3), geometric Jacobian J (..., 6, 7) with columns [a_i × (p − p_i); a_i]."""

    def __init__(self, arm, q):
        R = np.broadcast_to(np.eye(3), q.shape[:-1] + (3, 3))
        p = np.zeros(q.shape[:-1] + (3,))
        s, c = np.sin(q), np.cos(q)
        ps, as_ = [], []
        for i in range(7):
            p = p + R @ arm.offsets[i]
            ps.append(p)
            as_.append(R @ arm.axes[i])
            # Rodrigues: Rot(u, q) = I + sin q [u]x + (1 − cos q) [u]x²
            R = R @ (np.eye(3) + s[..., i, None, None] * arm.K[i] + (1.0 - c[..., i, None, None]) * arm.K2[i])
        self.p = p + R @ arm.offsets[7]
        self.R, self.ps, self.a = R, np.stack(ps, -2), np.stack(as_, -2)
        self.r = self.p[..., None, :] - self.ps  # (..., 7, 3): p − p_i
        self.J = np.concatenate([_cross(self.a, self.r), self.a], -1).swapaxes(-1, -2)

    def mm(self):
        return np.sqrt(np.maximum(np.linalg.det(self.J @ self.J.swapaxes(-1, -2)), 0.0))

    def log_mm_grad(self):
        """(log MM (...), its gradient (..., 7)) from the analytic derivative of the Jacobian.

        ∂a_i/∂q_k = a_k × a_i (k < i), else 0; ∂(p − p_i)/∂q_k = a_k × (p − p_i) (k < i), else
        a_k × (p − p_k); d log MM / dq_k = tr(Jᵀ (J Jᵀ)⁻¹ ∂J/∂q_k).
        """
        J, a, r = self.J, self.a, self.r
        A = J @ J.swapaxes(-1, -2)
        sign, logdet = np.linalg.slogdet(A)
        W = np.linalg.solve(A, J)  # (J Jᵀ)⁻¹ J, (..., 6, 7)
        lower = (np.arange(7)[None, :] > np.arange(7)[:, None])[..., None]  # [k, i]: column i after joint k
        ak = a[..., :, None, :]  # (..., 7 k, 1, 3)
        da = np.where(lower, _cross(ak, a[..., None, :, :]), 0.0)  # (..., k, i, 3)
        dr = np.where(lower, _cross(ak, r[..., None, :, :]), _cross(ak, r[..., :, None, :]))
        dlin = _cross(da, r[..., None, :, :]) + _cross(a[..., None, :, :], dr)
        g = np.einsum("...ji,...kij->...k", W[..., :3, :], dlin) + np.einsum("...ji,...kij->...k", W[..., 3:, :], da)
        return 0.5 * np.where(sign > 0, logdet, -np.inf), g


class Arm:
    """The 7-DOF chain from its ArmChain numbers: R = I, p = 0; per joint p += R off_i, p_i = p,
    a_i = R axis_i, R = R Rot(axis_i, q_i); palm p += R off_7."""

    def __init__(self, chain):
        self.axes = np.asarray(chain.axes, np.float64)
        self.axes = self.axes / np.linalg.norm(self.axes, axis=1, keepdims=True)
        self.K = _skew(self.axes)
        self.K2 = self.K @ self.K
        self.offsets = np.asarray(chain.offsets, np.float64)
        self.lo = np.asarray(chain.q_min, np.float64)
        self.hi = np.asarray(chain.q_max, np.float64)

    def kin(self, q):
        return Kin(self, np.asarray(q, np.float64))

    def mm(self, q):
        return self.kin(q).mm()


def _vee_skew(M):
    return 0.5 * np.stack([M[..., 2, 1] - M[..., 1, 2], M[..., 0, 2] - M[..., 2, 0], M[..., 1, 0] - M[..., 0, 1]], -1)


def pose_residual(k, p_t, R_t):
    """(..., 6) [p − p_t; vee of the skew part of R_tᵀ R] and its Jacobian (..., 6, 7); the rotation part
    is also zero at half turns, so it only serves near the pose (SLSQP's constraint)."""
    M = R_t.T @ k.R
    e = np.concatenate([k.p - p_t, _vee_skew(M)], -1)
    dM = _skew(k.a @ R_t) @ M[..., None, :, :]  # (..., 7, 3, 3): d(R_tᵀ R)/dq_i = [R_tᵀ a_i]× M
    return e, np.concatenate([k.J[..., :3, :], _vee_skew(dM).swapaxes(-1, -2)], -2)


def _residual12(k, p_t, R_t):
    """(..., 12) [2 (p − p_t); R − R_t (flattened)], zero only on the pose, and its Jacobian (..., 12, 7)."""
    shape = k.p.shape[:-1]
    e = np.concatenate([2.0 * (k.p - p_t), (k.R - R_t).reshape(shape + (9,))], -1)
    dR = _skew(k.a) @ k.R[..., None, :, :]  # (..., 7, 3, 3): dR/dq_i = [a_i]× R
    return e, np.concatenate([2.0 * k.J[..., :3, :], dR.reshape(shape + (7, 9)).swapaxes(-1, -2)], -2)


def pose_error(arm, q, p_t, R_t):
    """(position error (m), rotation angle error (rad))."""
    k = arm.kin(q)
    M = R_t.T @ k.R
    angle = np.arctan2(np.linalg.norm(_vee_skew(M), axis=-1), (np.trace(M, axis1=-2, axis2=-1) - 1.0) / 2.0)
    return np.linalg.norm(k.p - p_t, axis=-1), angle


# ----------------------------------------------------------------------------- oracle


def _wrap(arm, q):
    """q shifted by multiples of 2π to the nearest copy of the joint range [lo, hi] (revolute joints)."""
    w = arm.lo + np.mod(q - arm.lo, 2 * np.pi)  # in [lo, lo + 2π)
    below = (w > arm.hi) & (w - arm.hi > arm.lo + 2 * np.pi - w)  # nearer to lo going round
    return np.where(below, w - 2 * np.pi, w)


def _lm(arm, q, p_t, R_t, n_iter, w_lim=None):
    """Batched Levenberg–Marquardt on the 12-residual.

    ``w_lim`` None: steps clipped to the joint limits. Otherwise the limits enter as penalty residuals
    w_lim · (distance outside [lo, hi]) with q wrapped to the nearest copy of the range (w_lim = 0:
    no limits), so a solution outside the limits can slide along the self-motion into them.
    """

    def resid(q):
        e, Jr = _residual12(arm.kin(q), p_t, R_t)
        if w_lim is None:
            return e, Jr
        lo, hi = q < arm.lo, q > arm.hi
        v = w_lim * np.where(lo, arm.lo - q, np.where(hi, q - arm.hi, 0.0))
        dv = w_lim * np.where(lo, -1.0, np.where(hi, 1.0, 0.0))
        Jv = dv[..., :, None] * np.eye(7)
        return np.concatenate([e, v], -1), np.concatenate([Jr, Jv], -2)

    def project(q):
        return np.clip(q, arm.lo, arm.hi) if w_lim is None else _wrap(arm, q)

    q = project(q)
    lam = np.full(q.shape[0], 1e-2)
    e, Jr = resid(q)
    cost = np.sum(e * e, -1)
    for _ in range(n_iter):
        A = Jr.swapaxes(-1, -2) @ Jr + lam[:, None, None] * np.eye(7)
        dq = -np.linalg.solve(A, Jr.swapaxes(-1, -2) @ e[..., None])[..., 0]
        dq *= np.minimum(1.0, 0.5 / np.maximum(np.max(np.abs(dq), -1), 1e-12))[:, None]
        qn = project(q + dq)
        en, Jn = resid(qn)
        cn = np.sum(en * en, -1)
        ok = cn < cost
        q = np.where(ok[:, None], qn, q)
        e = np.where(ok[:, None], en, e)
        Jr = np.where(ok[:, None, None], Jn, Jr)
        cost = np.where(ok, cn, cost)
        lam = np.clip(np.where(ok, lam * 0.3, lam * 4.0), 1e-12, 1e3)
    return q


def _ik(arm, seeds, p_t, R_t):
    """IK from many seeds: unconstrained LM, then the limits as penalties of growing weight, then
    clipped LM to finish inside the limits."""
    q = _lm(arm, seeds, p_t, R_t, 30, w_lim=0.0)
    for w in (0.3, 3.0, 30.0):
        q = _lm(arm, q, p_t, R_t, 15, w_lim=w)
    return _lm(arm, q, p_t, R_t, 15)


def _on_pose(arm, q, p_t, R_t, pos_tol=POS_TOL, rot_tol=ROT_TOL):
    ep, er = pose_error(arm, q, p_t, R_t)
    return (ep <= pos_tol) & (er <= rot_tol)


def _newton(k, q, arm, p_t, R_t):
    """One Gauss–Newton step back onto the pose (minimum norm, clipped to the limits)."""
    e = np.concatenate([p_t - k.p, 0.5 * np.sum(_cross(k.R.swapaxes(-1, -2), R_t.T), -2)], -1)
    A = k.J @ k.J.swapaxes(-1, -2) + 1e-12 * np.eye(6)
    return np.clip(q + (k.J.swapaxes(-1, -2) @ np.linalg.solve(A, e[..., None]))[..., 0], arm.lo, arm.hi)


def _ascend(arm, q, p_t, R_t, n_iter):
    """Batched null-space ascent of log MM on the pose, joint limits by clipping, adaptive step."""
    step = np.full(q.shape[0], 0.05)
    k = arm.kin(q)
    f, g = k.log_mm_grad()
    J = k.J
    for _ in range(n_iter):
        # the gradient projected onto the null space of J (the self-motion)
        gn = g - (J.swapaxes(-1, -2) @ np.linalg.solve(J @ J.swapaxes(-1, -2), J @ g[..., None]))[..., 0]
        dq = gn * (step / np.maximum(np.linalg.norm(gn, axis=-1), 1e-12))[:, None]
        qn = np.clip(q + dq, arm.lo, arm.hi)
        for _ in range(2):
            qn = _newton(arm.kin(qn), qn, arm, p_t, R_t)
        kn = arm.kin(qn)
        fn, gn_ = kn.log_mm_grad()
        ep = np.linalg.norm(kn.p - p_t, axis=-1)
        ok = (fn > f) & (ep < 1e-6)
        q = np.where(ok[:, None], qn, q)
        f = np.where(ok, fn, f)
        g = np.where(ok[:, None], gn_, g)
        J = np.where(ok[:, None, None], kn.J, J)
        step = np.clip(np.where(ok, step * 1.5, step * 0.3), 1e-7, 0.3)
    return q, f


def _slsqp(arm, q0, p_t, R_t):
    def fun(q):
        f, g = arm.kin(q).log_mm_grad()
        return -f, -g

    res = minimize(
        fun,
        q0,
        jac=True,
        method="SLSQP",
        bounds=list(zip(arm.lo, arm.hi)),
        constraints=[
            dict(
                type="eq",
                fun=lambda q: pose_residual(arm.kin(q), p_t, R_t)[0],
                jac=lambda q: pose_residual(arm.kin(q), p_t, R_t)[1],
            )
        ],
        options=dict(maxiter=100, ftol=1e-13),
    )
    return np.clip(res.x, arm.lo, arm.hi)


def oracle_cell(arm, rpy, l, rng, q_extra=None, n_seeds=N_SEEDS, n_slsqp=4, n_ascent=60):
    """(best MM, its q, number of seeds on the pose) for the palm at (0, 0, −l), orientation rot_xyz(rpy)."""
    p_t = np.array([0.0, 0.0, -l])
    R_t = rot_xyz(*rpy)
    seeds = rng.uniform(arm.lo, arm.hi, (n_seeds, 7))
    if q_extra is not None:
        seeds = np.concatenate([np.asarray(q_extra, np.float64).reshape(-1, 7), seeds])
    q = _ik(arm, seeds, p_t, R_t)
    ok = _on_pose(arm, q, p_t, R_t)
    if not np.any(ok):
        return 0.0, None, 0
    q, f = _ascend(arm, q[ok], p_t, R_t, n_ascent)
    starts = []
    for i in np.argsort(-f):  # the best few distinct local maxima
        if all(np.max(np.abs(q[i] - s)) > 1e-2 for s in starts):
            starts.append(q[i])
        if len(starts) == n_slsqp:
            break
    cands = np.concatenate([q, np.stack([_slsqp(arm, s, p_t, R_t) for s in starts])])
    cands = _lm(arm, cands, p_t, R_t, 4)  # polish the pose the ascent and SLSQP tolerances leave
    mm = np.where(_on_pose(arm, cands, p_t, R_t), arm.mm(cands), 0.0)
    i = int(np.argmax(mm))
    return float(mm[i]), cands[i], int(ok.sum())


def reachable_anywhere(arm, rpy, l, rng, n_seeds=2 * N_SEEDS):
    """Whether any of ``n_seeds`` random seeds reaches the pose (:func:`_ik`), at the table's own
    tolerance (1e-4 m, 1e-3 rad)."""
    p_t = np.array([0.0, 0.0, -l])
    R_t = rot_xyz(*rpy)
    q = _ik(arm, rng.uniform(arm.lo, arm.hi, (n_seeds, 7)), p_t, R_t)
    return bool(np.any(_on_pose(arm, q, p_t, R_t, 1e-4, 1e-3)))


# ----------------------------------------------------------------------------- tests


@pytest.fixture(scope="module")
def table(robot):
    return rj.reach_table(robot, "right", progress=False)


@pytest.fixture(scope="module")
def arm(robot):
    return Arm(robot.arm)


def test_fk_matches_reach_jax(robot, arm):
    """This file's FK and Jacobian against reach_jax.kinematics; its log-MM gradient and pose-residual
    Jacobian against central differences."""
    import jax.numpy as jnp

    from reach_jax.kinematics import arm_fk, arm_jacobian

    rng = np.random.default_rng(0)
    qs = rng.uniform(arm.lo, arm.hi, (8, 7))
    k = arm.kin(qs)
    for i, q in enumerate(qs):
        p_rj, R_rj = arm_fk(jnp.asarray(q), robot.arm)
        np.testing.assert_allclose(k.p[i], np.asarray(p_rj), atol=1e-12)
        np.testing.assert_allclose(k.R[i], np.asarray(R_rj), atol=1e-12)
        np.testing.assert_allclose(k.J[i], np.asarray(arm_jacobian(jnp.asarray(q), robot.arm)), atol=1e-12)
    f, g = k.log_mm_grad()
    h = 1e-6
    fd = np.stack(
        [(arm.kin(qs + h * e).log_mm_grad()[0] - arm.kin(qs - h * e).log_mm_grad()[0]) / (2 * h) for e in np.eye(7)], -1
    )
    np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.exp(f), k.mm(), rtol=1e-10)
    p_t, R_t = np.array([0.1, -0.2, -0.4]), rot_xyz(0.3, -0.2, 0.5)
    for res in (pose_residual, _residual12):
        J = res(k, p_t, R_t)[1]
        fd = np.stack(
            [
                (res(arm.kin(qs + h * e), p_t, R_t)[0] - res(arm.kin(qs - h * e), p_t, R_t)[0]) / (2 * h)
                for e in np.eye(7)
            ],
            -1,
        )
        np.testing.assert_allclose(J, fd, atol=1e-7)


def test_mm_does_not_depend_on_the_reference_point(arm):
    """√det(J Jᵀ) is the same for the Jacobian of the palm point and of the wrist centre: the two differ by
    the unimodular factor [[I, [p − w]×], [0, I]], so the choice of point only moves the distance axis."""
    rng = np.random.default_rng(1)
    k = arm.kin(rng.uniform(arm.lo, arm.hi, (6, 7)))
    w = k.ps[..., 4, :]  # wrist yaw joint: the centre of DRC-Hubo's spherical wrist
    Jw = np.concatenate([_cross(k.a, w[..., None, :] - k.ps), k.a], -1).swapaxes(-1, -2)
    np.testing.assert_allclose(np.sqrt(np.linalg.det(Jw @ Jw.swapaxes(-1, -2))), k.mm(), rtol=1e-9)


def _sample(table, rng, reachable, n):
    mm = np.asarray(table.mm)
    idx = np.argwhere(mm > 0) if reachable else np.argwhere(mm == 0)
    return idx[rng.choice(len(idx), size=min(n, len(idx)), replace=False)]


def test_table_is_the_best_over_the_self_motion(table, arm):
    """≥ 99 % of sampled reachable cells within 2 % of the oracle; the table's q is on the pose with the MM
    it stores; the oracle (which starts from that q too) never lies below the table."""
    t0 = time.perf_counter()
    rng = np.random.default_rng(20240607)
    ang, dist = np.asarray(table.angles, np.float64), np.asarray(table.distances, np.float64)
    mm_t, q_t = np.asarray(table.mm, np.float64), np.asarray(table.q, np.float64)
    ratios, rows = [], []
    for ir, ip, iy, il in _sample(table, rng, True, N_CELLS):
        rpy, l = (ang[ir], ang[ip], ang[iy]), dist[il]
        qt = q_t[ir, ip, iy, il]
        assert np.all(qt >= arm.lo) and np.all(qt <= arm.hi), (rpy, l, qt)
        ep, er = pose_error(arm, qt, np.array([0.0, 0.0, -l]), rot_xyz(*rpy))
        assert ep <= 1.5e-4 and er <= 1.5e-3, (rpy, l, ep, er)  # the table's q reaches the pose
        assert arm.mm(qt) == pytest.approx(mm_t[ir, ip, iy, il], rel=1e-4, abs=1e-7)
        mm_o, _, n_on = oracle_cell(arm, rpy, l, rng, q_extra=qt)
        assert n_on > 0, (rpy, l)
        ratio = mm_t[ir, ip, iy, il] / mm_o
        ratios.append(ratio)
        rows.append((np.rad2deg(rpy).round(0), l, mm_t[ir, ip, iy, il], mm_o))
        # The oracle starts from the table's q: it is never below the table (beyond float32 and the pose
        # tolerance), else the table's pose check or its MM would be wrong.
        assert ratio <= 1.001, rows[-1]
    ratios = np.asarray(ratios)
    worst = [rows[i] for i in np.argsort(ratios)[:5]]
    print(
        f"\n{len(ratios)} cells in {time.perf_counter() - t0:.1f} s: within 2 % {np.mean(ratios >= 0.98):.1%}, "
        f"within 1 % {np.mean(ratios >= 0.99):.1%}, within 5 % {np.mean(ratios >= 0.95):.1%}, "
        f"median {np.median(ratios):.4f}, min {ratios.min():.3f}"
    )
    for r in worst:
        print("  rpy", r[0], "l", r[1], f"table {r[2]:.5f} oracle {r[3]:.5f}")
    assert np.mean(ratios >= 0.98) >= 0.99, worst


def test_unreachable_cells_are_unreachable(table, arm):
    """Cells the table calls unreachable (MM 0): no seed of the oracle's IK reaches them within the limits.
    Half of them on the boundary of the reachable set (a reachable neighbour along the distance axis)."""
    rng = np.random.default_rng(7)
    ang, dist = np.asarray(table.angles, np.float64), np.asarray(table.distances, np.float64)
    ok = np.asarray(table.mm) > 0
    near = np.zeros_like(ok)
    near[..., 1:] |= ok[..., :-1]
    near[..., :-1] |= ok[..., 1:]
    edge = np.argwhere(~ok & near)
    cells = np.concatenate([edge[rng.choice(len(edge), N_UNREACHABLE // 2, replace=False)],
                            _sample(table, rng, False, N_UNREACHABLE // 2)])  # fmt: skip
    for ir, ip, iy, il in cells:
        rpy, l = (ang[ir], ang[ip], ang[iy]), dist[il]
        assert not reachable_anywhere(arm, rpy, l, rng), (np.rad2deg(rpy), l)


def _elbow_bound(arm):
    """The shortest shoulder–wrist distance the elbow limits allow (m): |off_3 + Rot(axis_3, q_4) off_4|
    minimised over q_4 in its range (DRC-Hubo's shoulder and wrist joints intersect, offsets 0–2, 5, 6 zero)."""
    assert np.allclose(arm.offsets[[0, 1, 2, 5, 6]], 0.0)
    q4 = np.linspace(arm.lo[3], arm.hi[3], 20001)
    R = arm.K[3][None] * np.sin(q4)[:, None, None] + arm.K2[3][None] * (1 - np.cos(q4))[:, None, None] + np.eye(3)
    return float(np.min(np.linalg.norm(arm.offsets[3] + R @ arm.offsets[4], axis=-1)))


def test_distance_convention_and_the_elbow_limit(table, arm):
    """The table's distance is shoulder point to palm point. At the neutral orientation (hand along the
    reach direction) its curve starts where the elbow limit puts it: the shortest shoulder–wrist distance
    (elbow bent to its limit) plus the wrist-to-palm length. That shortest shoulder–wrist distance is the
    0.30 m where the paper's Fig. 3 starts. Relaxing the elbow limit makes shorter distances reachable."""
    d_sw = _elbow_bound(arm)
    assert d_sw == pytest.approx(0.30, abs=0.005)  # Fig. 3's distance axis starts at 0.30 m
    l_min = d_sw + np.linalg.norm(arm.offsets[7])
    ang, dist = np.asarray(table.angles), np.asarray(table.distances)
    i0 = int(np.argmin(np.abs(ang)))
    curve = np.asarray(table.mm)[i0, i0, i0]
    assert np.all(curve[dist < l_min - 1e-3] == 0)
    assert np.all(curve[(dist > l_min + 1e-3) & (dist < 0.74)] > 0)
    rng = np.random.default_rng(11)
    l = 0.40  # out of reach, only because of the elbow limit
    assert l < l_min - 0.02
    assert not reachable_anywhere(arm, (0.0, 0.0, 0.0), l, rng)
    relaxed = Arm(rj.drc_hubo().arm)
    relaxed.lo = relaxed.lo.copy()
    relaxed.lo[3] = -3.0
    assert reachable_anywhere(relaxed, (0.0, 0.0, 0.0), l, rng)
