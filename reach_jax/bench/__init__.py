"""``reach-jax bench``: figures anyone can reproduce, peers side by side (issue 7).

One module per benchmark, each returning a JSON-ready dict with ``env`` (device,
versions, date) and ``rows`` (:class:`~reach_jax.bench.timing.Row`):

* :mod:`~reach_jax.bench.posture`: the reduced pelvis solve over batch sizes
  (scaling), and its peers (:mod:`~reach_jax.bench.peers`): a SciPy SLSQP
  loop, SciPy ``least_squares`` on the KKT system, optimistix's
  Levenberg–Marquardt vmapped on the same residual, a naive jit(vmap) LM and
  brute-force sampling of the pelvis tasks; the full posture
  (``bench full``);
* :mod:`~reach_jax.bench.table`: the reach-table build (eq. 2.3);
* :mod:`~reach_jax.bench.rollout`: the vmapped MJX balance rollout against C
  MuJoCo on the same model;
* :mod:`~reach_jax.bench.tune`: gradient gain tuning;
* :mod:`~reach_jax.bench.energy`: the energy objective (§2.3);
* :mod:`~reach_jax.bench.opcount`: flop and byte counts of one solve, read from its jaxpr;
* :mod:`~reach_jax.bench.floor`: the device's measured ceilings, and the floor a figure is held against;
* :mod:`~reach_jax.bench.suite`: ``bench all`` and the checks on its figures (the scaling plot is
  :func:`reach_jax.plotting.plot_scaling`).

How a figure is taken is in :mod:`~reach_jax.bench.timing`.
"""

from reach_jax.bench.targets import reachable_targets
from reach_jax.bench.timing import Row, environment

__all__ = ["Row", "environment", "reachable_targets"]
