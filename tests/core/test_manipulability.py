"""Eq. 2.1 manipulability MM = √det(J Jᵀ) against NumPy, its gradient, and NaN-safety at singular poses.

References: ``numpy.linalg.det`` and the product of singular values for the value, an
arm Jacobian built here with SciPy rotations, and central finite differences in float64
for the gradient.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq
from scipy.spatial.transform import Rotation

import reach_jax as rj

_TOL = 1e-10  # relative, float64 value vs NumPy det / SVD
_TOL32 = 1e-4  # relative, float32 vs float64
_TINY = 1e-10  # a singular pose's MM is below this (m³)
_FD_STEP = 1e-6  # rad
_FD_TOL = 1e-7  # float64 gradient vs central differences (m³/rad)
_SETTINGS = settings(max_examples=25, deadline=None)

# Single compiled batches (compiling the gradient of the arm chain costs seconds on CPU).
_Q_BATCH = 15  # a pose and its 14 central-difference neighbours
_J_BATCH = 16
_mm_value_and_grad = jax.jit(jax.vmap(jax.value_and_grad(rj.manipulability), in_axes=(0, None)))
_mmj_value_and_grad = jax.jit(jax.vmap(jax.value_and_grad(rj.manipulability_from_jacobian)))

_unit7 = st.lists(st.floats(0.0, 1.0, allow_nan=False), min_size=7, max_size=7)


def _pad(x, n):
    x = np.asarray(x, np.float64)
    return np.concatenate([x, np.zeros((n - x.shape[0],) + x.shape[1:])])


def _mm_batch(qs, arm):
    """(MM, ∇MM) as NumPy arrays for each row of ``qs`` (n ≤ 15, 7)."""
    n = len(qs)
    v, g = _mm_value_and_grad(jnp.asarray(_pad(qs, _Q_BATCH)), arm)
    return np.asarray(v)[:n], np.asarray(g)[:n]


def _mmj_batch(Js):
    n = len(Js)
    v, g = _mmj_value_and_grad(jnp.asarray(_pad(Js, _J_BATCH)))
    return np.asarray(v)[:n], np.asarray(g)[:n]


def _mm_numpy(J):
    J = np.asarray(J, np.float64)
    return np.sqrt(max(np.linalg.det(J @ J.T), 0.0))


def _jacobian_numpy(q, arm):
    """Geometric palm Jacobian [a_i × (p − p_i); a_i] from a chain of SciPy rotations."""
    axes, offsets = np.array(arm.axes), np.array(arm.offsets)
    R, p = np.eye(3), np.zeros(3)
    ps, as_ = [], []
    for i in range(7):
        p = p + R @ offsets[i]
        ps.append(p)
        as_.append(R @ axes[i])
        R = R @ Rotation.from_rotvec(axes[i] * q[i]).as_matrix()
    p = p + R @ offsets[7]
    return np.concatenate([np.cross(as_, p - np.array(ps)), as_], axis=1).T


def _random_q(arm, u):
    lo, hi = np.asarray(arm.q_min), np.asarray(arm.q_max)
    return lo + np.asarray(u) * (hi - lo)


def _stretched_elbow(arm):
    """Elbow pitch that puts shoulder, elbow and wrist on one line (offsets 0.03 m fore and aft)."""
    up, fore = np.array(arm.offsets[3]), np.array(arm.offsets[4])

    def cross_y(t):
        f = Rotation.from_euler("y", t).apply(fore)
        return up[2] * f[0] - up[0] * f[2]

    return brentq(cross_y, -1.0, 0.5)


def _straight_arm_without_offset(arm):
    offsets = np.array(arm.offsets)
    offsets[3, 0] = offsets[4, 0] = 0.0
    return dataclasses.replace(arm, offsets=jnp.asarray(offsets))


# ----------------------------------------------------------------------------- value


def test_from_jacobian_matches_numpy_det_and_singular_values():
    rng = np.random.default_rng(0)
    Js = rng.normal(size=(_J_BATCH, 6, 7)) * rng.uniform(0.1, 2.0, (_J_BATCH, 1, 1))
    got, _ = _mmj_batch(Js)
    want_det = [_mm_numpy(J) for J in Js]
    want_svd = [np.prod(np.linalg.svd(J, compute_uv=False)) for J in Js]
    np.testing.assert_allclose(got, want_det, rtol=_TOL, atol=0)
    np.testing.assert_allclose(got, want_svd, rtol=_TOL, atol=0)


def test_from_jacobian_invariances():
    """MM is invariant under a rotation of the task frame and scales as s³ with the linear rows."""
    rng = np.random.default_rng(1)
    Js = rng.normal(size=(4, 6, 7))
    Rs = Rotation.random(4, random_state=2).as_matrix()
    rotated = np.stack([np.block([[R, np.zeros((3, 3))], [np.zeros((3, 3)), R]]) @ J for R, J in zip(Rs, Js)])
    scaled = Js.copy()
    scaled[:, :3] *= 3.0
    got, _ = _mmj_batch(np.concatenate([Js, rotated, scaled]))
    base, rot, sca = got[:4], got[4:8], got[8:]
    np.testing.assert_allclose(rot, base, rtol=_TOL)
    np.testing.assert_allclose(sca, 27.0 * base, rtol=_TOL)


@_SETTINGS
@given(u=_unit7, hand=st.sampled_from(("right", "left")))
def test_arm_manipulability_value_and_gradient(robot, u, hand):
    """MM(q) equals √det(J Jᵀ) of an independent Jacobian, and ∇MM equals central differences."""
    arm = robot.arm_for(hand)
    q = _random_q(arm, u)
    E = _FD_STEP * np.eye(7)
    values, grads = _mm_batch(np.concatenate([q[None], q + E, q - E]), arm)
    assume(values[0] > 2e-3)  # away from singular poses: MM has a kink there and huge curvature near it
    np.testing.assert_allclose(values[0], _mm_numpy(_jacobian_numpy(q, arm)), rtol=_TOL)
    fd = (values[1:8] - values[8:]) / (2 * _FD_STEP)
    np.testing.assert_allclose(grads[0], fd, atol=_FD_TOL, rtol=0)
    assert np.all(np.isfinite(grads))


def test_straight_down_pose_is_not_singular_for_drc_hubo(robot):
    """q = 0 hangs the arm straight down, but the 0.03 m elbow offset keeps J at rank 6."""
    values, grads = _mm_batch(np.zeros((1, 7)), robot.arm)
    want = _mm_numpy(_jacobian_numpy(np.zeros(7), robot.arm))
    assert want > 1e-3
    np.testing.assert_allclose(values[0], want, rtol=_TOL)
    assert np.all(np.isfinite(grads))


def test_vmap_equals_loop():
    Js = np.random.default_rng(3).normal(size=(3, 6, 7))
    batched_v, batched_g = _mmj_batch(Js)
    grad = jax.grad(rj.manipulability_from_jacobian)
    looped_v = [float(rj.manipulability_from_jacobian(jnp.asarray(J))) for J in Js]
    looped_g = [np.asarray(grad(jnp.asarray(J))) for J in Js]
    np.testing.assert_allclose(batched_v, looped_v, rtol=1e-13, atol=0)
    np.testing.assert_allclose(batched_g, looped_g, rtol=1e-12, atol=1e-14)


def test_float32():
    Js = np.random.default_rng(4).normal(size=(3, 6, 7)).astype(np.float32)
    for J in Js:
        v32 = rj.manipulability_from_jacobian(jnp.asarray(J))
        assert v32.dtype == jnp.float32
        np.testing.assert_allclose(float(v32), _mm_numpy(J), rtol=_TOL32)


# ----------------------------------------------------------------------------- singular poses


def _rank_deficient_jacobians():
    rng = np.random.default_rng(5)
    low_rank = rng.normal(size=(6, 5)) @ rng.normal(size=(5, 7))
    dup = rng.normal(size=(6, 7))
    dup[5] = dup[4]
    last_zero = rng.normal(size=(6, 7))
    last_zero[5] = 0.0
    return np.stack([low_rank, dup, last_zero])


def test_rank_deficient_jacobian_value_is_zero_and_grad_finite():
    values, grads = _mmj_batch(_rank_deficient_jacobians())
    assert np.all(np.abs(values) < _TINY)
    assert np.all(np.isfinite(grads))


def test_singular_arm_poses_have_zero_value(robot):
    t = _stretched_elbow(robot.arm)
    q_stretched = np.zeros(7)
    q_stretched[3] = t
    v_stretched, _ = _mm_batch(q_stretched[None], robot.arm)
    v_straight, _ = _mm_batch(np.zeros((1, 7)), _straight_arm_without_offset(robot.arm))
    # The reference confirms the poses are singular: the smallest singular value vanishes.
    for q, arm in ((q_stretched, robot.arm), (np.zeros(7), _straight_arm_without_offset(robot.arm))):
        assert np.linalg.svd(_jacobian_numpy(q, arm), compute_uv=False)[-1] < 1e-12
    assert abs(v_stretched[0]) < _TINY and abs(v_straight[0]) < _TINY


@pytest.mark.parametrize("pose", ["stretched_elbow", "straight_without_offset"])
def test_singular_arm_pose_gradient_is_finite(robot, pose):
    """Regression test for NaN-safe gradients (STYLE.md): ∇MM must be finite at singular arm poses."""
    q = np.zeros(7)
    arm = robot.arm
    if pose == "stretched_elbow":
        q[3] = _stretched_elbow(robot.arm)
    else:
        arm = _straight_arm_without_offset(robot.arm)
    _, grads = _mm_batch(q[None], arm)
    assert np.all(np.isfinite(grads))


def _zero_row_jacobian():
    J = np.random.default_rng(6).normal(size=(6, 7))
    J[2] = 0.0  # e.g. no palm velocity along z at all: the third LDL pivot is 0
    return J


def test_zero_row_jacobian_gradient_is_finite():
    values, grads = _mmj_batch(np.stack([_zero_row_jacobian(), np.zeros((6, 7))]))
    assert np.all(values == 0.0)
    assert np.all(np.isfinite(grads))


def test_zero_row_jacobian_gradient_is_finite_float32():
    J = jnp.asarray(_zero_row_jacobian(), jnp.float32)
    assert float(rj.manipulability_from_jacobian(J)) == 0.0
    assert np.all(np.isfinite(np.asarray(jax.grad(rj.manipulability_from_jacobian)(J))))
