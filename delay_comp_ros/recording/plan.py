"""The plan view of a unicycle run: path with heading marks, reference, goal, predicted poses."""

from __future__ import annotations

from typing import Any

import numpy as np

from delay_comp_ros.core.types import FloatArray


def _arrows(ax: Any, x: FloatArray, length: float, **style: Any) -> None:
    ax.quiver(
        x[:, 0],
        x[:, 1],
        length * np.cos(x[:, 2]),
        length * np.sin(x[:, 2]),
        angles="xy",
        scale_units="xy",
        scale=1.0,
        width=0.004,
        **style,
    )


def plan_view(
    ax: Any,
    t: FloatArray,
    x: FloatArray,
    predicted: FloatArray | None = None,
    reference: FloatArray | None = None,
    goal: FloatArray | None = None,
    ghosts: int = 4,
    marks: int = 24,
) -> None:
    """Draw on ax: the path (x, y) with ``marks`` heading arrows, the reference (K, >= 2) dashed,
    the goal poses (G, 3), and the predicted poses P_i (``predicted``, (N, m, n)) at ``ghosts``
    instants."""
    x = np.asarray(x, dtype=np.float64)
    ok = np.all(np.isfinite(x[:, :3]), axis=1)
    xs = x[ok]
    span = float(np.ptp(xs[:, :2], axis=0).max()) if xs.size else 1.0
    length = 0.04 * max(span, 0.1)
    if reference is not None and len(reference):
        ax.plot(reference[:, 0], reference[:, 1], "--", color="0.45", lw=1.2, label="reference")
    ax.plot(xs[:, 0], xs[:, 1], color="C0", lw=1.6, label="path")
    if xs.shape[0]:
        idx = np.linspace(0, xs.shape[0] - 1, min(marks, xs.shape[0])).astype(int)
        _arrows(ax, xs[idx], length, color="C0")
        ax.plot(*xs[0, :2], "o", color="C0", ms=5, label="start")
    if goal is not None and len(goal):
        g = np.atleast_2d(np.asarray(goal, dtype=np.float64))
        ax.plot(g[:, 0], g[:, 1], "*", color="C3", ms=12, label="goal")
        _arrows(ax, g, 2 * length, color="C3")
    if predicted is not None and predicted.shape[0] and ghosts > 0:
        n_steps = predicted.shape[0]
        for j, k in enumerate(np.linspace(0, n_steps - 1, ghosts + 2)[1:-1].astype(int)):
            for i in range(predicted.shape[1]):
                p = predicted[k, i : i + 1, :3]
                if not np.all(np.isfinite(p)):
                    continue
                label = f"P{i + 1} (ghosts)" if j == 0 else None
                ax.plot(p[0, 0], p[0, 1], "o", color=f"C{i + 1}", alpha=0.45, ms=6, label=label)
                _arrows(ax, p, 1.5 * length, color=f"C{i + 1}", alpha=0.45)
            if ok[k]:
                ax.annotate(f"t={t[k]:.1f}", x[k, :2], fontsize=6, color="0.3")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=7)


def followed_reference(path: Any, topic: str) -> tuple[FloatArray, FloatArray] | None:
    """The last goal or reference a recording's predictor/reference topic holds: stamps (K,)
    and poses (K, 3); None if the bag has none."""
    from delay_comp_ros.conventions import NS, quaternion_yaw
    from delay_comp_ros.recording.messages import iter_messages

    last = None
    for _, _, msg in iter_messages(path, [topic]):
        last = msg
    if last is None or not last.poses:
        return None
    t = np.array([p.header.stamp.sec + p.header.stamp.nanosec / NS for p in last.poses])
    o = [p.pose.orientation for p in last.poses]
    poses = np.array(
        [
            (p.pose.position.x, p.pose.position.y, quaternion_yaw(q.x, q.y, q.z, q.w))
            for p, q in zip(last.poses, o, strict=True)
        ]
    )
    return t, poses


