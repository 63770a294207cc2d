"""The Levenberg–Marquardt KKT solve of the pelvis tasks (eq. 2.9–2.12, Fig. 4).

Unknowns Q = (θ1, θ2, θ3, λ_1..λ_m), one λ per hand (m = 1, or 2 for
two-hand reaching, Fig. 7c). Residual X = h(Q) (eq. 2.9), error Q_e = −h(Q),
step (eq. 2.11, Gauss–Newton meant: docs/derivations.md#eq-211-gauss-newton-step)

    ΔQ = (Jᵀ W_E J + W_N)⁻¹ Jᵀ W_E Q_e,    J = ∂h/∂Q,

with closed-form derivatives of eq. 2.6 and an unrolled LDLᵀ solve.

Extensions over the paper, all inside a fixed iteration budget (no
``while_loop``, so a vmapped batch costs ``max_iter`` iterations per lane):

* Pelvis bounds by an active set: a variable that a step pushes past its
  bound is clipped and its stationarity row is replaced by θ_i = bound; it is
  released when its bound multiplier (the stationarity residual) has the
  wrong sign.
* A step-length limit ``max_step`` (per component, m or rad) keeps the first
  steps from jumping to a far KKT branch.
* A second-order test (Finsler: the Lagrangian Hessian plus a large penalty
  on the constraint normals is positive definite), so that a maximum or saddle
  of f on g = 0 is reported as ``NOT_MINIMUM`` and never as converged.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from reach_jax._util import linalg
from reach_jax._util.validate import in_range
from reach_jax.energy import EnergyOptions
from reach_jax.errors import UnknownNameError
from reach_jax.posture import constraint_terms, shoulder_terms
from reach_jax.status import Status


@dataclasses.dataclass(frozen=True)
class SolverOptions:
    """Static settings of the pelvis LM solve (hashable; changing one recompiles).

    Why the defaults are what they are, with the measurements behind them: benchmarks/RESULTS.md,
    "Solver settings".

    Attributes:
        max_iter: fixed number of LM iterations per lane; None: 12, and 30 for the signed energy (the
            paper's criterion), whose optimum lies on the bounds.
        damping: W_N = damping · I of eq. 2.11.
        residual_weights: diagonal of W_E (eq. 2.11–2.12), length 3 + m, or None for identity.
        max_step: largest |Δθ_i| of one step (m for θ1, rad for θ2, θ3).
        tol: convergence tolerance on the scaled KKT residual; None: 1e-5 for float32, 1e-10 for float64.
        reach_tol: slack (m) of the infeasibility certificate (:func:`certainly_unreachable`).
        unroll: unroll factor of the iteration loop (a speed knob).
        track_iterations: record the iteration at which the convergence test first held (else
            ``iterations`` is −1); off by default, as it slows the loop.
        starts: 1 runs LM from one start only (the paper, from Θ0); 2 adds the fallback start
            (:func:`combine_starts`). The method is local: a converged lane is a constrained *local*
            minimum (KKT and second-order conditions). For the displacement objective the second start
            runs in every lane and the lower of two valid minima is kept; for the energy objectives the
            batched :func:`reach_jax.solve_pelvis` on the CPU re-runs only the failed lanes (same results).
        start: the first start: "theta0" (Θ0 clipped to the bounds), "height" (Θ0 with θ1 moved onto the
            constraint, :func:`_height_start`), "grid" (the best node of a coarse pitch × yaw search with
            the height in closed form, :func:`_grid_start`), "displacement" (the displacement-optimal
            posture, solved first in the same lane) or "auto" ("theta0"; "grid" for the signed energy).
            The fallback start is "grid" for the displacement objective and "displacement" for the
            energy ones after "theta0", and "theta0" after the others.
        objective: what f of the KKT system minimises (§2.3): "displacement", f = Σ W_S,i (θ_i − θ0_i)²
            (eq. 2.17); "energy", f = E/E_unit + energy_reg·(displacement), E the energy of
            :func:`reach_jax.energy.posture_energy` and E_unit = m_total·g·1 m
            (:meth:`EnergyOptions.scale`); "weighted", f = displacement + energy_weight·E/E_unit.
        energy_weight: weight of the energy term for "weighted".
        energy_reg: weight of the displacement term for "energy": gravity barely loads yaw, so without
            it the minimum is not isolated (the second-order test fails).
        energy: the energy model, measure and profile (:class:`EnergyOptions`).
        grid: nodes per axis of the "grid" start (:func:`_grid_start`).
        implicit_diff: differentiate the solution by the implicit function theorem on the KKT system
            (:mod:`reach_jax.implicit`); False differentiates through the unrolled LM iterations
            (slower, and less accurate for a small ``max_iter``).
    """

    max_iter: int | None = None
    damping: float = 1e-9
    residual_weights: tuple[float, ...] | None = None
    max_step: float = 0.35
    tol: float | None = None
    reach_tol: float = 1e-3
    unroll: int = 1
    track_iterations: bool = False
    starts: int = 2
    start: str = "auto"
    objective: str = "displacement"
    energy_weight: float = 1.0
    energy_reg: float = 1e-2
    energy: EnergyOptions = EnergyOptions()
    implicit_diff: bool = True
    grid: int = 9

    def __post_init__(self):
        if self.objective not in OBJECTIVES:
            raise UnknownNameError(f"SolverOptions.objective: {self.objective!r} is not one of {OBJECTIVES}")
        if self.start not in STARTS:
            raise UnknownNameError(f"SolverOptions.start: {self.start!r} is not one of {STARTS}")
        if self.max_iter is None:  # frozen: resolve the default once, so equal settings hash equal
            object.__setattr__(self, "max_iter", 30 if self._signed_energy() else 12)
        r = functools.partial(in_range, "SolverOptions")
        r("max_iter", self.max_iter, 1, integer=True)
        r("unroll", self.unroll, 1, integer=True)
        r("starts", self.starts, 1, 2, integer=True)
        r("grid", self.grid, 2, integer=True)
        r("damping", self.damping, 0.0)
        r("max_step", self.max_step, 0.0, low_open=True)
        r("reach_tol", self.reach_tol, 0.0)
        r("energy_weight", self.energy_weight, 0.0)
        r("energy_reg", self.energy_reg, 0.0)
        if self.tol is not None:
            r("tol", self.tol, 0.0, low_open=True)
        if self.residual_weights is not None:
            for w in self.residual_weights:
                r("residual_weights", w, 0.0, low_open=True)

    def _signed_energy(self) -> bool:
        return self.objective != "displacement" and self.energy.measure == "signed"

    def first_start(self) -> str:
        """The start "auto" resolves to: "grid" for the signed energy, else "theta0"; or ``start`` itself."""
        if self.start != "auto":
            return self.start
        return "grid" if self._signed_energy() else "theta0"

    def fallback_start(self) -> str:
        """The second start: after "theta0", "grid" (displacement objective) or "displacement"; else "theta0"."""
        if self.first_start() != "theta0":
            return "theta0"
        return "grid" if self.objective == "displacement" else "displacement"

    def objective_weights(self) -> tuple[float, float]:
        """(weight of the displacement term, weight of E/E_unit) of f."""
        return {
            "displacement": (1.0, 0.0),
            "energy": (self.energy_reg, 1.0),
            "weighted": (1.0, self.energy_weight),
        }[self.objective]

    def tolerance(self, dtype) -> float:
        if self.tol is not None:
            return self.tol
        return 1e-5 if jnp.finfo(dtype).bits == 32 else 1e-10


OBJECTIVES = ("displacement", "energy", "weighted")
STARTS = ("auto", "theta0", "height", "displacement", "grid")


def _dot3(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


class _Problem:
    """The data of one lane, as lists of scalars (see posture.py)."""

    def __init__(self, targets, l0, theta0, weights, d12, lb, theta01, lo, hi, w_disp=1.0, extra=None):
        self.m = len(l0)
        self.T, self.l0, self.d12 = targets, l0, d12
        self.th0, self.w = theta0, weights
        self.lb, self.theta01, self.lo, self.hi = lb, theta01, lo, hi
        self.w_disp, self.extra = w_disp, extra

    def objective_terms(self, th):
        """f, ∇f (list 3) and ∇²f (3×3 lists): the weighted displacement (2.17) plus the extra term."""
        wd = self.w_disp
        f = sum(wd * self.w[i] * (th[i] - self.th0[i]) ** 2 for i in range(3))
        grad = [2.0 * wd * self.w[i] * (th[i] - self.th0[i]) for i in range(3)]
        hess = [[(2.0 * wd * self.w[i]) if i == k else 0.0 for k in range(3)] for i in range(3)]
        if self.extra is not None:
            fe, ge, he = self.extra(th)
            f = f + fe
            grad = [grad[i] + ge[i] for i in range(3)]
            hess = [[hess[i][k] + he[i][k] for k in range(3)] for i in range(3)]
        return f, grad, hess

    def lagrangian_terms(self, th, lam, one=None):
        """Stationarity (list 3), Lagrangian Hessian (3×3), constraint values and gradients."""
        cons = [
            constraint_terms(th, self.T[j], self.l0[j], self.d12[j], self.lb, self.theta01, one) for j in range(self.m)
        ]
        _, fgrad, fhess = self.objective_terms(th)
        stat, hess = [], [[None] * 3 for _ in range(3)]
        for i in range(3):
            s = fgrad[i]
            for j in range(self.m):
                s = s - lam[j] * cons[j][1][i]
            stat.append(s)
            for k in range(3):
                v = fhess[i][k]
                for j in range(self.m):
                    v = v - lam[j] * cons[j][2][i][k]
                hess[i][k] = v
        return stat, hess, [c[0] for c in cons], [c[1] for c in cons]

    def rows(self, th, act, stat, hess, dgs):
        """Rows of h(Q) (eq. 2.9) and J = ∂h/∂Q with active bounds as θ_i = bound (n and n×n lists)."""
        zero = jnp.zeros_like(th[0])
        h, J = [], []
        for i in range(3):
            active = act[i] != 0
            bound = jnp.where(act[i] > 0, self.hi[i], self.lo[i])
            h.append(jnp.where(active, th[i] - bound, stat[i]))
            row = [jnp.where(active, 1.0 if k == i else 0.0, hess[i][k]) for k in range(3)]
            row += [jnp.where(active, zero, -dgs[j][i]) for j in range(self.m)]
            J.append(row)
        for j in range(self.m):
            J.append(list(dgs[j]) + [zero] * self.m)
        return h, J


def _lm_step(h, J, w_e, damping, one):
    """ΔQ = (Jᵀ W_E J + W_N)⁻¹ Jᵀ W_E (−h), eq. 2.11, unrolled (normal equations kept, see linalg.keep)."""
    n = len(h)
    wj = [[J[r][c] * w_e[r] for c in range(n)] for r in range(n)]
    A = [[None] * n for _ in range(n)]
    for a in range(n):
        for b in range(a + 1):
            v = sum(wj[r][a] * J[r][b] for r in range(n))
            if a == b:
                v = v + damping
            A[a][b] = A[b][a] = v
    rhs = [-sum(wj[r][a] * h[r] for r in range(n)) for a in range(n)]
    flat = linalg.keep([A[a][b] for a in range(n) for b in range(a + 1)] + rhs, one)
    k = 0
    for a in range(n):
        for b in range(a + 1):
            A[a][b] = A[b][a] = flat[k]
            k += 1
    return linalg.keep(linalg.spd_solve(A, flat[k:]), one)


def _second_order_ok(hess, dgs, act, rho=1e3):
    """Finsler test: H + ρ·s·(Σ n_j n_jᵀ + Σ_active e_i e_iᵀ) ≻ 0, n_j the unit constraint normals."""
    scale = 1.0 + jnp.maximum(jnp.maximum(jnp.abs(hess[0][0]), jnp.abs(hess[1][1])), jnp.abs(hess[2][2]))
    A = [[hess[i][k] for k in range(3)] for i in range(3)]
    for dg in dgs:
        inv = 1.0 / jnp.maximum(_dot3(dg, dg), 1e-30)
        for i in range(3):
            for k in range(3):
                A[i][k] = A[i][k] + rho * scale * dg[i] * dg[k] * inv
    for i in range(3):
        A[i][i] = A[i][i] + jnp.where(act[i] != 0, rho * scale, 0.0)
    _, d = linalg.ldl(A)
    return (d[0] > 0) & (d[1] > 0) & (d[2] > 0)


class PelvisProblem(NamedTuple):
    """One lane of the reduced problem (eq. 2.7–2.9) for m hands, as lists of scalars (unrolled by hand).

    Attributes:
        targets: m lists of 3 target coordinates (metres, world frame).
        l0: m shoulder-to-target distances (metres).
        theta0, weights: 3 scalars each: the initial posture Θ0 and W_S of eq. 2.17.
        d12: m signed shoulder offsets (metres, :meth:`~reach_jax.robot.HumanoidModel.d12_signed`).
        lb, theta01: scalars (metres): the model's lb and θ01 (Fig. 2).
        lo, hi: 3 scalars each: the pelvis bounds.
    """

    targets: list
    l0: list
    theta0: list
    weights: list
    d12: list
    lb: Any
    theta01: Any
    lo: list
    hi: list


class LMResult(NamedTuple):
    """What :func:`lm_pelvis` returns for one lane.

    Attributes:
        theta: (3,) Θ*; lam: (m,) the multipliers λ of eq. 2.9 (sign convention of 2.9.1).
        active: (3,) int8 active bounds (−1 lower, +1 upper, 0 free).
        status: int32 :class:`~reach_jax.status.Status` code.
        iterations: the first iteration at which the convergence test held (else max_iter), or −1 unless
            ``SolverOptions(track_iterations=True)``.
        kkt: the scaled KKT error (dimensionless). objective: f(Θ*), the objective of eq. 2.7.1/2.17.
    """

    theta: jax.Array
    lam: jax.Array
    active: jax.Array
    status: jax.Array
    iterations: jax.Array
    kkt: jax.Array
    objective: jax.Array


def lm_pelvis(problem: PelvisProblem, options: SolverOptions, extra=None) -> LMResult:
    """One lane of the bounded KKT–LM solve (eq. 2.10–2.12) of ``problem``.

    Args:
        problem: the lane's data (:class:`PelvisProblem`).
        options: the solver settings.
        extra: None, or a function of Θ (list of 3 scalars) returning the
            value, gradient (list 3) and Hessian (3×3 lists) of an objective
            term added to f (the energy term, already weighted). The
            displacement term is weighted by ``options.objective_weights()[0]``.
    """
    targets, l0, theta0, weights, d12, lb, theta01, lo, hi = problem
    w_disp, w_energy = options.objective_weights()
    if (extra is None) != (w_energy == 0.0):
        raise ValueError(f"objective {options.objective!r} needs extra={'a function' if w_energy else 'None'}")
    prob = _Problem(targets, l0, theta0, weights, d12, lb, theta01, lo, hi, w_disp, extra)
    m, n = prob.m, 3 + prob.m
    dtype = jnp.result_type(theta0[0])
    tol = options.tolerance(dtype)
    w_e = list(options.residual_weights) if options.residual_weights is not None else [1.0] * n
    if len(w_e) != n:
        raise ValueError(f"residual_weights must have length {n}")
    # Residual scales for the convergence test: stationarity ~ 2·max W_S·(m or rad) for the
    # displacement, ~ energy weight for E/E_unit (its gradient is O(1) per m or rad); g ~ l0².
    s_scale = 1.0 / jnp.maximum(2.0 * w_disp * jnp.maximum(jnp.maximum(weights[0], weights[1]), weights[2]), w_energy)
    g_scale = [1.0 / jnp.maximum(v * v, 1e-2) for v in l0]

    def release(act, stat):
        """Free active bounds whose multiplier has the wrong sign (θ_i would rather move inside)."""
        return [
            jnp.where(((a < 0) & (s < -tol / s_scale)) | ((a > 0) & (s > tol / s_scale)), 0, a).astype(jnp.int8)
            for a, s in zip(act, stat)
        ]

    def error(act, stat, gs):
        """Scaled KKT error: free stationarity, wrong-signed bound multipliers, constraint values."""
        err = jnp.zeros_like(stat[0])
        for i in range(3):
            wrong_sign = jnp.where(act[i] > 0, jnp.maximum(stat[i], 0.0), jnp.maximum(-stat[i], 0.0))
            err = jnp.maximum(err, jnp.abs(jnp.where(act[i] != 0, wrong_sign, stat[i])) * s_scale)
        for j in range(m):
            err = jnp.maximum(err, jnp.abs(gs[j]) * g_scale[j])
        return err

    one = weights[0] / weights[0]  # a runtime 1 for linalg.keep (weights are validated > 0)

    def body(k, state):
        th, lam, act, it = state
        stat, hess, gs, dgs = prob.lagrangian_terms(th, lam, one)
        act = release(act, stat)
        h, J = prob.rows(th, act, stat, hess, dgs)
        h = h + gs
        if options.track_iterations:
            it = jnp.where((it == options.max_iter) & (error(act, stat, gs) <= tol), k, it)
        dq = _lm_step(h, J, w_e, options.damping, one)
        big = jnp.maximum(jnp.maximum(jnp.abs(dq[0]), jnp.abs(dq[1])), jnp.abs(dq[2]))
        shrink = jnp.minimum(1.0, options.max_step / jnp.maximum(big, 1e-30))
        new_th, new_act = [], []
        for i in range(3):
            t = th[i] + shrink * dq[i]
            new_act.append(jnp.where(t < lo[i], -1, jnp.where(t > hi[i], 1, act[i])).astype(jnp.int8))
            new_th.append(jnp.clip(t, lo[i], hi[i]))
        new_lam = [lam[j] + shrink * dq[3 + j] for j in range(m)]
        return new_th, new_lam, new_act, it

    def run(th):
        zero = jnp.zeros_like(th[0])
        act = [jnp.zeros_like(zero, jnp.int8)] * 3
        lam = [zero] * m
        it0 = jnp.full_like(zero, options.max_iter, jnp.int32)
        th, lam, act, it = lax.fori_loop(0, options.max_iter, body, (th, lam, act, it0), unroll=options.unroll)
        stat, hess, gs, dgs = prob.lagrangian_terms(th, lam, one)  # kept: read by every check below
        (err,) = linalg.keep([error(act, stat, gs)], one)
        kkt_ok = err <= tol
        second_ok = _second_order_ok(hess, dgs, act)
        any_active = (act[0] != 0) | (act[1] != 0) | (act[2] != 0)
        status = jnp.where(
            kkt_ok & second_ok,
            jnp.where(any_active, Status.BOUND_LIMITED, Status.CONVERGED),
            jnp.where(
                infeasible,
                Status.UNREACHABLE,
                jnp.where(kkt_ok, Status.NOT_MINIMUM, Status.MAX_ITER),
            ),
        )
        # computed once (linalg.keep): the two starts' comparison reads them in every output
        status, f = linalg.keep([status.astype(err.dtype), prob.objective_terms(th)[0]], one)
        status = status.astype(jnp.int32)
        if not options.track_iterations:
            it = jnp.full_like(it, -1)
        return LMResult(
            theta=jnp.stack(th, axis=-1),
            lam=jnp.stack(lam, axis=-1),
            active=jnp.stack(act, axis=-1),
            status=status,
            iterations=it,
            kkt=err,
            objective=f,
        )

    infeasible = jnp.zeros((), bool)
    for j in range(m):
        infeasible = infeasible | certainly_unreachable(prob, j, options.reach_tol)
    clipped = [jnp.clip(theta0[i], lo[i], hi[i]) for i in range(3)]

    def start_point(name):
        if name == "theta0":
            return clipped
        if name == "height":
            return _height_start(prob, clipped)
        if name == "grid":
            return _grid_start(prob, clipped, options.grid)
        pre = dataclasses.replace(options, objective="displacement", starts=1, start="theta0")
        th = lm_pelvis(problem, pre).theta
        return [th[..., i] for i in range(3)]

    out = run(start_point(options.first_start()))
    if options.starts > 1:
        alt = run(start_point(options.fallback_start()))
        f = (out.objective, alt.objective) if options.objective == "displacement" else (None, None)
        take = combine_starts(out.status, out.kkt, alt.status, alt.kkt, *f)
        out = LMResult(*(jnp.where(take if v.ndim == take.ndim else take[..., None], a, v) for v, a in zip(out, alt)))
    return out


def needs_fallback(status1):
    """Lanes whose first result is not valid and not certified ``UNREACHABLE``
    (a certificate that does not depend on the start): the candidates for the
    second start. Elementwise; NumPy or JAX arrays."""
    return ~Status.is_ok_jax(status1) & (status1 != Status.UNREACHABLE)


def combine_starts(status1, kkt1, status2, kkt2, f1=None, f2=None):
    """Where the second start's result replaces the first's (elementwise; NumPy or JAX arrays).

    Candidates (:func:`needs_fallback`) take the second result if it is
    valid, or if neither is and its KKT error is smaller. With the objective
    values ``f1``, ``f2`` (the displacement objective: both starts run in every
    lane), a valid second result also replaces a valid first one of larger f:
    the lower of two local minima.
    """
    take = needs_fallback(status1) & (Status.is_ok_jax(status2) | (kkt2 < kkt1))
    if f1 is None:
        return take
    both = Status.is_ok_jax(status1) & Status.is_ok_jax(status2)
    return take | (both & (f2 < f1 - 1e-9 * (1.0 + abs(f1))))


def _height_start(prob: _Problem, th):
    """Θ with θ2, θ3 of ``th`` and θ1 moved (within bounds) to satisfy the first constraint exactly.

    With pitch and yaw fixed, ‖T − P‖ = l0 is a quadratic in θ1 (P_z is linear
    in θ1, eq. 2.6.3): θ1 = T_z − (P_z − θ1) ± √(l0² − ρ²), ρ the horizontal
    distance. A root inside the bounds, the nearer to ``th[0]`` if both are; when
    ρ > l0 (no root), the θ1 that brings the shoulder level with the target.
    A first-order step from a standing start cannot find such height moves when
    ∂g/∂θ1 = 0 (target level with the shoulder), which is why this second
    start exists.
    """
    P, _, _ = shoulder_terms(th, prob.d12[0], prob.lb, prob.theta01)
    T, l0 = prob.T[0], prob.l0[0]
    rho2 = (T[0] - P[0]) ** 2 + (T[1] - P[1]) ** 2
    disc = l0 * l0 - rho2
    root = jnp.sqrt(jnp.maximum(disc, 0.0))
    level = th[0] + (T[2] - P[2])
    lo1, hi1 = prob.lo[0], prob.hi[0]
    a, b = level - root, level + root
    fa, fb = (a >= lo1) & (a <= hi1), (b >= lo1) & (b <= hi1)
    a_nearer = jnp.abs(a - th[0]) <= jnp.abs(b - th[0])
    pick_a = (fa & ~fb) | (fa & fb & a_nearer) | (~fa & ~fb & a_nearer)
    near = jnp.clip(jnp.where(pick_a, a, b), lo1, hi1)
    return [jnp.where(disc >= 0, near, jnp.clip(level, lo1, hi1)), th[1], th[2]]


def _grid_start(prob: _Problem, th0, n: int):
    """The best node of a coarse global search: pitch × yaw on an n × n grid over the bounds, θ1 in closed form.

    With pitch and yaw fixed, the first constraint is a quadratic in θ1 (:func:`_height_start`): each node
    gives up to two exact roots; the start is the root within the θ1 bounds of least objective f (the whole
    f, an energy term included). Where no node has one, the node nearest to the constraint (least
    |‖T − P‖ − l0|, θ1 clipped). Two hands use the first constraint. 2·n² evaluations of f, no iterations.
    """
    dtype = jnp.result_type(th0[0])
    t = jnp.linspace(0.0, 1.0, n, dtype=dtype)
    pitch = prob.lo[1] + (prob.hi[1] - prob.lo[1]) * t
    yaw = prob.lo[2] + (prob.hi[2] - prob.lo[2]) * t
    p2, p3 = [x.reshape(-1) for x in jnp.meshgrid(pitch, yaw, indexing="ij")]
    T, l0 = prob.T[0], prob.l0[0]
    P, _, _ = shoulder_terms([jnp.zeros_like(p2), p2, p3], prob.d12[0], prob.lb, prob.theta01)
    rho2 = (T[0] - P[0]) ** 2 + (T[1] - P[1]) ** 2
    disc = l0 * l0 - rho2
    level = T[2] - P[2]  # the θ1 that puts the shoulder level with the target (P_z is θ1 + P_z at θ1 = 0)
    root = jnp.sqrt(jnp.maximum(disc, 0.0))
    two = functools.partial(jnp.concatenate, axis=0)
    h = two([level - root, level + root])
    pp, yy = two([p2, p2]), two([p3, p3])
    exact = (two([disc, disc]) >= 0) & (h >= prob.lo[0]) & (h <= prob.hi[0])
    h = jnp.clip(h, prob.lo[0], prob.hi[0])
    f = jax.vmap(lambda a, b, c: prob.objective_terms([a, b, c])[0])(h, pp, yy)
    gap = jnp.abs(jnp.sqrt(two([rho2, rho2]) + (two([level, level]) - h) ** 2) - l0)
    best = jnp.where(jnp.any(exact), jnp.argmin(jnp.where(exact, f, jnp.inf)), jnp.argmin(gap))
    return [h[best], pp[best], yy[best]]


def certainly_unreachable(prob: _Problem, j: int, slack: float):
    """True where no Θ within bounds can put shoulder j at distance l0_j from its target.

    The shoulder is P = C(θ1) + R_y(θ2) R_z(θ3) (0, d12, lb) with the pelvis
    point C = (0, 0, θ1 + θ01) (eq. 2.4), so ‖T − P‖ lies within
    ρ = √(d12² + lb²) of ‖T − C(θ1)‖ for any pitch and yaw. ‖T − C(θ1)‖ over
    θ1 ∈ [θ1_min, θ1_max] spans [d_min, d_max]; if [l0 − ρ, l0 + ρ] misses that
    range the target is unreachable whatever the solver does. This is a
    certificate, not a guess: a lane that did not converge and fails it is
    ``MAX_ITER`` (it may still be unreachable because of the pitch/yaw bounds).
    """
    T, l0 = prob.T[j], prob.l0[j]
    rho = jnp.sqrt(prob.d12[j] ** 2 + prob.lb**2)
    h2 = T[0] ** 2 + T[1] ** 2
    z_lo, z_hi = prob.theta01 + prob.lo[0], prob.theta01 + prob.hi[0]
    dz_min = T[2] - jnp.clip(T[2], z_lo, z_hi)
    d_min = jnp.sqrt(h2 + dz_min**2)
    d_max = jnp.sqrt(h2 + jnp.maximum((T[2] - z_lo) ** 2, (T[2] - z_hi) ** 2))
    return (d_min > l0 + rho + slack) | (d_max < l0 - rho - slack)
