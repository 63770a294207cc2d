"""The balance rollout in MJX with contact (float64): against C MuJoCo, the paper's closed-loop claims,
identification, gradients against finite differences, and gradient tuning.

Every rollout here has the same shapes (2 scenarios × 5 s), so the session compiles it once.
"""

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from reach_jax.balance import metrics, model, plant, rollout, scenario, sysid, zmp
from reach_jax.balance import tune as T
from reach_jax.errors import InvalidParameterError, ShapeError, UnknownNameError

DURATION = 5.0
TRAIN_HORIZON = 1.0


@pytest.fixture(scope="module")
def sim():
    return model.make_sim()


@pytest.fixture(scope="module")
def controllers(sim):
    return T.baseline_controllers(sim)


def _run(sim, ctrl, scs):
    return rollout.rollout(sim, ctrl, scs, DURATION)


def test_mjcf_builds_the_model_it_was_asked_for(sim):
    m = sim.mj_model
    spec = sim.spec
    body = sim.body_id
    assert m.body_mass[body] == pytest.approx(spec.m)
    assert m.body_ipos[body][2] == pytest.approx(spec.l)
    assert m.actuator_gainprm[0, 0] == pytest.approx(spec.K[0])
    assert m.dof_damping[6] == pytest.approx(spec.b[0])
    # the compliance was built from the paper's identified fit (from_identified), and identified_fit inverts it
    a, wn, xi = (float(v) for v in plant.identified_fit(spec.plant(0)))
    np.testing.assert_allclose([a, wn, xi], plant.PAPER_FIT, rtol=1e-5)
    assert sim.mjx_model is not None


def test_sensor_zmp_equals_contact_centre_of_pressure(sim):
    """Eq. 3.3 from the F/T sensors against an independent reference: the contact forces' centre of pressure.

    Statically, the feet (below the sensors) add their weight at their own COM, so
    COP_contacts·W_total = ZMP_sensors·W_above + Σ x_foot·W_foot.
    """
    m = sim.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = sim.qpos0
    d.ctrl[:] = [0.02 / sim.spec.l, -0.015 / sim.spec.l]
    mujoco.mj_forward(m, d)
    for _ in range(int(15.0 / m.opt.timestep)):
        mujoco.mj_step(m, d)
    z_s, fz = (np.asarray(v) for v in zmp.zmp_of_data(sim, d))
    f6 = np.zeros(6)
    num, W = np.zeros(2), 0.0
    for i in range(d.ncon):
        c = d.contact[i]
        mujoco.mj_contactForce(m, d, i, f6)
        fn = f6[0] * c.frame[2]  # normal force along the contact normal (world z for a floor)
        num += fn * c.pos[:2]
        W += fn
    cop = num / W
    feet = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n) for n in ("foot_r", "foot_l")]
    w_feet = sum(m.body_mass[f] for f in feet) * 9.81
    foot_moment = sum(m.body_mass[f] * 9.81 * d.xipos[f][:2] for f in feet)
    assert W == pytest.approx(fz + w_feet, rel=1e-6)
    np.testing.assert_allclose(cop * W, z_s * fz + foot_moment, atol=1e-5 * W)
    assert z_s[0] > 0.02 and z_s[1] < -0.015  # leaning forward and right moves the ZMP there (amplified, DC gain > 1)


def test_mjx_rollout_matches_c_mujoco(sim, controllers):
    """Replay the MJX rollout's commands and hand forces in C MuJoCo (mj_step): same ZMP trace."""
    scs = scenario.stack([scenario.preset("push"), scenario.preset("lift-release", mass=3.0)])
    tr = _run(sim, controllers["paper"], scs)
    m = sim.mj_model
    dec = rollout.DECIMATION
    for b in range(2):
        s = jax.tree.map(lambda x, b=b: x[b], scs)
        d = mujoco.MjData(m)
        d.qpos[:] = sim.qpos0
        d.qvel[:] = sim.qvel0
        mujoco.mj_forward(m, d)
        zs = []
        for k in range(tr.t.shape[1]):
            zs.append(np.asarray(zmp.zmp_of_data(sim, d)[0]))
            d.ctrl[:] = np.asarray(tr.u[b, k]) / sim.spec.l
            for _ in range(dec):
                f = np.asarray(scenario.hand_force(s, d.time))
                arm = d.site_xpos[sim.hand_site] - d.xipos[sim.body_id]
                d.xfrc_applied[:] = 0
                d.xfrc_applied[sim.body_id] = np.concatenate([f, np.cross(arm, f)])
                mujoco.mj_step(m, d)
        np.testing.assert_allclose(np.array(zs), np.asarray(tr.zmp[b]), atol=1e-7)


