"""The energy objective of §2.3 in the posture solve, and the implicit derivatives of the solution.

* Energy-optimal vs displacement-optimal postures, both measured with the exact (ε = 0) positive
  work of :mod:`reach_jax.energy`. For global minima the orderings follow from the definitions
  alone: with D the displacement (2.17), Ẽ the smoothed energy the solver minimises and E the
  exact one (0 ≤ Ẽ − E ≤ 3ε for a round trip of two motions, 3ε/2 each),

      D(Θ_d) ≤ D(Θ_w) ≤ D(Θ_e)   and   E(Θ_e) − 3ε ≤ E(Θ_w) ≤ E(Θ_d) + 3ε

  (compare f at the other optimum; "weighted" f = D + wẼ, "energy" f = Ẽ + ρD with ρ < 1 = w).
  The solver is local, so these are asserted on the large majority of lanes.
* The KKT conditions of converged lanes, through :func:`reach_jax.posture.kkt_rows`.
* Implicit derivatives (float64) against central finite differences of the solve itself, against
  differentiating the unrolled LM iterations, jacfwd against jacrev, active bounds, invalid lanes
  under vmap, and the chain rule through the reach-table inverse.

Compilation dominates on CPU (an energy solve is tens of seconds per distinct shape, options and
dtype), so every solve here goes through a few module-scoped programs: one 64-lane float32 batch per
objective, and one 40-lane float64 program per objective that returns the solution together with its
jacfwd, jacrev and unrolled jacfwd (finite differences reuse it with perturbed lanes).
"""

import dataclasses
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import reach_jax as rj
from reach_jax.bench import reachable_targets
from reach_jax.energy import EnergyOptions
from reach_jax.posture import energy_term, kkt_rows
from reach_jax.table import lookup_l0

_N = 64  # float32 comparison batch
_PAYLOADS = (0.0, 5.0)
_EPS_J = EnergyOptions().smoothing  # ε of the solver's energy (J)
_ENERGY = rj.SolverOptions(objective="energy")
_WEIGHTED = rj.SolverOptions(objective="weighted", starts=1)  # one start: one compile fewer
_EXACT = EnergyOptions(smoothing=0.0)
_MIN_FRACTION = 0.95

# ----------------------------------------------------------------------------- independent helpers


def _shoulder(theta, robot, hand="right"):
    """P(Θ) = (0, 0, θ1 + θ01) + R_y(θ2) R_z(θ3) (0, d12, lb) (eq. 2.4), NumPy float64, batched."""
    theta = np.asarray(theta, np.float64)
    t1, t2, t3 = theta[..., 0], theta[..., 1], theta[..., 2]
    d, lb = float(robot.d12_signed(hand)), float(robot.lb)
    # R_y(t2) R_z(t3) applied to (0, d, lb):
    x = np.cos(t2) * (-np.sin(t3) * d) + np.sin(t2) * lb
    y = np.cos(t3) * d
    z = -np.sin(t2) * (-np.sin(t3) * d) + np.cos(t2) * lb
    return np.stack([x, y, t1 + float(robot.theta01) + z], axis=-1)


def _displacement(theta, theta0=0.0, w=1.0):
    return np.sum(w * (np.asarray(theta, np.float64) - theta0) ** 2, axis=-1)


# ----------------------------------------------------------------------------- float32 batch


@pytest.fixture(scope="module")
def exact_energy(robot):
    """E(Θ) in J of the exact measure (positive work, ε = 0), Θ0 = 0, evaluated in float64."""
    r64 = robot.astype(jnp.float64)

    def one(theta, target, payload):
        return energy_term(theta, target[None], jnp.zeros(3, theta.dtype), payload, r64, ("right",), _EXACT)

    f = jax.jit(jax.vmap(one))
    scale = float(_EXACT.scale(r64))

    def energy(theta, targets, payload):
        n = np.shape(theta)[0]
        args = (np.asarray(theta, np.float64), np.asarray(targets, np.float64), np.full(n, payload, np.float64))
        return scale * np.asarray(f(*(jnp.asarray(a) for a in args)))

    return energy


