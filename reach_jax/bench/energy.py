"""``reach-jax bench energy``: the energy objective (§2.3) against the displacement objective.

On the same random reachable targets, each objective's posture is solved with
:func:`reach_jax.solve_pelvis` and both postures are scored with the *exact*
energy measure (``smoothing=0``). Reported: the energy saved by the
energy-optimal posture (median and worst over lanes valid for both), the
lanes where it is not lower, the valid fractions, targets/s of each objective
(compile and run apart), and the throughput of the implicit derivative
dΘ*/dT (vmapped ``jax.jacfwd``).
"""

from __future__ import annotations

import dataclasses
import statistics

import jax
import jax.numpy as jnp
import numpy as np

from reach_jax.batch import solve_pelvis
from reach_jax.bench.targets import reachable_targets
from reach_jax.bench.timing import environment, fmt_row, row_from_times, time_compiled, time_eager
from reach_jax.energy import EnergyOptions
from reach_jax.posture import energies_of_postures
from reach_jax.robot import drc_hubo
from reach_jax.selection import solve_pelvis_one
from reach_jax.solver import SolverOptions
from reach_jax.status import Status


def bench_energy(
    n: int = 1000,
    payloads=(0.0, 5.0),
    dtype: str = "float32",
    repeat: int = 3,
    measure: str = "positive",
    grad_batch: int = 1000,
    grad_objectives=("displacement", "energy"),
    plot=None,
    log=print,
) -> dict:
    """Run the comparison; return {"env", "dtype", "rows", "savings"} (JSON-ready; the dΘ*/dT figures are rows too).

    ``plot``: a path to save a scatter of each lane's energy, displacement
    posture against energy posture, one panel per payload.
    """
    dt = jnp.dtype(dtype)
    robot = drc_hubo()
    r = robot.astype(dt)
    T, l0 = reachable_targets(robot, n, seed=3)
    T, l0 = T.astype(dt), l0.astype(dt)
    eopt = EnergyOptions(measure=measure)
    exact = dataclasses.replace(eopt, smoothing=0.0)
    rows, savings, scatter = [], [], []

    for payload in payloads:

        def score(theta, payload=payload):
            zero = jnp.zeros(3, dt)
            return energies_of_postures(theta, jnp.asarray(T), zero, jnp.asarray(payload, dt), r, "right", exact)

        sols = {}
        for objective in ("displacement", "energy"):
            opts = SolverOptions(objective=objective, energy=eopt)
            ts, sol, first = time_eager(
                lambda o=opts, p=payload: solve_pelvis(T, l0, robot=robot, options=o, payload=p), repeat
            )
            med = statistics.median(ts)
            ok = float(np.mean(Status.is_ok(sol.status)))
            row = row_from_times(f"solve_pelvis, {objective} objective, {payload:g} kg", n, max(first - med, 0.0),
                                 ts, group="energy", note=f"ok {ok:.1%}")  # fmt: skip
            rows.append(row)
            log(fmt_row(row))
            sols[objective] = sol
        both = Status.is_ok(sols["displacement"].status) & Status.is_ok(sols["energy"].status)
        e_d = np.asarray(score(sols["displacement"].theta))[both]
        e_e = np.asarray(score(sols["energy"].theta))[both]
        saved = e_d - e_e
        rel = saved / np.maximum(e_d, 1e-9)
        tol = 3.0 * eopt.smoothing  # the smoothing's bound, both legs
        worse = saved < -tol
        big = e_d > 10.0  # relative figures only where the displacement posture costs > 10 J
        entry = dict(
            payload_kg=payload,
            measure=measure,
            lanes_valid_both=int(both.sum()),
            energy_displacement_J_median=float(np.median(e_d)),
            energy_energy_J_median=float(np.median(e_e)),
            saved_J_median=float(np.median(saved)),
            saved_J_worst=float(np.min(saved)),
            saved_rel_median=float(np.median(rel[big])) if big.any() else None,
            saved_rel_worst=float(np.min(rel[big])) if big.any() else None,
            lanes_energy_higher=int(worse.sum()),
            tolerance_J=tol,
            cost_ratio=rows[-2].per_s / rows[-1].per_s,
        )
        savings.append(entry)
        scatter.append((payload, e_d, e_e))
        log(f"  saved by the energy posture ({measure} work, payload {payload} kg, {entry['lanes_valid_both']} lanes):"
            f" median {entry['saved_J_median']:.1f} J of {entry['energy_displacement_J_median']:.1f} J"
            f" ({(entry['saved_rel_median'] or 0):.0%}), worst {entry['saved_J_worst']:.2f} J;"
            f" higher by > {tol:.0f} J on {entry['lanes_energy_higher']} lanes;"
            f" energy objective {entry['cost_ratio']:.0f}× slower")  # fmt: skip

    grad = None
    if grad_batch:
        m = min(grad_batch, n)
        args = (jnp.asarray(T[:m]), jnp.asarray(l0[:m]))
        grad = []
        for objective in grad_objectives:
            opts = SolverOptions(objective=objective, energy=eopt)

            @jax.jit
            def jac(Ts, ls, opts=opts):
                def one(t, l):
                    return jax.jacfwd(
                        lambda x: solve_pelvis_one(x, l, jnp.zeros(3, dt), jnp.ones(3, dt), r, "right", opts).theta
                    )(t)

                return jax.vmap(one)(Ts, ls)

            c, ts, out = time_compiled(jac, args, repeat)
            med = statistics.median(ts)
            finite = bool(np.all(np.isfinite(np.asarray(out))))
            ok = "all finite" if finite else "NOT all finite"
            grad.append(row_from_times(f"dΘ*/dT ({objective}), jacfwd", m, c, ts, group="energy", note=ok))
            log(fmt_row(grad[-1]))
    if plot is not None:
        from reach_jax.plotting import plot_energy_savings

        plot_energy_savings(plot, scatter, measure)
        log(f"  wrote {plot}")
    rows = [dataclasses.asdict(x) for x in rows + (grad or [])]
    return {"env": environment(), "dtype": dtype, "rows": rows, "savings": savings}