def reference_at(stamps: FloatArray, poses: FloatArray, t: FloatArray) -> FloatArray:
    """(N, 2) reference positions at times t: a goal (one pose) everywhere; a path interpolated
    on its stamps, wrapped modulo its span when it is one closed lap (periodic)."""
    if poses.shape[0] == 1:
        return np.broadcast_to(poses[0, :2], (t.size, 2)).copy()
    closed = bool(np.allclose(poses[0, :2], poses[-1, :2], atol=1e-9))
    tt = np.asarray(t, dtype=np.float64)
    if closed:
        span = stamps[-1] - stamps[0]
        tt = np.where(tt >= stamps[0], stamps[0] + (tt - stamps[0]) % span, tt)
    return np.column_stack([np.interp(tt, stamps, poses[:, j]) for j in (0, 1)])


def plan_report(run: Any, out_dir: Any) -> tuple[dict[str, Any], list[Any]]:
    """Plan view (plan.png) of a recorded planar run and, when a goal or reference was
    recorded on predictor/reference, the tracking error over time (tracking_error.png)."""
    from delay_comp_ros.conventions import FOLLOWED_TOPIC
    from delay_comp_ros.recording.figures import pyplot
    from delay_comp_ros.recording.topics import bag_topic

    x, t = run.odom.values, run.odom.t
    if x.shape[0] < 2 or x.shape[1] < 3:
        return {}, []
    plt = pyplot()
    followed = (
        followed_reference(run.path, bag_topic(FOLLOWED_TOPIC))
        if bag_topic(FOLLOWED_TOPIC) in run.topics
        else None
    )
    predicted = None
    if run.predictions and all(p.values.shape[0] for p in run.predictions):
        count = min(p.values.shape[0] for p in run.predictions)
        predicted = np.stack([p.values[:count] for p in run.predictions], axis=1)
    fig, ax = plt.subplots(figsize=(8, 8))
    goal = ref_xy = None
    if followed is not None:
        stamps, poses = followed
        if poses.shape[0] == 1:
            goal = poses
        else:
            ref_xy = reference_at(stamps, poses, t)
    plan_view(ax, t, x, predicted, ref_xy, goal)
    fig.tight_layout()
    plots = [out_dir / "plan.png"]
    fig.savefig(plots[0], dpi=90)
    plt.close(fig)
    figures: dict[str, Any] = {}
    if followed is not None:
        stamps, poses = followed
        r = reference_at(stamps, poses, t)
        err = np.hypot(x[:, 0] - r[:, 0], x[:, 1] - r[:, 1])
        figures["reference_poses"] = int(poses.shape[0])
        figures["tracking_error_final"] = float(err[-1])
        figures["tracking_error_rms"] = float(np.sqrt(np.mean(err**2)))
        figures["tracking_error_max"] = float(np.max(err))
        if poses.shape[0] == 1:
            head = np.abs((x[:, 2] - poses[0, 2] + np.pi) % (2 * np.pi) - np.pi)
            figures["heading_error_final_deg"] = float(np.degrees(head[-1]))
        else:
            after = t >= stamps[-1]
            if after.any() and np.allclose(poses[0, :2], poses[-1, :2], atol=1e-9):
                figures["tracking_error_rms_after_first_lap"] = float(
                    np.sqrt(np.mean(err[after] ** 2))
                )
        fig, ax = plt.subplots(figsize=(9, 3.5))
        ax.semilogy(t, np.maximum(err, 1e-12))
        ax.set_xlabel("t [s]")
        ax.set_ylabel("|p - p_r| [m]")
        ax.set_title("tracking error" if poses.shape[0] > 1 else "distance to the goal")
        ax.grid(alpha=0.3)
        fig.tight_layout()
        plots.append(out_dir / "tracking_error.png")
        fig.savefig(plots[-1], dpi=90)
        plt.close(fig)
    return figures, plots
