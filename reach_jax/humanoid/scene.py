"""The obstacle-removal scene (paper §4.1): the robot, a box on the floor, foot force/torque sensors.

Built from the robot's MJCF with ``mujoco.MjSpec``:

- contact pairs are kept only between the feet and the floor (MJX implements
  neither cylinder–box nor cylinder–mesh; self-collisions are not needed);
- a box ``obstacle`` with a free joint and a box–floor pair is added;
- force and torque sensors on both sole sites, read by eq. 3.3;
- the leg servos are made stiff: the paper's controller assumes a stiff
  position-controlled robot on a compliant joint (K > m g l, eq. 3.1). The
  stock G1 scene's ankle servos (20 N·m/rad each, 40 together, against
  m g l ≈ 220 N·m/rad) cannot hold its weight: from its home keyframe it
  falls within a second (C MuJoCo, measured). ``leg_kp`` and ``ankle_kp``
  override the gains of the leg actuators (hips, knees; ankles).
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from reach_jax.humanoid.adapter import name_id
from reach_jax.humanoid.rig import Rig, foot_geoms


@dataclasses.dataclass(frozen=True)
class SceneOptions:
    """Static settings of the removal scene.

    Attributes:
        box_half: box half sizes (m); its top is the grip point.
        box_mass: the box mass in the model (kg); lanes override it.
        leg_kp, leg_kv: hip and knee servo gains (N·m/rad, N·m·s/rad).
        ankle_kp, ankle_kv: ankle pitch and roll servo gains.
        servo_kp, servo_kv: every other servo's gains (at least; waist, arms):
            the stock waist servos (20 N·m/rad) let a bowing torso sag.
        friction: box and feet sliding friction.
    """

    box_half: tuple[float, float, float] = (0.08, 0.08, 0.2)
    box_mass: float = 3.0
    leg_kp: float = 1000.0
    leg_kv: float = 10.0
    ankle_kp: float = 1000.0
    ankle_kv: float = 10.0
    servo_kp: float = 500.0
    servo_kv: float = 6.0
    friction: float = 1.0


def default_box_half(rg: Rig) -> tuple[float, float, float]:
    """A box whose top is at 60 % of the standing hip height (m): reachable by a bow."""
    h = round(0.6 * float(rg.robot.theta01), 2)
    return (0.08, 0.08, h / 2)


def _leg_joints(m, rg: Rig) -> tuple[set[int], set[int]]:
    """(hip and knee joints, ankle joints) of both legs, as joint ids."""
    src = rg.source
    ankles = {name_id(m, "joint", j) for j in (*src.ankle_pitch, *src.ankle_roll)}
    legs = set()
    for hip in src.hip_pitch:  # every hinge between the root and the ankle pitch, both legs
        b = m.jnt_bodyid[name_id(m, "joint", hip)]
        while m.body_parentid[b] != rg.root_body:
            b = m.body_parentid[b]
        for j in range(m.njnt):
            jb = m.jnt_bodyid[j]
            while jb > 0 and jb != b:
                jb = m.body_parentid[jb]
            if jb == b and j not in ankles:
                legs.add(j)
    return legs, ankles


def removal_model(rg: Rig, options: SceneOptions = SceneOptions()) -> mujoco.MjModel:
    """The scene's ``mujoco.MjModel`` (see the module docstring)."""
    spec = rg.source.spec()
    m0 = rg.m
    feet = {m0.geom(g).name for s in rg.foot_sites for g in foot_geoms(m0, m0.site_bodyid[s])}
    planes = [m0.geom(g).name for g in range(m0.ngeom) if m0.geom_bodyid[g] == 0 and m0.geom_type[g] == 0]
    if not planes:
        raise ValueError("the scene has no floor plane")
    floor = planes[0]
    keep = []
    for p in spec.pairs:
        names = {p.geomname1, p.geomname2}
        if floor in names and names - {floor} <= feet and len(names) == 2:
            keep.append(((names - {floor}).pop(), p.name, list(p.solref), p.condim))
    if not keep:
        raise ValueError("no foot-floor contact pair found in the scene")
    while spec.pairs:  # MjSpec pair handles shift on delete: remove all, re-add the ones kept
        spec.delete(spec.pairs[0])
    fr = [options.friction, options.friction, 0.005, 1e-4, 1e-4]
    for geom, name, solref, condim in keep:
        spec.add_pair(name=name, geomname1=floor, geomname2=geom, condim=condim, solref=solref, friction=fr)
    for g in spec.geoms:  # contacts only through the explicit pairs
        g.contype, g.conaffinity = 0, 0
    box = spec.worldbody.add_body(name="obstacle", pos=[0.5, 0.0, options.box_half[2]])
    box.add_freejoint(name="obstacle")
    box.add_geom(
        name="obstacle",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=list(options.box_half),
        mass=options.box_mass,
        rgba=[0.8, 0.45, 0.1, 1.0],
    )
    box.add_site(name="obstacle_grip", pos=[0.0, 0.0, options.box_half[2]])
    spec.add_pair(name="obstacle_floor", geomname1=floor, geomname2="obstacle", condim=3, friction=fr)
    for side, site in zip(("left", "right"), rg.source.feet):
        spec.add_sensor(
            name=f"{side}_foot_force",
            type=mujoco.mjtSensor.mjSENS_FORCE,
            objtype=mujoco.mjtObj.mjOBJ_SITE,
            objname=site,
        )
        spec.add_sensor(
            name=f"{side}_foot_torque",
            type=mujoco.mjtSensor.mjSENS_TORQUE,
            objtype=mujoco.mjtObj.mjOBJ_SITE,
            objname=site,
        )
    m = spec.compile()
    legs, ankles = _leg_joints(m, rg)
    for a in range(m.nu):
        j = m.actuator_trnid[a, 0]
        if j in ankles:
            kp, kv = options.ankle_kp, options.ankle_kv
        elif j in legs:
            kp, kv = options.leg_kp, options.leg_kv
        else:
            kp, kv = max(options.servo_kp, float(m.actuator_gainprm[a, 0])), options.servo_kv
        m.actuator_gainprm[a, 0] = kp
        m.actuator_biasprm[a, 1] = -kp
        m.actuator_biasprm[a, 2] = -kv
    return m


def box_home(m: mujoco.MjModel, at_world: np.ndarray, half_z: float) -> np.ndarray:
    """(7,) the box's free-joint qpos at world floor point ``at_world`` (x, y)."""
    return np.array([at_world[0], at_world[1], half_z, 1.0, 0.0, 0.0, 0.0])
