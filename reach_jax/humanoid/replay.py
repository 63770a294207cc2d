"""A removal run on file, to play back (``reach-jax remove-obstacle --replay run.npz``, ``reach-jax view --play``).

One lane of a :class:`~reach_jax.humanoid.removal.RemovalResult`: its times, the robot's ``qpos`` (the robot's
own coordinates, without the box's free joint), the box, the grasp gate, the sensed ZMP (eq. 3.3) and its margin,
and the support polygon, all in the posture frame (origin on the floor below the pelvis).
"""

from __future__ import annotations

import dataclasses
import pathlib

import numpy as np

from reach_jax.errors import InvalidParameterError

VERSION = 1
"""The file layout's version: :func:`load_replay` refuses other ones."""


@dataclasses.dataclass(frozen=True)
class Replay:
    """A removal to play back (NumPy, posture frame).

    Attributes:
        robot: the robot's name (``Unitree G1`` …). hand: the arm that lifted. mass: the box's mass, kg.
        success: the removal's verdict. t: (T,) s. qpos: (T, nq) the robot's joint positions.
        box: (T, 3) the box's centre, m. box_half: (3,) its half sizes, m. grip: (T,) grasp gate in [0, 1].
        zmp: (T, 2) sensed ZMP, m. margin: (T,) its distance inside the support polygon, m (> 0 inside).
        support: (K, 2) the support polygon at the reference, m.
    """

    robot: str
    hand: str
    mass: float
    success: bool
    t: np.ndarray
    qpos: np.ndarray
    box: np.ndarray
    box_half: np.ndarray
    grip: np.ndarray
    zmp: np.ndarray
    margin: np.ndarray
    support: np.ndarray


def from_result(res, lane: int = 0, mass: float | None = None) -> Replay:
    """Lane ``lane`` of a removal result (``mass``: the lane's box mass, kg, when known)."""
    sim, tr = res.sim, res.trace
    if not 0 <= lane < np.asarray(res.success).shape[0]:
        raise InvalidParameterError(f"lane {lane} is not a lane of this result ({np.asarray(res.success).shape[0]})")
    shift = np.array([sim.rig.origin[0], sim.rig.origin[1], 0.0])
    g = lambda x: np.asarray(x, np.float64)[lane]  # noqa: E731
    nq = sim.rig.m.nq
    t = np.asarray(tr.t, np.float64)
    return Replay(robot=sim.rig.robot.name, hand=sim.hand, mass=float("nan") if mass is None else float(mass),
                  success=bool(np.asarray(res.success)[lane]), t=t[lane] if t.ndim == 2 else t,
                  qpos=g(tr.qpos)[:, :nq], box=g(tr.box) - shift, box_half=np.asarray(sim.scene.box_half, np.float64),
                  grip=g(tr.grip), zmp=g(tr.zmp) - shift[:2], margin=g(tr.margin),
                  support=np.asarray(sim.rig.support, np.float64) - shift[:2])  # fmt: skip


def save_replay(path, replay: Replay) -> pathlib.Path:
    """Write ``replay`` to ``path`` (NumPy ``.npz``, compressed); returns the path."""
    path = pathlib.Path(path)
    fields = {f.name: getattr(replay, f.name) for f in dataclasses.fields(replay)}
    with path.open("wb") as f:  # a file object: np.savez would append ".npz" to another suffix
        np.savez_compressed(f, version=VERSION, **fields)
    return path


def load_replay(path) -> Replay:
    """Read a file of :func:`save_replay`; :class:`~reach_jax.errors.InvalidParameterError` on any other file."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise InvalidParameterError(f"replay {path}: no such file")
    names = [f.name for f in dataclasses.fields(Replay)]
    try:
        with np.load(path, allow_pickle=False) as z:
            if not hasattr(z, "files") or "version" not in z.files:
                raise ValueError("no layout version")
            version = int(np.asarray(z["version"]).item())
            if version != VERSION:
                raise InvalidParameterError(f"replay {path}: layout version {version}, this reach_jax reads {VERSION}")
            missing = [n for n in names if n not in z.files]
            if missing:
                raise InvalidParameterError(f"replay {path}: missing {missing}")
            out = {n: np.asarray(z[n]) for n in names}
        for n in ("robot", "hand"):
            out[n] = str(out[n].item())
        out["mass"], out["success"] = float(out["mass"].item()), bool(out["success"].item())
        for n in ("t", "qpos", "box", "box_half", "grip", "zmp", "margin", "support"):
            out[n] = np.asarray(out[n], np.float64)
    except InvalidParameterError:
        raise
    except Exception as e:  # any other file numpy can or cannot read: a one-line error, not a traceback
        raise InvalidParameterError(f"replay {path}: not a removal replay ({type(e).__name__}: {e})") from None
    r = Replay(**out)
    T = r.t.shape[0] if r.t.ndim == 1 else 0
    shapes_ok = (T >= 1 and r.qpos.ndim == 2 and r.qpos.shape[0] == T and r.box.shape == (T, 3)
                 and r.zmp.shape == (T, 2) and r.margin.shape == (T,) and r.grip.shape == (T,)
                 and r.box_half.shape == (3,) and r.support.ndim == 2 and r.support.shape[1] == 2
                 and r.support.shape[0] >= 3)  # fmt: skip
    if not shapes_ok:
        raise InvalidParameterError(f"replay {path}: arrays of different lengths or wrong shapes")
    if r.hand not in ("right", "left"):
        raise InvalidParameterError(f"replay {path}: hand {r.hand!r} is not 'right' or 'left'")
    return r
