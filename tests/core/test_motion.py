"""Reaching motions (§2.3, §4.1, Fig. 5–6): reach_jax.motion.reaching_motion / reaching_motions.

Every property is checked against something computed here: the end postures of the query, the
joint limits and speed limits of the robot and of MotionOptions, finite differences of the sampled
positions, the palm position rebuilt from Θ (shoulder of eq. 2.6, torso rotation R_y(θ2) R_z(θ3))
and the arm FK, and √det(JJᵀ) (eq. 2.1) from C MuJoCo's Jacobian of the arm chain.

``select_postures`` compiles slowly on CPU: this file makes one query of _N lanes and reuses it.
"""

import dataclasses
import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import reach_jax as rj
from reach_jax import motion as M

_FIG5 = (-0.40, -0.25, 0.10)  # the paper's Fig. 5 reaching point (m)
_LANES = [  # (target, mm_des)
    ((0.30, -0.30, 0.60), 0.04),
    (_FIG5, 0.04),
    ((0.45, -0.35, 0.90), 0.04),
    ((0.55, -0.20, 1.10), 0.05),
    ((0.30, -0.55, 0.70), 0.03),
    ((0.60, 0.05, 0.80), 0.04),
    (_FIG5, 10.0),  # far above the table's maximum: MM_TOO_HIGH, an invalid lane
    ((0.20, -0.40, 0.40), 0.04),
]
_INVALID = 6
_N = len(_LANES)
_SPEED_RTOL = 1e-12


@pytest.fixture(scope="module")
def query(robot, small_table):
    T = np.array([t for t, _ in _LANES], float)
    mm = np.array([m for _, m in _LANES], float)
    sol = rj.select_postures(T, mm, robot=robot, hand="right", table=small_table)
    ok = rj.Status.is_ok(sol.status)
    assert not ok[_INVALID] and ok.sum() >= _N - 2, sol.summary()
    return T, mm, sol


@pytest.fixture(scope="module")
def default_motion(robot, query):
    _, _, sol = query
    return M.reaching_motions(sol, robot=robot)


def _limits(robot):
    lo = np.concatenate([np.asarray(robot.theta_min), np.asarray(robot.arm.q_min)])
    hi = np.concatenate([np.asarray(robot.theta_max), np.asarray(robot.arm.q_max)])
    return lo, hi


def _x(motion):
    """(N, K, 10) positions and rates of all joints (θ1, θ2, θ3, q1..q7)."""
    x = np.concatenate([np.asarray(motion.theta), np.asarray(motion.q_arm)], axis=-1)
    xd = np.concatenate([np.asarray(motion.theta_dot), np.asarray(motion.q_dot)], axis=-1)
    return x, xd


def _needed_duration(x0, x1, options):
    """The sinusoid's peak speed is π|Δ|/(2T): the shortest T that keeps every joint under its limit."""
    return np.max(0.5 * math.pi * np.abs(x1 - x0) / options.speed_limits(), axis=-1)


def _rot(theta):
    c2, s2, c3, s3 = np.cos(theta[1]), np.sin(theta[1]), np.cos(theta[2]), np.sin(theta[2])
    Ry = np.array([[c2, 0.0, s2], [0.0, 1.0, 0.0], [-s2, 0.0, c2]])
    Rz = np.array([[c3, -s3, 0.0], [s3, c3, 0.0], [0.0, 0.0, 1.0]])
    return Ry @ Rz


def _palm(theta, q, robot, hand="right"):
    """Palm in the world frame: P(Θ) = C + R (0, d12, lb), plus R times the arm FK in the torso frame."""
    R = _rot(theta)
    C = np.array([0.0, 0.0, theta[0] + float(robot.theta01)])
    P = C + R @ np.array([0.0, float(robot.d12_signed(hand)), float(robot.lb)])
    p_local, _ = rj.arm_fk(jnp.asarray(q), robot.arm_for(hand))
    return P + R @ np.asarray(p_local)


