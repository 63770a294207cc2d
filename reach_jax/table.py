"""The reach table g of eq. 2.3 (paper Fig. 3) and its inverse lookup l0(MM_des, orientation).

For a hand straight below the shoulder (the arm's rest direction −z) at
distance l, with hand orientation R_x(r) R_y(p) R_z(y) relative to the "reach
frame" (see :func:`reach_jax.arm.reach_rotation`), the table stores the best
manipulability over the arm's self-motion within joint limits, found by a
batched IK with null-space manipulability ascent from several seeds
(not by sampling), and the joint angles that achieve it.

The inverse lookup returns the *largest* distance whose best manipulability
is at least MM_des (the arm reaches as far as it can while keeping the
requested manipulability), linearly interpolated, differentiable in MM_des
and in the orientation.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import pathlib

import jax
import jax.numpy as jnp
import numpy as np

from reach_jax import sharding
from reach_jax.arm import ArmIKOptions, best_of_seeds
from reach_jax.cache import cache_dir
from reach_jax.errors import TableError
from reach_jax.kinematics import rot_xyz
from reach_jax.linalg import full_precision
from reach_jax.robot import Hand, HumanoidModel, check_hand
from reach_jax.sharding import Devices

TABLE_VERSION = 1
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


@full_precision
def _rest_seeds(l: jax.Array, arm) -> jax.Array:
    """(4, 7) seeds for a hand at distance ``l`` straight below the shoulder (elbow by the law of cosines)."""
    a = jnp.linalg.norm(arm.offsets[3])
    b = jnp.linalg.norm(arm.offsets[4])
    w = jnp.clip(l - jnp.linalg.norm(arm.offsets[7]), jnp.abs(a - b) + 1e-3, a + b - 1e-3)
    bend = jnp.pi - jnp.arccos(jnp.clip((a * a + b * b - w * w) / (2 * a * b), -1.0, 1.0))
    elbow = jnp.clip(-bend, arm.q_min[3], arm.q_max[3])
    base = jnp.zeros(7, l.dtype).at[3].set(elbow).at[0].set(-0.5 * elbow)
    return jnp.stack([base, base.at[2].set(1.2), base.at[2].set(-1.2), base.at[4].set(1.0).at[6].set(-1.0)])


@full_precision
def table_cell(rpy: jax.Array, l: jax.Array, arm, options: ArmIKOptions = ArmIKOptions(n_iter=70, n_polish=15)):
    """Best (mm, q) for one grid cell: hand at (0, 0, −l), orientation ``rot_xyz(rpy)``."""
    p = jnp.stack([jnp.zeros_like(l), jnp.zeros_like(l), -l])
    q, ok, mm, _ = best_of_seeds(p, rot_xyz(rpy), _rest_seeds(l, arm), arm, options)
    return jnp.where(ok, mm, 0.0), q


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
    """Build the reach table by one jitted, vmapped computation over all cells (chunked for progress).

    ``devices`` splits each chunk over several devices (:mod:`reach_jax.sharding`).
    """
    check_hand(hand)
    sharding.resolve_devices(devices)
    arm = robot.arm_for(hand)
    d = np.asarray(default_distances(robot) if distances is None else distances, np.float32)
    a = np.asarray(angles, np.float32)
    rpy, ls = grid_cells(d, a)
    n = ls.shape[0]
    pad = (-n) % chunk
    rpy = np.concatenate([rpy, np.repeat(rpy[-1:], pad, 0)])
    ls = np.concatenate([ls, np.repeat(ls[-1:], pad, 0)])
    arm32 = jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.float32), arm)
    cell = jax.jit(jax.vmap(table_cell, in_axes=(0, 0, None)))
    mms, qs = [], []
    from reach_jax._progress import progress_bar

    with progress_bar(total=n, description=f"reach table ({hand})", enabled=progress) as bar:
        for s in range(0, n + pad, chunk):
            mm, q = sharding.call(
                cell, [jnp.asarray(rpy[s : s + chunk]), jnp.asarray(ls[s : s + chunk])], [arm32], devices
            )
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
    curve = mm_curve(table, rpy)
    d = table.distances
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
    return d[k] + t * (d[k1] - d[k]), ok


def lookup_band(table: ReachTable, mm_des: jax.Array, rpy: jax.Array):
    """The distance band of eq. 2.3: every shoulder-to-hand distance whose best manipulability ≥ ``mm_des``.

    The band is the run of grid distances above ``mm_des`` that ends at :func:`lookup_l0`'s distance
    (the paper's l0, its far end), with both ends interpolated where the curve crosses ``mm_des``. Its
    near end stops at the table's shortest distance: nothing is known below it.

    Returns:
        ``(l_lo, l_hi, ok)`` in metres; ``ok`` as for :func:`lookup_l0` (False: ``MM_TOO_HIGH``, and
        both ends are the distance of the curve's maximum).
    """
    l_hi, ok = lookup_l0(table, mm_des, rpy)
    curve = mm_curve(table, rpy)
    d = table.distances
    idx = jnp.arange(d.shape[0])
    k_hi = jnp.where(ok, d.shape[0] - 1 - jnp.argmax((curve >= mm_des)[::-1]), jnp.argmax(curve))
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
