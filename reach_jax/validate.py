"""Eager checks at the Python boundary: shapes, dtypes, names, parameter ranges.

Everything here runs before tracing and raises a :class:`ReachJaxError`
subclass with a one-line message; nothing here runs under jit.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from reach_jax.errors import DtypeError, InvalidParameterError, ShapeError


def float_dtype(*arrays) -> np.dtype:
    """float64 if any input is float64 (x64 must be enabled), else float32."""
    wide = any(np.asarray(a).dtype == np.float64 for a in arrays if a is not None and not np.isscalar(a))
    if wide and not jax.config.jax_enable_x64:
        return np.dtype(np.float32)
    return np.dtype(np.float64 if wide else np.float32)


def as_real(x, name: str) -> np.ndarray:
    """``x`` as a NumPy array of a real number dtype; raise DtypeError otherwise."""
    try:
        a = np.asarray(x)
    except Exception as e:  # ragged lists and the like
        raise ShapeError(f"{name}: cannot be read as an array ({e})") from None
    if a.dtype == np.bool_ or not (np.issubdtype(a.dtype, np.integer) or np.issubdtype(a.dtype, np.floating)):
        raise DtypeError(f"{name}: expected real numbers, got dtype {a.dtype}")
    return a


def points(x, name: str = "targets") -> np.ndarray:
    """(N, 3) points; a single (3,) point becomes (1, 3)."""
    a = as_real(x, name)
    if a.ndim == 1:
        a = a[None, :]
    if a.ndim != 2 or a.shape[-1] != 3:
        raise ShapeError(f"{name}: expected shape (N, 3) or (3,), got {a.shape}")
    if a.shape[0] == 0:
        raise ShapeError(f"{name}: empty batch")
    return a


def per_lane(x, n: int, name: str, width: int | None = None, default=None) -> np.ndarray:
    """Broadcast a scalar / (width,) / (N,) / (N, width) argument to one value per lane."""
    if x is None:
        x = default
    a = as_real(x, name)
    want = (n,) if width is None else (n, width)
    try:
        return np.broadcast_to(a, want)
    except ValueError:
        shapes = "() or (N,)" if width is None else f"({width},) or (N, {width})"
        raise ShapeError(f"{name}: expected shape {shapes} with N = {n}, got {a.shape}") from None


def positive(a: np.ndarray, name: str) -> None:
    """Raise InvalidParameterError if a finite entry of ``a`` is ≤ 0 (non-finite entries become a status)."""
    a = np.asarray(a)
    bad = np.isfinite(a) & (a <= 0)
    if np.any(bad):
        raise InvalidParameterError(f"{name}: must be > 0, got {a[bad].ravel()[0]!r}")


def nonnegative(a: np.ndarray, name: str) -> None:
    """Raise InvalidParameterError if a finite entry of ``a`` is < 0."""
    a = np.asarray(a)
    bad = np.isfinite(a) & (a < 0)
    if np.any(bad):
        raise InvalidParameterError(f"{name}: must be ≥ 0, got {a[bad].ravel()[0]!r}")


def to_jax(a: np.ndarray, dtype) -> jax.Array:
    return jnp.asarray(np.ascontiguousarray(a), dtype)
