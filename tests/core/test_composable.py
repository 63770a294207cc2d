"""The batched entry points compose with a user's jax.jit, jax.vmap and jax.grad (no host round trip).

Checked against the eager call (the same answers), finite differences in float64 (the gradient by the
implicit function theorem), and JAX's own compile events (a second call of the same shapes compiles
nothing).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import reach_jax as rj

T = np.array([[-0.40, -0.25, 0.10], [0.30, -0.30, 0.60], [5.0, 5.0, 5.0]])  # Fig. 5, reachable, unreachable
L0 = np.array([0.55, 0.50, 0.50])


def _compiles(fn):
    """Number of XLA backend compiles while ``fn()`` runs (jax.monitoring events)."""
    seen = []

    def listen(event, duration, **_):
        if event == "/jax/core/compile/backend_compile_duration":
            seen.append(duration)

    jax.monitoring.register_event_duration_secs_listener(listen)
    try:
        jax.block_until_ready(fn())
    finally:
        jax.monitoring.unregister_event_duration_listener(listen)
    return len(seen)


def test_solve_pelvis_under_jit_equals_eager(robot):
    eager = rj.solve_pelvis(T, L0, robot=robot)
    f = jax.jit(lambda t, l: rj.solve_pelvis(t, l, robot=robot))
    assert _compiles(lambda: f(T, L0).theta) > 0  # the counter sees compiles (so the zero below means none)
    got = f(T, L0)
    np.testing.assert_array_equal(np.asarray(got.status), np.asarray(eager.status))
    np.testing.assert_allclose(np.asarray(got.theta), np.asarray(eager.theta), rtol=0, atol=1e-12)
    assert _compiles(lambda: f(T + 0.01, L0).theta) == 0  # same shapes: nothing compiles again


def test_solve_pelvis_under_vmap_equals_a_loop(robot):
    Ts = np.stack([T, T + np.array([0.02, 0.0, -0.01])])
    got = jax.vmap(lambda t: rj.solve_pelvis(t, L0, robot=robot).theta)(Ts)
    for k in range(2):
        np.testing.assert_allclose(np.asarray(got[k]), np.asarray(rj.solve_pelvis(Ts[k], L0, robot=robot).theta),
                                   rtol=0, atol=1e-12)  # fmt: skip


def test_solve_pelvis_gradient_matches_finite_differences(robot):
    def loss(t, l0):
        th = rj.solve_pelvis(t, l0, robot=robot, weights=(1.0, 2.0, 3.0)).theta
        return jnp.sum(jnp.where(jnp.isfinite(th), th, 0.0) ** 2)

    g_t, g_l = jax.grad(loss, argnums=(0, 1))(T, L0)
    rng = np.random.default_rng(0)
    h = 1e-6
    for _ in range(3):
        d = rng.normal(size=T.shape)
        d[2] = 0.0  # the unreachable lane has no answer and a zero gradient
        fd = (loss(T + h * d, L0) - loss(T - h * d, L0)) / (2 * h)
        assert float(jnp.sum(g_t * d)) == pytest.approx(float(fd), rel=1e-5, abs=1e-8)
    e = np.array([0.0, 1.0, 0.0])
    fd = (loss(T, L0 + h * e) - loss(T, L0 - h * e)) / (2 * h)
    assert float(g_l @ e) == pytest.approx(float(fd), rel=1e-5, abs=1e-8)
    np.testing.assert_array_equal(np.asarray(g_t[2]), 0.0)


def test_select_postures_under_jit_and_grad(robot, small_table):
    eager = rj.select_postures(T, 0.03, robot=robot, table=small_table)
    f = jax.jit(lambda t: rj.select_postures(t, 0.03, robot=robot, table=small_table))
    got = f(T)
    np.testing.assert_array_equal(np.asarray(got.status), np.asarray(eager.status))
    for name in ("theta", "q_arm", "mm"):
        np.testing.assert_allclose(np.asarray(getattr(got, name)), np.asarray(getattr(eager, name)), atol=1e-10)
    g = jax.grad(lambda t: jnp.nansum(f(t).theta))(T)
    assert np.all(np.isfinite(np.asarray(g))) and np.all(np.asarray(g[2]) == 0.0)
    assert np.any(np.asarray(g[0]) != 0.0)


def test_select_postures_under_vmap_equals_each_batch(robot, small_table):
    """A user's ``jax.vmap`` over whole batches: the pool's skipped steps become selects, and every batch's
    answers are still its own eager call's (two batches of three lanes, one of them reversed)."""
    batches = np.stack([T, T[::-1]])
    got = jax.vmap(lambda t: rj.select_postures(t, 0.03, robot=robot, table=small_table))(jnp.asarray(batches))
    for k in range(2):
        eager = rj.select_postures(batches[k], 0.03, robot=robot, table=small_table)
        np.testing.assert_array_equal(np.asarray(got.status[k]), np.asarray(eager.status))
        for name in ("theta", "q_arm", "mm"):
            np.testing.assert_allclose(np.asarray(getattr(got, name)[k]), np.asarray(getattr(eager, name)), atol=1e-10)
    assert np.any(rj.Status.is_ok(np.asarray(got.status)))  # answers, not only failures


@pytest.mark.slow
def test_select_postures_refine_failed_under_jit_vmap_and_grad(robot, small_table):
    """``refine="failed"`` under a user's ``jit`` refines a pool of the lanes the two stages miss on the device;
    eagerly on the CPU they are compacted on the host. The answers are the same, lane for lane, under ``jit`` and
    under a ``vmap`` over whole batches, and the gradient is finite (zero in a non-finite lane). Two LM
    iterations leave most lanes MAX_ITER, so the refinement answers them (REFINED): the pool does the work."""
    import oracle_full as O  # tests/ is on sys.path (pytest's rootdir-relative import)

    T = O.box_targets(8, np.random.default_rng(3))
    T[5] = np.nan
    opt = rj.SolverOptions(max_iter=2)

    def query(t):
        return rj.select_postures(t, 0.04, robot=robot, table=small_table, refine="failed", options=opt)

    eager = query(T)
    assert np.sum(np.asarray(eager.status) == rj.Status.REFINED) >= 4, eager.summary()
    batches = np.stack([T, T[::-1]])
    got = [jax.jit(query)(jnp.asarray(T))] + [jax.tree_util.tree_map(lambda v, k=k: v[k], jax.vmap(query)(batches))
                                              for k in range(2)]  # fmt: skip
    refs = [eager, eager, query(T[::-1])]
    for g, ref in zip(got, refs):
        np.testing.assert_array_equal(np.asarray(g.status), np.asarray(ref.status))
        for name in ("theta", "q_arm", "mm"):
            np.testing.assert_allclose(np.asarray(getattr(g, name)), np.asarray(getattr(ref, name)), atol=1e-9)
    grad = jax.grad(lambda t: jnp.nansum(query(t).theta))(jnp.asarray(T))
    assert np.all(np.isfinite(np.asarray(grad))) and np.all(np.asarray(grad[5]) == 0.0)
    assert np.any(np.asarray(grad) != 0.0)
