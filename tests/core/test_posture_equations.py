"""The posture problem: objective (2.7.1, 2.17), constraint (2.7.2) and KKT residual (2.9) against references.

References: SciPy's weighted squared Euclidean distance for f and float64 central differences
of it for ∇f, a SciPy composition of eq. 2.4 for the shoulder in g, and ``jax.grad`` /
``jax.hessian`` of the array forms for the closed-form derivatives used by the solver
(``constraint_terms``). Sign convention under test: eq. 2.9.1,
h = (∇f − λ∇g, g) (posture.py).
"""

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.distance import sqeuclidean
from scipy.spatial.transform import Rotation

import reach_jax as rj
from reach_jax.posture import constraint_terms, shoulder_terms

_TOL = 1e-12  # float64, relative to the size of the quantity (m², m²/rad, ...)
_TOL32 = 1e-5  # float32 vs float64, relative
_HANDS = ("right", "left")
_SETTINGS = settings(max_examples=30, deadline=None)


def _floats(lo, hi):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


def _vec3(lo, hi):
    return st.tuples(_floats(lo[0], hi[0]), _floats(lo[1], hi[1]), _floats(lo[2], hi[2]))


_theta = _vec3((-1.0, -np.pi, -np.pi), (1.0, np.pi, np.pi))  # inside and outside the DRC-Hubo bounds
_target = _vec3((-1.5, -1.5, 0.0), (1.5, 1.5, 2.0))  # metres
_l0 = _floats(0.2, 0.8)  # metres
_lam = _floats(-5.0, 5.0)
_weights = _vec3((0.01, 0.01, 0.01), (10.0, 10.0, 10.0))


def _close(got, want, tol):
    want = np.asarray(want, np.float64)
    np.testing.assert_allclose(np.asarray(got, np.float64), want, rtol=0, atol=tol * max(1.0, np.abs(want).max()))


def _shoulder_scipy(theta, robot, hand):
    d12 = -float(robot.d12) if hand == "right" else float(robot.d12)
    rot = Rotation.from_euler("y", theta[1]) * Rotation.from_euler("z", theta[2])
    return np.array([0.0, 0.0, theta[0] + float(robot.theta01)]) + rot.apply([0.0, d12, float(robot.lb)])


def _terms(theta, target, l0, d12, lb, theta01):
    g, grad, hess = constraint_terms(list(theta), list(target), l0, d12, lb, theta01)
    return g, jnp.stack(grad), jnp.stack([jnp.stack(row) for row in hess])


def _shoulder_terms(theta, d12, lb, theta01):
    P, dP, d2P = shoulder_terms(list(theta), d12, lb, theta01)
    return jnp.stack(P), jnp.stack([jnp.stack(c) for c in dP]).T, {k: jnp.stack(v) for k, v in d2P.items()}


_objective = jax.jit(rj.objective)
_constraint = jax.jit(rj.constraint, static_argnames="hand")
_grad_constraint = jax.jit(jax.grad(rj.constraint), static_argnames="hand")
_hess_constraint = jax.jit(jax.hessian(rj.constraint), static_argnames="hand")
_grad_objective = jax.jit(jax.grad(rj.objective))
_kkt = jax.jit(rj.kkt_residual, static_argnames="hand")
_kkt_batch = jax.jit(jax.vmap(rj.kkt_residual, in_axes=(0, 0, 0, 0, 0, None, None)), static_argnums=6)
_constraint_terms = jax.jit(_terms)
_shoulder_terms_jit = jax.jit(_shoulder_terms)
_shoulder_jac = jax.jit(jax.jacfwd(rj.shoulder_position), static_argnames="hand")
_shoulder_hess = jax.jit(jax.hessian(rj.shoulder_position), static_argnames="hand")


def _args(robot, hand):
    return robot.d12_signed(hand), robot.lb, robot.theta01


# ----------------------------------------------------------------------------- objective (2.7.1, 2.17)


_FD_STEP = 1e-3  # central differences of f (m or rad): exact for a quadratic up to rounding
_FD_TOL = 1e-9  # ∇f against them, relative to max(1, |∇f|)


def _fd_gradient(f, x, h=_FD_STEP):
    x = np.asarray(x, np.float64)
    return np.array([(f(x + h * e) - f(x - h * e)) / (2.0 * h) for e in np.eye(x.size)])


