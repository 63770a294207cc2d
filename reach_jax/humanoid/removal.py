"""Obstacle removal in MJX (paper §4, Fig. 13–15): reach, grasp, lift, carry aside, release, balanced.

The sequence, for a box whose top (the grip point) is at ``(x, y, h)`` in
the posture frame (origin on the floor below the pelvis):

====  ==================  =========================================
key   hand at             then
====  ==================  =========================================
0     home (keyframe)     settle
1     grip + 0.10 z       reach above the box
2     grip                grasp: the grip spring ramps on
3     grip + lift z       lift
4     3 + aside y         carry aside (outward, the hand's side)
5     4 − lift z          put down: the grip spring ramps off
6     5 + 0.10 z          withdraw, then back to home
====  ==================  =========================================

Each key is a posture selected by :func:`reach_jax.select_postures`
(pelvis height/pitch/yaw for the desired manipulability, §2) made whole-body
by :func:`reach_jax.humanoid.whole_body.whole_body_posture`. Between keys
the joint set points follow a sinusoidal (cosine) blend, as in §4.1.

The grasp is a stiff spring–damper between the palm point and the box's
grip point (equal and opposite forces on hand and box), ramped on and off:
a weld that can be switched inside a jitted, vmapped, differentiable
rollout.

The cooperative balancing controller (Fig. 10, :mod:`reach_jax.balance.controller`)
runs every physics step on the ZMP measured by the soles' force/torque
sensors (eq. 3.3) against the support polygon's centre, and moves the COM
through the legs: its COM reference u (m) becomes set point offsets that
lean the body by u/l (the inclination set point of eq. 3.1): ankle pitch
for x, ankle roll with the opposite hip roll for y (:mod:`.identify`). It is
designed on the robot's ZMP response identified at make time by step
responses (:func:`reach_jax.humanoid.identify.identify`), not on the servo
gains.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from reach_jax import _mjx
from reach_jax.balance import presets
from reach_jax.balance.controller import ControllerState, DesignParams, controller_step, design_gains
from reach_jax.balance.rollout import BalanceController
from reach_jax.balance.zmp import zmp_at
from reach_jax.errors import UnknownNameError
from reach_jax.humanoid.adapter import name_id
from reach_jax.humanoid.identify import Lean, PlaneFit, discrete_plants, identify, lean
from reach_jax.humanoid.rig import Rig, polygon_margin, rig
from reach_jax.humanoid.scene import SceneOptions, default_box_half, removal_model
from reach_jax.linalg import full_precision
from reach_jax.robot import HumanoidModel

N_KEYS = 7


@dataclasses.dataclass(frozen=True)
class RemovalOptions:
    """Static settings of the sequence.

    Attributes:
        segment: seconds per motion segment between keys (7 segments + settle).
        settle: seconds standing before the reach.
        lift, aside: lift height and sideways carry (m).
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

    def __post_init__(self):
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


def design(
    sim: RemovalSim, kp: float = 0.0, ki: float = 0.2, zeta: float = 0.7, obs_factor: float = 3.0
) -> DesignParams:
    """The Fig. 10 pole design on the identified plant: the closed-loop pair at the plant's own ω_n with
    damping ``zeta``, the observer ``obs_factor`` times faster, and the PI ZMP gains ``kp``, ``ki``.

    The defaults were chosen on the G1 over 20 boxes (1–5 kg, CPU MJX): the damping loop raises the
    success from 50 % (open loop) to 60 %, k_i 0.2 on top to 65 %; k_i ≥ 1, ζ 1 or the PI without the
    damping loop make it fall (the ZMP compensator alone excites the 1.2 Hz sway, ξ 0.07).
    """
    wn = np.array([f.wn for f in sim.fits])
    return presets.pole_design(wn, zeta=zeta, obs_factor=obs_factor, kp=kp, ki=ki, u_max=sim.options.u_max)


def controller(sim: RemovalSim, params: DesignParams | None = None) -> BalanceController:
    """Discrete identified plants (ZOH at the physics step) and Ackermann gains of ``params`` (default
    :func:`design`)."""
    pd = discrete_plants(sim.fits, sim.dt)
    return BalanceController(pd, design_gains(pd, params or design(sim)))


