"""Evaluation of recorded runs (pure): figures, PNG plots, Markdown/JSON report, re-prediction.

* :func:`run_figures` computes the numbers of a run read by :func:`.run.read_run`.
* :func:`write_report` writes ``report.md``, ``report.json`` and PNG plots into a folder.
* :func:`replay` feeds the recorded odometry and command history through a core predictor step by
  step and compares its P_i with what happened (e_i) and with the predictions recorded live.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from delay_comp_ros.core.delays import CommandHistory, Delays
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.metrics import trajectory_l2, trajectory_l2_published
from delay_comp_ros.core.registry import make_controller, make_predictor, make_system
from delay_comp_ros.recording.figures import pyplot
from delay_comp_ros.recording.run import (
    Run,
    Series,
    estimate_delays,
    realised_errors,
    state_at,
    state_error,
)

FloatArray = NDArray[np.float64]
#: the system a replay assumes when neither its caller nor the bag names one
DEFAULT_SYSTEM = "unicycle"


def signal_names(run: Run, system: str | None = None) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """Names of the states and inputs: the system's (``system``, else the one the bag records,
    else the unicycle, as bags recorded without one are) when it can be built and has the
    recorded n and m, else x1..xn and u1..um."""
    name = system or run.system or "unicycle"
    try:
        sys_ = make_system(name)
    except ConfigError:
        sys_ = None
    if sys_ is not None and (sys_.n, sys_.m) == (run.n, run.m):
        return tuple(sys_.state_names), tuple(sys_.input_names)
    return (
        tuple(f"x{j + 1}" for j in range(run.n)),
        tuple(f"u{j + 1}" for j in range(run.m)),
    )


def _stats(values: FloatArray) -> dict[str, float]:
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    if not v.size:
        return {}
    return {
        "mean": float(v.mean()),
        "p50": float(np.percentile(v, 50)),
        "p99": float(np.percentile(v, 99)),
        "max": float(v.max()),
    }


def _timing(run: Run) -> dict[str, Any]:
    """Steps, sim and wall duration, achieved rate, gaps in the step sequence."""
    k = run.steps(run.odom.t)
    steps = int(k.size)
    sim_s = float(run.odom.t[-1] - run.odom.t[0]) if steps > 1 else 0.0
    wall_s = float(run.odom.log_ns[-1] - run.odom.log_ns[0]) / 1e9 if steps > 1 else 0.0
    gaps = np.diff(k) - 1 if steps > 1 else np.zeros(0, dtype=np.int64)
    return {
        "steps": steps,
        "dt": run.dt,
        "sim_duration_s": sim_s,
        "wall_duration_s": wall_s,
        "steps_per_s": (steps - 1) / wall_s if wall_s > 0 else math.nan,
        "real_time_factor": sim_s / wall_s if wall_s > 0 else math.nan,
        "missing_odom_steps": int(gaps[gaps > 0].sum()),
        "repeated_odom_steps": int((gaps < 0).sum()),
    }


def _messages(run: Run) -> dict[str, Any]:
    """Late or missing messages: commands and predictions per odometry step, fault flags."""
    k_odom = set(run.steps(run.odom.t).tolist())
    k_cmd = run.steps(run.cmd.t[np.isfinite(run.cmd.t)]).tolist() if run.cmd.t.size else []
    out: dict[str, Any] = {
        "odom": int(run.odom.t.size),
        "cmd": int(run.cmd.t.size),
        "applied": int(run.applied.t.size),
        "status": int(run.status.t.size),
        "predictions": [int(p.t.size) for p in run.predictions],
        "cmd_alignment": run.cmd_alignment,
        # the last step is left out: the episode may end before its command
        "odom_steps_without_cmd": len(k_odom - set(k_cmd) - {max(k_odom, default=-1)}),
        "cmd_without_odom_step": len(set(k_cmd) - k_odom),
        "cmd_between_steps": int((~np.isfinite(run.cmd.t)).sum()),
    }
    if "fault_flags" in run.status_labels and run.status.values.size:
        flags = run.status.values[:, run.status_labels.index("fault_flags")]
        flags_int = np.nan_to_num(flags).astype(np.int64)
        out["status_rows_with_faults"] = int((flags_int != 0).sum())
        bits = {}
        for bit in range(16):
            n = int(((flags_int >> bit) & 1).sum())
            if n:
                bits[f"bit{bit}"] = n
        out["fault_flag_bits"] = bits
    # latency of the command after its odometry (receive time at the logger)
    ok = np.isfinite(run.cmd.t)
    if ok.any() and run.odom.t.size:
        k_o, k_c = run.steps(run.odom.t), run.steps(run.cmd.t[ok])
        pos = np.clip(np.searchsorted(k_o, k_c), 0, k_o.size - 1)
        same = k_o[pos] == k_c
        lat = (run.cmd.log_ns[ok][same] - run.odom.log_ns[pos][same]) / 1e6
        out["cmd_latency_ms"] = _stats(lat)
    return out


def run_figures(
    run: Run, delays: Sequence[float] | None = None, system: str | None = None
) -> dict[str, Any]:
    """The report's numbers: final |X|, trajectory L2, e_i, compute time, rate, messages."""
    x = run.odom.values
    states, inputs = signal_names(run, system)
    fig: dict[str, Any] = {
        "bag": str(run.path),
        "system": system or run.system,
        "state_names": list(states),
        "input_names": list(inputs),
        "topics": run.topics,
        "delays_s": list(delays) if delays is not None else list(estimate_delays(run)),
        "final_state": x[-1].tolist() if x.size else [],
        "final_norm": float(np.linalg.norm(x[-1])) if x.size else math.nan,
        "l2": trajectory_l2(x, run.dt) if x.shape[0] > 1 else math.nan,
        "l2_published_convention": trajectory_l2_published(x) if x.size else math.nan,
        **_timing(run),
        "messages": _messages(run),
    }
    errors = realised_errors(run)
    fig["max_prediction_error"] = [float(e.max()) if e.size else math.nan for _, e in errors]
    fig["mean_prediction_error"] = [float(e.mean()) if e.size else math.nan for _, e in errors]
    fig["prediction_error_samples"] = [int(e.size) for _, e in errors]
    if "compute_ms" in run.status_labels:
        fig["compute_ms"] = _stats(run.status.values[:, run.status_labels.index("compute_ms")])
    live = [c for c in run.status_labels if c.startswith("e_")]
    if live:
        cols = [run.status_labels.index(c) for c in live]
        fig["max_prediction_error_status"] = [
            float(np.nanmax(run.status.values[:, c]))
            if np.isfinite(run.status.values[:, c]).any()
            else math.nan
            for c in cols
        ]
    return fig


