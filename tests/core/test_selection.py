"""End-to-end posture selection (table → pelvis → arm IK → manipulability check, paper Fig. 4).

The answers are checked against geometry computed here, not against earlier outputs: the palm
position rebuilt from Θ and q (eq. 2.6 shoulder, torso rotation R_y(θ2) R_z(θ3), arm FK), the
constraint ‖T − P‖ = l0, manipulability √det(JJᵀ) from a Jacobian differentiated here with
jax.jacfwd, the reach-table inverse read off the table by linear interpolation, and the
sagittal mirror symmetry between the hands.

``select_postures`` compiles slowly (tens of seconds on CPU): every right-hand query of this
file is one batch of _N_SELECT lanes (the same shape as the poisoned batch in
test_batching.py, so the compilation is shared when both files run).
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import reach_jax as rj
from reach_jax.selection import MM_RTOL

_N_SELECT = 16
_FIG5 = np.array([-0.40, -0.25, 0.10])  # paper Fig. 5 reaching point (m)
_MM_RTOL = MM_RTOL  # select_postures' default mm_rtol
_POS_TOL = 1e-4  # palm on the target (m): ArmIKOptions.pos_tol
_ROT_TOL = 1e-3  # palm axis along the reach direction (rad): ArmIKOptions.rot_tol
_DIST_TOL = 1e-9  # ‖T − P(Θ)‖ = l0 (m)
_MM_TOL = 1e-9  # manipulability recomputed here vs reported

# Lane layout of the one right-hand batch: (target, mm_des).
_LANES = [
    (_FIG5, 0.04),  # 0: the paper's Fig. 5 query
    (_FIG5, 10.0),  # 1: far above the table's maximum
    (np.array([0.45, -0.35, 0.90]), 0.04),  # 2..: ordinary reaching points in front and to the side
    (np.array([0.55, -0.20, 1.10]), 0.05),
    (np.array([0.30, -0.55, 0.70]), 0.03),
    (np.array([0.60, 0.05, 0.80]), 0.04),
    (np.array([0.20, -0.40, 0.40]), 0.04),
    (np.array([0.50, -0.30, 1.30]), 0.05),
]
_OK_LANES = [0, 2, 3, 4, 5, 6, 7]


def _batch():
    T = np.array([t for t, _ in _LANES])
    mm = np.array([m for _, m in _LANES])
    reps = -(-_N_SELECT // len(_LANES))
    return np.tile(T, (reps, 1))[:_N_SELECT], np.tile(mm, reps)[:_N_SELECT]


@pytest.fixture(scope="module")
def right(robot, small_table):
    T, mm = _batch()
    return T, mm, rj.select_postures(T, mm, robot=robot, hand="right", table=small_table)


# ----------------------------------------------------------------------------- independent geometry


def _palm_world(theta, q, robot, hand):
    """Palm position (m): shoulder P(Θ) (eq. 2.6) + torso rotation R_y(θ2) R_z(θ3) · arm FK."""
    theta, q = jnp.asarray(theta), jnp.asarray(q)
    p_local, _ = rj.arm_fk(q, robot.arm_for(hand))
    return np.asarray(rj.shoulder_position(theta, robot, hand) + rj.pelvis_rotation(theta) @ p_local)


def _manipulability(q, arm):
    """√det(JJᵀ), J = [∂p/∂q; ω] with ∂p/∂q and ω_i = vee(∂R/∂q_i Rᵀ) by jax.jacfwd of the FK."""
    q = jnp.asarray(q)
    p_of = lambda x: rj.arm_fk(x, arm)[0]  # noqa: E731
    R_of = lambda x: rj.arm_fk(x, arm)[1]  # noqa: E731
    J_lin = np.asarray(jax.jacfwd(p_of)(q))
    dR = np.asarray(jax.jacfwd(R_of)(q))  # (3, 3, 7)
    R = np.asarray(R_of(q))
    W = np.einsum("abi,cb->iac", dR, R)  # ∂R/∂q_i Rᵀ, skew
    J_ang = np.stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]])
    J = np.vstack([J_lin, J_ang])
    return float(np.sqrt(max(np.linalg.det(J @ J.T), 0.0)))


def _check_reached(sol, i, target, mm_des, robot, hand):
    """Lane i of ``sol`` puts the ``hand`` palm on ``target`` with manipulability ≥ mm_des(1 − rtol)."""
    theta, q = np.asarray(sol.theta[i]), np.asarray(sol.q_arm[i])
    arm = robot.arm_for(hand)
    assert rj.Status.is_ok(sol.status[i]), (i, rj.Status(int(sol.status[i])).name)
    assert float(sol.hand_error[i]) < 1e-3
    palm = _palm_world(theta, q, robot, hand)
    assert np.linalg.norm(palm - target) < _POS_TOL, (i, palm, target)
    # Pelvis: the shoulder is at the table distance l0 from the target (eq. 2.7.2), within bounds.
    P = np.asarray(rj.shoulder_position(jnp.asarray(theta), robot, hand))
    assert abs(np.linalg.norm(target - P) - float(sol.l0[i])) < _DIST_TOL
    assert np.all(theta >= np.asarray(robot.theta_min)) and np.all(theta <= np.asarray(robot.theta_max))
    # Arm: joints within limits; manipulability recomputed here.
    assert np.all(q >= np.asarray(arm.q_min) - 1e-12) and np.all(q <= np.asarray(arm.q_max) + 1e-12)
    mm = _manipulability(q, arm)
    assert abs(mm - float(sol.mm[i])) < _MM_TOL
    assert mm >= mm_des * (1.0 - _MM_RTOL)
    # Orientation 0 in the reach frame: the palm's −z axis points from the shoulder to the target.
    _, R_local = rj.arm_fk(jnp.asarray(q), arm)
    R_world = np.asarray(rj.pelvis_rotation(jnp.asarray(theta)) @ R_local)
    u = (target - P) / np.linalg.norm(target - P)
    assert np.arccos(np.clip(-R_world[:, 2] @ u, -1.0, 1.0)) < _ROT_TOL


# ----------------------------------------------------------------------------- right hand


def test_fig5_reaches_with_manipulability(robot, right):
    T, mm, sol = right
    _check_reached(sol, 0, _FIG5, 0.04, robot, "right")
    assert sol.q_arm.shape == (_N_SELECT, 7) and sol.mm.shape == sol.hand_error.shape == (_N_SELECT,)


def test_ordinary_targets_reach(robot, right):
    T, mm, sol = right
    for i in _OK_LANES:
        _check_reached(sol, i, T[i], mm[i], robot, "right")


def test_l0_is_in_the_table_band(robot, right, small_table):
    """Eq. 2.3 with the distance band (the default): l0 is the standing distance ‖T − P(Θ0)‖ clipped to the
    run of distances whose best manipulability (orientation 0, read off the table here) is ≥ the request.

    The second pass of select_posture may ask for more than mm_des where the arm fell short, so the
    band is checked against mm_des as the widest it can be, and the curve at l0 against mm_des.
    """
    T, mm, sol = right
    zero = int(np.argmin(np.abs(np.asarray(small_table.angles))))
    assert abs(float(small_table.angles[zero])) < 1e-12
    d = np.asarray(small_table.distances)
    curve = np.asarray(small_table.mm[zero, zero, zero])
    standing = np.linalg.norm(T - np.asarray(rj.shoulder_position(jnp.zeros(3), robot, "right")), axis=1)
    for i in _OK_LANES:
        l0 = float(sol.l0[i])
        assert np.interp(l0, d, curve) >= mm[i] - 1e-9
        above = np.flatnonzero(curve >= mm[i])
        k = above.max()
        far = d[k] + (curve[k] - mm[i]) / (curve[k] - curve[k + 1]) * (d[k + 1] - d[k])
        j = k
        while j > 0 and curve[j - 1] >= mm[i]:
            j -= 1
        near = d[j - 1] + (mm[i] - curve[j - 1]) / (curve[j] - curve[j - 1]) * (d[j] - d[j - 1]) if j else d[0]
        assert near - 1e-9 <= l0 <= far + 1e-9, (i, near, l0, far)
        if near <= standing[i] <= far and rj.Status(int(sol.status[i])) == rj.Status.CONVERGED:
            assert l0 == pytest.approx(standing[i], abs=1e-6)  # standing reaches: the shoulder stays where it is


def test_mm_above_table_max_is_mm_too_high(right, small_table):
    T, mm, sol = right
    assert mm[1] > small_table.mm_max
    assert int(sol.status[1]) == rj.Status.MM_TOO_HIGH
    # No answer: the posture fields are NaN, never a posture that looks like one.
    for field in (sol.theta, sol.q_arm, sol.mm, sol.hand_error, sol.lam):
        assert np.all(np.isnan(np.asarray(field[1])))
    # The lane that asked for the same target with a feasible mm_des is unaffected.
    assert rj.Status.is_ok(sol.status[0])


def test_batching_repeated_lanes_are_identical(right):
    """Batching test, not an equation check: the batch repeats the lane layout, and a lane's answer does not
    depend on its position in the batch, so repeats agree bit for bit. The answers themselves are checked
    against the geometry above (_check_reached)."""
    T, mm, sol = right
    n = len(_LANES)
    for field in (sol.theta, sol.q_arm, sol.mm, sol.status, sol.l0):
        a = np.asarray(field)
        np.testing.assert_array_equal(a[n : 2 * n], a[:n])


def test_invalid_lanes_are_nan_whatever_the_batch(robot, small_table, right):
    """A failed lane returns NaN posture fields and the same status alone, in the fixture's batch of 16,
    and in a batch of 3: what a failed lane returns does not depend on its neighbours or the batch size."""
    T, mm, sol = right
    alone = rj.select_postures(T[:3], mm[:3], robot=robot, hand="right", table=small_table)
    np.testing.assert_array_equal(np.asarray(alone.status), np.asarray(sol.status)[:3])
    bad = ~rj.Status.is_ok(alone.status)
    assert bad.any()
    for name in ("theta", "q_arm", "mm", "hand_error", "lam"):
        assert np.all(np.isnan(np.asarray(getattr(alone, name))[bad])), name
        assert np.all(np.isnan(np.asarray(getattr(sol, name))[:3][bad])), name
    # keep: the solver's last iterate, for diagnosis (the removal sequence poses non-valid keys with it).
    kept = rj.select_postures(T[:3], mm[:3], robot=robot, hand="right", table=small_table, invalid="keep")
    assert np.all(np.isfinite(np.asarray(kept.theta)))
    with pytest.raises(rj.UnknownNameError, match="invalid"):
        rj.select_postures(T[:3], mm[:3], robot=robot, table=small_table, invalid="zero")


def test_solve_pelvis_unreachable_lane_is_nan(robot):
    sol = rj.solve_pelvis(np.array([[0.3, -0.3, 0.6], [5.0, 5.0, 5.0]]), 0.5, robot=robot)
    assert list(np.asarray(sol.status))[1] == rj.Status.UNREACHABLE
    assert np.all(np.isnan(np.asarray(sol.theta)[1])) and np.isnan(float(sol.lam[1]))
    assert rj.Status.is_ok(sol.status[0]) and np.all(np.isfinite(np.asarray(sol.theta)[0]))


def test_theta0_outside_the_bounds_is_refused(robot, small_table):
    with pytest.raises(rj.InvalidParameterError, match=r"θ2 \(rad\) = 3 lies outside the robot's bounds \[-1.2, 1.2\]"):
        rj.select_postures(_FIG5, 0.04, robot=robot, table=small_table, theta0=[0.0, 3.0, 0.0])
    with pytest.raises(rj.InvalidParameterError, match="θ1"):
        rj.solve_pelvis(np.stack([_FIG5, _FIG5]), 0.5, robot=robot, theta0=np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0]]))


# ----------------------------------------------------------------------------- tables and hands


def test_right_table_for_left_hand_raises(robot, small_table):
    with pytest.raises(rj.TableError, match="right hand"):
        rj.select_postures(_FIG5 * [1, -1, 1], 0.04, robot=robot, hand="left", table=small_table)


def test_left_table_for_right_hand_raises(robot, small_table_left):
    with pytest.raises(rj.TableError, match="left hand"):
        rj.select_postures(_FIG5, 0.04, robot=robot, hand="right", table=small_table_left)


def test_table_for_another_robot_raises(robot, small_table):
    other = dataclasses.replace(robot, d12=jnp.asarray(0.25))
    with pytest.raises(rj.TableError, match="another robot"):
        rj.select_postures(_FIG5, 0.04, robot=other, hand="right", table=small_table)


_MIRROR = np.array([1.0, -1.0, 1.0])


def test_left_hand_queries(robot, small_table_left, right):
    """Left hand with the left table; mirror-image targets give the mirror-image pelvis posture."""
    T_r, mm_r, sol_r = right
    T, mm = T_r * _MIRROR, mm_r
    sol = rj.select_postures(T, mm, robot=robot, hand="left", table=small_table_left)
    same = 0
    for i in _OK_LANES:
        _check_reached(sol, i, T[i], mm[i], robot, "left")
        if abs(float(sol.l0[i]) - float(sol_r.l0[i])) > 1e-9:
            continue  # a lane at the MM tolerance met it in one pass on one side and retried on the other
        # Reflection y → −y maps the right-hand problem onto the left: θ1, θ2 equal, θ3 negated.
        np.testing.assert_allclose(np.asarray(sol.theta[i]), np.asarray(sol_r.theta[i]) * [1, 1, -1], atol=1e-6)
        same += 1
    assert same >= len(_OK_LANES) // 2, same
    assert int(sol.status[1]) == rj.Status.MM_TOO_HIGH


def test_two_hands_reach_with_one_posture(robot, small_table, small_table_left):
    """Fig. 7c: both palms on points 0.4 m apart sideways in front of the robot, one pelvis posture."""
    T_r = np.array([[0.60, -0.20, 0.80]])
    T_l = np.array([[0.60, 0.20, 0.80]])
    sol = rj.select_postures_two_hands(T_r, T_l, 0.04, robot=robot, tables=(small_table, small_table_left))
    assert sol.theta.shape == (1, 3) and sol.q_arm.shape == (1, 2, 7) and sol.l0.shape == (1, 2)
    assert rj.Status.is_ok(sol.status[0]), rj.Status(int(sol.status[0])).name
    theta = np.asarray(sol.theta[0])
    for j, (hand, target) in enumerate((("right", T_r[0]), ("left", T_l[0]))):
        palm = _palm_world(theta, np.asarray(sol.q_arm[0, j]), robot, hand)
        assert np.linalg.norm(palm - target) < _POS_TOL, (hand, palm, target)
        P = np.asarray(rj.shoulder_position(jnp.asarray(theta), robot, hand))
        assert abs(np.linalg.norm(target - P) - float(sol.l0[0, j])) < _DIST_TOL
        assert _manipulability(np.asarray(sol.q_arm[0, j]), robot.arm_for(hand)) >= 0.04 * (1 - _MM_RTOL)
    # Symmetric targets and the default W_S3 = 100: no torso twist.
    assert abs(theta[2]) < 1e-6


def test_float32_inputs_with_x64_enabled_accept_the_robots_table(robot, small_table):
    """The table is keyed by the robot as given: float32 targets (a float32 cast of the robot) still match it."""
    T = np.array([[-0.40, -0.25, 0.10]], np.float32)
    sol = rj.select_postures(T, 0.04, robot, "right", table=small_table)
    assert sol.theta.dtype == np.float32 and np.all(np.isfinite(np.asarray(sol.theta)))
