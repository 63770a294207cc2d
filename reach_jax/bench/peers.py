"""Peer solvers of the reduced pelvis problem, for ``reach-jax bench posture`` (§2.2, eq. 2.5–2.12).

Every peer solves the problem that :func:`reach_jax.solve_pelvis` solves, for
the right hand:

    min_Θ f(Θ) = Σ_i W_S,i (θ_i − θ0_i)²                  (2.17; W_S = 1 gives 2.7.1)
    s.t.  g(Θ) = ‖T − P(Θ)‖² − l0² = 0,  θ_min ≤ Θ ≤ θ_max  (2.7.2, P of eq. 2.6)

with Θ = (θ1 height offset [m], θ2 pitch [rad], θ3 yaw [rad]). They are what a
user could use instead of reach_jax, and each answers a different question:

* :func:`slsqp_loop`: SciPy SLSQP per target in a Python loop, bounds
  included: the textbook constrained optimiser; how far a careful float64
  reference is from reach_jax, and its cost per target.
* :func:`least_squares_loop`: SciPy ``least_squares`` (MINPACK LM) per target
  on the KKT system of eq. 2.9 with an analytic Jacobian: the paper's own
  method in the obvious SciPy form, unbounded as the paper's LM is.
* :func:`naive_lm`: jit(vmap) of the same unbounded LM with ``jax.jacfwd`` of
  :func:`reach_jax.posture.kkt_residual` and ``jnp.linalg.solve``: the generic
  JAX version that the hand-unrolled solver is measured against.
* :func:`optimistix_lm`: ``optimistix.LevenbergMarquardt`` vmapped over lanes
  on the same residual: a maintained JAX LM with a convergence test.
* :func:`brute_force`: sampling the pelvis tasks on a grid, "the simplest
  way" the paper rejects (§2.2), made fair by solving θ1 in closed form: what
  accuracy a given density buys (:func:`brute_force_spacing`) and at what cost.

:func:`agreement` compares any peer's answers with reach_jax's, lane by lane.
Sign of λ as in :mod:`reach_jax.posture` (eq. 2.9.1): h = (∇f − λ∇g, g).
"""

from __future__ import annotations

import importlib.util

import jax
import jax.numpy as jnp
import numpy as np

from reach_jax.errors import InvalidParameterError
from reach_jax.posture import kkt_residual
from reach_jax.robot import HumanoidModel

_HAND = "right"  # every peer solves for the right hand, as the bench does


# ----------------------------------------------------------------------------- independent NumPy model


def _model_constants(robot: HumanoidModel):
    """(signed d12, lb, θ01, θ_min (3,), θ_max (3,)) of the right hand as float64 NumPy."""
    d12 = float(robot.d12_signed(_HAND))
    lo, hi = np.asarray(robot.theta_min, np.float64), np.asarray(robot.theta_max, np.float64)
    return d12, float(robot.lb), float(robot.theta01), lo, hi


def _shoulder_np(theta, d12: float, lb: float, theta01: float):
    """P(Θ) of eq. 2.6 with its derivatives, written by hand in NumPy (float64).

    Args:
        theta: (3,) Θ = (θ1 m, θ2 rad, θ3 rad).

    Returns:
        ``(P (3,), dP (3, 3), d2P (3, 3, 3))`` with dP[k, i] = ∂P_k/∂θ_i and
        d2P[k, i, j] = ∂²P_k/∂θ_i∂θ_j (θ1 enters P_z linearly, so row/column 0 of d2P is 0).
    """
    s2, c2, s3, c3 = np.sin(theta[1]), np.cos(theta[1]), np.sin(theta[2]), np.cos(theta[2])
    P = np.array([lb * s2 - d12 * c2 * s3, d12 * c3, theta[0] + theta01 + lb * c2 + d12 * s2 * s3])
    dP = np.array(
        [
            [0.0, lb * c2 + d12 * s2 * s3, -d12 * c2 * c3],
            [0.0, 0.0, -d12 * s3],
            [1.0, -lb * s2 + d12 * c2 * s3, d12 * s2 * c3],
        ]
    )
    d2P = np.zeros((3, 3, 3))
    d2P[:, 1, 1] = [-lb * s2 + d12 * c2 * s3, 0.0, -lb * c2 - d12 * s2 * s3]
    d2P[:, 1, 2] = d2P[:, 2, 1] = [d12 * s2 * c3, 0.0, d12 * c2 * c3]
    d2P[:, 2, 2] = [d12 * c2 * s3, -d12 * c3, -d12 * s2 * s3]
    return P, dP, d2P


