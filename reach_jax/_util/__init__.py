"""What every room of the house may use, and no user needs to import: small linear algebra (``linalg``),
input checks (``validate``), splitting a batch over devices (``sharding``), the on-disk caches (``cache``),
progress bars (``progress``) and the one import of ``mujoco.mjx`` with the one ``jit`` of its batched
programs (``mjx``). The public names among them are re-exported by :mod:`reach_jax`."""
