"""The bounded KKT–LM pelvis solve (eq. 2.7–2.12, Fig. 4) against independent references.

Oracles, all built here and not from reach_jax:

* P(Θ) from the transform chain of eq. 2.4 (Trans_z(θ1 + θ01) R_y(θ2) R_z(θ3) applied to (0, d12, lb),
  docs/derivations.md#eq-24-shoulder-position), with its Jacobian by matrix calculus;
* SciPy SLSQP with the equality constraint 2.7.2 and the pelvis bounds, multi-started (Θ0, Θ*
  and random points), each result refined by Newton on the KKT system (active bounds held), the
  lowest objective kept;
* first- and second-order optimality checked with ``jax.hessian`` of a Lagrangian written here
  and a NumPy null space of the active constraint normals.

Reachable targets are built so that feasibility is guaranteed: Θ* uniform inside the bounds, u a
uniform random direction, l0 uniform in [0.30, 0.74] m, T = P(Θ*) + l0·u.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq, minimize

import reach_jax as rj

_N = 240  # reachable oracle targets
_THETA_TOL = 1e-6  # Θ vs SLSQP's optimum (m, rad)
_OBJ_TOL = 1e-9  # reach_jax's objective may exceed SLSQP's by at most this
_DIST_TOL = 1e-9  # | ‖T − P‖ − l0 | at converged lanes (m)
_KKT_TOL = 1e-8  # free stationarity rows, scaled by 2·max W_S (m or rad)
_BOUND_TOL = 1e-12  # "at a bound" (m, rad)
_F32_TOL = 1e-4  # float32 vs float64 Θ on lanes both converge (m, rad)
_MIN_OK_FRACTION = 0.95  # measured 0.983 (236/240) at seed 0 with SolverOptions() defaults (starts=2)
_SLSQP_STARTS = 4  # random starts besides Θ0 and Θ*


# ----------------------------------------------------------------------------- independent model


def _rot_y(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _drot_y(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[-s, 0.0, c], [0.0, 0.0, 0.0], [-c, 0.0, -s]])


def _drot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[-s, -c, 0.0], [c, -s, 0.0], [0.0, 0.0, 0.0]])


def _d2rot_y(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[-c, 0.0, -s], [0.0, 0.0, 0.0], [s, 0.0, -c]])


def _d2rot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[-c, s, 0.0], [-s, -c, 0.0], [0.0, 0.0, 0.0]])


class _Model:
    """Shoulder position of eq. 2.4 as a transform chain, and the posture problem (2.7, 2.17)."""

    def __init__(self, robot, hand="right"):
        self.d12 = float(robot.d12) * (-1.0 if hand == "right" else 1.0)
        self.lb, self.theta01 = float(robot.lb), float(robot.theta01)
        self.lo, self.hi = np.asarray(robot.theta_min, float), np.asarray(robot.theta_max, float)
        self.v = np.array([0.0, self.d12, self.lb])

    def P(self, th):
        return np.array([0.0, 0.0, th[0] + self.theta01]) + _rot_y(th[1]) @ _rot_z(th[2]) @ self.v

    def dP(self, th):
        """(3, 3) ∂P/∂θ_i in column i."""
        c1 = np.array([0.0, 0.0, 1.0])
        c2 = _drot_y(th[1]) @ _rot_z(th[2]) @ self.v
        c3 = _rot_y(th[1]) @ _drot_z(th[2]) @ self.v
        return np.stack([c1, c2, c3], axis=1)

    def hess_r2(self, th, T):
        """(3, 3) ∇²_Θ ‖T − P(Θ)‖² = 2 dPᵀdP − 2 Σ_k r_k ∇²P_k, r = T − P."""
        r, dP = T - self.P(th), self.dP(th)
        Ry, Rz, dRy, dRz = _rot_y(th[1]), _rot_z(th[2]), _drot_y(th[1]), _drot_z(th[2])
        d2 = np.zeros((3, 3, 3))
        d2[1, 1] = _d2rot_y(th[1]) @ Rz @ self.v
        d2[1, 2] = d2[2, 1] = dRy @ dRz @ self.v
        d2[2, 2] = Ry @ _d2rot_z(th[2]) @ self.v
        return 2.0 * dP.T @ dP - 2.0 * d2 @ r

    def P_jnp(self, th):
        c2, s2, c3, s3 = jnp.cos(th[1]), jnp.sin(th[1]), jnp.cos(th[2]), jnp.sin(th[2])
        Ry = jnp.array([[c2, 0.0, s2], [0.0, 1.0, 0.0], [-s2, 0.0, c2]])
        Rz = jnp.array([[c3, -s3, 0.0], [s3, c3, 0.0], [0.0, 0.0, 1.0]])
        return jnp.array([0.0, 0.0, th[0] + self.theta01]) + Ry @ Rz @ jnp.asarray(self.v)

    def g(self, th, T, l0):
        r = T - self.P(th)
        return r @ r - l0**2

    def grad_g(self, th, T, l0):
        return -2.0 * (T - self.P(th)) @ self.dP(th)


def _reachable(model, n, seed, l0_range=(0.30, 0.74)):
    """(T (n, 3), l0 (n,), Θ* (n, 3)) with T = P(Θ*) + l0·u, Θ* inside the bounds."""
    rng = np.random.default_rng(seed)
    th_star = rng.uniform(model.lo, model.hi, size=(n, 3))
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    l0 = rng.uniform(*l0_range, size=n)
    T = np.array([model.P(t) for t in th_star]) + l0[:, None] * u
    return T, l0, th_star


def _slsqp_run(model, T, l0, theta0, w, x0, bounds):
    return minimize(
        lambda th: np.sum(w * (th - theta0) ** 2),
        x0,
        jac=lambda th: 2.0 * w * (th - theta0),
        method="SLSQP",
        constraints=[{"type": "eq", "fun": lambda th: model.g(th, T, l0), "jac": lambda th: model.grad_g(th, T, l0)}],
        bounds=bounds,
        options=dict(ftol=1e-12, maxiter=200),
    )


def _newton_polish(model, x, T, l0, theta0, w, bounded):
    """Refine an SLSQP point to machine precision: Newton on the KKT system, active bounds held fixed.

    Bounds within 1e-7 of x count as active. Returns (Θ, λ) or None if the refined point is not a
    feasible KKT point with right-signed bound multipliers.
    """
    x = np.array(x, float)
    at_lo = bounded & (np.abs(x - model.lo) < 1e-7)
    at_hi = bounded & (np.abs(x - model.hi) < 1e-7)
    x[at_lo], x[at_hi] = model.lo[at_lo], model.hi[at_hi]
    free = ~(at_lo | at_hi)
    nf = int(free.sum())
    grad_f = 2.0 * w * (x - theta0)
    lam = float(np.linalg.lstsq(model.grad_g(x, T, l0)[free, None], grad_f[free], rcond=None)[0][0])
    for _ in range(8):
        gg = model.grad_g(x, T, l0)
        H = 2.0 * np.diag(w) - lam * model.hess_r2(x, T)
        F = np.concatenate([(2.0 * w * (x - theta0) - lam * gg)[free], [model.g(x, T, l0)]])
        J = np.zeros((nf + 1, nf + 1))
        J[:nf, :nf] = H[np.ix_(free, free)]
        J[:nf, nf] = -gg[free]
        J[nf, :nf] = gg[free]
        step = np.linalg.solve(J, -F)
        x[free] += step[:nf]
        lam += step[nf]
        if np.max(np.abs(step)) < 1e-15:
            break
    stat = 2.0 * w * (x - theta0) - lam * model.grad_g(x, T, l0)
    ok = abs(np.linalg.norm(T - model.P(x)) - l0) < 1e-12 and np.all(np.abs(stat[free]) < 1e-10)
    ok &= bool(np.all(stat[at_hi] <= 1e-10) and np.all(stat[at_lo] >= -1e-10))
    if bounded:
        ok &= bool(np.all(x >= model.lo) and np.all(x <= model.hi))
    return (x, lam) if ok else None


class _Optimum:
    def __init__(self, x, lam, fun):
        self.x, self.lam, self.fun = x, lam, fun


def _slsqp(model, T, l0, theta0, w, starts, bounded=True):
    """Best KKT point of min Σ w(θ − θ0)² s.t. ‖T − P‖² = l0² (and bounds) from SLSQP runs at ``starts``.

    SLSQP results within 1e-6 of the lowest objective are refined by :func:`_newton_polish`; the
    lowest refined objective wins.
    """
    bounds = list(zip(model.lo, model.hi)) if bounded else None
    runs = []
    for x0 in starts:
        x0 = np.clip(x0, model.lo, model.hi) if bounded else np.asarray(x0, float)
        r = _slsqp_run(model, T, l0, theta0, w, x0, bounds)
        if np.all(np.isfinite(r.x)) and abs(np.linalg.norm(T - model.P(r.x)) - l0) < 1e-5:
            runs.append(r)
    best = None
    cut = min((r.fun for r in runs), default=np.inf) + 1e-6
    for r in sorted(runs, key=lambda r: r.fun):
        if r.fun > cut:
            break
        polished = _newton_polish(model, r.x, T, l0, theta0, w, bounded)
        if polished is None:
            continue
        fun = float(np.sum(w * (polished[0] - theta0) ** 2))
        if best is None or fun < best.fun:
            best = _Optimum(polished[0], polished[1], fun)
    return best


_SMALL = 8  # every small query is padded to this batch size, so one compilation serves them all


def _solve_small(T, l0, theta0=None, weights=None, robot=None, options=None):
    """rj.solve_pelvis on n ≤ _SMALL targets, padded with copies of the last lane."""
    T = np.atleast_2d(np.asarray(T, float))
    n = T.shape[0]

    def pad(x, width):
        if x is None:
            return None
        x = np.broadcast_to(np.asarray(x, float), (n, *width))
        return np.concatenate([x, np.repeat(x[-1:], _SMALL - n, axis=0)])

    sol = rj.solve_pelvis(
        pad(T, (3,)), pad(l0, ()), pad(theta0, (3,)), pad(weights, (3,)), robot=robot, options=options
    )
    return jax.tree_util.tree_map(lambda a: a[:n], sol)


def _status_names(status):
    return rj.Status.counts(status)


# ----------------------------------------------------------------------------- the oracle batch


@pytest.fixture(scope="module")
def model(robot):
    return _Model(robot)


@pytest.fixture(scope="module")
def reachable(robot, model):
    return _solve_reachable(robot, model)


def _solve_reachable(robot, model):
    """reach_jax and SLSQP on _N reachable targets; half with Θ0 = 0, W_S = 1, half randomised."""
    T, l0, th_star = _reachable(model, _N, seed=0)
    rng = np.random.default_rng(1)
    theta0 = np.zeros((_N, 3))
    w = np.ones((_N, 3))
    half = _N // 2
    theta0[half:] = 0.5 * rng.uniform(model.lo, model.hi, size=(_N - half, 3))
    w[half:] = np.exp(rng.uniform(np.log(0.2), np.log(5.0), size=(_N - half, 3)))
    sol = rj.solve_pelvis(T, l0, theta0=theta0, weights=w, robot=robot)
    oracle = []
    for i in range(_N):
        starts = [theta0[i] + 0.01, th_star[i], *rng.uniform(model.lo, model.hi, size=(_SLSQP_STARTS, 3))]
        oracle.append(_slsqp(model, T[i], l0[i], theta0[i], w[i], starts))
    return dict(T=T, l0=l0, theta0=theta0, w=w, sol=sol, oracle=oracle)


def test_oracle_model_matches_eq_2_6(robot, model):
    """The oracle's transform chain is the same P(Θ) as rj.shoulder_position, and its derivatives are right."""
    rng = np.random.default_rng(7)
    th = rng.uniform(-1.5, 1.5, size=(20, 3))
    T = rng.uniform(-1.0, 1.0, size=(20, 3))
    P_rj = np.asarray(rj.shoulder_position(jnp.asarray(th), robot, "right"))
    np.testing.assert_allclose(np.array([model.P(t) for t in th]), P_rj, atol=1e-14)
    jac = jax.jit(jax.jacobian(model.P_jnp))
    hess = jax.jit(jax.hessian(lambda x, T: jnp.sum((T - model.P_jnp(x)) ** 2)))
    for t, tg in zip(th, T):
        np.testing.assert_allclose(model.dP(t), np.asarray(jac(jnp.asarray(t))), atol=1e-14)
        np.testing.assert_allclose(model.hess_r2(t, tg), np.asarray(hess(jnp.asarray(t), jnp.asarray(tg))), atol=1e-13)


