"""Closed-form arm IK of a spherical–revolute–spherical (S-R-S) 7-DOF arm, searched along the swivel angle.

DRC-Hubo's arm (:func:`reach_jax.robot.drc_hubo`) has a spherical shoulder (joints 1–3: intersecting,
mutually orthogonal axes), an elbow (joint 4) between two links that may be offset from its axis, and a
spherical wrist (joints 5–7). For a palm pose (p, R) in the shoulder frame
(docs/derivations.md#closed-form-arm-ik):

1. the wrist centre is W = p − R·o₇ (o₇ the palm's offset from the wrist);
2. the elbow angle q₄ follows from |W − o₀| alone: |o₃ + Rot(a₄, q₄)·o₄|² = |W − o₀|² is
   P cos q₄ + Q sin q₄ = K, two roots (the elbow branches);
3. the shoulder rotation R₁₂₃ maps the elbow-to-wrist geometry v(q₄) = o₃ + Rot(a₄, q₄)·o₄ onto
   W − o₀; what is left is a rotation by the swivel angle ψ about that axis (the self-motion);
4. q₁..q₃ and q₅..q₇ are Euler decompositions of R₁₂₃ and (R₁₂₃ Rot(a₄, q₄))ᵀ R about each triple's
   axes, two branches each. The branches of one triple give the same link geometry, so the same MM.

:func:`swivel_ik` searches ψ for the highest manipulability (eq. 2.1) within the joint limits: an even
sample of ψ on both elbow branches, then a golden section around the best sample. Every answer is exact
in the pose (no iteration onto it), and the search is global over the self-motion up to its sampling.
Arms without this structure (the G1's, Apollo's) use the iterative :func:`reach_jax.arm.arm_ik`.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from reach_jax._util.linalg import atan2, full_precision, keep, one_like
from reach_jax._util.validate import in_range
from reach_jax.errors import UnknownNameError
from reach_jax.kinematics import arm_fk
from reach_jax.robot import ArmChain
from reach_jax.table import is_spherical, wrap_to_limits

_TWO_PI = 2.0 * np.pi
_GR = float((np.sqrt(5.0) - 1.0) / 2.0)
GRIDS = ("auto", "loop", "vector")  # SwivelOptions.grid


@dataclasses.dataclass(frozen=True)
class SwivelOptions:
    """Static settings of :func:`swivel_ik`.

    Attributes:
        n_swivel: samples of the swivel angle over a full turn, on each elbow branch.
        n_golden: golden-section iterations on the swivel angle within one sample either side of the best.
        limit_penalty: the golden section maximises MM + limit_penalty · min(margin, 0) (margin: the
            joint-limit margin in rad, < 0 outside), continuous across a limit, so it converges onto a
            maximum that lies on a limit; the answer is the best posture evaluated that is within limits.
        pos_tol, rot_tol: pose error (m, rad) below which the pose counts as reached (checked by FK).
        grid: how the even sample of ψ runs: "loop" (one evaluation per iteration of the search's loop, the
            fastest on the CPU), "vector" (all ``2·n_swivel`` samples as one vectorised evaluation, then the
            golden section's loop: fewer sequential steps for an accelerator), or "auto" (default): "loop" on
            the CPU backend, "vector" elsewhere. Both give the same reached postures and MM. Where no sample is
            within the limits, the fallback (the least violation) can differ between them among samples whose
            violations tie up to rounding (an elbow outside its limits, whatever ψ).
    """

    n_swivel: int = 24
    n_golden: int = 8
    limit_penalty: float = 1.0
    pos_tol: float = 1e-4
    rot_tol: float = 1e-3
    grid: str = "auto"

    def __post_init__(self):
        if self.grid not in GRIDS:
            raise UnknownNameError(f"SwivelOptions.grid: {self.grid!r} is not one of {GRIDS}")
        r = functools.partial(in_range, "SwivelOptions")
        r("n_swivel", self.n_swivel, 2, integer=True)
        r("n_golden", self.n_golden, 0, integer=True)
        for name in ("limit_penalty", "pos_tol", "rot_tol"):
            r(name, getattr(self, name), 0.0, low_open=True)


def is_srs(arm: ArmChain) -> bool:
    """Whether ``arm`` (concrete leaves) is S-R-S: joints 1–3 and 5–7 each intersecting with orthogonal axes.

    Raises ``TypeError`` for traced leaves (the structure is decided while tracing): see
    :func:`structure_of`.
    """
    return is_spherical(arm, 0) and is_spherical(arm, 4)


def structure_of(arm: ArmChain) -> bool | None:
    """:func:`is_srs` where the leaves are concrete, ``None`` where they are traced (unknown)."""
    try:
        return is_srs(arm)
    except (jax.errors.TracerArrayConversionError, jax.errors.ConcretizationTypeError):
        return None


# ----------------------------------------------------------------------------- scalar lanes
#
# Vectors are tuples of three scalars and matrices tuples of three rows, every operation elementwise: under
# ``vmap`` each scalar becomes one array over the batch (structure of arrays), which XLA fuses into a few
# loops. With (3,)- and (3, 3)-shaped arrays instead, the same code ran 3× slower on the CPU (many tiny
# reductions and batched dots) and compiled slower.


def _vec(x):
    return (x[0], x[1], x[2])


def _mat(R):
    return tuple(_vec(R[i]) for i in range(3))


def _add(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def _sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _scale(s, a):
    return (s * a[0], s * a[1], s * a[2])


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _mv(A, v):
    return tuple(_dot(A[i], v) for i in range(3))


def _T(A):
    return tuple(tuple(A[j][i] for j in range(3)) for i in range(3))


def _mm(A, B):
    Bt = _T(B)
    return tuple(tuple(_dot(A[i], Bt[j]) for j in range(3)) for i in range(3))


def _unit(v):
    inv = 1.0 / jnp.sqrt(_dot(v, v))
    return _scale(inv, v)


def _rot(k, q):
    """Rotation by ``q`` rad about the unit axis ``k`` (Rodrigues: c I + s [k]× + (1 − c) k kᵀ)."""
    c, s = jnp.cos(q), jnp.sin(q)
    C = 1.0 - c
    K = ((0.0, -k[2], k[1]), (k[2], 0.0, -k[0]), (-k[1], k[0], 0.0))
    return tuple(tuple((c if i == j else 0.0) + s * K[i][j] + C * k[i] * k[j] for j in range(3)) for i in range(3))


def _frame(x):
    """Columns (x̂, n̂, x̂ × n̂) of an orthonormal frame; n̂ from the basis axis least along x̂."""
    xh = _unit(x)
    ax = [jnp.abs(c) for c in xh]
    p0 = (ax[0] <= ax[1]) & (ax[0] <= ax[2])
    p1 = ~p0 & (ax[1] <= ax[2])
    p2 = ~p0 & ~p1
    r = tuple(jnp.where(p, 1.0, 0.0).astype(ax[0].dtype) for p in (p0, p1, p2))
    n = _unit(_sub(r, _scale(_dot(r, xh), xh)))
    return xh, n, _cross(xh, n)


def _turn(k, c, s, v):
    """Rot(k, θ) v for the unit axis ``k`` from c = cos θ, s = sin θ (Rodrigues, no trigonometry)."""
    return _add(_add(_scale(c, v), _scale(s, _cross(k, v))), _scale((1.0 - c) * _dot(k, v), k))


def _about(k, u, t):
    """(Y, X) with atan2(Y, X) the angle about the unit axis ``k`` that turns ``u`` towards ``t``
    (Paden–Kahan subproblem 1)."""
    return _dot(k, _cross(u, t)), _dot(u, t) - _dot(k, u) * _dot(k, t)


def _cs(yx):
    """(cos, sin) of atan2(Y, X) without trigonometry."""
    y, x = yx
    r = jnp.sqrt(x * x + y * y)
    ok = r > 0
    r = jnp.where(ok, r, 1.0)
    return jnp.where(ok, x / r, 1.0), jnp.where(ok, y / r, 0.0)


def _euler(R, a1, a2, a3):
    """R = Rot(a₁, q₁) Rot(a₂, q₂) Rot(a₃, q₃) for unit, mutually orthogonal axes, lanes: both branches
    ((q₁, q₂, q₃), (q₁ + π, π − q₂, q₃ + π)) and (cos q₁, sin q₁) of the first.

    a₁ᵀ R a₃ = σ sin q₂ (σ = a₁·(a₂ × a₃) = ±1, cos q₂ ≥ 0 on the first branch); q₁ turns Rot(a₂, q₂) a₃
    onto R a₃ about a₁, and q₃ is the turn about a₃ left over, (Rot(a₁, q₁) Rot(a₂, q₂))ᵀ R (so the three
    compose to R also where cos q₂ = 0). The second branch gives the same rotation:
    Rot(a₁, π) Rot(a₂, π − q₂) Rot(a₃, π) = Rot(a₂, q₂) when a₁ ⊥ a₂ ⊥ a₃."""
    sigma = _dot(a1, _cross(a2, a3))
    s2 = jnp.clip(sigma * _dot(a1, _mv(R, a3)), -1.0, 1.0)
    c2 = jnp.sqrt(jnp.maximum(1.0 - s2 * s2, 0.0))
    q2 = atan2(s2, c2)
    y1, x1 = _about(a1, _turn(a2, c2, s2, a3), _mv(R, a3))
    q1 = atan2(y1, x1)  # 0 at the singularity cos q₂ = 0, where only q₁ ± q₃ is determined
    c1, s1 = _cs((y1, x1))
    # q₃ from what is left, Rot(a₃, q₃) = (Rot(a₁, q₁) Rot(a₂, q₂))ᵀ R: exact also at the singularity
    left = _turn(a2, c2, -s2, _turn(a1, c1, -s1, _mv(R, a1)))
    q3 = atan2(*_about(a3, a1, left))
    return ((q1, q2, q3), (q1 + jnp.pi, jnp.pi - q2, q3 + jnp.pi)), (c1, s1)


def euler_branches(R: jax.Array, a1: jax.Array, a2: jax.Array, a3: jax.Array) -> jax.Array:
    """(2, 3) angles (q₁, q₂, q₃) with Rot(a₁, q₁) Rot(a₂, q₂) Rot(a₃, q₃) = ``R`` (3, 3), for unit,
    mutually orthogonal axes (3,): a₁ᵀ R a₃ = σ sin q₂ (σ = a₁·(a₂ × a₃) = ±1), so q₂ or π − q₂; q₁ turns
    Rot(a₂, q₂) a₃ onto R a₃ about a₁, and q₃ is the turn about a₃ left over (see :func:`_euler`)."""
    (b0, b1), _ = _euler(_mat(R), _vec(a1), _vec(a2), _vec(a3))
    return jnp.stack([jnp.stack(b0), jnp.stack(b1)])


class _Arm:
    """The arm's numbers as lanes: unit axes, offsets and limits (scalars, traced or not)."""

    def __init__(self, arm: ArmChain, dtype):
        axes = jnp.asarray(arm.axes, dtype)
        self.axes = [_unit(_vec(axes[i])) for i in range(7)]
        off = jnp.asarray(arm.offsets, dtype)
        self.off = [_vec(off[i]) for i in range(8)]
        lo, hi = jnp.asarray(arm.q_min, dtype), jnp.asarray(arm.q_max, dtype)
        self.lo, self.hi = [lo[i] for i in range(7)], [hi[i] for i in range(7)]


def _elbow(d2, A: _Arm):
    """The two elbow angles q₄ at which the wrist centre is √d2 m from joint 1, and whether it is reachable."""
    a, o3, o4 = A.axes[3], A.off[3], A.off[4]
    c = _dot(a, o3) * _dot(a, o4)
    p = _dot(o3, o4) - c
    q = _dot(o3, _cross(a, o4))
    k = 0.5 * (d2 - _dot(o3, o3) - _dot(o4, o4)) - c
    rho = jnp.sqrt(p * p + q * q)
    ratio = k / rho
    phi = jnp.arctan2(q, p)
    half = jnp.arccos(jnp.clip(ratio, -1.0, 1.0))
    return (phi - half, phi + half), jnp.abs(ratio) <= 1.0 + 1e-7


def elbow_angles(d2: jax.Array, arm: ArmChain) -> tuple[jax.Array, jax.Array]:
    """The two elbow angles q₄ (2,) rad at which the wrist centre is ``√d2`` m from joint 1, and
    whether that distance is reachable: P cos q₄ + Q sin q₄ = K (|K| ≤ ρ = √(P² + Q²); the nearest angles
    otherwise), from |o₃ + Rot(a₄, q₄) o₄|² = d2 (docs/derivations.md#closed-form-arm-ik)."""
    (a, b), ok = _elbow(d2, _Arm(arm, jnp.result_type(d2, float)))
    return jnp.stack([a, b]), ok


class _Elbow(NamedTuple):
    """What depends on the elbow angle q₄ alone (hoisted out of the swivel search): Rot(a₄, q₄) and the frame
    of v(q₄) = o₃ + Rot(a₄, q₄) o₄ (:func:`_frame`)."""

    R4: tuple
    H: tuple


def _elbow_frame(q4, A: _Arm) -> _Elbow:
    R4 = _rot(A.axes[3], q4)
    return _Elbow(R4, _frame(_add(A.off[3], _mv(R4, A.off[4]))))


def _geometry(R_t, F, c, s, E: _Elbow, A: _Arm, one=None):
    """At the swivel angle ψ (``c``, ``s`` = cos ψ, sin ψ) on the elbow ``E``: the shoulder and wrist Euler
    branches (unwrapped), and what MM needs: R₁₂₃, R₁₂₃ Rot(a₄, q₄), (cos, sin) of q₁ and q₅ of the first
    branches. ``F``: the frame of the shoulder–wrist vector w (:func:`_frame`)."""
    xw, nw, tw = F
    # R₁₂₃ v̂ = ŵ: R₁₂₃ = F(w) R_x(ψ) F(v)ᵀ, a turn ψ about the shoulder–wrist axis (F's first column)
    G = (xw, _add(_scale(c, nw), _scale(s, tw)), _sub(_scale(c, tw), _scale(s, nw)))  # columns of F(w) R_x(ψ)
    H = E.H
    R123 = tuple(tuple(G[0][i] * H[0][j] + G[1][i] * H[1][j] + G[2][i] * H[2][j] for j in range(3)) for i in range(3))
    if one is not None:
        R123 = tuple(tuple(keep(r, one)) for r in R123)
    sh, cs1 = _euler(R123, A.axes[0], A.axes[1], A.axes[2])
    R1234 = _mm(R123, E.R4)
    R567 = _mm(_T(R1234), R_t)
    if one is not None:
        R1234 = tuple(tuple(keep(r, one)) for r in R1234)
        R567 = tuple(tuple(keep(r, one)) for r in R567)
    wr, cs5 = _euler(R567, A.axes[4], A.axes[5], A.axes[6])
    return sh, wr, (R123, R1234, cs1, cs5)


def _widest(branches, lo, hi, one=None):
    """Of two Euler branches (each three angles), the one with the wider joint-limit margin, wrapped to the
    limits ``lo``, ``hi`` (three each): (angles, margin in rad, < 0 outside). ``one``: a runtime 1 to keep the
    wrapped angles (:func:`reach_jax._util.linalg.keep`) where they are outputs."""
    best, best_m = None, None
    for b in branches:
        qw = [wrap_to_limits(b[i], lo[i], hi[i]) for i in range(3)]
        qw = qw if one is None else keep(qw, one)
        m = functools.reduce(jnp.minimum, [jnp.minimum(qw[i] - lo[i], hi[i] - qw[i]) for i in range(3)])
        if best is None:
            best, best_m = qw, m
        else:
            better = m > best_m
            best = [jnp.where(better, x, y) for x, y in zip(qw, best)]
            best_m = jnp.maximum(m, best_m)
    return best, best_m


def _posture(sh, wr, q4, A: _Arm, one=None):
    """The widest-margin posture (7 lanes, wrapped) of the four branch pairs and its margin (rad). The margin of a
    pair is the least of its shoulder's, the elbow's and its wrist's, so the shoulder and wrist branches are
    chosen apart."""
    qs, ms = _widest(sh, A.lo[:3], A.hi[:3], one)
    qw, mw = _widest(wr, A.lo[4:], A.hi[4:], one)
    q4w = wrap_to_limits(q4, A.lo[3], A.hi[3])
    m4 = jnp.minimum(q4w - A.lo[3], A.hi[3] - q4w)
    return qs + [q4w] + qw, jnp.minimum(jnp.minimum(ms, mw), m4)


@full_precision
def swivel_postures(p_target: jax.Array, R_target: jax.Array, psi: jax.Array, q4: jax.Array, arm: ArmChain):
    """The four postures (4, 7) rad of the palm pose at swivel angle ``psi`` and elbow angle ``q4``.

    Rows: (shoulder branch, wrist branch) = (0, 0), (0, 1), (1, 0), (1, 1), each joint wrapped to the
    copy nearest its limits. ``p_target`` (3,) m and ``R_target`` (3, 3) in the shoulder frame; ψ = 0
    is a fixed but arbitrary origin of the self-motion (:func:`_frame`).
    """
    A = _Arm(arm, p_target.dtype)
    p_t, R_t = _vec(p_target), _mat(R_target)
    w = _sub(_sub(p_t, _mv(R_t, A.off[7])), A.off[0])
    sh, wr, _ = _geometry(R_t, _frame(w), jnp.cos(psi), jnp.sin(psi), _elbow_frame(q4, A), A)
    qs = [list(sh[i]) + [q4] + list(wr[j]) for i in range(2) for j in range(2)]
    return jnp.stack([jnp.stack([wrap_to_limits(q[i], A.lo[i], A.hi[i]) for i in range(7)]) for q in qs])


def _det3(a, b, c):
    return _dot(a, _cross(b, c))


def _srs_mm(R123, R1234, cs1, cs5, R_t, w, A: _Arm):
    """√det(J Jᵀ) (eq. 2.1) of an S-R-S arm in closed form (see :func:`srs_manipulability`), lanes;
    ``cs1``, ``cs5``: (cos, sin) of q₁ and q₅."""
    ax = A.axes
    z = [ax[0], _turn(ax[0], *cs1, ax[1]), _mv(R123, ax[2]), _mv(R123, ax[3]), _mv(R1234, ax[4]),
         _mv(R1234, _turn(ax[4], *cs5, ax[5])), _mv(R_t, ax[6])]  # fmt: skip
    elbow = _mv(R123, A.off[3])  # joint 4 relative to joint 1
    a = [_cross(z[0], w), _cross(z[1], w), _cross(z[2], w), _cross(z[3], _sub(w, elbow))]
    m = [_det3(a[1], a[2], a[3]), _det3(a[0], a[2], a[3]), _det3(a[0], a[1], a[3]), _det3(a[0], a[1], a[2])]
    beta = _add(_add(_scale(-m[0], z[0]), _scale(m[1], z[1])), _add(_scale(-m[2], z[2]), _scale(m[3], z[3])))
    det_c = _det3(z[4], z[5], z[6])
    det = det_c * det_c * (m[0] * m[0] + m[1] * m[1] + m[2] * m[2] + m[3] * m[3]) + (
        _dot(beta, _cross(z[5], z[6])) ** 2 + _dot(beta, _cross(z[4], z[6])) ** 2 + _dot(beta, _cross(z[4], z[5])) ** 2
    )
    return jnp.sqrt(jnp.maximum(det, 0.0))


@full_precision
def srs_manipulability(q: jax.Array, arm: ArmChain) -> jax.Array:
    """√det(J Jᵀ) (eq. 2.1) of an S-R-S arm at joints ``q`` (7,) rad, in closed form.

    det(J Jᵀ) does not change when the palm's Jacobian is taken at another point of the hand
    (J' = [[I, −[r]×], [0, I]] J, a unit determinant) or in another frame, so take it at the wrist
    centre w (relative to joint 1), where joints 5–7 move nothing: J = [[A, 0], [B, C]] with
    A = [zᵢ × (w − pᵢ)], B = [zᵢ] (i = 1..4), C = [z₅ z₆ z₇]. By Cauchy–Binet det(J Jᵀ) is the sum of
    the squares of its seven 6 × 6 minors: dropping joint i ≤ 4 leaves mᵢ det C (mᵢ the 3 × 3 minor
    of A without column i); dropping a wrist joint leaves β · (z_k × z_l) with β = Σᵢ (−1)ⁱ mᵢ zᵢ
    (Laplace along the first three rows) (docs/derivations.md#closed-form-arm-ik).
    """
    A = _Arm(arm, q.dtype)
    R = [_rot(A.axes[i], q[i]) for i in range(7)]
    R123 = _mm(_mm(R[0], R[1]), R[2])
    R_t = functools.reduce(_mm, R[3:], R123)
    w = _add(_mv(R123, A.off[3]), _mv(_mm(R123, R[3]), A.off[4]))
    cs = [(jnp.cos(q[i]), jnp.sin(q[i])) for i in (0, 4)]
    return _srs_mm(R123, _mm(R123, R[3]), cs[0], cs[1], R_t, w, A)


def _vector_grid(options: SwivelOptions) -> bool:
    """Whether the even sample of ψ is one vectorised evaluation (accelerators) or a loop (the CPU)."""
    if options.grid == "auto":
        return jax.default_backend() != "cpu"
    return options.grid == "vector"


def _grid_state(evaluate, elbows, q4s, n, h, pen, init):
    """The loop's state after its ``2·n`` grid iterations, from one evaluation of all of them at once: the same
    rules (the first of equal values, as the loop's strict comparisons), order t = 2·i + elbow. The vectorised
    evaluation may round differently from the loop's, which decides only between exact ties."""
    dtype = q4s.dtype
    psi = jnp.arange(n, dtype=dtype) * h
    c, s = jnp.cos(psi), jnp.sin(psi)

    def on(k):
        E = jax.tree_util.tree_map(lambda x: x[k], elbows)
        return jax.vmap(lambda c, s: evaluate(c, s, E, q4s[k]))(c, s)

    (mm0, m0), (mm1, m1) = on(0), on(1)
    mm = jnp.stack([mm0, mm1], axis=1).reshape(-1)
    m = jnp.stack([m0, m1], axis=1).reshape(-1)
    psi_t = jnp.repeat(psi, 2)
    k_t = jnp.tile(jnp.arange(2), n)
    feas = m >= 0
    merit = mm + pen * jnp.minimum(m, 0.0)
    ninf = jnp.asarray(-jnp.inf, dtype)

    def first_max(ok, v):
        v = jnp.where(ok, v, ninf)
        i = jnp.argmax(v)
        return i, jnp.any(ok)

    def pick(ok, v, values, default):
        i, any_ok = first_max(ok, v)
        return tuple(jnp.where(any_ok, x[i], d) for x, d in zip(values, default))

    best = pick(feas & (mm > -1.0), mm, (mm, m, psi_t, k_t), init["best"])
    fallback = pick(m > ninf, m, (m, psi_t, k_t), init["fallback"])
    i_f, any_f = first_max(feas & (mm > ninf), mm)
    i_u, any_u = first_max(merit > ninf, merit)
    i = jnp.where(any_f, i_f, i_u)
    seed = tuple(
        jnp.where(any_f | any_u, x, d)
        for x, d in zip((jnp.where(any_f, mm[i], merit[i]), psi_t[i], k_t[i], any_f), init["seed"])
    )
    return dict(init, best=best, fallback=fallback, seed=seed)


@full_precision
def swivel_ik(p_target: jax.Array, R_target: jax.Array, arm: ArmChain, options: SwivelOptions = SwivelOptions()):
    """The posture of highest MM (eq. 2.1) within the joint limits that puts the palm at
    (``p_target`` (3,) m, ``R_target`` (3, 3)) in the shoulder frame, for an S-R-S arm (:func:`is_srs`).

    One loop of ``2·n_swivel + 2 + n_golden`` iterations, each evaluating one swivel angle (one compiled
    copy of the kinematics): the even sample of ψ on both elbow branches, then the two first points of a
    golden section within one sample either side of the best sample (on its elbow branch), then one new
    point per iteration. The answer is the best posture evaluated within the limits. With
    ``options.grid`` "vector" (the default off the CPU) the even sample is one vectorised evaluation before
    the loop, and the loop runs the golden section's ``2 + n_golden`` iterations only.

    For speed the loop carries scalars only (ψ, elbow branch, MM, margin) and the posture is rebuilt once
    at the end; one point per iteration (two, vmapped, ran 3× slower: per-lane gathers of the elbow's
    values); what depends on the elbow branch alone is computed before the loop; the shoulder and wrist
    branches are chosen apart (:func:`_posture`); values read by several updates are kept
    (:func:`reach_jax._util.linalg.keep`) so that XLA's CPU fusion computes them once; and the Euler angles use
    the polynomial :func:`reach_jax._util.linalg.atan2`. Together 19× the plain form on the CPU, the same
    postures (benchmarks/RESULTS.md).

    Returns ``(q (7,), reached (bool), mm (scalar), err (6,))`` like :func:`reach_jax.arm.arm_ik`:
    ``reached`` when q is within the limits and the pose within ``pos_tol``/``rot_tol`` by forward
    kinematics (:func:`reach_jax.kinematics.arm_fk`); otherwise q is the best posture found (the least
    limit violation).
    """
    dtype = p_target.dtype
    A = _Arm(arm, dtype)
    p_t, R_t = _vec(p_target), _mat(R_target)
    w = _sub(_sub(p_t, _mv(R_t, A.off[7])), A.off[0])
    F = _frame(w)
    (e0, e1), dist_ok = _elbow(_dot(w, w), A)
    q4s = jnp.stack([e0, e1])
    # what depends on the elbow branch alone, once per branch: leaves (2,)
    elbows = jax.tree_util.tree_map(lambda a, b: jnp.stack([a, b]), _elbow_frame(e0, A), _elbow_frame(e1, A))
    n, pen = options.n_swivel, options.limit_penalty
    h = _TWO_PI / n

    def evaluate(c, s, E, q4):
        """(mm, margin) at one swivel angle (cos ψ, sin ψ): the branch pair with the widest limit margin."""
        one = one_like(c)
        sh, wr, geo = _geometry(R_t, F, c, s, E, A, one)
        # computed once each (linalg.keep): read by every update below, XLA would recompute them in each
        return keep([_srs_mm(*geo, R_t, w, A), _posture(sh, wr, q4, A)[1]], one)

    def where(c, a, b):
        return jax.tree_util.tree_map(lambda x, y: jnp.where(c, x, y), a, b)

    zero, none = jnp.zeros((), dtype), jnp.asarray(0)
    # The loop carries scalars: the best feasible (mm, margin, ψ, elbow), the least violation (margin, ψ, elbow),
    # the golden section's seed (merit, ψ, elbow, feasible), bracket and points; the posture is rebuilt once after.
    init = dict(
        best=(jnp.asarray(-1.0, dtype), jnp.asarray(-jnp.inf, dtype), zero, none),
        fallback=(jnp.asarray(-jnp.inf, dtype), zero, none),
        seed=(jnp.asarray(-jnp.inf, dtype), zero, none, jnp.asarray(False)),
        lo=zero,
        hi=zero,
        x=jnp.zeros(2, dtype),
        f=jnp.zeros(2, dtype),
    )
    g = 2 * n  # grid iterations: ψ = (t // 2)·h on elbow branch t % 2

    def body(t, s):
        grid = t < g
        first, second = t == g, t == g + 1  # the golden section's two first points
        e = s["seed"][2]
        c = s["seed"][1]
        b_lo, b_hi = c - h, c + h
        lo, hi = jnp.where(first, b_lo, s["lo"]), jnp.where(first, b_hi, s["hi"])
        # the golden step after t = g + 1: keep the side of the better point, place one new point
        left = s["f"][0] >= s["f"][1]
        glo, ghi = jnp.where(left, lo, s["x"][0]), jnp.where(left, s["x"][1], hi)
        xn = jnp.where(left, ghi - _GR * (ghi - glo), glo + _GR * (ghi - glo))
        golden = jnp.where(first, b_hi - _GR * 2 * h, jnp.where(second, b_lo + _GR * 2 * h, xn))
        psi = jnp.where(grid, (t // 2).astype(dtype) * h, golden)
        k = jnp.where(grid, t % 2, e)  # the elbow branch
        E = jax.tree_util.tree_map(lambda x: x[k], elbows)
        mm, m = evaluate(*keep([jnp.cos(psi), jnp.sin(psi)], one_like(psi)), E, q4s[k])
        merit = mm + pen * jnp.minimum(m, 0.0)
        # the best feasible point; the least violation where none is
        best = where((m >= 0) & (mm > s["best"][0]), (mm, m, psi, k), s["best"])
        fb = where(m > s["fallback"][0], (m, psi, k), s["fallback"])
        # the golden section's seed: the best grid sample, feasible ones before any infeasible one
        feas = m >= 0
        score = jnp.where(feas, mm, merit)
        f_seed, s_seed = s["seed"][3], s["seed"][0]
        better = (feas & ~f_seed) | ((feas == f_seed) & (score > s_seed))
        seed = where(grid & better, (score, psi, k, feas), s["seed"])
        step = ~grid & ~first & ~second
        x0 = jnp.where(first, psi, jnp.where(step, jnp.where(left, xn, s["x"][1]), s["x"][0]))
        f0 = jnp.where(first, merit, jnp.where(step, jnp.where(left, merit, s["f"][1]), s["f"][0]))
        x1 = jnp.where(second, psi, jnp.where(step, jnp.where(left, s["x"][0], xn), s["x"][1]))
        f1 = jnp.where(second, merit, jnp.where(step, jnp.where(left, s["f"][0], merit), s["f"][1]))
        return dict(
            best=best, fallback=fb, seed=seed,
            lo=jnp.where(step, glo, lo), hi=jnp.where(step, ghi, hi),
            x=jnp.stack([x0, x1]), f=jnp.stack([f0, f1]),
        )  # fmt: skip

    if _vector_grid(options):
        state = _grid_state(evaluate, elbows, q4s, n, h, pen, init)
        s = lax.fori_loop(g, g + 2 + options.n_golden, body, state)
    else:
        s = lax.fori_loop(0, g + 2 + options.n_golden, body, init)
    mm, margin, psi_b, e_b = s["best"]
    found = margin >= 0
    psi = jnp.where(found, psi_b, s["fallback"][1])
    e = jnp.where(found, e_b, s["fallback"][2])
    one = one_like(psi)
    cs = keep([jnp.cos(psi), jnp.sin(psi)], one)
    sh, wr, _ = _geometry(R_t, F, *cs, jax.tree_util.tree_map(lambda x: x[e], elbows), A, one)
    q = jnp.stack(_posture(sh, wr, q4s[e], A, one)[0])
    arm = jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), arm)
    p, R = arm_fk(q, arm)
    e_rot = 0.5 * jnp.sum(jnp.cross(R.T, R_target.T), axis=0)
    err = jnp.concatenate([p_target - p, e_rot])
    reached = (
        dist_ok & found & (jnp.linalg.norm(err[:3]) <= options.pos_tol) & (jnp.linalg.norm(err[3:]) <= options.rot_tol)
    )
    return q, reached, jnp.where(found & dist_ok, mm, 0.0), err
