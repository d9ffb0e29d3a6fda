"""A recorded run of the stack read into numpy arrays (:class:`Run`, :func:`read_run`); no rclpy."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from delay_comp_ros.conventions import CMD_FIELDS, NS, ODOM_STATES, prediction_topic
from delay_comp_ros.core.types import FloatArray
from delay_comp_ros.recording.align import (
    align_commands,
    input_count,
    prediction_series,
    status_series,
)
from delay_comp_ros.recording.messages import (
    bag_custom_data,
    bag_topics,
    iter_messages,
    labels_of,
    pose_row,
    stamp_seconds,
    twist_row,
)
from delay_comp_ros.recording.series import YAW, Series, unwrap_yaw
from delay_comp_ros.recording.topics import MissingTopicsError, TopicNames, prediction_topics


@dataclass
class Run:
    """A recorded run: odometry states (yaw unwrapped), commands, applied commands, P_i, status.

    n states come from the odometry (x, y, theta: the n = 3 an Odometry carries), m inputs from
    the prediction topics, else the status rows, else the command fields in use.
    """

    path: Path
    topics: dict[str, str]
    odom: Series  # values: x, y, theta (unwrapped)
    odom_twist: Series  # values: u_1..u_m (applied, from the odometry twist)
    cmd: Series  # values: u_1..u_m; t = time of the step that computed it
    applied: Series  # values: u_1..u_m; t = step the commands were applied on
    predictions: list[Series]  # values: x, y, theta; t = the time predicted (t_k + D_i)
    status: Series  # values: the rows of predictor/status
    status_labels: list[str]
    dt: float
    cmd_alignment: str = ""
    counts: dict[str, int] = field(default_factory=dict)
    metadata: dict[str, str] = field(default_factory=dict)  # the bag's custom data

    @property
    def n(self) -> int:
        """Number of states (the odometry's)."""
        return int(self.odom.values.shape[1])

    @property
    def m(self) -> int:
        """Number of inputs."""
        return len(self.predictions) or int(self.cmd.values.shape[1])

    @property
    def system(self) -> str | None:
        """The system the bag says it recorded (custom data ``system``), if any."""
        return self.metadata.get("system") or None

    def steps(self, t: FloatArray) -> NDArray[np.int64]:
        """Step indices k = round(t / dt); -1 where t is NaN."""
        t = np.asarray(t, dtype=np.float64)
        ok = np.isfinite(t)
        return np.where(ok, np.rint(np.where(ok, t, 0.0) / self.dt), -1).astype(np.int64)

    def per_step(self, delays: Sequence[float] | None = None) -> dict[str, Any]:
        """Everything on the odometry's step grid (NaN where a step has no sample).

        k (K,), t (K,), x (K, n), cmd and applied (K, m), P (K, m, n) indexed by the step
        that computed it (its target minus D_i), status (K, columns).
        """
        k = self.steps(self.odom.t)
        d = estimate_delays(self) if delays is None else tuple(delays)
        m = max(len(self.predictions), self.cmd.values.shape[1])
        p = np.full((k.size, m, self.n), np.nan)
        for i, series in enumerate(self.predictions):
            if i < len(d) and math.isfinite(d[i]):
                p[:, i] = _on_grid(k, self.steps(series.t - d[i]), series.values)
        return {
            "k": k,
            "t": self.odom.t,
            "x": self.odom.values,
            "cmd": _on_grid(k, self.steps(self.cmd.t), self.cmd.values),
            "applied": _on_grid(k, self.steps(self.applied.t), self.applied.values),
            "P": p,
            "status": _on_grid(k, self.steps(self.status.t), self.status.values),
            "status_labels": list(self.status_labels),
        }


def _on_grid(k: NDArray[np.int64], ks: NDArray[np.int64], values: FloatArray) -> FloatArray:
    """Rows of ``values`` (at steps ks) placed on the step grid k; the first row of a step wins."""
    out = np.full((k.size, values.shape[1] if values.ndim == 2 else 0), np.nan)
    if not ks.size or not k.size:
        return out
    pos = np.searchsorted(k, ks)
    ok = (pos < k.size) & (ks >= 0)
    ok[ok] &= k[pos[ok]] == ks[ok]
    idx = np.nonzero(ok)[0][::-1]  # reversed: the first sample of a step is written last
    out[pos[idx]] = values[idx]
    return out


def read_run(
    path: Path | str,
    names: TopicNames | None = None,
    require: Sequence[str] = ("odom", "cmd"),
    backend: str = "rosbags",
) -> Run:
    """Read a run recorded from the stack; MissingTopicsError lists what a required role lacks."""
    path = Path(path)
    names = names or TopicNames()
    found = bag_topics(path)
    preds = prediction_topics(found, names)
    wanted = {
        "odom": names.odom,
        "cmd": names.cmd,
        "applied": names.applied,
        "status": names.status,
    }
    missing = [
        f"{role} ({wanted[role]})"
        for role in require
        if role in wanted and found.get(wanted[role], ("", 0))[1] == 0
    ]
    if "predictions" in require and not preds:
        missing.append(
            f"predictions ({names.odom.rsplit('/', 1)[0]}/{prediction_topic(0)[:-1]}<i>)"
        )
    if missing:
        raise MissingTopicsError(path, missing, found)
    rows: dict[str, list[Any]] = {t: [] for t in (*wanted.values(), *preds)}
    stamps: dict[str, list[int]] = {t: [] for t in rows}
    labels: list[str] = []
    for topic, log_ns, msg in iter_messages(path, [t for t in rows if t in found], backend):
        stamps[topic].append(log_ns)
        if topic == names.status:
            labels = labels or labels_of(msg)
            rows[topic].append([float(v) for v in msg.data])
        elif topic in (names.odom, *preds):
            rows[topic].append(
                (stamp_seconds(msg.header.stamp), *pose_row(msg), *twist_row(msg.twist.twist))
            )
        else:
            has_header = hasattr(msg, "header")
            twist = msg.twist if has_header else msg
            rows[topic].append(
                (stamp_seconds(msg.header.stamp) if has_header else math.nan, *twist_row(twist))
            )
    run = _assemble(path, found, names, preds, rows, stamps, labels)
    run.metadata = bag_custom_data(path)
    return run


def _arr(rows: list[Any], width: int) -> FloatArray:
    return np.asarray(rows, dtype=np.float64).reshape(-1, width) if rows else np.zeros((0, width))


def _assemble(
    path: Path,
    found: dict[str, tuple[str, int]],
    names: TopicNames,
    preds: tuple[str, ...],
    rows: dict[str, list[Any]],
    stamps: dict[str, list[int]],
    labels: list[str],
) -> Run:
    def logs(topic: str) -> NDArray[np.int64]:
        return np.asarray(stamps[topic], dtype=np.int64)

    n, fields = ODOM_STATES, len(CMD_FIELDS)
    od = _arr(rows[names.odom], 1 + n + fields)
    order = np.argsort(od[:, 0], kind="stable")
    od, od_log = od[order], logs(names.odom)[order]
    od[:, 1 + YAW] = unwrap_yaw(od[:, 1 + YAW])
    dt = round(float(np.median(np.diff(od[:, 0]))) * NS) / NS if od.shape[0] > 1 else 1.0
    c = _arr(rows[names.cmd], 1 + fields)
    m = input_count(len(preds), labels, c[:, 1:])
    odom = Series(od[:, 0], od[:, 1 : 1 + n], od_log)
    twist = Series(od[:, 0], od[:, 1 + n : 1 + n + m], od_log)
    status = status_series(rows[names.status], logs(names.status))
    cmd, how = align_commands(c[:, : 1 + m], logs(names.cmd), odom, status)
    ap = _arr(rows[names.applied], 1 + fields)
    applied = Series(ap[:, 0], ap[:, 1 : 1 + m], logs(names.applied))
    predictions = [
        prediction_series(_arr(rows[t], 1 + n + fields)[:, : 1 + n], logs(t), odom) for t in preds
    ]
    counts = {t: len(v) for t, v in rows.items()}
    types = {t: ty for t, (ty, _) in found.items()}
    return Run(path, types, odom, twist, cmd, applied, predictions, status, labels, dt, how, counts)


def estimate_delays(run: Run) -> tuple[float, ...]:
    """D_i from the recording: predicted time minus the time of the step that made it (median)."""
    out = []
    for series in run.predictions:
        made = _made_at(run, series)
        ok = np.isfinite(made)
        d = float(np.median(series.t[ok] - made[ok])) if ok.any() else math.nan
        out.append(round(d / run.dt) * round(run.dt * NS) / NS if math.isfinite(d) else d)
    return tuple(out)


def _made_at(run: Run, series: Series) -> FloatArray:
    n = series.t.shape[0]
    if run.cmd.t.shape[0] == n and run.cmd_alignment != "receive time":
        return run.cmd.t
    ok = np.isfinite(run.cmd.t)
    if int(ok.sum()) == n:
        finite: FloatArray = run.cmd.t[ok]
        return finite
    if run.odom.t.shape[0] - n in (0, 1):
        return run.odom.t[:n]
    idx = np.searchsorted(run.odom.log_ns, series.log_ns, side="right") - 1
    made: FloatArray = np.where(idx >= 0, run.odom.t[np.clip(idx, 0, None)], np.nan)
    return made