def _mujoco_arm(arm) -> mujoco.MjModel:
    """The arm chain as a C MuJoCo model: body i at offsets[i] in its parent's frame with a hinge about axes[i],
    the palm a site at offsets[7] in the last body."""
    vec = lambda v: " ".join(repr(float(x)) for x in v)  # noqa: E731
    axes, offsets = np.asarray(arm.axes), np.asarray(arm.offsets)
    bodies = "".join(
        f'<body pos="{vec(offsets[i])}"><joint type="hinge" axis="{vec(axes[i])}"/>'
        '<geom type="sphere" size="0.01" mass="1"/>'
        for i in range(7)
    )
    xml = f'<mujoco><worldbody>{bodies}<site name="palm" pos="{vec(offsets[7])}"/>{"</body>" * 7}</worldbody></mujoco>'
    return mujoco.MjModel.from_xml_string(xml)


def _manipulability_mujoco(model, qs):
    """√det(J Jᵀ) (eq. 2.1) at each row of ``qs`` (K, 7), J = [jacp; jacr] of the palm site by mj_jacSite."""
    data = mujoco.MjData(model)
    jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    out = []
    for q in qs:
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        mujoco.mj_jacSite(model, data, jacp, jacr, 0)
        J = np.vstack([jacp, jacr])
        out.append(np.sqrt(max(np.linalg.det(J @ J.T), 0.0)))
    return np.array(out)


def _ok(sol):
    return np.flatnonzero(rj.Status.is_ok(sol.status))


# ----------------------------------------------------------------------------- shape of the trajectory


def test_ends_at_the_given_postures_with_zero_velocity(robot, query, default_motion):
    _, _, sol = query
    m = default_motion
    x, xd = _x(m)
    for i in _ok(sol):
        np.testing.assert_allclose(x[i, 0], np.zeros(10), atol=1e-15)  # default start: standing, arm down
        np.testing.assert_allclose(x[i, -1, :3], np.asarray(sol.theta[i]), atol=1e-14)
        np.testing.assert_allclose(x[i, -1, 3:], np.asarray(sol.q_arm[i]), atol=1e-14)
        np.testing.assert_allclose(xd[i, [0, -1]], 0.0, atol=1e-14)
        t = np.asarray(m.t[i])
        assert t[0] == 0.0 and t.shape == (M.MotionOptions().samples,)
        np.testing.assert_allclose(t[-1], float(m.duration[i]), rtol=1e-14)
        np.testing.assert_allclose(np.diff(t), t[-1] / (t.size - 1), rtol=1e-9)


def test_monotone_and_within_limits(robot, query, default_motion):
    _, _, sol = query
    x, _ = _x(default_motion)
    lo, hi = _limits(robot)
    for i in _ok(sol):
        delta = x[i, -1] - x[i, 0]
        steps = np.diff(x[i], axis=0) * np.sign(delta)
        assert np.all(steps >= -1e-15), i  # each joint moves one way only
        assert np.all(x[i] >= lo - 1e-12) and np.all(x[i] <= hi + 1e-12), i