@pytest.fixture(scope="module")
def batch32(robot):
    """Displacement-, energy- and weighted-optimal postures of _N reachable targets, float32."""
    T, l0 = reachable_targets(robot, _N, seed=0)
    T, l0 = T.astype(np.float32), l0.astype(np.float32)
    disp = rj.solve_pelvis(T, l0, robot=robot)
    assert disp.theta.dtype == jnp.float32
    runs = {}
    for p in _PAYLOADS:
        pay = np.full(_N, p, np.float32)
        runs[p] = dict(
            energy=rj.solve_pelvis(T, l0, robot=robot, options=_ENERGY, payload=pay),
            # the same compiled program as the first start of the call above (starts=1 is what it runs)
            energy_first=rj.solve_pelvis(
                T, l0, robot=robot, options=dataclasses.replace(_ENERGY, starts=1), payload=pay
            ),
            weighted=rj.solve_pelvis(T, l0, robot=robot, options=_WEIGHTED, payload=pay),
        )
    return T, l0, disp, runs


@pytest.mark.parametrize("payload", _PAYLOADS)
def test_energy_optimal_uses_less_energy(batch32, exact_energy, payload):
    T, l0, disp, runs = batch32
    en = runs[payload]["energy"]
    both = disp.ok & en.ok
    assert both.sum() >= 0.85 * _N, (disp.summary(), en.summary())
    E_d = exact_energy(disp.theta, T, payload)
    E_e = exact_energy(en.theta, T, payload)
    good = E_e[both] <= E_d[both] + 3 * _EPS_J
    worse = np.flatnonzero(both)[~good]
    print(
        f"payload {payload} kg: energy-optimal ≤ displacement-optimal + 3ε on {good.mean():.3f} of "
        f"{both.sum()} lanes; exceptions {[(int(i), float(E_e[i]), float(E_d[i])) for i in worse]}"
    )
    assert good.mean() >= _MIN_FRACTION
    saving = 1.0 - E_e[both] / E_d[both]
    print(
        f"median saving {np.median(saving):.3f} (median E: displacement {np.median(E_d[both]):.1f} J, "
        f"energy {np.median(E_e[both]):.1f} J)"
    )
    assert np.median(saving) > 0.5
    assert np.all(E_e[both] >= -1e-9) and np.all(E_d[both] >= -1e-9)  # positive work


@pytest.mark.parametrize("payload", _PAYLOADS)
def test_energy_optimal_displaces_more(batch32, payload):
    """The mirror ordering: the displacement optimum minimises D, so any other valid posture has D ≥ D_d."""
    T, l0, disp, runs = batch32
    en = runs[payload]["energy"]
    both = disp.ok & en.ok
    D_d, D_e = _displacement(disp.theta)[both], _displacement(en.theta)[both]
    bad = np.flatnonzero(both)[D_e < D_d - 1e-5 * (1 + D_d)]
    assert bad.size == 0, [
        (int(i), float(_displacement(en.theta)[i]), float(_displacement(disp.theta)[i])) for i in bad
    ]
    assert np.median(D_e - D_d) > 0  # the energy optimum is a different posture, not the same one


@pytest.mark.parametrize("payload", _PAYLOADS)
def test_weighted_lies_between(batch32, exact_energy, payload):
    T, l0, disp, runs = batch32
    en, we = runs[payload]["energy"], runs[payload]["weighted"]
    ok = disp.ok & en.ok & we.ok
    assert ok.sum() >= 0.6 * _N, we.summary()
    E = {k: exact_energy(s.theta, T, payload)[ok] for k, s in (("d", disp), ("e", en), ("w", we))}
    D = {k: _displacement(s.theta)[ok] for k, s in (("d", disp), ("e", en), ("w", we))}
    tol = 1e-5 * (1 + D["d"])
    e_between = (E["e"] - 3 * _EPS_J <= E["w"]) & (E["w"] <= E["d"] + 3 * _EPS_J)
    d_between = (D["d"] - tol <= D["w"]) & (D["w"] <= D["e"] + tol)
    print(
        f"payload {payload}: weighted between on {e_between.mean():.3f} (energy), {d_between.mean():.3f} "
        f"(displacement) of {ok.sum()} lanes"
    )
    assert e_between.mean() >= _MIN_FRACTION and d_between.mean() >= _MIN_FRACTION
    # and strictly between on typical lanes: it is neither of the two end points
    assert np.median(D["w"] - D["d"]) > 0 and np.median(E["d"] - E["w"]) > 0


