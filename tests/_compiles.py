"""Count JAX compilations through the public ``jax.monitoring`` events, for the no-recompilation tests.

JAX records the duration event ``/jax/core/compile/jaxpr_to_mlir_module_duration`` for every program it
lowers on a jit cache miss, with the program's name as ``fun_name`` (``jit(solve_pelvis_batch)``), and
``/jax/core/compile/jaxpr_trace_duration`` for every function it traces. A call served from the cache
records neither. (Checked on jax 0.10.2.)
"""

from __future__ import annotations

import contextlib

import jax

LOWER = "/jax/core/compile/jaxpr_to_mlir_module_duration"
TRACE = "/jax/core/compile/jaxpr_trace_duration"


@contextlib.contextmanager
def compile_events():
    """Collect ``(event, fun_name)`` of every trace (TRACE) and lowering (LOWER) inside the block."""
    events: list[tuple[str, str | None]] = []

    def listener(event, duration_secs, **kwargs):
        if event in (LOWER, TRACE):
            events.append((event, kwargs.get("fun_name")))

    jax.monitoring.register_event_duration_secs_listener(listener)
    try:
        yield events
    finally:
        jax.monitoring.unregister_event_duration_listener(listener)


def lowered(events) -> list[str | None]:
    """Names of the programs lowered for compilation among ``events``."""
    return [name for event, name in events if event == LOWER]


def batch_programs(events) -> list[str | None]:
    """The lowered programs among ``events`` that are reach_jax's batched entry programs (``jit(*batch*)``:
    the pelvis solve's, the selection's, the CPU host passes'), leaving out JAX's own small eager ops."""
    return [name for name in lowered(events) if name and "batch" in name]
