"""The report of a recorded run: ``report.md``, ``report.json`` and PNG plots in a folder.

* :func:`.run_figures.run_figures` computes the numbers of a run read by :func:`.run.read_run`.
* :func:`write_report` writes ``report.md``, ``report.json`` and PNG plots into a folder.
* :func:`.replay.replay` re-predicts a recorded run with any core predictor.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from delay_comp_ros.recording.plots import (
    plot_commands,
    plot_errors,
    plot_predictions,
    plot_states,
    plot_timing,
)
from delay_comp_ros.recording.prediction_errors import realised_errors
from delay_comp_ros.recording.run import Run
from delay_comp_ros.recording.run_figures import run_figures


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, list):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return str(v)


def _markdown(fig: dict[str, Any], plots: Sequence[Path]) -> str:
    rows = ["| figure | value |", "|---|---|"]
    keys = (
        "steps",
        "dt",
        "system",
        "state_names",
        "input_names",
        "sim_duration_s",
        "wall_duration_s",
        "steps_per_s",
        "real_time_factor",
        "delays_s",
        "final_state",
        "final_norm",
        "l2",
        "l2_published_convention",
        "max_prediction_error",
        "mean_prediction_error",
        "max_prediction_error_status",
        "missing_odom_steps",
        "repeated_odom_steps",
    )
    rows += [f"| {k} | {_fmt(fig[k])} |" for k in keys if fig.get(k) is not None]
    for k, v in fig.get("compute_ms", {}).items():
        rows.append(f"| compute_ms {k} | {_fmt(v)} |")
    msgs = [f"| {k} | {_fmt(v)} |" for k, v in fig["messages"].items()]
    topics = [f"| {t} | {ty} |" for t, ty in sorted(fig["topics"].items())]
    images = [f"![{p.stem}]({p.name})" for p in plots]
    return "\n".join(
        [
            f"# Run report: {fig['bag']}",
            "",
            "l2 is the trajectory norm sqrt(int |X|^2 dt) (trapezoid over the recorded steps); the",
            "published convention sums |X_k|^2 * 0.01. e_i(t) = |P_i(t - D_i) - X(t)| from the",
            "recorded predictions and odometry (yaw difference modulo 2 pi).",
            "",
            *rows,
            "",
            "## Messages",
            "",
            "| item | value |",
            "|---|---|",
            *msgs,
            "",
            "## Topics",
            "",
            "| topic | type |",
            "|---|---|",
            *topics,
            "",
            "## Plots",
            "",
            *images,
            "",
        ]
    )


def json_safe(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: json_safe(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [json_safe(x) for x in v]
    return v


def write_report(
    run: Run,
    out_dir: Path,
    delays: Sequence[float] | None = None,
    system: str | None = None,
) -> tuple[dict[str, Any], list[Path]]:
    """Write report.md, report.json and the PNG plots into ``out_dir``; returns (figures, files).

    States and inputs are named after ``system``, else the system the bag records (x1.., u1..
    when neither is known).
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    fig = run_figures(run, delays, system)
    plots = [
        plot_states(run, out_dir / "states.png", system),
        plot_commands(run, out_dir / "commands.png", system),
    ]
    if run.predictions:
        plots.append(plot_predictions(run, out_dir / "predictions.png", fig["delays_s"], system))
        plots.append(plot_errors(realised_errors(run), out_dir / "prediction_errors.png"))
    plots.append(plot_timing(run, out_dir / "timing.png"))
    if tuple(fig["state_names"][:3]) == ("x", "y", "theta"):  # plan view, tracking error
        from delay_comp_ros.recording.plan import plan_report

        tracking, more = plan_report(run, out_dir)
        fig.update(tracking)
        plots += more
    fig["plots"] = [p.name for p in plots]
    (out_dir / "report.json").write_text(json.dumps(json_safe(fig), indent=2) + "\n")
    (out_dir / "report.md").write_text(_markdown(fig, plots))
    return fig, [out_dir / "report.md", out_dir / "report.json", *plots]