def _constraint_np(theta, target, l0: float, d12: float, lb: float, theta01: float):
    """(g, ∇g (3,), ∇²g (3, 3)) of eq. 2.7.2 in NumPy: g = ‖r‖² − l0², r = T − P(Θ), m²."""
    P, dP, d2P = _shoulder_np(theta, d12, lb, theta01)
    r = target - P
    g = r @ r - l0 * l0
    grad = -2.0 * dP.T @ r
    hess = 2.0 * dP.T @ dP - 2.0 * np.einsum("k,kij->ij", r, d2P)
    return g, grad, hess


def kkt_numpy(Q, target, l0: float, theta0, weights, robot: HumanoidModel):
    """The KKT system of eq. 2.9 and its analytic Jacobian, in float64 NumPy (independent of reach_jax's JAX code).

    Args:
        Q: (4,) (θ1 m, θ2 rad, θ3 rad, λ). target: (3,) T (m). l0: m.
        theta0, weights: (3,) Θ0 and W_S of eq. 2.17.

    Returns:
        ``(h (4,), J (4, 4))``: h = (2 W_S (Θ − Θ0) − λ∇g, g) (eq. 2.9.1–2.9.2) and
        J = ∂h/∂Q = [[2 diag(W_S) − λ∇²g, −∇g], [∇gᵀ, 0]].
    """
    d12, lb, t01, _, _ = _model_constants(robot)
    return _kkt_np(
        np.asarray(Q, np.float64),
        np.asarray(target, np.float64),
        float(l0),
        np.asarray(theta0, np.float64),
        np.asarray(weights, np.float64),
        (d12, lb, t01),
    )


def _kkt_np(Q, target, l0, theta0, weights, geometry):
    """:func:`kkt_numpy` on float64 arrays with ``geometry`` = (signed d12, lb, θ01) as floats (the hot loop)."""
    theta, lam = Q[:3], Q[3]
    g, dg, d2g = _constraint_np(theta, target, l0, *geometry)
    h = np.concatenate([2.0 * weights * (theta - theta0) - lam * dg, [g]])
    J = np.zeros((4, 4))
    J[:3, :3] = 2.0 * np.diag(weights) - lam * d2g
    J[:3, 3] = -dg
    J[3, :3] = dg
    return h, J


def _lanes(targets, l0, theta0, weights):
    """float64 NumPy (T (n, 3), l0 (n,), Θ0 (n, 3), W_S (n, 3)); Θ0 defaults to 0, W_S to 1."""
    T = np.asarray(targets, np.float64).reshape(-1, 3)
    n = T.shape[0]
    l = np.broadcast_to(np.asarray(l0, np.float64), (n,))
    th0 = np.broadcast_to(np.asarray(0.0 if theta0 is None else theta0, np.float64), (n, 3))
    w = np.broadcast_to(np.asarray(1.0 if weights is None else weights, np.float64), (n, 3))
    return T, l, th0, w


# ----------------------------------------------------------------------------- SciPy loops


