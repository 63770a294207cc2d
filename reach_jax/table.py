"""The reach table g of eq. 2.3 (paper Fig. 3) and its inverse lookup l0(MM_des, orientation).

For a hand straight below the shoulder (the arm's rest direction −z) at
distance l (shoulder point to palm point), with hand orientation
R_x(r) R_y(p) R_z(y) relative to the "reach frame" (see
:func:`reach_jax.arm.reach_rotation`), the table stores the best manipulability
over the arm's self-motion within joint limits and the joint angles that
achieve it. :func:`table_cell` finds them by walking once round the
self-motion (the elbow's swivel) and refining the best samples, joint limits
and the flips of a spherical shoulder or wrist included
(docs/derivations.md#search-over-the-self-motion); the distance convention
against the paper's Fig. 3: docs/derivations.md#distance-convention-and-fig-3.

The inverse lookup returns the *largest* distance whose best manipulability
is at least MM_des (the arm reaches as far as it can while keeping the
requested manipulability), linearly interpolated, differentiable in MM_des
and in the orientation.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import os
import pathlib
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from reach_jax._util import linalg, sharding
from reach_jax._util.cache import cache_dir
from reach_jax._util.linalg import full_precision
from reach_jax._util.sharding import Devices
from reach_jax._util.validate import in_range
from reach_jax.errors import InvalidParameterError, TableError
from reach_jax.robot import Hand, HumanoidModel, check_hand

TABLE_VERSION = 2
DEFAULT_DISTANCES = tuple(np.round(np.arange(0.20, 0.7401, 0.02), 4).tolist())


def default_distances(robot: HumanoidModel) -> tuple[float, ...]:
    """The table's distance grid (m): :data:`DEFAULT_DISTANCES` for the paper's arm; for a model from
    an MJCF, 28 points from 30 % to 98 % of its arm's straight reach."""
    if robot.source is None:
        return DEFAULT_DISTANCES
    reach = float(robot.arm.reach)
    return tuple(np.round(np.linspace(0.30 * reach, 0.98 * reach, 28), 4).tolist())


DEFAULT_ANGLES = tuple(np.round(np.deg2rad(np.arange(-60.0, 60.01, 20.0)), 6).tolist())


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ReachTable:
    """Best manipulability over the self-motion on a (r, p, y, l) grid.

    Attributes:
        distances: (L,) shoulder-to-palm distances (m), increasing.
        angles: (A,) hand-orientation angles (rad) used on each of the x, y, z axes.
        mm: (A, A, A, L) best √det(JJᵀ) (eq. 2.1); 0 where the pose is not reachable.
        q: (A, A, A, L, 7) joint angles achieving it (radians).
        hand: which hand, static.
        robot_key: the fingerprint of the robot it was built for, static.
    """

    distances: jax.Array
    angles: jax.Array
    mm: jax.Array
    q: jax.Array
    hand: str = dataclasses.field(metadata=dict(static=True), default="right")
    robot_key: str = dataclasses.field(metadata=dict(static=True), default="")

    @property
    def mm_max(self) -> float:
        """Largest manipulability anywhere in the table."""
        return float(jnp.max(self.mm))

    def check(self, robot: HumanoidModel, hand: Hand) -> ReachTable:
        """Raise :class:`TableError` unless this table was built for ``robot`` and ``hand``."""
        if self.hand != hand:
            raise TableError(f"reach table was built for the {self.hand} hand, not the {hand} hand")
        if self.robot_key != robot.fingerprint():
            raise TableError(f"reach table was built for another robot ({self.robot_key} != {robot.fingerprint()})")
        return self

    def astype(self, dtype) -> ReachTable:
        return dataclasses.replace(
            self,
            distances=jnp.asarray(self.distances, dtype),
            angles=jnp.asarray(self.angles, dtype),
            mm=jnp.asarray(self.mm, dtype),
            q=jnp.asarray(self.q, dtype),
        )


@dataclasses.dataclass(frozen=True)
class TableOptions:
    """Static settings of :func:`table_cell` (the search over the self-motion of one cell).

    Attributes:
        n_converge: damped-least-squares iterations from the rest posture onto the pose (no limits).
        n_swivel: samples of the self-motion, evenly spaced in the swivel angle (a full turn).
        n_newton: corrector iterations per swivel sample.
        n_golden: golden-section iterations on the swivel angle around the best sample.
        n_refine: corrector iterations per golden-section point and for the final polish.
        flips: joint triples (i, i+1, i+2) with intersecting, mutually orthogonal axes (a spherical
            shoulder or wrist). Such a triple reaches the same rotation at (a + π, π − b, c + π),
            so the same link geometry, pose and MM (only the middle axis changes sign); the search
            counts a swivel angle as feasible if any of these "flipped" joint vectors is within the
            limits. :func:`build_table` passes the triples it detects (:func:`spherical_triples`);
            the default is DRC-Hubo's shoulder (0, 1, 2) and wrist (4, 5, 6).
        pos_tol, rot_tol: pose error (m, rad) below which the pose counts as reached.
        walk_slack: walk samples count as on the pose within walk_slack × (pos_tol, rot_tol); only
            polished postures count for the result.
        near_margin: a walk sample at most this far outside the limits (rad) is a "near" sample: the
            second refinement starts at the near sample of highest MM, in case a feasible interval
            narrower than a swivel step lies next to it.
        limit_penalty: the golden section maximises MM + limit_penalty · min(margin, 0) (MM per rad
            outside the limits), continuous across the limits, so it converges onto a maximum on a
            joint limit from either side; the result is the best strictly feasible point it evaluated.
    """

    n_converge: int = 8
    n_swivel: int = 32
    n_newton: int = 2
    n_golden: int = 6
    n_refine: int = 2
    flips: tuple[tuple[int, int, int], ...] = ((0, 1, 2), (4, 5, 6))
    pos_tol: float = 1e-4
    rot_tol: float = 1e-3
    walk_slack: float = 10.0
    near_margin: float = 0.1
    limit_penalty: float = 1.0

    def __post_init__(self):
        r = functools.partial(in_range, "TableOptions")
        for name in ("n_converge", "n_newton", "n_golden", "n_refine"):
            r(name, getattr(self, name), 0, integer=True)
        r("n_swivel", self.n_swivel, 1, integer=True)
        for name in ("pos_tol", "rot_tol", "near_margin", "limit_penalty"):
            r(name, getattr(self, name), 0.0, low_open=True)
        r("walk_slack", self.walk_slack, 1.0)
        if any(len(t) != 3 or not all(0 <= i < 7 for i in t) for t in self.flips):
            raise InvalidParameterError(f"TableOptions.flips: expected joint triples in 0..6, got {self.flips}")


