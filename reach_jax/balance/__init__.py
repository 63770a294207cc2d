"""The cooperative balancing controller (paper §3) as a differentiable MuJoCo MJX rollout.

Modules by concept: :mod:`~reach_jax.balance.plant` (eq. 3.1–3.2, 3.4),
:mod:`~reach_jax.balance.design` (pole placement, LQR), :mod:`~reach_jax.balance.controller`
(observer + damping + PI, Fig. 10), :mod:`~reach_jax.balance.model` (the MJCF with
contact), :mod:`~reach_jax.balance.zmp` (eq. 3.3), :mod:`~reach_jax.balance.scenario`,
:mod:`~reach_jax.balance.rollout`, :mod:`~reach_jax.balance.metrics`,
:mod:`~reach_jax.balance.sysid` (eq. 3.4 fit), :mod:`~reach_jax.balance.tune` and
:mod:`~reach_jax.balance.presets` (the pole design and controller names the humanoids share).
"""