def test_speed_limits_and_stretching(robot, query, default_motion):
    """Peak speed ≤ limit at every sample; T = max(T_req, T_needed); stretched iff T_needed > T_req.

    The requested time lies halfway across the widest gap between the lanes' needed times, so that the query
    has lanes of both kinds whatever postures the selection chose (none within rounding of the requested
    time)."""
    _, _, sol = query
    ok = _ok(sol)
    x0, _ = _x(default_motion)
    need = _needed_duration(x0[:, 0], x0[:, -1], M.MotionOptions())
    srt = np.sort(need[ok])
    k = 1 + int(np.argmax(np.diff(srt)))  # the widest gap between two needed times
    assert srt[k] - srt[k - 1] > 1e-6, srt
    opt = M.MotionOptions(duration=0.5 * float(srt[k - 1] + srt[k]))
    motion = M.reaching_motions(sol, robot=robot, options=opt)
    x, xd = _x(motion)
    limits = opt.speed_limits()
    stretched = np.asarray(motion.stretched)
    for i in ok:
        assert np.all(np.abs(xd[i]) <= limits * (1 + _SPEED_RTOL)), i
        np.testing.assert_allclose(float(motion.duration[i]), max(opt.duration, need[i]), rtol=1e-13)
        assert bool(stretched[i]) == bool(need[i] > opt.duration), i
        # The sinusoid's peak rate π|Δ|/(2T) is reached at mid-motion (sample 25 of 51).
        delta = x[i, -1] - x[i, 0]
        np.testing.assert_allclose(
            np.max(np.abs(xd[i]), axis=0),
            0.5 * math.pi * np.abs(delta) / float(motion.duration[i]),
            rtol=1e-12,
            atol=1e-15,
        )
        if stretched[i]:  # the limiting joint runs exactly at its limit
            np.testing.assert_allclose(np.max(np.abs(xd[i]) / limits), 1.0, rtol=1e-12)
    assert stretched[ok].any() and not stretched[ok].all(), "the query should have lanes of both kinds"


@pytest.fixture(scope="module")
def fine_short_motion(robot, query):
    """Many samples and a too-short requested time, so every valid lane is stretched."""
    _, _, sol = query
    opt = M.MotionOptions(samples=2001, duration=0.25)
    return opt, M.reaching_motions(sol, robot=robot, options=opt)


def test_velocities_are_derivatives_of_positions(query, fine_short_motion):
    _, _, sol = query
    opt, m = fine_short_motion
    x, xd = _x(m)
    for i in _ok(sol):
        t = np.asarray(m.t[i])
        fd = (x[i, 2:] - x[i, :-2]) / (t[2:] - t[:-2])[:, None]
        scale = np.max(np.abs(xd[i]), axis=0) + 1e-12
        np.testing.assert_allclose(fd / scale, xd[i, 1:-1] / scale, atol=1e-6)
        # and the rate integrates back to the displacement (trapezoid rule, error ≈ π²h²/12 relative)
        np.testing.assert_allclose(np.trapezoid(xd[i], t, axis=0), x[i, -1] - x[i, 0], rtol=1e-6, atol=1e-12)


def test_too_short_request_is_stretched_everywhere(query, fine_short_motion):
    _, _, sol = query
    opt, m = fine_short_motion
    x, xd = _x(m)
    need = _needed_duration(x[:, 0], x[:, -1], opt)
    for i in _ok(sol):
        assert need[i] > opt.duration
        assert bool(m.stretched[i])
        np.testing.assert_allclose(float(m.duration[i]), need[i], rtol=1e-13)
        assert np.all(np.abs(xd[i]) <= opt.speed_limits() * (1 + _SPEED_RTOL))


def test_long_request_is_not_stretched(robot):
    """A slow request and a small move: T stays as requested and speeds stay below the limits."""
    opt = M.MotionOptions(samples=11, duration=30.0)
    th0, th1 = jnp.zeros(3), jnp.asarray([-0.2, 0.3, -0.4])
    q0, q1 = jnp.zeros(7), jnp.asarray([-1.0, -0.5, 0.3, -1.2, 0.2, 0.1, -0.3])
    m = M.reaching_motion(th0, th1, q0, q1, robot, "right", opt)
    assert not bool(m.stretched)
    assert float(m.duration) == 30.0
    x1 = np.concatenate([np.asarray(th1), np.asarray(q1)])
    assert float(_needed_duration(np.zeros(10), x1, opt)) < 30.0
    np.testing.assert_allclose(np.asarray(m.theta[5]), 0.5 * np.asarray(th1), atol=1e-15)  # s(1/2) = 1/2


# ----------------------------------------------------------------------------- manipulability and hand


