"""PNG plots of closed-loop runs (matplotlib, no display needed)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from delay_comp_ros.recording.figures import pyplot


def plot_run(
    result: Any,
    state_names: tuple[str, ...],
    input_names: tuple[str, ...],
    path: Path,
    title: str = "",
) -> None:
    """States; commands computed and applied; each P_i against the truth shifted by D_i; e_i."""
    plt = pyplot()
    t, x, delays = result.t, result.x, result.delays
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
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=7, ncol=3)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