def slsqp_loop(targets, l0, robot: HumanoidModel, theta0=None, weights=None, ftol: float = 1e-12) -> np.ndarray:
    """SciPy SLSQP per target in a Python loop, float64, with the pelvis bounds (eq. 2.7, 2.17).

    The textbook constrained optimiser as a user would call it: objective and
    its gradient, the equality constraint g = 0 (eq. 2.7.2) with its gradient,
    both written here in NumPy, ``bounds`` from the robot, started at Θ0
    clipped to the bounds, at most 200 iterations. A local method like
    reach_jax's, so on a few lanes it ends at another local minimum. The
    default ``ftol`` 1e-12 (on f) puts SLSQP's Θ within ~1e-8 of the optimum
    at the same cost per target as 1e-10, which left errors up to 3e-6.

    Args:
        targets: (n, 3) T (m). l0: (n,) or scalar, m.
        theta0, weights: (3,) or (n, 3) Θ0 and W_S; default 0 and 1.
        ftol: SLSQP's tolerance on f.

    Returns:
        (n, 3) float64 Θ (m, rad), SLSQP's last iterate whether or not it reports success.
    """
    from scipy.optimize import minimize

    d12, lb, t01, lo, hi = _model_constants(robot)
    T, L, TH0, W = _lanes(targets, l0, theta0, weights)
    bounds = list(zip(lo, hi))
    out = np.empty((T.shape[0], 3))
    for i in range(T.shape[0]):
        t, l, th0, w = T[i], L[i], TH0[i], W[i]
        res = minimize(
            lambda x, th0=th0, w=w: float(np.sum(w * (x - th0) ** 2)),
            np.clip(th0, lo, hi),
            jac=lambda x, th0=th0, w=w: 2.0 * w * (x - th0),
            method="SLSQP",
            bounds=bounds,
            constraints=[
                {
                    "type": "eq",
                    "fun": lambda x, t=t, l=l: float(_constraint_np(x, t, l, d12, lb, t01)[0]),
                    "jac": lambda x, t=t, l=l: _constraint_np(x, t, l, d12, lb, t01)[1],
                }
            ],
            options={"ftol": ftol, "maxiter": 200},
        )
        out[i] = res.x
    return out


