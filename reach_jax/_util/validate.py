"""Eager checks at the Python boundary: shapes, dtypes, names, parameter ranges.

Everything here runs before tracing and raises a :class:`ReachJaxError`
subclass with a one-line message; nothing here runs under jit.

Inputs that are already ``jax.Array`` objects stay where they are: their checks run
on their device and only a boolean comes back, so a GPU batch is not copied to the
host and back; broadcast defaults travel as one row (:func:`to_jax`): host-side checks
cost a large batch more than its jitted core (figures: benchmarks/RESULTS.md, "Why the defaults").
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from reach_jax.errors import DtypeError, InvalidParameterError, ShapeError


def float_dtype(*arrays) -> np.dtype:
    """float64 if any input is float64 (x64 must be enabled), else float32."""
    wide = any(_dtype(a) == np.float64 for a in arrays if a is not None and not np.isscalar(a))
    if wide and not jax.config.jax_enable_x64:
        return np.dtype(np.float32)
    return np.dtype(np.float64 if wide else np.float32)


def _dtype(a) -> np.dtype:
    return np.dtype(a.dtype) if isinstance(a, (jax.Array, np.ndarray)) else np.asarray(a).dtype


def _xp(a):
    """jax.numpy for a ``jax.Array`` (stays on its device), NumPy otherwise."""
    return jnp if isinstance(a, jax.Array) else np


def as_real(x, name: str):
    """``x`` as an array of a real number dtype (a ``jax.Array`` stays one); raise DtypeError otherwise."""
    try:
        a = x if isinstance(x, jax.Array) else np.asarray(x)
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
        return _xp(a).broadcast_to(a, want)
    except ValueError:
        shapes = "() or (N,)" if width is None else f"({width},) or (N, {width})"
        raise ShapeError(f"{name}: expected shape {shapes} with N = {n}, got {a.shape}") from None


def traced(*xs) -> bool:
    """Whether any leaf of ``xs`` is a tracer: the call runs inside a user's ``jit``/``vmap``/``grad``.

    Value checks need concrete numbers, so under tracing only shapes and dtypes are checked; a bad
    value then shows as the lane's status (NaN input → ``NONFINITE_INPUT``), never as an exception.
    """
    return any(isinstance(x, jax.core.Tracer) for x in jax.tree.leaves(xs))


def positive(a, name: str) -> None:
    """Raise InvalidParameterError if a finite entry of ``a`` is ≤ 0 (non-finite entries become a status)."""
    _refuse(a, name, lambda x: x <= 0, "> 0")


def nonnegative(a, name: str) -> None:
    """Raise InvalidParameterError if a finite entry of ``a`` is < 0."""
    _refuse(a, name, lambda x: x < 0, "≥ 0")


def _refuse(a, name: str, bad_if, want: str) -> None:
    """Raise if ``bad_if`` holds for a finite entry of ``a``; a ``jax.Array`` is checked on its device."""
    if traced(a):
        return
    xp = _xp(a)
    a = a if xp is jnp else np.asarray(a)
    bad = xp.isfinite(a) & bad_if(a)
    if bool(xp.any(bad)):
        raise InvalidParameterError(f"{name}: must be {want}, got {_num(np.asarray(a)[np.asarray(bad)].ravel()[0])}")


def _num(x) -> str:
    """A number for a message: ``-0.04``, not ``np.float64(-0.04)``."""
    x = np.asarray(x).item()
    return f"{x:g}" if isinstance(x, float) else repr(x)


def in_range(owner: str, name: str, value, low=None, high=None, *, low_open=False, integer=False) -> None:
    """Raise InvalidParameterError unless ``value`` is a finite number in [low, high] ((low, high] if ``low_open``).

    For the scalar fields of options dataclasses (``SolverOptions.max_iter`` …): the message names
    the field and its valid range.
    """
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
    ok = ok and bool(np.isfinite(value)) and (not integer or float(value) == int(value))
    if ok and low is not None:
        ok = value > low if low_open else value >= low
    if ok and high is not None:
        ok = value <= high
    if not ok:
        lo = "" if low is None else f"{'>' if low_open else '≥'} {low:g}"
        hi = "" if high is None else f"≤ {high:g}"
        want = " and ".join(x for x in (lo, hi) if x) or "finite"
        kind = "an integer" if integer else "a number"
        raise InvalidParameterError(f"{owner}.{name} must be {kind} {want}, got {value!r}")


def within_bounds(a, low, high, name: str, labels, slack: float = 1e-6) -> None:
    """Raise InvalidParameterError if a finite (..., k) entry of ``a`` lies outside [low, high] (k,) by > ``slack``."""
    if traced(a, low, high):
        return
    xp = _xp(a)
    a = a if xp is jnp else np.asarray(a)
    low, high = np.asarray(low, np.float64), np.asarray(high, np.float64)
    bad = xp.isfinite(a) & ((a < low - slack) | (a > high + slack))
    if bool(xp.any(bad)):
        k = int(np.nonzero(np.any(np.asarray(bad).reshape(-1, low.size), axis=0))[0][0])
        v = np.asarray(a).reshape(-1, low.size)[np.asarray(bad).reshape(-1, low.size)[:, k], k][0]
        raise InvalidParameterError(
            f"{name}: {labels[k]} = {_num(v)} lies outside the robot's bounds [{low[k]:g}, {high[k]:g}]"
        )


def to_jax(a, dtype) -> jax.Array:
    """``a`` as a ``jax.Array`` of ``dtype`` (a ``jax.Array`` is cast where it is, not copied through the host)."""
    if isinstance(a, jax.Array):
        return a.astype(dtype)
    a = np.asarray(a)
    if a.size and 0 in a.strides:  # a broadcast default (theta0, weights, payload): send one copy, broadcast there
        src = a[tuple(slice(0, 1) if st == 0 else slice(None) for st in a.strides)]
        return jnp.broadcast_to(jnp.asarray(np.ascontiguousarray(src), dtype), a.shape)
    return jnp.asarray(np.ascontiguousarray(a), dtype)
