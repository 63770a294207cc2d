"""The removal scene of one robot and hand: its MuJoCo model, the indices the rollout reads, and the
plant the balance controller is designed on (the ZMP response identified by step responses, eq. 3.4).

:func:`make_sim` builds it once (C MuJoCo, numpy); everything else of the removal reads it.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from reach_jax._util import mjx as _mjx
from reach_jax.humanoid.adapter import name_id
from reach_jax.humanoid.identify import Lean, PlaneFit, identify, lean
from reach_jax.humanoid.rig import Rig, rig
from reach_jax.humanoid.scene import SceneOptions, default_box_half, removal_model
from reach_jax.robot import HumanoidModel

PLACES = ("search", "fixed")
"""The names of :attr:`RemovalOptions.place`, the default first."""


@dataclasses.dataclass(frozen=True)
class RemovalOptions:
    """Static settings of the sequence.

    Attributes:
        segment: seconds per motion segment between keys (7 segments + settle).
        settle: seconds standing before the reach.
        lift, aside: lift height and sideways carry (m).
        place: where the box is set down (:data:`PLACES`): "search" (default: chosen per box by the posture
            query among offsets that clear the path, :func:`~reach_jax.humanoid.keys.choose_place`; figures in
            benchmarks/RESULTS.md) or "fixed" (``aside`` to the hand's side).
        grip_k, grip_c: grasp spring (N/m) and damper (N·s/m).
        mm_des: desired manipulability of the key postures (eq. 2.1); None: 70 % of the table's best.
        u_max: bound on the controller's COM shift (m).
        foot_tol: largest sole lift or slip that still counts as a success (m).
        crouch: how far below the robot's highest stance (θ1's upper bound) the key postures may lower the
            pelvis (m); None: the robot's own θ1 range. The controller, the feedforward and the tests of the
            sequence were tuned with the adapter's earlier θ1 range, 15 mm wide (the G1 preset's is now 16 mm,
            :data:`~reach_jax.humanoid.adapter.SQUAT_DEPTH`); with the whole flat-footed squat range (14 cm) the
            key postures crouched to the bound, and the 3 kg test box slipped the feet 2–3 cm (issue 20).
    """

    segment: float = 1.5
    settle: float = 0.4
    lift: float = 0.12
    aside: float = 0.25
    grip_k: float = 1500.0
    grip_c: float = 40.0
    mm_des: float | None = None
    u_max: float = 0.04
    foot_tol: float = 0.01
    crouch: float | None = 0.015
    place: str = "search"

    def __post_init__(self):
        if self.place not in PLACES:
            from reach_jax.errors import UnknownNameError

            raise UnknownNameError(f"RemovalOptions.place: {self.place!r} is not one of {PLACES}")
        if self.crouch is not None and not self.crouch > 0:
            from reach_jax.errors import InvalidParameterError

            raise InvalidParameterError(f"RemovalOptions.crouch: expected None or > 0 m, got {self.crouch!r}")

    @property
    def duration(self) -> float:
        return self.settle + 7 * self.segment


@dataclasses.dataclass(frozen=True, eq=False)
class RemovalSim:
    """The scene and what the rollout needs about it (numpy; built once).

    ``lean`` maps the controller's COM reference to set point offsets; ``fits`` is the
    (sagittal, lateral) ZMP response identified on the standing robot (:mod:`.identify`),
    the plant the controller is designed on.
    """

    rig: Rig
    m: mujoco.MjModel
    scene: SceneOptions
    options: RemovalOptions
    box_body: int
    box_qadr: int
    grip_site: int
    hand_body: int
    hand: str
    act_qadr: np.ndarray
    pitch_act: np.ndarray
    roll_act: np.ndarray
    sensor_adr: np.ndarray
    l: float
    lean: Lean
    fits: tuple[PlaneFit, PlaneFit]

    @property
    def dt(self) -> float:
        return float(self.m.opt.timestep)

    @property
    def n_steps(self) -> int:
        return int(round(self.options.duration / self.dt))


def make_sim(
    robot: HumanoidModel,
    hand: str = "right",
    options: RemovalOptions = RemovalOptions(),
    scene: SceneOptions | None = None,
) -> RemovalSim:
    """Build the removal scene for ``robot`` and the controller's plant model (eq. 3.1 per plane)."""
    rg = rig(robot)
    scene = scene or SceneOptions(box_half=default_box_half(rg))
    m = removal_model(rg, scene)
    src = rg.source
    box = name_id(m, "body", "obstacle")
    act_j = m.actuator_trnid[:, 0]
    act_qadr = m.jnt_qposadr[act_j]
    pitch = np.array([int(np.flatnonzero(act_j == name_id(m, "joint", j))[0]) for j in src.ankle_pitch])
    roll = np.array([int(np.flatnonzero(act_j == name_id(m, "joint", j))[0]) for j in src.ankle_roll])
    sens = []
    for side in ("left", "right"):
        for kind in ("force", "torque"):
            sens.append(m.sensor_adr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, f"{side}_foot_{kind}")])
    hip_roll = np.array([int(np.flatnonzero(act_j == name_id(m, "joint", j))[0]) for j in src.hip_roll], int)
    d = mujoco.MjData(m)
    qpos0 = np.concatenate([rg.qpos_home, [9.0, 9.0, scene.box_half[2], 1, 0, 0, 0]])
    d.qpos[:] = qpos0
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    ankle_z = float(np.mean([d.xanchor[name_id(m, "joint", j)][2] for j in src.ankle_pitch]))
    l = float(d.subtree_com[rg.root_body][2] - ankle_z)
    lean_ = lean(m, d, pitch, roll, hip_roll, l)
    mass = float(robot.m_total) + scene.box_mass
    fits = identify(m, qpos0, qpos0[act_qadr], lean_, np.array(sens), rg.foot_sites, mass)
    return RemovalSim(
        rig=rg,
        m=m,
        scene=scene,
        options=options,
        box_body=box,
        box_qadr=int(m.jnt_qposadr[m.body_jntadr[box]]),
        grip_site=name_id(m, "site", "obstacle_grip"),
        hand_body=int(m.site_bodyid[rg.palm_site[hand]]),
        hand=hand,
        act_qadr=act_qadr,
        pitch_act=pitch,
        roll_act=roll,
        sensor_adr=np.array(sens),
        l=l,
        lean=lean_,
        fits=fits,
    )


def sim_dtype():
    """The simulation's float dtype: MJX computes in float64 when x64 is on (some model fields stay numpy)."""
    return jnp.zeros(()).dtype


def cast_model(mx, dtype):
    """``mjx.Model`` with its floating fields in ``dtype`` (``put_model`` follows the x64 flag, inputs may not)."""
    return jax.tree.map(lambda x: x.astype(dtype) if jnp.issubdtype(x.dtype, jnp.floating) else x, mx)


@functools.cache
def mjx_model(sim: RemovalSim):
    mjx = _mjx.mjx()

    return mjx.put_model(sim.m)