def least_squares_loop(
    targets, l0, robot: HumanoidModel, theta0=None, weights=None, tol: float = 1e-8
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """SciPy ``least_squares(method="lm")`` per target on the KKT system (eq. 2.9), float64.

    The paper's method (LM on h(Q) = 0, eq. 2.10–2.12) in its obvious SciPy
    form: MINPACK's LM on the 4 equations h = (∇f − λ∇g, g) of
    :func:`kkt_numpy` with the hand-written Jacobian, from (Θ0, λ = 0), no
    bounds (as the paper's LM). A KKT point is not always a minimum, and an
    unbounded solve can leave the box: ``ok`` counts only lanes inside it.
    This is the per-target cost of the paper's algorithm without batching.

    Args:
        targets: (n, 3) T (m). l0: (n,) or scalar, m.
        theta0, weights: (3,) or (n, 3) Θ0 and W_S; default 0 and 1.
        tol: largest ‖h‖₂ of an ``ok`` lane.

    Returns:
        ``(theta (n, 3), lam (n,), ok (n,) bool)``, float64; ok where ‖h‖₂ < ``tol``
        and θ_min ≤ Θ ≤ θ_max.
    """
    from scipy.optimize import least_squares

    d12, lb, t01, lo, hi = _model_constants(robot)
    T, L, TH0, W = _lanes(targets, l0, theta0, weights)
    n = T.shape[0]
    theta, lam, ok = np.empty((n, 3)), np.empty(n), np.zeros(n, bool)
    for i in range(n):
        args = (T[i], L[i], TH0[i], W[i], (d12, lb, t01))
        res = least_squares(
            lambda Q, a=args: _kkt_np(Q, *a)[0],
            np.concatenate([TH0[i], [0.0]]),
            jac=lambda Q, a=args: _kkt_np(Q, *a)[1],
            method="lm",
            xtol=1e-15,
            ftol=1e-15,
            gtol=1e-15,
            max_nfev=400,
        )
        theta[i], lam[i] = res.x[:3], res.x[3]
        ok[i] = np.linalg.norm(res.fun) < tol and np.all((lo <= res.x[:3]) & (res.x[:3] <= hi))
    return theta, lam, ok


# ----------------------------------------------------------------------------- JAX peers


def naive_lm(max_iter: int, damping: float):
    """The generic JAX LM peer: jit(vmap) of ``max_iter`` LM steps on h of eq. 2.9, no bounds.

    Each step is Q ← Q − (JᵀJ + damping·I)⁻¹ Jᵀh (eq. 2.10–2.12 with W_E = I)
    with J = ``jax.jacfwd`` of :func:`reach_jax.posture.kkt_residual` and a
    ``jnp.linalg.solve``, from (Θ0, λ = 0). No bounds, no convergence test,
    no status: the figure says what the hand-unrolled solver gains over
    writing the method with JAX's generic pieces. A caller judging its answers
    should treat lanes outside θ_min ≤ Θ ≤ θ_max as failed (about a quarter of
    random reachable targets from Θ0 = 0 end there).

    Returns:
        jitted ``fn(T (n, 3), l0 (n,), theta0 (n, 3), weights (n, 3), robot) -> theta (n, 3)``.
    """

    def one(T, l0, theta0, weights, robot):
        def body(_, Q):
            h = kkt_residual(Q, T, l0, theta0, weights, robot, _HAND)
            J = jax.jacfwd(kkt_residual)(Q, T, l0, theta0, weights, robot, _HAND)
            A = J.T @ J + damping * jnp.eye(4, dtype=Q.dtype)
            return Q + jnp.linalg.solve(A, -J.T @ h)

        Q = jax.lax.fori_loop(0, max_iter, body, jnp.concatenate([theta0, jnp.zeros(1, theta0.dtype)]))
        return Q[:3]

    return jax.jit(jax.vmap(one, in_axes=(0, 0, 0, 0, None)))


def has_optimistix() -> bool:
    """Whether the optional ``optimistix`` package (for :func:`optimistix_lm`) is importable."""
    return importlib.util.find_spec("optimistix") is not None


def _import_optimistix():
    try:
        import optimistix
    except ImportError as e:  # an optional extra, not a bad input: ImportError, not ReachJaxError
        raise ImportError(
            'the optimistix peer needs the optional package optimistix: pip install "reach_jax[bench]" '
            "(or pip install optimistix)"
        ) from e
    return optimistix


def _lm_solver(optx, rtol: float, atol: float):
    """``optx.LevenbergMarquardt(rtol, atol)`` whose trust-region step size takes the dtype of y.

    optimistix 0.1.0 starts the step size at ``jnp.array(1.0)``: float64 when
    x64 is enabled, which breaks a float32 solve (lineax: "Vector and operator
    structures do not match"; optimistix issues #155 and #207 are the same bug
    in other solvers). Casting it to y's dtype changes nothing else.
    """
    import equinox as eqx

    class _TrustRegion(optx.ClassicalTrustRegion):
        def init(self, y, f_info_struct):
            state = super().init(y, f_info_struct)
            dtype = jnp.result_type(*jax.tree_util.tree_leaves(y))
            return eqx.tree_at(lambda s: s.step_size, state, state.step_size.astype(dtype))

    solver = optx.LevenbergMarquardt(rtol=rtol, atol=atol)
    return eqx.tree_at(lambda s: s.search, solver, _TrustRegion())


def optimistix_lm(max_iter: int = 64, rtol: float = 1e-8, atol: float = 1e-8):
    """``optimistix.LevenbergMarquardt`` vmapped over lanes on h of eq. 2.9, no bounds.

    ``optimistix.least_squares`` of :func:`reach_jax.posture.kkt_residual` (the
    residual reach_jax itself uses), from (Θ0, λ = 0), at most ``max_iter``
    steps, ``throw=False``. optimistix's loop is a ``while_loop`` with a
    convergence test (Cauchy: step and cost change below rtol·|·| + atol, in
    the max norm); under ``vmap`` a while loop runs until *every* lane has
    stopped, so a batch costs as much as its slowest lane times the batch.
    On random reachable targets from Θ0 = 0 it took a median of 32 steps,
    90 at the 90th percentile and ~180 at the 99th (float64, 300 lanes): at
    ``max_iter`` 64 about a fifth of the lanes stop unconverged, 256 costs
    ~4× the time. About a quarter of the lanes converge outside the bounds
    (like :func:`least_squares_loop`), which ``ok`` rejects. A user takes
    from it what a maintained, general JAX LM costs against a fixed-iteration
    solver specialised to 4 unknowns.

    Requires the optional package optimistix (``pip install "reach_jax[bench]"``);
    raises ImportError naming it otherwise.

    Returns:
        jitted ``fn(T (n, 3), l0 (n,), theta0 (n, 3), weights (n, 3), robot) -> (theta (n, 3), ok (n,) bool)``;
        ok where optimistix reports success and θ_min ≤ Θ ≤ θ_max (a Cauchy stop
        can also be a non-zero local minimum of ‖h‖², so compare with care).
    """
    optx = _import_optimistix()
    solver = _lm_solver(optx, rtol, atol)

    def residual(Q, args):
        T, l0, theta0, weights, robot = args
        return kkt_residual(Q, T, l0, theta0, weights, robot, _HAND)

    def one(T, l0, theta0, weights, robot):
        Q0 = jnp.concatenate([theta0, jnp.zeros(1, theta0.dtype)])
        sol = optx.least_squares(
            residual, solver, Q0, args=(T, l0, theta0, weights, robot), max_steps=max_iter, throw=False
        )
        theta = sol.value[:3]
        lo, hi = robot.theta_min.astype(theta.dtype), robot.theta_max.astype(theta.dtype)
        inside = jnp.all((theta >= lo) & (theta <= hi))
        return theta, (sol.result == optx.RESULTS.successful) & inside

    return jax.jit(jax.vmap(one, in_axes=(0, 0, 0, 0, None)))


def brute_force_spacing(robot: HumanoidModel, n_pitch: int, n_yaw: int) -> tuple[float, float]:
    """(dθ2, dθ3) in radians: the grid step of :func:`brute_force` over the pitch and yaw bounds."""
    _check_grid(n_pitch, n_yaw, 1)
    _, _, _, lo, hi = _model_constants(robot)
    return float((hi[1] - lo[1]) / (n_pitch - 1)), float((hi[2] - lo[2]) / (n_yaw - 1))


def _check_grid(n_pitch: int, n_yaw: int, chunk: int):
    if int(n_pitch) < 2 or int(n_yaw) < 2:
        raise InvalidParameterError(f"brute force needs n_pitch, n_yaw >= 2, got {n_pitch}, {n_yaw}")
    if int(chunk) < 1:
        raise InvalidParameterError(f"brute force chunk must be >= 1, got {chunk}")


def _brute_roots(geo, T, l0):
    """For grid points of eq. 2.6 geometry, ρ² and the two θ1 roots of g = 0 (eq. 2.7.2), metres.

    At a grid point (θ2, θ3), P = (p_x, p_y, θ1 + z0) with z0 = θ01 + lb c2 + d12 s2 s3, so
    g = 0 reads (T_z − z0 − θ1)² = ρ² := l0² − (T_x − p_x)² − (T_y − p_y)²: real roots
    θ1 = T_z − z0 ∓ √ρ² where ρ² ≥ 0.

    Args:
        geo: (..., 5) rows (p_x, p_y, z0, θ2, θ3) of grid points (m, m, m, rad, rad).
        T: (3,) target (m). l0: m.

    Returns:
        ``(ρ² (...), θ1⁻ (...), θ1⁺ (...))``.
    """
    rho2 = l0 * l0 - (T[0] - geo[..., 0]) ** 2 - (T[1] - geo[..., 1]) ** 2
    root = jnp.sqrt(jnp.maximum(rho2, 0.0))
    base = T[2] - geo[..., 2]
    return rho2, base - root, base + root


def _brute_chunk(best, geo, T, l0, theta0, weights, theta1_bounds):
    """One lane, one chunk of grid points: the running best (f, Θ) after this chunk (§2.2, eq. 2.17).

    Each grid point gives up to two candidates (:func:`_brute_roots`), kept where
    real and within the θ1 bounds; the better of the two per point, then the
    least f over the chunk. Θ of the winner is recomputed from its grid point
    alone, so no (chunk,)-sized θ1 array has to be gathered from.

    Args:
        best: ``(f (), theta (3,))`` running minimum; f = inf while none was feasible.
        geo: (c, 5) grid points (:func:`_brute_roots`).
        T: (3,) m. l0: m. theta0, weights: (3,) Θ0 and W_S.
        theta1_bounds: (θ1_min, θ1_max) in metres.
    """
    lo1, hi1 = theta1_bounds
    rho2, th_lo, th_hi = _brute_roots(geo, T, l0)
    rest = weights[1] * (geo[:, 3] - theta0[1]) ** 2 + weights[2] * (geo[:, 4] - theta0[2]) ** 2

    def f_of(th1):
        inside = (rho2 >= 0.0) & (th1 >= lo1) & (th1 <= hi1)
        return jnp.where(inside, weights[0] * (th1 - theta0[0]) ** 2 + rest, jnp.inf)

    f_lo, f_hi = f_of(th_lo), f_of(th_hi)
    f = jnp.minimum(f_lo, f_hi)
    k = jnp.argmin(f)
    _, a, b = _brute_roots(geo[k], T, l0)
    cand = jnp.stack([jnp.where(f_hi[k] < f_lo[k], b, a), geo[k, 3], geo[k, 4]])
    better = f[k] < best[0]
    return jnp.where(better, f[k], best[0]), jnp.where(better, cand, best[1])


def brute_force(robot: HumanoidModel, n_pitch: int, n_yaw: int, chunk: int = 256):
    """Grid search over the pelvis tasks, "the simplest way" that §2.2 rejects, made a fair peer.

    (θ2, θ3) run over an ``n_pitch`` × ``n_yaw`` grid spanning their bounds
    (edges included); at each grid point θ1 solves g = 0 (eq. 2.7.2) in closed
    form, both roots, kept within the θ1 bounds; the answer is the candidate of
    least f (eq. 2.17). So it is always on the constraint and within bounds,
    finds the *global* minimum over the grid (no start, no local minima: on
    random reachable targets it beats a local solver's minimum on a few per
    cent of lanes), and errs by about the grid step in θ2, θ3
    (:func:`brute_force_spacing`) and by the slope of θ1 along the constraint
    times that step in θ1. The cost is n_pitch·n_yaw candidates per target.
    The grid's lane-independent geometry (p_x, p_y, z0) is computed once on the
    host; lanes are vmapped; the grid is scanned in chunks of ``chunk`` points
    with a running minimum, so memory is O(batch × chunk), not O(batch × grid).

    Args:
        robot: the model; its pitch/yaw bounds span the grid (right hand).
        n_pitch, n_yaw: grid points in θ2 and θ3 (≥ 2 each).
        chunk: grid points per scan step (the grid is padded to a multiple
            with copies of its last point, which cannot change the argmin).

    Returns:
        jitted ``fn(T (n, 3), l0 (n,), theta0 (n, 3), weights (n, 3)) -> (theta (n, 3), ok (n,) bool)``
        in the dtype of T; ok where some candidate was feasible (else theta is 0).
    """
    _check_grid(n_pitch, n_yaw, chunk)
    d12, lb, t01, lo, hi = _model_constants(robot)
    t2, t3 = np.meshgrid(np.linspace(lo[1], hi[1], n_pitch), np.linspace(lo[2], hi[2], n_yaw), indexing="ij")
    t2, t3 = t2.ravel(), t3.ravel()
    s2, c2, s3, c3 = np.sin(t2), np.cos(t2), np.sin(t3), np.cos(t3)
    geo = np.stack([lb * s2 - d12 * c2 * s3, d12 * c3, t01 + lb * c2 + d12 * s2 * s3, t2, t3], axis=1)
    c = min(int(chunk), geo.shape[0])
    geo = np.concatenate([geo, np.repeat(geo[-1:], (-geo.shape[0]) % c, axis=0)]).reshape(-1, c, 5)
    step = jax.vmap(_brute_chunk, in_axes=((0, 0), None, 0, 0, 0, 0, None))

    @jax.jit
    def run(T, l0, theta0, weights):
        dt = T.dtype
        bounds1 = (jnp.asarray(lo[0], dt), jnp.asarray(hi[0], dt))

        def body(best, g):
            return step(best, g, T, l0, theta0, weights, bounds1), None

        init = (jnp.full(l0.shape, jnp.inf, dt), jnp.zeros_like(theta0))
        (f, theta), _ = jax.lax.scan(body, init, jnp.asarray(geo, dt))
        return theta, jnp.isfinite(f)

    return run


# ----------------------------------------------------------------------------- agreement


def agreement(theta_mine, ok_mine, theta_peer, ok_peer, theta0, weights, tol: float = 1e-3) -> dict:
    """How reach_jax's answers compare with a peer's, lane by lane (JSON-ready).

    Args:
        theta_mine, theta_peer: (n, 3) Θ (m, rad) of reach_jax and of the peer.
        ok_mine, ok_peer: (n,) bool, the lanes each side calls a valid answer.
        theta0, weights: (3,) or (n, 3) Θ0 and W_S of f (eq. 2.17).
        tol: lanes with max_i |Δθ_i| < tol (m or rad) are at the same minimum.

    Returns:
        dict of ints (and floats or None): ``lanes``; ``both_ok``; ``same_minimum``
        and, over those, ``max_abs_dtheta`` and ``median_abs_dtheta``; over the
        other both-ok lanes, ``other_minimum_reach_jax_lower`` (f_mine < f_peer)
        and ``other_minimum_peer_lower`` (f_peer ≤ f_mine); ``ok_only_reach_jax``,
        ``ok_only_peer`` and ``ok_neither``.
    """
    a, b = np.asarray(theta_mine, np.float64), np.asarray(theta_peer, np.float64)
    oa, ob = np.asarray(ok_mine, bool), np.asarray(ok_peer, bool)
    th0 = np.broadcast_to(np.asarray(theta0, np.float64), a.shape)
    w = np.broadcast_to(np.asarray(weights, np.float64), a.shape)
    both = oa & ob
    dev = np.where(both, np.max(np.abs(np.where(both[:, None], a - b, 0.0)), axis=1), np.inf)
    same = both & (dev < tol)
    fa, fb = np.sum(w * (a - th0) ** 2, axis=1), np.sum(w * (b - th0) ** 2, axis=1)
    other = both & ~same
    return {
        "lanes": int(a.shape[0]),
        "both_ok": int(both.sum()),
        "same_minimum": int(same.sum()),
        "max_abs_dtheta": float(dev[same].max()) if same.any() else None,
        "median_abs_dtheta": float(np.median(dev[same])) if same.any() else None,
        "other_minimum_reach_jax_lower": int((other & (fa < fb)).sum()),
        "other_minimum_peer_lower": int((other & ~(fa < fb)).sum()),
        "ok_only_reach_jax": int((oa & ~ob).sum()),
        "ok_only_peer": int((ob & ~oa).sum()),
        "ok_neither": int((~oa & ~ob).sum()),
    }
