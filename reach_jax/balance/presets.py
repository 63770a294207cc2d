"""The controller vocabulary shared by the pendulum (``balance/``) and the humanoids (``humanoid/``).

One pole design (paper Fig. 9–10) and one set of names. Each side identifies its own plant (the
pendulum's model, a humanoid's measured sway) and hands its discrete plants and ω_n here:

- ``open-loop``: no balance correction, a baseline;
- ``pi``: the PI ZMP compensator of Fig. 10 alone (K = L = 0);
- ``damping``: the observer and the pole-placement damping loop, without the PI;
- ``paper``: both, the cooperative controller of Fig. 10;
- ``lqr``: discrete LQR with the ZMP integral (the pendulum's baseline, :mod:`reach_jax.balance.tune`).
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from reach_jax.balance.controller import DesignParams, design_gains, open_loop_gains
from reach_jax.balance.plant import StateSpace
from reach_jax.balance.rollout import BalanceController
from reach_jax.errors import UnknownNameError

CONTROLLERS = ("open-loop", "pi", "damping", "paper", "lqr")


def _two(v) -> jnp.ndarray:
    """(2,) one value per plane (sagittal, lateral), from a scalar or a pair."""
    return jnp.asarray(np.broadcast_to(np.asarray(v, float), (2,)))


def pole_design(wn, *, zeta=0.7, obs_factor=3.0, zeta_obs=0.7, kp=0.0, ki=0.0, u_max=0.1) -> DesignParams:
    """The pole design of Fig. 9–10 for a plant of natural frequency ``wn`` (rad/s, scalar or per plane).

    The closed-loop pair keeps the plant's ω_n and takes the damping ``zeta`` (the paper's "improved
    damped" poles); the observer's pair is ``obs_factor`` times faster at ``zeta_obs``; ``kp`` (m/m) and
    ``ki`` (m/(m·s)) are the PI ZMP gains, ``u_max`` (m) the bound on the COM shift. Every field (2,).
    """
    wn = np.asarray(wn, float)
    return DesignParams(
        wn=_two(wn), zeta=_two(zeta), wn_obs=_two(obs_factor * wn), zeta_obs=_two(zeta_obs), kp=_two(kp),
        ki=_two(ki), u_max=_two(u_max),
    )  # fmt: skip


def named_controller(name: str, plant_d: StateSpace, design: DesignParams, pi=None) -> BalanceController:
    """The controller ``name`` of :data:`CONTROLLERS` on the discrete plants ``plant_d`` (both planes).

    ``design``: the ``paper`` design (:func:`pole_design`); ``damping`` is it without the PI, ``pi`` its
    PI gains alone, or ``pi = (kp, ki)`` where given. ``lqr`` is built by :mod:`reach_jax.balance.tune`,
    which owns the LQR weights.
    """
    built_here = tuple(n for n in CONTROLLERS if n != "lqr")
    if name not in built_here:
        raise UnknownNameError(f"unknown controller {name!r}: expected one of {built_here}")
    if name == "open-loop":  # all gains zero: the COM reference stays 0
        return BalanceController(plant_d, open_loop_gains(design.u_max, plant_d.dt))
    z = jnp.zeros_like(design.kp)
    if name == "damping":
        design = dataclasses.replace(design, kp=z, ki=z)
    gains = design_gains(plant_d, design)
    if name == "pi":
        kp, ki = (design.kp, design.ki) if pi is None else (z + pi[0], z + pi[1])
        gains = dataclasses.replace(gains, K=gains.K * 0, L=gains.L * 0, kp=kp, ki=ki)
    return BalanceController(plant_d, gains)
