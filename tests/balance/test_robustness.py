"""Robustness to a wrong plant (``reach_jax.balance.robustness``): the scaled plant, the ankle strategy's limit, the
linear loop on a wrong plant, and the Monte-Carlo study at small size.

Oracles: the scaled MJX model against MuJoCo's own compile of the scaled MJCF; the ankle limit against its closed
forms (docs/derivations.md, "The ankle strategy's limit") and against the physics (a lane it rejects is held by no
controller); the linear loop's decay rate against a simulation of the controller's own step function on the true
plant; the study's lanes against single rollouts.
"""

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from reach_jax.balance import model, presets, robustness, rollout, scenario
from reach_jax.balance import tune as T
from reach_jax.balance.controller import ControllerState, controller_step
from reach_jax.balance.model import PlantScale, scaled_plants
from reach_jax.errors import InvalidParameterError, ShapeError

DURATION = 1.5
"""Seconds simulated by every rollout of this file: one horizon, so that they share compiled programs."""
SCALE = PlantScale(mass=jnp.asarray(1.25), stiffness=jnp.asarray([0.8, 1.2]), damping=jnp.asarray([1.3, 0.75]))


@pytest.fixture(scope="module")
def sim():
    return model.make_sim()


def _one(tree, i):
    return jax.tree.map(lambda x: x[i], tree)


def test_scaled_model_matches_mujocos_compile_of_the_scaled_mjcf(sim):
    """The fields that scaled_model changes are MuJoCo's own for the MJCF with the scaled m, K, b; stepping both
    with the same set point and hand force gives the same motion."""
    spec = model.scaled_spec(sim.spec, SCALE)
    ref = mujoco.MjModel.from_xml_string(model.balance_mjcf(spec))
    mx = model.scaled_model(sim, sim.mjx_model, SCALE)
    for field in ("body_mass", "body_inertia", "actuator_gainprm", "actuator_biasprm", "dof_damping"):
        np.testing.assert_allclose(np.asarray(getattr(mx, field)), getattr(ref, field), rtol=1e-6, err_msg=field)
    # the motion: C MuJoCo on its own compile of the scaled MJCF against C MuJoCo on the nominal model with the
    # fields scaled_model sets (what else MuJoCo derives from the masses keeps its nominal value in both MJX and this)
    patched = mujoco.MjModel.from_xml_string(model.balance_mjcf(sim.spec))
    for field in ("body_mass", "body_inertia", "actuator_gainprm", "actuator_biasprm", "dof_damping"):
        getattr(patched, field)[:] = np.asarray(getattr(mx, field))
    ctrl, force, body = np.array([0.01, -0.005]), np.array([20.0, -10.0, 0.0]), sim.body_id

    def run(m):
        d = mujoco.MjData(m)
        d.qpos[:], d.qvel[:] = sim.qpos0, sim.qvel0
        for _ in range(500):
            mujoco.mj_forward(m, d)
            d.ctrl[:] = ctrl
            d.xfrc_applied[:] = 0
            arm = d.site_xpos[sim.hand_site] - d.xipos[body]
            d.xfrc_applied[body] = np.concatenate([force, np.cross(arm, force)])
            mujoco.mj_step(m, d)
        hinge = [int(m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)]) for j in ("pitch", "roll")]
        return d.qpos[hinge].copy()

    angle_ref, angle = run(ref), run(patched)
    assert np.all(np.abs(angle_ref) > 1e-3), "the test force should move the body"
    np.testing.assert_allclose(angle, angle_ref, rtol=0.01, atol=2e-5)


def test_scaled_plants_are_the_scaled_specs_plants(sim):
    spec = model.scaled_spec(sim.spec, SCALE)
    for i, p in enumerate(scaled_plants(sim.spec, SCALE)):
        q = spec.plant(i)
        for f in ("K", "b", "m", "l", "g"):
            np.testing.assert_allclose(float(getattr(p, f)), float(getattr(q, f)), rtol=1e-12, err_msg=f)


def _limit(sim, s, duration=6.0, dt=0.004):
    return jax.tree.map(np.asarray, robustness.ankle_limit(s, sim.spec, duration, dt))