def open_loop(sim: RemovalSim) -> BalanceController:
    """No balance correction: the key postures and their feedforward only (a baseline)."""
    return presets.named_controller("open-loop", discrete_plants(sim.fits, sim.dt), design(sim))


def pi_only(sim: RemovalSim, kp: float, ki: float) -> BalanceController:
    """The PI ZMP compensator of Fig. 10 without the observer-based damping loop (K = L = 0)."""
    return presets.named_controller("pi", discrete_plants(sim.fits, sim.dt), design(sim), pi=(kp, ki))


CONTROLLERS = tuple(n for n in presets.CONTROLLERS if n != "lqr")
"""The humanoid's controllers: the shared names of :mod:`reach_jax.balance.presets` but the LQR."""


def named_controller(sim: RemovalSim, name: str) -> BalanceController:
    """``open-loop``; ``pi`` (the PI compensator alone, k_i 0.3); ``damping`` (observer and damping loop,
    no PI); ``paper`` (damping loop and PI, :func:`design`'s defaults: the cooperative controller of Fig. 10)."""
    if name not in CONTROLLERS:
        raise UnknownNameError(f"unknown controller {name!r}: expected one of {CONTROLLERS}")
    return presets.named_controller(name, discrete_plants(sim.fits, sim.dt), design(sim), pi=(0.0, 0.3))


# ----------------------------------------------------------------------------- key postures


def key_targets(sim: RemovalSim, grip: np.ndarray) -> np.ndarray:
    """(N, 6, 3) hand targets of keys 1–6 for (N, 3) grip points (posture frame, m)."""
    o = sim.options
    side = -1.0 if sim.hand == "right" else 1.0
    up = np.array([0.0, 0.0, 1.0])
    k1 = grip + 0.10 * up
    k3 = grip + o.lift * up
    k4 = k3 + np.array([0.0, side * o.aside, 0.0])
    k5 = k4 - o.lift * up
    k6 = k5 + 0.10 * up
    return np.stack([k1, grip, k3, k4, k5, k6], axis=1)


@dataclasses.dataclass(frozen=True)
class KeyPostures:
    """Key postures of a batch: ``qpos`` (N, 7, nq) (key 0 is home), their statuses and whole-body errors."""

    qpos: np.ndarray
    status: np.ndarray
    hand_error: np.ndarray
    com_margin: np.ndarray


def stance_limited(robot: HumanoidModel, crouch: float | None) -> HumanoidModel:
    """``robot`` with θ1's lower bound raised to at most ``crouch`` m below its upper bound (None: unchanged)."""
    if crouch is None:
        return robot
    lo = np.array(robot.theta_min, np.float64)
    lo[0] = max(lo[0], float(robot.theta_max[0]) - crouch)
    return dataclasses.replace(robot, theta_min=jnp.asarray(lo, jnp.result_type(robot.theta_min)))


def key_postures(sim: RemovalSim, grip, box_mass=0.0, table=None, progress: bool = False) -> KeyPostures:
    """Select and pose the 6 key postures of each lane ((N, 3) grip points; box masses (N,) kg, carried at
    keys 3–4 and counted in their COM task)."""
    import reach_jax as rj
    from reach_jax.humanoid.whole_body import whole_body_posture

    grip = np.atleast_2d(np.asarray(grip, np.float32))
    n = grip.shape[0]
    robot = sim.rig.robot
    table = table if table is not None else rj.reach_table(robot, sim.hand, progress=progress)
    mm_des = sim.options.mm_des or 0.7 * float(np.max(np.asarray(table.mm)))
    tg = key_targets(sim, grip).reshape(-1, 3).astype(np.float32)
    table.check(robot, sim.hand)
    stance = stance_limited(robot, sim.options.crouch)
    table = dataclasses.replace(table, robot_key=stance.fingerprint())  # the same arm, so the same table
    # the paper's distance and non-valid keys posed too: the removal sequence as tuned (issue 20 revisits both);
    # keys the two stages miss are refined jointly. On the 16-position grid of benchmarks/humanoid_removal.py:
    # 41 of 96 keys valid without, 63 with, of the 66 the independent full-posture optimiser solves
    # (tests/test_refine.py); with the G1's whole flat-footed squat range (squat_depth=1) 64 and 88 of 90
    sol = rj.select_postures(tg, mm_des, stance, sim.hand, table=table, invalid="keep", reach="paper", refine="failed")
    load = (np.asarray(LOADED[1:])[None, :] * np.broadcast_to(np.asarray(box_mass, np.float32), (n,))[:, None]).ravel()
    wb = whole_body_posture(robot, sol.theta, sol.q_arm, tg, sim.hand, payload=load.astype(np.float32))
    home = np.broadcast_to(sim.rig.qpos_home, (n, 1, sim.rig.qpos_home.size))
    q = np.concatenate([home, np.asarray(wb.qpos, np.float64).reshape(n, 6, -1)], axis=1)
    return KeyPostures(
        qpos=q,
        status=np.asarray(sol.status).reshape(n, 6),
        hand_error=np.asarray(wb.hand_error).reshape(n, 6),
        com_margin=np.asarray(wb.com_margin).reshape(n, 6),
    )


