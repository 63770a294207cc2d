"""``reach_jax._util.mjx.jit``: batched MJX programs factor without LAPACK on the CPU, so that they cannot hang.

jaxlib 0.10's batched LAPACK kernels wait on XLA's own thread pool for the chunks of a large batch; two
such calls at once on a 2-core machine left no worker to run them, and the G1's 64-lane removal rollout
hung (issue 20). The program below is that hang in miniature: two independent vmapped 35×35 Cholesky
factorisations in a loop, as in an MJX step (mass matrix and implicit integrator).
"""

import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from reach_jax._util import mjx as _mjx


def _spd(rng, batch, n, dtype=np.float64):
    a = rng.standard_normal((*batch, n, n))
    return (a @ np.swapaxes(a, -1, -2) + n * np.eye(n)).astype(dtype)


@settings(max_examples=25, deadline=None)
@given(n=st.integers(1, 40), b=st.integers(1, 5), seed=st.integers(0, 2**31 - 1))
def test_cholesky_matches_numpy(n, b, seed):
    """Against NumPy's LAPACK, float64, on random SPD batches; the upper triangle is never read."""
    a = _spd(np.random.default_rng(seed), (b,), n)
    noisy_upper = a + np.triu(np.full((n, n), 7.0), 1)  # only the lower triangle counts, as for LAPACK
    got = np.asarray(_mjx.cholesky(jnp.asarray(noisy_upper)))
    np.testing.assert_allclose(got, np.linalg.cholesky(a), rtol=1e-10, atol=1e-10)


def test_cholesky_not_positive_definite_is_nan_and_lanes_stay_apart():
    rng = np.random.default_rng(1)
    a = _spd(rng, (3,), 6)
    a[1] = -a[1]  # one bad lane
    L = np.asarray(_mjx.cholesky(jnp.asarray(a)))
    assert np.isnan(L[1]).all()
    np.testing.assert_allclose(L[[0, 2]], np.linalg.cholesky(a[[0, 2]]), rtol=1e-10)


_PROGRAM = """
import jax
import jax.numpy as jnp


def two_factorisations(xs):
    def body(i, xs):
        out = []
        for x in xs:
            x = jnp.sin(x) * 0.1 + x @ jnp.swapaxes(x, 1, 2) * 1e-3
            L = jnp.linalg.cholesky(x @ jnp.swapaxes(x, 1, 2) + 35.0 * jnp.eye(35, dtype=x.dtype))
            out.append(x + 1e-3 * L)
        return tuple(out)

    return jax.lax.fori_loop(0, 20, body, xs)
"""
_space: dict = {}
exec(_PROGRAM, _space)
_two_factorisations = _space["two_factorisations"]


def test_mjx_jit_lowers_no_lapack_call_and_plain_jit_is_untouched():
    """Inside ``_mjx.jit`` the CPU program has no LAPACK potrf; a user's own ``jax.jit`` keeps it, and the
    two give the same factors."""
    if jax.default_backend() != "cpu":
        pytest.skip("the inline lowering is for the CPU")
    xs = tuple(jnp.asarray(_spd(np.random.default_rng(k), (4,), 35)) for k in range(2))
    ours = _mjx.jit(_two_factorisations)
    plain = jax.jit(_two_factorisations)
    assert "potrf" not in ours.lower(xs).as_text()
    assert "potrf" in plain.lower(xs).as_text()  # JAX's caches of the same program do not leak either way
    other = exec(_PROGRAM, space := {}) or space["two_factorisations"]  # a fresh function: plain first
    assert "potrf" in jax.jit(other).lower(xs).as_text()
    assert "potrf" not in _mjx.jit(other).lower(xs).as_text()
    for a, b in zip(ours(xs), plain(xs), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-9, atol=1e-12)


@pytest.mark.slow
def test_two_batched_factorisations_at_64_lanes_complete():
    """The miniature of the removal hang, in a subprocess with a timeout (a hang fails, it does not stall CI)."""
    code = _PROGRAM + textwrap.dedent(
        """
        from reach_jax._util import mjx as _mjx

        k = jax.random.normal(jax.random.key(0), (64, 35, 35), jnp.float32)
        out = jax.block_until_ready(_mjx.jit(two_factorisations)((k, 2.0 * k)))
        assert all(bool(jnp.isfinite(o).all()) for o in out)
        print("completed")
        """
    )
    try:
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=240)
    except subprocess.TimeoutExpired:
        pytest.fail("the 64-lane program with two batched Cholesky factorisations hung (LAPACK thread-pool wait)")
    assert out.returncode == 0 and "completed" in out.stdout, out.stderr[-2000:]
