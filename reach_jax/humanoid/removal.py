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

The pieces: :mod:`.sim` (the scene and its identified plant, built once), :mod:`.keys` (the key
postures and their static feedforward), :mod:`.sequence` (the rollout). This module designs the
controllers on the sim's plant, runs a batch of boxes (:func:`remove_obstacles`) and summarises the
outcome per box (:func:`reach_jax.plotting.plot_removal` draws it).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from reach_jax.balance import presets
from reach_jax.balance.controller import DesignParams, design_gains
from reach_jax.balance.rollout import BalanceController
from reach_jax.balance.trace import Trace
from reach_jax.errors import UnknownNameError
from reach_jax.humanoid.identify import discrete_plants
from reach_jax.humanoid.keys import KeyPostures, key_feedforward, key_postures
from reach_jax.humanoid.sequence import batched_rollout
from reach_jax.humanoid.sim import RemovalOptions, RemovalSim, make_sim, mjx_model, sim_dtype
from reach_jax.robot import HumanoidModel


def design(
    sim: RemovalSim, kp: float = 0.0, ki: float = 0.2, zeta: float = 0.7, obs_factor: float = 3.0
) -> DesignParams:
    """The Fig. 10 pole design on the identified plant: the closed-loop pair at the plant's own ω_n with
    damping ``zeta``, the observer ``obs_factor`` times faster, and the PI ZMP gains ``kp``, ``ki``.

    The defaults were chosen on the G1 over 20 boxes: a large k_i, ζ 1 or the PI without the damping loop
    excite the lightly damped sway and make it fall (figures: benchmarks/RESULTS.md, "Why the defaults").
    """
    wn = np.array([f.wn for f in sim.fits])
    return presets.pole_design(wn, zeta=zeta, obs_factor=obs_factor, kp=kp, ki=ki, u_max=sim.options.u_max)


def controller(sim: RemovalSim, params: DesignParams | None = None) -> BalanceController:
    """Discrete identified plants (ZOH at the physics step) and Ackermann gains of ``params`` (default
    :func:`design`)."""
    pd = discrete_plants(sim.fits, sim.dt)
    return BalanceController(pd, design_gains(pd, params or design(sim)))


CONTROLLERS = tuple(n for n in presets.CONTROLLERS if n != "lqr")
"""The humanoid's controllers: the shared names of :mod:`reach_jax.balance.presets` but the LQR."""


def named_controller(sim: RemovalSim, name: str) -> BalanceController:
    """``open-loop``; ``pi`` (the PI compensator alone, k_i 0.3); ``damping`` (observer and damping loop,
    no PI); ``paper`` (damping loop and PI, :func:`design`'s defaults: the cooperative controller of Fig. 10)."""
    if name not in CONTROLLERS:
        raise UnknownNameError(f"unknown controller {name!r}: expected one of {CONTROLLERS}")
    return presets.named_controller(name, discrete_plants(sim.fits, sim.dt), design(sim), pi=(0.0, 0.3))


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
        keys: the key postures. trace: the :class:`~reach_jax.balance.trace.Trace` (lanes first).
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
    trace: Trace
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
    identified for this robot (``sim.fits``). ``named_controller(sim, "open-loop")`` is the baseline without correction.
    """
    from reach_jax._util import validate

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
    trace = batched_rollout(sim)(mjx_model(sim), c, f32(keys.qpos), ff, f32(xy), f32(masses))
    tr = jax.tree.map(np.asarray, trace)
    return summarize(sim, at, tr, keys)


def summarize(sim: RemovalSim, at: np.ndarray, tr: Trace, keys: KeyPostures) -> RemovalResult:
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


FAILURES = ("ok", "diverged", "fell", "foot lifted", "foot slipped", "not lifted", "not moved aside")
"""The classes of :func:`failure_class`, in the order they are tested (a lane gets the first that holds)."""


def failure_class(res: RemovalResult) -> np.ndarray:
    """(N,) the first reason each lane failed (one of :data:`FAILURES`; "ok" for a success). A lane that
    passes every other check but failed is "not moved aside" (the box not out of the path)."""
    tol = res.sim.options.foot_tol
    checks = (  # in the order of FAILURES[1:-1]; NaN figures (a diverged lane) fail them
        res.diverged,
        res.fell,
        ~(res.max_foot_lift <= tol),
        ~(res.max_slip <= tol),
        ~(res.lifted >= 0.5 * res.sim.options.lift),
    )
    out = np.where(res.success, FAILURES[0], FAILURES[-1]).astype(object)
    for name, failed in reversed(list(zip(FAILURES[1:-1], checks, strict=True))):  # the first that holds wins
        out[failed & ~res.success] = name
    return out


def diverged_lanes(tr: Trace) -> np.ndarray:
    """(N,) True where any float of a lane's trace (lanes on axis 0) is non-finite: the simulation blew up."""
    out = np.zeros(np.shape(tr.t)[0], bool)
    for x in jax.tree.leaves(tr):
        x = np.asarray(x)
        if np.issubdtype(x.dtype, np.inexact):
            out |= ~np.all(np.isfinite(x.reshape(x.shape[0], -1)), axis=1)
    return out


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
