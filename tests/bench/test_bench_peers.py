"""The bench's peer solvers (reach_jax.bench.peers) against reach_jax's pelvis solve (eq. 2.7–2.12, 2.17).

All in float64 (x64 is on for the session, tests/conftest.py). One set of 12
reachable targets, a non-trivial Θ0 and W_S, and one reach_jax solve are shared
by every test, so each peer compiles once (one batch shape).
"""

import jax.numpy as jnp
import numpy as np
import pytest

import reach_jax as rj
from reach_jax.bench import peers
from reach_jax.bench.targets import reachable_targets
from reach_jax.status import Status

_N = 12  # lanes
_SEED = 11  # 11 lanes CONVERGED, 1 BOUND_LIMITED with the Θ0 and W_S below; the unbounded LMs leave the box on 1
_THETA0 = np.array([-0.05, 0.10, -0.10])  # m, rad, rad
_WEIGHTS = np.array([2.0, 1.0, 0.5])  # W_S (1/m², 1/rad², 1/rad²)
_SAME_TOL = 1e-6  # max |Δθ| (m, rad) on lanes at the same minimum, for the SciPy and optimistix peers
_MOST = 2 / 3  # at least this fraction of reach_jax's interior lanes at the same minimum
_F32_TOL = 1e-5  # float32 optimistix vs float64 reach_jax (m, rad); measured 3.7e-7
_FD_STEP = 1e-6  # central differences of the KKT Jacobian
_FD_TOL = 1e-7  # |J − J_fd| / (1 + |J|)
_CONSTRAINT_TOL = 1e-12  # | ‖T − P‖ − l0 | of brute-force answers (m)
_BRUTE_MEDIAN = 1.0  # median brute-force max|Δθ| ≤ this × the coarser grid step (measured 0.32–0.36 on 400 lanes)
_BRUTE_NEAR = 2.0  # "near": max|Δθ| ≤ this × the step; measured ≥ 95 % of 400 lanes at 16², 64²
_BRUTE_MOST = 0.75  # at least this fraction of reach_jax's valid lanes near (the others: thin feasible
# slivers the grid misses, bound-limited optima, or another, sometimes lower, local minimum)


@pytest.fixture(scope="module")
def problem(robot):
    """Targets, Θ0 and W_S per lane, reach_jax's float64 answer and its interior-converged mask."""
    T, l0 = reachable_targets(robot, _N, seed=_SEED)
    th0, w = np.tile(_THETA0, (_N, 1)), np.tile(_WEIGHTS, (_N, 1))
    sol = rj.solve_pelvis(T, l0, theta0=th0, weights=w, robot=robot)
    status = np.asarray(sol.status)
    return {
        "T": T,
        "l0": l0,
        "theta0": th0,
        "weights": w,
        "theta": np.asarray(sol.theta),
        "lam": np.asarray(sol.lam),
        "ok": Status.is_ok(status),
        "interior": status == Status.CONVERGED,
        "jax_args": tuple(jnp.asarray(a) for a in (T, l0, th0, w)),
    }


def _check_same_minimum(problem, theta_peer, ok_peer):
    """Most interior lanes at the same minimum, and there to ``_SAME_TOL``; returns the agreement dict."""
    interior = problem["interior"]
    a = peers.agreement(problem["theta"], interior, theta_peer, ok_peer, _THETA0, _WEIGHTS, tol=1e-3)
    assert interior.sum() >= _N - 2
    assert a["same_minimum"] >= _MOST * interior.sum(), a
    assert a["max_abs_dtheta"] < _SAME_TOL, a
    return a


# ----------------------------------------------------------------------------- SciPy peers


