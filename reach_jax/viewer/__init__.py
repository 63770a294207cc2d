"""An interactive 3-D viewer of the posture query and the balance loop, on viser (the ``[viewer]`` extra).

- :mod:`~reach_jax.viewer.query`: the warm one-target query and the workspace batch (no browser needed).
- :mod:`~reach_jax.viewer.scene`: the drawn geometry as arrays (stick figure, ellipsoids, soles, colours).
- :mod:`~reach_jax.viewer.playback`: a pendulum rollout to play back.
- :mod:`~reach_jax.viewer.app`: the viser server and its GUI (``reach-jax view``); in Jupyter,
  ``Viewer().show()`` puts the live view in the notebook.
- :mod:`~reach_jax.viewer.body`: a Menagerie robot's meshes, posed by its whole-body posture.
"""

from reach_jax.viewer.query import Answer, PostureQuery

__all__ = ["Answer", "PostureQuery"]
