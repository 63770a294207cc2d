"""The distance band (select_postures' default ``reach="band"``) against an independent optimiser.

The band of eq. 2.3 (every distance whose best manipulability ≥ mm_des) is read off the table's
curve here with NumPy; the pelvis optimum over the band is found by SciPy SLSQP, multi-start, on
eq. 2.6 written out here (P = (0, 0, θ01 + θ1) + R_y(θ2) R_z(θ3) (0, d12, lb)), not reach_jax's
kinematics. ``reach="paper"`` keeps the paper's equality at the band's far end.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import minimize

import reach_jax as rj
from reach_jax.table import mm_curve

MM = 0.03
W = np.array([1.0, 2.0, 0.5])


def _shoulder(theta, robot):
    h, p, y = theta
    Ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
    Rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    v = np.array([0.0, -float(robot.d12), float(robot.lb)])  # right shoulder: d12 < 0 in the world's y
    return np.array([0.0, 0.0, float(robot.theta01) + h]) + Ry @ Rz @ v


def _band(table, mm_des):
    """(lo, hi) of the run of grid distances above mm_des ending at the largest one (no interpolation)."""
    curve = np.asarray(mm_curve(table, jnp.zeros(3)))
    d = np.asarray(table.distances)
    above = np.nonzero(curve >= mm_des)[0]
    hi = above[-1]
    lo = hi
    while lo > 0 and curve[lo - 1] >= mm_des:
        lo -= 1
    return d, curve, lo, hi


def test_band_brackets_the_table_curve(small_table):
    d, curve, lo, hi = _band(small_table, MM)
    l_lo, l_hi, ok = (float(x) for x in rj.lookup_band(small_table, MM, jnp.zeros(3)))
    assert ok
    # The interpolated ends lie between the last grid distance outside and the first inside.
    assert d[hi] <= l_hi <= (d[hi + 1] if hi + 1 < d.size else d[hi])
    assert (d[lo - 1] if lo > 0 else d[0]) <= l_lo <= d[lo]
    assert l_hi == pytest.approx(float(rj.lookup_l0(small_table, MM, jnp.zeros(3))[0]))
    # Asking for more than the curve's maximum: not ok, and a zero-width band.
    lo2, hi2, ok2 = rj.lookup_band(small_table, 10.0, jnp.zeros(3))
    assert not bool(ok2) and float(lo2) == float(hi2)


def _targets(robot, rng, n):
    """Points around the right shoulder: some reachable standing, some only with the pelvis moving."""
    P0 = _shoulder(np.zeros(3), robot)
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    u[:, 0] = np.abs(u[:, 0])  # in front
    return P0 + u * rng.uniform(0.35, 1.1, (n, 1))


def _oracle(T, robot, lo, hi, starts):
    """Best SLSQP optimum of Σ W (Θ − 0)² s.t. lo ≤ ‖T − P(Θ)‖ ≤ hi within the pelvis bounds."""
    bounds = list(zip(np.asarray(robot.theta_min), np.asarray(robot.theta_max)))
    cons = [{"type": "ineq", "fun": lambda th: np.linalg.norm(T - _shoulder(th, robot)) - lo},
            {"type": "ineq", "fun": lambda th: hi - np.linalg.norm(T - _shoulder(th, robot))}]  # fmt: skip
    best = None
    for x0 in starts:
        r = minimize(lambda th: float(W @ th**2), x0, method="SLSQP", bounds=bounds, constraints=cons,
                     options={"ftol": 1e-12, "maxiter": 300})  # fmt: skip
        feasible = all(c["fun"](r.x) >= -1e-7 for c in cons)
        if feasible and (best is None or r.fun < best):
            best = r.fun
    return best


def test_band_optimum_matches_slsqp_and_stands_still_where_it_can(robot, small_table):
    rng = np.random.default_rng(7)
    T = _targets(robot, rng, 24)
    sol = rj.select_postures(T, MM, robot=robot, table=small_table, weights=W)
    lo, hi, _ = (float(x) for x in rj.lookup_band(small_table, MM, jnp.zeros(3)))
    lows, highs = np.asarray(robot.theta_min), np.asarray(robot.theta_max)
    starts = [np.zeros(3)] + [rng.uniform(lows, highs) for _ in range(6)]
    standing = np.linalg.norm(T - _shoulder(np.zeros(3), robot), axis=1)
    # The first pass alone (the distance first chosen, no retry): where it is valid, it is the answer.
    r64, t64 = robot.astype(jnp.float64), small_table.astype(jnp.float64)
    first = jax.jit(
        jax.vmap(
            lambda t: rj.select_posture(
                t, jnp.asarray(MM), jnp.zeros(3), jnp.zeros(3), jnp.asarray(W), r64, t64, passes=1
            )
        )
    )(jnp.asarray(T))
    first_ok = np.asarray(first.ok)
    assert first_ok.sum() >= 12
    checked = 0
    for i in range(T.shape[0]):
        best = _oracle(T[i], robot, lo, hi, starts)
        ok = bool(rj.Status.is_ok(sol.status[i]))
        if lo <= standing[i] <= hi and first_ok[i]:  # standing reaches the band, and the arm meets mm_des there
            assert ok and np.all(np.abs(np.asarray(sol.theta[i])) <= 1e-12), (i, rj.Status(int(sol.status[i])).name)
            assert float(sol.l0[i]) == pytest.approx(standing[i], abs=1e-9)
        if ok:
            th = np.asarray(sol.theta[i])
            d = np.linalg.norm(T[i] - _shoulder(th, robot))
            assert lo - 1e-6 <= d <= hi + 1e-6  # in the band (checked on eq. 2.6 written here)
            assert best is not None
            if first_ok[i]:  # the first pass gave the answer
                assert abs(float(sol.l0[i]) - np.clip(standing[i], lo, hi)) < 1e-9
                assert float(W @ th**2) <= best + 1e-6, (i, float(W @ th**2), best)  # never worse than SLSQP
                checked += 1
            # else a retry moved l0 into the band, where the arm met mm_des: valid, not the pelvis-only optimum
    assert checked >= 12


def test_paper_reach_keeps_the_equality_at_the_far_end(robot, small_table):
    T = np.array([[0.0417, 0.0211, 0.5516], [-0.40, -0.25, 0.10]])
    paper = rj.select_postures(T, MM, robot=robot, table=small_table, reach="paper")
    l_hi = float(rj.lookup_l0(small_table, MM, jnp.zeros(3))[0])
    for i in range(2):
        if rj.Status.is_ok(paper.status[i]):
            d = np.linalg.norm(T[i] - _shoulder(np.asarray(paper.theta[i]), robot))
            assert d == pytest.approx(l_hi, abs=1e-6)
    np.testing.assert_allclose(np.asarray(paper.l0), l_hi, rtol=0, atol=1e-12)
    with pytest.raises(rj.UnknownNameError, match="reach"):
        rj.select_postures(T, MM, robot=robot, table=small_table, reach="equality")


def test_nearest_distance_matches_a_multistart_optimiser(robot):
    """The retries' floor (the nearest shoulder-to-target distance the pelvis reaches: two 17 × 17 pitch × yaw
    grids with the height in closed form) against L-BFGS-B from 27 starts on eq. 2.6 written out here: never below
    the true least distance (it is a distance some Θ within bounds reaches), and at most 5 mm above it."""
    from reach_jax.selection import nearest_distance

    rng = np.random.default_rng(5)
    lo, hi = np.asarray(robot.theta_min), np.asarray(robot.theta_max)
    starts = np.stack(np.meshgrid(*[np.linspace(lo[i], hi[i], 3) for i in range(3)], indexing="ij"), -1).reshape(-1, 3)
    gaps = []
    for T in rng.uniform([-0.4, -1.2, 0.2], [1.0, 0.4, 1.6], size=(25, 3)):

        def dist2(th, T=T):
            return np.sum((T - _shoulder(th, robot)) ** 2)

        best = min(minimize(dist2, s, method="L-BFGS-B", bounds=list(zip(lo, hi))).fun for s in starts)
        d = float(nearest_distance(jnp.asarray(T), robot, "right"))
        gaps.append(d - np.sqrt(best))
    gaps = np.asarray(gaps)
    assert gaps.min() > -1e-6, gaps.min()
    assert gaps.max() < 5e-3, gaps.max()  # measured 2.2 mm: the coarse grid's best node in another basin
