"""Eq. 2.4–2.6 shoulder kinematics and the 7-DOF arm FK/Jacobian against independent references.

References: SciPy ``Rotation`` compositions (built here, not from reach_jax), hand-derived
poses of the DRC-Hubo arm, and central finite differences of the palm pose in float64.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

import reach_jax as rj
from reach_jax import kinematics as kin

_TOL = 1e-12  # float64 closed form vs transform chain / SciPy composition (metres, unitless)
_TOL32 = 2e-6  # float32 vs float64 result (metres)
_FD_STEP = 1e-6  # central-difference step (rad)
_FD_TOL = 1e-7  # float64 finite-difference Jacobian agreement (m/rad, rad/rad)

_M = np.diag([1.0, -1.0, 1.0])  # reflection through the sagittal (x–z) plane
_HANDS = ("right", "left")
_SETTINGS = settings(max_examples=30, deadline=None)

_shoulder_position = jax.jit(rj.shoulder_position, static_argnames="hand")
_shoulder_transform = jax.jit(rj.shoulder_transform, static_argnames="hand")
_pelvis_rotation = jax.jit(rj.pelvis_rotation)
_shoulder_transform_batch = jax.jit(jax.vmap(rj.shoulder_transform, in_axes=(0, None, None)), static_argnums=2)


def _fk_jac(q, arm):
    p, R = rj.arm_fk(q, arm)
    return p, R, rj.arm_jacobian(q, arm)


# One compiled batch of arm evaluations serves every arm test (compiling the chain costs seconds):
# 15 rows fit a pose and its 14 central-difference neighbours.
_ARM_BATCH = 15
_fk_jac_batch = jax.jit(jax.vmap(_fk_jac, in_axes=(0, None)))


def _arm_eval(qs, arm, dtype=np.float64):
    """(p, R, J) as NumPy arrays for each row of ``qs`` (n ≤ 15, 7), through the one compiled batch."""
    qs = np.atleast_2d(np.asarray(qs, dtype))
    n = qs.shape[0]
    padded = np.concatenate([qs, np.zeros((_ARM_BATCH - n, 7), dtype)])
    return tuple(np.asarray(x)[:n] for x in _fk_jac_batch(jnp.asarray(padded), arm))


# Θ = (θ1 [m], θ2 [rad], θ3 [rad]): within the DRC-Hubo bounds and well outside them.
_theta = st.tuples(
    st.floats(-2.0, 2.0, allow_nan=False),
    st.floats(-2 * np.pi, 2 * np.pi, allow_nan=False),
    st.floats(-2 * np.pi, 2 * np.pi, allow_nan=False),
)
# Arm joints as fractions of the joint range, mapped onto [q_min, q_max] in the test.
_unit7 = st.lists(st.floats(0.0, 1.0, allow_nan=False), min_size=7, max_size=7)


def _q_within_limits(arm, u):
    lo, hi = np.asarray(arm.q_min), np.asarray(arm.q_max)
    return lo + np.asarray(u) * (hi - lo)


def _shoulder_scipy(theta, robot, hand):
    """Trans_z(θ1 + θ01) · R_y(θ2) · R_z(θ3) · (0, d12_signed, lb), with SciPy rotations."""
    d12 = -float(robot.d12) if hand == "right" else float(robot.d12)
    rot = Rotation.from_euler("y", theta[1]) * Rotation.from_euler("z", theta[2])
    return np.array([0.0, 0.0, theta[0] + float(robot.theta01)]) + rot.apply([0.0, d12, float(robot.lb)])


def _arm_fk_scipy(q, arm):
    """Palm pose by composing SciPy rotation vectors along the chain (axes in the preceding link frame)."""
    axes, offsets = np.array(arm.axes), np.array(arm.offsets)  # writable copies for SciPy
    R, p = Rotation.identity(), np.zeros(3)
    for i in range(7):
        p = p + R.apply(offsets[i])
        R = R * Rotation.from_rotvec(axes[i] * q[i])
    return p + R.apply(offsets[7]), R.as_matrix()


def _vee(W):
    A = 0.5 * (W - W.T)
    return np.array([A[2, 1], A[0, 2], A[1, 0]])


def _fd_check(q, arm):
    """J at ``q`` and central differences of the palm position and of vee(dR Rᵀ), each (3, 7)."""
    h, E = _FD_STEP, _FD_STEP * np.eye(7)
    ps, Rs, Js = _arm_eval(np.concatenate([q[None], q + E, q - E]), arm)
    lin = (ps[1:8] - ps[8:]).T / (2 * h)
    ang = np.stack([_vee((Rs[1 + i] - Rs[8 + i]) / (2 * h) @ Rs[0].T) for i in range(7)], axis=1)
    return Js[0], lin, ang


# ----------------------------------------------------------------------------- rotations


@pytest.mark.parametrize("name, axis", [("rot_x", "x"), ("rot_y", "y"), ("rot_z", "z")])
def test_elementary_rotations_match_scipy(name, axis):
    angles = np.random.default_rng(0).uniform(-10.0, 10.0, 50)
    got = np.asarray(jax.jit(jax.vmap(getattr(kin, name)))(jnp.asarray(angles)))
    np.testing.assert_allclose(got, Rotation.from_euler(axis, angles[:, None]).as_matrix(), atol=_TOL, rtol=0)


def test_rot_xyz_matches_scipy_intrinsic_xyz():
    rpy = np.random.default_rng(1).uniform(-np.pi, np.pi, (50, 3))
    got = np.asarray(jax.jit(jax.vmap(kin.rot_xyz))(jnp.asarray(rpy)))
    # R_x(r) R_y(p) R_z(y) is SciPy's intrinsic "XYZ" sequence.
    np.testing.assert_allclose(got, Rotation.from_euler("XYZ", rpy).as_matrix(), atol=_TOL, rtol=0)


def test_axis_angle_matches_scipy_rotvec():
    rng = np.random.default_rng(2)
    axes = rng.normal(size=(50, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    q = rng.uniform(-2 * np.pi, 2 * np.pi, 50)
    got = np.asarray(jax.jit(jax.vmap(kin.axis_angle))(jnp.asarray(axes), jnp.asarray(q)))
    np.testing.assert_allclose(got, Rotation.from_rotvec(axes * q[:, None]).as_matrix(), atol=_TOL, rtol=0)


def test_rotations_float32_are_orthonormal_and_keep_dtype():
    @jax.jit
    def all_rotations(a):
        return jnp.stack(
            [kin.rot_x(a[0]), kin.rot_y(a[1]), kin.rot_z(a[2]), kin.rot_xyz(a), kin.axis_angle(a / 2, a[0])]
        )

    a = np.random.default_rng(3).uniform(-np.pi, np.pi, 3).astype(np.float32)
    a[:] = a / np.linalg.norm(a) * 2.0  # a / 2 is a unit axis
    Rs = all_rotations(jnp.asarray(a))
    assert Rs.dtype == jnp.float32
    Rs = np.asarray(Rs, np.float64)
    a64 = a.astype(np.float64)
    want = np.stack(
        [
            Rotation.from_euler("x", a64[0]).as_matrix(),
            Rotation.from_euler("y", a64[1]).as_matrix(),
            Rotation.from_euler("z", a64[2]).as_matrix(),
            Rotation.from_euler("XYZ", a64).as_matrix(),
            Rotation.from_rotvec(a64 / 2 * a64[0]).as_matrix(),
        ]
    )
    np.testing.assert_allclose(Rs, want, atol=1e-6, rtol=0)
    np.testing.assert_allclose(Rs @ Rs.transpose(0, 2, 1), np.broadcast_to(np.eye(3), Rs.shape), atol=1e-6)


# ----------------------------------------------------------------------------- shoulder (eq. 2.4–2.6)


def test_shoulder_position_at_standing_pose(robot):
    height = float(robot.theta01 + robot.lb)
    for hand, sign in (("right", -1.0), ("left", 1.0)):
        got = np.asarray(_shoulder_position(jnp.zeros(3), robot, hand=hand))
        np.testing.assert_allclose(got, [0.0, sign * 0.2295, height], atol=_TOL)
    assert height == pytest.approx(0.797 + 0.372)


@_SETTINGS
@given(theta=_theta, hand=st.sampled_from(_HANDS))
def test_shoulder_closed_form_equals_transform_chain(robot, theta, hand):
    th = jnp.asarray(theta)
    T = np.asarray(_shoulder_transform(th, robot, hand=hand))
    np.testing.assert_allclose(np.asarray(_shoulder_position(th, robot, hand=hand)), T[:3, 3], atol=_TOL, rtol=0)
    np.testing.assert_allclose(T[:3, :3], np.asarray(_pelvis_rotation(th)), atol=_TOL, rtol=0)
    np.testing.assert_allclose(T[3], [0.0, 0.0, 0.0, 1.0], atol=0)


@_SETTINGS
@given(theta=_theta, hand=st.sampled_from(_HANDS))
def test_shoulder_closed_form_equals_scipy_composition(robot, theta, hand):
    got = np.asarray(_shoulder_position(jnp.asarray(theta), robot, hand=hand))
    np.testing.assert_allclose(got, _shoulder_scipy(theta, robot, hand), atol=_TOL, rtol=0)


@_SETTINGS
@given(theta=_theta)
def test_shoulder_mirror_symmetry(robot, theta):
    """Left(θ1, θ2, θ3) = M · Right(θ1, θ2, −θ3), M = diag(1, −1, 1).

    From 2.6 with d12 → −d12: px and pz contain d12·sin θ3 (unchanged under both sign
    flips), py = d12·cos θ3 changes sign. Pitch and height are mirror-symmetric, yaw is not.
    """
    t1, t2, t3 = theta
    left = np.asarray(_shoulder_position(jnp.asarray([t1, t2, t3]), robot, hand="left"))
    right = np.asarray(_shoulder_position(jnp.asarray([t1, t2, -t3]), robot, hand="right"))
    np.testing.assert_allclose(left, _M @ right, atol=_TOL, rtol=0)


@_SETTINGS
@given(theta=_theta, hand=st.sampled_from(_HANDS))
def test_shoulder_distance_from_hip_axis_is_rigid(robot, theta, hand):
    """The torso is rigid: |P − (0, 0, θ1 + θ01)| = √(d12² + lb²) for every pitch and yaw."""
    P = np.asarray(_shoulder_position(jnp.asarray(theta), robot, hand=hand))
    hip = np.array([0.0, 0.0, theta[0] + float(robot.theta01)])
    assert np.linalg.norm(P - hip) == pytest.approx(np.hypot(float(robot.d12), float(robot.lb)), abs=_TOL)


@pytest.mark.parametrize("lead", [(), (1,), (3, 1, 2)])
@pytest.mark.parametrize("hand", _HANDS)
def test_shoulder_position_broadcasts_over_leading_dims(robot, lead, hand):
    rng = np.random.default_rng(4)
    theta = rng.uniform(-1.5, 1.5, lead + (3,))
    got = np.asarray(_shoulder_position(jnp.asarray(theta), robot, hand=hand))
    assert got.shape == lead + (3,)
    flat = theta.reshape(-1, 3)
    want = np.stack([_shoulder_scipy(t, robot, hand) for t in flat]).reshape(lead + (3,))
    np.testing.assert_allclose(got, want, atol=_TOL, rtol=0)
    if lead == (3, 1, 2):  # vmap of the single-instance chain equals the broadcast closed form
        T = np.asarray(_shoulder_transform_batch(jnp.asarray(flat), robot, hand))
        np.testing.assert_allclose(T[:, :3, 3].reshape(lead + (3,)), got, atol=_TOL, rtol=0)


def test_shoulder_position_float32(robot):
    theta = np.random.default_rng(5).uniform(-1.5, 1.5, (20, 3)).astype(np.float32)
    r32 = robot.astype(jnp.float32)
    for hand in _HANDS:
        got = _shoulder_position(jnp.asarray(theta), r32, hand=hand)
        T = _shoulder_transform_batch(jnp.asarray(theta), r32, hand)
        assert got.dtype == T.dtype == jnp.float32
        want = np.stack([_shoulder_scipy(t, robot, hand) for t in theta.astype(np.float64)])
        np.testing.assert_allclose(np.asarray(got, np.float64), want, atol=_TOL32, rtol=0)
        np.testing.assert_allclose(np.asarray(T[:, :3, 3], np.float64), want, atol=_TOL32, rtol=0)


# ----------------------------------------------------------------------------- arm FK and Jacobian


@pytest.mark.parametrize("hand", _HANDS)
def test_arm_fk_hand_derived_poses(robot, hand):
    qs = np.zeros((3, 7))
    qs[1, 0] = -np.pi / 2  # shoulder pitch −π/2 swings the whole arm forward
    qs[2, 3] = -np.pi / 2  # elbow pitch −π/2: forearm and hand point forward
    p, R, _ = _arm_eval(qs, robot.arm_for(hand))
    # q = 0: the arm hangs straight down; the 0.03 m elbow offsets cancel (straight reach 0.741 m).
    np.testing.assert_allclose(p[0], [0.0, 0.0, -0.741], atol=_TOL)
    np.testing.assert_allclose(R[0], np.eye(3), atol=_TOL)
    np.testing.assert_allclose(p[1], [0.741, 0.0, 0.0], atol=_TOL)
    # elbow at (0.03, 0, −0.3); the forearm (0.314 m, with the −0.03 m offset now vertical) and hand along +x.
    np.testing.assert_allclose(p[2], [0.03 + 0.314 + 0.127, 0.0, -0.3 - 0.03], atol=_TOL)


@_SETTINGS
@given(u=_unit7, hand=st.sampled_from(_HANDS))
def test_arm_fk_matches_scipy_chain(robot, u, hand):
    arm = robot.arm_for(hand)
    q = _q_within_limits(arm, u)
    p, R, _ = _arm_eval(q, arm)
    p_ref, R_ref = _arm_fk_scipy(q, arm)
    np.testing.assert_allclose(p[0], p_ref, atol=_TOL, rtol=0)
    np.testing.assert_allclose(R[0], R_ref, atol=_TOL, rtol=0)


@_SETTINGS
@given(u=_unit7, hand=st.sampled_from(_HANDS))
def test_arm_jacobian_equals_finite_differences(robot, u, hand):
    arm = robot.arm_for(hand)
    J, lin, ang = _fd_check(_q_within_limits(arm, u), arm)
    assert J.shape == (6, 7)
    np.testing.assert_allclose(J[:3], lin, atol=_FD_TOL, rtol=0)
    np.testing.assert_allclose(J[3:], ang, atol=_FD_TOL, rtol=0)


@_SETTINGS
@given(u=_unit7)
def test_left_arm_is_mirror_image_of_right(robot, u):
    q = _q_within_limits(robot.arm, u)
    p_r, R_r, J_r = (x[0] for x in _arm_eval(q, robot.arm))
    p_l, R_l, J_l = (x[0] for x in _arm_eval(q, robot.arm_for("left")))
    np.testing.assert_allclose(p_l, _M @ p_r, atol=_TOL, rtol=0)
    np.testing.assert_allclose(R_l, _M @ R_r @ _M, atol=_TOL, rtol=0)
    # Velocities mirror as vectors, angular velocities as pseudo-vectors: ω_l = det(M)·M·ω_r.
    np.testing.assert_allclose(J_l[:3], _M @ J_r[:3], atol=_TOL, rtol=0)
    np.testing.assert_allclose(J_l[3:], -_M @ J_r[3:], atol=_TOL, rtol=0)


def test_arm_fk_and_jacobian_float32(robot):
    qs = _q_within_limits(robot.arm, np.random.default_rng(7).uniform(size=(_ARM_BATCH, 7))).astype(np.float32)
    p, R, J = _arm_eval(qs, robot.arm, np.float32)
    assert p.dtype == R.dtype == J.dtype == np.float32
    _, _, J64 = _arm_eval(qs.astype(np.float64), robot.arm)
    np.testing.assert_allclose(J, J64, atol=_TOL32, rtol=0)
    for q, p_i, R_i in zip(qs.astype(np.float64), p, R, strict=True):
        p_ref, R_ref = _arm_fk_scipy(q, robot.arm)
        np.testing.assert_allclose(p_i, p_ref, atol=_TOL32, rtol=0)
        np.testing.assert_allclose(R_i, R_ref, atol=_TOL32, rtol=0)