@pytest.mark.parametrize("payload", _PAYLOADS)
def test_energy_first_start_converges(batch32, payload):
    """The default first start of the energy objective (Θ0) gives a valid answer on most lanes by itself.

    (A start from the displacement optimum did not: θ1 cycled against its bound on ~80 % of lanes, because
    the positive-work height term g·M·|Δθ1| is flat outside its smoothing band; it is now the fallback.)
    """
    T, l0, disp, runs = batch32
    first = runs[payload]["energy_first"]
    print(payload, first.summary())
    assert first.ok.mean() >= 0.8, first.summary()


def test_fallback_only_replaces_failed_lanes(batch32):
    """The two-start result equals the first start wherever the first start was valid."""
    T, l0, disp, runs = batch32
    for p in _PAYLOADS:
        first, full = runs[p]["energy_first"], runs[p]["energy"]
        keep = first.ok
        np.testing.assert_array_equal(np.asarray(full.theta)[keep], np.asarray(first.theta)[keep])
        assert full.ok.sum() >= first.ok.sum()


@pytest.fixture(scope="module")
def kkt32(robot):
    r32 = robot.astype(jnp.float32)
    w_disp, w_energy = _ENERGY.objective_weights()
    spec = (w_disp, w_energy, _ENERGY.energy)

    def one(theta, lam, active, target, l0, payload):
        Q = jnp.concatenate([theta, lam[None]])
        data = (target[None], l0[None], jnp.zeros(3, theta.dtype), jnp.ones(3, theta.dtype), payload, r32)
        rows = kkt_rows(Q, active, data, ("right",), spec)
        free = kkt_rows(Q, jnp.zeros(3, jnp.int8), data, ("right",), spec)
        return rows, free[:3]

    return r32, jax.jit(jax.vmap(one))


@pytest.mark.parametrize("payload", _PAYLOADS)
def test_converged_energy_lanes_satisfy_kkt(robot, batch32, kkt32, payload):
    T, l0, disp, runs = batch32
    r32, fn = kkt32
    sol = runs[payload]["energy"]
    ok = np.flatnonzero(sol.ok)
    th = np.asarray(sol.theta)
    lo, hi = np.asarray(r32.theta_min), np.asarray(r32.theta_max)
    active = np.where(th == lo, -1, np.where(th == hi, 1, 0)).astype(np.int8)
    conv = np.asarray(sol.status) == rj.Status.CONVERGED
    assert np.all(active[conv] == 0)  # CONVERGED means no bound is active
    assert np.all(active[np.asarray(sol.status) == rj.Status.BOUND_LIMITED].any(axis=1))
    rows, stat = fn(
        sol.theta[ok],
        sol.lam[ok],
        jnp.asarray(active[ok]),
        jnp.asarray(T[ok]),
        jnp.asarray(l0[ok]),
        jnp.full(ok.size, payload, jnp.float32),
    )
    rows, stat = np.asarray(rows, np.float64), np.asarray(stat, np.float64)
    # Stationarity rows (∂f/∂θ − λ∂g/∂θ, f dimensionless): the solver's tolerance is 1e-5 in float32.
    assert np.max(np.abs(rows[:, :3])) <= 1e-4, np.max(np.abs(rows[:, :3]), axis=0)
    # Active bounds hold with right-signed multipliers: f would decrease only by leaving the box.
    a = active[ok]
    assert np.all(stat[a < 0] >= -1e-4) and np.all(stat[a > 0] <= 1e-4)
    # The constraint g = ‖T − P‖² − l0² (row 4) and, independently, ‖T − P(Θ)‖ = l0 in float64.
    assert np.all(np.abs(rows[:, 3]) <= 1e-4 * np.maximum(l0[ok] ** 2, 1e-2))
    dist = np.linalg.norm(T[ok].astype(np.float64) - _shoulder(th[ok], robot), axis=1)
    np.testing.assert_allclose(dist, l0[ok], atol=2e-5)
    assert np.all(th[ok] >= lo) and np.all(th[ok] <= hi)


