"""PNG plots of closed-loop runs (matplotlib, no display needed)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from delay_comp_ros.recording.figures import pyplot
from delay_comp_ros.recording.plan import plan_view


def plot_run(
    result: Any,
    state_names: tuple[str, ...],
    input_names: tuple[str, ...],
    path: Path,
    title: str = "",
    reference: Any = None,
) -> None:
    """States; commands computed and applied; each P_i against the truth shifted by D_i; e_i.

    For a planar robot (states x, y, theta) a plan view beside them: the path with heading
    marks, the reference (a ``core.references.Reference``) or goal, the predicted poses P_i.
    """
    plt = pyplot()
    t, x, delays = result.t, result.x, result.delays
    planar = tuple(state_names[:3]) == ("x", "y", "theta")
    if planar:
        fig = plt.figure(figsize=(17, 11))
        grid = fig.add_gridspec(4, 2, width_ratios=(1.0, 0.9))
        axes = [fig.add_subplot(grid[0, 0])]
        axes += [fig.add_subplot(grid[r, 0], sharex=axes[0]) for r in range(1, 4)]
        plan_ax = fig.add_subplot(grid[:, 1])
        goal = ref_track = None
        target = reference.target if reference is not None else None
        if target is not None:
            goal = np.asarray(target.data[:3])[None]
        if reference is not None and not reference.is_goal:
            ref_track = reference.at(t)
        plan_view(plan_ax, t, x, result.P, ref_track, goal)
    else:
        fig, axes = plt.subplots(4, 1, figsize=(9, 11), sharex=True)
    for j, name in enumerate(state_names):
        axes[0].plot(t, x[:, j], label=name)
    axes[0].set_ylabel("state")
    for j, name in enumerate(input_names):
        line = axes[1].plot(t[:-1], result.u[:, j], label=f"{name} computed")[0]
        axes[1].plot(
            t[:-1], result.applied[:, j], "--", color=line.get_color(), label=f"{name} applied"
        )
    axes[1].set_ylabel("command")
    for i, d in enumerate(delays.seconds):
        for j, name in enumerate(state_names):
            axes[2].plot(
                t[:-1] + d,
                result.P[:, i, j],
                lw=2.5,
                alpha=0.5,
                label=f"P{i + 1} {name}" if i == 0 else None,
            )
    for j, name in enumerate(state_names):
        axes[2].plot(t, x[:, j], "k:", lw=1, label=f"X {name}" if j == 0 else None)
    axes[2].set_ylabel("P_i(t - D_i) vs X(t)")
    for i, err in enumerate(result.prediction_errors()):
        d = delays.steps[i]
        axes[3].semilogy(t[d : d + err.size], np.maximum(err, 1e-17), label=f"e{i + 1}")
    axes[3].set_ylabel("|P_i(t - D_i) - X(t)|")
    axes[3].set_xlabel("t [s]")
    for ax in axes[:4]:
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=7, ncol=3)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
