"""Pictures of the simplified model (paper Fig. 2): the selected posture as a 3-D stick figure (Fig. 5, 7).

:func:`skeleton` gives the world-frame points of the model (pure JAX, single instance);
:func:`draw_posture` draws them on a matplotlib 3-D axis. The legs are schematic: the simplified model
has no leg kinematics, only the pelvis height θ1, so they are drawn straight from the feet to the hip.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from reach_jax.kinematics import arm_frames, shoulder_transform
from reach_jax.robot import HumanoidModel

#: Half the distance between the feet drawn under the hip (m); schematic.
FOOT_HALF_WIDTH = 0.1


def skeleton(theta: jax.Array, q_right: jax.Array, q_left: jax.Array, robot: HumanoidModel) -> dict[str, jax.Array]:
    """World-frame points of the stick figure for pelvis tasks ``theta`` and both arms.

    Args:
        theta: (3,) pelvis tasks (θ1 m, θ2 rad, θ3 rad).
        q_right, q_left: (7,) arm joint angles (rad); zeros hang the arm straight down.
        robot: the simplified model.

    Returns:
        ``hip`` (3,) the hip-pitch point; ``neck`` (3,) the midpoint of the shoulders; ``feet`` (2, 3);
        ``right_arm`` and ``left_arm`` (9, 3): the shoulder, the seven joints and the palm (m).
    """
    out = {}
    for hand, q in (("right", q_right), ("left", q_left)):
        T = shoulder_transform(theta, robot, hand)
        p_joints, _, p_palm, _ = arm_frames(q, robot.arm_for(hand))
        local = jnp.concatenate([jnp.zeros((1, 3), theta.dtype), p_joints, p_palm[None]])
        out[f"{hand}_arm"] = T[:3, 3] + local @ T[:3, :3].T
    zero = jnp.zeros((), theta.dtype)
    out["hip"] = jnp.stack([zero, zero, theta[0] + robot.theta01])
    out["neck"] = 0.5 * (out["right_arm"][0] + out["left_arm"][0])
    w = jnp.asarray(FOOT_HALF_WIDTH, theta.dtype)
    out["feet"] = jnp.stack([jnp.stack([zero, -w, zero]), jnp.stack([zero, w, zero])])
    return out


def draw_posture(ax, theta, robot: HumanoidModel, q_right=None, q_left=None, target=None, color="C0", label=None):
    """Draw the posture on a matplotlib 3-D axis (``projection="3d"``); returns the axis.

    Args:
        ax: a 3-D axis. theta: (3,) pelvis tasks. robot: the model.
        q_right, q_left: (7,) arm angles (rad) or None (hanging arm).
        target: (3,) or (K, 3) points to mark (m), or None.
        color, label: matplotlib line colour and legend label.
    """
    theta = jnp.asarray(theta)
    zeros = jnp.zeros(7, theta.dtype)
    pts = skeleton(
        theta,
        zeros if q_right is None else jnp.asarray(q_right, theta.dtype),
        zeros if q_left is None else jnp.asarray(q_left, theta.dtype),
        robot,
    )
    pts = {k: np.asarray(v) for k, v in pts.items()}

    def line(p, **kw):
        p = np.asarray(p)
        ax.plot(p[:, 0], p[:, 1], p[:, 2], color=color, **kw)

    for foot in pts["feet"]:
        line([foot, pts["hip"]], lw=1.5, ls="--")  # schematic legs
    line([pts["hip"], pts["neck"]], lw=3, label=label)  # torso: hip-pitch axis to the shoulders
    line([pts["right_arm"][0], pts["left_arm"][0]], lw=3)  # shoulder line, 2·d12
    for side in ("right_arm", "left_arm"):
        line(pts[side], lw=2, marker="o", ms=2.5)
    if target is not None:
        t = np.atleast_2d(np.asarray(target))
        ax.scatter(t[:, 0], t[:, 1], t[:, 2], color="red", marker="*", s=80, depthshade=False)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    return ax


def set_equal_3d(ax, points, pad: float = 0.1) -> None:
    """Equal scale on the three axes around ``points`` (K, 3), so the figure is not distorted."""
    p = np.asarray(points).reshape(-1, 3)
    c = 0.5 * (p.min(0) + p.max(0))
    r = 0.5 * float(np.max(p.max(0) - p.min(0))) + pad
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(max(c[2] - r, 0.0), max(c[2] - r, 0.0) + 2 * r)
    ax.set_box_aspect((1, 1, 1))
