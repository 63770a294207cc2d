"""Every figure reach_jax draws (matplotlib, imported where a figure is drawn).

- The simplified model (paper Fig. 2): :func:`skeleton` gives the world-frame points of the model (pure
  JAX, single instance), :func:`draw_posture` draws them on a 3-D axis (Fig. 5, 7). The legs are
  schematic: the model has no leg kinematics, only the pelvis height θ1, so they are drawn straight.
- A reaching motion (Fig. 6): :func:`plot_motion`.
- A pendulum rollout (Fig. 11–12): :func:`plot_balance`; a humanoid's removal (Fig. 15 b): :func:`plot_removal`.
- Benchmarks: :func:`plot_energy_savings` (``bench energy``), :func:`plot_scaling` (throughput against batch).

The figures take arrays and result objects; this module imports neither ``balance/`` nor ``humanoid/``.
"""

from __future__ import annotations

import pathlib

import jax
import jax.numpy as jnp
import numpy as np

from reach_jax.errors import InvalidParameterError
from reach_jax.kinematics import arm_frames, shoulder_transform
from reach_jax.robot import HumanoidModel

#: Half the distance between the feet drawn under the hip (m); schematic.
FOOT_HALF_WIDTH = 0.1


def skeleton(theta: jax.Array, q_right: jax.Array, q_left: jax.Array, robot: HumanoidModel) -> dict[str, jax.Array]:
    """World-frame points of the stick figure for pelvis tasks ``theta`` and both arms.

    Args:
        theta: (3,) pelvis tasks (θ1 m, θ2 rad, θ3 rad).
        q_right, q_left: (7,) arm joint angles (rad); zeros hang the arm straight down.
        robot: the simplified model.

    Returns:
        ``hip`` (3,) the hip-pitch point; ``neck`` (3,) the midpoint of the shoulders; ``feet`` (2, 3);
        ``right_arm`` and ``left_arm`` (9, 3): the shoulder, the seven joints and the palm (m).
    """
    out = {}
    for hand, q in (("right", q_right), ("left", q_left)):
        T = shoulder_transform(theta, robot, hand)
        p_joints, _, p_palm, _ = arm_frames(q, robot.arm_for(hand))
        local = jnp.concatenate([jnp.zeros((1, 3), theta.dtype), p_joints, p_palm[None]])
        out[f"{hand}_arm"] = T[:3, 3] + local @ T[:3, :3].T
    zero = jnp.zeros((), theta.dtype)
    out["hip"] = jnp.stack([zero, zero, theta[0] + robot.theta01])
    out["neck"] = 0.5 * (out["right_arm"][0] + out["left_arm"][0])
    w = jnp.asarray(FOOT_HALF_WIDTH, theta.dtype)
    out["feet"] = jnp.stack([jnp.stack([zero, -w, zero]), jnp.stack([zero, w, zero])])
    return out


def draw_posture(ax, theta, robot: HumanoidModel, q_right=None, q_left=None, target=None, color="C0", label=None):
    """Draw the posture on a matplotlib 3-D axis (``projection="3d"``); returns the axis.

    Args:
        ax: a 3-D axis. theta: (3,) pelvis tasks. robot: the model.
        q_right, q_left: (7,) arm angles (rad) or None (hanging arm).
        target: (3,) or (K, 3) points to mark (m), or None.
        color, label: matplotlib line colour and legend label.
    """
    theta = jnp.asarray(theta)
    zeros = jnp.zeros(7, theta.dtype)
    pts = skeleton(
        theta,
        zeros if q_right is None else jnp.asarray(q_right, theta.dtype),
        zeros if q_left is None else jnp.asarray(q_left, theta.dtype),
        robot,
    )
    pts = {k: np.asarray(v) for k, v in pts.items()}

    def line(p, **kw):
        p = np.asarray(p)
        ax.plot(p[:, 0], p[:, 1], p[:, 2], color=color, **kw)

    for foot in pts["feet"]:
        line([foot, pts["hip"]], lw=1.5, ls="--")  # schematic legs
    line([pts["hip"], pts["neck"]], lw=3, label=label)  # torso: hip-pitch axis to the shoulders
    line([pts["right_arm"][0], pts["left_arm"][0]], lw=3)  # shoulder line, 2·d12
    for side in ("right_arm", "left_arm"):
        line(pts[side], lw=2, marker="o", ms=2.5)
    if target is not None:
        t = np.atleast_2d(np.asarray(target))
        ax.scatter(t[:, 0], t[:, 1], t[:, 2], color="red", marker="*", s=80, depthshade=False)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    return ax


def set_equal_3d(ax, points, pad: float = 0.1) -> None:
    """Equal scale on the three axes around ``points`` (K, 3), so the figure is not distorted."""
    p = np.asarray(points).reshape(-1, 3)
    c = 0.5 * (p.min(0) + p.max(0))
    r = 0.5 * float(np.max(p.max(0) - p.min(0))) + pad
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(max(c[2] - r, 0.0), max(c[2] - r, 0.0) + 2 * r)
    ax.set_box_aspect((1, 1, 1))


