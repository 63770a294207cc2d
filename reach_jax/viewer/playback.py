"""The balance tab's data: one pendulum rollout (paper §3, MJX with contact) as NumPy arrays to play back.

:func:`balance_run` simulates a named scenario of :mod:`reach_jax.balance.scenario` with a named controller
of :mod:`reach_jax.balance.presets` on the DRC-Hubo pendulum, and :func:`frame` picks what one time step
draws: the sensed ZMP (eq. 3.3), its trail, the COM reference and the force on the hand.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from reach_jax.errors import UnknownNameError

SCENARIOS = ("push", "collision", "lift", "release", "lift-release")
CONTROLLERS = ("paper", "open-loop", "lqr", "damping", "pi")
"""The names of :data:`reach_jax.balance.presets.CONTROLLERS`, the paper's first (the tab's default)."""


@dataclasses.dataclass(frozen=True)
class Run:
    """A rollout to play back (NumPy). t (T,) s; zmp, u (T, 2) m; force (T, 3) N; margin (T,) m;
    support (x_min, x_max, y_min, y_max) m; hand (3,) where the force acts at rest, m; com_height l, m;
    held: the ZMP stayed inside the soles throughout."""

    scenario: str
    controller: str
    t: np.ndarray
    zmp: np.ndarray
    u: np.ndarray
    force: np.ndarray
    margin: np.ndarray
    support: tuple
    hand: np.ndarray
    com_height: float
    held: bool


def balance_run(scenario: str = "lift-release", controller: str = "paper", duration: float = 5.0, mass: float = 3.0):
    """Simulate ``scenario`` under ``controller`` for ``duration`` s (the first call compiles: about a minute
    on a 2-core CPU; the persistent compilation cache serves later processes)."""
    if scenario not in SCENARIOS:
        raise UnknownNameError(f"scenario: {scenario!r} is not one of {SCENARIOS}")
    if controller not in CONTROLLERS:
        raise UnknownNameError(f"controller: {controller!r} is not one of {CONTROLLERS}")
    from reach_jax.balance import model, presets, rollout, tune
    from reach_jax.balance import scenario as sc

    sim = model.make_sim()
    if controller == "lqr":  # tune owns the LQR weights; the others share the paper's pole design
        ctrl = tune.lqr_controller(sim)
    else:
        ctrl = presets.named_controller(controller, rollout.controller_plant(sim), tune.paper_design(sim))
    tr = rollout.rollout(sim, ctrl, sc.preset(scenario, mass=mass), duration)
    g = lambda x: np.asarray(x, np.float64)  # noqa: E731
    margin = g(tr.margin)
    return Run(scenario, controller, g(tr.t), g(tr.zmp), g(tr.u), g(tr.force), margin,
               tuple(float(v) for v in sim.spec.support_polygon()), g(sim.spec.hand), float(sim.spec.l),
               bool(np.all(margin > 0)))  # fmt: skip


def frame(run, t: float, trail: float = 1.0) -> dict:
    """What time ``t`` (s) of a :class:`Run` (or a :class:`~reach_jax.humanoid.replay.Replay`) draws: ``k`` the
    tick, ``zmp`` (3,) on the floor, ``trail`` (K, 2, 3) segments of the ZMP over the last ``trail`` s, ``u`` (3,)
    the COM reference on the floor and ``force`` (3,) N (None for a replay), ``margin`` m."""
    k = int(np.clip(np.searchsorted(run.t, t, side="right") - 1, 0, run.t.size - 1))
    k0 = int(np.searchsorted(run.t, run.t[k] - trail))
    pts = np.concatenate([run.zmp[k0 : k + 1], np.full((k + 1 - k0, 1), 0.003)], axis=1)
    segs = np.stack([pts[:-1], pts[1:]], axis=1) if pts.shape[0] > 1 else np.zeros((1, 2, 3))
    floor = lambda p: np.array([p[0], p[1], 0.003])  # noqa: E731
    u, force = getattr(run, "u", None), getattr(run, "force", None)  # a removal replay logs neither
    return {"k": k, "t": float(run.t[k]), "zmp": floor(run.zmp[k]), "trail": segs,
            "u": None if u is None else floor(u[k]), "force": None if force is None else force[k],
            "margin": float(run.margin[k])}  # fmt: skip
