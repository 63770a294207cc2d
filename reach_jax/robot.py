"""The simplified humanoid model of the paper's Fig. 2, as a frozen pytree.

Frame convention (docs/derivations.md#frames): x forward, y left, z up, origin on the floor
between the feet. The pelvis tasks are Θ = (θ1, θ2, θ3): the pelvis height
offset from standing (metres), the pelvis pitch about y and yaw about z
(radians). The shoulder sits at lateral offset ``d12`` and height ``lb`` above
the hip-pitch axis (eq. 2.4).
"""

from __future__ import annotations

import dataclasses
import hashlib
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np

from reach_jax.errors import InvalidParameterError, UnknownNameError

Hand = Literal["right", "left"]
HANDS: tuple[str, ...] = ("right", "left")


def check_hand(hand: str) -> str:
    """Return ``hand`` if it names a hand, else raise :class:`UnknownNameError`."""
    if hand not in HANDS:
        raise UnknownNameError(f"unknown hand {hand!r}: expected one of {HANDS}")
    return hand


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ArmChain:
    """A serial 7-DOF arm in the shoulder (torso) frame, all joints revolute.

    Attributes:
        axes: (7, 3) joint axes, unit vectors in the frame of the preceding link
            (equal to the torso frame at q = 0).
        offsets: (8, 3) metres. ``offsets[0]`` goes from the shoulder point P
            to joint 1, ``offsets[i]`` from joint i to joint i+1 (in link i's
            frame), ``offsets[7]`` from joint 7 to the palm point.
        q_min, q_max: (7,) joint limits (radians).
        names: joint names, static.
    """

    axes: jax.Array
    offsets: jax.Array
    q_min: jax.Array
    q_max: jax.Array
    names: tuple[str, ...] = dataclasses.field(metadata=dict(static=True), default=())

    def mirrored(self) -> ArmChain:
        """The chain reflected through the sagittal (x–z) plane.

        A reflection M = diag(1, -1, 1) maps a rotation R(a, q) to
        R(-M a, q), so the mirrored arm uses axes -M a with the *same* joint
        limits: the left arm at angles q is the mirror image of the right arm
        at q.
        """
        flip = jnp.asarray([1.0, -1.0, 1.0], dtype=jnp.result_type(self.axes))
        return dataclasses.replace(self, axes=-self.axes * flip, offsets=self.offsets * flip)

    @property
    def reach(self) -> jax.Array:
        """Upper bound on the shoulder-to-palm distance (metres): sum of link lengths."""
        return jnp.sum(jnp.linalg.norm(self.offsets, axis=-1))


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class HumanoidModel:
    """Parameters of the simplified model (paper Fig. 2, eq. 2.4–2.6).

    Attributes:
        d12: lateral shoulder offset magnitude (metres, > 0). The right
            shoulder uses -d12, the left +d12 (docs/derivations.md#frames); see :meth:`d12_signed`.
        lb: hip-pitch axis to shoulder height (metres).
        theta01: standing pelvis (hip-pitch axis) height above the floor (metres).
        theta_min, theta_max: (3,) bounds on Θ = (θ1 [m], θ2 [rad], θ3 [rad]).
        arm: the right arm's 7-DOF chain; the left arm is its mirror image.
        m_total, m_upper, m_arm: masses (kg): whole robot, upper body above
            the hip-pitch axis (arms included), one arm.
        name: a label, static.
        source: for a model derived from an MJCF
            (:func:`reach_jax.humanoid.from_mjcf`), the file and the names of its
            parts (a hashable :class:`reach_jax.humanoid.MjcfSource`), static;
            ``None`` for the paper's model.
    """

    d12: jax.Array
    lb: jax.Array
    theta01: jax.Array
    theta_min: jax.Array
    theta_max: jax.Array
    arm: ArmChain
    m_total: jax.Array
    m_upper: jax.Array
    m_arm: jax.Array
    name: str = dataclasses.field(metadata=dict(static=True), default="humanoid")
    source: object = dataclasses.field(metadata=dict(static=True), default=None)

    def d12_signed(self, hand: Hand) -> jax.Array:
        """Signed lateral offset of ``hand``'s shoulder: -d12 right, +d12 left (metres)."""
        return -self.d12 if check_hand(hand) == "right" else self.d12

    def arm_for(self, hand: Hand) -> ArmChain:
        """The arm chain of ``hand`` (the right chain, or its mirror image)."""
        return self.arm if check_hand(hand) == "right" else self.arm.mirrored()

    def astype(self, dtype) -> HumanoidModel:
        """All float leaves cast to ``dtype`` (float32 or float64)."""
        return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), self)

    def fingerprint(self) -> str:
        """A short hash of every parameter, used to key on-disk caches."""
        h = hashlib.sha256(self.name.encode())
        for leaf in jax.tree_util.tree_leaves(self):
            h.update(np.asarray(leaf, np.float64).tobytes())
        h.update(repr(self.arm.names).encode())
        if self.source is not None:  # names and the file's name, not the machine's path to it
            h.update(
                repr(
                    dataclasses.replace(self.source, path=self.source.path.replace("\\", "/").rsplit("/", 1)[-1])
                ).encode()
            )
        return h.hexdigest()[:16]

    def validate(self) -> HumanoidModel:
        """Raise :class:`InvalidParameterError` on impossible parameters; return self."""
        checks = {
            "d12 must be > 0": float(self.d12) > 0,
            "lb must be > 0": float(self.lb) > 0,
            "theta01 must be > 0": float(self.theta01) > 0,
            "theta_min must be < theta_max": bool(np.all(np.asarray(self.theta_min) < np.asarray(self.theta_max))),
            "theta_min/theta_max must have shape (3,)": np.shape(self.theta_min) == (3,) == np.shape(self.theta_max),
            "arm must have 7 joints": np.shape(self.arm.axes) == (7, 3) and np.shape(self.arm.offsets) == (8, 3),
            "arm q_min must be < q_max": bool(np.all(np.asarray(self.arm.q_min) < np.asarray(self.arm.q_max))),
            "masses must be > 0": min(float(self.m_total), float(self.m_upper), float(self.m_arm)) > 0,
        }
        bad = [msg for msg, ok in checks.items() if not ok]
        if bad:
            raise InvalidParameterError(f"invalid HumanoidModel {self.name!r}: " + "; ".join(bad))
        return self


