"""What identification reads from a recording: the commands held on their grid, the measured
inputs (the odometry's twist where it is filled, else differences of its poses) and the input
names."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from delay_comp_ros.conventions import NS
from delay_comp_ros.core.types import FloatArray
from delay_comp_ros.recording.run import Run
from delay_comp_ros.recording.series import YAW

#: the twist fields the pose can measure: u_1 = angular.z (yaw rate), u_2 = linear.x (speed)
POSE_INPUTS = 2
#: a twist whose gain against the pose is off by more than this is reported (``twist_vs_pose``)
TWIST_POSE_TOLERANCE = 0.1


@dataclass
class Signals:
    """Commands on a uniform grid and the measured inputs.

    u (N, m): command held on [t0 + k h, t0 + (k + 1) h); measurement j of input i, y[j, i],
    is the input applied on average over [end[j] - span[j], end[j]); source[i] says from what.
    """

    h: float
    t0: float
    u: FloatArray
    end: FloatArray
    span: FloatArray
    y: FloatArray
    source: list[str]
    cmd_times: str
    initial: FloatArray


def input_names(run: Run) -> list[str]:
    """The names of the recorded system's inputs (omega, v for the unicycle), else u1..um."""
    from delay_comp_ros.core.errors import ConfigError
    from delay_comp_ros.core.registry import make_system

    try:
        system = make_system(run.system or "unicycle")
    except (ConfigError, ImportError, ValueError):
        system = None
    if system is not None and system.m == run.m:
        return list(system.input_names)
    return [f"u{i + 1}" for i in range(run.m)]


def command_times(run: Run) -> tuple[FloatArray, str]:
    """Times of the commands on the odometry's clock, and where they came from.

    Their stamps (TwistStamped) or the predictor's status rows where the bag has them (one row
    per command, both topics in order, so the k-th row times the k-th command); else the
    bag's receive times moved onto the odometry's clock by the median of stamp - receive time
    of the odometry (a robot's bag: the estimate then includes the odometry's latency).
    """
    t = run.cmd.t
    rows = run.status.t
    extra = t.size - rows.size
    if run.cmd_alignment == "status rows" and 0 <= extra <= 2 and np.all(np.isfinite(rows)):
        # one status row per command, each topic in order (a watchdog's zero may follow)
        return np.concatenate([rows, np.full(extra, np.nan)]), "status rows"
    if run.cmd_alignment in ("stamp", "status rows") and np.isfinite(t).mean() > 0.5:
        return t, "stamps" if run.cmd_alignment == "stamp" else "status rows"
    if not run.odom.t.size or not run.cmd.log_ns.size:
        return t, run.cmd_alignment
    offset = float(np.median(run.odom.t - run.odom.log_ns / NS))
    return run.cmd.log_ns / NS + offset, "receive times"


def _grid(t: FloatArray, u: FloatArray, t_last: float) -> tuple[float, float, FloatArray]:
    """Commands (sorted times t, values u) held on a uniform grid of their median period."""
    diffs = np.diff(t)
    diffs = diffs[diffs > 0]
    h = round(float(np.median(diffs)) * NS) / NS if diffs.size else 1.0
    t0 = float(t[0])
    n = max(int(math.ceil((t_last - t0) / h - 1e-9)) + 1, 1)
    knots = t0 + h * np.arange(n)
    idx = np.searchsorted(t, knots + 1e-6 * h, side="right") - 1
    return h, t0, u[np.clip(idx, 0, None)]


def signals_from_run(run: Run, source: str = "auto", initial: Sequence[float] = ()) -> Signals:
    """Commands and measured inputs of a recording; ``source`` auto, twist or pose."""
    m = run.m
    t_cmd, how = command_times(run)
    ok = np.isfinite(t_cmd)
    order = np.argsort(t_cmd[ok], kind="stable")
    tc, uc = t_cmd[ok][order], run.cmd.values[ok][order][:, :m]
    t_od, x = run.odom.t, run.odom.values
    init = np.zeros(m) if not len(initial) else np.asarray(initial, dtype=np.float64)
    if tc.size < 2 or t_od.size < 3:
        empty = np.zeros((0, m))
        return Signals(1.0, 0.0, uc, t_od[:0], empty, empty, [source] * m, how, init)
    h, t0, u = _grid(tc, uc, float(t_od[-1]))
    twist = run.odom_twist.values[:, :m]
    filled = np.any(twist != 0.0, axis=0) if twist.size else np.zeros(m, dtype=bool)
    use_twist = [source == "twist" or (source == "auto" and bool(filled[i])) for i in range(m)]
    end = t_od[1:]
    span = np.diff(t_od)
    y = np.full((end.size, m), np.nan)
    pose = _pose_inputs(x)
    names = []
    for i in range(m):
        if use_twist[i]:
            y[:, i] = twist[1:, i]
            names.append("twist")
        else:
            if i < POSE_INPUTS:
                y[:, i] = pose[:, i] / span
            names.append("pose")
    # A twist sample is the input of the command step before its stamp, a pose difference the
    # input over the interval: two spans, one per source.
    spans = np.where(np.array(use_twist)[None, :], h, span[:, None])
    keep = span > 0
    return Signals(h, t0, u, end[keep], spans[keep], y[keep], names, how, init)


def _pose_inputs(x: FloatArray) -> FloatArray:
    """Yaw change and distance along the chord's heading (arc corrected) between poses."""
    d = np.diff(x, axis=0)
    dyaw = d[:, YAW]
    heading = x[:-1, YAW] + 0.5 * dyaw
    chord = d[:, 0] * np.cos(heading) + d[:, 1] * np.sin(heading)
    arc = chord / np.sinc(dyaw / (2.0 * math.pi))  # chord = arc * sin(a/2) / (a/2)
    return np.stack([dyaw, arc], axis=1)


def twist_vs_pose(run: Run) -> list[float | None]:
    """Per input, what the pose measures against what the twist says: the least-squares gain g
    of pose rate = g * twist over the recording (None where the twist is not filled, the pose
    cannot measure the input, or the twist never moves). A skid-steer base's wheel odometry
    gives g well below 1 on the yaw rate: its twist is the wheels', not the base's."""
    m, t, x = run.m, run.odom.t, run.odom.values
    twist = run.odom_twist.values[:, :m] if run.odom_twist.values.size else np.zeros((0, m))
    out: list[float | None] = [None] * m
    if t.size < 3 or twist.shape[0] != t.size:
        return out
    span = np.diff(t)
    keep = span > 0
    rate = _pose_inputs(x)[keep] / span[keep, None]
    for i in range(min(m, POSE_INPUTS)):
        w = twist[1:, i][keep]
        denom = float(np.dot(w, w))
        if np.any(w != 0.0) and denom > 0.0 and np.all(np.isfinite(rate[:, i])):
            out[i] = float(np.dot(rate[:, i], w) / denom)
    return out