def test_manipulability_along_the_motion_matches_c_mujoco(robot, query, default_motion):
    """Fig. 6: the manipulability at every sample of every valid motion against √det(J Jᵀ) of C MuJoCo's palm
    Jacobian (mj_jacSite) of the same arm chain; at the end it is the manipulability the query reported."""
    _, _, sol = query
    model = _mujoco_arm(robot.arm_for("right"))
    q = np.asarray(default_motion.q_arm)
    for i in _ok(sol):
        want = _manipulability_mujoco(model, q[i])
        np.testing.assert_allclose(np.asarray(default_motion.mm[i]), want, rtol=1e-8, atol=1e-12)
        np.testing.assert_allclose(float(sol.mm[i]), want[-1], rtol=1e-8, atol=1e-12)


def test_hand_reaches_the_target(robot, query, default_motion):
    T, mm, sol = query
    hand = np.asarray(default_motion.hand)
    x, _ = _x(default_motion)
    herr = np.asarray(sol.hand_error)
    for i in _ok(sol):
        assert np.linalg.norm(hand[i, -1] - T[i]) <= herr[i] + 1e-4, (i, hand[i, -1], T[i])
        for k in (0, 10, 25, 50):
            np.testing.assert_allclose(hand[i, k], _palm(x[i, k, :3], x[i, k, 3:], robot), atol=1e-12)
    # the paper's Fig. 5 query (lane 1) and the plain one (lane 0) both converge
    assert rj.Status.is_ok(sol.status[0]) and rj.Status.is_ok(sol.status[1])


# ----------------------------------------------------------------------------- batching, starts, invalid lanes


_lo_th = np.array([-0.52, -1.2, -1.5])
_hi_th = np.array([0.03, 1.2, 1.5])


@settings(max_examples=6, deadline=None, derandomize=True)
@given(
    u_th=st.tuples(*[st.floats(0.0, 1.0)] * 3),
    u_q=st.tuples(*[st.floats(0.0, 1.0)] * 7),
)
def test_vmap_equals_loop_from_random_starts(robot, query, u_th, u_q):
    """reaching_motions from a drawn (Θ0, q0) within limits equals a loop of reaching_motion, lane by lane."""
    _, _, sol = query
    th0 = _lo_th + np.asarray(u_th) * (_hi_th - _lo_th)
    qlo, qhi = np.asarray(robot.arm.q_min), np.asarray(robot.arm.q_max)
    q0 = qlo + np.asarray(u_q) * (qhi - qlo)
    batch = M.reaching_motions(sol, theta0=th0, q0=q0, robot=robot)
    one = _one_motion()
    lo, hi = _limits(robot)
    for i in range(_N):
        m = one(jnp.asarray(th0), sol.theta[i], jnp.asarray(q0), sol.q_arm[i], robot, sol.status[i])
        for f in dataclasses.fields(M.Motion):
            np.testing.assert_allclose(
                np.asarray(getattr(batch, f.name)[i]),
                np.asarray(getattr(m, f.name)),
                rtol=1e-13,
                atol=1e-13,
                err_msg=f.name,
            )
    x, xd = _x(batch)
    for i in _ok(sol):
        np.testing.assert_allclose(x[i, 0], np.concatenate([th0, q0]), atol=1e-14)
        assert np.all(x[i] >= lo - 1e-12) and np.all(x[i] <= hi + 1e-12)
        assert np.all(np.abs(xd[i]) <= M.MotionOptions().speed_limits() * (1 + _SPEED_RTOL))


_ONE = {}


def _one_motion():
    if "f" not in _ONE:
        _ONE["f"] = jax.jit(
            lambda a, b, c, d, robot, s: M.reaching_motion(a, b, c, d, robot, "right", M.MotionOptions(), s)
        )
    return _ONE["f"]


def test_invalid_lanes_are_nan(query, default_motion):
    _, _, sol = query
    m = default_motion
    bad = np.flatnonzero(~rj.Status.is_ok(sol.status))
    assert _INVALID in bad
    for i in bad:
        for name in ("t", "theta", "theta_dot", "q_arm", "q_dot", "mm", "hand", "duration"):
            assert np.all(np.isnan(np.asarray(getattr(m, name)[i]))), name
        assert not bool(m.stretched[i])
        assert int(m.status[i]) == int(sol.status[i])
    for i in _ok(sol):
        for name in ("t", "theta", "theta_dot", "q_arm", "q_dot", "mm", "hand", "duration"):
            assert np.all(np.isfinite(np.asarray(getattr(m, name)[i]))), name


