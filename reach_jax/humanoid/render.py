"""Offscreen pictures and videos of MuJoCo humanoids, drawn by MuJoCo's own renderer.

MuJoCo picks its OpenGL backend once, from ``MUJOCO_GL``, when ``mujoco`` is first imported: ``egl`` and
``osmesa`` render without a display, the default (``glfw``) needs one. :func:`gl_backend` finds a backend
that works by rendering a tiny scene in a *subprocess* (a backend that crashes cannot take the caller
down), once per backend and process. :func:`ensure_gl` sets ``MUJOCO_GL`` to it while that still
matters, so call it (or set ``MUJOCO_GL=egl`` in the shell) before anything imports ``mujoco``; this
module itself imports ``mujoco`` only inside its functions.

:func:`render_frame` and :func:`render_frames` take an ``MjModel`` and joint positions and return RGB
images (numpy in, numpy out); :func:`save_png` and :func:`save_video` write them. Camera: MuJoCo's free
camera, looking at the root body from ``distance`` m at ``azimuth``/``elevation`` degrees.
"""

from __future__ import annotations

import contextlib
import functools
import numbers
import os
import subprocess
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from reach_jax._util.validate import as_real
from reach_jax.errors import DtypeError, InvalidParameterError, ReachJaxError, RenderUnavailableError, ShapeError

if TYPE_CHECKING:
    import mujoco

#: Headless backends tried, in order, when ``MUJOCO_GL`` is unset.
CANDIDATES = ("egl", "osmesa")
DEFAULT_WIDTH, DEFAULT_HEIGHT = 640, 480
#: Default camera distance as a multiple of ``m.stat.extent`` (G1: 1.48 m extent, 2.2 m away).
DISTANCE_PER_EXTENT = 1.5
_FFMPEG_SUFFIXES = (".mp4", ".m4v", ".mov", ".mkv")
_INSTALL_HINT = 'pip install -e ".[humanoid]"'
_PROBE_TIMEOUT_S = 120
_PROBE = """
import mujoco
m = mujoco.MjModel.from_xml_string("<mujoco><worldbody><light pos='0 0 1'/><geom size='.1'/></worldbody></mujoco>")
d = mujoco.MjData(m)
mujoco.mj_forward(m, d)
r = mujoco.Renderer(m, 8, 8)
r.update_scene(d)
assert r.render().shape == (8, 8, 3)
r.close()
print("reach_jax-render-ok")
"""


class VideoUnavailableError(ReachJaxError):
    """Writing this video format needs packages that are not installed (the ``[humanoid]`` extra)."""


# --- which OpenGL backend ---------------------------------------------------------------------------------