def test_ankle_limit_of_a_held_step_is_the_soles_extent(sim):
    """A sustained horizontal hand force from t1 on: d₀ = z_h F / (m g) and slack = min(d₀ − lo, hi − d₀)."""
    spec = sim.spec
    lo, hi = spec.support_polygon()[:2]
    weight = (spec.m + model.BASE_MASS) * spec.g
    for frac in (-1.2, -0.9, 0.5, 0.9, 1.1):
        edge = hi if frac > 0 else -lo
        f = frac * edge * weight / spec.hand[2]
        s = scenario.scenario(contact_force=(f, 0, 0), contact_t0=0.5, contact_t1=scenario.NEVER)
        lim = _limit(sim, s, duration=0.7)  # 0.2 s after the onset: the held tail carries e^{−0.2 ω} of the weight
        d0 = spec.hand[2] * f / weight
        np.testing.assert_allclose(lim.peak_offset[0], abs(d0), rtol=1e-9)
        np.testing.assert_allclose(lim.slack[0], min(d0 - lo, hi - d0), rtol=1e-6, atol=1e-12)
        assert bool(lim.feasible) == (abs(frac) < 1), frac


def test_ankle_limit_of_a_push_and_of_a_payload(sim):
    spec = sim.spec
    lo, hi = spec.support_polygon()[:2]
    weight = (spec.m + model.BASE_MASS) * spec.g
    omega = np.sqrt(spec.g / spec.l)
    # a pulse: I_hi = hi − d₀ (1 − e^{−ωτ}); a 0.1 s push of 2.5× the soles' reach is held
    tau, d0 = 0.1, 2.5 * hi
    s = scenario.scenario(push_force=(d0 * weight / spec.hand[2], 0, 0), push_t0=0.3, push_duration=tau)
    lim = _limit(sim, s)
    np.testing.assert_allclose(lim.slack[0], hi - d0 * (1 - np.exp(-omega * tau)), rtol=1e-6)
    assert lim.feasible
    # a held payload at the hand: κ = m g / (m g + m_p g), d = x_h m_p g / (m g + m_p g)
    mp = 5.0
    s = scenario.scenario(payload_mass=mp, lift_t0=0.2, lift_duration=1e-6)
    lim = _limit(sim, s)
    total = weight + mp * spec.g
    d = np.array(spec.hand[:2]) * mp * spec.g / total
    kappa = weight / total
    lo_y, hi_y = spec.support_polygon()[2:]
    expect = np.minimum(-(np.array([lo, lo_y]) - d) / kappa, (np.array([hi, hi_y]) - d) / kappa)
    np.testing.assert_allclose(lim.slack, expect, rtol=1e-4)
    np.testing.assert_allclose(lim.peak_offset, np.abs(d), rtol=1e-9)


def test_a_disturbance_beyond_the_ankle_limit_is_held_by_no_controller(sim):
    """The physics agrees with the bound: a steady pull whose own ZMP shift is 1.3× the soles' back edge, and a push
    that the bound rejects through the capture point, not its own shift."""
    spec = sim.spec
    lo = spec.support_polygon()[0]
    weight = (spec.m + model.BASE_MASS) * spec.g
    s = scenario.scenario(contact_force=(1.3 * lo * weight / spec.hand[2], 0, 0), contact_t0=0.3,
                          contact_t1=scenario.NEVER)  # fmt: skip
    assert not _limit(sim, s, DURATION).feasible
    ctrls = T.baseline_controllers(sim)
    # a 0.3 s push forward whose own shift is 1.8× the front edge: past the edge for a moment only, which an ideal
    # controller could still absorb if 1.8 (1 − e^{−0.3 ω}) < 1; here it is 1.10, so it is the capture point that fails
    hi = spec.support_polygon()[1]
    omega = np.sqrt(spec.g / spec.l)
    pulse = scenario.scenario(push_force=(1.8 * hi * weight / spec.hand[2], 0, 0), push_t0=0.3, push_duration=0.3)
    assert 1.8 * (1 - np.exp(-omega * 0.3)) > 1 and not _limit(sim, pulse, DURATION).feasible
    s_b = scenario.stack([s, pulse])  # a batch of two: the program the study runs with chunk 2
    plants = PlantScale(mass=jnp.asarray([1.0, 1.2]), stiffness=jnp.asarray([[1.0, 1.0], [0.8, 0.8]]),
                        damping=jnp.ones((2, 2)))  # fmt: skip
    for name, c in ctrls.items():
        tr = rollout.rollout(sim, c, s_b, DURATION, plants=plants)
        o = jax.tree.map(np.asarray, robustness.metrics.outcomes(tr, s_b, spec))
        assert not np.any(robustness.held(o)), name


