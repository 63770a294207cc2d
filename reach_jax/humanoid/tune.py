"""Balance gains for a humanoid's obstacle removal, tuned by gradient through the MJX rollout (optax).

The parameters are the logs of the pole design (ω_n, ζ, ω_obs, ζ_obs, k_p, k_i)
per plane, as for the pendulum (:mod:`reach_jax.balance.tune`). The loss is
taken over a short window of the sequence (default: the lift and the carry,
where the box loads the hand), after a prefix run with ``stop_gradient``:

    L = mean over lanes and steps of relu(m* − margin)² / m*² + w_u · mean(u²) / u_max²,

with margin the ZMP's distance inside the support polygon (m* = 4 cm) and u
the controller's COM reference. Gradients by forward mode (``jax.jacfwd``):
12 tangents, and the stock MJX solver's ``while_loop`` blocks reverse mode.
"""

from __future__ import annotations

import dataclasses
import functools
import time

import jax
import jax.numpy as jnp
import numpy as np
import optax

from reach_jax._util import mjx as _mjx
from reach_jax._util.linalg import full_precision
from reach_jax.balance.controller import DesignParams
from reach_jax.balance.tune import TuneResult, descend, design_to_params, log_bounds, params_to_design
from reach_jax.errors import InvalidParameterError
from reach_jax.humanoid import removal
from reach_jax.humanoid import sequence as hseq
from reach_jax.humanoid import sim as hsim


@dataclasses.dataclass(frozen=True)
class WindowLoss:
    """Static settings of the tuning loss: the window (in motion segments) and the weights."""

    start_segment: float = 2.0
    segments: float = 1.5
    margin: float = 0.04
    w_u: float = 0.05


BOUNDS = {"wn": (1.0, 60.0), "zeta": (0.2, 2.0), "wn_obs": (2.0, 150.0), "zeta_obs": (0.2, 2.0), "kp": (1e-4, None),
          "ki": (1e-3, 20.0)}  # fmt: skip
"""The box :func:`tune` projects onto (wider than the pendulum's :data:`reach_jax.balance.tune.BOUNDS`), one
(lo, hi) per field of ``TUNED``. k_p's upper end is set per robot by ``tune``: 0.5/|D|, D its ZMP feedthrough
(eq. 3.2)."""


@full_precision
def loss(theta, sim, mx, keys_qpos, keys_ff, xy, masses, u_max, w: WindowLoss, prefix_theta=None):
    """Mean window loss over lanes for log-design ``theta`` (12,). Pure.

    The prefix before the window runs the design ``prefix_theta`` (default ``theta``), without gradient.
    """
    c = removal.controller(sim, params_to_design(theta, u_max))
    pre = None if prefix_theta is None else removal.controller(sim, params_to_design(prefix_theta, u_max))
    start = int(round((sim.options.settle + w.start_segment * sim.options.segment) / sim.dt))
    length = int(round(w.segments * sim.options.segment / sim.dt))
    tr = jax.vmap(lambda k, f, q, m: hseq.window_trace(sim, mx, c, k, f, q, m, start, length, pre), (0, 0, 0, 0))(
        keys_qpos, keys_ff, xy, masses
    )
    short = jax.nn.relu(w.margin - tr.margin) / w.margin
    return jnp.mean(short**2) + w.w_u * jnp.mean((tr.u / u_max) ** 2)


@functools.cache
def _value_and_grad(sim, w: WindowLoss):
    def vg(theta, mx, keys_qpos, keys_ff, xy, masses, u_max):
        f = lambda th: loss(th, sim, mx, keys_qpos, keys_ff, xy, masses, u_max, w)  # noqa: E731
        g, v = jax.jacfwd(lambda th: (f(th), f(th)), has_aux=True)(theta)
        return v, g

    return _mjx.jit(vg)


def tune(
    sim: hsim.RemovalSim,
    at,
    masses,
    steps: int = 10,
    lr: float = 0.1,
    init: DesignParams | None = None,
    window: WindowLoss = WindowLoss(),
    progress: bool = True,
) -> TuneResult:
    """Tune the balance design by adam on the window loss over boxes at (N, 2) ``at`` with ``masses`` (N,).

    k_p is kept below 0.5/|D| (D the plant's ZMP feedthrough, eq. 3.2), where the
    algebraic loop through the feedthrough would close; the best iterate is returned.
    """
    if steps < 1:
        raise InvalidParameterError(f"steps={steps!r} must be at least 1")
    at = np.atleast_2d(np.asarray(at, np.float64))
    masses = np.broadcast_to(np.asarray(masses, np.float64), (at.shape[0],))
    keys, ff, xy = removal.prepare(sim, at, masses)
    f32 = lambda a: jnp.asarray(a, hsim.sim_dtype())  # noqa: E731
    init = init or removal.design(sim)
    u_max = f32(init.u_max)
    theta = f32(design_to_params(init))
    d_ft = max(abs(float(removal.controller(sim).plant_d.D[i])) for i in range(2))
    lo, hi = log_bounds(hsim.sim_dtype(), {**BOUNDS, "kp": (BOUNDS["kp"][0], 0.5 / d_ft)})
    theta = jnp.clip(theta, lo, hi)
    args = (hsim.mjx_model(sim), f32(keys.qpos), ff, f32(xy), f32(masses), u_max)
    fn = _value_and_grad(sim, window)
    t0 = time.perf_counter()
    compiled = fn.lower(theta, *args).compile()
    t_compile = time.perf_counter() - t0
    opt = optax.chain(optax.clip_by_global_norm(1.0), optax.adam(lr))
    best, history, seconds = descend(lambda th: compiled(th, *args), theta, opt, lo, hi, steps,
                                     "tuning humanoid gains", progress)  # fmt: skip
    return TuneResult(design=params_to_design(best, u_max), history=history, seconds=seconds, compile_seconds=t_compile)
