"""The stick figure of the simplified model (reach_jax.plotting) against the kinematics it draws."""

import jax.numpy as jnp
import matplotlib
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import reach_jax as rj
from reach_jax.plotting import FOOT_HALF_WIDTH, draw_posture, set_equal_3d, skeleton

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

angles = st.floats(-1.0, 1.0)


@settings(max_examples=25, deadline=None)
@given(t1=st.floats(-0.5, 0.03), t2=angles, t3=angles, seed=st.integers(0, 2**16))
def test_skeleton_points_are_the_models_kinematics(robot, t1, t2, t3, seed):
    theta = jnp.asarray([t1, t2, t3], jnp.float64)
    rng = np.random.default_rng(seed)
    qs = {h: jnp.asarray(rng.uniform(-1, 1, 7)) for h in ("right", "left")}
    pts = skeleton(theta, qs["right"], qs["left"], robot)
    R = np.asarray(rj.pelvis_rotation(theta))
    for hand in ("right", "left"):
        P = np.asarray(rj.shoulder_position(theta, robot, hand))
        palm, _ = rj.arm_fk(qs[hand], robot.arm_for(hand))
        chain = np.asarray(pts[f"{hand}_arm"])
        assert chain.shape == (9, 3)
        np.testing.assert_allclose(chain[0], P, atol=1e-12)  # eq. 2.6 shoulder
        np.testing.assert_allclose(chain[-1], P + R @ np.asarray(palm), atol=1e-12)  # palm in the world
    hip = np.array([0.0, 0.0, t1 + float(robot.theta01)])
    np.testing.assert_allclose(pts["hip"], hip, atol=1e-12)
    # The torso has length lb and points along the rotated torso z axis.
    np.testing.assert_allclose(np.asarray(pts["neck"]) - hip, float(robot.lb) * R[:, 2], atol=1e-12)
    np.testing.assert_allclose(np.asarray(pts["feet"])[:, 1], [-FOOT_HALF_WIDTH, FOOT_HALF_WIDTH])


def test_skeleton_hanging_arm_points_down(robot):
    pts = skeleton(jnp.zeros(3), jnp.zeros(7), jnp.zeros(7), robot)
    arm = np.asarray(pts["right_arm"])
    assert arm[-1, 2] < arm[0, 2] - 0.7  # the arm hangs ~0.74 m below the shoulder
    np.testing.assert_allclose(arm[-1, :2], arm[0, :2], atol=1e-12)


def test_draw_posture_draws_the_figure_and_the_target(robot):
    fig = plt.figure()
    ax = fig.add_subplot(projection="3d")
    out = draw_posture(ax, np.zeros(3), robot, q_right=np.zeros(7), target=[0.4, -0.2, 0.5], label="standing")
    assert out is ax
    # 2 legs, torso, shoulder line, 2 arms
    assert len(ax.lines) == 6
    assert len(ax.collections) == 1  # the target marker
    set_equal_3d(ax, np.array([[-0.5, -0.5, 0.0], [0.5, 0.5, 1.2]]))
    lo, hi = ax.get_xlim()
    assert hi - lo == pytest.approx(ax.get_zlim()[1] - ax.get_zlim()[0])
    plt.close(fig)