def _objective(theta, theta0, w):
    return np.sum(w * (theta - theta0) ** 2, axis=-1)


def test_reachable_convergence_fraction(reachable):
    """Every target is reachable by construction, so nearly every lane must be a valid answer."""
    ok = rj.Status.is_ok(reachable["sol"].status)
    assert all(r is not None for r in reachable["oracle"]), "SLSQP found no feasible point for a reachable target"
    frac = ok.mean()
    print(f"reach_jax ok fraction on {_N} reachable targets: {frac:.3f} {_status_names(reachable['sol'].status)}")
    assert frac >= _MIN_OK_FRACTION


def test_reachable_never_reported_unreachable(reachable):
    status = np.asarray(reachable["sol"].status)
    bad = np.flatnonzero(status == rj.Status.UNREACHABLE)
    assert bad.size == 0, f"{bad.size} reachable lanes reported UNREACHABLE: {bad.tolist()}"


@pytest.mark.xfail(
    reason="KNOWN LIMITATION (documented in SolverOptions.starts): with SolverOptions(starts=1) "
    "(the paper's single start from Θ0) the clipped Gauss-Newton "
    "iteration has a fixed point that is not a KKT point: θ1 = 0.03 (upper bound), h = (0.68, 0.20, 0.08, "
    "0.035); each iteration releases the bound (stat_1 > 0), the full step pushes θ1 above the bound and "
    "the clip puts it back, with no merit/line-search test, so a reachable target never converges, even "
    "after 100 iterations (the default starts=2 hides this lane)",
    strict=True,
    raises=AssertionError,
)
def test_single_start_does_not_stick_on_a_bound(robot, model):
    T = np.array([0.23759866, -0.37977167, 1.25107787])  # feasible: the bounded SLSQP optimum exists
    l0 = 0.4375259978090922
    r = _slsqp(model, T, l0, np.zeros(3), np.ones(3), [np.full(3, 0.01), np.array([-0.2, -0.1, 1.4])])
    if r is None:  # not an AssertionError: an oracle failure must not pass as the expected failure
        raise RuntimeError("SLSQP found no feasible point")
    sol = _solve_small(T, l0, robot=robot, options=rj.SolverOptions(starts=1, max_iter=100))
    assert rj.Status.is_ok(sol.status[0]), rj.Status(int(sol.status[0])).name
    np.testing.assert_allclose(np.asarray(sol.theta[0]), r.x, atol=_THETA_TOL)