def is_spherical(arm, i: int) -> bool:
    """Whether joints (i, i+1, i+2) of ``arm`` (concrete arrays) intersect (no offset between them) with
    mutually orthogonal axes: a spherical shoulder or wrist."""
    u = np.asarray(arm.axes, np.float64)[i : i + 3]
    u = u / np.linalg.norm(u, axis=1, keepdims=True)
    ortho = max(abs(u[0] @ u[1]), abs(u[1] @ u[2]), abs(u[0] @ u[2])) < 1e-9
    return bool(ortho and np.all(np.abs(np.asarray(arm.offsets, np.float64)[i + 1 : i + 3]) < 1e-12))


def spherical_triples(arm) -> tuple[tuple[int, int, int], ...]:
    """The joint triples (i, i+1, i+2) of ``arm`` (concrete arrays) that are spherical (:func:`is_spherical`):
    the groups :attr:`TableOptions.flips` may flip."""
    out, i = [], 0
    while i + 2 < 7:
        if is_spherical(arm, i):
            out.append((i, i + 1, i + 2))
            i += 3
        else:
            i += 1
    return tuple(out)


# ----------------------------------------------------------------------------- one cell, lane-wise
#
# The search is written on "lanes": every scalar is an array of one shape (one entry per cell, or 0-d
# for a single cell), vectors and matrices are Python lists of them, and every operation is
# elementwise. XLA fuses that into a few loops; on a 2-core CPU the compile of the table program, not
# its run, dominated the build, and the compile time grows with the number of operations. Numbers of
# the arm that are known while tracing (build_table passes them so) are folded: a zero offset or axis
# component costs no operation, a unit one no multiplication. The same code runs on one cell (0-d
# lanes, as ``jax.vmap(table_cell)`` sees it) or on a whole batch of lanes.


def _numbers(x):
    """``x`` as nested Python floats where it is concrete, else the (traced) array itself."""
    try:
        return np.asarray(x, np.float64).tolist()
    except (jax.errors.TracerArrayConversionError, jax.errors.ConcretizationTypeError):
        return x


def _is(x, v: float) -> bool:
    return isinstance(x, float) and x == v


def _mul(a, b):
    if _is(a, 0.0) or _is(b, 0.0):
        return 0.0
    if _is(a, 1.0):
        return b
    if _is(b, 1.0):
        return a
    if _is(a, -1.0):
        return -b
    if _is(b, -1.0):
        return -a
    return a * b


def _add(a, b):
    if _is(a, 0.0):
        return b
    if _is(b, 0.0):
        return a
    return a + b


def _dot(u, v):
    out = 0.0
    for a, b in zip(u, v):
        out = _add(out, _mul(a, b))
    return out


def _sub(a, b):
    return _add(a, _mul(-1.0, b))


def _cross(u, v):
    return [_sub(_mul(u[1], v[2]), _mul(u[2], v[1])), _sub(_mul(u[2], v[0]), _mul(u[0], v[2])),
            _sub(_mul(u[0], v[1]), _mul(u[1], v[0]))]  # fmt: skip


def _ldl_solve(L, d, b, keep):
    """:func:`reach_jax._util.linalg.ldl_solve` with every intermediate computed once (:class:`_Keeper`)."""
    n = len(b)
    y = list(b)
    for i in range(n):
        for k in range(i):
            y[i] = y[i] - L[i][k] * y[k]
        y[i] = keep(y[i])
    x = [None] * n
    for i in reversed(range(n)):
        v = y[i] / d[i]
        for k in range(i + 1, n):
            v = v - L[k][i] * x[k]
        x[i] = keep(v)
    return x


class _ArmNumbers:
    """The arm's numbers as nested lists (floats where known while tracing), with the Rodrigues
    matrices K = [u]×, K² of each joint axis u."""

    def __init__(self, arm):
        self.axes = _numbers(arm.axes)
        self.off = _numbers(arm.offsets)
        self.lo = _numbers(arm.q_min)
        self.hi = _numbers(arm.q_max)
        self.K, self.K2 = [], []
        for u in self.axes:
            K = [[0.0, _mul(-1.0, u[2]), u[1]], [u[2], 0.0, _mul(-1.0, u[0])], [_mul(-1.0, u[1]), u[0], 0.0]]
            self.K.append(K)
            self.K2.append([[_dot(K[m], [K[k][n] for k in range(3)]) for n in range(3)] for m in range(3)])