def test_kkt_jacobian_matches_central_differences(robot, problem):
    rng = np.random.default_rng(0)
    for i in range(4):
        Q = np.concatenate([rng.uniform(robot.theta_min, robot.theta_max), rng.normal(size=1)])
        args = (problem["T"][i], problem["l0"][i], _THETA0, _WEIGHTS, robot)
        h, J = peers.kkt_numpy(Q, *args)
        J_fd = np.stack(
            [
                (peers.kkt_numpy(Q + _FD_STEP * e, *args)[0] - peers.kkt_numpy(Q - _FD_STEP * e, *args)[0])
                / (2 * _FD_STEP)
                for e in np.eye(4)
            ],
            axis=1,
        )
        np.testing.assert_array_less(np.abs(J - J_fd), _FD_TOL * (1.0 + np.abs(J)))
        # the NumPy residual is the same function as reach_jax's (eq. 2.9.1 sign of λ)
        h_jax = rj.posture.kkt_residual(jnp.asarray(Q), *(jnp.asarray(x) for x in args[:4]), robot)
        np.testing.assert_allclose(h, np.asarray(h_jax), rtol=1e-12, atol=1e-14)


def test_slsqp_loop_agrees_with_solve_pelvis(robot, problem):
    theta = peers.slsqp_loop(problem["T"], problem["l0"], robot, _THETA0, _WEIGHTS)
    assert theta.shape == (_N, 3) and theta.dtype == np.float64
    a = _check_same_minimum(problem, theta, np.ones(_N, bool))
    # SLSQP honours the bounds, so it also finds reach_jax's bound-limited answers
    ok = problem["ok"]
    assert (
        peers.agreement(problem["theta"], ok, theta, np.ones(_N, bool), _THETA0, _WEIGHTS)["same_minimum"]
        >= (a["same_minimum"])
    )


def test_least_squares_loop_agrees_with_solve_pelvis(robot, problem):
    theta, lam, ok = peers.least_squares_loop(problem["T"], problem["l0"], robot, problem["theta0"], problem["weights"])
    assert theta.shape == (_N, 3) and lam.shape == (_N,) and ok.dtype == bool
    assert np.all(theta[ok] >= np.asarray(robot.theta_min)) and np.all(theta[ok] <= np.asarray(robot.theta_max))
    _check_same_minimum(problem, theta, ok)
    same = ok & problem["interior"] & (np.max(np.abs(theta - problem["theta"]), axis=1) < 1e-3)
    np.testing.assert_allclose(lam[same], problem["lam"][same], atol=1e-8)  # same sign convention as reach_jax


# ----------------------------------------------------------------------------- JAX peers


def test_naive_lm_agrees_with_solve_pelvis(robot, problem):
    theta = np.asarray(peers.naive_lm(12, 1e-9)(*problem["jax_args"], robot))
    assert theta.shape == (_N, 3)
    lo, hi = np.asarray(robot.theta_min), np.asarray(robot.theta_max)
    inside = np.all((theta >= lo) & (theta <= hi), axis=1)  # unbounded: a lane outside the box is no answer
    _check_same_minimum(problem, theta, inside)


def test_optimistix_lm_agrees_with_solve_pelvis(robot, problem):
    pytest.importorskip("optimistix")
    assert peers.has_optimistix()
    theta, ok = peers.optimistix_lm(max_iter=256)(*problem["jax_args"], robot)
    theta, ok = np.asarray(theta), np.asarray(ok)
    assert theta.shape == (_N, 3) and ok.shape == (_N,) and ok.dtype == bool
    _check_same_minimum(problem, theta, ok)


def test_optimistix_lm_float32_with_x64_enabled(robot, problem):
    """optimistix 0.1.0's LM starts its step size in float64 under x64; :func:`peers._lm_solver` casts it."""
    pytest.importorskip("optimistix")
    args = [a.astype(jnp.float32) for a in problem["jax_args"]]
    theta, ok = peers.optimistix_lm(max_iter=256, rtol=1e-5, atol=1e-5)(*args, robot.astype(jnp.float32))
    theta, ok = np.asarray(theta), np.asarray(ok)
    assert theta.dtype == np.float32
    a = peers.agreement(problem["theta"], problem["interior"], theta, ok, _THETA0, _WEIGHTS, tol=1e-3)
    assert a["same_minimum"] >= _MOST * problem["interior"].sum(), a
    assert a["max_abs_dtheta"] < _F32_TOL, a


