"""What the viewer computes, without a browser: one warm posture query per drag, and a workspace batch.

:class:`PostureQuery` wraps the batched entry points of :mod:`reach_jax.batch` for one target at a time. It
compiles once at start (:meth:`PostureQuery.warm`), then each call is a warm, padded 64-lane program: the
query the viewer re-runs on every move of the target gizmo or slider. Its :class:`Answer` carries what the
scene draws, in world coordinates (m): the stick figure of the simplified model (paper Fig. 2), each hand's
translational manipulability ellipsoid, the status and the solve time. A lane without a valid posture is
answered by the standing posture with hanging arms and ``ok=False``, never by the previous posture.
"""

from __future__ import annotations

import dataclasses
import time

import jax
import numpy as np

from reach_jax.errors import InvalidParameterError, UnknownNameError

ROBOTS = ("drc-hubo", "g1", "apollo")
"""Robots the viewer shows: the paper's simplified DRC-Hubo, and two MuJoCo Menagerie humanoids (their meshes)."""

HAND_MODES = ("right", "left", "both")
"""Which hands reach: one, or both at once (one pelvis posture, :func:`~reach_jax.batch.select_postures_two_hands`)."""

ELLIPSOID_SCALE = 0.3
"""Drawn semi-axis (m) per unit singular value of the palm's linear Jacobian (m/rad): the palm's reach in
each direction for 0.3 rad/s of joint speed (a unit-norm joint velocity would draw it larger than the arm)."""


@dataclasses.dataclass(frozen=True)
class Answer:
    """One query's result, ready to draw (NumPy, world frame, m and rad).

    Attributes:
        status: the :class:`~reach_jax.status.Status` name (``BELOW_FLOOR`` for a target under the floor,
            which is not solved). ok: a valid posture. meaning: one line for the status.
        theta: (3,) pelvis tasks θ1 (m), θ2, θ3 (rad); zeros when not ok.
        q: hand name -> (7,) arm angles (rad); zeros (a hanging arm) when not ok.
        mm: hand name -> achieved manipulability √det(JJᵀ) (eq. 2.1); NaN when not ok.
        hand_error: hand name -> palm position error (m); NaN when not ok.
        points: :func:`reach_jax.plotting.skeleton` of the drawn posture.
        ellipsoids: hand name -> (centre (3,), axes (3, 3)): the columns are the semi-axes (m) of the palm's
            linear-velocity ellipsoid J_v J_vᵀ, scaled by :data:`ELLIPSOID_SCALE`; only for reaching hands
            of a valid posture.
        targets: hand name -> (3,) the target asked for. solve_ms: wall time of the query (ms).
        qpos: a Menagerie robot's whole-body posture (nq,) (the keyframe when not ok); None for DRC-Hubo.
    """

    status: str
    ok: bool
    meaning: str
    theta: np.ndarray
    q: dict
    mm: dict
    hand_error: dict
    points: dict
    ellipsoids: dict
    targets: dict
    solve_ms: float
    qpos: np.ndarray | None = None

    def summary(self) -> str:
        """One line for the status panel."""
        if not self.ok:
            return f"{self.status}: {self.meaning}"
        mm = ", ".join(f"{h} {v:.4f}" for h, v in self.mm.items())
        return f"{self.status}: manipulability {mm} ({self.solve_ms:.0f} ms)"


def robot_by_name(name: str):
    """The :class:`~reach_jax.robot.HumanoidModel` of a name of :data:`ROBOTS`."""
    if name == "drc-hubo":
        from reach_jax.robot import drc_hubo

        return drc_hubo()
    if name in ROBOTS:
        from reach_jax.humanoid import PRESETS

        return PRESETS[name]()
    raise UnknownNameError(f"robot: {name!r} is not one of {ROBOTS}")