def _deviation(reachable):
    sol = reachable["sol"]
    ok = rj.Status.is_ok(sol.status)
    theta = np.asarray(sol.theta)
    x = np.array([r.x for r in reachable["oracle"]])
    f_rj = _objective(theta, reachable["theta0"], reachable["w"])
    f_sp = np.array([r.fun for r in reachable["oracle"]])
    dev = np.max(np.abs(theta - x), axis=1)
    return ok, dev, f_rj - f_sp


def test_matches_slsqp_where_same_minimum(reachable):
    """Where reach_jax lands on SLSQP's minimum (objective no worse), Θ agrees to 1e-6; that is most lanes."""
    ok, dev, excess = _deviation(reachable)
    same = ok & (np.abs(excess) <= _OBJ_TOL)
    better = ok & (excess < -_OBJ_TOL)  # a lower minimum than all of SLSQP's starts found
    print(f"max |Θ − Θ_SLSQP| on {same.sum()} matching lanes: {dev[same].max():.2e}; {better.sum()} lanes better")
    assert same.sum() >= 0.9 * _N
    assert np.all(dev[same] <= _THETA_TOL), np.flatnonzero(same & (dev > _THETA_TOL))


@pytest.mark.xfail(
    reason="KNOWN LIMITATION (a local method with a coarse global start): the lower of the minima from Θ0 "
    "and from the grid's best node (SolverOptions.grid = 9) is still not SLSQP's best on 1 of 240 lanes "
    "(objective excess 6e-4; before the grid start 4 lanes, 0.010 to 2.07; a 13 × 13 grid does not help)",
    strict=True,
    raises=AssertionError,
)
def test_never_worse_than_slsqp(reachable):
    ok, dev, excess = _deviation(reachable)
    worse = np.flatnonzero(ok & (excess > _OBJ_TOL))
    assert worse.size == 0, f"{worse.size} ok lanes worse than SLSQP, max excess {excess[worse].max():.3g}"
    assert np.all(dev[ok] <= _THETA_TOL)