# ----------------------------------------------------------------------------- brute force


@pytest.fixture(scope="module")
def brute(robot, problem):
    """{(n_pitch, n_yaw): (theta, ok)} on the shared lanes (16² is a single chunk at the default chunk)."""
    return {
        g: tuple(np.asarray(x) for x in peers.brute_force(robot, *g)(*problem["jax_args"]))
        for g in ((16, 16), (64, 64))
    }


def test_brute_force_is_on_the_constraint_within_bounds(robot, problem, brute):
    for theta, ok in brute.values():
        assert ok[problem["ok"]].all()  # reachable by construction: some grid candidate is feasible
        dist = np.linalg.norm(
            problem["T"] - np.asarray(rj.kinematics.shoulder_position(jnp.asarray(theta), robot)), axis=1
        )
        np.testing.assert_array_less(np.abs(dist - problem["l0"])[ok], _CONSTRAINT_TOL)
        assert np.all(theta[ok] >= np.asarray(robot.theta_min)) and np.all(theta[ok] <= np.asarray(robot.theta_max))


def test_brute_force_error_is_about_the_grid_step_and_shrinks(robot, problem, brute):
    ok = problem["ok"]
    med = {}
    for g, (theta, _) in brute.items():
        step = max(peers.brute_force_spacing(robot, *g))
        err = np.max(np.abs(theta - problem["theta"]), axis=1)[ok]
        assert np.median(err) <= _BRUTE_MEDIAN * step, (g, err, step)
        assert np.mean(err <= _BRUTE_NEAR * step) >= _BRUTE_MOST, (g, err, step)
        med[g] = np.median(err)
    assert med[(64, 64)] < 0.5 * med[(16, 16)], med  # 4× denser grid: about 4× smaller error


def test_brute_force_chunks_give_the_one_chunk_answer(robot, problem, brute):
    theta, ok = peers.brute_force(robot, 16, 16, chunk=37)(*problem["jax_args"])  # 7 chunks, the last padded
    np.testing.assert_array_equal(np.asarray(ok), brute[(16, 16)][1])
    np.testing.assert_allclose(np.asarray(theta), brute[(16, 16)][0], rtol=0, atol=1e-12)


def test_brute_force_spacing_and_bad_grid(robot):
    d2, d3 = peers.brute_force_spacing(robot, 25, 31)
    np.testing.assert_allclose([d2, d3], [2.4 / 24, 3.0 / 30])
    with pytest.raises(rj.errors.InvalidParameterError):
        peers.brute_force(robot, 1, 16)


# ----------------------------------------------------------------------------- agreement


def test_agreement_counts_on_hand_made_lanes():
    mine = np.zeros((6, 3))
    peer = np.zeros((6, 3))
    peer[1, 2] = 2e-4  # same minimum, |Δθ| = 2e-4
    mine[2, 0], peer[2, 0] = 0.1, 0.3  # other minimum, mine lower (f 0.01 vs 0.09)
    mine[3, 1], peer[3, 1] = 0.5, 0.2  # other minimum, peer lower
    ok_mine = np.array([True, True, True, True, True, False])
    ok_peer = np.array([True, True, True, True, False, False])
    peer[4] = np.nan  # a failed peer lane may hold anything
    a = peers.agreement(mine, ok_mine, peer, ok_peer, np.zeros(3), np.ones(3))
    assert a == {
        "lanes": 6,
        "both_ok": 4,
        "same_minimum": 2,
        "max_abs_dtheta": pytest.approx(2e-4),
        "median_abs_dtheta": pytest.approx(1e-4),
        "other_minimum_reach_jax_lower": 1,
        "other_minimum_peer_lower": 1,
        "ok_only_reach_jax": 1,
        "ok_only_peer": 0,
        "ok_neither": 1,
    }
    none = peers.agreement(mine, np.zeros(6, bool), peer, ok_peer, np.zeros(3), np.ones(3))
    assert none["same_minimum"] == 0 and none["max_abs_dtheta"] is None and none["ok_only_peer"] == 4
