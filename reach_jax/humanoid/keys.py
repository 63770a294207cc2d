"""The key postures of the removal sequence (paper §4, keys 1–6 of :mod:`reach_jax.humanoid.removal`)
and the static feedforward that holds each of them still.

Each key is a posture selected by :func:`reach_jax.select_postures` (§2) made whole-body by
:func:`reach_jax.humanoid.whole_body.whole_body_posture`; the feedforward is the actuator torque of the
floating base's static equilibrium at it, with the box's weight at the palm where the hand carries it.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from reach_jax._util import mjx as _mjx
from reach_jax._util.linalg import full_precision
from reach_jax.humanoid.sim import RemovalSim, cast_model, mjx_model, sim_dtype
from reach_jax.robot import HumanoidModel


def key_targets(sim: RemovalSim, grip: np.ndarray, place: np.ndarray | None = None) -> np.ndarray:
    """(N, 6, 3) hand targets of keys 1–6 for (N, 3) grip points (posture frame, m); ``place`` (N, 2): where
    the box is set down, as a floor offset from the grip (m); default ``options.aside`` to the hand's side."""
    o = sim.options
    up = np.array([0.0, 0.0, 1.0])
    grip = np.asarray(grip, np.float64)
    if place is None:
        place = np.broadcast_to(np.array([0.0, _side(sim) * o.aside]), (grip.shape[0], 2))
    shift = np.concatenate([np.asarray(place, np.float64), np.zeros((grip.shape[0], 1))], axis=1)
    k1 = grip + 0.10 * up
    k3 = grip + o.lift * up
    k4 = k3 + shift
    k5 = k4 - o.lift * up
    k6 = k5 + 0.10 * up
    return np.stack([k1, grip, k3, k4, k5, k6], axis=1)


def _side(sim: RemovalSim) -> float:
    return -1.0 if sim.hand == "right" else 1.0


PLACE_FORWARD = (-0.06, -0.03, 0.0, 0.03, 0.06)
PLACE_ASIDE = (0.17, 0.21, 0.25, 0.29)
"""The set-down offsets :func:`choose_place` searches (m, forward and to the hand's side of the grip)."""
PLACE_CLEARANCE = 0.08
"""How far (m) a candidate's box edge must clear the feet's lateral extent. The box ends short of the hand's
set-down point: on four G1 boxes set down 0.17-0.21 m aside it stopped 5-9 cm short (the grasp spring, the
arm's sag, the release), and with 1 cm of clearance a quarter of the boxes so placed ended in the path."""


def place_candidates(sim: RemovalSim, grip: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(C, 2) set-down offsets and (N, C) whether each puts the box out of the robot's path (the box's inner
    edge clear of the feet's lateral extent by :data:`PLACE_CLEARANCE`) and far enough from where it was
    (half ``aside``)."""
    o, side = sim.options, _side(sim)
    off = np.array([(dx, side * dy) for dy in PLACE_ASIDE for dx in PLACE_FORWARD])
    path_half = float(np.max(np.abs(sim.rig.support[:, 1] - sim.rig.origin[1])))
    y_end = np.asarray(grip)[:, 1:2] + off[None, :, 1]
    out = np.abs(y_end) - sim.scene.box_half[1] >= path_half + PLACE_CLEARANCE
    far = np.linalg.norm(off, axis=1)[None, :] > 0.5 * o.aside
    return off, out & far


def choose_place(sim: RemovalSim, grip: np.ndarray, stance: HumanoidModel, table, mm_des: float) -> np.ndarray:
    """(N, 2) set-down offsets, chosen by the posture query itself: among :func:`place_candidates`, the one
    whose carry, set-down and rise keys (4–6) all have a valid posture with the least summed pelvis
    displacement (two stages, batched over every lane and candidate); where none has all three, the most
    valid keys, ties to the fixed ``options.aside`` to the hand's side (also where no offset clears the path)."""
    import reach_jax as rj

    grip = np.asarray(grip, np.float64)
    n = grip.shape[0]
    off, allowed = place_candidates(sim, grip)
    c = off.shape[0]
    place = np.broadcast_to(off[None], (n, c, 2)).reshape(-1, 2)
    tg = key_targets(sim, np.repeat(grip, c, axis=0), place)[:, 3:].reshape(-1, 3)
    sol = rj.select_postures(tg.astype(np.float32), mm_des, stance, sim.hand, table=table, reach="paper",
                             refine="off")  # fmt: skip
    ok = np.asarray(sol.ok).reshape(n, c, 3)
    disp = np.where(ok, np.sum(np.nan_to_num(np.asarray(sol.theta, np.float64)) ** 2, axis=-1).reshape(n, c, 3), 0.0)
    fixed_off = np.array([0.0, _side(sim) * sim.options.aside])
    fixed = np.all(np.isclose(off, fixed_off), axis=1)
    score = np.where(allowed, 10.0 * ok.sum(-1) - disp.sum(-1) + 0.5 * fixed[None], -np.inf)
    return np.where(allowed.any(1)[:, None], off[np.argmax(score, axis=1)], fixed_off)  # none clears: fixed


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
    table.check(robot, sim.hand)
    stance = stance_limited(robot, sim.options.crouch)
    table = dataclasses.replace(table, robot_key=stance.fingerprint())  # the same arm, so the same table
    place = choose_place(sim, grip, stance, table, mm_des) if sim.options.place == "search" else None
    tg = key_targets(sim, grip, place).reshape(-1, 3).astype(np.float32)
    # the paper's distance and non-valid keys posed too: the removal sequence as tuned (issue 20 revisits both);
    # keys the two stages miss are refined jointly. On the 16-position grid of benchmarks/humanoid_removal.py:
    # 41 of 96 keys valid without, 63 with, of the 66 the independent full-posture optimiser solves
    # (tests/core/test_refine.py); with the G1's whole flat-footed squat range (squat_depth=1) 64 and 88 of 90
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


LOADED = (0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0)
"""Keys at which the hand carries the box: lifted at 3, carried at 4. Key 5 (set down) is balanced for the
box resting on the floor: the load leaves the hand at touchdown, at the end of the blend 4 → 5, and a key 5
still leaning against the box's weight tipped the G1 backward after the release (figures:
benchmarks/RESULTS.md, "Why the defaults")."""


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
    return _mjx.jit(jax.vmap(jax.vmap(one, (None, 0, 0)), (None, 0, 0)))