def test_ok_lanes_are_local_minima_for_slsqp(robot, model, reachable):
    """SLSQP started at reach_jax's answer does not move: every ok lane is at least a local minimum."""
    sol = reachable["sol"]
    theta = np.asarray(sol.theta)
    for i in np.flatnonzero(rj.Status.is_ok(sol.status)):
        args = (reachable["T"][i], reachable["l0"][i], reachable["theta0"][i], reachable["w"][i])
        r = _slsqp(model, *args, starts=[theta[i]])
        assert r is not None
        assert r.fun >= _objective(theta[i], args[2], args[3]) - _OBJ_TOL, i
        assert np.max(np.abs(r.x - theta[i])) <= _THETA_TOL, i


# ----------------------------------------------------------------------------- optimality conditions


def _lagrangian_hessians(model, th, T, l0, theta0, w, lam):
    """(n, 3, 3) ∇²_Θ [f − λ g] (convention of eq. 2.9.1), by jax.hessian of the transform-chain model."""

    def L(x, T, l0, theta0, w, lam):
        r = T - model.P_jnp(x)
        return jnp.sum(w * (x - theta0) ** 2) - lam * (r @ r - l0**2)

    hess = jax.jit(jax.vmap(jax.hessian(L)))
    return np.asarray(hess(*(jnp.asarray(a, jnp.float64) for a in (th, T, l0, theta0, w, lam))))


