"""Outcome of a balance rollout: peak and RMS ZMP, settling, support-polygon margin, foot lift and slip."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from reach_jax.balance.model import BalanceModelSpec
from reach_jax.balance.rollout import Trajectory
from reach_jax.balance.scenario import Scenario


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Outcome:
    """Per-scenario outcome (scalars; a leading batch axis when computed under vmap). Units: m, s.

    Attributes:
        peak_zmp: max over time of ‖ZMP‖ (the ZMP reference is 0, the ankle point).
        peak_zmp_xy: (2,) max over time of |x_zmp| and |y_zmp|.
        rms_zmp: RMS over time of ‖ZMP‖.
        final_zmp: ‖ZMP‖ averaged over the last 0.1 s.
        settling_time: time after the scenario's last event until ‖ZMP‖ stays
            within the band; NaN if it never settles within the rollout.
        settled: whether it settled.
        min_margin: smallest signed distance of the ZMP to the support polygon's
            edge (positive inside).
        inside_support: min_margin > 0 at all times.
        max_foot_lift: highest sole corner above rest; foot_lifted: above the tolerance.
        max_slip: largest horizontal drift of the feet; slipped: above the tolerance.
    """

    peak_zmp: jax.Array
    peak_zmp_xy: jax.Array
    rms_zmp: jax.Array
    final_zmp: jax.Array
    settling_time: jax.Array
    settled: jax.Array
    min_margin: jax.Array
    inside_support: jax.Array
    max_foot_lift: jax.Array
    foot_lifted: jax.Array
    max_slip: jax.Array
    slipped: jax.Array


def support_margin(zmp: jax.Array, polygon) -> jax.Array:
    """Signed distance (m) of ``zmp`` (..., 2) to the edge of the rectangle (x_min, x_max, y_min, y_max)."""
    x0, x1, y0, y1 = polygon
    x, y = zmp[..., 0], zmp[..., 1]
    return jnp.minimum(jnp.minimum(x - x0, x1 - x), jnp.minimum(y - y0, y1 - y))


def outcome(
    traj: Trajectory,
    s: Scenario,
    spec: BalanceModelSpec,
    band: float = 0.005,
    lift_tol: float = 0.002,
    slip_tol: float = 0.005,
) -> Outcome:
    """Metrics of one rollout (vmap over a batch). ``band`` is the settling band on ‖ZMP‖ in metres."""
    norm = jnp.linalg.norm(traj.zmp, axis=-1)
    t = traj.t
    dt = t[1] - t[0] if t.shape[0] > 1 else jnp.asarray(spec.dt, t.dtype)
    n_last = jnp.maximum(1, jnp.round(0.1 / dt)).astype(int)
    idx = jnp.arange(t.shape[0])
    tail = idx >= t.shape[0] - n_last
    final = jnp.linalg.norm(jnp.sum(jnp.where(tail[:, None], traj.zmp, 0), 0) / jnp.sum(tail))
    band = jnp.maximum(band, 3 * s.noise_std)
    event = s.last_event()
    out = (norm > band) & (t >= event)
    last_out = jnp.max(jnp.where(out, idx, -1))
    settled = last_out < t.shape[0] - 1
    t_settle = jnp.where(last_out >= 0, t[jnp.minimum(last_out + 1, t.shape[0] - 1)] - event, 0.0)
    margin = support_margin(traj.zmp, spec.support_polygon())
    return Outcome(
        peak_zmp=jnp.max(norm),
        peak_zmp_xy=jnp.max(jnp.abs(traj.zmp), axis=0),
        rms_zmp=jnp.sqrt(jnp.mean(norm**2)),
        final_zmp=final,
        settling_time=jnp.where(settled, jnp.maximum(t_settle, 0.0), jnp.nan),
        settled=settled,
        min_margin=jnp.min(margin),
        inside_support=jnp.min(margin) > 0,
        max_foot_lift=jnp.max(traj.foot_lift),
        foot_lifted=jnp.max(traj.foot_lift) > lift_tol,
        max_slip=jnp.max(traj.slip),
        slipped=jnp.max(traj.slip) > slip_tol,
    )


def outcomes(traj: Trajectory, s: Scenario, spec: BalanceModelSpec, **kw) -> Outcome:
    """:func:`outcome` over a batch (leading axis of ``traj`` and ``s``)."""
    return jax.vmap(lambda tr, sc: outcome(tr, sc, spec, **kw))(traj, s)


def as_dict(o: Outcome) -> dict:
    """An unbatched :class:`Outcome` as JSON-ready Python values (NaN settling → None)."""
    import math

    def f(x):
        v = float(x)
        return None if math.isnan(v) else v

    return {
        "peak_zmp_m": f(o.peak_zmp),
        "peak_zmp_x_m": f(o.peak_zmp_xy[0]),
        "peak_zmp_y_m": f(o.peak_zmp_xy[1]),
        "rms_zmp_m": f(o.rms_zmp),
        "final_zmp_m": f(o.final_zmp),
        "settling_time_s": f(o.settling_time),
        "settled": bool(o.settled),
        "min_support_margin_m": f(o.min_margin),
        "inside_support": bool(o.inside_support),
        "max_foot_lift_m": f(o.max_foot_lift),
        "foot_lifted": bool(o.foot_lifted),
        "max_slip_m": f(o.max_slip),
        "slipped": bool(o.slipped),
    }
