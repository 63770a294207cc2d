"""The simplified energy model of §2.3 (eq. 2.13–2.15, docs/derivations.md#eq-215-energy-integral).

Oracles, all built here and not from reach_jax.energy:

* the point masses of the simplified model (legs, trunk, arms, payload) in NumPy, with the torso
  rotation R_y(θ2) R_z(θ3) from ``scipy.spatial.transform.Rotation`` (intrinsic "YZ");
* the generalised gravity forces r = ∂V/∂Θ of that model, from the derivatives of the two
  elementary rotations (dR_y/dθ2, dR_z/dθ3 written out here), and checked by finite differences;
* the energy integrals of a motion Θ(u) = Θa + s(u)(Θb − Θa) as ``scipy.integrate.quad`` of the
  continuous integrand (u = t/T ∈ [0, 1], so dt = T du and θ̇ dt = s'(u) Δ du);
* path independence of the signed work (r = ∇V, so ∫ r·dΘ = V(Θb) − V(Θa)), and the potential
  change of the payload over a reach-and-return cycle.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad
from scipy.spatial.transform import Rotation

import reach_jax as rj
from reach_jax import energy as E

G = 9.81  # m/s², the model's gravity (the value is part of the model, not an output)

_SETTINGS = dict(max_examples=15, deadline=None, derandomize=True)

# ----------------------------------------------------------------------------- independent model


def _rot(theta):
    """Torso orientation R_y(θ2) R_z(θ3) (eq. 2.4), from SciPy (intrinsic Y then Z)."""
    return Rotation.from_euler("YZ", [theta[1], theta[2]]).as_matrix()


def _d_rot(theta):
    """(∂R/∂θ2, ∂R/∂θ3) of R = R_y(θ2) R_z(θ3), from the elementary rotation derivatives."""
    c2, s2, c3, s3 = np.cos(theta[1]), np.sin(theta[1]), np.cos(theta[2]), np.sin(theta[2])
    Ry = np.array([[c2, 0.0, s2], [0.0, 1.0, 0.0], [-s2, 0.0, c2]])
    Rz = np.array([[c3, -s3, 0.0], [s3, c3, 0.0], [0.0, 0.0, 1.0]])
    dRy = np.array([[-s2, 0.0, c2], [0.0, 0.0, 0.0], [-c2, 0.0, -s2]])
    dRz = np.array([[-s3, -c3, 0.0], [c3, -s3, 0.0], [0.0, 0.0, 0.0]])
    return dRy @ Rz, Ry @ dRz


class _Body:
    """The simplified model of Fig. 2 as point masses, written from the model's description.

    Torso-frame positions relative to the pelvis point C = (0, 0, θ1 + θ01):
    legs (leg_lift·(m_total − m_upper)) at C; trunk (m_upper − n·m_arm) at (0, 0, trunk_com·lb);
    arm j (m_arm) at S_j + arm_com·v_j; payload/n at S_j + v_j; S_j = (0, d12_j, lb) the shoulder.
    """

    def __init__(self, robot, v, payload, d12s, opt=E.EnergyOptions()):
        self.theta01 = float(robot.theta01)
        lb = float(robot.lb)
        m_total, m_upper, m_arm = float(robot.m_total), float(robot.m_upper), float(robot.m_arm)
        v = np.atleast_2d(np.asarray(v, float))
        n = v.shape[0]
        masses = [opt.leg_lift * (m_total - m_upper), m_upper - n * m_arm]
        local = [np.zeros(3), np.array([0.0, 0.0, opt.trunk_com * lb])]
        for j in range(n):
            S = np.array([0.0, float(d12s[j]), lb])
            masses += [m_arm, payload / n]
            local += [S + opt.arm_com * v[j], S + v[j]]
        self.m = np.array(masses)
        self.local = np.array(local)

    def moving_mass(self):
        return float(self.m.sum())

    def positions(self, theta):
        C = np.array([0.0, 0.0, theta[0] + self.theta01])
        return C + self.local @ _rot(theta).T

    def V(self, theta):
        return G * float(self.m @ self.positions(theta)[:, 2])

    def r(self, theta):
        """∂V/∂Θ: g·M for θ1 (C moves up one for one), g Σ m e_z·(∂R/∂θ_i) p for θ2, θ3."""
        d2, d3 = _d_rot(theta)
        return np.array(
            [
                G * self.moving_mass(),
                G * float(self.m @ (self.local @ d2.T)[:, 2]),
                G * float(self.m @ (self.local @ d3.T)[:, 2]),
            ]
        )


def _profile(u, profile):
    """(s(u), s'(u)): ramp s = u (eq. 2.15), sinusoid s = (1 − cos πu)/2 (§4.1)."""
    if profile == "ramp":
        return u, 1.0
    return 0.5 * (1.0 - math.cos(math.pi * u)), 0.5 * math.pi * math.sin(math.pi * u)


def _quad(f):
    val, err = quad(f, 0.0, 1.0, limit=400, epsabs=1e-10, epsrel=1e-10)
    return val


def _positive_exact(body, ta, tb, profile):
    """∫_0^T Σ_i max(r_i θ̇_i, 0) dt = ∫_0^1 Σ_i max(r_i(Θ(u)) Δ_i s'(u), 0) du."""
    delta = tb - ta

    def f(u):
        s, ds = _profile(u, profile)
        return float(np.sum(np.maximum(body.r(ta + s * delta) * delta * ds, 0.0)))

    return _quad(f)


def _squared_exact(body, ta, tb, profile, duration):
    """∫_0^T Σ_i r_i² dt = T ∫_0^1 Σ_i r_i(Θ(u))² du."""
    delta = tb - ta

    def f(u):
        s, _ = _profile(u, profile)
        r = body.r(ta + s * delta)
        return float(r @ r)

    return duration * _quad(f)


def _shoulder(theta, robot, d12):
    """P(Θ) = C + R (0, d12, lb) (eq. 2.4–2.6)."""
    C = np.array([0.0, 0.0, theta[0] + float(robot.theta01)])
    return C + _rot(theta) @ np.array([0.0, d12, float(robot.lb)])


# ----------------------------------------------------------------------------- strategies

_angle = st.floats(-1.5, 1.5)
_height = st.floats(-0.6, 0.1)
_thetas = st.tuples(_height, _angle, _angle).map(np.array)
_offset = st.tuples(*[st.floats(-0.75, 0.75)] * 3).map(np.array)
_fraction = st.floats(0.0, 1.0)


@st.composite
def _loads(draw):
    """(hand offsets (n, 3), payload, d12s (n,), EnergyOptions) for one or two reaching hands."""
    n = draw(st.integers(1, 2))
    v = np.stack([draw(_offset) for _ in range(n)])
    payload = draw(st.floats(0.0, 20.0))
    d = 0.2295
    d12s = np.array([-d, d]) if n == 2 else np.array([draw(st.sampled_from([-d, d]))])
    opt = E.EnergyOptions(trunk_com=draw(_fraction), arm_com=draw(_fraction), leg_lift=draw(_fraction))
    return v, payload, d12s, opt


def _j(x):
    return jnp.asarray(np.asarray(x, float), jnp.float64)


def _energy(ta, tb, v, payload, robot, d12s, **kw):
    return float(E.motion_energy(_j(ta), _j(tb), _j(v), payload, robot, _j(d12s), E.EnergyOptions(**kw)))


# ----------------------------------------------------------------------------- the model and torques


def test_oracle_torques_are_the_potential_gradient(robot):
    """Self-check of the oracle: its r(Θ) is the central finite difference of its V(Θ)."""
    rng = np.random.default_rng(0)
    for _ in range(10):
        body = _Body(robot, rng.uniform(-0.7, 0.7, (2, 3)), rng.uniform(0, 10), [-0.2295, 0.2295])
        th = rng.uniform([-0.5, -1.2, -1.5], [0.03, 1.2, 1.5])
        h = 1e-6
        fd = np.array([(body.V(th + h * e) - body.V(th - h * e)) / (2 * h) for e in np.eye(3)])
        np.testing.assert_allclose(body.r(th), fd, rtol=1e-7, atol=1e-6)


@settings(**_SETTINGS)
@given(theta=_thetas, load=_loads())
def test_pelvis_torques_equal_grad_of_potential(robot, theta, load):
    v, payload, d12s, opt = load
    args = (_j(v), payload, robot, _j(d12s), opt)
    r = np.asarray(E.pelvis_torques(_j(theta), *args))
    g = np.asarray(jax.grad(E.potential)(_j(theta), *args))
    np.testing.assert_allclose(r, g, rtol=1e-12, atol=1e-10)
    # r_1 is the weight of everything the height task lifts, whatever the posture.
    n = v.shape[0]
    moving = opt.leg_lift * (float(robot.m_total) - float(robot.m_upper)) + float(robot.m_upper) + payload
    assert n * float(robot.m_arm) <= float(robot.m_upper)
    np.testing.assert_allclose(r[0], G * moving, rtol=1e-13)
    # ... and independent of θ2, θ3 and θ1.
    r_other = np.asarray(E.pelvis_torques(_j(theta[::-1] * 0.5), *args))
    np.testing.assert_allclose(r_other[0], r[0], rtol=1e-13)


@settings(**_SETTINGS)
@given(theta=_thetas, load=_loads())
def test_potential_and_torques_match_independent_model(robot, theta, load):
    v, payload, d12s, opt = load
    body = _Body(robot, v, payload, d12s, opt)
    V = float(E.potential(_j(theta), _j(v), payload, robot, _j(d12s), opt))
    np.testing.assert_allclose(V, body.V(theta), rtol=1e-12, atol=1e-9)
    r = np.asarray(E.pelvis_torques(_j(theta), _j(v), payload, robot, _j(d12s), opt))
    np.testing.assert_allclose(r, body.r(theta), rtol=1e-11, atol=1e-9)
    # The point masses themselves: total mass and COM height.
    m, p = E.body_points(_j(theta), _j(v), payload, robot, _j(d12s), opt)
    np.testing.assert_allclose(float(jnp.sum(m)), body.moving_mass(), rtol=1e-13)
    np.testing.assert_allclose(
        np.sort(np.asarray(p)[:, 2]), np.sort(body.positions(theta)[:, 2]), rtol=1e-12, atol=1e-12
    )


def test_standing_upright_arm_down_has_no_pitch_torque(robot):
    """Upright torso, arm hanging straight down below the shoulder, no lateral offset: all masses lie
    on lines through the pitch axis' vertical plane x = 0, so pitching costs no torque at Θ = 0."""
    v = np.array([[0.0, 0.0, -0.6]])
    r = np.asarray(E.pelvis_torques(_j(np.zeros(3)), _j(v), 3.0, robot, _j([-0.2295])))
    np.testing.assert_allclose(r[1:], 0.0, atol=1e-12)


# ----------------------------------------------------------------------------- the integral of one motion


@settings(**_SETTINGS)
@given(ta=_thetas, tb=_thetas, load=_loads(), profile=st.sampled_from(["ramp", "sinusoid"]))
def test_signed_work_is_the_potential_change(robot, ta, tb, load, profile):
    """r = ∇V, so ∫ r·dΘ = V(Θb) − V(Θa) for any profile, up to the midpoint rule's O(1/N²).

    See docs/derivations.md#signed-positive-and-squared-work.
    """
    v, payload, d12s, opt = load
    body = _Body(robot, v, payload, d12s, opt)
    dV = body.V(tb) - body.V(ta)
    kw = dict(measure="signed", profile=profile, trunk_com=opt.trunk_com, arm_com=opt.arm_com, leg_lift=opt.leg_lift)
    e1 = _energy(ta, tb, v, payload, robot, d12s, n_steps=512, **kw)
    e2 = _energy(ta, tb, v, payload, robot, d12s, n_steps=1024, **kw)
    # The error bound of the midpoint rule, |E_N − E| ≤ max|f''|/(24 N²), with f'' ≲ (stiffness
    # ~ m_total g · 1 m per rad²) · |Δ|³ · π³: far below 1e-3 J at N = 1024 here.
    assert abs(e2 - dV) <= 2e-3 + 1e-9 * abs(dV)
    # Second order: halving h divides the error by ~4 (when the error is above rounding).
    if abs(e1 - dV) > 1e-7:
        assert 3.5 < abs(e1 - dV) / abs(e2 - dV) < 4.5


def test_signed_work_at_default_steps(robot):
    """With the default 16 nodes the signed work is still the potential change to a fraction of a percent."""
    rng = np.random.default_rng(3)
    for _ in range(5):
        v, d12s = rng.uniform(-0.6, 0.6, (1, 3)), [-0.2295]
        ta, tb = rng.uniform([-0.5, -1.0, -1.0], [0.03, 1.0, 1.0], (2, 3))
        body = _Body(robot, v, 5.0, d12s)
        dV = body.V(tb) - body.V(ta)
        for profile in ("ramp", "sinusoid"):
            e = _energy(ta, tb, v, 5.0, robot, d12s, measure="signed", profile=profile)
            assert abs(e - dV) <= 0.01 * abs(body.r(ta)).sum() * abs(tb - ta).sum() + 1e-9


def _errors(meas, profile, ref, ns, ta, tb, v, payload, robot, d12s, **kw):
    return np.array(
        [
            abs(_energy(ta, tb, v, payload, robot, d12s, measure=meas, profile=profile, n_steps=n, **kw) - ref)
            for n in ns
        ]
    )


_TA = np.array([0.0, 0.0, 0.0])
_TB = np.array([-0.3, 0.9, -0.7])
_V1 = np.array([[0.2, -0.1, -0.5]])
_D12 = np.array([-0.2295])


def test_midpoint_rule_is_second_order(robot):
    """The midpoint rule of eq. 2.15 (corrected) converges at second order: the error ratio is ≈ 4 per
    doubling of N, for every measure whose integrand has f'(1) ≠ f'(0) (Euler–Maclaurin)."""
    body = _Body(robot, _V1, 3.0, _D12)
    ns = [8, 16, 32, 64]
    cases = {
        ("squared", "ramp"): _squared_exact(body, _TA, _TB, "ramp", 2.0),
        ("signed", "ramp"): body.V(_TB) - body.V(_TA),
        ("signed", "sinusoid"): body.V(_TB) - body.V(_TA),
        ("positive", "sinusoid"): _positive_exact(body, _TA, _TB, "sinusoid"),
    }
    for (meas, profile), ref in cases.items():
        err = _errors(meas, profile, ref, ns, _TA, _TB, _V1, 3.0, robot, _D12, smoothing=0.0)
        ratios = err[:-1] / err[1:]
        np.testing.assert_allclose(ratios, 4.0, rtol=0.05, err_msg=f"{meas}/{profile}: errors {err}")


def test_squared_sinusoid_converges_faster_than_second_order(robot):
    """For "squared" with the sinusoid, the integrand Σ r_i(Θa + s(u)Δ)² is a smooth function of
    cos πu, even about both ends u = 0 and u = 1, so all odd derivatives vanish there and the
    Euler–Maclaurin error terms of the midpoint rule cancel: the error falls much faster than 1/N²
    (at N = 16 it is already at rounding level, far below the ramp's)."""
    body = _Body(robot, _V1, 3.0, _D12)
    ref = _squared_exact(body, _TA, _TB, "sinusoid", 2.0)
    err = _errors("squared", "sinusoid", ref, [4, 8, 16], _TA, _TB, _V1, 3.0, robot, _D12)
    ramp_ref = _squared_exact(body, _TA, _TB, "ramp", 2.0)
    ramp_err = _errors("squared", "ramp", ramp_ref, [16], _TA, _TB, _V1, 3.0, robot, _D12)
    assert err[0] / max(err[1], 1e-300) > 16.0 or err[1] < 1e-9 * ref
    assert err[2] <= 1e-9 * ref
    assert err[2] < 1e-3 * ramp_err[0]


@settings(max_examples=8, deadline=None, derandomize=True)
@given(ta=_thetas, tb=_thetas, load=_loads())
def test_positive_work_matches_quadrature(robot, ta, tb, load):
    """ "positive" (ε = 0) against quad of Σ max(r_i θ̇_i, 0); the same for both profiles."""
    v, payload, d12s, opt = load
    body = _Body(robot, v, payload, d12s, opt)
    kw = dict(
        measure="positive",
        smoothing=0.0,
        n_steps=2048,
        trunk_com=opt.trunk_com,
        arm_com=opt.arm_com,
        leg_lift=opt.leg_lift,
    )
    exact = {p: _positive_exact(body, ta, tb, p) for p in ("ramp", "sinusoid")}
    # Profile independence of the exact integral (s is monotone: substitute s for u). The tolerance is
    # that of the oracle: adaptive quad can step over a thin positive sliver of this kinked integrand
    # (seen: 4.9e-5 J missed by one profile's quad and not the other's).
    np.testing.assert_allclose(exact["ramp"], exact["sinusoid"], rtol=1e-6, atol=2e-4)
    for p in ("ramp", "sinusoid"):
        e = _energy(ta, tb, v, payload, robot, d12s, profile=p, **kw)
        np.testing.assert_allclose(e, exact[p], rtol=1e-5, atol=2e-4)
    # Positive work bounds the signed one from above, and is ≥ 0.
    assert exact["ramp"] >= max(body.V(tb) - body.V(ta), 0.0) - 1e-6


@settings(max_examples=8, deadline=None, derandomize=True)
@given(ta=_thetas, tb=_thetas, load=_loads(), duration=st.floats(0.2, 10.0))
def test_squared_matches_quadrature_and_scales_with_duration(robot, ta, tb, load, duration):
    v, payload, d12s, opt = load
    body = _Body(robot, v, payload, d12s, opt)
    kw = dict(measure="squared", trunk_com=opt.trunk_com, arm_com=opt.arm_com, leg_lift=opt.leg_lift)
    for p, n in (("ramp", 2048), ("sinusoid", 64)):
        ref = _squared_exact(body, ta, tb, p, duration)
        e = _energy(ta, tb, v, payload, robot, d12s, profile=p, n_steps=n, duration=duration, **kw)
        np.testing.assert_allclose(e, ref, rtol=1e-6)
        # ∫ r² dt over a motion of fixed shape is linear in T.
        e2 = _energy(ta, tb, v, payload, robot, d12s, profile=p, n_steps=n, duration=2.5 * duration, **kw)
        np.testing.assert_allclose(e2, 2.5 * e, rtol=1e-12)


def test_positive_and_signed_do_not_depend_on_duration(robot):
    for meas in ("positive", "signed"):
        a = _energy(_TA, _TB, _V1, 3.0, robot, _D12, measure=meas, duration=0.5)
        b = _energy(_TA, _TB, _V1, 3.0, robot, _D12, measure=meas, duration=7.0)
        np.testing.assert_allclose(a, b, rtol=1e-13)


@settings(**_SETTINGS)
@given(
    ta=_thetas,
    tb=_thetas,
    load=_loads(),
    eps=st.floats(0.01, 10.0),
    n=st.sampled_from([1, 4, 16]),
    profile=st.sampled_from(["ramp", "sinusoid"]),
)
def test_smoothing_overestimates_by_at_most_one_and_a_half_eps(robot, ta, tb, load, eps, n, profile):
    """(p + √(p² + ε²))/2 − max(p, 0) ∈ (0, ε/2] per task and node: 3 tasks, averaged over N nodes."""
    v, payload, d12s, opt = load
    kw = dict(measure="positive", profile=profile, n_steps=n)
    exact = _energy(ta, tb, v, payload, robot, d12s, smoothing=0.0, **kw)
    smooth = _energy(ta, tb, v, payload, robot, d12s, smoothing=eps, **kw)
    assert exact <= smooth <= exact + 1.5 * eps + 1e-9
    # The positive part itself, per node, against NumPy.
    body = _Body(robot, v, payload, d12s)
    u = (np.arange(n) + 0.5) / n
    delta = tb - ta
    p = np.array([body.r(ta + _profile(x, profile)[0] * delta) * delta * _profile(x, profile)[1] for x in u])
    np.testing.assert_allclose(exact, np.maximum(p, 0.0).sum() / n, rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(smooth, (0.5 * (p + np.sqrt(p * p + eps * eps))).sum() / n, rtol=1e-10, atol=1e-9)


def test_no_motion_costs_nothing(robot):
    th = np.array([-0.2, 0.4, 0.3])
    for meas in ("signed", "positive"):
        assert _energy(th, th, _V1, 3.0, robot, _D12, measure=meas, smoothing=0.0) == 0.0
    # With smoothing the positive part of 0 is ε/2 per task and node: 3ε/2 in all.
    np.testing.assert_allclose(_energy(th, th, _V1, 3.0, robot, _D12, measure="positive", smoothing=2.0), 3.0)
    # "squared" holds the static load for T seconds: T Σ r².
    r = _Body(robot, _V1, 3.0, _D12).r(th)
    np.testing.assert_allclose(
        _energy(th, th, _V1, 3.0, robot, _D12, measure="squared", duration=1.5), 1.5 * r @ r, rtol=1e-12
    )


# ----------------------------------------------------------------------------- posture energy (the objective term)


def _hand_z_change(theta, theta0, target, robot, d12):
    """Height of the hand at Θ (the target) minus at Θ0 with the arm held at its final torso-frame pose."""
    v = _rot(theta).T @ (target - _shoulder(theta, robot, d12))
    hand0 = _shoulder(theta0, robot, d12) + _rot(theta0) @ v
    hand = _shoulder(theta, robot, d12) + _rot(theta) @ v
    np.testing.assert_allclose(hand, target, atol=1e-12)
    return target[2] - hand0[2]


_targets = st.tuples(st.floats(-0.8, 0.8), st.floats(-0.8, 0.8), st.floats(0.0, 1.6)).map(np.array)


@settings(**_SETTINGS)
@given(
    theta=_thetas,
    theta0=_thetas,
    target=_targets,
    payload=st.floats(0.0, 20.0),
    profile=st.sampled_from(["ramp", "sinusoid"]),
    hand=st.sampled_from(["right", "left"]),
)
def test_round_trip_signed_is_the_payload_potential_change(robot, theta, theta0, target, payload, profile, hand):
    """Θ0 → Θ empty, Θ → Θ0 carrying the payload: the body's potential returns to its start, so the
    signed work is only the payload's: m_p g (z_hand(Θ0) − z_hand(Θ)) = −m_p g Δz."""
    d12 = float(robot.d12_signed(hand))
    dz = _hand_z_change(theta, theta0, target, robot, d12)
    opt = E.EnergyOptions(measure="signed", profile=profile, cycle="round_trip", n_steps=1024)
    e = float(E.posture_energy(_j(theta), _j(target[None]), _j(theta0), payload, robot, _j([d12]), opt))
    np.testing.assert_allclose(e, -payload * G * dz, atol=2e-3 + 1e-8 * payload * abs(dz))
    # Empty-handed, the cycle is conservative at any N (the way back retraces the same nodes).
    e0 = E.posture_energy(
        _j(theta),
        _j(target[None]),
        _j(theta0),
        0.0,
        robot,
        _j([d12]),
        E.EnergyOptions(measure="signed", profile=profile, n_steps=16),
    )
    assert abs(float(e0)) <= 1e-9


@settings(**_SETTINGS)
@given(theta=_thetas, theta0=_thetas, target=_targets, payload=st.floats(0.0, 20.0))
def test_reach_signed_is_the_full_potential_change(robot, theta, theta0, target, payload):
    """cycle="reach": the whole body and the payload from Θ0 to Θ, arm held at its final pose."""
    d12 = -float(robot.d12)
    v = _rot(theta).T @ (target - _shoulder(theta, robot, d12))
    body = _Body(robot, v[None], payload, [d12])
    opt = E.EnergyOptions(measure="signed", profile="sinusoid", cycle="reach", n_steps=1024)
    e = float(E.posture_energy(_j(theta), _j(target[None]), _j(theta0), payload, robot, _j([d12]), opt))
    np.testing.assert_allclose(e, body.V(theta) - body.V(theta0), atol=2e-3)


def test_round_trip_positive_is_the_sum_of_both_legs(robot):
    """The round trip is E(Θ0 → Θ, no payload) + E(Θ → Θ0, payload), each leg from the oracle."""
    rng = np.random.default_rng(5)
    for _ in range(4):
        theta, theta0 = rng.uniform([-0.5, -1.0, -1.0], [0.03, 1.0, 1.0], (2, 3))
        target = rng.uniform([-0.6, -0.6, 0.2], [0.6, 0.2, 1.4])
        d12 = -float(robot.d12)
        v = _rot(theta).T @ (target - _shoulder(theta, robot, d12))
        go = _positive_exact(_Body(robot, v[None], 0.0, [d12]), theta0, theta, "sinusoid")
        back = _positive_exact(_Body(robot, v[None], 7.0, [d12]), theta, theta0, "sinusoid")
        opt = E.EnergyOptions(measure="positive", smoothing=0.0, n_steps=2048)
        e = float(E.posture_energy(_j(theta), _j(target[None]), _j(theta0), 7.0, robot, _j([d12]), opt))
        np.testing.assert_allclose(e, go + back, rtol=1e-5, atol=2e-4)


def test_energy_term_is_energy_over_the_unit(robot):
    """posture.energy_term divides by m_total·g·1 m (J) for work and by its square (N²·s) for "squared"."""
    from reach_jax.posture import energy_term

    theta, theta0 = _j([-0.2, 0.5, -0.3]), _j([0.0, 0.1, 0.0])
    target = _j([[0.4, -0.3, 0.5]])
    w = float(robot.m_total) * G
    for meas, unit in (("positive", w), ("signed", w), ("squared", w * w)):
        opt = E.EnergyOptions(measure=meas)
        e = float(E.posture_energy(theta, target, theta0, 4.0, robot, _j([-float(robot.d12)]), opt))
        t = float(energy_term(theta, target, theta0, 4.0, robot, ("right",), opt))
        np.testing.assert_allclose(t, e / unit, rtol=1e-13)


# ----------------------------------------------------------------------------- options


@pytest.mark.parametrize(
    "kw, err",
    [
        (dict(measure="work"), rj.UnknownNameError),
        (dict(profile="cubic"), rj.UnknownNameError),
        (dict(cycle="there_and_back"), rj.UnknownNameError),
        (dict(n_steps=0), rj.InvalidParameterError),
        (dict(n_steps=-3), rj.InvalidParameterError),
        (dict(n_steps=2.5), rj.InvalidParameterError),
        (dict(duration=0.0), rj.InvalidParameterError),
        (dict(duration=-1.0), rj.InvalidParameterError),
        (dict(duration=float("nan")), rj.InvalidParameterError),
        (dict(smoothing=-0.1), rj.InvalidParameterError),
        (dict(smoothing=float("nan")), rj.InvalidParameterError),
        (dict(trunk_com=-0.01), rj.InvalidParameterError),
        (dict(arm_com=1.5), rj.InvalidParameterError),
        (dict(leg_lift=float("nan")), rj.InvalidParameterError),
    ],
)
def test_energy_options_reject_bad_values(kw, err):
    with pytest.raises(err):
        E.EnergyOptions(**kw)
    assert issubclass(err, rj.ReachJaxError)


def test_energy_options_accept_edge_values_and_hash():
    a = E.EnergyOptions(
        measure="squared",
        profile="ramp",
        cycle="reach",
        n_steps=1,
        smoothing=0.0,
        trunk_com=0.0,
        arm_com=1.0,
        leg_lift=0.0,
    )
    assert hash(a) == hash(E.EnergyOptions(**{f: getattr(a, f) for f in a.__dataclass_fields__}))
    assert a != E.EnergyOptions()