# ----------------------------------------------------------------------------- static feedforward


LOADED = (0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0)
"""Keys at which the hand carries the box: lifted at 3, carried at 4. Key 5 (set down) is balanced for the
box resting on the floor: the load leaves the hand at touchdown, at the end of the blend 4 → 5, and a key 5
still leaning against the box's weight tipped the G1 backward after the release (CPU MJX, 15 boxes: 40 %
success, against 67 % with key 5 unloaded; half a load at key 5: 47 %)."""


@full_precision
def static_torques(sim: RemovalSim, mx, qpos, load):
    """(nu,) actuator torques (N·m) that hold ``qpos`` still, with ``load`` (kg) hanging at the palm.

    Static equilibrium of the floating base: qfrc_bias (gravity, qvel = 0) =
    Σ_feet J_footᵀ W_foot + J_palmᵀ F_load + τ. The root's six rows fix the two
    feet's wrenches W (12 unknowns): the least-norm solution, moments weighted
    as forces at 5 cm. The joint rows then give τ. A position servo holds the
    pose without sagging when its set point is q + τ / k_p (the feedforward
    of the key postures).
    """
    mjx = _mjx.mjx()

    rg = sim.rig
    dtype = qpos.dtype
    mx = cast_model(mx, dtype)
    load = jnp.asarray(load, dtype)
    q = jnp.concatenate([qpos, jnp.asarray([9.0, 9.0, sim.scene.box_half[2], 1.0, 0.0, 0.0, 0.0], dtype)])
    d = mjx.make_data(mx).replace(qpos=q)
    d = mjx.kinematics(mx, d)
    d = mjx.com_pos(mx, d)
    d = mjx.com_vel(mx, d)
    d = mjx.rne(mx, d)
    cols = []
    for s in rg.foot_sites:
        jp, jr = mjx.jac(mx, d, d.site_xpos[s], jnp.asarray(sim.m.site_bodyid[s]))
        cols += [jp, 0.05 * jr]
    A = jnp.concatenate(cols, axis=1)  # (nv, 12): generalized force per unit wrench
    palm = rg.palm_site[sim.hand]
    jp_palm, _ = mjx.jac(mx, d, d.site_xpos[palm], jnp.asarray(sim.hand_body))
    f_load = jp_palm @ jnp.asarray([0.0, 0.0, -9.81], dtype) * load
    root = slice(0, 6)
    rhs = d.qfrc_bias - f_load
    W = jnp.linalg.pinv(A[root]) @ rhs[root]
    tau = rhs - A @ W
    dof = jnp.asarray(sim.m.jnt_dofadr[sim.m.actuator_trnid[:, 0]])
    return tau[dof]


def key_feedforward(sim: RemovalSim, keys_qpos, box_mass):
    """(N, 7, nu) servo set-point offsets τ / k_p (rad) of the key postures (:func:`static_torques`)."""
    mx = mjx_model(sim)
    dt = sim_dtype()
    kp = jnp.asarray(sim.m.actuator_gainprm[:, 0], dt)
    loads = jnp.asarray(LOADED, dt)[None, :] * jnp.asarray(box_mass, dt)[:, None]
    tau = _ff_batched(sim)(mx, jnp.asarray(keys_qpos, dt), loads)
    return tau / kp


@functools.cache
def _ff_batched(sim: RemovalSim):
    one = lambda mx, q, w: static_torques(sim, mx, q, w)  # noqa: E731
    return jax.jit(jax.vmap(jax.vmap(one, (None, 0, 0)), (None, 0, 0)))