class _Keeper:
    """:func:`reach_jax._util.linalg.keep` on nested lists of lanes: ``keep(x)`` is x / one (a runtime 1), which XLA
    computes once instead of inside every consumer. Floats, None and values kept already pass through."""

    def __init__(self, one):
        self.one = one
        self.kept = {}  # id -> value (holding the value keeps its id unique)

    def __call__(self, x):
        if isinstance(x, (list, tuple)):
            return [self(v) for v in x]
        if x is None or isinstance(x, float) or id(x) in self.kept:
            return x
        y = x / self.one
        self.kept[id(y)] = y
        return y


def _fk(q, A: _ArmNumbers, keep):
    """Joint positions (7 × 3), joint axes (7 × 3), palm position (3) and rotation (3 × 3) at ``q`` (7 lanes)."""
    R = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    p = [0.0, 0.0, 0.0]
    ps, axes = [], []
    for i in range(7):
        p = keep([_add(p[r], _dot(R[r], A.off[i])) for r in range(3)])
        ps.append(p)
        axes.append([_dot(R[r], A.axes[i]) for r in range(3)])
        s, c = keep([jnp.sin(q[i]), jnp.cos(q[i])])
        omc = 1.0 - c
        rot = [[_add(_add(1.0 if m == n else 0.0, _mul(s, A.K[i][m][n])), _mul(omc, A.K2[i][m][n])) for n in range(3)]
               for m in range(3)]  # fmt: skip
        R = keep([[_dot(R[r], [rot[m][n] for m in range(3)]) for n in range(3)] for r in range(3)])
    p = keep([_add(p[r], _dot(R[r], A.off[7])) for r in range(3)])
    return ps, keep(axes), p, R


def _rot_xyz_lanes(r, p, y):
    """R_x(r) R_y(p) R_z(y) (eq. of :func:`reach_jax.kinematics.rot_xyz`) as 3 × 3 lanes."""
    cx, sx, cy, sy, cz, sz = jnp.cos(r), jnp.sin(r), jnp.cos(p), jnp.sin(p), jnp.cos(y), jnp.sin(y)
    return [
        [cy * cz, -cy * sz, sy],
        [sx * sy * cz + cx * sz, cx * cz - sx * sy * sz, -sx * cy],
        [sx * sz - cx * sy * cz, cx * sy * sz + sx * cz, cx * cy],
    ]


def wrap_to_limits(v, lo, hi):
    """``v`` shifted by a multiple of 2π to the nearest copy of [lo, hi] (a revolute joint)."""
    two_pi = 2.0 * np.pi
    x = v - lo
    w = lo + (x - two_pi * jnp.floor(x * (1.0 / two_pi)))  # in [lo, lo + 2π)
    return jnp.where(w - hi > lo + two_pi - w, w - two_pi, w)


def _sel(c, new, old):
    if isinstance(old, (list, tuple)):
        return [_sel(c, n, o) for n, o in zip(new, old)]
    return jnp.where(c, new, old)


class _Iterate(NamedTuple):
    """What one iteration of :func:`table_cell` evaluates at its posture q."""

    q_step: jax.Array  # q after one damped Gauss–Newton step (7, lanes)
    phi: jax.Array  # the swivel angle at q
    mm: jax.Array  # √det(J Jᵀ) at q
    margin: jax.Array  # the widest joint-limit margin over q's flips (rad; < 0: outside the limits)
    reached: jax.Array  # the pose is reached within pos_tol, rot_tol
    loose: jax.Array  # ... within walk_slack × those (walk samples are scored before they are polished)
    score: jax.Array  # MM where reached and within the limits, else −1
    merit: jax.Array  # MM + limit_penalty · min(margin, 0) where reached, else −1 (the golden section's objective)