@_SETTINGS
@given(theta=_theta, theta0=_theta, weights=_weights)
def test_objective_matches_scipy_weighted_distance(theta, theta0, weights):
    """f = Σ W_S,i (θ_i − θ0_i)² (eq. 2.17; eq. 2.7.1 for W_S = 1) against SciPy's weighted squared Euclidean
    distance, and ∇f (jax.grad) against float64 central differences of SciPy's value."""
    th, th0, w = (jnp.asarray(x) for x in (theta, theta0, weights))
    want = sqeuclidean(theta, theta0, w=weights)
    assert abs(float(_objective(th, th0, w)) - want) <= _TOL * max(1.0, want)
    unweighted = sqeuclidean(theta, theta0)  # eq. 2.7.1
    assert abs(float(_objective(th, th0, jnp.ones(3))) - unweighted) <= _TOL * max(1.0, unweighted)
    assert float(_objective(th0, th0, w)) == 0.0
    fd = _fd_gradient(lambda x: sqeuclidean(x, theta0, w=weights), theta)
    _close(_grad_objective(th, th0, w), fd, _FD_TOL)


# ----------------------------------------------------------------------------- constraint (2.7.2)


@_SETTINGS
@given(theta=_theta, target=_target, l0=_l0, hand=st.sampled_from(_HANDS))
def test_constraint_matches_independent_distance(robot, theta, target, l0, hand):
    want = float(np.sum((np.asarray(target) - _shoulder_scipy(theta, robot, hand)) ** 2)) - l0**2
    got = float(_constraint(jnp.asarray(theta), jnp.asarray(target), jnp.asarray(l0), robot, hand=hand))
    assert abs(got - want) <= _TOL * max(1.0, abs(want))


@_SETTINGS
@given(theta=_theta, hand=st.sampled_from(_HANDS))
def test_shoulder_terms_match_autodiff_of_shoulder_position(robot, theta, hand):
    th = jnp.asarray(theta)
    P, dP, d2P = _shoulder_terms_jit(th, *_args(robot, hand))
    _close(P, _shoulder_scipy(theta, robot, hand), _TOL)
    _close(dP, _shoulder_jac(th, robot, hand=hand), _TOL)
    H = np.asarray(_shoulder_hess(th, robot, hand=hand))  # (3 components, 3, 3)
    for i in range(3):
        for j in range(i, 3):
            want = H[:, i, j]
            got = np.asarray(d2P[(i, j)]) if (i, j) in d2P else np.zeros(3)  # θ1 enters linearly
            _close(got, want, _TOL)


@_SETTINGS
@given(theta=_theta, target=_target, l0=_l0, hand=st.sampled_from(_HANDS))
def test_constraint_terms_match_autodiff(robot, theta, target, l0, hand):
    th, T, l = jnp.asarray(theta), jnp.asarray(target), jnp.asarray(l0)
    g, grad, hess = _constraint_terms(th, T, l, *_args(robot, hand))
    _close(g, _constraint(th, T, l, robot, hand=hand), _TOL)
    _close(grad, _grad_constraint(th, T, l, robot, hand=hand), _TOL)
    H = np.asarray(_hess_constraint(th, T, l, robot, hand=hand))
    _close(hess, H, _TOL)
    np.testing.assert_array_equal(np.asarray(hess), np.asarray(hess).T)


# ----------------------------------------------------------------------------- KKT residual (2.9)


@_SETTINGS
@given(theta=_theta, lam=_lam, target=_target, l0=_l0, theta0=_theta, weights=_weights, hand=st.sampled_from(_HANDS))
def test_kkt_residual_equals_lagrangian_gradient(robot, theta, lam, target, l0, theta0, weights, hand):
    """h(Q) = (∇f − λ∇g, g), eq. 2.9.1, with ∇f and ∇g from jax.grad of the array forms."""
    th, T, l, th0, w = (jnp.asarray(x) for x in (theta, target, l0, theta0, weights))
    h = np.asarray(_kkt(jnp.asarray([*theta, lam]), T, l, th0, w, robot, hand=hand))
    assert h.shape == (4,)
    grad_f = np.asarray(_grad_objective(th, th0, w))
    grad_g = np.asarray(_grad_constraint(th, T, l, robot, hand=hand))
    _close(h[:3], grad_f - lam * grad_g, _TOL)
    _close(h[3], _constraint(th, T, l, robot, hand=hand), _TOL)