def drc_hubo() -> HumanoidModel:
    """DRC-Hubo-like defaults: estimates from the public DRC-Hubo description files (2014 URDF).

    Every value and its source: docs/derivations.md#drc-hubo-default-parameters.

    Arm: shoulder pitch (y), roll (x), yaw (z); elbow pitch (y) with a 0.03 m
    forward offset; wrist yaw (z), pitch (y); hand roll (x). Upper arm 0.300 m,
    forearm 0.314 m, wrist to palm 0.127 m: 0.741 m straight reach. At q = 0 the
    arm hangs straight down (-z). Right-arm joint limits from the table.

    Pelvis bounds: θ1 ∈ [-0.52, 0.03] m (knees at their limit put the hip about
    0.28 m above the floor), pitch θ2 ∈ [-1.2, 1.2] rad, yaw θ3 ∈ [-1.5, 1.5] rad.
    The pitch and yaw bounds are estimates for a waist and hips of this size.
    """
    axes = np.array([[0, 1, 0], [1, 0, 0], [0, 0, 1], [0, 1, 0], [0, 0, 1], [0, 1, 0], [1, 0, 0]], dtype=np.float64)
    offsets = np.array(
        [
            [0.0, 0.0, 0.0],  # shoulder point -> shoulder pitch
            [0.0, 0.0, 0.0],  # pitch -> roll (intersecting axes)
            [0.0, 0.0, 0.0],  # roll -> yaw
            [0.03, 0.0, -0.300],  # shoulder -> elbow (0.03 m forward offset)
            [-0.03, 0.0, -0.314],  # elbow -> wrist yaw
            [0.0, 0.0, 0.0],  # wrist yaw -> wrist pitch
            [0.0, 0.0, 0.0],  # wrist pitch -> hand roll
            [0.0, 0.0, -0.127],  # hand roll -> palm
        ]
    )
    limits = np.array(
        [[-3.81, 3.73], [-3.14, 0.63], [-2.92, 2.88], [-2.32, 0.69], [-2.76, 2.86], [-3.29, 2.11], [-2.69, 2.71]]
    )
    arm = ArmChain(
        axes=jnp.asarray(axes),
        offsets=jnp.asarray(offsets),
        q_min=jnp.asarray(limits[:, 0]),
        q_max=jnp.asarray(limits[:, 1]),
        names=(
            "shoulder_pitch",
            "shoulder_roll",
            "shoulder_yaw",
            "elbow_pitch",
            "wrist_yaw",
            "wrist_pitch",
            "hand_roll",
        ),
    )
    f = jnp.asarray
    return HumanoidModel(
        d12=f(0.2295),
        lb=f(0.372),
        theta01=f(0.797),
        theta_min=f(np.array([-0.52, -1.2, -1.5])),
        theta_max=f(np.array([0.03, 1.2, 1.5])),
        arm=arm,
        m_total=f(58.2),
        m_upper=f(33.3),
        m_arm=f(7.7),
        name="drc_hubo",
    )