class _Cell:
    """One cell's target, swivel frame and limits, and the kinematics the search needs at a posture."""

    def __init__(self, rpy, l, A: _ArmNumbers, options: TableOptions):
        self.A, self.opt = A, options
        big = jnp.maximum(l, 1.0)
        self.keep = _Keeper(big / big)
        self.floor = 1e-18 if jnp.finfo(l.dtype).bits == 32 else 1e-150
        zero = jnp.zeros_like(l)
        self.p_t = [zero, zero, -l]
        self.R_t = _rot_xyz_lanes(rpy[0], rpy[1], rpy[2])
        # Swivel axis u: shoulder → wrist centre (the palm offset taken back along the target orientation).
        w = [_sub(self.p_t[r], _dot(self.R_t[r], A.off[7])) for r in range(3)]
        inv = 1.0 / jnp.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
        u = [x * inv for x in w]
        # e1: the x axis without its u part (the y axis where u is nearly along x), e2 = u × e1
        along_x = jnp.abs(u[0]) > 0.9
        ref = [jnp.where(along_x, zero, zero + 1.0), jnp.where(along_x, zero + 1.0, zero), 0.0]
        ru = _dot(ref, u)
        e1 = [ref[r] - ru * u[r] for r in range(3)]
        inv = 1.0 / jnp.sqrt(e1[0] * e1[0] + e1[1] * e1[1] + e1[2] * e1[2])
        self.e1 = [x * inv for x in e1]
        self.e2 = _cross(u, self.e1)

    def rest(self, l):
        """(7 lanes) a posture for the hand at distance ``l`` below the shoulder (elbow by the law of cosines)."""
        off = self.A.off
        a = jnp.linalg.norm(jnp.asarray(off[3], l.dtype))
        b = jnp.linalg.norm(jnp.asarray(off[4], l.dtype))
        w = jnp.clip(l - jnp.linalg.norm(jnp.asarray(off[7], l.dtype)), jnp.abs(a - b) + 1e-3, a + b - 1e-3)
        bend = jnp.pi - jnp.arccos(jnp.clip((a * a + b * b - w * w) / (2 * a * b), -1.0, 1.0))
        zero = jnp.zeros_like(l)
        return [0.5 * bend, zero, zero, -bend, zero, zero, zero]

    def _flips(self, q):
        """Per flip group: the wrapped joint values unflipped (w) and flipped (f), the group's margins."""
        A = self.A

        def marg(v, i):
            return jnp.minimum(v - A.lo[i], A.hi[i] - v)

        w = [wrap_to_limits(q[m], A.lo[m], A.hi[m]) for m in range(7)]
        m_w = [marg(w[m], m) for m in range(7)]
        groups = []
        for i, j, k in self.opt.flips:
            f = [wrap_to_limits(q[i] + np.pi, A.lo[i], A.hi[i]), wrap_to_limits(np.pi - q[j], A.lo[j], A.hi[j]),
                 wrap_to_limits(q[k] + np.pi, A.lo[k], A.hi[k])]  # fmt: skip
            g_w = jnp.minimum(jnp.minimum(m_w[i], m_w[j]), m_w[k])
            g_f = jnp.minimum(jnp.minimum(marg(f[0], i), marg(f[1], j)), marg(f[2], k))
            groups.append(((i, j, k), f, g_w, g_f))
        return w, m_w, groups

    def margin(self, q):
        """The widest joint-limit margin (rad; < 0: outside the limits) over the flips of ``q``."""
        w, m_w, groups = self._flips(q)
        done = {m for g in groups for m in g[0]}
        margins = [jnp.maximum(g_w, g_f) for _, _, g_w, g_f in groups] + [m_w[m] for m in range(7) if m not in done]
        return functools.reduce(jnp.minimum, margins)

    def variant(self, q):
        """The flip of ``q`` with the widest limit margin, wrapped into the limits (7 lanes)."""
        w, _, groups = self._flips(q)
        out = list(w)
        for idx, f, g_w, g_f in groups:
            for n, m in enumerate(idx):
                out[m] = jnp.where(g_f > g_w, f[n], w[m])
        return out

    def iterate(self, q, phi_t, w7, damping2, cap) -> _Iterate:
        """The kinematics at ``q`` and one damped Gauss–Newton step from it (see :class:`_Iterate`).

        The step solves [J; w7 ∇φ] Δq = [pose error; w7 (phi_t − φ)] (damped, no limits, at most ``cap``
        rad a joint; with w7 = 0 plain damped least squares on the pose). MM comes from the same
        factorisation (exact as damping2 → 0).
        """
        A, keep = self.A, self.keep
        ps, axes, p, R = _fk(q, A, keep)
        lin = keep([_cross(axes[i], [_sub(p[r], ps[i][r]) for r in range(3)]) for i in range(7)])
        J = [[lin[i][r] for i in range(7)] for r in range(3)] + [[axes[i][r] for i in range(7)] for r in range(3)]
        e = [_sub(self.p_t[r], p[r]) for r in range(3)]
        rc = [_cross([R[0][c], R[1][c], R[2][c]], [self.R_t[0][c], self.R_t[1][c], self.R_t[2][c]]) for c in range(3)]
        e = keep(e + [0.5 * (rc[0][r] + rc[1][r] + rc[2][r]) for r in range(3)])
        # swivel angle of the elbow (joint 4) about u, and its gradient (the elbow moves with joints 1-3)
        el = ps[3]
        x1, x2 = _dot(el, self.e1), _dot(el, self.e2)
        inv_r2 = 1.0 / jnp.maximum(x1 * x1 + x2 * x2, 1e-8)
        phi = jnp.arctan2(x2, x1)
        g = []
        for i in range(3):
            dr = _cross(axes[i], [_sub(el[r], ps[i][r]) for r in range(3)])
            g.append((x1 * _dot(dr, self.e2) - x2 * _dot(dr, self.e1)) * inv_r2)
        g = keep([w7 * gi for gi in g])
        rows = J + [g + [0.0] * 4]
        dphi = phi_t - phi
        res = e + keep([w7 * jnp.arctan2(jnp.sin(dphi), jnp.cos(dphi))])
        M = [[None] * 7 for _ in range(7)]
        for a in range(7):
            for b in range(a + 1):
                M[a][b] = M[b][a] = keep(_add(_dot(rows[a], rows[b]), damping2 if a == b else 0.0))
        L, d = linalg.ldl(M, self.floor, keep)  # floor > 0: every pivot floored, as before
        y = _ldl_solve(L, d, res, keep)
        dq = keep([_dot([y[r] for r in range(7)], [rows[r][i] for r in range(7)]) for i in range(7)])
        big = functools.reduce(jnp.maximum, [jnp.abs(x) for x in dq])
        scale = jnp.minimum(1.0, cap / jnp.maximum(big, 1e-12))
        q_new = [q[i] + scale * dq[i] for i in range(7)]
        det = functools.reduce(lambda a, b: a * b, d[:6])
        full = functools.reduce(lambda a, b: a & b, [x > self.floor for x in d[:6]])
        mm = jnp.where(full & (det > self.floor), jnp.sqrt(jnp.where(full, det, 1.0)), 0.0)
        pos2 = e[0] * e[0] + e[1] * e[1] + e[2] * e[2]
        rot2 = e[3] * e[3] + e[4] * e[4] + e[5] * e[5]
        margin = keep(self.margin(q))
        o = self.opt
        reached = (pos2 <= o.pos_tol**2) & (rot2 <= o.rot_tol**2)
        loose = (pos2 <= (o.walk_slack * o.pos_tol) ** 2) & (rot2 <= (o.walk_slack * o.rot_tol) ** 2)
        mm = keep(mm)
        return _Iterate(
            q_step=jnp.stack(keep(q_new)),
            phi=keep(phi),
            mm=mm,
            margin=margin,
            reached=reached,
            loose=loose,
            score=keep(jnp.where(reached & (margin >= 0), mm, -1.0)),
            merit=keep(jnp.where(reached, mm + o.limit_penalty * jnp.minimum(margin, 0.0), -1.0)),
        )