def plot_motion(path, m: dict, printed: dict) -> None:
    """A reaching motion (Fig. 6) as a PNG at ``path``: the dense motion ``m`` as curves (manipulability and
    Θ over time; dicts of ``t`` (T,) s, ``mm`` (T,), ``theta`` (T, 3) m and rad), the ``printed`` samples as
    dots on the manipulability curve."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(2, 1, figsize=(6, 5), sharex=True)
    a.plot(m["t"], m["mm"], color="k")
    a.plot(printed["t"], printed["mm"], "o", color="k", ms=3, label="printed samples")
    a.legend(fontsize=8)
    a.set_ylabel("manipulability √det(JJᵀ)")
    a.set_title("Reaching motion (cf. Fig. 6)")
    b.plot(m["t"], m["theta"][:, 0], label="θ1 height (m)")
    b.plot(m["t"], m["theta"][:, 1], label="θ2 pitch (rad)")
    b.plot(m["t"], m["theta"][:, 2], label="θ3 yaw (rad)")
    b.set_xlabel("t (s)")
    b.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_balance(traj, sim, path, title: str, events=()) -> None:
    """A pendulum rollout (Fig. 11–12, 15) as a PNG: the ZMP against the soles' edges, the COM reference u and
    the hand force over time. ``traj``: one lane's :class:`~reach_jax.balance.trace.Trace`; ``sim``: its
    :class:`~reach_jax.balance.model.BalanceSim`; ``events``: (name, time s) pairs drawn as labelled lines
    (e.g. :data:`~reach_jax.balance.scenario.FIG15_EVENTS`)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.asarray(traj.t)
    x0, x1, _, _ = sim.spec.support_polygon()
    fig, ax = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for i, lab in enumerate(("x (sagittal)", "y (lateral)")):
        ax[0].plot(t, 1e3 * np.asarray(traj.zmp[:, i]), label=f"ZMP {lab}")
    ax[0].axhline(1e3 * x1, color="k", lw=0.5, ls="--")
    ax[0].axhline(1e3 * x0, color="k", lw=0.5, ls="--", label="sole edges (x)")
    ax[0].set_ylabel("ZMP (mm)")
    ax[0].legend(fontsize=8)
    ax[1].plot(t, 1e3 * np.asarray(traj.u))
    ax[1].set_ylabel("COM reference u (mm)")
    ax[1].legend(["x", "y"], fontsize=8)
    ax[2].plot(t, np.asarray(traj.force))
    ax[2].set_ylabel("hand force (N)")
    ax[2].legend(["x", "y", "z"], fontsize=8)
    ax[2].set_xlabel("time (s)")
    for name, te in events:
        for a in ax:
            a.axvline(te, color="0.4", lw=0.6, ls=":")
        ax[0].annotate(name, (te, 1.0), xycoords=("data", "axes fraction"), fontsize=7, va="bottom", ha="center")
    ax[0].set_title(title, pad=14 if events else None)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_monte_carlo(mc, path) -> None:
    """A :class:`~reach_jax.balance.robustness.MonteCarlo` study as a PNG: per controller, the lanes' smallest
    support margin (a fall, −∞, drawn at the left edge) and the share held; lanes beyond the ankle strategy's limit
    drawn apart."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(mc.held)
    feasible = np.asarray(mc.limit.feasible)
    floor = -0.05
    fig, ax = plt.subplots(figsize=(8, 1.0 + 0.6 * len(names)))
    rng = np.random.default_rng(0)
    for i, name in enumerate(names):
        m = np.asarray(mc.outcome[name].min_margin, float)
        m = np.where(np.isfinite(m), np.maximum(m, floor), floor)
        y = i + rng.uniform(-0.25, 0.25, m.shape)
        h = np.asarray(mc.held[name])
        ax.scatter(1e3 * m[h & feasible], y[h & feasible], s=4, c="tab:green", label="held" if i == 0 else None)
        ax.scatter(1e3 * m[~h & feasible], y[~h & feasible], s=6, c="tab:red",
                   label="not held, within the ankle limit" if i == 0 else None)  # fmt: skip
        ax.scatter(1e3 * m[~feasible], y[~feasible], s=6, c="0.5", marker="x",
                   label="beyond the ankle limit" if i == 0 else None)  # fmt: skip
        ax.annotate(f"{100 * h.mean():.1f} % held", (1.0, i), xycoords=("axes fraction", "data"), fontsize=8,
                    xytext=(4, 0), textcoords="offset points", va="center")  # fmt: skip
    ax.axvline(0, color="k", lw=0.6)
    ax.set_xlim(left=1e3 * floor - 5)
    ax.set_yticks(range(len(names)), names)
    ax.set_xlabel(f"smallest ZMP margin inside the soles (mm; falls and margins below {1e3 * floor:g} at the left)")
    ax.set_title(f"{mc.n} random disturbances on plants with m, K, b in 1 ± {mc.spread:g}")
    ax.legend(fontsize=7, loc="lower left", bbox_to_anchor=(0, 1.08), ncol=3)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_removal(res, path, lane: int = 0):
    """One lane of a :class:`~reach_jax.humanoid.removal.RemovalResult` (Fig. 15 b) as a PNG: the ZMP (x, y),
    its margin inside the support polygon, the box height and the grasp over time. Returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tr = res.trace
    t = tr.t[lane]
    fig, ax = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    ax[0].plot(t, tr.zmp[lane, :, 0], label="ZMP x")
    ax[0].plot(t, tr.zmp[lane, :, 1], label="ZMP y")
    ax[0].set_ylabel("ZMP (m, world)")
    ax[0].legend(loc="upper right")
    ax[1].plot(t, tr.margin[lane], color="C2")
    ax[1].axhline(0.0, color="k", lw=0.8)
    ax[1].set_ylabel("ZMP margin (m)")
    ax[1].set_ylim(-0.05, 0.15)
    ax[2].plot(t, tr.box[lane, :, 2], label="box centre z")
    ax[2].plot(t, 0.1 * tr.grip[lane], label="grasp (×0.1)")
    ax[2].set_ylabel("m")
    ax[2].set_xlabel("time (s)")
    ax[2].legend(loc="upper right")
    fig.suptitle("obstacle removal: ZMP from the sole F/T sensors (eq. 3.3)")
    fig.tight_layout()
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_energy_savings(path, scatter, measure: str) -> None:
    """``reach-jax bench energy --plot``: the energy of the displacement-optimal against the energy-optimal
    posture (J), one panel per payload; ``scatter``: [(payload kg, E_displacement (N,), E_energy (N,))]."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(scatter), figsize=(4.2 * len(scatter), 4), squeeze=False)
    for ax, (payload, e_d, e_e) in zip(axes[0], scatter):
        top = float(max(e_d.max(), e_e.max())) * 1.05
        ax.scatter(e_d, e_e, s=4, alpha=0.5)
        ax.plot([0, top], [0, top], "k--", lw=0.8, label="equal energy")
        ax.set_xlabel("displacement-optimal posture (J)")
        ax.set_ylabel("energy-optimal posture (J)")
        ax.set_title(f"{measure} work, reach + lift back, {payload:g} kg\nmedian saved {np.median(e_d - e_e):.0f} J")
        ax.set_xlim(0, top)
        ax.set_ylim(0, top)
        ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_scaling(runs: dict, path, title: str | None = None) -> None:
    """Throughput against batch size (log–log): one colour per solver, one marker and line style per run (device);
    reach_jax thick, peers thin, loops (the same rate at any batch) as dotted horizontal lines. One panel per unit.

    ``runs``: {label: results} where results is {benchmark: result} as ``bench`` returns it; a non-empty label
    (e.g. "H100", "CPU") is added to each line's name, so runs of several devices share the axes.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [dict(r, label=label) for label, results in runs.items() for res in results.values()
            for r in res.get("rows", [])]  # fmt: skip
    units = [u for u in ("targets/s", "steps/s") if any(r["unit"] == u for r in rows)]
    if not units:
        raise InvalidParameterError("nothing to plot: no targets/s or steps/s figures")
    labels = list(runs)
    markers = dict(zip(labels, "os^Dv<>"))
    dashes = dict(zip(labels, ["-", "--", "-.", ":"] * 2))
    fig, axes = plt.subplots(1, len(units), figsize=(7.2 * len(units), 5.0), squeeze=False)
    for ax, unit in zip(axes[0], units):
        mine = [r for r in rows if r["unit"] == unit]
        bases = list(dict.fromkeys(r["name"] for r in mine))
        colors = {b: plt.cm.tab20(i % 20) for i, b in enumerate(bases)}
        for base in bases:
            for label in labels:
                sel = [r for r in mine if r["name"] == base and r["label"] == label]
                pts = sorted((r["batch"], r["per_s"], r["peer"]) for r in sel)
                if not pts:
                    continue
                xs, ys, peer = [p[0] for p in pts], [p[1] for p in pts], pts[0][2]
                name = f"{base} ({label})" if label else base
                if len(xs) == 1 and peer and base.startswith(("scipy", "C MuJoCo mj_step")):
                    ax.axhline(ys[0], ls=":", lw=1.0, color=colors[base])  # a loop: the same rate at any batch
                    ax.annotate(f"{name}, any batch", (1, ys[0]), fontsize=6.5, va="bottom", color=colors[base])
                    continue
                ax.plot(xs, ys, label=name, color=colors[base], marker=markers[label], ms=6 if not peer else 4,
                        lw=2.4 if not peer else 1.0, ls=dashes[label])  # fmt: skip
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("batch (lanes per call)")
        ax.set_ylabel(unit)
        ax.grid(True, which="major", alpha=0.3)
        ax.legend(fontsize=6.5, loc="upper left", ncol=2 if len(bases) > 6 else 1)
    if title is None:
        env = next(iter(next(iter(runs.values())).values()))["env"]
        title = f"reach_jax throughput: {env['device']}, jax {env['jax']}, {env['date']}"
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