def test_paper_controller_holds_a_5kg_lift_and_release_and_returns_the_zmp_to_zero(sim, controllers):
    scs = scenario.stack([scenario.preset("lift", mass=5.0), scenario.preset("release", mass=5.0)])
    sc = rollout.canonical_scenarios(scs, jnp.float64)
    o = metrics.outcomes(_run(sim, controllers["paper"], scs), sc, sim.spec)
    o_open = metrics.outcomes(_run(sim, controllers["open-loop"], scs), sc, sim.spec)
    assert np.all(o.inside_support) and not np.any(o.foot_lifted) and not np.any(o.slipped)
    assert np.all(o.settled)
    assert np.all(np.asarray(o.final_zmp) < 0.005)
    # without the PI compensator the payload's moment keeps the ZMP shifted by centimetres
    assert float(o_open.final_zmp[0]) > 0.02
    assert float(o_open.final_zmp[0]) > 10 * float(o.final_zmp[0])


def test_a_diverged_lane_fails_every_check_and_the_other_lane_does_not(sim, controllers):
    """A 1 MN push blows the simulation up (NaN state; the sensor ZMP reads 0 there, which looked ideal)."""
    scs = scenario.stack([scenario.preset("push", force=-1e6), scenario.preset("push", force=60.0)])
    tr = _run(sim, controllers["paper"], scs)
    assert not np.all(np.isfinite(np.asarray(tr.foot_lift[0])))  # it did diverge
    o = jax.tree.map(np.asarray, metrics.outcomes(tr, rollout.canonical_scenarios(scs, jnp.float64), sim.spec))
    assert o.diverged.tolist() == [True, False]
    assert o.settled.tolist() == [False, True]
    assert o.inside_support.tolist() == [False, True]
    assert o.foot_lifted[0] and o.slipped[0] and np.isnan(o.peak_zmp[0]) and np.isnan(o.min_margin[0])


def test_damping_controller_removes_the_oscillation_after_a_push(sim, controllers):
    """Fig. 11: the open-loop ZMP rings at ω_n ≈ 5.3 rad/s with ξ ≈ 0.08; the damped loop does not."""
    scs = scenario.stack([scenario.preset("push", force=60.0), scenario.preset("collision", force=60.0)])
    late = lambda tr: np.asarray(tr.zmp[0, (tr.t[0] > 1.5) & (tr.t[0] < 4.0), 0])  # noqa: E731
    open_, paper = late(_run(sim, controllers["open-loop"], scs)), late(_run(sim, controllers["paper"], scs))
    assert np.std(open_) > 5 * np.std(paper)
    assert np.std(open_) > 1e-3


def test_sysid_recovers_the_fit_the_model_was_built_from(sim):
    """A test of the identification code (sysid.identify), not a reproduction of the paper: the MuJoCo model's
    compliance is built from the paper's (a, ω_n, ξ) (model.drc_hubo_balance → plant.from_identified), so the
    chirp and the frequency-domain fit must return those same numbers, within what the contact, the feet and
    the digital loop's delay leave (2 %), and the right-half-plane zero √(g/l) of the model's l."""
    res = sysid.identify(sim)
    for r in res:
        np.testing.assert_allclose([r.a, r.wn, r.xi], plant.PAPER_FIT, rtol=0.02)
        assert r.zero == pytest.approx(np.sqrt(9.81 / sim.spec.l), rel=0.02)  # the right-half-plane zero


@pytest.fixture(scope="module")
def train():
    s = scenario.random_scenarios(jax.random.key(3), 4, TRAIN_HORIZON)
    return rollout.canonical_scenarios(s, jnp.float64)


def test_tuning_gradient_matches_finite_differences(sim, train):
    """Forward-mode gradient through mjx.step with contact against central differences (float64).

    Two of the four training scenarios: the 12-direction jacfwd in float64 is this suite's dearest
    compile and run, and two scenarios (a push and a lift among them) exercise the same contact path."""
    theta = T.design_to_params(T.paper_design(sim))
    u_max = jnp.full((2,), 0.1)
    n = rollout.n_ticks_for(sim, TRAIN_HORIZON)
    train = jax.tree.map(lambda x: x[:2], train)
    args = (sim, sim.mjx_model, train, n, rollout.DECIMATION, u_max, T.LossWeights())
    v, g = T._value_and_grad(theta, *args)
    f = jax.jit(T.batch_loss, static_argnums=(1, 4, 5, 7))
    assert float(f(theta, *args)) == pytest.approx(float(v), rel=1e-12)
    rng = np.random.default_rng(0)
    for _ in range(2):
        dirn = jnp.asarray(rng.normal(size=12))
        h = 1e-5
        fd = (float(f(theta + h * dirn, *args)) - float(f(theta - h * dirn, *args))) / (2 * h)
        assert float(g @ dirn) == pytest.approx(fd, rel=1e-4, abs=1e-6 * abs(float(v)))
    assert np.all(np.isfinite(np.asarray(g)))