# The schedule of table_cell's one loop: what each iteration does with the kinematics it evaluates.
(_CONVERGE, _WALK0, _WALK, _NEWTON, _ANCHOR_BEST, _ANCHOR_NEAR, _X1, _X2, _GOLDEN, _LAST, _FINAL) = range(11)
_GR = float((np.sqrt(5.0) - 1.0) / 2.0)


def _schedule(o: TableOptions) -> np.ndarray:
    """The kind of each iteration of :func:`table_cell`'s loop."""
    kind = [_CONVERGE] * o.n_converge
    for j in range(o.n_swivel):
        kind.append(_WALK0 if j == 0 else _WALK)
        if j < o.n_swivel - 1:
            kind += [_NEWTON] * o.n_newton
    for anchor in (_ANCHOR_BEST, _ANCHOR_NEAR):  # two refinements, each segment a restart + n_refine correctors
        for seg in [anchor, _X1, _X2] + [_GOLDEN] * o.n_golden:
            kind += [seg] + [_NEWTON] * o.n_refine
    kind += [_LAST, _FINAL]
    return np.asarray(kind, np.int32)


def _search(rpy, l, A: _ArmNumbers, o: TableOptions):
    """table_cell on lanes: ``rpy`` (3 lanes), ``l`` (lanes) → (mm (lanes), q (7 lanes))."""
    c = _Cell(rpy, l, A, o)
    kinds = jnp.asarray(_schedule(o))
    dphi = 2.0 * np.pi / o.n_swivel
    zero = jnp.zeros_like(l)
    q0 = jnp.stack(c.rest(l))  # postures are carried as (7, lanes) arrays: one select for all seven joints
    state = dict(
        q=q0, phi_t=zero, best=zero - 1.0, best_q=q0, best_phi=zero, near=zero - 1.0, near_q=q0, near_phi=zero,
        widest=zero - np.inf, widest_q=q0, widest_phi=zero, second=zero, a=zero, b=zero, x1=zero, x2=zero,
        f1=zero - 1.0, f2=zero - 1.0, slot1=zero, mm=zero,
    )  # fmt: skip

    def upd(s, **kw):
        return {**s, **kw}

    def where(cond, s, **kw):
        return {k: (_sel(cond, kw[k], v) if k in kw else v) for k, v in s.items()}

    # Each branch gets the state and what the iteration evaluated at s["q"] (see _Cell.iterate) and returns
    # the next state. "best" is the best strictly feasible posture (walk samples, scored at looser
    # tolerances, are only candidates); "near" the walk sample of highest MM just outside the limits
    # (margin in (−near_margin, 0)), where a narrow feasible interval may lie between two samples;
    # "widest" the sample of widest margin, where the first refinement starts if no sample is feasible.
    def converge(s, it):
        return upd(s, q=it.q_step)

    newton = converge

    def walk0(s, it):  # the first sample sets the swivel origin
        return walk(upd(s, phi_t=it.phi), it)

    def walk(s, it):
        s = where(it.score > s["best"], s, best=it.score, best_q=s["q"], best_phi=s["phi_t"])
        near = it.loose & (it.margin < 0) & (it.margin > -o.near_margin) & (it.mm > s["near"])
        s = where(near, s, near=it.mm, near_q=s["q"], near_phi=s["phi_t"])
        s = where(it.loose & (it.margin > s["widest"]), s, widest=it.margin, widest_q=s["q"], widest_phi=s["phi_t"])
        return upd(s, q=it.q_step, phi_t=s["phi_t"] + dphi)

    def anchor_best(s, it):  # refine around the best walk sample: restart there; scores from here on are strict
        none = s["best"] < 0
        q, phi = _sel(none, s["widest_q"], s["best_q"]), jnp.where(none, s["widest_phi"], s["best_phi"])
        return upd(s, q=q, best_q=q, phi_t=phi, best_phi=phi, best=zero - 1.0)

    def anchor_near(s, it):  # file the last point of the first refinement, refine around the near sample
        s = file(s, it)
        return upd(s, q=s["near_q"], phi_t=s["near_phi"], second=zero + 1.0)

    def anchor(s):  # where a segment restarts: the best posture so far, in the second refinement the near one
        return _sel(s["second"] > 0.5, s["near_q"], s["best_q"])

    def keep_best(s, it):
        return where(it.score > s["best"], s, best=it.score, best_q=s["q"], best_phi=s["phi_t"])

    def x1(s, it):  # file the polished anchor, restart at x1 of the golden section around it
        s = keep_best(s, it)
        a, b = s["phi_t"] - dphi, s["phi_t"] + dphi
        x_1, x_2 = b - _GR * (b - a), a + _GR * (b - a)
        return upd(s, a=a, b=b, x1=x_1, x2=x_2, q=anchor(s), phi_t=x_1, slot1=zero + 1.0)

    def file(s, it):
        """File the golden-section point that ends here (slot x1 or x2, by its merit) and keep the best."""
        slot1 = s["slot1"] > 0.5
        s = where(slot1, s, f1=it.merit)
        s = where(~slot1, s, f2=it.merit)
        return keep_best(s, it)

    def restart(s, it):  # the point just evaluated if it reached the pose (the closest), else the anchor
        return _sel(it.loose, s["q"], anchor(s))

    def x2(s, it):
        q = restart(s, it)
        s = file(s, it)
        return upd(s, q=q, phi_t=s["x2"], slot1=zero)

    def golden(s, it):
        q = restart(s, it)
        s = file(s, it)
        left = s["f1"] > s["f2"]  # the maximum lies in [a, x2]: evaluate a new x1; else in [x1, b]: a new x2
        b_l, a_r = s["x2"], s["x1"]
        x_l, x_r = b_l - _GR * (b_l - s["a"]), a_r + _GR * (s["b"] - a_r)
        s_l = upd(s, b=b_l, x2=s["x1"], f2=s["f1"], x1=x_l, phi_t=x_l)
        s_r = upd(s, a=a_r, x1=s["x2"], f1=s["f2"], x2=x_r, phi_t=x_r)
        return upd(where(left, s_r, **s_l), q=q, slot1=jnp.where(left, zero + 1.0, zero))

    def last(s, it):  # file the last point; go to the best posture
        s = file(s, it)
        return upd(s, q=s["best_q"])

    def final(s, it):  # its exact MM if the pose is reached at the strict tolerances; its flip within the limits
        q = [jnp.clip(x, lo, hi) for x, lo, hi in zip(c.variant(list(s["q"])), A.lo, A.hi)]
        return upd(s, mm=jnp.where((s["best"] > 0) & it.reached, it.mm, 0.0), q=jnp.stack(q))

    branches = (converge, walk0, walk, newton, anchor_best, anchor_near, x1, x2, golden, last, final)

    def body(t, s):
        kind = kinds[t]
        walking = (kind == _WALK0) | (kind == _WALK)

        def pick(cond, a, b):  # a scalar of the lanes' dtype
            return jnp.where(cond, a, b).astype(l.dtype)

        it = c.iterate(
            [s["q"][i] for i in range(7)],
            s["phi_t"] + pick(walking, dphi, 0.0),  # a walk sample steps on by dphi
            pick(kind == _CONVERGE, 0.0, 1.0),
            pick(kind == _CONVERGE, 0.02**2, pick(kind == _FINAL, 1e-30, 1e-6)),
            pick(kind == _WALK, 1.0, 0.5),
        )
        return lax.switch(kind, branches, s, it)

    s = lax.fori_loop(0, int(kinds.shape[0]), body, state)
    return s["mm"], [s["q"][i] for i in range(7)]


