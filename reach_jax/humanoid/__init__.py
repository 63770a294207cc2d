"""Real humanoids: MuJoCo Menagerie robots as the paper's simplified model, posed, simulated, drawn.

- :mod:`~reach_jax.humanoid.adapter`: an MJCF to :class:`reach_jax.HumanoidModel`.
- :mod:`~reach_jax.humanoid.robots`: presets :func:`g1` and :func:`apollo`.
- :mod:`~reach_jax.humanoid.assets`: where the models are found offline.
- :mod:`~reach_jax.humanoid.whole_body`: the whole-body posture (MJX kinematics).
- The removal of an obstacle (§4): :mod:`~reach_jax.humanoid.scene` (its MuJoCo model),
  :mod:`~reach_jax.humanoid.sim` (the scene and its identified plant), :mod:`~reach_jax.humanoid.keys`
  (key postures), :mod:`~reach_jax.humanoid.sequence` (the rollout), :mod:`~reach_jax.humanoid.removal`
  (controllers, a batch of boxes run and summarised), :mod:`~reach_jax.humanoid.tune`,
  :mod:`~reach_jax.humanoid.render`.
"""

from reach_jax.humanoid.adapter import MjcfSource, from_mjcf
from reach_jax.humanoid.assets import AssetError, available
from reach_jax.humanoid.robots import PRESETS, apollo, g1

__all__ = ["PRESETS", "AssetError", "MjcfSource", "apollo", "available", "from_mjcf", "g1"]