def _optimality(model, reachable, i):
    sol = reachable["sol"]
    th = np.asarray(sol.theta[i])
    T, l0, theta0, w = (reachable[k][i] for k in ("T", "l0", "theta0", "w"))
    grad_f = 2.0 * w * (th - theta0)
    grad_g = model.grad_g(th, T, l0)
    at_lo = np.abs(th - model.lo) <= _BOUND_TOL
    at_hi = np.abs(th - model.hi) <= _BOUND_TOL
    free = ~(at_lo | at_hi)
    # λ from the free stationarity rows (least squares), independent of sol.lam.
    lam = float(np.linalg.lstsq(grad_g[free, None], grad_f[free], rcond=None)[0][0]) if free.any() else None
    return th, T, l0, theta0, w, grad_f, grad_g, at_lo, at_hi, free, lam


def test_kkt_and_constraint_at_ok_lanes(robot, model, reachable):
    sol = reachable["sol"]
    ok = np.flatnonzero(rj.Status.is_ok(sol.status))
    for i in ok:
        th, T, l0, theta0, w, grad_f, grad_g, at_lo, at_hi, free, lam = _optimality(model, reachable, i)
        # Constraint 2.7.2 in the independent model, and within the bounds.
        assert abs(np.linalg.norm(T - model.P(th)) - l0) < _DIST_TOL, i
        assert np.all(th >= model.lo) and np.all(th <= model.hi), i
        # reach_jax's own KKT residual (eq. 2.9) on the free rows and g.
        Q = jnp.concatenate([jnp.asarray(th), sol.lam[i][None]])
        h = np.asarray(rj.kkt_residual(Q, jnp.asarray(T), l0, jnp.asarray(theta0), jnp.asarray(w), robot))
        scale = 2.0 * w.max()
        assert np.all(np.abs(h[:3][free]) <= _KKT_TOL * scale), (i, h)
        assert abs(h[3]) <= 1e-9, (i, h)
        # Independent stationarity and the λ sign convention of 2.9.1 (∇f − λ∇g = 0).
        stat = grad_f - float(sol.lam[i]) * grad_g
        assert np.all(np.abs(stat[free]) <= _KKT_TOL * scale), (i, stat)
        if lam is not None:
            assert abs(lam - float(sol.lam[i])) <= 1e-6 * (1.0 + abs(lam)), (i, lam, float(sol.lam[i]))