@full_precision
def table_cell(rpy: jax.Array, l: jax.Array, arm, options: TableOptions = TableOptions()):
    """Best (mm, q) for one grid cell: hand at (0, 0, −l), orientation ``rot_xyz(rpy)``.

    The self-motion of a 7-DOF arm at a fixed hand pose is a loop, parametrised here by the swivel
    angle of the elbow about the shoulder–wrist axis. The search, one loop of fixed length
    (:func:`_schedule`), each iteration one evaluation of the kinematics:

    1. damped least squares from a rest posture onto the pose, ignoring the joint limits;
    2. a walk once round the loop in ``n_swivel`` equal swivel steps (Gauss–Newton on the pose plus
       the swivel angle), scoring each sample by its MM if it, or a flipped equivalent
       (:class:`TableOptions`), is within the limits, else −1;
    3. the best sample polished, then a golden-section search on the swivel angle within one step
       either side of it, on MM + ``limit_penalty`` · min(margin, 0): continuous across the limits, so
       it also converges onto a maximum that lies on a joint limit;
    4. the same around the sample of highest MM just outside the limits (``near_margin``), for a
       feasible interval narrower than a swivel step.

    The result is the best strictly feasible posture evaluated (docs/derivations.md#search-over-the-self-motion).
    ``rpy`` (..., 3) and ``l`` (...) may carry leading batch axes (every operation is elementwise);
    returns ``(mm (...), q (..., 7))``, mm = 0 where no posture is feasible. ``arm`` with concrete
    (NumPy) leaves is folded into the program, as :func:`build_table` passes it; a traced one works too.
    """
    rpy = jnp.asarray(rpy)
    l = jnp.asarray(l, rpy.dtype)
    mm, q = _search([rpy[..., k] for k in range(3)], l, _ArmNumbers(arm), options)
    return mm, jnp.stack(q, axis=-1)


def grid_cells(distances, angles) -> tuple[np.ndarray, np.ndarray]:
    """The table's cells in storage order: (rpy (C, 3) rad, l (C,) m), C = A³·L, float32."""
    d = np.asarray(distances, np.float32)
    a = np.asarray(angles, np.float32)
    R, P, Y, L = np.meshgrid(a, a, a, d, indexing="ij")
    return np.stack([R.ravel(), P.ravel(), Y.ravel()], axis=-1), L.ravel()