# ----------------------------------------------------------------------------- float64 derivatives

_K = 40  # lanes of the float64 derivative program
_PARAMS = [
    "Tx",
    "Ty",
    "Tz",
    "l0",
    "th0_1",
    "th0_2",
    "th0_3",
    "w1",
    "w2",
    "w3",
    "payload",
    "lb",
    "theta01",
    "min1",
    "min2",
    "min3",
    "max1",
    "max2",
    "max3",
]
_P = len(_PARAMS)
_MIN, _MAX = 13, 16  # first index of theta_min, theta_max in the parameter vector
_FD_EPS = 1e-6
_FD_ATOL = 1e-6
_DERIV = {
    # One start from Θ0 (the start does not change the derivative at a given solution, and the
    # unrolled comparison must differentiate the same iterations that produced it).
    "displacement": rj.SolverOptions(starts=1, start="theta0"),
    "energy": rj.SolverOptions(objective="energy", starts=1, start="theta0"),
}


def _theta_fn(robot, options):
    def theta(p):
        r = dataclasses.replace(robot, lb=p[11], theta01=p[12], theta_min=p[_MIN:_MAX], theta_max=p[_MAX:])
        s = rj.solve_pelvis_one(p[0:3], p[3], p[4:7], p[7:10], r, "right", options, p[10])
        return s.theta, (s.theta, s.lam, s.status)

    return theta


def _program(robot, options, unrolled=True):
    implicit = _theta_fn(robot, options)
    unroll = _theta_fn(robot, dataclasses.replace(options, implicit_diff=False, max_iter=40))

    def one(p):
        J, (th, lam, st) = jax.jacfwd(implicit, has_aux=True)(p)
        Jr = jax.jacrev(lambda q: implicit(q)[0])(p)
        out = dict(J=J, Jr=Jr, theta=th, lam=lam, status=st)
        if unrolled:
            Ju, (thu, _, stu) = jax.jacfwd(unroll, has_aux=True)(p)
            out.update(Ju=Ju, theta_u=thu, status_u=stu)
        return out

    return one


