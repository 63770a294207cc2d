"""Real humanoids: MuJoCo Menagerie robots as the paper's simplified model, posed, simulated, drawn.

- :mod:`~reach_jax.humanoid.adapter`: an MJCF to :class:`reach_jax.HumanoidModel`.
- :mod:`~reach_jax.humanoid.robots`: presets :func:`g1` and :func:`apollo`.
- :mod:`~reach_jax.humanoid.assets`: where the models are found offline.
"""

from reach_jax.humanoid.adapter import MjcfSource, from_mjcf
from reach_jax.humanoid.assets import AssetError, available
from reach_jax.humanoid.robots import PRESETS, apollo, g1

__all__ = ["PRESETS", "AssetError", "MjcfSource", "apollo", "available", "from_mjcf", "g1"]
