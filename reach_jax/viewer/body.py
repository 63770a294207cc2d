"""A Menagerie humanoid's own meshes for the viewer, posed by the whole-body posture (C MuJoCo kinematics).

The posture query of a Menagerie robot (:func:`reach_jax.humanoid.g1`, :func:`~reach_jax.humanoid.apollo`)
selects the simplified model's pelvis tasks and arm angles; :func:`reach_jax.humanoid.whole_body.whole_body_posture`
turns them into a full ``qpos``, and :class:`MeshBody` gives each visual mesh's pose for it. Everything is in
the posture frame (the simplified model's, origin on the floor below the pelvis), as the targets are.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np


@dataclasses.dataclass(frozen=True)
class Mesh:
    """One visual mesh: its geom's name, vertices (V, 3) m and faces (F, 3) in the geom's frame, RGB 0–255."""

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    rgb: tuple


class MeshBody:
    """The visual meshes of ``robot``'s MJCF and their poses for a whole-body ``qpos``."""

    def __init__(self, robot):
        from reach_jax.humanoid.rig import rig

        self.robot = robot
        self.rig = rig(robot)
        m = self.rig.m
        self._d = mujoco.MjData(m)
        self.shift = np.array([self.rig.origin[0], self.rig.origin[1], 0.0])  # world -> posture frame
        visual = (m.geom_type == mujoco.mjtGeom.mjGEOM_MESH) & (m.geom_contype == 0) & (m.geom_conaffinity == 0)
        self.geoms = np.nonzero(visual)[0]

    def meshes(self) -> list[Mesh]:
        """The visual meshes, in the order of :meth:`pose`."""
        m = self.rig.m
        out = []
        for g in self.geoms:
            k = int(m.geom_dataid[g])
            v0, nv = int(m.mesh_vertadr[k]), int(m.mesh_vertnum[k])
            f0, nf = int(m.mesh_faceadr[k]), int(m.mesh_facenum[k])
            mat = int(m.geom_matid[g])
            rgba = m.mat_rgba[mat] if mat >= 0 else m.geom_rgba[g]
            name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, int(g)) or f"geom{int(g)}"
            out.append(Mesh(name, np.array(m.mesh_vert[v0 : v0 + nv], np.float32),
                            np.array(m.mesh_face[f0 : f0 + nf], np.uint32),
                            tuple(int(round(255 * c)) for c in rgba[:3])))  # fmt: skip
        return out

    def _kinematics(self, qpos) -> mujoco.MjData:
        d = self._d
        d.qpos[:] = np.asarray(qpos, np.float64)
        mujoco.mj_kinematics(self.rig.m, d)
        return d

    def pose(self, qpos) -> tuple[np.ndarray, np.ndarray]:
        """(positions (G, 3) m, orientations (G, 4) wxyz) of the visual meshes for ``qpos`` (nq,)."""
        d = self._kinematics(qpos)
        pos = d.geom_xpos[self.geoms] - self.shift
        quat = np.empty((self.geoms.size, 4))
        for i, g in enumerate(self.geoms):
            mujoco.mju_mat2Quat(quat[i], d.geom_xmat[g])
        return pos, quat

    def site(self, qpos, hand: str) -> np.ndarray:
        """The palm site of ``hand`` (3,) in the posture frame for ``qpos`` (C MuJoCo, not the solver's FK)."""
        return self._kinematics(qpos).site_xpos[self.rig.palm_site[hand]] - self.shift

    def support(self) -> np.ndarray:
        """(K, 2) the support polygon of both feet at the reference pose, posture frame (m, counter-clockwise)."""
        return np.asarray(self.rig.support, np.float64) - self.shift[:2]

    def home(self) -> np.ndarray:
        """The keyframe ``qpos`` (the standing posture drawn when there is no valid one)."""
        return np.array(self.rig.qpos_home, np.float64)

    def posture(self, theta, q_arm, target, hand: str) -> np.ndarray:
        """The whole-body ``qpos`` (nq,) for one selected posture (:func:`whole_body_posture`, compiled once)."""
        from reach_jax.humanoid.whole_body import whole_body_posture

        f = lambda x: np.asarray(x, np.float32)[None]  # noqa: E731
        post = whole_body_posture(self.robot, f(theta), f(q_arm), f(target), hand)
        return np.asarray(post.qpos[0], np.float64)
