"""The one place reach_jax imports ``mujoco.mjx``, and the one ``jit`` of its batched MJX programs.

``from mujoco import mjx`` prints "Failed to import warp" / "Failed to import
mujoco_warp" on stdout when the optional Warp backend is absent. Those lines
would break every ``--json`` command's output, so the import runs here with
stdout redirected (the messages are kept at DEBUG level of the ``reach_jax``
logger). Every module asks :func:`mjx` instead of importing it.

Batched MJX programs are compiled by :func:`jit`, which lowers their Cholesky factorisations and
triangular solves inline on the CPU instead of to LAPACK. jaxlib 0.10's batched LAPACK kernels (``potrf``,
``trsm`` and the others) split a
large batch into chunks on XLA's intra-op thread pool and block the calling worker until the chunks are
done. Each MJX step factors two matrices independently (the mass matrix in ``factor_m`` and the implicit
integrator's, plus the Newton solver's Hessian), XLA runs such independent calls on two pool workers at
once, and on a machine with two cores both workers then wait for chunks that no free worker is left to
run: the process hangs in ``block_until_ready`` with every thread in a futex wait (issue 20; a 64-lane
removal rollout hung on the 2-core CPU, a 1-lane one did not, and a 15-line program with two independent
vmapped 35×35 Cholesky factorisations in a loop hung at 64 lanes but not at 32).
"""

from __future__ import annotations

import contextlib
import contextvars
import functools
import io
import logging

import jax
import jax.numpy as jnp
from jax import lax


@functools.cache
def mjx():
    """The ``mujoco.mjx`` module, imported once with its stdout chatter moved off stdout."""
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        from mujoco import mjx as module
    if buf.getvalue().strip():
        logging.getLogger("reach_jax").debug("mujoco.mjx import said: %s", buf.getvalue().strip())
    return module


def cholesky(a):
    """Lower Cholesky factor of a (..., n, n) symmetric positive definite batch (only its lower triangle
    is read), column by column (left-looking, a ``fori_loop`` over the n columns, each a batched
    matrix-vector product): plain XLA arithmetic, no LAPACK call. A matrix that is not positive definite
    gives all NaN, as ``jnp.linalg.cholesky`` does on the CPU."""
    n = a.shape[-1]
    row = jnp.arange(n)

    def column(j, L):
        lj = lax.dynamic_index_in_dim(L, j, axis=-2, keepdims=False)  # (..., n): row j of L (its first j set)
        v = lax.dynamic_index_in_dim(a, j, axis=-1, keepdims=False) - jnp.einsum("...ik,...k->...i", L, lj)
        d = jnp.sqrt(lax.dynamic_index_in_dim(v, j, axis=-1, keepdims=True))
        c = jnp.where(row >= j, v / d, jnp.zeros((), a.dtype))
        return lax.dynamic_update_index_in_dim(L, c[..., :, None], j, axis=-1)

    L = lax.fori_loop(0, n, column, jnp.zeros_like(a))
    ok = jnp.all(jnp.isfinite(jnp.diagonal(L, axis1=-2, axis2=-1)), axis=-1)
    return jnp.where(ok[..., None, None], L, jnp.full((), jnp.nan, a.dtype))


_INLINE = contextvars.ContextVar("reach_jax_inline_lapack", default=False)


@functools.cache
def _install_rules() -> bool:
    """Register, once, CPU lowerings of ``cholesky_p`` and ``triangular_solve_p`` that are inline inside
    :func:`inline_lapack` (:func:`cholesky`; XLA's own triangular solve) and jaxlib's LAPACK rules everywhere
    else (a user's own programs are untouched). False, and nothing registered, where this JAX keeps its
    rules elsewhere."""
    from jax.interpreters import mlir
    from jax.lax import linalg as lax_linalg

    rule_of = lambda entry: getattr(entry, "rule", entry)  # noqa: E731  (a LoweringRuleEntry in JAX 0.10)
    try:
        from jax._src.interpreters.mlir import _lowerings, _platform_specific_lowerings

        cpu = _platform_specific_lowerings["cpu"]
        chol, tri = lax_linalg.cholesky_p, lax_linalg.triangular_solve_p
        rules = {
            chol: (rule_of(cpu[chol]), mlir.lower_fun(lambda a, **_: cholesky(a), multiple_results=False)),
            tri: (rule_of(cpu[tri]), rule_of(_lowerings[tri])),
        }
    except (ImportError, KeyError, AttributeError):
        logging.getLogger("reach_jax").warning("cannot lower MJX's factorisations inline with this JAX: left to LAPACK")
        return False

    def dispatch(lapack_rule, inline_rule):
        return lambda ctx, *args, **params: (inline_rule if _INLINE.get() else lapack_rule)(ctx, *args, **params)

    for prim, (lapack_rule, inline_rule) in rules.items():
        mlir.register_lowering(prim, dispatch(lapack_rule, inline_rule), platform="cpu")
    return True


@contextlib.contextmanager
def inline_lapack():
    """Programs lowered inside this context factor with :func:`cholesky` and solve triangular systems with
    XLA's own triangular solve on the CPU, not with jaxlib's LAPACK kernels (see the module's note)."""
    _install_rules()
    token = _INLINE.set(True)
    try:
        yield
    finally:
        _INLINE.reset(token)


class _Jitted:
    """A ``jax.jit`` function whose lowering (on its first call, or by ``.lower``) runs in :func:`inline_lapack`."""

    def __init__(self, fun, **jit_kwargs):
        # jit of a wrapper of its own: JAX caches a lowering by the traced program, so the same function
        # under a plain jax.jit elsewhere must not share (or hand over) this one's inline lowering
        self._jitted = jax.jit(functools.wraps(fun)(lambda *a, **k: fun(*a, **k)), **jit_kwargs)
        functools.update_wrapper(self, fun)

    def __call__(self, *args, **kwargs):
        with inline_lapack():
            return self._jitted(*args, **kwargs)

    def lower(self, *args, **kwargs):
        with inline_lapack():
            return self._jitted.lower(*args, **kwargs)


def jit(fun=None, **jit_kwargs):
    """``jax.jit`` for batched MJX programs (their factorisations and triangular solves inline on the CPU); usable as
    ``jit(f, static_argnames=...)`` or as a decorator ``@functools.partial(jit, static_argnames=...)``."""
    if fun is None:
        return functools.partial(jit, **jit_kwargs)
    return _Jitted(fun, **jit_kwargs)