# ----------------------------------------------------------------------------------------------
# Plots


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


# ----------------------------------------------------------------------------------------------
# Report files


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


# ----------------------------------------------------------------------------------------------
# Re-prediction of a recorded run


@dataclass
class ReplayResult:
    """P_i of the replayed predictor per odometry step, its e_i, and the live comparison."""

    predictor: str
    delays: Delays
    t: FloatArray  # (K,) step times of the odometry fed in
    P: FloatArray  # (K, m, n) replayed predictions
    errors: list[tuple[FloatArray, FloatArray]]  # replayed (t target, e_i)
    live_errors: list[tuple[FloatArray, FloatArray]]  # recorded P_i (t target, e_i)
    live_diff: list[float]  # max |P_i replayed - P_i recorded| per i (NaN: none recorded)
    compared: list[int]  # how many predictions were compared per i
    wall_s: float

    def figures(self) -> dict[str, Any]:
        def mx(e: list[tuple[FloatArray, FloatArray]]) -> list[float]:
            return [float(v.max()) if v.size else math.nan for _, v in e]

        def mean(e: list[tuple[FloatArray, FloatArray]]) -> list[float]:
            return [float(v.mean()) if v.size else math.nan for _, v in e]

        steps = int(self.t.size)
        return {
            "predictor": self.predictor,
            "delays_s": list(self.delays.seconds),
            "dt": self.delays.dt,
            "steps": steps,
            "max_prediction_error": mx(self.errors),
            "mean_prediction_error": mean(self.errors),
            "live_max_prediction_error": mx(self.live_errors),
            "live_mean_prediction_error": mean(self.live_errors),
            "max_abs_diff_to_live": self.live_diff,
            "compared_to_live": self.compared,
            "wall_s": self.wall_s,
            "ms_per_prediction": 1e3 * self.wall_s / steps if steps else math.nan,
        }


