"""The one place reach_jax imports ``mujoco.mjx``.

``from mujoco import mjx`` prints "Failed to import warp" / "Failed to import
mujoco_warp" on stdout when the optional Warp backend is absent. Those lines
would break every ``--json`` command's output, so the import runs here with
stdout redirected (the messages are kept at DEBUG level of the ``reach_jax``
logger). Every module asks :func:`mjx` instead of importing it.
"""

from __future__ import annotations

import contextlib
import functools
import io
import logging


@functools.cache
def mjx():
    """The ``mujoco.mjx`` module, imported once with its stdout chatter moved off stdout."""
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        from mujoco import mjx as module
    if buf.getvalue().strip():
        logging.getLogger("reach_jax").debug("mujoco.mjx import said: %s", buf.getvalue().strip())
    return module
