"""Closed-form small dense linear algebra, unrolled at trace time.

Under ``jax.vmap`` a ``jnp.linalg.solve`` of a 4×4 system becomes a batched
LAPACK call that, on CPU, loops over lanes; these unrolled versions become
plain elementwise arithmetic that XLA fuses with the surrounding code
(``reach-jax bench posture`` times the solver against a naive jit(vmap) with
``jnp.linalg.solve``). Sizes are static.

Lessons from profiling the LM loop on CPU, where XLA emits one fusion per
output and recomputes every shared producer inside each consumer fusion
(the loop body had ~5,700 elementwise ops for ~400 of arithmetic):

* XLA's ``sin``/``cos`` cost about 20 cycles an element: :func:`sincos`
  below is plain multiply-adds, ~8× faster.
* Division is the one cheap op XLA never duplicates into consumers, so
  :func:`keep` (``x / one`` with a runtime ``one`` = 1, exact in IEEE
  arithmetic) marks the values worth computing once: the sines and cosines
  and the normal equations. ``lax.optimization_barrier`` is dropped by the
  CPU compiler before fusion, and stack-and-reduce tricks cost more than they
  saved. The figures are in benchmarks/RESULTS.md.

Matrices are nested Python lists of scalars (``M[i][j]``), where each scalar
may itself be a batch array (that is how the batched code uses them), or a
single (n, n) array. A stacked (B, n, n) array is *not* a batch of matrices
here: use ``jax.vmap`` or nested lists.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np


def ldl(a, floor: float = 0.0, keep=None):
    """LDLᵀ of a symmetric positive (semi-)definite n×n matrix, unrolled.

    Args:
        a: n×n nested list (or array) of scalars; only the lower triangle is read.
        floor: pivots below ``floor`` are replaced by ``floor`` (keeps the
            factorisation and its gradient finite at singular matrices).
        keep: optional function applied to every pivot and entry of L as it is
            computed (e.g. the table's materialisation, so XLA computes each once).

    Returns:
        ``(L, d)``: unit lower-triangular L as nested lists and the pivots d.
    """
    if getattr(a, "ndim", 2) != 2:
        raise ValueError(f"ldl: expected one (n, n) matrix or nested lists, got an array of shape {a.shape}")
    n = len(a)
    L = [[None] * n for _ in range(n)]
    d = [None] * n
    for j in range(n):
        dj = a[j][j]
        for k in range(j):
            dj = dj - L[j][k] * L[j][k] * d[k]
        if floor > 0.0:
            dj = jnp.maximum(dj, floor)
        d[j] = dj = dj if keep is None else keep(dj)
        inv = 1.0 / dj  # one division per pivot; XLA keeps divisions as fusion roots
        L[j][j] = 1.0
        for i in range(j + 1, n):
            v = a[i][j]
            for k in range(j):
                v = v - L[i][k] * L[j][k] * d[k]
            L[i][j] = v * inv if keep is None else keep(v * inv)
    return L, d


def ldl_solve(L, d, b):
    """Solve (L D Lᵀ) x = b for a list b of n scalars; returns a list."""
    n = len(b)
    y = list(b)
    for i in range(n):
        for k in range(i):
            y[i] = y[i] - L[i][k] * y[k]
    z = [y[i] * (1.0 / d[i]) for i in range(n)]
    x = [None] * n
    for i in reversed(range(n)):
        v = z[i]
        for k in range(i + 1, n):
            v = v - L[k][i] * x[k]
        x[i] = v
    return x


def spd_solve(a, b):
    """Solve a x = b for symmetric positive definite a (n×n lists), b (n list)."""
    L, d = ldl(a)
    return ldl_solve(L, d, b)


def spd_det(a, floor: float = 0.0):
    """det(a) of a symmetric PSD n×n matrix as the product of LDLᵀ pivots (floored)."""
    _, d = ldl(a, floor)
    out = d[0]
    for v in d[1:]:
        out = out * v
    return out


def gram(rows):
    """A Aᵀ for A given as a list of m rows (each an array of length n): m×m lists."""
    m = len(rows)
    g = [[None] * m for _ in range(m)]
    for i in range(m):
        for j in range(i + 1):
            g[i][j] = jnp.sum(rows[i] * rows[j], axis=-1)
            g[j][i] = g[i][j]
    return g


# Taylor coefficients of sin and cos on [-π/2, π/2]; the truncation error of the
# last kept term is below float32 (resp. float64) rounding there.
_SIN32 = (1.0, -1 / 6, 1 / 120, -1 / 5040, 1 / 362880, -1 / 39916800)
_COS32 = (1.0, -1 / 2, 1 / 24, -1 / 720, 1 / 40320, -1 / 3628800, 1 / 479001600)
_SIN64 = tuple((-1) ** k / float(__import__("math").factorial(2 * k + 1)) for k in range(11))
_COS64 = tuple((-1) ** k / float(__import__("math").factorial(2 * k)) for k in range(12))


def keep(values, one):
    """``[v / one for v in values]``: the same numbers, each computed once (see the module docstring).

    ``one`` must be a runtime value equal to 1 (e.g. ``w / w`` for a
    validated positive w), so the compiler cannot fold the division away.
    """
    return [v / one for v in values]


def one_like(x):
    """A runtime 1 of ``x``'s shape and dtype for :func:`keep` (NaN where ``x`` is NaN).

    The 1 must have the kept values' full shape: XLA rewrites a division by a broadcast
    into a multiplication by its reciprocal, and duplicates that again (in the swivel
    search a loop-invariant ``one`` kept nothing, and ``one_like`` of the swivel angle
    ran it 1.6× faster).
    """
    x = jnp.asarray(x)
    return jnp.where(x == x, jnp.ones_like(x), jnp.full_like(x, jnp.nan))


def _horner(x2, coeffs):
    out = coeffs[-1]
    for c in reversed(coeffs[:-1]):
        out = c + x2 * out
    return out


def sincos(x):
    """(sin x, cos x) by range reduction to [-π/2, π/2] and a polynomial.

    XLA's CPU ``sin``/``cos`` cost about 20 cycles an element; this form is
    plain multiply-adds that vectorise, about 8× faster in the LM loop
    (benchmarks/RESULTS.md). Error (tested against NumPy): ≤ 1e-6 in
    float32 and ≤ 1e-14 in float64 for |x| ≤ 100 (Cody–Waite reduction with
    2π split in two parts). Differentiable; its derivative is the
    polynomial's, equally accurate.
    """
    import math

    x = jnp.asarray(x)
    wide = jnp.finfo(x.dtype).bits > 32
    two_pi = 2.0 * math.pi
    hi_part = float(np.float32(two_pi))  # exactly representable in float32 ...
    lo_part = two_pi - hi_part  # ... and the rest
    n = jnp.round(x * (1.0 / two_pi))
    r = (x - n * hi_part) - n * lo_part  # in [-π, π]
    # Fold into [-π/2, π/2]: sin(π − r) = sin r, cos(π − r) = −cos r.
    hi = r > 0.5 * math.pi
    lo = r < -0.5 * math.pi
    y = jnp.where(hi, math.pi - r, jnp.where(lo, -math.pi - r, r))
    sign_c = jnp.where(hi | lo, -1.0, 1.0)
    y2 = y * y
    s = y * _horner(y2, _SIN64 if wide else _SIN32)
    c = _horner(y2, _COS64 if wide else _COS32)
    return s, sign_c * c


# atan(t)/t as a polynomial in t² on |t| ≤ tan(π/8): least-squares fits on Chebyshev nodes (degree 5 and 11),
# max error of t·P(t²) against NumPy's arctan 2.9e-8 (float32 arithmetic) and 5.6e-17 (float64)
_ATAN32 = (0.9999999993927113, -0.33333307499233605, 0.1999821094385487, -0.14239984292812527, 0.10572819134093807,
           -0.060332444740451956)  # fmt: skip
_ATAN64 = (1.0, -0.33333333333329457, 0.19999999999421336, -0.14285714244047665, 0.11111109389543648,
           -0.09090864509063809, 0.07691546687372686, -0.0665787340500907, 0.05812995118851048,
           -0.04892668074403553, 0.03454483698604434, -0.01423004960903117)  # fmt: skip


def atan2(y, x):
    """atan2(y, x) in [−π, π] by reduction to |t| ≤ tan(π/8) and a polynomial.

    XLA's CPU ``atan2`` is not vectorised (about 10 ns an element on the project's
    CPU, a third of the swivel search's time); this form is a division and
    multiply-adds. Error (tested against NumPy): ≤ 3e-7 rad in float32, ≤ 1e-15 in
    float64. The sign of a zero is not read (IEEE's atan2(−0, −1) = −π is π here, the
    same angle; signbit tests cost 20 % of the swivel search), and subnormals are
    flushed to zero as XLA's CPU does. NaN in, NaN out. Differentiable away from
    the origin.
    """
    import math

    y, x = jnp.asarray(y), jnp.asarray(x)
    wide = jnp.finfo(jnp.result_type(y, x)).bits > 32
    ax, ay = jnp.abs(x), jnp.abs(y)
    hi, lo = jnp.maximum(ax, ay), jnp.minimum(ax, ay)
    a = lo / jnp.where(hi > 0, hi, 1.0)  # in [0, 1]
    far = a > math.tan(math.pi / 8)
    t = jnp.where(far, (a - 1.0) / (a + 1.0), a)  # atan a = π/4 + atan((a − 1)/(a + 1))
    r = t * _horner(t * t, _ATAN64 if wide else _ATAN32) + jnp.where(far, math.pi / 4, 0.0)
    r = jnp.where(ay > ax, math.pi / 2 - r, r)
    r = jnp.where(x < 0, math.pi - r, r)
    return jnp.where(y < 0, -r, r)


def full_precision(fn):
    """Trace ``fn`` with every matmul at full float32 precision (``jax.default_matmul_precision("highest")``).

    On GPUs, JAX's default float32 matmul may run as TF32 or bf16 passes (about
    3 significant digits), which the arm IK's convergence test (1e-4 m) and the
    reach table cannot tolerate: on an H100, ``select_postures`` validated 51 %
    of 1,000 targets where the CPU validated 84 %. A matmul traced inside
    ``fn`` records the precision in its equation, so the setting holds under any
    outer ``jit``/``vmap``/``grad``. CPUs compute float32 matmuls in full anyway.
    """

    @functools.wraps(fn)
    def wrapped(*args, **kwargs):
        with jax.default_matmul_precision("highest"):
            return fn(*args, **kwargs)

    return wrapped
