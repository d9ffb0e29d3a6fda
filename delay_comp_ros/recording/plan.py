"""The plan view of a unicycle run: path with heading marks, reference, goal, predicted poses."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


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