# ----------------------------------------------------------------------------- rollout


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class RemovalTrace:
    """Per-step logs of one lane (leading axes: lanes, then steps).

    Attributes:
        t: time (s). zmp: (2,) measured ZMP (m, world). fz: total normal force (N).
        margin: ZMP's distance inside the support polygon (m). u: (2,) COM reference (m).
        box: (3,) box position (m, world). grip: grasp gate in [0, 1].
        foot_lift: highest sole rise (m). slip: largest sole horizontal drift (m).
        pelvis_z: root height (m). qpos: (nq,) the simulated joint positions (for pictures).
    """

    t: jax.Array
    zmp: jax.Array
    fz: jax.Array
    margin: jax.Array
    u: jax.Array
    box: jax.Array
    grip: jax.Array
    foot_lift: jax.Array
    slip: jax.Array
    pelvis_z: jax.Array
    qpos: jax.Array


def _blend(s):
    """Sinusoidal blend 0 → 1 on s ∈ [0, 1] (zero slope at both ends)."""
    s = jnp.clip(s, 0.0, 1.0)
    return 0.5 - 0.5 * jnp.cos(jnp.pi * s)


def schedule(sim: RemovalSim, t, keys_ctrl):
    """Joint set points (nu,) and grasp gate at time ``t`` from (7, nu) key set points."""
    o = sim.options
    seg = jnp.clip((t - o.settle) / o.segment, 0.0, 7.0)
    i = jnp.clip(jnp.floor(seg).astype(jnp.int32), 0, 6)
    s = _blend(seg - i)
    order = jnp.asarray([0, 1, 2, 3, 4, 5, 6, 0])
    a, b = keys_ctrl[order[i]], keys_ctrl[order[i + 1]]
    ref = a + (b - a) * s
    # the grasp closes once the hand is on the grip (end of segment 1→2, start of the lift), opens likewise at 5
    on = _blend((seg - 1.9) / 0.2)
    off = _blend((seg - 4.9) / 0.2)
    return ref, on * (1.0 - off)


def sim_dtype():
    """The simulation's float dtype: MJX computes in float64 when x64 is on (some model fields stay numpy)."""
    return jnp.zeros(()).dtype


def cast_model(mx, dtype):
    """``mjx.Model`` with its floating fields in ``dtype`` (``put_model`` follows the x64 flag, inputs may not)."""
    return jax.tree.map(lambda x: x.astype(dtype) if jnp.issubdtype(x.dtype, jnp.floating) else x, mx)


