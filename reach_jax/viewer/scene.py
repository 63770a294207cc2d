"""The viewer's geometry as plain arrays (NumPy, world frame, m): what :mod:`reach_jax.viewer.app` sends to viser.

Kept apart from viser so that what a drag draws is tested without a browser.
"""

from __future__ import annotations

import numpy as np

FOOT_SIZE = (0.22, 0.12)
"""Schematic sole length × width (m) drawn around each foot point of :func:`reach_jax.plotting.skeleton`."""

VALID_RGB = (40, 160, 90)
FAILED_RGB = (200, 60, 50)
STANDING_RGB = (150, 150, 150)


def skeleton_segments(points: dict) -> np.ndarray:
    """(S, 2, 3) line segments of the stick figure: the legs, the torso, the shoulder line and both arms."""
    segs = [(foot, points["hip"]) for foot in points["feet"]]
    segs.append((points["hip"], points["neck"]))
    segs.append((points["right_arm"][0], points["left_arm"][0]))
    for side in ("right_arm", "left_arm"):
        p = points[side]
        segs += [(p[i], p[i + 1]) for i in range(len(p) - 1)]
    return np.asarray(segs, np.float64)


def joint_points(points: dict) -> np.ndarray:
    """(K, 3) the points drawn as joints: hip, neck, and each arm's shoulder, seven joints and palm."""
    return np.concatenate([points["hip"][None], points["neck"][None], points["right_arm"], points["left_arm"]])


def rectangle(centre, length: float, width: float, z: float = 0.001) -> np.ndarray:
    """(4, 2, 3) the edges of an axis-aligned rectangle of ``length`` (x) × ``width`` (y) around ``centre``."""
    cx, cy = float(centre[0]), float(centre[1])
    hx, hy = 0.5 * length, 0.5 * width
    c = np.array([[cx - hx, cy - hy, z], [cx + hx, cy - hy, z], [cx + hx, cy + hy, z], [cx - hx, cy + hy, z]])
    return np.stack([c, np.roll(c, -1, axis=0)], axis=1)


def feet_outline(points: dict) -> np.ndarray:
    """(8, 2, 3) both schematic soles, and (via :func:`support_outline`) their support polygon."""
    return np.concatenate([rectangle(f, *FOOT_SIZE) for f in points["feet"]])


def support_outline(points: dict) -> np.ndarray:
    """(4, 2, 3) the support polygon of the two schematic soles: the rectangle that spans both."""
    f = np.asarray(points["feet"])
    x0, x1 = f[:, 0].min() - 0.5 * FOOT_SIZE[0], f[:, 0].max() + 0.5 * FOOT_SIZE[0]
    y0, y1 = f[:, 1].min() - 0.5 * FOOT_SIZE[1], f[:, 1].max() + 0.5 * FOOT_SIZE[1]
    return rectangle(((x0 + x1) / 2, (y0 + y1) / 2), x1 - x0, y1 - y0, z=0.002)


def polygon_outline(xy, z: float = 0.002) -> np.ndarray:
    """(K, 2, 3) the edges of the closed polygon with vertices ``xy`` (K, 2) (m), e.g. a robot's support polygon."""
    p = np.concatenate([np.asarray(xy, np.float64), np.full((len(xy), 1), z)], axis=1)
    return np.stack([p, np.roll(p, -1, axis=0)], axis=1)


def box_outline(x_min: float, x_max: float, y_min: float, y_max: float, z: float = 0.002) -> np.ndarray:
    """(4, 2, 3) the edges of the rectangle (x_min, x_max, y_min, y_max) (m), e.g. a balance model's soles."""
    return rectangle(((x_min + x_max) / 2, (y_min + y_max) / 2), x_max - x_min, y_max - y_min, z)


def ellipsoid_mesh(centre, axes, rings: int = 12, sectors: int = 24) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (V, 3), faces (F, 3) int32) of the ellipsoid {centre + axes·u : ‖u‖ = 1}.

    ``axes`` (3, 3) holds the semi-axes as columns (:meth:`reach_jax.viewer.query.PostureQuery.ellipsoid`).
    A degenerate axis (a singular arm) gives a flat ellipsoid, still a valid mesh.
    """
    th = np.linspace(0.0, np.pi, rings + 1)
    ph = np.linspace(0.0, 2.0 * np.pi, sectors, endpoint=False)
    u = np.stack([np.outer(np.sin(th), np.cos(ph)), np.outer(np.sin(th), np.sin(ph)),
                  np.outer(np.cos(th), np.ones_like(ph))], axis=-1).reshape(-1, 3)  # fmt: skip
    verts = np.asarray(centre, np.float64) + u @ np.asarray(axes, np.float64).T
    faces = []
    for i in range(rings):
        for j in range(sectors):
            a, b = i * sectors + j, i * sectors + (j + 1) % sectors
            c, d = a + sectors, b + sectors
            faces += [(a, c, b), (b, c, d)]
    return verts.astype(np.float32), np.asarray(faces, np.int32)


def workspace_colors(status: np.ndarray, mm: np.ndarray, by: str = "status") -> np.ndarray:
    """(N, 3) uint8 colours of the workspace points.

    ``by="status"``: green where a valid posture was found, red elsewhere. ``by="mm"``: valid points from
    dark blue (the least manipulability reached) to yellow (the most); failed points grey.
    """
    from reach_jax.errors import UnknownNameError
    from reach_jax.status import Status

    if by not in ("status", "mm"):
        raise UnknownNameError(f"colour by {by!r}: expected 'status' or 'mm'")
    ok = np.asarray(Status.is_ok(np.asarray(status)))
    out = np.empty((ok.size, 3), np.uint8)
    if by == "status":
        out[:] = FAILED_RGB
        out[ok] = VALID_RGB
        return out
    out[:] = STANDING_RGB
    m = np.asarray(mm, np.float64)[ok]
    if m.size:
        lo, hi = float(np.min(m)), float(np.max(m))
        s = (m - lo) / (hi - lo) if hi > lo else np.zeros_like(m)
        dark, bright = np.array([40.0, 30.0, 120.0]), np.array([250.0, 220.0, 40.0])
        out[ok] = np.round(dark + s[:, None] * (bright - dark)).astype(np.uint8)
    return out