def build_table(
    robot: HumanoidModel,
    hand: Hand = "right",
    distances=None,
    angles=DEFAULT_ANGLES,
    chunk: int = 2048,
    progress: bool = True,
    devices: Devices = None,
) -> ReachTable:
    """Build the reach table by one jitted computation over all cells (:func:`table_cell` on lanes, chunked
    for progress). The left hand's table is the right arm's at mirrored orientations (exact mirror images).

    ``devices`` splits each chunk over several devices (:mod:`reach_jax._util.sharding`).
    """
    check_hand(hand)
    sharding.resolve_devices(devices)
    arm = robot.arm  # the right arm; for the left hand, at the mirrored orientation:
    d = np.asarray(default_distances(robot) if distances is None else distances, np.float32)
    a = np.asarray(angles, np.float32)
    rpy, ls = grid_cells(d, a)
    if hand == "left":
        # The left arm at q is the mirror image of the right arm at q (ArmChain.mirrored), and the mirror
        # through the x–z plane takes R_x(r) R_y(p) R_z(y) to R_x(−r) R_y(p) R_z(−y): the left cell (r, p, y, l)
        # is the right arm's cell (−r, p, −y, l), with the same joint angles. So the two tables are exact
        # mirror images of each other (a symmetric two-hand task stays symmetric).
        rpy = rpy * np.asarray([-1.0, 1.0, -1.0], np.float32)
    n = ls.shape[0]
    pad = (-n) % chunk
    rpy = np.concatenate([rpy, np.repeat(rpy[-1:], pad, 0)])
    ls = np.concatenate([ls, np.repeat(ls[-1:], pad, 0)])
    options = TableOptions(flips=spherical_triples(arm))
    # The arm's numbers are folded into the program (closed over, not arguments): see _ArmNumbers.
    arm_np = jax.tree_util.tree_map(lambda x: np.asarray(x, np.float32), arm)
    cell = jax.jit(lambda rpy, l: table_cell(rpy, l, arm_np, options))
    mms, qs = [], []
    from reach_jax._util.progress import progress_bar

    with progress_bar(total=n, description=f"reach table ({hand})", enabled=progress) as bar:
        for s in range(0, n + pad, chunk):
            mm, q = sharding.call(cell, [jnp.asarray(rpy[s : s + chunk]), jnp.asarray(ls[s : s + chunk])], [], devices)
            mms.append(np.asarray(mm))
            qs.append(np.asarray(q))
            bar.advance(min(chunk, n - s))
    shape = (a.size, a.size, a.size, d.size)
    return ReachTable(
        distances=jnp.asarray(d),
        angles=jnp.asarray(a),
        mm=jnp.asarray(np.concatenate(mms)[:n].reshape(shape)),
        q=jnp.asarray(np.concatenate(qs)[:n].reshape(shape + (7,))),
        hand=hand,
        robot_key=robot.fingerprint(),
    )


def _cache_key(robot: HumanoidModel, hand: str, distances, angles) -> str:
    h = hashlib.sha256()
    h.update(f"v{TABLE_VERSION}|{robot.fingerprint()}|{hand}|".encode())
    h.update(np.asarray(distances, np.float64).tobytes() + np.asarray(angles, np.float64).tobytes())
    return h.hexdigest()[:20]


def save_table(table: ReachTable, path) -> pathlib.Path:
    """Write ``table`` to ``path`` exactly as named (NumPy's ``.npz`` format; no suffix is added); return the path."""
    path = pathlib.Path(path)
    with path.open("wb") as f:
        _write_npz(table, f)
    return path


def _write_npz(table: ReachTable, f) -> None:
    np.savez_compressed(
        f,
        distances=np.asarray(table.distances),
        angles=np.asarray(table.angles),
        mm=np.asarray(table.mm),
        q=np.asarray(table.q),
        hand=np.array(table.hand),
        robot_key=np.array(table.robot_key),
        version=np.array(TABLE_VERSION),
    )


def load_table(path) -> ReachTable:
    """Load a table written by :func:`save_table`; raise :class:`TableError` if corrupt or stale."""
    try:
        with np.load(path) as z:
            if int(z["version"]) != TABLE_VERSION:
                raise TableError(f"{path}: table format v{int(z['version'])}, expected v{TABLE_VERSION}")
            t = ReachTable(
                distances=jnp.asarray(z["distances"]),
                angles=jnp.asarray(z["angles"]),
                mm=jnp.asarray(z["mm"]),
                q=jnp.asarray(z["q"]),
                hand=str(z["hand"]),
                robot_key=str(z["robot_key"]),
            )
    except (OSError, KeyError, ValueError) as e:
        raise TableError(f"cannot read reach table {path}: {e}") from e
    if t.mm.shape != (t.angles.size,) * 3 + (t.distances.size,):
        raise TableError(f"{path}: inconsistent table shapes")
    return t


def reach_table(
    robot: HumanoidModel,
    hand: Hand = "right",
    *,
    distances=None,
    angles=DEFAULT_ANGLES,
    cache: bool = True,
    progress: bool = True,
    devices: Devices = None,
) -> ReachTable:
    """The reach table for ``robot`` and ``hand``: loaded from the on-disk cache or built and cached.

    The cache key hashes every robot parameter, the hand, the grids and the
    table format version, so a changed robot never reuses a stale table.
    """
    check_hand(hand)
    robot.validate()
    distances = default_distances(robot) if distances is None else distances
    path = cache_dir() / f"table_{robot.name}_{hand}_{_cache_key(robot, hand, distances, angles)}.npz"
    if cache and path.exists():
        try:
            return load_table(path).check(robot, hand)
        except TableError:
            pass  # stale or corrupt: rebuild below
    table = build_table(robot, hand, distances, angles, progress=progress, devices=devices)
    if cache:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f"{path.stem}.{os.getpid()}.tmp")  # per process: two builders never share a file
        save_table(table, tmp)
        os.replace(tmp, path)
    return table