def test_linear_loop_on_a_wrong_plant_is_the_controller_run_on_that_plant(sim):
    """closed_loop_matrix with a plant other than the model, against the controller's own step function run on the
    true discrete plant (no saturation), state by state; its decay rate against numpy's eigenvalues (the
    unstable corner m × 0.7, K × 1.3 included)."""
    pd = rollout.controller_plant(sim)
    ctrl = presets.named_controller("paper", pd, T.paper_design(sim, u_max=1e9))
    g = ctrl.gains
    for scale in (PlantScale.nominal(jnp.float64), SCALE, _one(robustness.corner_plants(0.3), 2)):
        true = rollout.controller_plant(sim, spec_plants=scaled_plants(sim.spec, scale))

        def tick(carry, _, true=true):
            x, cs = carry
            y = jnp.einsum("pi,pi->p", true.C, x) + true.D * cs.u  # the plant's output, its feedthrough of u_{k-1}
            u, cs = controller_step(pd, g, cs, y)
            x = jnp.einsum("pij,pj->pi", true.A, x) + true.B * u[:, None]
            return (x, cs), jnp.concatenate([x, cs.xhat, cs.z[:, None], cs.u[:, None]], -1)

        x0 = jnp.asarray([[1e-3, -2e-3], [3e-3, 1e-3]])
        n = 400
        _, hist = jax.lax.scan(tick, (x0, ControllerState.zeros(jnp.float64)), None, length=n)
        rates = np.asarray(T.true_decay_rates(sim, ctrl, scale))
        for plane in (0, 1):
            at = lambda tree, plane=plane: jax.tree.map(lambda v: v[plane], tree)  # noqa: E731
            M = np.asarray(T.closed_loop_matrix(at(pd), g.K[plane], g.L[plane], g.kp[plane], g.ki[plane], at(true)))
            state = np.concatenate([np.asarray(x0[plane]), np.zeros(4)])
            expect = []
            for _ in range(n):
                state = M @ state
                expect.append(state)
            np.testing.assert_allclose(np.asarray(hist)[:, plane], np.array(expect), rtol=1e-9, atol=1e-15)
            exact = -np.log(np.max(np.abs(np.linalg.eigvals(M)))) / pd.dt
            # ‖M^N‖^{1/N} ≥ ρ(M): the estimate is conservative (never more stable than the loop), short by the log of
            # the loop's transient gain over N = 4096 ticks (16 s): 0.13 s⁻¹ at SCALE
            assert exact - 0.2 <= rates[plane] <= exact + 1e-9, (rates[plane], exact)


def test_an_unused_integrator_is_no_mode_of_the_loop(sim):
    """Open loop (all gains 0): the loop's slowest mode is the plant's own, decaying at b / (2 m l²); the unused
    integrator's unit eigenvalue is left out (the estimate is conservative: at most that rate, and positive)."""
    pd = rollout.controller_plant(sim)
    ctrl = presets.named_controller("open-loop", pd, T.paper_design(sim))
    rates = np.asarray(T.true_decay_rates(sim, ctrl, PlantScale.nominal(jnp.float64)))
    p = sim.spec.plant(0)
    own = float(p.b_n) / 2
    assert np.all(rates > 0.5 * own) and np.all(rates <= own + 1e-9), (rates, own)
    rho = robustness.loop_spectral_radius(sim, ctrl, jax.tree.map(lambda x: x[None], PlantScale.nominal(jnp.float64)))
    np.testing.assert_allclose(-np.log(rho[0]) / pd.dt, own, rtol=1e-6)


def test_robust_design_is_stable_on_held_out_wrong_plants(sim):
    """The paper's design goes unstable on some plants of the ±30 % box (a lighter body on a stiffer ankle); the
    design tuned by gradient on 32 other plants is stable on all of 300 held-out ones, by the eigenvalues."""
    train = robustness.plant_box(jax.random.key(5), 32, 0.3)
    design, history = robustness.robust_design(sim, train, steps=200)
    assert history[-1] < 0.1 * history[0]
    pd = rollout.controller_plant(sim)
    held_out = robustness.random_plants(jax.random.key(6), 300, 0.3)

    def worst_rho(d):  # numpy's eigenvalues of every held-out plant's loop, both planes
        g = presets.named_controller("paper", pd, d).gains

        def loops(scale):
            true = rollout.controller_plant(sim, spec_plants=scaled_plants(sim.spec, scale))
            return jax.vmap(T.closed_loop_matrix)(pd, g.K, g.L, g.kp, g.ki, true)

        M = np.asarray(jax.jit(jax.vmap(loops))(held_out))  # (300, 2, 6, 6)
        return np.max(np.abs(np.linalg.eigvals(M)), axis=-1)

    paper, robust = worst_rho(T.paper_design(sim)), worst_rho(design)
    assert np.sum(paper >= 1) > 10, "the paper's design should fail on some wrong plants"
    assert np.all(robust < 1)
    assert np.all(np.isfinite(np.asarray(design.wn))) and float(np.min(design.ki)) > 0  # the PI is kept


