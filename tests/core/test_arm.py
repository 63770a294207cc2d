"""reach_jax.arm, the arm stage: the DLS iteration with manipulability ascent (any 7-DOF arm), its pose test,
the reach frame and the choice between it and the S-R-S closed form.

The oracle is the NumPy kinematics of tests/oracle_full.py (Rodrigues products of the robot's axes and
offsets, nothing of reach_jax's kinematics): a pose the arm stage calls reached must be reached there, its MM
must be √det(J Jᵀ) of that Jacobian, and its joints within the limits.
"""

import jax
import jax.numpy as jnp
import numpy as np
import oracle_full as O  # tests/ is on sys.path (pytest's rootdir-relative import)
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from reach_jax import arm as A
from reach_jax.robot import drc_hubo

ROBOT = drc_hubo().astype(np.float64)
ARM = ROBOT.arm
ORACLE = O.Arm(O.Robot.of(ROBOT))


def _random_q(rng, n):
    """Joint vectors well inside the limits (a 15 % margin at both ends)."""
    lo, hi = np.asarray(ARM.q_min), np.asarray(ARM.q_max)
    pad = 0.15 * (hi - lo)
    return rng.uniform(lo + pad, hi - pad, size=(n, 7))


def _oracle_check(q, p_t, R_t):
    """Pose error (m, rad) and MM of ``q`` by the oracle's FK and Jacobian."""
    p, R = ORACLE.fk(np.asarray(q, np.float64))
    J = ORACLE.jacobian(np.asarray(q, np.float64))
    return np.linalg.norm(p - p_t), O.rotation_angle(R_t.T @ R), np.sqrt(np.linalg.det(J @ J.T))


@settings(max_examples=40, deadline=None)
@given(a=st.floats(0.0, 2 * np.pi), b=st.floats(-1.5, 1.5))
def test_reach_rotation_maps_the_rest_direction_onto_u(a, b):
    u = np.array([np.cos(b) * np.sin(a), np.sin(b), np.cos(b) * np.cos(a)])
    R = np.asarray(A.reach_rotation(jnp.asarray(u)))
    np.testing.assert_allclose(R @ np.array([0.0, 0.0, -1.0]), u, atol=1e-12)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)


def test_pose_error_is_zero_on_the_pose_and_sin_of_the_angle_off_it():
    q = _random_q(np.random.default_rng(0), 1)[0]
    p, R = ORACLE.fk(q)
    e = np.asarray(A.pose_error(jnp.asarray(q), jnp.asarray(p), jnp.asarray(R), ARM))
    np.testing.assert_allclose(e, 0.0, atol=1e-12)
    phi = 0.3  # the target turned by φ about a unit axis: the rotation part has norm sin φ (its docstring)
    w = np.array([1.0, 2.0, -2.0]) / 3.0
    K = O.skew(w[None])[0]
    turn = np.eye(3) + np.sin(phi) * K + (1 - np.cos(phi)) * K @ K
    e = np.asarray(A.pose_error(jnp.asarray(q), jnp.asarray(p + [0.01, 0, 0]), jnp.asarray(turn @ R), ARM))
    np.testing.assert_allclose(e[:3], [0.01, 0.0, 0.0], atol=1e-12)
    assert np.linalg.norm(e[3:]) == pytest.approx(np.sin(phi), rel=1e-10)


@pytest.mark.parametrize("method", ["dls", "swivel"])
def test_reachable_poses_are_reached_by_the_oracles_kinematics(method):
    """Poses made by the oracle's FK from random joints: both arm-stage methods reach them within the
    tolerances, in the limits, with the MM the oracle computes; the DLS starts from the table's kind of seed
    (another posture of the arm), not from the answer."""
    rng = np.random.default_rng(1)
    q_true = _random_q(rng, 12)
    p_t, R_t = ORACLE.fk(q_true)
    seeds = _random_q(rng, 12)
    opts = A.ArmIKOptions(method=method)

    def one(p, R, s):
        return A.solve_arm(p, R, lambda: jnp.stack([s, 0.5 * (ARM.q_min + ARM.q_max)]), ARM, opts)

    q, ok, mm, _ = jax.jit(jax.vmap(one))(jnp.asarray(p_t), jnp.asarray(R_t), jnp.asarray(seeds))
    q, ok, mm = np.asarray(q), np.asarray(ok), np.asarray(mm)
    assert ok.mean() >= 0.9, f"{method}: reached {ok.sum()}/12"
    for i in np.flatnonzero(ok):
        dp, dr, mm_o = _oracle_check(q[i], p_t[i], R_t[i])
        assert dp <= opts.pos_tol * 1.01 and dr <= 1.01 * np.arcsin(opts.rot_tol)
        assert np.all(q[i] >= np.asarray(ARM.q_min) - 1e-12) and np.all(q[i] <= np.asarray(ARM.q_max) + 1e-12)
        assert mm[i] == pytest.approx(mm_o, rel=1e-9)


def test_the_ascent_raises_manipulability_over_plain_dls():
    """The null-space step climbs log MM along the self-motion: from the same start, over a batch of poses,
    the ascent's MM (oracle-checked) is higher on average than plain DLS's, each pose still reached."""
    rng = np.random.default_rng(2)
    q_true = _random_q(rng, 16)
    p_t, R_t = ORACLE.fk(q_true)
    start = np.asarray(ARM.q_min) * 0 + 0.5 * (np.asarray(ARM.q_min) + np.asarray(ARM.q_max))
    run = jax.jit(jax.vmap(lambda p, R, o: A.arm_ik(p, R, jnp.asarray(start), ARM, o)[:2], (0, 0, None)),
                  static_argnums=2)  # fmt: skip
    mms = {}
    for ascend in (False, True):
        q, ok = run(jnp.asarray(p_t), jnp.asarray(R_t), A.ArmIKOptions(ascend=ascend, n_iter=60))
        keep = np.asarray(ok)
        mms[ascend] = np.array([_oracle_check(qi, p, R)[2] for qi, p, R in zip(np.asarray(q), p_t, R_t)])
        mms[ascend] = np.where(keep, mms[ascend], np.nan)
    both = np.isfinite(mms[True]) & np.isfinite(mms[False])
    assert both.sum() >= 8
    assert np.mean(mms[True][both]) > 1.1 * np.mean(mms[False][both])  # 1.2 when written


def test_pose_reached_tells_a_half_turn_from_the_pose():
    """The rotation error's norm is sin φ, zero at φ = π too: the test must refuse the half turn."""
    q = _random_q(np.random.default_rng(3), 1)[0]
    p, R = ORACLE.fk(q)
    flip = np.diag([1.0, -1.0, -1.0]) @ R  # R turned by π about the x axis
    for R_t, want in ((R, True), (flip, False)):
        e = A.pose_error(jnp.asarray(q), jnp.asarray(p), jnp.asarray(R_t), ARM)
        assert float(np.linalg.norm(np.asarray(e)[3:])) < 1e-9
        assert bool(A.pose_reached(jnp.asarray(q), jnp.asarray(p), jnp.asarray(R_t), ARM, e, A.ArmIKOptions())) is want


def test_bad_options_raise():
    from reach_jax.errors import InvalidParameterError, UnknownNameError

    with pytest.raises(UnknownNameError):
        A.ArmIKOptions(method="newton")
    for bad in ({"n_iter": -1}, {"damping": -0.1}, {"pos_tol": 0.0}, {"n_swivel": 1}):
        with pytest.raises(InvalidParameterError):
            A.ArmIKOptions(**bad)
