"""Outcome of a balance rollout: peak and RMS ZMP, settling, support-polygon margin, foot lift and slip, divergence.

Every check is written so that a NaN fails it (``~(x <= tol)``, never ``x > tol`` for "bad"): a diverged
simulation must never read as balanced.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from reach_jax.balance.model import BalanceModelSpec
from reach_jax.balance.scenario import Scenario
from reach_jax.balance.trace import Trace
from reach_jax.balance.zmp import MIN_NORMAL_FORCE
from reach_jax.errors import InvalidParameterError


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Outcome:
    """Per-scenario outcome (scalars; a leading batch axis when computed under vmap). Units: m, s.

    Ticks without ground contact (ΣF_z below :data:`~reach_jax.balance.zmp.MIN_NORMAL_FORCE`) have no ZMP: they
    count as outside the support and out of the settling band, and the ZMP statistics skip them. A diverged
    lane has NaN for every float and fails every check.

    Attributes:
        peak_zmp: max over time of ‖ZMP‖ (the ZMP reference is 0, the ankle point).
        peak_zmp_xy: (2,) max over time of |x_zmp| and |y_zmp|.
        rms_zmp: RMS over time of ‖ZMP‖.
        final_zmp: ‖ZMP‖ averaged over the last 0.1 s.
        settling_time: time after the scenario's last event until ‖ZMP‖ stays
            within the band; NaN if it never settles within the rollout.
        settled: whether it settled.
        min_margin: smallest signed distance of the ZMP to the support polygon's
            edge (positive inside; −inf if the feet left the floor).
        inside_support: min_margin > 0 at all times.
        max_foot_lift: highest sole corner above rest; foot_lifted: not within the tolerance.
        max_slip: largest horizontal drift of the feet; slipped: not within the tolerance.
        diverged: a non-finite value anywhere in the trajectory (the simulation blew up).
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
    diverged: jax.Array


def diverged(traj) -> jax.Array:
    """True where any float leaf of ``traj`` (a pytree with time on axis 0 of each leaf) is non-finite.

    Unbatched: a scalar; vmap over lanes.
    """
    leaves = [x for x in jax.tree.leaves(traj) if jnp.issubdtype(jnp.asarray(x).dtype, jnp.inexact)]
    return jnp.any(jnp.stack([~jnp.all(jnp.isfinite(x)) for x in leaves]))


def outcome(
    traj: Trace,
    s: Scenario,
    spec: BalanceModelSpec,
    band: float = 0.005,
    lift_tol: float = 0.002,
    slip_tol: float = 0.005,
) -> Outcome:
    """Metrics of one rollout (vmap over a batch). ``band`` is the settling band on ‖ZMP‖ in metres."""
    bad = diverged(traj)
    t = traj.t
    n = t.shape[0]
    # the ZMP exists where the feet carry load (zmp_from_sensors returns 0 elsewhere, which would read as ideal)
    has_zmp = (traj.fz >= MIN_NORMAL_FORCE) & jnp.all(jnp.isfinite(traj.zmp), axis=-1)
    zmp = jnp.where(has_zmp[:, None], traj.zmp, jnp.nan)
    norm = jnp.linalg.norm(zmp, axis=-1)  # NaN where undefined
    dt = t[1] - t[0] if n > 1 else jnp.asarray(spec.dt, t.dtype)
    n_last = jnp.maximum(1, jnp.round(0.1 / dt)).astype(int)
    idx = jnp.arange(n)
    tail = idx >= n - n_last
    final = jnp.linalg.norm(jnp.nanmean(jnp.where(tail[:, None], zmp, jnp.nan), axis=0))
    band = jnp.maximum(band, 3 * s.noise_std)
    event = s.last_event()
    out = ~(norm <= band) & (t >= event)  # NaN (no ZMP) is outside the band
    last_out = jnp.max(jnp.where(out, idx, -1))
    settled = (last_out < n - 1) & ~bad
    t_settle = jnp.where(last_out >= 0, t[jnp.minimum(last_out + 1, n - 1)] - event, 0.0)
    margin = jnp.where(has_zmp, traj.margin, -jnp.inf)
    lift, slip = jnp.max(traj.foot_lift), jnp.max(traj.slip)
    nan = jnp.asarray(jnp.nan, norm.dtype)
    f = lambda x: jnp.where(bad, nan, x)  # noqa: E731
    return Outcome(
        peak_zmp=f(jnp.nanmax(norm)),
        peak_zmp_xy=f(jnp.nanmax(jnp.abs(zmp), axis=0)),
        rms_zmp=f(jnp.sqrt(jnp.nanmean(norm**2))),
        final_zmp=f(final),
        settling_time=jnp.where(settled, jnp.maximum(t_settle, 0.0), nan),
        settled=settled,
        min_margin=f(jnp.min(margin)),
        inside_support=jnp.all(margin > 0) & ~bad,
        max_foot_lift=f(lift),
        foot_lifted=~(lift <= lift_tol) | bad,
        max_slip=f(slip),
        slipped=~(slip <= slip_tol) | bad,
        diverged=bad,
    )


def outcomes(traj: Trace, s: Scenario, spec: BalanceModelSpec, **kw) -> Outcome:
    """:func:`outcome` over a batch (leading axis of ``traj`` and ``s``)."""
    return jax.vmap(lambda tr, sc: outcome(tr, sc, spec, **kw))(traj, s)


def as_dict(o: Outcome) -> dict:
    """An unbatched :class:`Outcome` as JSON-ready Python values (a non-finite float → None)."""

    def f(x):
        v = float(x)
        return v if math.isfinite(v) else None

    return {
        "diverged": bool(o.diverged),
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


def event_responses(t, zmp, events, end: float, band: float = 0.003, tail: float = 1.0) -> list[dict]:
    """How the ZMP answers each event of a timeline (e.g. :data:`~reach_jax.balance.scenario.FIG15_EVENTS`).

    One lane, on the host: ``t`` (T,) s and ``zmp`` (T, 2) m of a :class:`~reach_jax.balance.trace.Trace`;
    ``events`` a sequence of (name, time s); ``end`` (s) closes the last window. The window of an event runs
    to the next event. Per event: ``peak_m`` the largest ‖ZMP‖ in the window and ``t_peak_s`` its delay;
    ``settled_s`` the delay after which ‖ZMP‖ stays within ``band`` m to the window's end (NaN where it is
    outside at the end: it did not return); ``final_m`` ‖mean ZMP‖ over the window's last ``tail`` s.
    """
    t, zmp = np.asarray(t, np.float64), np.asarray(zmp, np.float64)
    norm = np.linalg.norm(zmp, axis=-1)
    times = [float(e[1]) for e in events] + [float(end)]
    out = []
    for (name, t0), t1 in zip(events, times[1:]):
        w = (t >= t0) & (t < t1)
        if not np.any(w):
            raise InvalidParameterError(f"event {name!r} at {t0} s: no sample in its window [{t0}, {t1}) s")
        tw, nw = t[w], norm[w]
        k = int(np.nanargmax(np.where(np.isfinite(nw), nw, -np.inf)))
        outside = np.flatnonzero(~(nw <= band))
        if outside.size == 0:
            settled = 0.0
        elif outside[-1] == nw.size - 1:
            settled = float("nan")
        else:
            settled = float(tw[outside[-1] + 1] - t0)
        last = w & (t >= t1 - tail)
        out.append({"event": name, "t_s": float(t0), "peak_m": float(nw[k]), "t_peak_s": float(tw[k] - t0),
                    "settled_s": settled, "final_m": float(np.linalg.norm(np.mean(zmp[last], axis=0)))})  # fmt: skip
    return out
