"""Everything the whole-body posture and the simulation need to know about one MJCF humanoid.

A :class:`Rig` is built once, eagerly, with C MuJoCo at the reference pose:
addresses of the joints, the reference poses of the feet and the torso in
the frame F of eq. 2.4, the support polygon, the arm chains' zero offsets.
It holds numpy arrays and the ``mujoco.MjModel``; jitted code closes over
it (see :func:`reach_jax.humanoid.whole_body.whole_body_posture`).
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from reach_jax.errors import InvalidParameterError
from reach_jax.humanoid.adapter import MjcfSource, arm_chain, kinematics_at, name_id, reference_frame, reference_qpos
from reach_jax.robot import HumanoidModel


def convex_hull(points: np.ndarray) -> np.ndarray:
    """(K, 2) counter-clockwise hull of (N, 2) points (Andrew's monotone chain)."""
    pts = sorted(map(tuple, np.round(points, 9)))

    def cross(o, a, b):  # z of (a − o) × (b − o)
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    def half(seq):
        out = []
        for p in seq:
            while len(out) >= 2 and cross(out[-2], out[-1], p) <= 0:
                out.pop()
            out.append(p)
        return out

    lower, upper = half(pts), half(reversed(pts))
    return np.array(lower[:-1] + upper[:-1])


def foot_geoms(m, foot_body: int) -> list[int]:
    """Geoms of the foot's subtree that touch the floor: in a contact pair, or colliding by contype."""
    in_pairs = set(m.pair_geom1.tolist()) | set(m.pair_geom2.tolist())
    bodies = {foot_body} | {b for b in range(m.nbody) if _is_descendant(m, b, foot_body)}
    out = []
    for g in range(m.ngeom):
        if m.geom_bodyid[g] not in bodies:
            continue
        if g in in_pairs or (m.geom_contype[g] and m.geom_conaffinity[g]):
            out.append(g)
    return out


def _is_descendant(m, b: int, root: int) -> bool:
    while b > 0:
        if b == root:
            return True
        b = m.body_parentid[b]
    return False


def _geom_footprint(m, d, g: int) -> np.ndarray:
    """(P, 3) world points bounding geom ``g``'s footprint (box corners, capsule/sphere ends ± radius)."""
    c, R, s = d.geom_xpos[g], d.geom_xmat[g].reshape(3, 3), m.geom_size[g]
    t = int(m.geom_type[g])
    if t == int(mujoco.mjtGeom.mjGEOM_BOX):
        signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)])
        return c + (signs * s) @ R.T
    if t in (int(mujoco.mjtGeom.mjGEOM_CAPSULE), int(mujoco.mjtGeom.mjGEOM_CYLINDER)):
        ends = c + np.array([[0, 0, -s[1]], [0, 0, s[1]]]) @ R.T
        ring = s[0] * np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0]])
        return (ends[:, None, :] + ring[None]).reshape(-1, 3)
    if t == int(mujoco.mjtGeom.mjGEOM_SPHERE):
        return c + s[0] * np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0]])
    raise InvalidParameterError(f"foot geom {m.geom(g).name!r}: type {t} is not a box, capsule or sphere")


@dataclasses.dataclass(frozen=True, eq=False)
class Rig:
    """Static data of one MJCF humanoid at its reference pose (numpy; metres, radians).

    Attributes:
        robot: the simplified model (its ``source`` names the MJCF).
        m: the ``mujoco.MjModel``.
        qpos_home: (nq,) the keyframe pose (arms as in the keyframe).
        origin: (3,) F's origin in the world at the reference pose; the posture
            problem's origin is (origin_x, origin_y, 0).
        root_qadr: qpos address of the root's free joint.
        joint_qadr: (J,) qpos addresses of every hinge joint.
        joint_range: (J, 2) their limits.
        arm_qadr: hand → (7,) qpos addresses of that arm's joints.
        arm_sign, arm_offset: hand → (7,): MJCF angle = sign · q_chain + offset,
            where q_chain is in the convention of ``robot.arm_for(hand)``.
        R_palm0: hand → (3, 3) palm orientation in F at the chain's zero.
        palm_site: hand → site id. foot_sites: (2,) site ids (left, right).
        foot_pos0, foot_R0: (2, 3), (2, 3, 3) feet poses at the reference.
        torso_body: body id; torso_pos_F, torso_R_F: torso pose in F at the reference.
        root_body: body id.
        support: (K, 2) CCW support polygon (world xy) of both feet at the reference.
    """

    robot: HumanoidModel
    m: mujoco.MjModel
    qpos_home: np.ndarray
    origin: np.ndarray
    root_qadr: int
    joint_qadr: np.ndarray
    joint_range: np.ndarray
    arm_qadr: dict
    arm_sign: dict
    arm_offset: dict
    R_palm0: dict
    palm_site: dict
    foot_sites: np.ndarray
    foot_pos0: np.ndarray
    foot_R0: np.ndarray
    torso_body: int
    torso_pos_F: np.ndarray
    torso_R_F: np.ndarray
    root_body: int
    support: np.ndarray

    @property
    def source(self) -> MjcfSource:
        return self.robot.source

    def to_world(self, p: np.ndarray) -> np.ndarray:
        """Posture-frame points (..., 3) to world points (origin on the floor below F)."""
        return np.asarray(p) + np.array([self.origin[0], self.origin[1], 0.0])


