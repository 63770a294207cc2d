"""reach_jax._util.linalg (unrolled LDLᵀ, SPD solve/det, Gram matrix, polynomial sincos) against NumPy.

The functions take nested Python lists of scalars (``M[i][j]``); the jitted wrappers below
turn an (n, n) array into such lists inside the trace, as the solver's hot loop does.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from reach_jax._util import linalg

_TOL = 1e-12  # float64, relative (well-conditioned SPD matrices, cond ≲ 50)
_TOL32 = 1e-4  # float32, relative
_SIN_TOL64 = 1e-14  # max |sincos − (sin, cos)| in float64
_SIN_TOL32 = 1e-6  # max |sincos − (sin, cos)| in float32
_DSIN_TOL32 = 1.5e-6  # derivative in float32: the sin polynomial's derivative drops its last term
_SETTINGS = settings(max_examples=30, deadline=None)


def _lists(A):
    n = A.shape[-1]
    return [[A[..., i, j] for j in range(n)] for i in range(n)]


@jax.jit
def _ldl(A):
    L, d = linalg.ldl(_lists(A))
    n = len(d)
    zero = jnp.zeros_like(d[0])
    return jnp.stack([jnp.stack([L[i][j] if j <= i else zero for j in range(n)]) for i in range(n)]), jnp.stack(d)


@jax.jit
def _solves(A, b):
    n = A.shape[-1]
    L, d = linalg.ldl(_lists(A))
    x_ldl = linalg.ldl_solve(L, d, [b[i] for i in range(n)])
    x_spd = linalg.spd_solve(_lists(A), [b[i] for i in range(n)])
    return jnp.stack(x_ldl), jnp.stack(x_spd)


_spd_det = jax.jit(lambda A, floor=0.0: linalg.spd_det(_lists(A), floor), static_argnums=1)
_sincos = jax.jit(lambda x: jnp.stack(linalg.sincos(x)))
_dsincos = jax.jit(jax.vmap(lambda x: jnp.stack(jax.jacfwd(linalg.sincos)(x))))  # (d sin, d cos)


def _random_spd(n, seed, dtype=np.float64):
    rng = np.random.default_rng(seed)
    B = rng.normal(size=(n, n))
    scale = 10.0 ** rng.uniform(-2, 2)
    return ((B @ B.T + n * np.eye(n)) * scale).astype(dtype)


_size = st.integers(3, 6)
_seed = st.integers(0, 2**32 - 1)


# ----------------------------------------------------------------------------- LDLᵀ, solve, det


@_SETTINGS
@given(n=_size, seed=_seed)
def test_ldl_matches_cholesky(n, seed):
    A = _random_spd(n, seed)
    L, d = (np.asarray(x) for x in _ldl(jnp.asarray(A)))
    np.testing.assert_allclose(L @ np.diag(d) @ L.T, A, rtol=0, atol=_TOL * np.abs(A).max())
    np.testing.assert_array_equal(np.diag(L), np.ones(n))
    C = np.linalg.cholesky(A)  # A = C Cᵀ = (C / diag C) diag(C)² (C / diag C)ᵀ
    np.testing.assert_allclose(d, np.diag(C) ** 2, rtol=_TOL)
    np.testing.assert_allclose(L, C / np.diag(C), rtol=0, atol=_TOL)


@_SETTINGS
@given(n=_size, seed=_seed)
def test_spd_solve_and_ldl_solve_match_numpy(n, seed):
    A = _random_spd(n, seed)
    b = np.random.default_rng(seed + 1).normal(size=n)
    want = np.linalg.solve(A, b)
    x_ldl, x_spd = (np.asarray(x) for x in _solves(jnp.asarray(A), jnp.asarray(b)))
    np.testing.assert_allclose(x_ldl, want, rtol=0, atol=_TOL * np.abs(want).max())
    np.testing.assert_allclose(x_spd, want, rtol=0, atol=_TOL * np.abs(want).max())


@_SETTINGS
@given(n=_size, seed=_seed)
def test_spd_det_matches_numpy(n, seed):
    A = _random_spd(n, seed)
    np.testing.assert_allclose(float(_spd_det(jnp.asarray(A))), np.linalg.det(A), rtol=_TOL)


def test_spd_det_floor_keeps_singular_matrices_positive():
    B = np.random.default_rng(0).normal(size=(5, 3))
    A = B @ B.T  # rank 3: two pivots are (rounded) zero
    det = float(_spd_det(jnp.asarray(A), 1e-20))
    assert 0.0 < det < 1e-30
    assert abs(np.linalg.det(A)) < 1e-12


@_SETTINGS
@given(m=_size, n=st.integers(3, 7), seed=_seed)
def test_gram_matches_numpy(m, n, seed):
    rows = np.random.default_rng(seed).normal(size=(m, n))
    G = linalg.gram([jnp.asarray(r) for r in rows])  # eager: one compile per (m, n) would cost seconds
    assert len(G) == m and all(len(row) == m for row in G)
    np.testing.assert_allclose(np.array(G, dtype=np.float64), rows @ rows.T, rtol=0, atol=_TOL * n)


def test_lists_of_batched_scalars_act_lane_by_lane():
    """Each M[i][j] may be an array (B,): the unrolled arithmetic is elementwise over lanes."""
    As = np.stack([_random_spd(4, s) for s in range(5)])
    bs = np.random.default_rng(9).normal(size=(5, 4))
    dets = np.asarray(_spd_det(jnp.asarray(As)))  # _lists picks A[..., i, j]: (5,) per entry
    np.testing.assert_allclose(dets, np.linalg.det(As), rtol=_TOL)
    x_ldl, x_spd = (np.asarray(x) for x in _solves(jnp.asarray(As), jnp.asarray(bs.T)))
    want = np.linalg.solve(As, bs[..., None])[..., 0].T
    np.testing.assert_allclose(x_spd, want, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(x_ldl, want, rtol=1e-10, atol=1e-12)
    looped = [float(_spd_det(jnp.asarray(A))) for A in As]
    np.testing.assert_allclose(np.asarray(jax.vmap(_spd_det)(jnp.asarray(As))), looped, rtol=1e-14)


def test_single_array_input_works():
    A = _random_spd(4, 3)
    assert float(linalg.spd_det(jnp.asarray(A))) == pytest.approx(np.linalg.det(A), rel=_TOL)
    b = np.arange(1.0, 5.0)
    np.testing.assert_allclose(np.stack(linalg.spd_solve(jnp.asarray(A), list(b))), np.linalg.solve(A, b), rtol=1e-10)


def test_stacked_array_input_is_rejected():
    """A (B, n, n) array is not a batch of matrices here; it must raise, never return a wrong answer."""
    As = np.stack([_random_spd(4, s) for s in range(2)])
    with pytest.raises(ValueError, match="one \\(n, n\\) matrix"):
        linalg.spd_det(jnp.asarray(As))


def test_float32_solve_and_det():
    for n in (3, 6):
        A = _random_spd(n, n, np.float32)
        b = np.ones(n, np.float32)
        x_ldl, x_spd = _solves(jnp.asarray(A), jnp.asarray(b))
        det = _spd_det(jnp.asarray(A))
        assert x_spd.dtype == det.dtype == jnp.float32
        A64 = A.astype(np.float64)
        want = np.linalg.solve(A64, b.astype(np.float64))
        np.testing.assert_allclose(np.asarray(x_spd, np.float64), want, rtol=0, atol=_TOL32 * np.abs(want).max())
        np.testing.assert_allclose(np.asarray(x_ldl, np.float64), want, rtol=0, atol=_TOL32 * np.abs(want).max())
        np.testing.assert_allclose(float(det), np.linalg.det(A64), rtol=_TOL32)


# ----------------------------------------------------------------------------- sincos


def _sincos_grid(limit, dtype):
    special = np.array([0.5 * math.pi * k for k in range(-8, 9)])  # ±π/2, ±π, ... and their neighbours
    near = (special[:, None] + np.array([-1e-3, -1e-6, -1e-9, 0.0, 1e-9, 1e-6, 1e-3])).ravel()
    return np.concatenate([np.linspace(-limit, limit, 100_001), near[np.abs(near) <= limit]]).astype(dtype)


def _sincos_error(x):
    s, c = np.asarray(_sincos(jnp.asarray(x)), np.float64)
    x64 = x.astype(np.float64)  # the reference is exact sin/cos of the rounded input
    return max(np.abs(s - np.sin(x64)).max(), np.abs(c - np.cos(x64)).max())


def test_sincos_float64_wide_range():
    x = _sincos_grid(100.0, np.float64)
    assert _sincos(jnp.asarray(x)).dtype == jnp.float64
    assert _sincos_error(x) <= _SIN_TOL64


@_SETTINGS
@given(x=st.floats(-100.0, 100.0, allow_nan=False))
def test_sincos_float64_any_value(x):
    s, c = np.asarray(_sincos(jnp.asarray(x, jnp.float64)))
    assert abs(s - math.sin(x)) <= _SIN_TOL64 and abs(c - math.cos(x)) <= _SIN_TOL64


def test_sincos_float32_moderate_range():
    x = _sincos_grid(10.0, np.float32)
    assert _sincos(jnp.asarray(x)).dtype == jnp.float32
    assert _sincos_error(x) <= _SIN_TOL32


def test_sincos_float32_wide_range():
    assert _sincos_error(_sincos_grid(100.0, np.float32)) <= _SIN_TOL32


@pytest.mark.parametrize("dtype, limit, tol", [(np.float64, 100.0, _SIN_TOL64), (np.float32, 10.0, _DSIN_TOL32)])
def test_sincos_derivative(dtype, limit, tol):
    x = _sincos_grid(limit, dtype)[::10]
    ds, dc = np.asarray(_dsincos(jnp.asarray(x)), np.float64).T
    x64 = x.astype(np.float64)
    assert np.abs(ds - np.cos(x64)).max() <= tol
    assert np.abs(dc + np.sin(x64)).max() <= tol


def test_sincos_python_float_is_float64_accurate():
    s, c = linalg.sincos(1.5)
    assert jnp.asarray(s).dtype == jnp.float64
    assert abs(float(s) - math.sin(1.5)) <= _SIN_TOL64 and abs(float(c) - math.cos(1.5)) <= _SIN_TOL64


_ATAN_TOL = {np.float64: 1e-15, np.float32: 3e-7}  # max |atan2 − NumPy's (float64) arctan2| of the same inputs
_atan2 = jax.jit(linalg.atan2)


def _atan2_inputs(dtype, n=100_000, seed=0):
    rng = np.random.default_rng(seed)
    y, x = (rng.normal(size=n) * 10.0 ** rng.uniform(-6, 6, n) for _ in range(2))
    # every octant boundary and the axes, where the reduction switches branches
    a = np.linspace(-np.pi, np.pi, 17)
    y, x = np.concatenate([y, np.sin(a), [0.0, 1.0, -1.0, 0.0]]), np.concatenate([x, np.cos(a), [1.0, 0.0, 0.0, -1.0]])
    return y.astype(dtype), x.astype(dtype)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_atan2_matches_numpy_in_every_octant(dtype):
    y, x = _atan2_inputs(dtype)
    got = np.asarray(_atan2(jnp.asarray(y), jnp.asarray(x)))
    assert got.dtype == dtype
    want = np.arctan2(y.astype(np.float64), x.astype(np.float64))
    assert np.abs(got.astype(np.float64) - want).max() <= _ATAN_TOL[dtype]


@_SETTINGS
@given(y=st.floats(-1e6, 1e6, allow_subnormal=False), x=st.floats(-1e6, 1e6, allow_subnormal=False))
def test_atan2_float64_any_value(y, x):  # XLA's CPU flushes subnormals to zero: not asked of it
    got = float(_atan2(jnp.asarray(y, jnp.float64), jnp.asarray(x, jnp.float64)))
    d = math.remainder(got - math.atan2(y, x), 2 * math.pi)  # on the cut (y = ±0, x < 0), π and −π are one angle
    assert abs(d) <= _ATAN_TOL[np.float64] * max(1.0, abs(got))


def test_atan2_nan_and_derivative():
    assert np.isnan(float(_atan2(jnp.nan, 1.0))) and np.isnan(float(_atan2(1.0, jnp.nan)))
    y, x = _atan2_inputs(np.float64, n=2000, seed=1)
    y, x = y[np.hypot(y, x) > 1e-3], x[np.hypot(y, x) > 1e-3]
    dy, dx = (np.asarray(d) for d in jax.vmap(jax.grad(linalg.atan2, argnums=(0, 1)))(jnp.asarray(y), jnp.asarray(x)))
    r2 = x * x + y * y  # d atan2 / dy = x / r², d / dx = −y / r²
    assert np.abs(dy - x / r2).max() <= 1e-12 * np.abs(x / r2).max()
    assert np.abs(dx + y / r2).max() <= 1e-12 * np.abs(y / r2).max()


def test_one_like_is_one_of_the_same_shape_nan_where_nan():
    x = jnp.asarray([[1.5, -2.0], [jnp.nan, 0.0]], jnp.float32)
    one = np.asarray(linalg.one_like(x))
    assert one.shape == x.shape and one.dtype == np.float32
    assert one[0, 0] == one[0, 1] == one[1, 1] == 1.0 and np.isnan(one[1, 0])
    assert linalg.keep([x], linalg.one_like(x))[0].shape == x.shape
