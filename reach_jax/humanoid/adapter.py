"""From an MJCF humanoid to the simplified model of the paper's Fig. 2.

:func:`from_mjcf` reads a MuJoCo model at a reference pose (a keyframe with
the torso upright, waist and arm joints at zero) and derives, with MuJoCo's
own kinematics (``mj_kinematics``):

- the frame F of eq. 2.4: origin at the midpoint of the two hip-pitch joint
  anchors, axes the world's at the reference pose. θ01 is its height above
  the floor; the posture problem's origin is the floor point below it.
- d12, lb: the right shoulder's first joint anchor in F is (x, −d12, lb); its
  small forward offset x goes into the arm chain's first offset, so the
  shoulder point P of eq. 2.6 is exactly F·(0, −d12, lb).
- the right arm as a product-of-exponentials chain: joint anchors and axes
  in F with the arm straight (the elbow re-zeroed where the MJCF's zero is
  bent, :func:`straight_elbow`), the palm site as the end point. The chain's
  palm rotation is relative to the palm site's orientation there (so the
  reach table's hand orientations are too).
- bounds on Θ from the joint limits and the leg geometry (below), masses
  from the body masses.

θ1 bounds: squats of the right leg with the hip-pitch anchor above the ankle's
and the sole flat, the hip-pitch and ankle-pitch angles solved on MuJoCo's
kinematics for knee angles across the knee's range (:func:`_leg_bounds`).
θ1 spans the lowest hip height of such a squat within the joint ranges to the
highest, less margins. θ2 and θ3 bounds are the hip-pitch/waist-pitch and waist-yaw limits
intersected with ``pitch_limits`` and ``yaw_limits`` (the COM, not the
joints, limits how far a real humanoid can lean; the whole-body posture
reports the COM margin it gets).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from reach_jax.errors import InvalidParameterError, UnknownNameError
from reach_jax.robot import ArmChain, HumanoidModel


@dataclasses.dataclass(frozen=True)
class MjcfSource:
    """The names that tie a :class:`HumanoidModel` to its MJCF (static, hashable).

    Attributes:
        path: the MJCF file (a scene with a floor, ideally MJX-ready).
        keyframe: reference keyframe name (torso upright); ``None``: ``qpos0``.
        root_body: the floating-base body (pelvis).
        torso_body: the body the shoulders hang from.
        hip_pitch: (left, right) hip-pitch joint names.
        knee: (left, right) knee joint names.
        ankle_pitch: (left, right) ankle-pitch joint names.
        ankle_roll: (left, right) ankle-roll joint names (the balance
            controller's lateral plane).
        feet: (left, right) sole site names (on the sole, below the ankle).
        arm_right, arm_left: the 7 arm joint names, shoulder to wrist.
        palm: (right, left) palm site names: the point that reaches the target.
        waist: joint names zeroed at the reference pose (waist yaw/roll/pitch).
        hip_roll: (left, right) hip-roll joint names: the balance controller's lateral
            lean moves them opposite to the ankle rolls (the legs' parallelogram); empty:
            the ankle rolls alone.
        extra_sites: ``(site, body, (x, y, z))`` sites added on load, for
            models without a palm site (position in the body's frame, metres).
    """

    path: str
    keyframe: str | None
    root_body: str
    torso_body: str
    hip_pitch: tuple[str, str]
    knee: tuple[str, str]
    ankle_pitch: tuple[str, str]
    ankle_roll: tuple[str, str]
    feet: tuple[str, str]
    arm_right: tuple[str, ...]
    arm_left: tuple[str, ...]
    palm: tuple[str, str]
    waist: tuple[str, ...] = ()
    hip_roll: tuple[str, ...] = ()
    extra_sites: tuple[tuple[str, str, tuple[float, float, float]], ...] = ()

    def arm(self, hand: str) -> tuple[str, ...]:
        """The 7 joint names of ``hand``'s arm."""
        return self.arm_right if hand == "right" else self.arm_left

    def palm_site(self, hand: str) -> str:
        """The palm site of ``hand``."""
        return self.palm[0] if hand == "right" else self.palm[1]

    def load(self):
        """The ``mujoco.MjModel`` of :attr:`path`, with :attr:`extra_sites` added."""
        return self.spec().compile()

    def spec(self):
        """The ``mujoco.MjSpec`` of :attr:`path`, with :attr:`extra_sites` added (to edit before compiling)."""
        import mujoco

        spec = mujoco.MjSpec.from_file(self.path)
        for site, body, pos in self.extra_sites:
            b = spec.body(body)
            if b is None:
                raise UnknownNameError(f"the MJCF has no body named {body!r} (for site {site!r})")
            b.add_site(name=site, pos=list(pos), size=[0.01, 0.01, 0.01])
        return spec


def name_id(m, kind: str, name: str) -> int:
    """The id of the ``kind`` ("joint", "body" or "site") called ``name`` in the MjModel ``m``.

    Raises :class:`~reach_jax.errors.UnknownNameError` when the MJCF has none: every name of a humanoid's
    parts is resolved through here, so a typo in an :class:`MjcfSource` reads the same everywhere.
    """
    import mujoco

    obj = {"joint": mujoco.mjtObj.mjOBJ_JOINT, "body": mujoco.mjtObj.mjOBJ_BODY, "site": mujoco.mjtObj.mjOBJ_SITE}
    i = mujoco.mj_name2id(m, obj[kind], name)
    if i < 0:
        raise UnknownNameError(f"the MJCF has no {kind} named {name!r}")
    return i


def reference_qpos(m, source: MjcfSource) -> np.ndarray:
    """(nq,) the reference pose: the keyframe, root upright at the origin's xy, waist and arms at zero."""
    if source.keyframe is None:
        qpos = np.array(m.qpos0)
    else:
        import mujoco

        k = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, source.keyframe)
        if k < 0:
            raise UnknownNameError(f"the MJCF has no keyframe named {source.keyframe!r}")
        qpos = np.array(m.key_qpos[k])
    root = name_id(m, "body", source.root_body)
    jnt = m.body_jntadr[root]
    if jnt < 0 or m.jnt_type[jnt] != 0:
        raise InvalidParameterError(f"root body {source.root_body!r} has no free joint")
    a = m.jnt_qposadr[jnt]
    qpos[a + 3 : a + 7] = (1.0, 0.0, 0.0, 0.0)
    for name in (*source.waist, *source.arm_right, *source.arm_left):
        qpos[m.jnt_qposadr[name_id(m, "joint", name)]] = 0.0
    return qpos


def kinematics_at(m, qpos):
    """A fresh MjData of ``m`` at ``qpos`` (nq,), with MuJoCo's forward kinematics and COM positions."""
    import mujoco

    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    return d


def reference_frame(m, source: MjcfSource, qpos: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """F at the reference pose: (origin (3,) in the world, its (3,) offset in the root body's frame) in metres."""
    qpos = reference_qpos(m, source) if qpos is None else qpos
    d = kinematics_at(m, qpos)
    hips = [d.xanchor[name_id(m, "joint", j)] for j in source.hip_pitch]
    origin = 0.5 * (hips[0] + hips[1])
    root = name_id(m, "body", source.root_body)
    return origin, d.xmat[root].reshape(3, 3).T @ (origin - d.xpos[root])


def _rotate(axis: np.ndarray, angle: float) -> np.ndarray:
    """(3, 3) rotation by ``angle`` about the unit ``axis`` (Rodrigues)."""
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + np.sin(angle) * k + (1.0 - np.cos(angle)) * (k @ k)


def straight_elbow(anchors: np.ndarray, axes: np.ndarray, palm: np.ndarray, elbow: int = 3) -> float:
    """The elbow angle (rad, from the MJCF's zero) that puts the forearm in line with the upper arm.

    The reach table (eq. 2.3) is built around a straight arm hanging below
    the shoulder, as the paper's arm is at q = 0. Models whose zero pose has
    a bent elbow (G1: 90°) get their chain re-zeroed at this angle.
    """
    a = axes[elbow]
    u = anchors[elbow] - anchors[0]
    f = palm - anchors[elbow]
    u_p, f_p = u - a * (a @ u), f - a * (a @ f)
    return float(np.arctan2(a @ np.cross(f_p, u_p), f_p @ u_p))


def arm_chain(m, source: MjcfSource, hand: str = "right") -> tuple[ArmChain, np.ndarray, np.ndarray, np.ndarray]:
    """The arm of ``hand`` as a chain in F, re-zeroed with a straight elbow.

    Returns:
        ``(chain, first, q_offset, R_palm0)``: the chain; the shoulder's first
        joint anchor in F (metres); (7,) the MJCF joint angles at the chain's
        zero (q_mjcf = q_chain + q_offset, radians; only the elbow is
        non-zero); (3, 3) the palm site's orientation in F at the chain's zero
        (the chain's palm rotation is relative to it).

    Offsets: ``offsets[0]`` is the forward (x) offset of the first joint from
    P = (0, ∓d12, lb), ``offsets[i]`` the anchor-to-anchor vectors, ``offsets[7]``
    the last anchor to the palm site, all at the chain's zero in F.
    """
    qpos = reference_qpos(m, source)
    d = kinematics_at(m, qpos)
    origin, _ = reference_frame(m, source, qpos)
    names = source.arm(hand)
    if len(names) != 7:
        raise InvalidParameterError(f"the {hand} arm needs 7 joints, got {len(names)}: {names}")
    ids = [name_id(m, "joint", j) for j in names]
    for j, i in zip(names, ids):
        if m.jnt_type[i] != 3:
            raise InvalidParameterError(f"arm joint {j!r} is not a hinge")
    anchors = np.stack([d.xanchor[i] - origin for i in ids])
    axes = np.stack([d.xaxis[i] / np.linalg.norm(d.xaxis[i]) for i in ids])
    site = name_id(m, "site", source.palm_site(hand))
    palm = d.site_xpos[site] - origin
    e = straight_elbow(anchors, axes, palm)
    R_e = _rotate(axes[3], e)
    pivot = anchors[3]
    anchors[4:] = pivot + (anchors[4:] - pivot) @ R_e.T
    axes[4:] = axes[4:] @ R_e.T
    palm = pivot + R_e @ (palm - pivot)
    first = anchors[0]
    offsets = np.concatenate([[[first[0], 0.0, 0.0]], np.diff(anchors, axis=0), [palm - anchors[-1]]])
    q_offset = np.zeros(7)
    q_offset[3] = e
    limited = m.jnt_limited[ids].astype(bool)
    rng = np.where(limited[:, None], m.jnt_range[ids], [[-np.pi, np.pi]]) - q_offset[:, None]
    chain = ArmChain(
        axes=jnp.asarray(axes),
        offsets=jnp.asarray(offsets),
        q_min=jnp.asarray(rng[:, 0]),
        q_max=jnp.asarray(rng[:, 1]),
        names=tuple(names),
    )
    return chain, first, q_offset, R_e @ d.site_xmat[site].reshape(3, 3)


def _leg_bounds(m, source: MjcfSource, theta01: float, margin: float, n: int = 241) -> tuple[float, float]:
    """θ1 range (m): the hip heights of flat-footed squats of the right leg within its joint ranges (module
    docstring), less ``margin`` at both ends.

    For ``n`` knee angles over the knee's range (outwards from the reference angle both ways), Gauss–Newton
    on MuJoCo's kinematics (the root held at the reference pose, finite-difference Jacobian, warm-started
    along the sweep) finds the hip-pitch and
    ankle-pitch angles that put the ankle's anchor below the hip's and keep the sole as flat as at the
    reference pose; the squat counts where both angles are within their ranges. The geometry is MuJoCo's
    own, so offset or tilted joint axes (Apollo's) and a knee whose zero is not straight (the G1's) are
    taken as they are.
    """
    import mujoco

    q_ref = reference_qpos(m, source)
    d = mujoco.MjData(m)
    ids = [name_id(m, "joint", j[1]) for j in (source.hip_pitch, source.knee, source.ankle_pitch)]
    adr = [int(m.jnt_qposadr[i]) for i in ids]
    sole = name_id(m, "site", source.feet[1])
    d.qpos[:] = q_ref
    mujoco.mj_kinematics(m, d)
    flat = d.site_xmat[sole].reshape(3, 3)[:, 2].copy()

    def at(x):
        d.qpos[:] = q_ref
        d.qpos[adr] = x
        mujoco.mj_kinematics(m, d)
        hip, ankle = d.xanchor[ids[0]], d.xanchor[ids[2]]
        z = d.site_xmat[sole].reshape(3, 3)[:, 2]
        return np.array([ankle[0] - hip[0], z[0] - flat[0]]), float(hip[2] - d.site_xpos[sole][2])

    def rng(i):
        return m.jnt_range[i] if m.jnt_limited[i] else np.array([-np.pi, np.pi])

    k_lo, k_hi = rng(ids[1])
    k_ref = float(np.clip(q_ref[adr[1]], k_lo, k_hi))
    heights = []
    # outwards from the reference knee angle to either end of its range, each way warm-started at the reference
    m_hi = max(2, int(round(n * (k_hi - k_ref) / max(k_hi - k_lo, 1e-9))))
    sweeps = [np.linspace(k_ref, k_hi, m_hi), np.linspace(k_ref, k_lo, max(2, n - m_hi))]
    for k in (k for sweep in sweeps for k in sweep):
        if k == k_ref:
            ha = np.array([q_ref[adr[0]], q_ref[adr[2]]], np.float64)
        for _ in range(20):
            r, h = at([ha[0], k, ha[1]])
            if np.max(np.abs(r)) < 1e-10:
                break
            J = np.empty((2, 2))
            for c in range(2):
                e = np.zeros(2)
                e[c] = 1e-6
                J[:, c] = (at([ha[0] + e[0], k, ha[1] + e[1]])[0] - r) / 1e-6
            ha = ha - np.linalg.lstsq(J, r, rcond=None)[0]
        r, h = at([ha[0], k, ha[1]])
        inside = all(rng(i)[0] <= v <= rng(i)[1] for v, i in zip((ha[0], ha[1]), (ids[0], ids[2])))
        if np.max(np.abs(r)) < 1e-8 and inside:
            heights.append(h)
    if not heights:
        raise InvalidParameterError(f"{source.path!r}: no flat-footed squat of the right leg within its joint ranges")
    return float(min(heights) - theta01 + margin), float(max(heights) - theta01 - margin)


def _joint_range(m, name: str | None, default: tuple[float, float]) -> tuple[float, float]:
    if name is None:
        return default
    i = name_id(m, "joint", name)
    return tuple(m.jnt_range[i]) if m.jnt_limited[i] else default


SQUAT_DEPTH = 0.12
"""The share of the flat-footed squat's height range (from the top) that θ1 may use by default.

The squat keeps the hip above the ankle. A posture that also pitches the torso needs the hips further
back over the feet for its COM, which the ankle's range does not allow deep in the squat: the simplified
model's box of Θ bounds is not the whole body's feasible set: deeper than 12 % the whole-body IK left a
foot off the floor on pitched G1 postures (figures: benchmarks/RESULTS.md, "Why the defaults").
Pass ``squat_depth`` (and narrower ``pitch_limits``) for deeper crouches."""


def from_mjcf(
    source: MjcfSource,
    *,
    name: str | None = None,
    pitch_limits: tuple[float, float] = (-0.3, 0.9),
    yaw_limits: tuple[float, float] = (-1.5, 1.5),
    waist_yaw: str | None = None,
    height_margin: float = 0.03,
    squat_depth: float = SQUAT_DEPTH,
) -> HumanoidModel:
    """The simplified model (paper Fig. 2) of an MJCF humanoid, derived with MuJoCo's kinematics.

    Args:
        source: the MJCF file and the names of its parts (:class:`MjcfSource`).
        name: the model's label (default: the file's stem).
        pitch_limits: θ2 range (rad) a user accepts; intersected with nothing
            else (the hips reach far beyond what the COM allows).
        yaw_limits: θ3 range (rad), intersected with ``waist_yaw``'s range.
        waist_yaw: the waist-yaw joint, whose range bounds θ3 (``None``: no joint bound).
        height_margin: kept from the straight-knee and deepest-squat heights (m).
        squat_depth: the share of that height range θ1 may use, from the top (:data:`SQUAT_DEPTH`).

    Returns:
        A validated :class:`HumanoidModel` whose ``source`` is ``source``.
    """
    if not 0.0 < squat_depth <= 1.0:  # above 1 the bound would lie below the deepest flat-footed squat found
        raise InvalidParameterError(f"squat_depth must be in (0, 1], got {squat_depth!r}")
    path = Path(source.path)
    if not path.is_file():
        raise InvalidParameterError(f"no MJCF file at {source.path!r}")
    m = source.load()
    origin, _ = reference_frame(m, source)
    theta01 = float(origin[2])
    arm, first, _, _ = arm_chain(m, source, "right")
    d12, lb = float(-first[1]), float(first[2])
    if d12 <= 0:
        raise InvalidParameterError(f"the right shoulder is not on the right (y = {first[1]:.3f} m): check arm_right")
    lo1, hi1 = _leg_bounds(m, source, theta01, height_margin)
    lo1 = hi1 - squat_depth * (hi1 - lo1)
    wy = _joint_range(m, waist_yaw, yaw_limits)
    theta_min = np.array([lo1, pitch_limits[0], max(yaw_limits[0], wy[0])])
    theta_max = np.array([hi1, pitch_limits[1], min(yaw_limits[1], wy[1])])
    root = name_id(m, "body", source.root_body)
    m_total = float(m.body_subtreemass[root])
    legs = 0.0
    for j in source.hip_pitch:  # the leg's first body: the root's child on the path to the hip joint
        b = m.jnt_bodyid[name_id(m, "joint", j)]
        while m.body_parentid[b] != root:
            b = m.body_parentid[b]
        legs += float(m.body_subtreemass[b])
    arm_root = m.jnt_bodyid[name_id(m, "joint", source.arm_right[0])]
    f = jnp.asarray
    return HumanoidModel(
        d12=f(d12),
        lb=f(lb),
        theta01=f(theta01),
        theta_min=f(theta_min),
        theta_max=f(theta_max),
        arm=arm,
        m_total=f(m_total),
        m_upper=f(m_total - legs),
        m_arm=f(float(m.body_subtreemass[arm_root])),
        name=name or path.stem,
        source=source,
    ).validate()