_RIGS: dict[str, Rig] = {}


def _build(robot: HumanoidModel) -> Rig:
    source = robot.source
    m = source.load()
    qref = reference_qpos(m, source)
    origin, _ = reference_frame(m, source, qref)
    if source.keyframe is None:
        home = np.array(m.qpos0)
    else:
        home = np.array(m.key(source.keyframe).qpos)
    root = name_id(m, "body", source.root_body)
    root_qadr = int(m.jnt_qposadr[m.body_jntadr[root]])
    hinges = [j for j in range(m.njnt) if int(m.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_HINGE)]
    joint_qadr = np.array([m.jnt_qposadr[j] for j in hinges])
    joint_range = np.array([m.jnt_range[j] if m.jnt_limited[j] else (-np.pi, np.pi) for j in hinges], dtype=np.float64)
    right, *_ = arm_chain(m, source, "right")
    mirrored = np.asarray(robot.arm_for("left").axes, np.float64)
    arm_qadr, arm_sign, arm_offset, R_palm0, palm_site = {}, {}, {}, {}, {}
    for hand in ("right", "left"):
        chain, _, offset, R0 = arm_chain(m, source, hand)
        arm_qadr[hand] = np.array([m.jnt_qposadr[name_id(m, "joint", j)] for j in source.arm(hand)])
        ref_axes = np.asarray(right.axes if hand == "right" else mirrored, np.float64)
        arm_sign[hand] = np.sign(np.sum(np.asarray(chain.axes, np.float64) * ref_axes, axis=1))
        arm_offset[hand] = offset
        R_palm0[hand] = R0
        palm_site[hand] = name_id(m, "site", source.palm_site(hand))
    # feet and torso at the keyframe pose with waist zero (the pose the sequence starts from)
    q0 = home.copy()
    for name in source.waist:
        q0[m.jnt_qposadr[name_id(m, "joint", name)]] = 0.0
    q0[root_qadr + 3 : root_qadr + 7] = (1.0, 0.0, 0.0, 0.0)
    d = kinematics_at(m, q0)
    foot_sites = np.array([name_id(m, "site", f) for f in source.feet])
    torso = name_id(m, "body", source.torso_body)
    pts = []
    for s in foot_sites:
        for g in foot_geoms(m, m.site_bodyid[s]):
            pts.append(_geom_footprint(m, d, g))
    if not pts:
        raise InvalidParameterError(f"no floor-contact geoms found on the feet {source.feet}")
    support = convex_hull(np.concatenate(pts)[:, :2])
    return Rig(
        robot=robot,
        m=m,
        qpos_home=q0,
        origin=origin,
        root_qadr=root_qadr,
        joint_qadr=joint_qadr,
        joint_range=joint_range,
        arm_qadr=arm_qadr,
        arm_sign=arm_sign,
        arm_offset=arm_offset,
        R_palm0=R_palm0,
        palm_site=palm_site,
        foot_sites=foot_sites,
        foot_pos0=d.site_xpos[foot_sites].copy(),
        foot_R0=d.site_xmat[foot_sites].reshape(-1, 3, 3).copy(),
        torso_body=torso,
        torso_pos_F=d.xpos[torso] - origin,
        torso_R_F=d.xmat[torso].reshape(3, 3).copy(),
        root_body=root,
        support=support,
    )


def rig(robot: HumanoidModel) -> Rig:
    """The :class:`Rig` of a model derived from an MJCF (cached per model)."""
    if robot.source is None:
        raise InvalidParameterError(
            f"robot {robot.name!r} has no MJCF source: use reach_jax.humanoid.g1(), apollo() or from_mjcf()"
        )
    key = robot.fingerprint()
    if key not in _RIGS:
        _RIGS[key] = _build(robot)
    return _RIGS[key]
