"""Per-lane outcome codes of the batched solvers."""

from __future__ import annotations

import enum

import numpy as np


class Status(enum.IntEnum):
    """Outcome of one lane of a posture solve (an ``int32`` in results).

    ``CONVERGED``, ``BOUND_LIMITED`` and ``REFINED`` are valid answers; every other code
    says why the lane's answer must not be used.
    """

    CONVERGED = 0
    """KKT conditions (eq. 2.9) met, second-order check passed, no pelvis bound active: a (local) minimum."""
    BOUND_LIMITED = 1
    """Optimum lies on a pelvis bound (θ_min/θ_max); still a valid constrained minimum."""
    UNREACHABLE = 2
    """No pelvis posture within bounds puts the shoulder at distance l0 from the target."""
    MM_TOO_HIGH = 3
    """The desired manipulability exceeds the reach table's maximum for that orientation."""
    NONFINITE_INPUT = 4
    """A NaN or inf in this lane's inputs; its outputs are NaN."""
    MAX_ITER = 5
    """The iteration budget ran out before the convergence test passed."""
    NOT_MINIMUM = 6
    """A KKT point that fails the second-order test (a maximum or saddle of f on g = 0)."""
    ARM_IK_FAILED = 7
    """The pelvis solve succeeded but the arm could not put the hand on the target pose."""
    MM_SHORTFALL = 8
    """The hand is on the target but the achieved manipulability is below mm_des − tolerance."""
    REFINED = 9
    """A valid posture from the joint refinement of pelvis and arm (``select_postures(refine=...)``):
    hand on the target and MM ≥ mm_des − tolerance (checked), within every bound (by projection); a local
    minimum of the refinement's penalty problem, not certified by the KKT test."""

    @property
    def meaning(self) -> str:
        """One line on what this outcome means for the user."""
        return _MEANING[self]

    @classmethod
    def is_ok(cls, status) -> np.ndarray:
        """Boolean mask of lanes whose answer is valid (CONVERGED, BOUND_LIMITED or REFINED)."""
        s = np.asarray(status)
        return (s == cls.CONVERGED) | (s == cls.BOUND_LIMITED) | (s == cls.REFINED)

    @classmethod
    def is_ok_jax(cls, status):
        """Like :meth:`is_ok`, traceable under jit."""
        return (status == cls.CONVERGED) | (status == cls.BOUND_LIMITED) | (status == cls.REFINED)

    @classmethod
    def counts(cls, status) -> dict[str, int]:
        """Number of lanes per status name (only the codes present)."""
        s = np.asarray(status).ravel()
        return {cls(int(v)).name: int(n) for v, n in zip(*np.unique(s, return_counts=True))}


_MEANING = {
    Status.CONVERGED: "a valid posture: the constrained minimum of the pelvis displacement",
    Status.BOUND_LIMITED: "a valid posture whose optimum lies on a pelvis bound",
    Status.UNREACHABLE: "no pelvis posture within the bounds brings the shoulder to the distance needed",
    Status.MM_TOO_HIGH: "the desired manipulability exceeds what the arm reaches at this orientation",
    Status.NONFINITE_INPUT: "a NaN or inf in this target's inputs",
    Status.MAX_ITER: "the solver ran out of iterations: no posture is returned",
    Status.NOT_MINIMUM: "the solver stopped at a maximum or saddle, not a minimum: no posture is returned",
    Status.ARM_IK_FAILED: "the arm could not put the hand on the target at the selected pelvis posture",
    Status.MM_SHORTFALL: "the hand reaches the target, but below the desired manipulability",
    Status.REFINED: "a valid posture from the joint refinement of pelvis and arm (checked; not KKT-certified)",
}
