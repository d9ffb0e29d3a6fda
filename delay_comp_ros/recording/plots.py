"""PNG plots of a recorded run: states, commands, predictions, prediction errors, timing."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from delay_comp_ros.core.types import FloatArray
from delay_comp_ros.recording.figures import pyplot
from delay_comp_ros.recording.run import Run
from delay_comp_ros.recording.run_figures import signal_names


def _save(fig: Any, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    pyplot().close(fig)
    return path


def plot_states(run: Run, path: Path, system: str | None = None) -> Path:
    """Each recorded state against time."""
    plt = pyplot()
    names = signal_names(run, system)[0]
    fig, axes = plt.subplots(len(names), 1, figsize=(8, 6.5), sharex=True, squeeze=False)
    axes = axes[:, 0]
    for j, name in enumerate(names):
        axes[j].plot(run.odom.t, run.odom.values[:, j], lw=1)
        axes[j].set_ylabel(name)
        axes[j].grid(alpha=0.3)
    axes[0].set_title("state X(t) (odometry)")
    axes[-1].set_xlabel("t [s]")
    return _save(fig, path)


def plot_commands(run: Run, path: Path, system: str | None = None) -> Path:
    """Each input computed (cmd_vel) and applied (after its delay) against time."""
    plt = pyplot()
    names = signal_names(run, system)[1]
    height = 5.5 if len(names) <= 2 else 2.75 * len(names)
    fig, axes = plt.subplots(len(names), 1, figsize=(8, height), sharex=True, squeeze=False)
    axes = axes[:, 0]
    applied = run.applied if run.applied.t.size else run.odom_twist
    for j, name in enumerate(names):
        axes[j].plot(run.cmd.t, run.cmd.values[:, j], lw=1, label=f"{name} computed (cmd_vel)")
        axes[j].plot(
            applied.t,
            applied.values[:, j],
            lw=1,
            ls="--",
            label=f"{name} applied (after D_{j + 1})",
        )
        axes[j].set_ylabel(name)
        axes[j].legend(loc="best", fontsize=8)
        axes[j].grid(alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    return _save(fig, path)


def plot_predictions(
    run: Run, path: Path, delays: Sequence[float], system: str | None = None
) -> Path:
    """Each P_i plotted at the time it predicts (t + D_i) over the true state."""
    plt = pyplot()
    names = signal_names(run, system)[0]
    m = max(len(run.predictions), 1)
    fig, axes = plt.subplots(len(names), m, figsize=(4.5 * m, 6.5), sharex=True, squeeze=False)
    for i, series in enumerate(run.predictions):
        for j, name in enumerate(names):
            ax = axes[j][i]
            ax.plot(run.odom.t, run.odom.values[:, j], lw=1.2, label="X(t)")
            ax.plot(series.t, series.values[:, j], lw=1, ls="--", label=f"P_{i + 1}(t - D_{i + 1})")
            ax.set_ylabel(name)
            ax.grid(alpha=0.3)
        d = delays[i] if i < len(delays) else math.nan
        axes[0][i].set_title(f"P_{i + 1} vs truth shifted by D_{i + 1} = {d:g} s")
        axes[0][i].legend(loc="best", fontsize=8)
        axes[-1][i].set_xlabel("t [s]")
    return _save(fig, path)


def plot_errors(
    errors: Sequence[tuple[FloatArray, FloatArray]],
    path: Path,
    extra: Sequence[tuple[str, FloatArray, FloatArray]] = (),
    bound: float | None = None,
) -> Path:
    """e_i over time (log scale); ``bound``: a supervisor error bound drawn across (on a
    physics plant e_i is the model error, docs/physics.md)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8, 3.8))
    for i, (t, e) in enumerate(errors):
        ax.semilogy(t, np.maximum(e, 1e-17), lw=1, label=f"e_{i + 1} (recorded P_{i + 1})")
    for label, t, e in extra:
        ax.semilogy(t, np.maximum(e, 1e-17), lw=1, ls="--", label=label)
    if bound is not None:
        ax.axhline(bound, color="k", ls=":", lw=1, label=f"error bound {bound:g}")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("|P_i(t - D_i) - X(t)|")
    ax.set_title("realised prediction error")
    ax.grid(alpha=0.3, which="both")
    ax.legend(loc="best", fontsize=8)
    return _save(fig, path)


def plot_timing(run: Run, path: Path) -> Path:
    """Compute time per step and the achieved step rate (logger receive times)."""
    plt = pyplot()
    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    if "compute_ms" in run.status_labels:
        axes[0].plot(
            run.status.t, run.status.values[:, run.status_labels.index("compute_ms")], lw=0.6
        )
    axes[0].set_ylabel("compute [ms]")
    axes[0].set_title("predictor compute time per step")
    if run.odom.t.size > 1:
        wall = np.diff(run.odom.log_ns) / 1e9
        win = max(1, min(100, wall.size // 20))
        rate = win / np.maximum(np.convolve(wall, np.ones(win), "valid"), 1e-12)
        axes[1].plot(run.odom.t[win:], rate, lw=0.8)
    axes[1].set_ylabel("steps / s (wall)")
    axes[1].set_xlabel("t [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
    return _save(fig, path)