def _base_lanes(robot):
    """_K parameter vectors: reachable targets with random Θ0, W_S, payload; a NaN and an unreachable lane."""
    n = _K - 2
    T, l0 = reachable_targets(robot, n, seed=3)
    rng = np.random.default_rng(4)
    lo, hi = np.asarray(robot.theta_min), np.asarray(robot.theta_max)
    th0 = np.zeros((n, 3))
    th0[n // 2 :] = 0.3 * rng.uniform(lo, hi, size=(n - n // 2, 3))
    w = np.exp(rng.uniform(np.log(0.5), np.log(2.0), size=(n, 3)))
    w[: n // 4] = 1.0
    pay = np.where(np.arange(n) % 2 == 0, 5.0, 0.0)
    rob = np.array([float(robot.lb), float(robot.theta01), *lo, *hi])
    P = np.concatenate([T, l0[:, None], th0, w, pay[:, None], np.broadcast_to(rob, (n, 8))], axis=1)
    nan_lane = P[0].copy()
    nan_lane[0] = np.nan
    far = P[1].copy()
    far[0:3] = (3.0, 0.0, 0.5)  # 3 m in front: no pelvis posture brings the shoulder within l0
    return np.concatenate([P, nan_lane[None], far[None]])


_NAN_LANE, _FAR_LANE = _K - 2, _K - 1


_COMPILED: dict = {}


# Differentiating the unrolled energy solve adds ~30 s of compilation on CPU; it runs for the
# displacement objective always and for the energy objective with REACH_JAX_FULL_TESTS=1.
_FULL = os.environ.get("REACH_JAX_FULL_TESTS") == "1"


def _with_unrolled(name):
    return name == "displacement" or _FULL


def _batched(robot, name):
    """The jitted _K-lane program of one objective, built once per session (its compile is shared)."""
    if name not in _COMPILED:
        _COMPILED[name] = jax.jit(jax.vmap(_program(robot, _DERIV[name], unrolled=_with_unrolled(name))))
    return _COMPILED[name]


@pytest.fixture(scope="module", params=["displacement", "energy"])
def deriv(request, robot):
    name = request.param
    fn = _batched(robot, name)
    P = _base_lanes(robot)
    out = jax.tree_util.tree_map(np.asarray, fn(jnp.asarray(P)))
    return name, fn, P, out


def _fd(fn, p):
    """Central differences of Θ(p), all parameters in one _K-lane call of the same program."""
    lanes = np.repeat(p[None], _K, axis=0)
    for k in range(_P):
        lanes[2 * k, k] += _FD_EPS
        lanes[2 * k + 1, k] -= _FD_EPS
    out = fn(jnp.asarray(lanes))
    th, st = np.asarray(out["theta"]), np.asarray(out["status"])
    return (th[0 : 2 * _P : 2] - th[1 : 2 * _P : 2]).T / (2 * _FD_EPS), st[: 2 * _P]


def _lanes(out, status, k):
    return np.flatnonzero(out["status"][: _K - 2] == status)[:k]


def test_derivative_batch_is_mostly_valid(deriv):
    name, fn, P, out = deriv
    ok = rj.Status.is_ok(out["status"][: _K - 2])
    print(name, rj.Status.counts(out["status"]))
    assert ok.mean() >= 0.85
    assert len(_lanes(out, rj.Status.BOUND_LIMITED, 1)) == 1, "need a bound-limited lane"


def test_jacobians_match_finite_differences(deriv):
    name, fn, P, out = deriv
    lanes = list(_lanes(out, rj.Status.CONVERGED, 3)) + list(_lanes(out, rj.Status.BOUND_LIMITED, 1))
    for i in lanes:
        fd, st = _fd(fn, P[i])
        assert np.all(st == out["status"][i]), (i, st)  # the perturbed problems keep the active set
        for key in ("J", "Jr"):
            err = np.abs(out[key][i] - fd)
            assert np.all(err <= _FD_ATOL), (
                name,
                key,
                i,
                [_PARAMS[k] for k in np.unique(np.nonzero(err > _FD_ATOL)[1])],
                err.max(),
            )
    if name == "displacement":  # the payload only enters the energy
        assert np.all(out["J"][: _K - 2, :, 10] == 0.0)
    else:
        ok = rj.Status.is_ok(out["status"][: _K - 2])
        assert np.max(np.abs(out["J"][: _K - 2][ok, :, 10])) > 1e-4  # the optimum moves with the payload


def test_jacfwd_equals_jacrev(deriv):
    name, fn, P, out = deriv
    np.testing.assert_allclose(out["Jr"], out["J"], atol=1e-10)


def test_implicit_equals_unrolled(deriv):
    """Differentiating 40 unrolled LM iterations gives the same Jacobian wherever they end at the same point."""
    name, fn, P, out = deriv
    if not _with_unrolled(name):
        pytest.skip("unrolled energy derivatives: set REACH_JAX_FULL_TESTS=1 (~30 s more compilation)")
    both = rj.Status.is_ok(out["status"]) & rj.Status.is_ok(out["status_u"])
    same = both & (np.max(np.abs(out["theta"] - out["theta_u"]), axis=1) < 1e-10)
    assert same[: _K - 2].mean() >= 0.8, rj.Status.counts(out["status_u"])
    err = np.max(np.abs(out["J"] - out["Ju"]), axis=(1, 2))
    assert np.all(err[same] <= 1e-7), (np.flatnonzero(same & (err > 1e-7)), err[same].max())


_KKT_ROWS = jax.jit(kkt_rows, static_argnums=(3, 4))


def test_kkt_at_float64_lanes(robot, deriv):
    """The float64 solutions satisfy the KKT rows (with the active set read off the bounds) to 1e-9."""
    name, fn, P, out = deriv
    opts = _DERIV[name]
    spec = (*opts.objective_weights(), opts.energy)
    lo, hi = np.asarray(robot.theta_min), np.asarray(robot.theta_max)
    for i in np.flatnonzero(rj.Status.is_ok(out["status"]))[:8]:
        th = out["theta"][i]
        active = jnp.asarray(np.where(th == lo, -1, np.where(th == hi, 1, 0)), jnp.int8)
        p = P[i]
        data = (
            jnp.asarray(p[None, 0:3]),
            jnp.asarray(p[3:4]),
            jnp.asarray(p[4:7]),
            jnp.asarray(p[7:10]),
            jnp.asarray(p[10]),
            robot,
        )
        Q = jnp.concatenate([jnp.asarray(th), jnp.asarray(out["lam"][i])[None]])
        rows = np.asarray(_KKT_ROWS(Q, active, data, ("right",), spec))
        assert np.max(np.abs(rows)) <= 1e-9, (i, rows)


def test_active_bound_derivatives(deriv):
    """An active bound pins its coordinate: dθ_i/dp = 0 for every input but the bound itself, for which it is 1."""
    name, fn, P, out = deriv
    lanes = np.flatnonzero(out["status"][: _K - 2] == rj.Status.BOUND_LIMITED)
    n_lower = 0
    for i in lanes:
        th = out["theta"][i]
        for c in range(3):
            for first, bound in ((_MIN, P[i, _MIN + c]), (_MAX, P[i, _MAX + c])):
                if th[c] != bound:
                    continue
                n_lower += first == _MIN
                for key in ("J", "Jr"):
                    row = out[key][i, c]
                    np.testing.assert_allclose(row[first + c], 1.0, atol=1e-12)
                    others = np.delete(row, first + c)
                    assert np.all(np.abs(others) <= 1e-12), (name, i, c, row)
    if name == "displacement":
        assert n_lower >= 1, "need a lane on a lower bound"
    # A free coordinate does not move with an inactive bound.
    for i in np.flatnonzero(out["status"][: _K - 2] == rj.Status.CONVERGED):
        assert np.all(out["J"][i, :, _MIN:] == 0.0)


def test_invalid_lanes_have_zero_gradients_under_vmap(deriv):
    name, fn, P, out = deriv
    assert out["status"][_NAN_LANE] == rj.Status.NONFINITE_INPUT
    assert out["status"][_FAR_LANE] == rj.Status.UNREACHABLE
    assert np.all(np.isnan(out["theta"][_NAN_LANE]))
    for key in ("J", "Jr"):
        for lane in (_NAN_LANE, _FAR_LANE):
            assert np.all(out[key][lane] == 0.0), (key, lane)
    # The good lanes get the same Jacobians as in a batch without the bad lanes.
    clean = P.copy()
    clean[_NAN_LANE], clean[_FAR_LANE] = P[2], P[3]
    ref = fn(jnp.asarray(clean))
    good = np.arange(_K - 2)
    for key in ("J", "Jr"):
        np.testing.assert_allclose(out[key][good], np.asarray(ref[key])[good], rtol=0, atol=1e-13)
    np.testing.assert_allclose(np.asarray(ref["J"])[_NAN_LANE], out["J"][2], atol=1e-13)


@pytest.fixture(scope="module")
def unbatched_displacement(robot):
    return jax.jit(_program(robot, _DERIV["displacement"], unrolled=False))


def test_vmap_equals_unbatched(robot, unbatched_displacement):
    one = unbatched_displacement
    batched = _batched(robot, "displacement")
    P = _base_lanes(robot)
    out = batched(jnp.asarray(P))
    for i in [0, 1, 2, 5, _NAN_LANE, _FAR_LANE]:
        ref = one(jnp.asarray(P[i]))
        for key in ("J", "Jr"):
            np.testing.assert_allclose(np.asarray(out[key][i]), np.asarray(ref[key]), rtol=0, atol=1e-12)
        assert int(ref["status"]) == int(out["status"][i])


# ----------------------------------------------------------------------------- mm_des through the table


def _table_slope(table, mm_des):
    """(l0, dl0/dmm) of the table inverse at orientation 0, by linear interpolation read off the table."""
    zero = int(np.argmin(np.abs(np.asarray(table.angles))))
    assert abs(float(table.angles[zero])) < 1e-12
    d = np.asarray(table.distances, np.float64)
    curve = np.asarray(table.mm[zero, zero, zero], np.float64)
    k = int(np.flatnonzero(curve >= mm_des).max())  # the largest distance that still gives mm_des
    assert k + 1 < d.size and curve[k + 1] < mm_des
    slope = (d[k + 1] - d[k]) / (curve[k + 1] - curve[k])
    return d[k] + (mm_des - curve[k]) * slope, slope


def test_mm_des_gradient_is_the_chain_rule(robot, small_table):
    """Displacement objective only: the chain rule does not depend on the objective."""
    fn, P = _batched(robot, "displacement"), _base_lanes(robot)
    opts = _DERIV["displacement"]
    table = small_table.astype(jnp.float64)  # as select_postures does for a float64 query

    def theta_of_mm(mm, target):
        l0, _ = lookup_l0(table, mm, jnp.zeros(3))
        s = rj.solve_pelvis_one(target, l0, jnp.zeros(3), jnp.ones(3), robot, "right", opts)
        return s.theta, (s.theta, l0, s.status)

    dmm = jax.jit(jax.jacfwd(theta_of_mm, has_aux=True))
    for target, mm in (((0.3, -0.3, 0.6), 0.04), ((-0.40, -0.25, 0.10), 0.04), ((0.45, -0.35, 0.9), 0.03)):
        target = jnp.asarray(target, jnp.float64)
        J_mm, (th, l0, st) = dmm(jnp.asarray(mm, jnp.float64), target)
        assert rj.Status.is_ok(st)
        l0_ref, slope = _table_slope(table, mm)
        np.testing.assert_allclose(float(l0), l0_ref, rtol=1e-12)
        # dθ/dl0 of the same problem from the derivative program (lane 0 replaced by this problem).
        lanes = P.copy()
        lanes[0, 0:3], lanes[0, 3], lanes[0, 4:7], lanes[0, 7:10] = np.asarray(target), float(l0), 0.0, 1.0
        J_l0 = np.asarray(fn(jnp.asarray(lanes))["J"])[0, :, 3]
        np.testing.assert_allclose(np.asarray(J_mm), J_l0 * slope, rtol=1e-9, atol=1e-12)
        # and a finite difference of the composition (inside one table segment)
        h = 1e-7
        fd = (
            np.asarray(dmm(jnp.asarray(mm + h), target)[1][0]) - np.asarray(dmm(jnp.asarray(mm - h), target)[1][0])
        ) / (2 * h)
        np.testing.assert_allclose(np.asarray(J_mm), fd, atol=1e-5 * max(1.0, np.abs(fd).max()))
        assert np.abs(J_mm).max() > 0


# ----------------------------------------------------------------------------- bad inputs


def test_bad_payload_and_objective_raise(robot):
    T = np.array([[0.3, -0.3, 0.6], [0.4, -0.2, 0.8]])
    with pytest.raises(rj.InvalidParameterError):
        rj.solve_pelvis(T, 0.5, robot=robot, options=_ENERGY, payload=-1.0)
    with pytest.raises(rj.InvalidParameterError):
        rj.solve_pelvis(T, 0.5, robot=robot, options=_ENERGY, payload=[1.0, -0.5])
    with pytest.raises(rj.ShapeError):
        rj.solve_pelvis(T, 0.5, robot=robot, options=_ENERGY, payload=[1.0, 2.0, 3.0])
    with pytest.raises(rj.ShapeError):
        rj.solve_pelvis(T, 0.5, robot=robot, options=_ENERGY, payload=np.ones((2, 2)))
    with pytest.raises(rj.UnknownNameError):
        rj.SolverOptions(objective="nope")
    with pytest.raises(rj.UnknownNameError):
        rj.SolverOptions(objective="energy", start="nope")
    with pytest.raises(rj.UnknownNameError):
        rj.SolverOptions(energy=EnergyOptions(measure="nope"))


# ----------------------------------------------------------------------------- the paper's signed criterion


def test_signed_energy_reaches_the_bound_optimum_of_slsqp(robot):
    """The paper's criterion (signed work, ramp profile, reach cycle) solves to SLSQP's best optimum.

    Gravity's work is linear in θ1 and falls with |θ2|, so the optimum lies on the bounds; the default
    options for it (grid start, 30 iterations) must find the same minimum as a multi-start SLSQP (bound
    corners and random starts) on f = E/E_unit + energy_reg·displacement, with the constraint written out
    in NumPy here (eq. 2.6).
    """
    from scipy.optimize import minimize

    signed = EnergyOptions(measure="signed", profile="ramp", cycle="reach")
    opts = rj.SolverOptions(objective="energy", energy=signed)
    assert opts.first_start() == "grid" and opts.max_iter == 30
    T, l0 = reachable_targets(robot, 8, seed=1)
    payload = 3.0
    sol = rj.solve_pelvis(T, l0, robot=robot, options=opts, payload=payload)
    r64 = robot.astype(jnp.float64)

    @jax.jit
    def f_and_grad(theta, target):
        def f(th):
            e = energy_term(th, target[None], jnp.zeros(3, th.dtype), jnp.asarray(payload), r64, ("right",), signed)
            return e + opts.energy_reg * jnp.sum(th**2)

        return jax.value_and_grad(f)(theta)

    lo, hi = np.asarray(robot.theta_min), np.asarray(robot.theta_max)
    rng = np.random.default_rng(3)
    corners = [np.array([a, b, c]) for a in lo[:1] for b in (lo[1], hi[1]) for c in (lo[2], 0.0, hi[2])]
    ok = np.asarray(sol.ok)
    # Not every lane yet: on 64 reachable targets 80 % are valid (MAX_ITER 10, NOT_MINIMUM 3), from Θ0 ~0 %.
    assert ok.sum() >= 6, sol.summary()
    for i in np.nonzero(ok)[0]:

        def fun(th, i=i):
            v, g = f_and_grad(jnp.asarray(th), jnp.asarray(T[i]))
            return float(v), np.asarray(g, np.float64)

        cons = {"type": "eq", "fun": lambda th, i=i: np.linalg.norm(T[i] - _shoulder(th, robot)) - l0[i]}
        best = np.inf
        for x0 in [np.zeros(3), *corners, *rng.uniform(lo, hi, (4, 3))]:
            r = minimize(fun, x0, jac=True, method="SLSQP", bounds=list(zip(lo, hi)), constraints=[cons],
                         options=dict(ftol=1e-12, maxiter=300))  # fmt: skip
            if r.success and abs(cons["fun"](r.x)) < 1e-7:
                best = min(best, r.fun)
        assert np.isfinite(best), i
        ours = float(fun(np.asarray(sol.theta[i]))[0])
        assert abs(np.linalg.norm(T[i] - _shoulder(np.asarray(sol.theta[i]), robot)) - l0[i]) < 1e-7
        assert ours <= best + 1e-6 * max(1.0, abs(best)), (i, ours, best)  # SLSQP's best minimum, or better
