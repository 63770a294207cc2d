"""Oracle tests of the balance plant, gain design and controller tick (paper §3).

Derivations: docs/derivations.md#balancing-controller.

Everything here runs in float64 (x64 is enabled in conftest.py) and uses only the
linear models: no MuJoCo/MJX. Oracles are SciPy, python-control, a hand-written
ODE of the corrected eq. 3.1, float64 central differences of the nonlinear pendulum, the
separation principle and the values printed in docs/derivations.md#identified-fit.

Which plant a test uses is said in each test: "identified fit" is
``from_identified()`` with the paper's (a, ω_n, ξ) = (38.33, 5.342, 0.07649);
"full model" is ``pendulum(K, b, m, l)`` with physical values that are not tied to
the fit.
"""

from __future__ import annotations

import control
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.integrate
import scipy.linalg
import scipy.signal
from hypothesis import given, settings
from hypothesis import strategies as st

from reach_jax.balance.controller import (
    ControllerGains,
    ControllerState,
    DesignParams,
    controller_step,
    design_gains,
    open_loop_gains,
    plane_step,
    validate_gains,
)
from reach_jax.balance.design import (
    ackermann,
    char_poly_z,
    lqr_integral,
    observer_gain,
    second_order_poles,
    state_feedback_gain,
)
from reach_jax.balance.plant import (
    GRAVITY,
    PAPER_FIT,
    StateSpace,
    dc_gain,
    discretize,
    from_identified,
    identified_fit,
    pendulum,
    poles,
    state_space,
    transfer_function,
    zeros,
)
from reach_jax.errors import InvalidParameterError, ReachJaxError, ShapeError

DT = 0.004  # the controller's default sample time (s)

# Full corrected model with physical values (not derived from the identified fit).
FULL_MODELS = [
    dict(K=1500.0, b=30.0, m=60.0, l=0.9, g=GRAVITY),
    dict(K=900.0, b=0.0, m=40.0, l=1.2, g=GRAVITY),  # undamped joint: b = 0 is allowed
    dict(K=5000.0, b=400.0, m=80.0, l=0.8, g=9.80665),  # heavily damped: real poles
]


def _np_ss(ss: StateSpace):
    return tuple(np.asarray(v, dtype=float) for v in (ss.A, ss.B, ss.C, ss.D))


def _nonlinear_pendulum(K, b, m, l, g):
    """(θ̈, ZMP) of the nonlinear model, written from the physics, not from eq. 3.2.

    m l² θ̈ = −K(θ − u/l) − b θ̇ + m g l sin θ (eq. 3.1 before the small-angle step), and the ZMP of a
    point mass at (x_c, z_c) = (l sin θ, l cos θ) above a pivot on the floor: x_c − z_c ẍ_c / (g + z̈_c).
    """

    def f(x, u):
        th, thd = x
        thdd = (-K * (th - u / l) - b * thd + m * g * l * np.sin(th)) / (m * l**2)
        xdd = l * (np.cos(th) * thdd - np.sin(th) * thd**2)
        zdd = -l * (np.sin(th) * thdd + np.cos(th) * thd**2)
        return thdd, l * np.sin(th) - l * np.cos(th) * xdd / (g + zdd)

    return f


def _linearise(f, h=1e-6):
    """(A, B, C, D) at x = 0, u = 0 by float64 central differences of f(x, u) = (θ̈, ZMP)."""
    cols = []
    for e in np.eye(3):
        hi, lo = f(h * e[:2], h * e[2]), f(-h * e[:2], -h * e[2])
        cols.append([(a - b) / (2 * h) for a, b in zip(hi, lo, strict=True)])
    (a0, c0), (a1, c1), (b2, d2) = cols  # d/dθ, d/dθ̇, d/du of (θ̈, ZMP)
    return np.array([[0.0, 1.0], [a0, a1]]), np.array([0.0, b2]), np.array([c0, c1]), d2


def _ode_rhs(K, b, m, l, g, u):
    """θ̈ from m l² θ̈ = −K(θ − u/l) − b θ̇ + m g l θ (corrected eq. 3.1)."""

    def f(t, x):
        th, thd = x
        thdd = (-K * (th - u(t) / l) - b * thd + m * g * l * th) / (m * l**2)
        return [thd, thdd]

    return f


def _sorted_c(z):
    z = np.asarray(z, dtype=complex)
    return z[np.lexsort((np.round(z.imag, 9), np.round(z.real, 9)))]


def _two_planes(dt=DT):
    """Stacked ZOH plants of two planes (sagittal: identified fit; lateral: another valid fit)."""
    ps = [from_identified(), from_identified(a=45.0, wn=5.0, xi=0.1, m=55.2)]
    ds = [discretize(state_space(p), dt) for p in ps]
    return ps, jax.tree.map(lambda *xs: jnp.stack(xs), *ds)


def _plane(plant_d, i):
    return jax.tree.map(lambda v: v[i], plant_d)