# ----------------------------------------------------------------------------- lookup


def _interp_weights(grid: jax.Array, x: jax.Array):
    """Index i and weight w with x ≈ (1 − w) grid[i] + w grid[i+1], clamped to the grid."""
    x = jnp.clip(x, grid[0], grid[-1])
    i = jnp.clip(jnp.searchsorted(grid, x, side="right") - 1, 0, grid.shape[0] - 2)
    w = (x - grid[i]) / (grid[i + 1] - grid[i])
    return i, w


def mm_curve(table: ReachTable, rpy: jax.Array) -> jax.Array:
    """(L,) best manipulability over distance at orientation ``rpy`` (3,) rad, trilinear in orientation."""
    out = 0.0
    idx = [_interp_weights(table.angles, rpy[k]) for k in range(3)]
    for cr in (0, 1):
        for cp in (0, 1):
            for cy in (0, 1):
                w = 1.0
                sel = []
                for c, (i, wk) in zip((cr, cp, cy), idx):
                    w = w * (wk if c else 1.0 - wk)
                    sel.append(i + c)
                out = out + w * table.mm[sel[0], sel[1], sel[2]]
    return out


def lookup_l0(table: ReachTable, mm_des: jax.Array, rpy: jax.Array):
    """Inverse of eq. 2.3: the largest distance l0 (m) whose best manipulability ≥ ``mm_des``.

    Returns:
        ``(l0, ok)``: ``ok`` is False when ``mm_des`` exceeds every entry of the
        curve at this orientation (``Status.MM_TOO_HIGH``); l0 is then the
        distance of the curve's maximum, never NaN.
    """
    l0, ok, _ = _far_end(mm_curve(table, rpy), table.distances, mm_des)
    return l0, ok


def _far_end(curve: jax.Array, d: jax.Array, mm_des: jax.Array):
    """(l0, ok, k): :func:`lookup_l0` on the curve (L,) over the distances ``d`` (L,); k: the last grid
    index above ``mm_des`` (the curve's maximum when none is)."""
    above = curve >= mm_des
    ok = jnp.any(above)
    k = jnp.where(ok, d.shape[0] - 1 - jnp.argmax(above[::-1]), jnp.argmax(curve))
    # Interpolate the crossing between k and k + 1 (the curve falls below mm_des after k).
    k1 = jnp.minimum(k + 1, d.shape[0] - 1)
    m0, m1 = curve[k], curve[k1]
    denom = m0 - m1
    safe = (k1 > k) & (denom > 0)
    t = jnp.where(safe, (m0 - mm_des) / jnp.where(safe, denom, 1.0), 0.0)
    t = jnp.where(ok, jnp.clip(t, 0.0, 1.0), 0.0)
    return d[k] + t * (d[k1] - d[k]), ok, k


def lookup_band(table: ReachTable, mm_des: jax.Array, rpy: jax.Array):
    """The distance band of eq. 2.3: every shoulder-to-hand distance whose best manipulability ≥ ``mm_des``.

    The band is the run of grid distances above ``mm_des`` that ends at :func:`lookup_l0`'s distance
    (the paper's l0, its far end), with both ends interpolated where the curve crosses ``mm_des``. Its
    near end stops at the table's shortest distance: nothing is known below it.

    Returns:
        ``(l_lo, l_hi, ok)`` in metres; ``ok`` as for :func:`lookup_l0` (False: ``MM_TOO_HIGH``, and
        both ends are the distance of the curve's maximum).
    """
    curve, d = mm_curve(table, rpy), table.distances
    l_hi, ok, k_hi = _far_end(curve, d, mm_des)
    idx = jnp.arange(d.shape[0])
    gap = (curve < mm_des) & (idx < k_hi)  # cells below mm_des on the near side of the far end
    k_lo = jnp.where(jnp.any(gap), jnp.max(jnp.where(gap, idx, -1)) + 1, 0)
    # Interpolate the crossing between k_lo − 1 (below mm_des) and k_lo (above) when k_lo > 0.
    km = jnp.maximum(k_lo - 1, 0)
    m0, m1 = curve[km], curve[k_lo]
    safe = (k_lo > 0) & (m1 > m0)
    t = jnp.where(safe, (mm_des - m0) / jnp.where(safe, m1 - m0, 1.0), 1.0)
    l_lo = d[km] + jnp.clip(t, 0.0, 1.0) * (d[k_lo] - d[km])
    l_lo = jnp.where(ok, jnp.minimum(l_lo, l_hi), l_hi)
    return l_lo, l_hi, ok


def nearest_q(table: ReachTable, rpy: jax.Array, l0: jax.Array) -> jax.Array:
    """(7,) the table's best joint angles at the grid cell nearest to (rpy, l0)."""
    ids = [jnp.argmin(jnp.abs(table.angles - rpy[k])) for k in range(3)]
    il = jnp.argmin(jnp.abs(table.distances - l0))
    return table.q[ids[0], ids[1], ids[2], il]