def test_gradient_tuning_lowers_the_loss_and_beats_the_paper_design_held_out(sim, train, controllers):
    res = T.tune(sim, train, steps=8, duration=TRAIN_HORIZON, lr=0.03, progress=False)
    assert res.history.min() < res.history[0]
    heldout = scenario.random_scenarios(jax.random.key(11), 2, DURATION)
    tuned = T.evaluate(sim, res.controller, heldout, DURATION)
    paper = T.evaluate(sim, controllers["paper"], heldout, DURATION)
    assert tuned["loss"] < paper["loss"]


def test_gains_round_trip_through_json(sim, controllers):
    c = controllers["lqr"]
    back = T.gains_from_json(T.gains_to_json(c), sim)
    for f in ("K", "L", "kp", "ki", "u_max"):
        np.testing.assert_allclose(np.asarray(getattr(back.gains, f)), np.asarray(getattr(c.gains, f)))
    with pytest.raises(InvalidParameterError, match="format"):
        T.gains_from_json('{"K": 1}', sim)
    with pytest.raises(InvalidParameterError, match="not JSON"):
        T.gains_from_json("nope", sim)
    with pytest.raises(InvalidParameterError, match="dt"):
        T.gains_from_json(T.gains_to_json(c).replace('"dt": 0.004', '"dt": 0.01'), sim)


def test_bad_inputs_raise_clear_errors(sim, controllers):
    with pytest.raises(UnknownNameError):
        scenario.preset("jump")
    with pytest.raises(InvalidParameterError):
        scenario.scenario(payload_mass=-1.0)
    with pytest.raises(InvalidParameterError):
        scenario.scenario(push_force=(1.0, 2.0))
    with pytest.raises(InvalidParameterError):
        rollout.rollout(sim, controllers["paper"], scenario.preset("push"), duration=-1.0)
    with pytest.raises(InvalidParameterError):
        rollout.rollout(sim, controllers["paper"], scenario.preset("push"), duration=1.0, decimation=3)
    with pytest.raises(ShapeError):
        two_d = jax.tree.map(lambda x: x[None, None], scenario.preset("push"))
        rollout.rollout(sim, controllers["paper"], two_d, duration=1.0)
    with pytest.raises(InvalidParameterError):
        model.drc_hubo_balance(dt=0.004)  # contact time constant 4 ms < 2·dt
    with pytest.raises(InvalidParameterError):
        model.make_sim(dataclasses.replace(model.drc_hubo_balance(), K=(100.0, 100.0)))  # K < m g l: falls
    with pytest.raises(InvalidParameterError):
        sysid.identify(sim, f1=1000.0)


def test_chunked_rollout_equals_one_call(sim, controllers):
    """Chunks (the last one padded) return the same lanes, in the caller's order, as whole vmapped calls.

    All calls have the module's one compiled shape (2 lanes × 5 s).
    """
    scs = scenario.stack([scenario.preset("push"), scenario.preset("lift", mass=2.0), scenario.preset("collision")])
    take = lambda idx: jax.tree.map(lambda x: x[np.asarray(idx)], scs)  # noqa: E731
    parts = rollout.rollout(sim, controllers["paper"], scs, DURATION, chunk=2)
    first = rollout.rollout(sim, controllers["paper"], take([0, 1]), DURATION, chunk=None)
    last = rollout.rollout(sim, controllers["paper"], take([2, 2]), DURATION, chunk=None)
    for p, a, b in zip(jax.tree.leaves(parts), jax.tree.leaves(first), jax.tree.leaves(last)):
        expected = np.concatenate([np.asarray(a), np.asarray(b)[:1]])
        np.testing.assert_allclose(np.asarray(p), expected, rtol=0, atol=1e-12)
    with pytest.raises(InvalidParameterError):
        rollout.rollout(sim, controllers["paper"], scs, DURATION, chunk=0)
