"""Exceptions raised at reach_jax's eager Python boundary.

Nothing inside a jitted function raises: solvers report a per-lane
:class:`reach_jax.Status` instead. These errors are for inputs that can be
rejected before any tracing happens (wrong shapes, dtypes, names, parameters).
"""

from __future__ import annotations


class ReachJaxError(ValueError):
    """Base class of every error reach_jax raises on bad input."""


class ShapeError(ReachJaxError):
    """An array argument has the wrong shape."""


class DtypeError(ReachJaxError):
    """An array argument has a dtype reach_jax cannot use (e.g. integers, complex)."""


class UnknownNameError(ReachJaxError):
    """A name (hand, objective, file column, ...) is not one reach_jax knows."""


class InvalidParameterError(ReachJaxError):
    """A scalar parameter is out of its valid range (negative length, zero weight, ...)."""


class TableError(ReachJaxError):
    """A reach table does not match the robot or hand it is used with, or is corrupt."""


class RenderUnavailableError(ReachJaxError):
    """MuJoCo cannot create an offscreen OpenGL context in this process (see ``reach_jax.humanoid.render``)."""
