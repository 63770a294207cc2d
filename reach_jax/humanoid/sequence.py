"""The removal sequence as one MJX rollout per lane: the set points blended between keys (§4.1), the
grasp spring, and the cooperative balancing controller (Fig. 10) on the soles' ZMP every physics step.

:func:`rollout_one` runs one lane; :func:`batched_rollout` the jitted, vmapped program over lanes.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from reach_jax._util import mjx as _mjx
from reach_jax._util.linalg import full_precision
from reach_jax.balance.controller import ControllerState, controller_step
from reach_jax.balance.rollout import BalanceController
from reach_jax.balance.trace import Trace
from reach_jax.balance.zmp import polygon_margin, zmp_at
from reach_jax.humanoid.sim import RemovalSim, cast_model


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
        # signs are checked by tests/humanoid/test_humanoid_removal.py)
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
        out = Trace(
            t=t,
            zmp=zmp,
            u=u,
            fz=fz,
            margin=polygon_margin(zmp, support),
            foot_lift=jnp.max(sole[:, 2] - sole0[:, 2]),
            slip=jnp.max(jnp.linalg.norm(sole[:, :2] - sole0[:, :2], axis=-1)),
            force=-f,
            box=d.xpos[sim.box_body],
            grip=gate,
            pelvis_z=d.qpos[rg.root_qadr + 2],
            qpos=d.qpos,
        )
        return (d, cs, rel), out

    init = (d, ControllerState.zeros(dtype), d.site_xpos[palm_site] - d.site_xpos[grip_site])
    return init, step


@full_precision
def rollout_one(sim: RemovalSim, mx, ctrl: BalanceController, keys_qpos, keys_ff, box_xy, box_mass):
    """One lane: (7, nq) key postures, (7, nu) their feedforward offsets, box at ``box_xy`` (2,) world m,
    mass (kg) → :class:`~reach_jax.balance.trace.Trace` (the removal's scene logged too). Pure."""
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
def batched_rollout(sim: RemovalSim):
    """The jitted rollout of a batch of lanes (``_mjx.jit``: no LAPACK hang on a small CPU)."""
    return _mjx.jit(
        jax.vmap(lambda mx, c, k, ff, xy, mass: rollout_one(sim, mx, c, k, ff, xy, mass), (None, None, 0, 0, 0, 0))
    )