def _simulator(sim: RemovalSim, mx, keys_qpos, keys_ff, box_xy, box_mass):
    """The initial carry and a ``step(carry, k, ctrl)`` of one lane (see :func:`rollout_one`)."""
    mjx = _mjx.mjx()

    rg, o = sim.rig, sim.options
    dtype = keys_qpos.dtype
    mx = cast_model(mx, dtype)
    keys_ff, box_xy, box_mass = (jnp.asarray(a, dtype) for a in (keys_ff, box_xy, box_mass))
    keys_ctrl = keys_qpos[:, jnp.asarray(sim.act_qadr)] + keys_ff
    half = jnp.asarray(sim.scene.box_half, dtype)
    box_q = jnp.concatenate([box_xy, half[2:], jnp.asarray([1.0, 0.0, 0.0, 0.0], dtype)])
    scale = box_mass / sim.scene.box_mass
    mx = mx.replace(
        body_mass=mx.body_mass.at[sim.box_body].set(box_mass),
        body_inertia=mx.body_inertia.at[sim.box_body].multiply(scale),
    )
    qpos0 = jnp.concatenate([keys_qpos[0], box_q])
    d = mjx.make_data(mx).replace(qpos=qpos0, ctrl=keys_ctrl[0])
    d = mjx.forward(mx, d)
    feet = jnp.asarray(rg.foot_sites)
    sole0 = d.site_xpos[feet]
    support = jnp.asarray(rg.support, dtype)
    centre = jnp.mean(support, axis=0)
    palm_site, grip_site = rg.palm_site[sim.hand], sim.grip_site
    lean_m = jnp.asarray(sim.lean.matrix, dtype)
    dt = sim.dt

    def zmp_of(d):
        return zmp_at(d, sim.sensor_adr, rg.foot_sites)

    def step(carry, k, ctrl: BalanceController):
        d, cs, rel_prev = carry
        t = jnp.asarray(k, dtype) * jnp.asarray(dt, dtype)
        zmp, fz = zmp_of(d)
        u, cs = controller_step(ctrl.plant_d, ctrl.gains, cs, (zmp - centre).astype(dtype))
        u, cs = u.astype(dtype), jax.tree.map(lambda x: x.astype(dtype), cs)  # x64 on, float32 lanes
        ref, gate = schedule(sim, t, keys_ctrl)
        # the COM reference u moves the inclination set point of eq. 3.1 by u / l (identify.lean; the
        # signs are checked by tests/test_humanoid_removal.py)
        ref = ref + lean_m @ u
        palm, grip = d.site_xpos[palm_site], d.site_xpos[grip_site]
        rel = palm - grip
        f = gate * (o.grip_k * rel + o.grip_c * (rel - rel_prev) / dt)
        box_c, hand_c = d.xipos[sim.box_body], d.xipos[sim.hand_body]
        wrench_box = jnp.concatenate([f, jnp.cross(grip - box_c, f)])
        wrench_hand = jnp.concatenate([-f, jnp.cross(palm - hand_c, -f)])
        xfrc = jnp.zeros_like(d.xfrc_applied).at[sim.box_body].set(wrench_box).at[sim.hand_body].add(wrench_hand)
        d = mjx.step(mx, d.replace(ctrl=ref, xfrc_applied=xfrc))
        sole = d.site_xpos[feet]
        out = RemovalTrace(
            t=t,
            zmp=zmp,
            fz=fz,
            margin=polygon_margin(zmp, support),
            u=u,
            box=d.xpos[sim.box_body],
            grip=gate,
            foot_lift=jnp.max(sole[:, 2] - sole0[:, 2]),
            slip=jnp.max(jnp.linalg.norm(sole[:, :2] - sole0[:, :2], axis=-1)),
            pelvis_z=d.qpos[rg.root_qadr + 2],
            qpos=d.qpos,
        )
        return (d, cs, rel), out

    init = (d, ControllerState.zeros(dtype), d.site_xpos[palm_site] - d.site_xpos[grip_site])
    return init, step


@full_precision
def rollout_one(sim: RemovalSim, mx, ctrl: BalanceController, keys_qpos, keys_ff, box_xy, box_mass):
    """One lane: (7, nq) key postures, (7, nu) their feedforward offsets, box at ``box_xy`` (2,) world m,
    mass (kg) → RemovalTrace. Pure."""
    ctrl = jax.tree.map(lambda x: jnp.asarray(x, keys_qpos.dtype), ctrl)
    init, step = _simulator(sim, mx, keys_qpos, keys_ff, box_xy, box_mass)
    _, trace = jax.lax.scan(lambda c, k: step(c, k, ctrl), init, jnp.arange(sim.n_steps))
    return trace


@full_precision
def window_trace(sim: RemovalSim, mx, ctrl: BalanceController, keys_qpos, keys_ff, box_xy, box_mass, start: int,
                 length: int, prefix: BalanceController | None = None):  # fmt: skip
    """The trace of steps [start, start + length) only, differentiable in ``ctrl`` over that window.

    The first ``start`` steps run ``prefix`` (default ``ctrl``) under ``stop_gradient`` (their tangents
    are zero, so forward mode skips them): a short horizon, as gradients through a whole sequence mean
    little. The derivative is that of the window with the prefix's state held (a finite difference
    must hold ``prefix`` fixed to match it).
    """
    ctrl = jax.tree.map(lambda x: jnp.asarray(x, keys_qpos.dtype), ctrl)
    frozen = jax.lax.stop_gradient(
        ctrl if prefix is None else jax.tree.map(lambda x: jnp.asarray(x, keys_qpos.dtype), prefix)
    )
    init, step = _simulator(sim, mx, keys_qpos, keys_ff, box_xy, box_mass)
    carry, _ = jax.lax.scan(lambda c, k: step(c, k, frozen), init, jnp.arange(start))
    _, trace = jax.lax.scan(lambda c, k: step(c, k, ctrl), carry, jnp.arange(start, start + length))
    return trace


@functools.cache
def _batched(sim: RemovalSim):
    return jax.jit(
        jax.vmap(lambda mx, c, k, ff, xy, mass: rollout_one(sim, mx, c, k, ff, xy, mass), (None, None, 0, 0, 0, 0))
    )