@functools.cache
def _probe(backend: str) -> str | None:
    """None if a fresh Python with ``MUJOCO_GL=backend`` renders a tiny scene, else why it did not."""
    env = dict(os.environ, MUJOCO_GL=backend)
    for name in ("egl", "osmesa"):  # an imported mujoco.egl/osmesa set PYOPENGL_PLATFORM for itself: undo that
        if getattr(sys.modules.get(f"mujoco.{name}"), "PYOPENGL_PLATFORM", "") is None:
            env.pop("PYOPENGL_PLATFORM", None)
    try:
        p = subprocess.run(
            [sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True, timeout=_PROBE_TIMEOUT_S
        )
    except subprocess.TimeoutExpired:
        return f"timed out after {_PROBE_TIMEOUT_S} s"
    if p.returncode == 0 and "reach_jax-render-ok" in p.stdout:
        return None
    lines = [ln.strip() for ln in p.stderr.splitlines() if ln.strip()]
    return (lines[-1][:200] if lines else f"exit status {p.returncode}") or "failed"


def _in_process() -> tuple[str, bool] | None:
    """(backend, loaded) that the imported ``mujoco`` fixed, or None while ``mujoco`` is not imported."""
    if "mujoco" not in sys.modules:
        return None
    names = ("mujoco.rendering.classic.gl_context", "mujoco.gl_context")
    mod = next((sys.modules[n] for n in names if n in sys.modules), None)
    owner = getattr(getattr(mod, "GLContext", None), "__module__", "") or ""
    if owner.startswith("mujoco.") and owner.count(".") == 1:  # mujoco.egl, mujoco.osmesa, mujoco.glfw, ...
        return owner.removeprefix("mujoco."), True
    return (getattr(mod, "_MUJOCO_GL", "") or "glfw"), False


def _requested() -> str | None:
    return os.environ.get("MUJOCO_GL", "").strip().lower() or None


def gl_backend() -> str | None:
    """The OpenGL backend MuJoCo renders with here: the one in use once ``mujoco`` is imported, else
    ``MUJOCO_GL`` if set, else the first of :data:`CANDIDATES` that works; None if it (or none) works.

    Probes run in a subprocess, once per backend and process (about half a second each).
    """
    now = _in_process()
    if now is not None:
        backend, loaded = now
        return backend if loaded and _probe(backend) is None else None
    requested = _requested()
    if requested is not None:
        return requested if _probe(requested) is None else None
    return next((b for b in CANDIDATES if _probe(b) is None), None)


def ensure_gl() -> str:
    """Make offscreen rendering work in this process and return the backend name.

    If ``MUJOCO_GL`` is unset and ``mujoco`` is not imported yet, sets ``MUJOCO_GL`` to the first working
    backend of :data:`CANDIDATES`. Raises :class:`RenderUnavailableError` (naming the backends tried) when
    the backend in use, or asked for, cannot render.
    """
    backend = gl_backend()
    if backend is None:
        raise RenderUnavailableError(_unavailable_message())
    if _in_process() is None and _requested() is None:
        os.environ["MUJOCO_GL"] = backend
    return backend


def render_available() -> bool:
    """True when :func:`ensure_gl` succeeds (it may set ``MUJOCO_GL``); for tests to skip cleanly."""
    try:
        ensure_gl()
    except RenderUnavailableError:
        return False
    return True


def _unavailable_message() -> str:
    now, requested = _in_process(), _requested()
    if now is not None:
        first = now[0]
        where = f"mujoco was imported with the {first!r} OpenGL backend, which cannot render in this process"
    elif requested is not None:
        first, where = requested, f"MUJOCO_GL={requested!r} cannot render here"
    else:
        first, where = None, "no headless OpenGL backend renders here"
    tried = dict.fromkeys([first, *CANDIDATES] if first else CANDIDATES)
    if now is not None and not now[1]:
        tried[first] = "failed to load when mujoco was imported"
    report = "; ".join(f"{b}: {reason or _probe(b) or 'works in a fresh process'}" for b, reason in tried.items())
    return (
        f"MuJoCo offscreen rendering is unavailable: {where} (tried {report}). Set MUJOCO_GL=egl (or osmesa) "
        "before starting Python, e.g. `MUJOCO_GL=egl python ...`: MuJoCo reads it once, when first imported."
    )


# --- renderers ----------------------------------------------------------------------------------------------


def make_renderer(m: mujoco.MjModel, width: int = DEFAULT_WIDTH, height: int = DEFAULT_HEIGHT) -> mujoco.Renderer:
    """A ``mujoco.Renderer`` of ``width`` x ``height`` pixels for ``m``, to reuse across frames; ``close()`` it.

    MuJoCo sizes its offscreen framebuffer from ``m.vis.global_.offwidth``/``offheight`` (640 x 480 unless
    the XML says otherwise); where the image is larger, they are raised **on ``m``** to fit, the only
    change made to the model.

    A renderer's first frame can differ from later frames of the same pose by 1-2 of 255 in shadowed
    pixels (MuJoCo's shadow map warms up). With a software OpenGL (Mesa llvmpipe) the shadow map
    dominates the cost: ``r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False`` makes G1 frames about
    3x faster (0.65 s -> 0.2 s at 160 x 120 on 2 CPU cores); on a GPU a frame takes milliseconds.
    """
    width, height = _pixels(width, "width"), _pixels(height, "height")
    ensure_gl()
    import mujoco

    g = m.vis.global_
    g.offwidth, g.offheight = max(g.offwidth, width), max(g.offheight, height)
    try:
        return mujoco.Renderer(m, height=height, width=width)
    except Exception as e:  # the backends fail with FatalError, ImportError, AttributeError, ...
        raise RenderUnavailableError(f"MuJoCo could not create a renderer: {e}") from e


@contextlib.contextmanager
def _renderer_for(m, width: int | None, height: int | None, renderer) -> Iterator[mujoco.Renderer]:
    """The caller's ``renderer`` (checked against ``m`` and the size), or a new one closed afterwards."""
    if renderer is None:
        r = make_renderer(m, DEFAULT_WIDTH if width is None else width, DEFAULT_HEIGHT if height is None else height)
        try:
            yield r
        finally:
            r.close()
        return
    if renderer.model is not m:
        raise InvalidParameterError("renderer: it was made for another MjModel; use make_renderer(m, width, height)")
    for name, want, have in (("width", width, renderer.width), ("height", height, renderer.height)):
        if want is not None and _pixels(want, name) != have:
            raise InvalidParameterError(f"{name}={want} but the renderer draws {have} pixels; leave it out")
    yield renderer


def _pixels(v, name: str) -> int:
    if isinstance(v, bool) or not isinstance(v, numbers.Integral) or v <= 0:
        raise InvalidParameterError(f"{name}: expected a positive int (pixels), got {v!r}")
    return int(v)


# --- frames -------------------------------------------------------------------------------------------------


def render_frame(
    m: mujoco.MjModel,
    qpos: np.ndarray,
    *,
    width: int | None = None,
    height: int | None = None,
    lookat: np.ndarray | None = None,
    distance: float | None = None,
    azimuth: float = 140.0,
    elevation: float = -20.0,
    markers: Sequence[tuple] = (),
    renderer: mujoco.Renderer | None = None,
) -> np.ndarray:
    """An RGB picture of ``m`` posed at ``qpos``.

    Args:
        m: the model; its offscreen buffer may be enlarged (:func:`make_renderer`).
        qpos: (nq,) joint positions (m, rad, quaternions as MuJoCo orders them).
        width, height: image size in pixels; default 640 x 480, or the size of ``renderer``.
        lookat: (3,) world point the camera looks at (m); default the root body's position.
        distance: camera distance from ``lookat`` (m); default ``1.5 * m.stat.extent`` (G1: 2.2 m).
        azimuth, elevation: camera direction (degrees); elevation < 0 looks down.
        markers: ``(position (3,) m, radius m, rgba (4,) in [0, 1])`` spheres drawn into the scene, e.g. a
            reach target.
        renderer: a :func:`make_renderer` renderer of ``m`` to reuse (left open); default a new one, closed.

    Returns:
        (height, width, 3) uint8 image.
    """
    q = _qpos(m, qpos, batched=False)
    return _render(m, q[None], width, height, (lookat, distance, azimuth, elevation), markers, renderer)[0]


def render_frames(
    m: mujoco.MjModel,
    qpos_seq: np.ndarray,
    *,
    width: int | None = None,
    height: int | None = None,
    lookat: np.ndarray | None = None,
    distance: float | None = None,
    azimuth: float = 140.0,
    elevation: float = -20.0,
    markers: Sequence[tuple] = (),
    renderer: mujoco.Renderer | None = None,
) -> np.ndarray:
    """Pictures of a motion: (T, nq) ``qpos_seq`` gives (T, height, width, 3) uint8 frames.

    The arguments are :func:`render_frame`'s; one renderer draws every frame. The camera stays put for the
    whole sequence: a default ``lookat`` is the root body's position in the first frame.
    """
    Q = _qpos(m, qpos_seq, batched=True)
    return _render(m, Q, width, height, (lookat, distance, azimuth, elevation), markers, renderer)


def _render(m, Q: np.ndarray, width, height, view, markers, renderer) -> np.ndarray:
    """(T, H, W, 3) frames of the checked (T, nq) ``Q``, the camera fixed by the first frame."""
    import mujoco

    spheres = _markers(markers)
    lookat, distance, azimuth, elevation = view
    lookat = None if lookat is None else _point(lookat, "lookat")
    distance = None if distance is None else _positive(distance, "distance")
    azimuth, elevation = _finite(azimuth, "azimuth"), _finite(elevation, "elevation")
    with _renderer_for(m, width, height, renderer) as r:
        d = mujoco.MjData(m)
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        _pose(m, d, Q[0])
        cam.lookat[:] = _root_position(m, d) if lookat is None else lookat
        cam.distance = DISTANCE_PER_EXTENT * m.stat.extent if distance is None else distance
        cam.azimuth, cam.elevation = azimuth, elevation
        out = np.empty((len(Q), r.height, r.width, 3), np.uint8)
        for t, q in enumerate(Q):
            _pose(m, d, q)
            out[t] = _draw(r, d, cam, spheres)
    return out


def _pose(m, d, q: np.ndarray) -> None:
    import mujoco

    d.qpos[:] = q
    mujoco.mj_forward(m, d)


def _root_position(m, d) -> np.ndarray:
    """World position (m) of the first child of the world with a free joint (else the first child)."""
    import mujoco

    roots = [b for b in range(1, m.nbody) if m.body_parentid[b] == 0]
    free = [b for b in roots if mujoco.mjtJoint.mjJNT_FREE in m.jnt_type[m.jnt_bodyid == b]]
    body = (free or roots or [None])[0]
    return np.array(m.stat.center if body is None else d.xpos[body], np.float64)


def _draw(r, d, cam, spheres) -> np.ndarray:
    import mujoco

    r.update_scene(d, camera=cam)
    scene, eye = r.scene, np.eye(3).ravel()
    if scene.ngeom + len(spheres) > scene.maxgeom:
        raise InvalidParameterError(f"markers: {len(spheres)} do not fit the scene's {scene.maxgeom} geoms")
    for pos, radius, rgba in spheres:
        size = np.array([radius, 0.0, 0.0])
        mujoco.mjv_initGeom(scene.geoms[scene.ngeom], mujoco.mjtGeom.mjGEOM_SPHERE, size, pos, eye, rgba)
        scene.ngeom += 1
    return r.render()


# --- checks -------------------------------------------------------------------------------------------------


def _qpos(m, qpos, *, batched: bool) -> np.ndarray:
    a = np.asarray(as_real(qpos, "qpos"), np.float64)
    want, ndim = ("(T, nq)", 2) if batched else ("(nq,)", 1)
    if a.ndim != ndim or a.shape[-1] != m.nq or (batched and a.shape[0] == 0):
        raise ShapeError(f"qpos: expected shape {want} with nq={m.nq}, got {a.shape}")
    if not np.isfinite(a).all():
        raise InvalidParameterError("qpos: contains NaN or inf")
    return a


def _markers(markers) -> list[tuple[np.ndarray, float, np.ndarray]]:
    out = []
    for i, mk in enumerate(markers):
        try:
            pos, radius, rgba = mk
        except (TypeError, ValueError):
            raise ShapeError(f"markers[{i}]: expected (position (3,), radius, rgba (4,)), got {mk!r}") from None
        c = np.asarray(as_real(rgba, f"markers[{i}] rgba"), np.float32)
        if c.shape != (4,) or not ((c >= 0) & (c <= 1)).all():
            raise ShapeError(f"markers[{i}] rgba: expected 4 numbers in [0, 1], got {rgba!r}")
        out.append((_point(pos, f"markers[{i}] position"), _positive(radius, f"markers[{i}] radius"), c))
    return out


def _point(x, name: str) -> np.ndarray:
    a = np.asarray(as_real(x, name), np.float64)
    if a.shape != (3,):
        raise ShapeError(f"{name}: expected shape (3,), got {a.shape}")
    if not np.isfinite(a).all():
        raise InvalidParameterError(f"{name}: contains NaN or inf")
    return a


def _finite(x, name: str) -> float:
    a = np.asarray(as_real(x, name), np.float64)
    if a.shape != () or not np.isfinite(a):
        raise InvalidParameterError(f"{name}: expected a finite number, got {x!r}")
    return float(a)


def _positive(x, name: str) -> float:
    v = _finite(x, name)
    if v <= 0:
        raise InvalidParameterError(f"{name}: expected a positive number, got {x!r}")
    return v


def _frames(frames) -> np.ndarray:
    F = np.asarray(frames)
    if F.ndim != 4 or F.shape[-1] != 3 or 0 in F.shape:
        raise ShapeError(f"frames: expected shape (T, H, W, 3), got {F.shape}")
    if F.dtype != np.uint8:
        raise DtypeError(f"frames: expected uint8 RGB (as render_frames returns), got {F.dtype}")
    return F


# --- files --------------------------------------------------------------------------------------------------


def save_png(path: str | os.PathLike, image: np.ndarray) -> Path:
    """Write a (H, W, 3) RGB or (H, W, 4) RGBA image (uint8, or floats in [0, 1]) as PNG, with the same
    channels (matplotlib's ``imsave`` would add alpha); make parent folders. Returns the path written.

    Written with Pillow, which matplotlib depends on.
    """
    from PIL import Image

    img = np.asarray(image)
    if img.ndim != 3 or img.shape[-1] not in (3, 4) or 0 in img.shape:
        raise ShapeError(f"image: expected shape (H, W, 3) or (H, W, 4), got {img.shape}")
    if np.issubdtype(img.dtype, np.floating):
        img = np.round(np.clip(np.nan_to_num(img), 0.0, 1.0) * 255).astype(np.uint8)
    elif img.dtype != np.uint8:
        raise DtypeError(f"image: expected uint8 or floats in [0, 1], got {img.dtype}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(img).save(path, format="PNG")
    return path


def save_video(path: str | os.PathLike, frames: np.ndarray, fps: float = 30) -> Path:
    """Write (T, H, W, 3) uint8 ``frames`` as a video at ``fps`` frames per second; make parent folders.

    ``.gif`` is written with Pillow (a matplotlib dependency, so always there); ``.mp4`` (also ``.m4v``,
    ``.mov``, ``.mkv``) as H.264 with ``imageio`` and ``imageio-ffmpeg`` (the ``[humanoid]`` extra),
    an odd width or height padded by one repeated pixel row or column. Returns the path written.
    """
    F, fps, path = _frames(frames), _positive(fps, "fps"), Path(path)
    suffix = path.suffix.lower()
    if suffix != ".gif" and suffix not in _FFMPEG_SUFFIXES:
        raise InvalidParameterError(f"path: cannot write {suffix or 'no suffix'!r} videos; use .gif or .mp4")
    write = _write_gif if suffix == ".gif" else _ffmpeg_writer()
    path.parent.mkdir(parents=True, exist_ok=True)
    write(path, F, fps)
    return path


def _write_gif(path: Path, F: np.ndarray, fps: float) -> None:
    from PIL import Image

    images = [Image.fromarray(f) for f in F]
    images[0].save(path, format="GIF", save_all=True, append_images=images[1:], duration=1000 / fps, loop=0)


def _ffmpeg_writer():
    try:
        import imageio.v2 as iio
        import imageio_ffmpeg  # noqa: F401  (imageio's FFMPEG plugin runs its ffmpeg)
    except ImportError as e:
        raise VideoUnavailableError(f"writing MP4 needs imageio and imageio-ffmpeg: {_INSTALL_HINT}") from e

    def write(path: Path, F: np.ndarray, fps: float) -> None:
        pad = ((0, 0), (0, F.shape[1] % 2), (0, F.shape[2] % 2), (0, 0))  # H.264 4:2:0 needs even sizes
        with iio.get_writer(
            path, format="FFMPEG", mode="I", fps=fps, codec="libx264", macro_block_size=1, ffmpeg_log_level="error"
        ) as w:
            for f in np.pad(F, pad, mode="edge"):
                w.append_data(f)

    return write