@_SETTINGS
@given(theta=_theta, lam=_floats(0.1, 5.0), target=_target, weights=_weights, hand=st.sampled_from(_HANDS))
def test_kkt_residual_vanishes_at_a_constructed_stationary_point(robot, theta, lam, target, weights, hand):
    """Build a problem whose Lagrange point is known: pick Θ*, λ*, T; set l0 = ‖T − P(Θ*)‖ and
    θ0 = Θ* − λ*∇g(Θ*)/(2 W), so that 2 W (Θ* − θ0) = λ*∇g. Then h(Θ*, λ*) = 0 and h(Θ*, −λ*) ≠ 0
    (the +λ convention of eq. 2.8.2 would give the opposite)."""
    th, T, w = jnp.asarray(theta), jnp.asarray(target), np.asarray(weights)
    P = _shoulder_scipy(theta, robot, hand)
    l0 = jnp.asarray(np.linalg.norm(np.asarray(target) - P))
    grad_g = -2.0 * (np.asarray(target) - P) @ np.asarray(_shoulder_jac(th, robot, hand=hand))
    theta0 = jnp.asarray(np.asarray(theta) - lam * grad_g / (2.0 * w))
    h = np.asarray(_kkt(jnp.asarray([*theta, lam]), T, l0, theta0, jnp.asarray(w), robot, hand=hand))
    scale = max(1.0, float(np.abs(lam * grad_g).max()))
    assert np.abs(h).max() <= 1e-11 * scale
    h_flipped = np.asarray(_kkt(jnp.asarray([*theta, -lam]), T, l0, theta0, jnp.asarray(w), robot, hand=hand))
    np.testing.assert_allclose(h_flipped[:3], 2.0 * lam * grad_g, rtol=1e-9, atol=1e-11 * scale)


def test_batching_kkt_residual_vmap_equals_loop(robot):
    """Batching test, not an equation check: vmapped lanes equal single calls. Eq. 2.9.1 itself is checked
    by test_kkt_residual_equals_lagrangian_gradient and test_kkt_residual_vanishes_at_a_constructed_stationary_point."""
    rng = np.random.default_rng(0)
    n = 6
    Q = np.concatenate([rng.uniform(-1, 1, (n, 3)), rng.uniform(-3, 3, (n, 1))], axis=1)
    T, l0 = rng.uniform(-1, 1, (n, 3)) + [0.4, 0.0, 1.0], rng.uniform(0.3, 0.7, n)
    th0, w = rng.uniform(-0.5, 0.5, (n, 3)), rng.uniform(0.1, 5.0, (n, 3))
    for hand in _HANDS:
        batched = np.asarray(_kkt_batch(*(jnp.asarray(x) for x in (Q, T, l0, th0, w)), robot, hand))
        looped = [
            np.asarray(_kkt(*(jnp.asarray(x[i]) for x in (Q, T, l0, th0, w)), robot, hand=hand)) for i in range(n)
        ]
        np.testing.assert_allclose(batched, np.stack(looped), rtol=1e-13, atol=1e-15)


# ----------------------------------------------------------------------------- float32


def test_float32_constraint_and_kkt(robot):
    rng = np.random.default_rng(1)
    r32 = robot.astype(jnp.float32)
    for hand in _HANDS:
        theta = rng.uniform(-1, 1, 3)
        Q = np.append(theta, rng.uniform(-3, 3))
        T, l0 = rng.uniform(-1, 1, 3) + [0.4, 0.0, 1.0], rng.uniform(0.3, 0.7)
        th0, w = rng.uniform(-0.5, 0.5, 3), rng.uniform(0.1, 5.0, 3)
        args32 = [jnp.asarray(x, jnp.float32) for x in (Q, T, l0, th0, w)]
        args64 = [jnp.asarray(np.asarray(x, np.float32), jnp.float64) for x in (Q, T, l0, th0, w)]
        h32 = _kkt(*args32, r32, hand=hand)
        g32 = _constraint(args32[0][:3], args32[1], args32[2], r32, hand=hand)
        f32 = _objective(args32[0][:3], args32[3], args32[4])
        assert h32.dtype == g32.dtype == f32.dtype == jnp.float32
        _close(h32, _kkt(*args64, robot, hand=hand), _TOL32)
        _close(g32, _constraint(args64[0][:3], args64[1], args64[2], robot, hand=hand), _TOL32)
        _close(f32, _objective(args64[0][:3], args64[3], args64[4]), _TOL32)