def test_bound_limited_lanes_have_right_signed_multipliers(model, reachable):
    """BOUND_LIMITED: some θ_i at a bound, its multiplier μ_i ≥ 0 (∇f − λ∇g = −μ_hi e_i + μ_lo e_i)."""
    sol = reachable["sol"]
    status = np.asarray(sol.status)
    lanes = np.flatnonzero(status == rj.Status.BOUND_LIMITED)
    assert lanes.size > 10  # the random targets exercise the bounds
    for i in lanes:
        th, T, l0, theta0, w, grad_f, grad_g, at_lo, at_hi, free, lam = _optimality(model, reachable, i)
        assert (at_lo | at_hi).any(), (i, th)
        stat = grad_f - float(sol.lam[i]) * grad_g
        tol = _KKT_TOL * 2.0 * w.max()
        assert np.all(stat[at_hi] <= tol), (i, stat)
        assert np.all(stat[at_lo] >= -tol), (i, stat)
    for i in np.flatnonzero(status == rj.Status.CONVERGED):
        th = np.asarray(sol.theta[i])
        assert np.all(np.abs(th - model.lo) > _BOUND_TOL) and np.all(np.abs(th - model.hi) > _BOUND_TOL), i


def test_second_order_projected_hessian_positive_definite(model, reachable):
    """Zᵀ ∇²L Z ≻ 0, Z a basis of the null space of [∇g; e_i for active bounds]: no max/saddle.

    See docs/derivations.md#second-order-test.
    """
    sol = reachable["sol"]
    ok = np.flatnonzero(rj.Status.is_ok(sol.status))
    args = [reachable[k][ok] for k in ("T", "l0", "theta0", "w")]
    hessians = _lagrangian_hessians(model, np.asarray(sol.theta)[ok], *args, np.asarray(sol.lam)[ok])
    for i, H in zip(ok, hessians):
        th, T, l0, theta0, w, grad_f, grad_g, at_lo, at_hi, free, lam = _optimality(model, reachable, i)
        A = np.vstack([grad_g[None], np.eye(3)[at_lo | at_hi]])
        _, sv, Vt = np.linalg.svd(A)
        Z = Vt[int(np.sum(sv > 1e-10)) :].T
        if Z.shape[1] == 0:
            continue  # a vertex: the constraints fix Θ
        eig = np.linalg.eigvalsh(Z.T @ H @ Z)
        assert eig.min() > 1e-8 * max(1.0, np.abs(H).max()), (i, eig)


# ----------------------------------------------------------------------------- the paper's Fig. 5 target

_FIG5 = np.array([-0.40, -0.25, 0.10])
_FIG5_DROP = 0.69  # docs/derivations.md#pelvis-bounds: unbounded optimum about 0.69 m below standing height


@pytest.fixture(scope="module")
def wide_robot(robot):
    return dataclasses.replace(robot, theta_min=jnp.array([-5.0, -3.0, -3.0]), theta_max=jnp.array([5.0, 3.0, 3.0]))


def _unbounded_theta1(model, l0):
    r = _slsqp(
        model, _FIG5, l0, np.zeros(3), np.ones(3), [np.full(3, 0.01), np.array([-0.6, -0.2, -0.1])], bounded=False
    )
    return r.x