@functools.cache
def mjx_model(sim: RemovalSim):
    mjx = _mjx.mjx()

    return mjx.put_model(sim.m)


@dataclasses.dataclass(frozen=True)
class RemovalResult:
    """Outcome per lane (numpy) and the traces.

    Attributes:
        success: box outside the path, no fall, feet within ``foot_tol``, box lifted.
        box_final: (N, 3) box position at the end (m, posture frame).
        lifted: highest box rise (m). peak_zmp_margin: smallest ZMP margin inside
            the support polygon over the sequence (m, > 0: the ZMP never left it).
        max_foot_lift, max_slip: (m). fell: the pelvis dropped below half its height (or diverged).
        diverged: a non-finite value in the lane's trace (the simulation blew up).
        keys: the key postures. trace: the :class:`RemovalTrace` (lanes first).
        sim: the scene it ran in.
    """

    success: np.ndarray
    box_final: np.ndarray
    lifted: np.ndarray
    peak_zmp_margin: np.ndarray
    max_foot_lift: np.ndarray
    max_slip: np.ndarray
    fell: np.ndarray
    diverged: np.ndarray
    keys: KeyPostures
    trace: RemovalTrace
    sim: RemovalSim


def prepare(sim: RemovalSim, at: np.ndarray, masses: np.ndarray, table=None):
    """What a batch of boxes at (N, 2) floor points ``at`` (posture frame, m) with ``masses`` (N,) kg needs
    before the rollout: ``(keys, feedforward (N, 7, nu), box xy (N, 2) in the world)``."""
    n = at.shape[0]
    grip = np.concatenate([at, np.full((n, 1), 2 * sim.scene.box_half[2])], axis=1)
    keys = key_postures(sim, grip, masses, table)
    ff = key_feedforward(sim, keys.qpos, masses)
    xy = sim.rig.to_world(np.concatenate([at, np.zeros((n, 1))], axis=1))[:, :2]
    return keys, ff, xy


def remove_obstacles(
    robot: HumanoidModel,
    at,
    mass=3.0,
    hand: str = "right",
    options: RemovalOptions = RemovalOptions(),
    params: DesignParams | None = None,
    table=None,
    sim: RemovalSim | None = None,
    balance: BalanceController | None = None,
) -> RemovalResult:
    """Run the removal sequence for boxes at (N, 2) floor points ``at`` (posture frame, m), masses (N,) kg.

    The balance correction is ``balance`` if given, else the pole design ``params`` if given, else the
    cooperative controller of Fig. 10 (:func:`controller` with :func:`design`'s defaults) on the plant
    identified for this robot (``sim.fits``). :func:`open_loop` is the baseline without correction.
    """
    from reach_jax import validate

    at = validate.as_real(at, "at")
    at = np.atleast_2d(np.asarray(at, np.float64))
    if at.ndim != 2 or at.shape[1] != 2:
        from reach_jax.errors import ShapeError

        raise ShapeError(f"at: expected shape (N, 2) or (2,), got {np.shape(at)}")
    n = at.shape[0]
    masses = np.broadcast_to(np.asarray(mass, np.float64), (n,)).copy()
    validate.positive(masses, "mass")
    sim = sim or make_sim(robot, hand, options)
    keys, ff, xy = prepare(sim, at, masses, table)
    if balance is not None:
        c = balance
    else:
        c = controller(sim, params)
    f32 = lambda a: jnp.asarray(a, sim_dtype())  # noqa: E731
    trace = _batched(sim)(mjx_model(sim), c, f32(keys.qpos), ff, f32(xy), f32(masses))
    tr = jax.tree.map(np.asarray, trace)
    return summarize(sim, at, tr, keys)


