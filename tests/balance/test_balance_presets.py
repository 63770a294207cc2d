"""The vocabulary both halves share (reach_jax.balance.presets) and the one ZMP reader (balance.zmp.zmp_at)."""

import mujoco
import numpy as np
import pytest

from reach_jax.balance import model, presets, zmp
from reach_jax.balance.controller import design_gains
from reach_jax.balance.rollout import controller_plant
from reach_jax.errors import UnknownNameError


@pytest.fixture(scope="module")
def sim():
    return model.make_sim()


def test_pole_design_places_the_pairs_it_is_asked_for():
    d = presets.pole_design([5.0, 4.0], zeta=0.8, obs_factor=2.5, kp=0.01, ki=0.2, u_max=0.05)
    np.testing.assert_allclose(np.asarray(d.wn), [5.0, 4.0])
    np.testing.assert_allclose(np.asarray(d.wn_obs), [12.5, 10.0])
    np.testing.assert_allclose(np.asarray(d.zeta), [0.8, 0.8])
    np.testing.assert_allclose(np.asarray(d.zeta_obs), [0.7, 0.7])
    np.testing.assert_allclose(np.asarray(d.kp), [0.01, 0.01])
    np.testing.assert_allclose(np.asarray(d.ki), [0.2, 0.2])
    np.testing.assert_allclose(np.asarray(d.u_max), [0.05, 0.05])


def test_named_controllers_switch_the_loops_they_name(sim):
    """open-loop: nothing; pi: the PI alone; damping: the observer and state feedback alone; paper: both.
    The closed-loop eigenvalues of the state feedback are the design's poles (an independent check of the
    gains the names share: A − B K from numpy, against ω_n and ζ)."""
    pd = controller_plant(sim)
    design = presets.pole_design([5.3, 5.3], kp=0.05, ki=0.7)
    full = design_gains(pd, design)
    g = {n: presets.named_controller(n, pd, design, pi=(0.0, 0.3) if n == "pi" else None).gains
         for n in ("open-loop", "pi", "damping", "paper")}  # fmt: skip
    zero = lambda x: np.all(np.asarray(x) == 0)  # noqa: E731
    assert zero(g["open-loop"].K) and zero(g["open-loop"].L) and zero(g["open-loop"].kp) and zero(g["open-loop"].ki)
    assert zero(g["pi"].K) and zero(g["pi"].L)
    np.testing.assert_allclose(np.asarray(g["pi"].ki), [0.3, 0.3])
    assert zero(g["damping"].kp) and zero(g["damping"].ki) and not zero(g["damping"].K)
    np.testing.assert_allclose(np.asarray(g["paper"].K), np.asarray(full.K))
    np.testing.assert_allclose(np.asarray(g["paper"].ki), [0.7, 0.7])
    for p in (0, 1):
        A, B = np.asarray(pd.A[p]), np.asarray(pd.B[p]).reshape(2, 1)
        eig = np.linalg.eigvals(A - B @ np.asarray(g["damping"].K[p]).reshape(1, 2))
        s = np.log(eig.astype(complex)) / pd.dt  # the continuous poles the discrete ones stand for
        np.testing.assert_allclose(np.abs(s), 5.3, rtol=1e-6)
        np.testing.assert_allclose(-s.real / np.abs(s), 0.7, rtol=1e-6)


def test_named_controller_rejects_unknown_and_lqr(sim):
    pd, design = controller_plant(sim), presets.pole_design(5.0)
    for name in ("open loop", "lqr", "tuned"):
        with pytest.raises(UnknownNameError, match="open-loop"):
            presets.named_controller(name, pd, design)


def test_zmp_reader_is_the_same_on_c_mujoco_and_mjx_and_finds_the_com_at_rest(sim):
    """zmp_at on a C MuJoCo MjData (NumPy path) and on the mjx.Data of the same state (JAX path) agree, and the
    pendulum at rest has its ZMP under its COM (the oracle: MuJoCo's subtree COM, not the sensors)."""
    from reach_jax._util.mjx import mjx

    m = sim.mj_model
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:] = sim.qpos0, sim.qvel0
    mujoco.mj_forward(m, d)
    z_c, fz_c = zmp.zmp_at(d, sim.ft_sensors, sim.ft_sites)
    import jax
    import jax.numpy as jnp

    data = mjx().make_data(sim.mjx_model).replace(qpos=jnp.asarray(sim.qpos0), qvel=jnp.asarray(sim.qvel0))
    dx = jax.jit(mjx().forward)(sim.mjx_model, data)
    z_x, fz_x = zmp.zmp_at(dx, sim.ft_sensors, sim.ft_sites)
    np.testing.assert_allclose(np.asarray(z_x), np.asarray(z_c), atol=2e-4)
    np.testing.assert_allclose(float(fz_x), float(fz_c), rtol=1e-3)
    np.testing.assert_allclose(np.asarray(z_c), d.subtree_com[0, :2], atol=2e-3)
    assert float(fz_c) > 0.9 * 9.81 * float(np.sum(m.body_mass)) - 9.81 * 2 * float(sim.spec.foot_mass) - 1.0
