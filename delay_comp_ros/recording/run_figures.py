"""The numbers of a recorded run: the report's figures and the ``run`` command's summary."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.metrics import trajectory_l2, trajectory_l2_published
from delay_comp_ros.core.registry import make_system
from delay_comp_ros.core.types import FloatArray
from delay_comp_ros.recording.prediction_errors import realised_errors
from delay_comp_ros.recording.run import Run, estimate_delays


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


def run_summary(run: Run, dt: float) -> dict[str, Any]:
    """The run command's summary of its bag: final |X|, trajectory L2 at the odometry's stamps
    (any odometry rate, nominal step dt), the max of the live e_i of the status rows, the mean
    compute time."""
    xs = run.odom.values
    out: dict[str, Any] = {
        "odom_messages": len(xs),
        "final_norm": float(np.linalg.norm(xs[-1])) if len(xs) else None,
        "l2": trajectory_l2(xs, dt, run.odom.t) if len(xs) > 1 else None,
    }
    table = run.status.values
    if len(table):
        errors = table[:, 2:-1]
        out["max_prediction_error"] = [
            float(np.nanmax(col)) if np.isfinite(col).any() else None for col in errors.T
        ]
        out["compute_ms_mean"] = float(table[:, 1].mean())
        out["status_messages"] = len(table)
    return out
