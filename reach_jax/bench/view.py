"""``reach-jax bench view``: how fast the viewer answers a drag of the target (the ``[viewer]`` extra).

A drag is timed from the server-side move of the target gizmo (:meth:`reach_jax.viewer.app.Viewer.set_target`,
what a browser's drag calls) until the worker has drawn the answer: the warm posture query, the drawn
geometry and the scene update sent to viser. The target moves along a circle in front of the shoulder (radius
a tenth of the arm's reach), one step per drag. The compile figure is the query's warm-up: the programs a
right-hand drag runs. The query alone (:meth:`reach_jax.viewer.query.PostureQuery.solve`) is timed beside it.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from reach_jax.bench.timing import environment, fmt_row, row_from_times


def bench_view(robot: str = "drc-hubo", drags: int = 50, log=print) -> dict:
    """Drag latency of the viewer on ``robot`` over ``drags`` target moves; {"env", "rows", "valid", "p95_ms"}."""
    from reach_jax.viewer.app import Viewer
    from reach_jax.viewer.query import PostureQuery

    t0 = time.perf_counter()
    q = PostureQuery(robot)
    q.warm(("right",))
    compile_s = time.perf_counter() - t0
    c, r = q.default_target("right"), 0.1 * q.reach()
    phase = np.linspace(0.0, 2.0 * np.pi, drags, endpoint=False)
    path = c + r * np.stack([np.zeros(drags), np.cos(phase), np.sin(phase)], axis=1)
    v = Viewer(q, port=0, workspace_n=1)
    try:
        v.wait_idle(120)
        times, ok = [], 0
        for p in path:
            t = time.perf_counter()
            v.set_target("right", p)
            v.wait_idle(120)
            times.append(time.perf_counter() - t)
            ok += bool(v.state()["ok"])
    finally:
        v.close()
    solve = []
    for p in path:
        a = q.solve({"right": p})
        solve.append(1e-3 * a.solve_ms)
    p95 = float(np.percentile(times, 95)) * 1e3
    rows = [row_from_times(f"drag on {robot}: query + scene update", 1, compile_s, times, unit="drags/s",
                           group="view", note=f"{ok}/{drags} valid, 95th percentile {p95:.1f} ms"),
            row_from_times(f"query alone ({robot})", 1, None, solve, unit="queries/s", group="view")]  # fmt: skip
    for row in rows:
        log(fmt_row(row))
    return {"env": environment(), "rows": [dataclasses.asdict(x) for x in rows], "valid": ok / drags, "p95_ms": p95}