def _cmd_by_step(run: Run) -> dict[int, FloatArray]:
    """The command of each step: the first one aligned to it (a later one is a watchdog's)."""
    ok = np.isfinite(run.cmd.t)
    out: dict[int, FloatArray] = {}
    for k, u in zip(run.steps(run.cmd.t[ok]).tolist(), run.cmd.values[ok], strict=True):
        out.setdefault(k, u)
    return out


def _extra_cmds(run: Run) -> list[tuple[int, FloatArray]]:
    """(receive time, command) of the commands that belong to no step, in order."""
    bad = ~np.isfinite(run.cmd.t)
    return list(zip(run.cmd.log_ns[bad].tolist(), run.cmd.values[bad], strict=True))


def replay(
    run: Run,
    predictor: str,
    *,
    delays: Sequence[float] | None = None,
    system: str | None = None,
    controller: str | None = None,
    initial_history: Sequence[float] | None = None,
    **options: Any,
) -> ReplayResult:
    """Feed the recorded odometry X_k and the recorded commands through ``predictor``.

    At every recorded odometry step k (in order) P_k = predictor.predict(X_k, k, history), then
    the command recorded for step k enters the history (a step without a recorded command holds
    the previous one, as the plant does; a command sent between steps, such as a watchdog's
    zero, holds from the step after the last one recorded). ``system``: by default the one the
    bag records, else DEFAULT_SYSTEM.
    """
    import time

    sys_ = make_system(system or run.system or DEFAULT_SYSTEM)
    ctrl = make_controller(controller, sys_)
    d = Delays(tuple(delays) if delays is not None else estimate_delays(run), run.dt)
    pred = make_predictor(predictor, sys_, ctrl, d, **options)
    history = CommandHistory(d, initial=initial_history)
    cmds = _cmd_by_step(run)
    extras = _extra_cmds(run)
    ks = run.steps(run.odom.t)
    out = np.full((ks.size, d.m, sys_.n), np.nan)
    pred.warmup()
    start = time.perf_counter()
    for j, k in enumerate(ks.tolist()):
        if k < history.next_step:
            continue  # a repeated step: the live node rejects it too
        while extras and extras[0][0] < run.odom.log_ns[j]:
            if history.next_step < k:  # sent between steps: it holds from the next step on
                history.record(history.next_step, extras[0][1])
            extras.pop(0)
        out[j] = pred.predict(run.odom.values[j], k, history).P
        u = cmds.get(k)
        if u is not None:
            history.record(k, u)
    wall = time.perf_counter() - start
    targets = [run.odom.t + s for s in d.seconds]
    series = [Series(targets[i], out[:, i], run.odom.log_ns) for i in range(d.m)]
    diff, compared = _compare_live(run, series)
    return ReplayResult(
        predictor,
        d,
        run.odom.t,
        out,
        realised_errors(run, series),
        realised_errors(run),
        diff,
        compared,
        wall,
    )


def _compare_live(run: Run, series: Sequence[Series]) -> tuple[list[float], list[int]]:
    """max |P replayed - P recorded| per predictor, matched by the predicted step."""
    diffs, counts = [], []
    for i, s in enumerate(series):
        if i >= len(run.predictions) or not run.predictions[i].t.size:
            diffs.append(math.nan)
            counts.append(0)
            continue
        live = run.predictions[i]
        k_rep = run.steps(s.t)
        pos = np.clip(np.searchsorted(k_rep, run.steps(live.t)), 0, k_rep.size - 1)
        ok = (k_rep[pos] == run.steps(live.t)) & np.isfinite(s.values[pos]).all(axis=1)
        d = state_error(s.values[pos][ok], live.values[ok]) if ok.any() else np.zeros(0)
        diffs.append(float(d.max()) if d.size else math.nan)
        counts.append(int(ok.sum()))
    return diffs, counts


def plot_replay(run: Run, result: ReplayResult, path: Path) -> Path:
    """e_i of the replayed predictor beside the predictor that ran live."""
    extra = [
        (f"e_{i + 1} replayed ({result.predictor})", t, e) for i, (t, e) in enumerate(result.errors)
    ]
    return plot_errors(result.live_errors, path, extra)


__all__ = ["ReplayResult", "replay", "run_figures", "state_at", "write_report"]