def test_monte_carlo_lanes_are_single_rollouts_and_the_summary_adds_up(sim):
    pd = rollout.controller_plant(sim)
    design = T.paper_design(sim)
    ctrls = {n: presets.named_controller(n, pd, design) for n in ("open-loop", "damping")}
    mc = robustness.monte_carlo(sim, ctrls, 5, jax.random.key(3), duration=DURATION, chunk=2, noise_std=0.001)
    assert mc.n == 5 and all(h.shape == (5,) for h in mc.held.values())
    lanes = np.array([4, 0])  # the padded last chunk's lane and the first, rolled out again as a batch of their own
    s_i, p_i = (jax.tree.map(lambda x: jnp.asarray(x)[lanes], t) for t in (mc.scenarios, mc.plants))
    tr = rollout.rollout(sim, ctrls["damping"], s_i, DURATION, plants=p_i)
    o = jax.tree.map(np.asarray, robustness.metrics.outcomes(tr, s_i, sim.spec))
    np.testing.assert_allclose(o.min_margin, mc.outcome["damping"].min_margin[lanes], rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(robustness.held(o), mc.held["damping"][lanes])
    summ = mc.summary()
    feasible = np.asarray(mc.limit.feasible)
    for name, r in summ["controllers"].items():
        h = mc.held[name]
        assert r["held"] == int(h.sum())
        assert r["failures_beyond_limit"] + r["failures_within_limit"] == 5 - r["held"]
        assert r["failures_beyond_limit"] == int((~h & ~feasible).sum())
    assert summ["held_by_any"] == int(np.any(np.stack(list(mc.held.values())), 0).sum())
    others = {n: np.any(np.stack([h for m, h in mc.held.items() if m != n]), 0) for n in mc.held}
    for name, r in summ["controllers"].items():
        assert r["misses_held_by_another"] == int((~mc.held[name] & others[name]).sum())


def test_plant_box_holds_the_corners_then_random_plants():
    box = robustness.plant_box(jax.random.key(0), 12, 0.2)
    assert box.batch_shape == (12,) and box.stiffness.shape == (12, 2)
    corners = jnp.concatenate([box.mass[:8, None], box.stiffness[:8], box.damping[:8]], -1)
    np.testing.assert_allclose(np.abs(np.asarray(corners) - 1), 0.2, rtol=1e-6)
    inside = np.concatenate([box.mass[8:, None], box.stiffness[8:], box.damping[8:]], -1)
    assert np.all(np.abs(inside - 1) <= 0.2) and len(np.unique(inside)) == inside.size


def test_bad_inputs(sim):
    with pytest.raises(InvalidParameterError):
        robustness.random_plants(jax.random.key(0), 4, spread=1.0)
    with pytest.raises(InvalidParameterError):
        robustness.plant_box(jax.random.key(0), 7)
    ctrl = T.baseline_controllers(sim, names=("open-loop",))["open-loop"]
    s = scenario.stack([scenario.preset("push")] * 2)
    with pytest.raises(ShapeError):
        rollout.rollout(sim, ctrl, s, 0.1, plants=robustness.random_plants(jax.random.key(0), 3))
    bad = dataclasses.replace(robustness.random_plants(jax.random.key(0), 2), mass=jnp.asarray([1.0, -1.0]))
    with pytest.raises(InvalidParameterError):
        rollout.rollout(sim, ctrl, s, 0.1, plants=bad)
    with pytest.raises(InvalidParameterError):
        robustness.monte_carlo(sim, {}, 4, jax.random.key(0))
    with pytest.raises(InvalidParameterError):
        robustness.monte_carlo(sim, {"open-loop": ctrl}, 0, jax.random.key(0))