def test_fig5_unbounded_pelvis_drop(robot, model, wide_robot):
    """With equal weights the unbounded optimum for Fig. 5 lowers the pelvis ≈ 0.69 m.

    See docs/derivations.md#pelvis-bounds.

    Found with SLSQP (no bounds): θ1 = −0.69 m at l0 ≈ 0.44 m; for l0 = 0.50–0.55 m the drop is
    0.60–0.64 m. Every l0 in 0.40–0.55 m puts θ1 below DRC-Hubo's −0.52 m limit.
    """
    l0_star = brentq(lambda l: _unbounded_theta1(model, l)[0] + _FIG5_DROP, 0.35, 0.60, xtol=1e-10)
    assert 0.42 < l0_star < 0.47
    l0s = np.array([0.40, 0.45, 0.50, 0.55, l0_star])
    sol = _solve_small(np.tile(_FIG5, (l0s.size, 1)), l0s, robot=wide_robot)
    assert np.all(np.asarray(sol.status) == rj.Status.CONVERGED), _status_names(sol.status)
    theta = np.asarray(sol.theta)
    ref = np.array([_unbounded_theta1(model, l) for l in l0s])
    np.testing.assert_allclose(theta, ref, atol=_THETA_TOL)
    assert abs(theta[-1, 0] + _FIG5_DROP) < _THETA_TOL
    assert np.all((theta[:, 0] > -0.75) & (theta[:, 0] < -0.58))  # 0.58–0.75 m drop over l0 = 0.40–0.55
    assert np.all(theta[:, 0] < float(robot.theta_min[0]))  # infeasible for the real robot
    assert np.all(np.diff(theta[:-1, 0]) > 0)  # a longer reach needs less lowering


def test_fig5_bounded_is_bound_limited(robot, model):
    l0s = np.array([0.40, 0.45, 0.50, 0.55])
    sol = _solve_small(np.tile(_FIG5, (l0s.size, 1)), l0s, robot=robot)
    assert np.all(np.asarray(sol.status) == rj.Status.BOUND_LIMITED), _status_names(sol.status)
    theta = np.asarray(sol.theta)
    np.testing.assert_array_equal(theta[:, 0], np.full(l0s.size, float(robot.theta_min[0])))
    for k, l0 in enumerate(l0s):
        r = _slsqp(model, _FIG5, l0, np.zeros(3), np.ones(3), [np.full(3, 0.01), np.array([-0.52, -0.5, -0.3])])
        np.testing.assert_allclose(theta[k], r.x, atol=_THETA_TOL)
        # Lower bound active: its multiplier ∂f/∂θ1 − λ ∂g/∂θ1 must be ≥ 0 (θ1 would go lower).
        stat1 = 2.0 * theta[k, 0] - float(sol.lam[k]) * model.grad_g(theta[k], _FIG5, l0)[0]
        assert stat1 > 0


# ----------------------------------------------------------------------------- unreachable, weights, dtype


def test_far_targets_unreachable(robot, model):
    T = np.array([[5.0, 0.0, 1.0], [-5.0, -5.0, 0.0], [0.0, 0.0, 6.0], [0.0, -5.0, 1.0]])
    sol = _solve_small(T, 0.6, robot=robot)
    np.testing.assert_array_equal(np.asarray(sol.status), rj.Status.UNREACHABLE)
    # No answer, so no posture: NaN (the batched entry point never returns the last iterate)
    assert np.all(np.isnan(np.asarray(sol.theta))) and np.all(np.isnan(np.asarray(sol.lam)))
    assert np.all(np.isfinite(np.asarray(sol.l0)))  # the diagnostics stay


def test_large_yaw_weight_keeps_yaw(robot, model):
    """Fig. 7b: W_S3 ≫ W_S1, W_S2 keeps θ3 at θ0,3; with equal weights the same targets twist the torso."""
    T = np.array([_FIG5, [0.55, -0.45, 0.9], [0.2, -0.7, 0.6], [0.6, 0.1, 1.0]])
    l0 = np.array([0.60, 0.60, 0.55, 0.65])
    theta0 = np.array([0.0, 0.0, 0.1])
    heavy = _solve_small(T, l0, theta0=theta0, weights=np.array([1.0, 1.0, 1e4]), robot=robot)
    equal = _solve_small(T, l0, theta0=theta0, robot=robot)
    assert rj.Status.is_ok(heavy.status).all() and rj.Status.is_ok(equal.status).all()
    assert np.all(np.abs(np.asarray(heavy.theta)[:, 2] - 0.1) < 2e-3)
    assert np.all(np.abs(np.asarray(equal.theta)[:, 2] - 0.1) > 0.02)
    for i in range(len(T)):
        r = _slsqp(model, T[i], l0[i], theta0, np.array([1.0, 1.0, 1e4]), [theta0 + 0.01, np.array([-0.3, 0.2, 0.1])])
        np.testing.assert_allclose(np.asarray(heavy.theta[i]), r.x, atol=_THETA_TOL)