class PostureQuery:
    """Warm, one-target posture queries on a robot (default DRC-Hubo).

    Args:
        robot: a name of :data:`ROBOTS` or a :class:`~reach_jax.robot.HumanoidModel`. A model from an MJCF
            (G1, Apollo) is also posed whole-body (:class:`~reach_jax.viewer.body.MeshBody`) and reaches with
            one hand at a time.
        dtype: float dtype of the queries (float32: the speed the viewer needs).
    """

    def __init__(self, robot=None, dtype=np.float32):
        if robot is None or isinstance(robot, str):
            robot = robot_by_name(robot or "drc-hubo")
        self.robot = robot.validate()
        self.dtype = np.dtype(dtype)
        self._tables = {}  # built when a query first needs them (the right one just below)
        self.body = None
        if self.robot.source is not None:
            from reach_jax.viewer.body import MeshBody

            self.body = MeshBody(self.robot)
        self.hand_modes = HAND_MODES if self.body is None else ("right", "left")
        best = float(np.max(np.asarray(self.table("right").mm)))
        self.mm_max = best
        """The table's largest manipulability (the most a query may ask)."""
        self.mm_default = 0.04 if self.robot.source is None else round(0.7 * best, 4)
        """mm_des at start: the paper's 0.04 for DRC-Hubo, 70 % of the table's best for a Menagerie robot."""

    def table(self, hand: str):
        """The reach table of ``hand`` (eq. 2.3), built or loaded from the cache the first time it is asked for."""
        if hand not in self._tables:
            from reach_jax.table import reach_table

            self._tables[hand] = reach_table(self.robot, hand)
        return self._tables[hand]

    def reach(self) -> float:
        """The longest shoulder-to-palm distance of the table (m)."""
        return float(np.max(np.asarray(self.table("right").distances)))

    def default_target(self, hand: str = "right") -> np.ndarray:
        """A target in front of and below the shoulder at 80 % of the arm's reach, reachable standing (m)."""
        from reach_jax.kinematics import shoulder_position

        sh = np.asarray(shoulder_position(np.zeros(3, np.float32), self.robot, hand), np.float64)
        return sh + 0.8 * self.reach() * np.array([0.8, 0.0, -0.6])

    def warm(self, hands=HAND_MODES) -> float:
        """Compile the programs a query runs for the hand modes ``hands``; returns the seconds it took."""
        t0 = time.perf_counter()
        for hand in hands:
            self.solve({h: self.default_target(h) for h in ("right", "left")}, hand=hand, mm_des=self.mm_default)
        self.skeleton(np.zeros(3), {})  # the drawing's program (a standing answer draws it too)
        return time.perf_counter() - t0

    def solve(self, targets: dict, hand: str = "right", mm_des: float | None = None, weights=(1.0, 1.0, 1.0)) -> Answer:
        """The posture for ``targets`` (hand name -> (3,) m) with the hands of ``hand`` reaching.

        Raises :class:`~reach_jax.errors.UnknownNameError` for an unknown hand mode and
        :class:`~reach_jax.errors.InvalidParameterError` for mm_des ≤ 0 or weights that are not positive;
        a target under the floor or out of reach is an answer with ``ok=False``, not an error.
        """
        from reach_jax.batch import select_postures, select_postures_two_hands
        from reach_jax.status import Status

        if hand not in self.hand_modes:
            raise UnknownNameError(f"hand: {hand!r} is not one of {self.hand_modes} for {self.robot.name}")
        mm_des = self.mm_default if mm_des is None else float(mm_des)
        if not (np.isfinite(mm_des) and mm_des > 0):
            raise InvalidParameterError(f"mm_des={mm_des!r} must be a finite manipulability > 0")
        w = np.asarray(weights, np.float64)
        if w.shape != (3,) or not np.all(np.isfinite(w)) or np.any(w <= 0):
            raise InvalidParameterError(f"weights={weights!r} must be three finite W_S > 0")
        hands = ("right", "left") if hand == "both" else (hand,)
        tgt = {h: np.array(targets[h], np.float64).reshape(3) for h in hands}  # copies: the answer keeps them
        t0 = time.perf_counter()
        bad = [h for h in hands if not np.isfinite(tgt[h]).all()]
        if bad:
            return self.standing(tgt, "NONFINITE_INPUT", f"the {' and '.join(bad)} target is not finite", t0)
        low = [h for h in hands if tgt[h][2] <= 0.0]
        if low:
            return self.standing(tgt, "BELOW_FLOOR", f"the {' and '.join(low)} target is under the floor (z ≤ 0)", t0)
        cast = lambda x: np.asarray(x, self.dtype)  # noqa: E731
        if hand == "both":
            sol = select_postures_two_hands(cast(tgt["right"][None]), cast(tgt["left"][None]), mm_des,
                                               robot=self.robot, tables=(self.table("right"), self.table("left")),
                                               weights=cast(w))  # fmt: skip
        else:
            sol = select_postures(cast(tgt[hand][None]), mm_des, robot=self.robot, hand=hand,
                                  table=self.table(hand), weights=cast(w))  # fmt: skip
        jax.block_until_ready(sol.status)
        status = Status(int(np.asarray(sol.status)[0]))
        if not Status.is_ok(status.value):
            return self.standing(tgt, status.name, status.meaning, t0)
        theta = np.asarray(sol.theta, np.float64)[0]
        q_arm = np.asarray(sol.q_arm, np.float64)[0].reshape(len(hands), 7)
        q = {h: q_arm[j] for j, h in enumerate(hands)}
        mm = np.asarray(sol.mm, np.float64)[0].reshape(len(hands))
        err = np.broadcast_to(np.asarray(sol.hand_error, np.float64)[0], (len(hands),))  # two hands: the worse
        g = _geometry(*self._f32(theta, q), self.robot)
        points = _points(g)
        ell = {h: _ellipsoid(g, h) for h in hands}
        qpos = None if self.body is None else self.body.posture(theta, q[hand], tgt[hand], hand)
        return Answer(status.name, True, status.meaning, theta, q, dict(zip(hands, mm.tolist())),
                      dict(zip(hands, err.tolist())), points, ell, tgt, 1e3 * (time.perf_counter() - t0),
                      qpos)  # fmt: skip

    def workspace(self, n: int = 10_000, hand: str = "right", mm_des: float | None = None, seed: int = 0):
        """``n`` random targets in a box around the shoulder, solved in one batch.

        Returns ``(targets (n, 3) m, status (n,) int codes, mm (n,))``, mm NaN where no valid posture.
        """
        from reach_jax.batch import select_postures
        from reach_jax.status import Status

        if hand not in ("right", "left"):
            raise UnknownNameError(f"workspace hand: {hand!r} is not 'right' or 'left'")
        if not isinstance(n, (int, np.integer)) or n < 1:
            raise InvalidParameterError(f"workspace size n={n!r} must be a positive integer")
        mm_des = self.mm_default if mm_des is None else float(mm_des)
        c, r = self.default_target(hand), self.reach()
        rng = np.random.default_rng(seed)
        pts = c + r * rng.uniform([-1.0, -1.2, -1.3], [1.0, 1.2, 1.0], (int(n), 3))
        pts[:, 2] = np.maximum(pts[:, 2], 0.02)
        sol = select_postures(pts.astype(self.dtype), mm_des, robot=self.robot, hand=hand, table=self.table(hand))
        jax.block_until_ready(sol.status)
        status = np.asarray(sol.status)
        mm = np.where(Status.is_ok(status), np.asarray(sol.mm, np.float64), np.nan)
        return pts, status, mm

    def _f32(self, theta, q: dict):
        import jax.numpy as jnp

        z = np.zeros(7)
        f = lambda x: jnp.asarray(np.asarray(x, np.float32))  # noqa: E731
        return f(theta), f(q.get("right", z)), f(q.get("left", z))

    def skeleton(self, theta, q: dict) -> dict:
        """The stick figure (:func:`reach_jax.plotting.skeleton`) of pelvis tasks ``theta`` and arms ``q`` (hand name
        -> (7,); a missing hand hangs), as NumPy (m, world frame)."""
        return _points(_geometry(*self._f32(theta, q), self.robot))

    def standing(self, tgt: dict, status: str, meaning: str, t0: float) -> Answer:
        """The answer without a posture: standing, arms hanging, ``ok=False``; ``t0``: the query's start."""
        nan = {h: float("nan") for h in tgt}
        z = np.zeros(3)
        points = self.skeleton(z, {})
        qpos = None if self.body is None else self.body.home()
        return Answer(status, False, meaning, z, {h: np.zeros(7) for h in tgt}, nan, dict(nan), points, {}, tgt,
                      1e3 * (time.perf_counter() - t0), qpos)  # fmt: skip


def _geometry_impl(theta, q_right, q_left, robot):
    from reach_jax.kinematics import arm_frames, arm_jacobian, shoulder_transform
    from reach_jax.plotting import skeleton

    out = {"points": skeleton(theta, q_right, q_left, robot)}
    for h, q in (("right", q_right), ("left", q_left)):
        arm = robot.arm_for(h)
        out[h] = (shoulder_transform(theta, robot, h), arm_jacobian(q, arm)[:3], arm_frames(q, arm)[2])
    return out


_geometry = jax.jit(_geometry_impl)
"""The drawn geometry of a posture in one compiled call (eagerly it is ~100 small ops: ~0.1 s)."""


def _points(g: dict) -> dict:
    return {k: np.asarray(v, np.float64) for k, v in g["points"].items()}


def _ellipsoid(g: dict, hand: str) -> tuple[np.ndarray, np.ndarray]:
    T, Jv, palm = (np.asarray(x, np.float64) for x in g[hand])
    U, s, _ = np.linalg.svd(Jv)
    return T[:3, 3] + T[:3, :3] @ palm, T[:3, :3] @ U * (s * ELLIPSOID_SCALE)