def summarize(sim: RemovalSim, at: np.ndarray, tr: RemovalTrace, keys: KeyPostures) -> RemovalResult:
    """Per-lane outcome from the traces (numpy). A NaN fails every check: a diverged lane fell and did not
    succeed, and its figures are NaN."""
    o = sim.options
    bad = diverged_lanes(tr)
    origin = np.array([sim.rig.origin[0], sim.rig.origin[1], 0.0])
    box_final = tr.box[:, -1] - origin
    half = sim.scene.box_half
    path_half = float(np.max(np.abs(sim.rig.support[:, 1] - sim.rig.origin[1])))
    outside = np.abs(box_final[:, 1]) - half[1] >= path_half
    lifted = np.max(tr.box[:, :, 2], axis=1) - half[2]
    fell = ~(np.min(tr.pelvis_z, axis=1) >= 0.5 * float(sim.rig.qpos_home[sim.rig.root_qadr + 2])) | bad
    stand = tr.fz > 0.5 * 9.81 * float(sim.rig.robot.m_total)
    margin = np.where(bad, np.nan, np.where(stand, tr.margin, np.inf).min(axis=1))
    foot = np.max(tr.foot_lift, axis=1)
    slip = np.max(tr.slip, axis=1)
    moved = np.linalg.norm(box_final[:, :2] - at, axis=1) > 0.5 * o.aside
    feet_ok = (foot <= o.foot_tol) & (slip <= o.foot_tol)
    success = outside & moved & ~fell & feet_ok & (lifted >= 0.5 * o.lift) & ~bad
    return RemovalResult(
        success=success,
        box_final=box_final,
        lifted=lifted,
        peak_zmp_margin=margin,
        max_foot_lift=foot,
        max_slip=slip,
        fell=fell,
        diverged=bad,
        keys=keys,
        trace=tr,
        sim=sim,
    )


def diverged_lanes(tr: RemovalTrace) -> np.ndarray:
    """(N,) True where any float of a lane's trace (lanes on axis 0) is non-finite: the simulation blew up."""
    out = np.zeros(np.shape(tr.t)[0], bool)
    for x in jax.tree.leaves(tr):
        x = np.asarray(x)
        if np.issubdtype(x.dtype, np.inexact):
            out |= ~np.all(np.isfinite(x.reshape(x.shape[0], -1)), axis=1)
    return out


def plot_trace(res: RemovalResult, path, lane: int = 0):
    """ZMP (x, y) with the support polygon's extent, ZMP margin, box height and grasp over time (Fig. 15 b)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tr = res.trace
    t = tr.t[lane]
    fig, ax = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    ax[0].plot(t, tr.zmp[lane, :, 0], label="ZMP x")
    ax[0].plot(t, tr.zmp[lane, :, 1], label="ZMP y")
    ax[0].set_ylabel("ZMP (m, world)")
    ax[0].legend(loc="upper right")
    ax[1].plot(t, tr.margin[lane], color="C2")
    ax[1].axhline(0.0, color="k", lw=0.8)
    ax[1].set_ylabel("ZMP margin (m)")
    ax[1].set_ylim(-0.05, 0.15)
    ax[2].plot(t, tr.box[lane, :, 2], label="box centre z")
    ax[2].plot(t, 0.1 * tr.grip[lane], label="grasp (×0.1)")
    ax[2].set_ylabel("m")
    ax[2].set_xlabel("time (s)")
    ax[2].legend(loc="upper right")
    fig.suptitle("obstacle removal: ZMP from the sole F/T sensors (eq. 3.3)")
    fig.tight_layout()
    path = __import__("pathlib").Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def save_video(res: RemovalResult, path, lane: int = 0, fps: int = 25, width: int = 480, height: int = 360):
    """The simulated sequence of one lane as MP4 (or GIF), from the logged ``qpos``."""
    from reach_jax.humanoid import render

    sim = res.sim
    step = max(1, int(round(1.0 / (fps * sim.dt))))
    q = np.asarray(res.trace.qpos[lane, ::step], np.float64)
    frames = render.render_frames(sim.m, q, width=width, height=height, lookat=sim.rig.to_world([0.15, 0.0, 0.5]))
    return render.save_video(path, frames, fps=fps)


def save_frame(res: RemovalResult, path, t: float, lane: int = 0, width: int = 640, height: int = 480):
    """One simulated frame (PNG) at time ``t`` (s)."""
    from reach_jax.humanoid import render

    sim = res.sim
    k = int(np.clip(round(t / sim.dt), 0, res.trace.qpos.shape[1] - 1))
    img = render.render_frame(sim.m, np.asarray(res.trace.qpos[lane, k], np.float64), width=width, height=height,
                              lookat=sim.rig.to_world([0.15, 0.0, 0.5]))  # fmt: skip
    return render.save_png(path, img)