def test_float32_agrees_with_float64(robot, reachable):
    args = [reachable[k].astype(np.float32) for k in ("T", "l0", "theta0", "w")]
    s32 = rj.solve_pelvis(*args[:2], theta0=args[2], weights=args[3], robot=robot)
    assert s32.theta.dtype == jnp.float32 and s32.lam.dtype == jnp.float32
    s64 = reachable["sol"]
    both = rj.Status.is_ok(s32.status) & rj.Status.is_ok(s64.status)
    assert both.mean() >= _MIN_OK_FRACTION - 0.02
    dev = np.max(np.abs(np.asarray(s32.theta, np.float64) - np.asarray(s64.theta)), axis=1)
    print(f"float32 vs float64: {both.sum()} lanes ok in both, max |ΔΘ| {dev[both].max():.2e}")
    assert np.all(dev[both] <= _F32_TOL), np.flatnonzero(both & (dev > _F32_TOL))


# ----------------------------------------------------------------------------- property


_unit = st.floats(0.0, 1.0, allow_nan=False)


def _target_from_draw(model, frac, angles, l0):
    th_star = model.lo + np.asarray(frac) * (model.hi - model.lo)
    az, el = angles
    u = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    return model.P(th_star) + l0 * u


_draw = dict(
    frac=st.tuples(_unit, _unit, _unit),
    angles=st.tuples(st.floats(-np.pi, np.pi), st.floats(-np.pi / 2, np.pi / 2)),
    l0=st.floats(0.30, 0.74),
)


@settings(max_examples=40, deadline=None)
@given(**_draw)
def test_property_ok_lanes_satisfy_constraint(robot, frac, angles, l0):
    model = _Model(robot)
    T = _target_from_draw(model, frac, angles, l0)
    sol = rj.solve_pelvis(T, l0, robot=robot)
    status = int(sol.status[0])
    # Only the pelvis solver's own codes (NOT_MINIMUM is an honest answer at a saddle or maximum).
    solver_codes = (rj.Status.CONVERGED, rj.Status.BOUND_LIMITED, rj.Status.UNREACHABLE, rj.Status.MAX_ITER)
    assert status in (*solver_codes, rj.Status.NOT_MINIMUM)
    th = np.asarray(sol.theta[0])
    if rj.Status.is_ok(status):
        assert np.all(np.isfinite(th)) and np.all(th >= model.lo) and np.all(th <= model.hi)
        assert abs(np.linalg.norm(T - model.P(th)) - l0) < _DIST_TOL
    else:
        assert np.all(np.isnan(th))  # no answer, no posture


@settings(max_examples=40, deadline=None)
@example(frac=(0.01, 0.365, 0.079), angles=(0.627, 0.97), l0=0.589)  # was reported UNREACHABLE
@given(**_draw)
def test_property_reachable_targets_never_unreachable(robot, frac, angles, l0):
    """A feasible target is never certified UNREACHABLE; a valid lane satisfies the constraint.

    (The method is local with a fixed budget, so a feasible lane may end MAX_ITER or NOT_MINIMUM,
    ~2 % of such random targets, see test_reachable_convergence_fraction for the measured rate.)
    """
    model = _Model(robot)
    T = _target_from_draw(model, frac, angles, l0)
    sol = rj.solve_pelvis(T, l0, robot=robot)
    status = int(sol.status[0])
    assert status != rj.Status.UNREACHABLE
    if rj.Status.is_ok(status):
        assert abs(np.linalg.norm(T - model.P(np.asarray(sol.theta[0]))) - l0) < _DIST_TOL


def test_budget_example_converges_with_more_iterations(robot):
    """The explicit example above is MAX_ITER at the default budget and converges with 16 iterations."""
    model = _Model(robot)
    T = _target_from_draw(model, (0.01, 0.365, 0.079), (0.627, 0.97), 0.589)
    sol = rj.solve_pelvis(T, 0.589, robot=robot, options=rj.SolverOptions(max_iter=16))
    assert rj.Status.is_ok(sol.status[0])
    assert abs(np.linalg.norm(T - model.P(np.asarray(sol.theta[0]))) - 0.589) < _DIST_TOL