# --------------------------------------------------------------------------------------
# 1. state_space against eq. 3.2 (corrected) and an independent ODE simulation
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("vals", FULL_MODELS)
def test_state_space_is_the_linearised_nonlinear_pendulum_full_model(vals):
    """Full model: (A, B, C, D) of eq. 3.2 (corrected) equal the Jacobians at rest of the nonlinear pendulum
    and of the point-mass ZMP, taken by float64 central differences (_nonlinear_pendulum)."""
    ss = state_space(pendulum(**vals))
    A, B, C, D = _np_ss(ss)
    A0, B0, C0, D0 = _linearise(_nonlinear_pendulum(**vals))
    np.testing.assert_allclose(A, A0, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(B, B0, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(C, C0, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(D, D0, rtol=1e-9)
    assert ss.dt is None
    assert A.shape == (2, 2) and B.shape == (2,) and C.shape == (2,) and np.shape(D) == ()
    assert ss.A.dtype == jnp.float64


def test_state_space_identified_fit_reads_a_wn_xi():
    """Identified fit: A's second row is [−ω_n², −2ξω_n] and B₂ = a / l (u in metres)."""
    a, wn, xi = PAPER_FIT
    p = from_identified()
    A, B, C, D = _np_ss(state_space(p))
    l = GRAVITY / (a - wn**2)
    np.testing.assert_allclose(A, [[0.0, 1.0], [-(wn**2), -2 * xi * wn]], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(B, [0.0, a / l], rtol=1e-12, atol=1e-14)
    # C = [K/mg, b/mg] = l²/g · [a, 2ξω_n];  D = −K/(m g l) = −a l / g
    np.testing.assert_allclose(C, l**2 / GRAVITY * np.array([a, 2 * xi * wn]), rtol=1e-12)
    np.testing.assert_allclose(D, -a * l / GRAVITY, rtol=1e-12)


@pytest.mark.parametrize("vals", FULL_MODELS[:2])
def test_state_space_equals_pointwise_ode_and_zmp_definition(vals):
    """A x + B u is the ODE's right-hand side and C x + D u = l θ − (l²/g) θ̈, at random points."""
    K, b, m, l, g = (vals[k] for k in "Kbmlg")
    A, B, C, D = _np_ss(state_space(pendulum(**vals)))
    rng = np.random.default_rng(0)
    for _ in range(20):
        x = rng.normal(scale=[0.05, 0.3])
        u = rng.normal(scale=0.05)
        xdot = _ode_rhs(K, b, m, l, g, lambda t, u=u: u)(0.0, x)
        np.testing.assert_allclose(A @ x + B * u, xdot, rtol=1e-12, atol=1e-14)
        zmp = l * x[0] - l**2 / g * xdot[1]
        np.testing.assert_allclose(C @ x + D * u, zmp, rtol=1e-11, atol=1e-14)


@pytest.mark.parametrize("plant", ["full", "identified"])
def test_state_space_step_response_matches_ode_simulation(plant):
    """Step of the COM reference: ZMP from solve_ivp of eq. 3.1 equals lsim and forced_response."""
    if plant == "full":
        vals = FULL_MODELS[0]
        p = pendulum(**vals)
    else:
        p = from_identified()
        vals = {k: float(getattr(p, k)) for k in "Kbmlg"}
    K, b, m, l, g = (vals[k] for k in "Kbmlg")
    u0 = 0.02  # 2 cm COM step
    T = np.linspace(0.0, 3.0, 1501)
    sol = scipy.integrate.solve_ivp(
        _ode_rhs(K, b, m, l, g, lambda t: u0),
        (T[0], T[-1]),
        [0.0, 0.0],
        t_eval=T,
        rtol=1e-11,
        atol=1e-13,
        method="DOP853",
    )
    assert sol.success
    th, thd = sol.y
    thdd = (-K * (th - u0 / l) - b * thd + m * g * l * th) / (m * l**2)
    zmp_ode = l * th - l**2 / g * thdd

    A, B, C, D = _np_ss(state_space(p))
    U = np.full_like(T, u0)
    _, y_lsim, x_lsim = scipy.signal.lsim((A, B[:, None], C[None], [[D]]), U, T)
    resp = control.forced_response(control.ss(A, B[:, None], C[None], [[D]]), T, U)
    scale = np.max(np.abs(zmp_ode))
    np.testing.assert_allclose(x_lsim[:, 0], th, atol=1e-7 * np.max(np.abs(th)))
    np.testing.assert_allclose(y_lsim, zmp_ode, atol=1e-7 * scale)
    np.testing.assert_allclose(np.ravel(resp.outputs), zmp_ode, atol=1e-7 * scale)
    # Non-minimum phase: the ZMP first jumps opposite to the COM step (D u0 < 0) ...
    np.testing.assert_allclose(zmp_ode[0], -K * u0 / (m * g * l), rtol=1e-9)
    assert zmp_ode[0] < 0 < u0


# --------------------------------------------------------------------------------------
# 2. poles, zeros, DC gain, transfer function; documented values; identified-fit round trip
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("plant", ["full0", "full1", "full2", "identified"])
def test_poles_zeros_dcgain_tf_match_python_control(plant):
    p = from_identified() if plant == "identified" else pendulum(**FULL_MODELS[int(plant[-1])])
    A, B, C, D = _np_ss(state_space(p))
    sys = control.ss(A, B[:, None], C[None], [[D]])

    np.testing.assert_allclose(_sorted_c(poles(p)), _sorted_c(control.poles(sys)), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(_sorted_c(zeros(p)), _sorted_c(control.zeros(sys)), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(float(dc_gain(p)), float(np.real(control.dcgain(sys))), rtol=1e-10)

    tf = control.ss2tf(sys)
    num_c = np.asarray(tf.num[0][0], dtype=float)
    den_c = np.asarray(tf.den[0][0], dtype=float)
    num_c, den_c = num_c / den_c[0], den_c / den_c[0]
    num, den = (np.asarray(v) for v in transfer_function(p))
    assert num.shape == (3,) and den.shape == (3,)
    np.testing.assert_allclose(den, den_c, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(num, np.pad(num_c, (3 - num_c.size, 0)), rtol=1e-9, atol=1e-9 * abs(num[0]))

    # Corrected eq. 3.4 (u in metres): −(K/(m g l)) (s² − g/l) / (s² + (b/ml²) s + K/ml² − g/l)
    K, b, m, l, g = (float(getattr(p, k)) for k in "Kbmlg")
    np.testing.assert_allclose(num, -(K / (m * g * l)) * np.array([1.0, 0.0, -g / l]), rtol=1e-12)
    np.testing.assert_allclose(den, [1.0, b / (m * l**2), K / (m * l**2) - g / l], rtol=1e-12)
    # DC gain is num(0)/den(0), and the zeros are ±√(g/l), one in the right half plane
    np.testing.assert_allclose(float(dc_gain(p)), num[2] / den[2], rtol=1e-12)
    z = np.asarray(zeros(p))
    np.testing.assert_allclose(np.sort(z), [-np.sqrt(g / l), np.sqrt(g / l)], rtol=1e-12)
    assert np.sum(z > 0) == 1
    # open-loop stable (K > m g l)
    assert np.all(np.real(np.asarray(poles(p))) <= 0)


def test_identified_fit_matches_documented_values():
    """docs/derivations.md#identified-fit: poles −0.4086 ± 5.3263j, DC gain ≈ 1.3432, l ≈ 1.0017 m."""
    a, wn, xi = 38.33, 5.342, 0.07649
    assert PAPER_FIT == (a, wn, xi)
    p = from_identified()
    P = _sorted_c(poles(p))
    # ω_n√(1−ξ²) = 5.3263498 sits on a rounding edge (5.3264 if rounded via 5.326350), so allow 1e-4.
    np.testing.assert_allclose(P, [-0.4086 - 5.3264j, -0.4086 + 5.3264j], atol=1e-4)
    wd = wn * np.sqrt(1 - xi**2)
    np.testing.assert_allclose(P, [-xi * wn - 1j * wd, -xi * wn + 1j * wd], rtol=1e-12)
    np.testing.assert_allclose(float(dc_gain(p)), 1.3432, atol=5e-5)
    np.testing.assert_allclose(float(dc_gain(p)), a / wn**2, rtol=1e-12)
    np.testing.assert_allclose(float(p.l), 1.0017, atol=5e-5)
    m, l = float(p.m), float(p.l)
    np.testing.assert_allclose(float(p.K), 38.33 * m * l**2, rtol=1e-12)
    np.testing.assert_allclose(float(p.b), 2 * xi * wn * m * l**2, rtol=1e-12)
    np.testing.assert_allclose(float(p.b) / (m * l**2), 0.8172, atol=5e-5)
    z = np.asarray(zeros(p))
    np.testing.assert_allclose(np.sort(z), [-np.sqrt(GRAVITY / l), np.sqrt(GRAVITY / l)], rtol=1e-12)
    assert np.max(z) > 0  # right-half-plane zero: non-minimum phase
    num, den = (np.asarray(v) for v in transfer_function(p))
    np.testing.assert_allclose(den, [1.0, 2 * xi * wn, wn**2], rtol=1e-12)
    np.testing.assert_allclose(np.roots(num), [np.sqrt(GRAVITY / l), -np.sqrt(GRAVITY / l)], rtol=1e-9)


@settings(max_examples=25, deadline=None)
@given(
    wn=st.floats(0.5, 20.0),
    ratio=st.floats(1.01, 20.0),
    xi=st.floats(0.0, 2.0),
    m=st.floats(1.0, 200.0),
)
def test_identified_fit_round_trip(wn, ratio, xi, m):
    a = ratio * wn**2  # a > ω_n²
    p = from_identified(a, wn, xi, m=m)
    a2, wn2, xi2 = (float(v) for v in identified_fit(p))
    np.testing.assert_allclose([a2, wn2, xi2], [a, wn, xi], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(float(p.m), m, rtol=1e-15)
    np.testing.assert_allclose(float(p.l), GRAVITY / (a - wn**2), rtol=1e-12)
    assert float(p.K) > float(p.m) * float(p.g) * float(p.l)
    # the plant's poles are those of s² + 2ξω_n s + ω_n², its DC gain a/ω_n²
    np.testing.assert_allclose(
        _sorted_c(poles(p)), _sorted_c(np.roots([1.0, 2 * xi * wn, wn**2])), rtol=1e-7, atol=1e-7 * wn
    )
    np.testing.assert_allclose(float(dc_gain(p)), a / wn**2, rtol=1e-10)


# --------------------------------------------------------------------------------------
# 3. discretize against scipy's zero-order hold
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("dt", [0.001, DT, 0.25])
@pytest.mark.parametrize("plant", ["full2", "identified"])
def test_discretize_matches_scipy_zoh(plant, dt):
    p = from_identified() if plant == "identified" else pendulum(**FULL_MODELS[int(plant[-1])])
    ss = state_space(p)
    A, B, C, D = _np_ss(ss)
    Ad, Bd, Cd, Dd, dtd = scipy.signal.cont2discrete((A, B[:, None], C[None], [[D]]), dt, method="zoh")
    sd = discretize(ss, dt)
    assert sd.dt == dt == dtd
    np.testing.assert_allclose(np.asarray(sd.A), Ad, rtol=1e-11, atol=1e-14)
    np.testing.assert_allclose(np.asarray(sd.B), Bd.ravel(), rtol=1e-11, atol=1e-16)
    np.testing.assert_allclose(np.asarray(sd.C), Cd.ravel(), rtol=1e-15)
    np.testing.assert_allclose(np.asarray(sd.D), np.asarray(Dd).item(), rtol=1e-15)
    # A_d = expm(A dt) independently
    np.testing.assert_allclose(np.asarray(sd.A), scipy.linalg.expm(A * dt), rtol=1e-11, atol=1e-14)


# --------------------------------------------------------------------------------------
# 4. pole placement: ackermann / state_feedback_gain / observer_gain / char_poly_z
# --------------------------------------------------------------------------------------

POLE_CASES = [(8.0, 0.5), (8.0, 1.0), (8.0, 1.7), (30.0, 0.7), (30.0, 1.0), (30.0, 2.5)]


@pytest.mark.parametrize("wn,zeta", [(8.0, 0.3), (12.0, 1.0), (5.0, 1.8), (1.0, 0.0)])
def test_second_order_poles_are_roots(wn, zeta):
    P = np.asarray(second_order_poles(wn, zeta))
    np.testing.assert_allclose(_sorted_c(P), _sorted_c(np.roots([1.0, 2 * zeta * wn, wn**2])), atol=1e-6 * wn)
    np.testing.assert_allclose(np.prod(P), wn**2, rtol=1e-12)
    np.testing.assert_allclose(np.sum(P), -2 * zeta * wn, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("wn,zeta", POLE_CASES)
def test_char_poly_z_has_roots_exp_s_dt(wn, zeta):
    c = np.asarray(char_poly_z(wn, zeta, DT))
    target = np.exp(np.asarray(second_order_poles(wn, zeta)) * DT)
    np.testing.assert_allclose(c, np.real(np.poly(target)), rtol=1e-12, atol=1e-14)


def _check_placed(Acl, wn, zeta, dt):
    target = np.exp(np.asarray(second_order_poles(wn, zeta)) * dt)
    # characteristic polynomial: tight (well conditioned even for a double pole)
    np.testing.assert_allclose(np.real(np.poly(Acl)), np.real(np.poly(target)), rtol=1e-9, atol=1e-11)
    # eigenvalues: loose enough for a double root (ζ = 1) whose eigenvalues split as √eps
    np.testing.assert_allclose(_sorted_c(np.linalg.eigvals(Acl)), _sorted_c(target), atol=1e-6)


@pytest.mark.parametrize("wn,zeta", POLE_CASES)
@pytest.mark.parametrize("plant", ["identified", "full0"])
def test_state_feedback_gain_places_poles(plant, wn, zeta):
    p = from_identified() if plant == "identified" else pendulum(**FULL_MODELS[0])
    pd = discretize(state_space(p), DT)
    Ad, Bd, Cd, _ = _np_ss(pd)
    K = np.asarray(state_feedback_gain(pd, wn, zeta))
    assert K.shape == (2,)
    _check_placed(Ad - np.outer(Bd, K), wn, zeta, DT)

    target = np.exp(np.asarray(second_order_poles(wn, zeta)) * DT)
    K_acker = np.asarray(control.acker(Ad, Bd[:, None], target)).ravel()
    np.testing.assert_allclose(K, np.real(K_acker), rtol=1e-7, atol=1e-9)
    if zeta != 1.0:  # place_poles needs distinct poles for a single input
        K_place = scipy.signal.place_poles(Ad, Bd[:, None], target).gain_matrix.ravel()
        np.testing.assert_allclose(K, K_place, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("wn,zeta", POLE_CASES)
@pytest.mark.parametrize("plant", ["identified", "full0"])
def test_observer_gain_places_poles(plant, wn, zeta):
    p = from_identified() if plant == "identified" else pendulum(**FULL_MODELS[0])
    pd = discretize(state_space(p), DT)
    Ad, Bd, Cd, _ = _np_ss(pd)
    L = np.asarray(observer_gain(pd, wn, zeta))
    assert L.shape == (2,)
    _check_placed(Ad - np.outer(L, Cd), wn, zeta, DT)

    target = np.exp(np.asarray(second_order_poles(wn, zeta)) * DT)
    L_acker = np.asarray(control.acker(Ad.T, Cd[:, None], target)).ravel()
    np.testing.assert_allclose(L, np.real(L_acker), rtol=1e-7, atol=1e-9)
    if zeta != 1.0:
        L_place = scipy.signal.place_poles(Ad.T, Cd[:, None], target).gain_matrix.ravel()
        np.testing.assert_allclose(L, L_place, rtol=1e-6, atol=1e-9)


def test_ackermann_generic_third_order():
    """Ackermann for n = 3 with an arbitrary monic polynomial: eig(A − B Kᵀ) are its roots."""
    rng = np.random.default_rng(3)
    A = rng.normal(size=(3, 3))
    B = rng.normal(size=3)
    target = np.array([0.5, 0.2 + 0.3j, 0.2 - 0.3j])
    c = np.real(np.poly(target))
    K = np.asarray(ackermann(jnp.asarray(A), jnp.asarray(B), jnp.asarray(c)))
    np.testing.assert_allclose(np.real(np.poly(A - np.outer(B, K))), c, rtol=1e-9, atol=1e-10)
    K_acker = np.asarray(control.acker(A, B[:, None], target)).ravel()
    np.testing.assert_allclose(K, np.real(K_acker), rtol=1e-8, atol=1e-10)


# one compile each, shared by the tests below (ω_n and ζ traced, dt static)
_cpz = jax.jit(char_poly_z, static_argnums=2)
_cpz_dzeta = jax.jit(jax.jacfwd(char_poly_z, argnums=1), static_argnums=2)
_cpz_dwn = jax.jit(jax.jacfwd(char_poly_z, argnums=0), static_argnums=2)


def _fd(f, x, h):
    return (f(x + h) - f(x - h)) / (2 * h)


@pytest.mark.parametrize("wn", [8.0, 30.0])
def test_char_poly_z_continuous_and_differentiable_across_zeta_one(wn):
    dt = DT
    f = lambda z: _cpz(wn, z, dt)  # noqa: E731
    jac = lambda z: _cpz_dzeta(wn, z, dt)  # noqa: E731
    at1 = np.asarray(f(1.0))
    # continuity of the value: the cos and cosh branches meet at the double root e^{−ω dt}
    np.testing.assert_allclose(at1, [1.0, -2 * np.exp(-wn * dt), np.exp(-2 * wn * dt)], rtol=1e-14)
    for eps in (1e-9, 1e-7):
        np.testing.assert_allclose(np.asarray(f(1.0 - eps)), at1, atol=eps)
        np.testing.assert_allclose(np.asarray(f(1.0 + eps)), at1, atol=eps)
    # d c1 / dζ at ζ = 1 (limit of either branch): 2x e^{−x}(1 − x), x = ω dt;  d c0/dζ = −2x e^{−2x}
    x = wn * dt
    limit = np.array([0.0, 2 * x * np.exp(-x) * (1 - x), -2 * x * np.exp(-2 * x)])
    for side in (-1.0, 1.0):
        for delta in (1e-6, 1e-4, 1e-2):
            z = 1.0 + side * delta
            g = np.asarray(jac(z))
            assert np.all(np.isfinite(g))
            h = delta / 10  # stay on one side of ζ = 1
            np.testing.assert_allclose(g, np.asarray(_fd(f, z, h)), rtol=1e-6, atol=1e-9)
            if delta <= 1e-4:
                np.testing.assert_allclose(g, limit, rtol=1e-3, atol=1e-9)
    # and the ω_n derivative is smooth across ζ = 1 too
    for z in (1.0 - 1e-5, 1.0, 1.0 + 1e-5):
        gw = np.asarray(_cpz_dwn(wn, z, dt))
        np.testing.assert_allclose(gw, np.asarray(_fd(lambda w, z=z: _cpz(w, z, dt), wn, 1e-5)), rtol=1e-6)


@pytest.mark.parametrize("wn", [8.0, 30.0])
def test_char_poly_z_grad_finite_at_exactly_zeta_one(wn):
    x = wn * DT
    g = np.asarray(_cpz_dzeta(wn, 1.0, DT))
    np.testing.assert_allclose(g, [0.0, 2 * x * np.exp(-x) * (1 - x), -2 * x * np.exp(-2 * x)], rtol=1e-9, atol=1e-12)


def _closed_loop_quantities(pd, v):
    """Nonlinear closed-loop functions of the design v = (ω_n, ζ, ω_obs, ζ_obs): gains, DC gain, observer decay."""
    K = state_feedback_gain(pd, v[0], v[1])
    L = observer_gain(pd, v[2], v[3])
    Acl = pd.A - jnp.outer(pd.B, K)
    n = Acl.shape[0]
    # DC gain from an added reference r (u = r − K x) to the ZMP
    dc = (pd.C - pd.D * K) @ jnp.linalg.solve(jnp.eye(n) - Acl, pd.B) + pd.D
    Ao = pd.A - jnp.outer(L, pd.C)
    e = jnp.linalg.matrix_power(Ao, 50) @ jnp.array([0.01, 0.0])
    return jnp.concatenate([K, L, dc[None], e])


def _closed_loop_quantities_oracle(pd, v):
    """The same quantities from NumPy + python-control (roots of s² + 2ζω s + ω², control.acker)."""
    A, B, C, D = _np_ss(pd)

    def target(wn, zeta):
        return np.exp(np.roots([1.0, 2 * zeta * wn, wn**2]) * pd.dt)

    K = np.real(np.asarray(control.acker(A, B[:, None], target(v[0], v[1])))).ravel()
    L = np.real(np.asarray(control.acker(A.T, C[:, None], target(v[2], v[3])))).ravel()
    Acl = A - np.outer(B, K)
    dc = (C - D * K) @ np.linalg.solve(np.eye(2) - Acl, B) + D
    e = np.linalg.matrix_power(A - np.outer(L, C), 50) @ np.array([0.01, 0.0])
    return np.concatenate([K, L, [dc], e])


_cl_jacrev = jax.jit(jax.jacrev(_closed_loop_quantities, argnums=1))


@pytest.mark.parametrize("zeta,zeta_o", [(0.6, 0.8), (1.3, 1.6), (1.0 - 1e-3, 1.0 + 1e-3)])
def test_closed_loop_gradient_matches_finite_differences(zeta, zeta_o):
    """Identified fit: reverse-mode (jax.grad per output) derivatives of (K, L, closed-loop DC gain,
    observer error after 50 ticks) w.r.t. (ω_n, ζ, ω_obs, ζ_obs) against central differences of an
    independent NumPy/python-control computation of the same quantities."""
    pd = discretize(state_space(from_identified()), DT)
    args = np.array([8.0, zeta, 30.0, zeta_o])
    J = np.asarray(_cl_jacrev(pd, jnp.asarray(args)))
    assert np.all(np.isfinite(J))
    np.testing.assert_allclose(
        np.asarray(_closed_loop_quantities(pd, jnp.asarray(args))),
        _closed_loop_quantities_oracle(pd, args),
        rtol=1e-7,
        atol=1e-12,
    )
    for j in range(4):
        h = 1e-6 * abs(args[j])  # < 1e-3: stays on one side of ζ = 1
        e = np.zeros(4)
        e[j] = h
        fd = (_closed_loop_quantities_oracle(pd, args + e) - _closed_loop_quantities_oracle(pd, args - e)) / (2 * h)
        scale = np.maximum(np.abs(J[:, j]), 1e-3 * np.max(np.abs(J[:, j])))
        np.testing.assert_array_less(np.abs(J[:, j] - fd), 1e-4 * scale + 1e-12)
    assert np.linalg.norm(J[:2, :2]) > 0 and np.linalg.norm(J[2:4, 2:4]) > 0
    # the controller gains do not depend on the observer design and vice versa
    np.testing.assert_allclose(J[:2, 2:], 0.0, atol=1e-14)
    np.testing.assert_allclose(J[2:4, :2], 0.0, atol=1e-14)
    np.testing.assert_allclose(J[4, 2:], 0.0, atol=1e-14)  # DC gain: state feedback only


# --------------------------------------------------------------------------------------
# 5. lqr_integral against scipy's discrete ARE on the augmented problem
# --------------------------------------------------------------------------------------


def _lqr_oracle(pd, q_zmp, q_int, q_rate, r):
    """Augmented ξ = [θ, θ̇, z], z⁺ = z + dt (C x + D u), cost q_zmp ZMP² + q_int z² + q_rate θ̇² + r u²."""
    A, B, C, D = _np_ss(pd)
    dt = pd.dt
    Aa = np.block([[A, np.zeros((2, 1))], [dt * C[None], np.ones((1, 1))]])
    Ba = np.array([[B[0]], [B[1]], [dt * D]])
    # ZMP = H ξ + D u with H = [C, 0]; expand q_zmp (H ξ + D u)²
    H = np.array([C[0], C[1], 0.0])
    Q = q_zmp * np.outer(H, H) + np.diag([0.0, q_rate, q_int])
    N = q_zmp * D * H[:, None]
    R = np.array([[r + q_zmp * D**2]])
    P = scipy.linalg.solve_discrete_are(Aa, Ba, Q, R, s=N)
    Ka = np.linalg.solve(R + Ba.T @ P @ Ba, Ba.T @ P @ Aa + N.T).ravel()
    return Aa, Ba, Ka


@pytest.mark.parametrize(
    "weights",
    [dict(), dict(q_zmp=1e3, q_int=1e5, q_rate=10.0, r=0.5), dict(q_zmp=1.0, q_int=100.0, q_rate=0.0, r=10.0)],
)
@pytest.mark.parametrize("plant", ["identified", "full0"])
def test_lqr_integral_matches_scipy_dare_and_is_stable(plant, weights):
    p = from_identified() if plant == "identified" else pendulum(**FULL_MODELS[0])
    pd = discretize(state_space(p), DT)
    w = dict(q_zmp=1e4, q_int=1e4, q_rate=0.0, r=1.0) | weights
    K, ki = lqr_integral(pd, **weights)
    K, ki = np.asarray(K, dtype=float), float(ki)
    Aa, Ba, Ka = _lqr_oracle(pd, **w)
    assert K.shape == (2,)
    np.testing.assert_allclose(np.r_[K, ki], Ka, rtol=1e-6, atol=1e-10)
    rho = np.max(np.abs(np.linalg.eigvals(Aa - Ba @ np.r_[K, ki][None])))
    assert rho < 1.0
    assert ki > 0  # integral action pushes against a positive ZMP integral (positive DC gain)


def test_lqr_integral_rejects_bad_weights():
    pd = discretize(state_space(from_identified()), DT)
    with pytest.raises(InvalidParameterError):
        lqr_integral(pd, r=0.0)
    with pytest.raises(InvalidParameterError):
        lqr_integral(pd, q_zmp=float("nan"))


# --------------------------------------------------------------------------------------
# 6. controller_step / plane_step in closed loop with the discrete linear plant
# --------------------------------------------------------------------------------------


def _design(kp=0.2, ki=2.0, u_max=0.1):
    two = lambda v: jnp.array([v, v], dtype=jnp.float64)  # noqa: E731
    return DesignParams(
        wn=two(8.0),
        zeta=two(0.7),
        wn_obs=two(30.0),
        zeta_obs=two(0.9),
        kp=two(kp),
        ki=two(ki),
        u_max=two(u_max),
    )


@jax.jit
def _simulate_jit(plant_d, gains, x0, d_out, w_in):
    def body(carry, _):
        x, s = carry
        y = jnp.einsum("pi,pi->p", plant_d.C, x) + plant_d.D * (s.u + w_in) + d_out
        u, s2 = controller_step(plant_d, gains, s, y)
        x2 = jnp.einsum("pij,pj->pi", plant_d.A, x) + plant_d.B * (u + w_in)[:, None]
        return (x2, s2), (y, u, x, s.xhat, s2.z)

    return jax.lax.scan(body, (x0, ControllerState.zeros(x0.dtype)), None, length=N_SIM)[1]


def _simulate(plant_d, gains, x0, d_out=(0.0, 0.0), w_in=(0.0, 0.0)):
    """x_{k+1} = A x_k + B (u_k + w), y_k = C x_k + D (u_{k−1} + w) + d (controller docstring convention).

    d is a constant ZMP (output) offset, w a constant offset of the realised COM reference (input).
    Returns (y, u, x, x̂, z), each (N_SIM, 2[, 2]).
    """
    f64 = lambda v: jnp.asarray(v, dtype=jnp.float64)  # noqa: E731
    return [np.asarray(o) for o in _simulate_jit(plant_d, gains, f64(x0), f64(d_out), f64(w_in))]


N_SIM = 10000  # 40 s at 250 Hz; also long enough for a pinned (saturated) plant to settle open loop


def test_closed_loop_observer_converges_and_error_follows_A_minus_LC():
    """No disturbance, initial tilt: observer error e_k = (A_d − L C)^k e_0 → 0 and the ZMP → 0."""
    ps, pd = _two_planes()
    gains = design_gains(pd, _design(u_max=1.0))
    x0 = np.array([[0.01, 0.0], [-0.008, 0.02]])
    y, u, x, xhat, _ = _simulate(pd, gains, x0)
    err = x - xhat
    for i in range(2):
        Ao = np.asarray(pd.A[i]) - np.outer(np.asarray(gains.L[i]), np.asarray(pd.C[i]))
        e = x0[i].copy()
        for k in range(60):
            np.testing.assert_allclose(err[k, i], e, atol=1e-13)
            e = Ao @ e
    assert np.max(np.abs(err[-100:])) < 1e-10
    assert np.max(np.abs(y[-100:])) < 1e-6 * np.max(np.abs(y))
    assert np.max(np.abs(x[-100:])) < 1e-6 * np.max(np.abs(x0))
    assert np.max(np.abs(u)) < 1.0  # this case never saturates: the loop is linear


@pytest.mark.parametrize("kind", ["output", "input"])
def test_closed_loop_rejects_constant_disturbance_with_integral(kind):
    """Constant ZMP offset (output) or COM-reference offset (input): PI action drives the ZMP to 0."""
    ps, pd = _two_planes()
    gains = design_gains(pd, _design(kp=0.2, ki=2.0, u_max=1.0))
    dist = np.array([0.01, -0.006])
    kw = dict(d_out=dist) if kind == "output" else dict(w_in=dist)
    y, u, x, xhat, z = _simulate(pd, gains, np.zeros((2, 2)), **kw)
    assert np.all(np.isfinite(y)) and np.max(np.abs(u)) < 1.0  # unsaturated
    assert np.max(np.abs(y[-100:])) < 1e-5 * np.max(np.abs(dist))
    assert np.max(np.abs(np.diff(z[-100:], axis=0))) < 1e-9
    # steady state command from the plant's DC gain alone
    dc = np.array([float(dc_gain(p)) for p in ps])
    u_ss = -dist / dc if kind == "output" else -dist
    np.testing.assert_allclose(u[-1], u_ss, rtol=1e-5)


def test_closed_loop_without_integral_leaves_zmp_offset():
    """Contrast: with ki = kp = 0 a constant output disturbance is not rejected."""
    _, pd = _two_planes()
    gains = design_gains(pd, _design(kp=0.0, ki=0.0))
    dist = np.array([0.01, -0.006])
    y, *_ = _simulate(pd, gains, np.zeros((2, 2)), d_out=dist)
    assert np.all(np.abs(y[-1]) > 0.1 * np.abs(dist))


def test_closed_loop_saturates_at_u_max():
    """A disturbance too large to cancel: |u| ≤ u_max, u pins at the bound, ZMP settles at d − G(0) u_max."""
    ps, pd = _two_planes()
    u_max = 0.02
    gains = design_gains(pd, _design(u_max=u_max))
    dist = np.array([0.2, -0.2])
    y, u, x, xhat, z = _simulate(pd, gains, np.zeros((2, 2)), d_out=dist)
    assert np.all(np.abs(u) <= u_max)
    np.testing.assert_array_equal(u[-200:], np.broadcast_to(-np.sign(dist) * u_max, (200, 2)))
    dc = np.array([float(dc_gain(p)) for p in ps])
    np.testing.assert_allclose(y[-1], dist - dc * np.sign(dist) * u_max, rtol=1e-6)
    # conditional integration: the integral is frozen while saturated (no windup)
    np.testing.assert_array_equal(z[-200:], np.broadcast_to(z[-1], (200, 2)))
    assert np.all(np.abs(z[-1]) < 0.1 * N_SIM * DT * np.abs(dist))


def _scipy_plant(p, dt=DT):
    """ZOH plant of ``p`` by scipy.signal.cont2discrete (not reach_jax's discretize), as a StateSpace."""
    A, B, C, D = _np_ss(state_space(p))
    Ad, Bd, Cd, Dd, _ = scipy.signal.cont2discrete((A, B[:, None], C[None], [[D]]), dt, method="zoh")
    f64 = lambda v: jnp.asarray(v, dtype=jnp.float64)  # noqa: E731
    return StateSpace(f64(Ad), f64(Bd.ravel()), f64(Cd.ravel()), f64(np.asarray(Dd).item()), dt=dt)


def _z_poles(wn, zeta, dt=DT):
    """Roots of s² + 2ζω_n s + ω_n² (NumPy) mapped to the z-plane by e^{s dt}."""
    return np.exp(np.roots([1.0, 2 * zeta * wn, wn**2]) * dt)


_tick = jax.jit(plane_step)


@pytest.mark.parametrize("plant", ["identified", "full0"])
def test_plane_step_closed_loop_eigenvalues_follow_the_separation_principle(plant):
    """One tick in closed loop with the plant (kp = ki = 0, unsaturated) is a linear map of
    ξ = (x, x̂, z, u_{k−1}). By the separation principle its eigenvalues are those of A − B K (the damping
    state feedback), those of A − L C (the observer), 1 (the ZMP integral, unused with ki = 0) and 0 (u_{k−1},
    which cancels out of the innovation). The map is read off plane_step; the plant is SciPy's ZOH, K and L
    are python-control's acker gains for the target poles."""
    p = from_identified() if plant == "identified" else pendulum(**FULL_MODELS[0])
    pd = _scipy_plant(p)
    A, B, C, D = _np_ss(pd)
    poles_k, poles_l = _z_poles(8.0, 0.7), _z_poles(30.0, 0.9)
    K = np.real(np.asarray(control.acker(A, B[:, None], poles_k))).ravel()
    L = np.real(np.asarray(control.acker(A.T, C[:, None], poles_l))).ravel()

    def tick(xi):
        x, xhat, z, u_prev = xi[:2], xi[2:4], xi[4], xi[5]
        y = C @ x + D * u_prev
        u, xhat2, z2 = (np.asarray(v) for v in _tick(pd, K, L, 0.0, 0.0, 1e6, xhat, z, u_prev, y))
        return np.concatenate([A @ x + B * u, xhat2, [z2, u]])

    M = np.column_stack([tick(e) for e in np.eye(6)])
    a, b = np.random.default_rng(5).normal(size=(2, 6))
    np.testing.assert_allclose(tick(a - 2 * b), M @ (a - 2 * b), rtol=1e-12, atol=1e-14)  # it is linear
    want = np.concatenate([poles_k, poles_l, [1.0, 0.0]])
    np.testing.assert_allclose(np.real(np.poly(M)), np.real(np.poly(want)), rtol=1e-9, atol=1e-11)
    np.testing.assert_allclose(_sorted_c(np.linalg.eigvals(M)), _sorted_c(want), atol=1e-8)


def test_plane_step_pi_compensator_matches_scipy_dlsim():
    """Identified fit. With K = L = 0 and no saturation the command is the discrete PI of the ZMP,
    U = −(kp + ki dt / (z − 1)) Y (the integral holds y up to the previous tick), and the estimate runs the
    plant model open loop on that command: both against scipy.signal.dlsim over 40 ticks."""
    pd = _scipy_plant(from_identified())
    A, B, _, _ = _np_ss(pd)
    kp, ki = 0.2, 2.0
    ys = np.random.default_rng(4).normal(scale=0.01, size=40)
    xhat0 = np.array([0.002, -0.01])
    xhat, z, u = xhat0, 0.0, 0.0
    us, xhats = [], []
    for y in ys:
        xhats.append(np.asarray(xhat))
        u, xhat, z = _tick(pd, np.zeros(2), np.zeros(2), kp, ki, 1e6, xhat, z, u, y)
        us.append(float(u))
    _, u_pi = scipy.signal.dlsim(([-kp, kp - ki * DT], [1.0, -1.0], DT), ys)
    np.testing.assert_allclose(us, u_pi.ravel(), rtol=1e-12, atol=1e-15)
    _, _, x_open = scipy.signal.dlsim((A, B[:, None], np.eye(2), np.zeros((2, 1)), DT), np.array(us), x0=xhat0)
    np.testing.assert_allclose(np.array(xhats), x_open, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("d", [0.0, 5.0, -5.0])  # ZMP offset: none (unsaturated), or one that saturates u
def test_plane_step_observer_error_and_anti_windup(d):
    """Identified fit, prediction observer: for a true state x and a measurement y = C x + D u_{k−1} + d, the
    estimation error after the tick is e' = (A − L C) e − L d, whatever the gains, also when the command
    saturates (the estimate is driven by the command actually applied, x' = A x + B u). A saturated tick
    gives |u| = u_max against the ZMP and leaves the integral where it was (conditional integration)."""
    pd = _scipy_plant(from_identified())
    A, B, C, D = _np_ss(pd)
    K, L = np.array([0.9, 0.3]), np.array([0.04, 0.8])
    kp, ki, u_max = 0.2, 2.0, 0.05
    x, xhat, z, u_prev = np.array([0.004, 0.02]), np.array([0.002, -0.01]), 0.003, 0.004
    y = C @ x + D * u_prev + d
    u, xhat2, z2 = (np.asarray(v) for v in _tick(pd, K, L, kp, ki, u_max, xhat, z, u_prev, y))
    e2 = A @ x + B * u - xhat2
    np.testing.assert_allclose(e2, (A - np.outer(L, C)) @ (x - xhat) - L * d, rtol=1e-12, atol=1e-15)
    if d == 0.0:
        assert abs(u) < u_max and z2 != z
    else:
        assert u == -np.sign(d) * u_max and z2 == z


def test_open_loop_gains_give_zero_command():
    _, pd = _two_planes()
    gains = validate_gains(open_loop_gains(u_max=0.1, dt=DT), DT)
    rng = np.random.default_rng(1)
    s = ControllerState(
        xhat=jnp.asarray(rng.normal(size=(2, 2))), z=jnp.asarray(rng.normal(size=2)), u=jnp.asarray(rng.normal(size=2))
    )
    for _ in range(5):
        y = jnp.asarray(rng.normal(scale=0.05, size=2))
        u, s2 = controller_step(pd, gains, s, y)
        np.testing.assert_array_equal(np.asarray(u), 0.0)
        np.testing.assert_array_equal(np.asarray(s2.u), 0.0)
        # with L = 0 the estimate just propagates open loop
        np.testing.assert_allclose(np.asarray(s2.xhat), np.einsum("pij,pj->pi", pd.A, s.xhat), rtol=1e-14)
        s = s2
    # and in closed loop with the plant, the COM reference stays at zero
    _, u, *_ = _simulate(pd, gains, np.array([[0.01, 0.0], [0.0, 0.0]]), d_out=(0.01, 0.01))
    np.testing.assert_array_equal(u, 0.0)


def test_batching_controller_step_equals_plane_step_per_plane_and_vmap():
    """Batching test, not an equation check: controller_step's two planes equal plane_step called per plane
    and vmapped. The tick's equations are checked by the plane_step tests above."""
    _, pd = _two_planes()
    gains = design_gains(pd, _design(kp=0.3, ki=1.5, u_max=0.03))
    rng = np.random.default_rng(2)
    for _ in range(4):
        s = ControllerState(
            xhat=jnp.asarray(rng.normal(scale=0.01, size=(2, 2))),
            z=jnp.asarray(rng.normal(scale=0.01, size=2)),
            u=jnp.asarray(rng.normal(scale=0.01, size=2)),
        )
        y = jnp.asarray(rng.normal(scale=0.03, size=2))
        u, s2 = controller_step(pd, gains, s, y)
        uv, xv, zv = jax.vmap(plane_step)(pd, gains.K, gains.L, gains.kp, gains.ki, gains.u_max, s.xhat, s.z, s.u, y)
        for i in range(2):
            ui, xi, zi = plane_step(
                _plane(pd, i),
                gains.K[i],
                gains.L[i],
                gains.kp[i],
                gains.ki[i],
                gains.u_max[i],
                s.xhat[i],
                s.z[i],
                s.u[i],
                y[i],
            )
            np.testing.assert_allclose(float(u[i]), float(ui), rtol=1e-14, atol=1e-17)
            np.testing.assert_allclose(np.asarray(s2.xhat[i]), np.asarray(xi), rtol=1e-14, atol=1e-17)
            np.testing.assert_allclose(float(s2.z[i]), float(zi), rtol=1e-14, atol=1e-17)
        np.testing.assert_allclose(np.asarray(uv), np.asarray(u), rtol=1e-14, atol=1e-17)
        np.testing.assert_allclose(np.asarray(xv), np.asarray(s2.xhat), rtol=1e-14, atol=1e-17)
        np.testing.assert_allclose(np.asarray(zv), np.asarray(s2.z), rtol=1e-14, atol=1e-17)
        np.testing.assert_array_equal(np.asarray(s2.u), np.asarray(u))


def test_design_gains_rows_are_per_plane_designs():
    _, pd = _two_planes()
    des = DesignParams(
        wn=jnp.array([8.0, 6.0]),
        zeta=jnp.array([0.7, 1.2]),
        wn_obs=jnp.array([30.0, 25.0]),
        zeta_obs=jnp.array([0.9, 1.0]),
        kp=jnp.array([0.1, 0.2]),
        ki=jnp.array([1.0, 2.0]),
        u_max=jnp.array([0.05, 0.04]),
    )
    g = validate_gains(design_gains(pd, des), DT)
    assert g.dt == DT and g.K.shape == (2, 2) and g.L.shape == (2, 2)
    for i in range(2):
        Ad, Bd, Cd, _ = _np_ss(_plane(pd, i))
        _check_placed(Ad - np.outer(Bd, np.asarray(g.K[i])), float(des.wn[i]), float(des.zeta[i]), DT)
        _check_placed(Ad - np.outer(np.asarray(g.L[i]), Cd), float(des.wn_obs[i]), float(des.zeta_obs[i]), DT)
    np.testing.assert_array_equal(np.asarray(g.kp), np.asarray(des.kp))
    np.testing.assert_array_equal(np.asarray(g.ki), np.asarray(des.ki))
    np.testing.assert_array_equal(np.asarray(g.u_max), np.asarray(des.u_max))


# --------------------------------------------------------------------------------------
# 7. bad inputs raise reach_jax.errors subclasses
# --------------------------------------------------------------------------------------

GOOD = dict(K=1500.0, b=30.0, m=60.0, l=0.9, g=GRAVITY)


@pytest.mark.parametrize(
    "override",
    [
        dict(K=60.0 * GRAVITY * 0.9),  # K = m g l exactly
        dict(K=100.0),  # K < m g l
        dict(K=-1500.0),
        dict(K=0.0),
        dict(b=-1.0),
        dict(m=-60.0),
        dict(m=0.0),
        dict(l=-0.9),
        dict(l=0.0),
        dict(g=-GRAVITY),
        dict(K=float("nan")),
        dict(b=float("nan")),
        dict(m=float("nan")),
        dict(l=float("inf")),
        dict(g=float("nan")),
    ],
)
def test_pendulum_rejects_bad_values(override):
    with pytest.raises(InvalidParameterError) as ei:
        pendulum(**(GOOD | override))
    assert isinstance(ei.value, ReachJaxError) and isinstance(ei.value, ValueError)


def test_pendulum_accepts_zero_damping_and_just_stable_stiffness():
    mgl = GOOD["m"] * GOOD["g"] * GOOD["l"]
    p = pendulum(**(GOOD | dict(b=0.0, K=mgl * (1 + 1e-9))))
    assert float(p.b) == 0.0 and float(p.K) > mgl


@pytest.mark.parametrize(
    "a,wn,xi",
    [(5.342**2, 5.342, 0.07), (20.0, 5.342, 0.07), (0.0, 5.0, 0.1), (38.33, -5.342, 0.07), (38.33, 5.342, -0.1)],
)
def test_from_identified_rejects_bad_fit(a, wn, xi):
    with pytest.raises(InvalidParameterError):
        from_identified(a, wn, xi)


def test_from_identified_rejects_bad_mass():
    with pytest.raises(InvalidParameterError):
        from_identified(m=0.0)


@pytest.mark.parametrize("dt", [0.0, -0.004, float("nan")])
def test_discretize_rejects_bad_dt(dt):
    with pytest.raises(InvalidParameterError):
        discretize(state_space(from_identified()), dt)


def test_discretize_rejects_discrete_system():
    sd = discretize(state_space(from_identified()), DT)
    with pytest.raises(InvalidParameterError):
        discretize(sd, DT)


def _good_gains():
    _, pd = _two_planes()
    return design_gains(pd, _design())


@pytest.mark.parametrize(
    "field,value",
    [
        ("K", np.zeros(2)),
        ("K", np.zeros((3, 2))),
        ("L", np.zeros((2, 2, 1))),
        ("kp", np.zeros(3)),
        ("ki", np.zeros((2, 1))),
        ("u_max", np.full(1, 0.1)),
    ],
)
def test_validate_gains_rejects_wrong_shapes(field, value):
    g = _good_gains()
    bad = ControllerGains(**{**{k: getattr(g, k) for k in ("K", "L", "kp", "ki", "u_max")}, field: value, "dt": g.dt})
    with pytest.raises(ShapeError):
        validate_gains(bad, DT)


@pytest.mark.parametrize(
    "field,value",
    [
        ("K", np.array([[np.nan, 0.0], [0.0, 0.0]])),
        ("L", np.array([[0.0, np.inf], [0.0, 0.0]])),
        ("kp", np.array([np.nan, 0.0])),
        ("ki", np.array([0.0, -np.inf])),
        ("u_max", np.array([0.1, np.nan])),
        ("u_max", np.array([0.1, 0.0])),
        ("u_max", np.array([-0.1, 0.1])),
    ],
)
def test_validate_gains_rejects_non_finite_or_bad_u_max(field, value):
    g = _good_gains()
    bad = ControllerGains(**{**{k: getattr(g, k) for k in ("K", "L", "kp", "ki", "u_max")}, field: value, "dt": g.dt})
    with pytest.raises(InvalidParameterError):
        validate_gains(bad, DT)


def test_validate_gains_dt_mismatch_and_pass_through():
    g = _good_gains()
    assert validate_gains(g, DT) is g
    with pytest.raises(InvalidParameterError):
        validate_gains(g, 0.002)
    with pytest.raises(InvalidParameterError):
        validate_gains(open_loop_gains(dt=0.01), DT)