@pytest.mark.parametrize("status", [rj.Status.MAX_ITER, rj.Status.UNREACHABLE, rj.Status.NONFINITE_INPUT])
def test_single_motion_with_invalid_status_is_nan(robot, status):
    m = _one_motion()(
        jnp.zeros(3),
        jnp.asarray([-0.1, 0.2, 0.1]),
        jnp.zeros(7),
        jnp.full(7, -0.1),
        robot,
        jnp.asarray(int(status), jnp.int32),
    )
    assert np.all(np.isnan(np.asarray(m.theta))) and np.all(np.isnan(np.asarray(m.hand)))
    assert not bool(m.stretched) and int(m.status) == int(status)


def test_nonfinite_end_posture_is_nan_even_if_status_is_ok(robot):
    m = _one_motion()(
        jnp.zeros(3), jnp.asarray([jnp.nan, 0.2, 0.1]), jnp.zeros(7), jnp.zeros(7), robot, jnp.asarray(0, jnp.int32)
    )
    assert np.all(np.isnan(np.asarray(m.q_arm))) and not bool(m.stretched)


# ----------------------------------------------------------------------------- bad inputs


def test_solution_without_arm_angles_raises(robot):
    sol = rj.solve_pelvis(np.array([0.3, -0.3, 0.6]), 0.5, robot=robot)
    assert sol.q_arm is None
    with pytest.raises(rj.ShapeError):
        M.reaching_motions(sol, robot=robot)


def test_two_hand_solution_raises(robot, query):
    _, _, sol = query
    two = dataclasses.replace(sol, q_arm=jnp.stack([sol.q_arm, sol.q_arm], axis=1))
    with pytest.raises(rj.ShapeError):
        M.reaching_motions(two, robot=robot)


def test_start_outside_limits_raises(robot, query):
    _, _, sol = query
    with pytest.raises(rj.InvalidParameterError):
        M.reaching_motions(sol, q0=np.asarray(robot.arm.q_max) + 0.1, robot=robot)
    with pytest.raises(rj.InvalidParameterError):
        M.reaching_motions(sol, theta0=np.asarray(robot.theta_min) - np.array([0.1, 0.0, 0.0]), robot=robot)
    with pytest.raises(rj.ShapeError):
        M.reaching_motions(sol, q0=np.zeros(6), robot=robot)
    with pytest.raises(rj.UnknownNameError):
        M.reaching_motions(sol, robot=robot, hand="middle")


@pytest.mark.parametrize(
    "kw",
    [
        dict(samples=1),
        dict(samples=0),
        dict(samples=10.5),
        dict(duration=-1.0),
        dict(duration=0.0),
        dict(duration=float("nan")),
        dict(pelvis_speed=(0.15, 0.0, 0.5)),
        dict(pelvis_speed=(0.15, 0.5)),
        dict(arm_speed=-1.0),
        dict(arm_speed=(1.0,) * 6),
    ],
)
def test_motion_options_reject_bad_values(kw):
    with pytest.raises(rj.ReachJaxError) as info:
        M.MotionOptions(**kw)
    assert isinstance(info.value, rj.InvalidParameterError)


def test_motion_options_speed_limits():
    np.testing.assert_array_equal(M.MotionOptions(arm_speed=2.0).speed_limits()[3:], np.full(7, 2.0))
    per_joint = tuple(float(v) for v in range(1, 8))
    np.testing.assert_array_equal(M.MotionOptions(arm_speed=per_joint).speed_limits()[3:], per_joint)
    np.testing.assert_array_equal(M.MotionOptions(pelvis_speed=(1.0, 2.0, 3.0)).speed_limits()[:3], [1, 2, 3])
