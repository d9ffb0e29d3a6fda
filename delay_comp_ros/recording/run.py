"""A recorded run of the stack read into numpy arrays (:class:`Run`, :func:`read_run`); no rclpy."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from delay_comp_ros.conventions import (
    APPLIED_TOPIC,
    CMD_FIELDS,
    CMD_TOPIC,
    NS,
    ODOM_STATES,
    ODOM_TOPIC,
    STATUS_TOPIC,
    TWO_PI,
    prediction_topic,
    quaternion_yaw,
    unwrap,
)
from delay_comp_ros.recording.storage import BagError, FloatArray, _mcap_file, jazzy_typestore

ROLES = ("odom", "cmd", "applied", "status", "predictions")
#: column of the yaw in an odometry state (x, y, theta)
YAW = 2
#: command fields read when neither predictions nor status rows tell m (u_1, u_2 always)
MIN_CMD_FIELDS = 2


def prediction_index(name: str) -> int | None:
    """i of a topic named ``prediction_<i>`` (``prediction_topic(i - 1)``), else None."""
    head = prediction_topic(0)[:-1]
    tail = name[len(head) :]
    return int(tail) if name.startswith(head) and tail.isdigit() else None


def bag_topic(name: str) -> str:
    """The name a relative topic of the stack has in a bag recorded in the root namespace."""
    return name if name.startswith("/") else f"/{name}"


@dataclass
class TopicNames:
    """Topic names of the stack in a bag; ``predictions`` empty means 'every prediction_<i>'."""

    odom: str = bag_topic(ODOM_TOPIC)
    cmd: str = bag_topic(CMD_TOPIC)
    applied: str = bag_topic(APPLIED_TOPIC)
    status: str = bag_topic(STATUS_TOPIC)
    predictions: tuple[str, ...] = ()

    @classmethod
    def from_overrides(cls, items: Sequence[str]) -> TopicNames:
        """Names from 'role=/topic' strings (role: odom, cmd, applied, status, prediction_<i>)."""
        names = cls()
        preds: dict[int, str] = {}
        for item in items:
            role, sep, topic = item.partition("=")
            topic = topic if topic.startswith("/") else f"/{topic}"
            index = prediction_index(role)
            if index is not None and sep:
                preds[index] = topic
            elif role in ROLES[:4] and sep and topic != "/":
                setattr(names, role, topic)
            else:
                msg = (
                    f"--topic {item!r}: expected ROLE=TOPIC, ROLE one of odom, cmd, applied, "
                    "status, prediction_<i>"
                )
                raise BagError(msg)
        if preds:
            names.predictions = tuple(preds[i] for i in sorted(preds))
        return names


class MissingTopicsError(BagError):
    """The bag lacks topics a command needs; the message lists what is missing and what is there."""

    def __init__(
        self, path: Path, missing: Sequence[str], found: Mapping[str, tuple[str, int]]
    ) -> None:
        listing = (
            ", ".join(f"{t} [{found[t][0]}, {found[t][1]} messages]" for t in sorted(found))
            or "no topics"
        )
        super().__init__(f"bag {str(path)!r} lacks {', '.join(missing)}; it has: {listing}")
        self.missing = list(missing)
        self.found = dict(found)


@dataclass
class Series:
    """Samples of one topic: t (K,) seconds, values (K, c), log_ns (K,) bag time stamps."""

    t: FloatArray
    values: FloatArray
    log_ns: NDArray[np.int64]

    @classmethod
    def empty(cls, width: int) -> Series:
        return cls(np.zeros(0), np.zeros((0, width)), np.zeros(0, dtype=np.int64))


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


def wrap_angle(a: FloatArray) -> FloatArray:
    """Angles mapped into [-pi, pi)."""
    return (np.asarray(a) + math.pi) % TWO_PI - math.pi


def unwrap_yaw(yaw: FloatArray, start: float | None = None) -> FloatArray:
    """Continuous yaw: each sample moved by 2 pi k to the value nearest the previous one."""
    out = np.array(yaw, dtype=np.float64)
    prev = start
    for j, value in enumerate(out.tolist()):
        if prev is not None:
            value = unwrap(value, prev)
            out[j] = value
        prev = value
    return out


def labels_of(msg: Any) -> list[str]:
    """Column labels a status message carries: one dimension 't,compute_ms,...' or one each."""
    dims = [str(d.label) for d in msg.layout.dim]
    return dims[0].split(",") if len(dims) == 1 else dims


def _stamp_s(stamp: Any) -> float:
    return (int(stamp.sec) * NS + int(stamp.nanosec)) / NS


def _pose_row(msg: Any) -> tuple[float, float, float]:
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    return float(p.x), float(p.y), quaternion_yaw(q.x, q.y, q.z, q.w)


def _twist_row(twist: Any) -> tuple[float, ...]:
    """Every command field of a Twist, u_1 first (``CMD_FIELDS``)."""
    return tuple(float(getattr(getattr(twist, group), axis)) for group, axis in CMD_FIELDS)


def iter_messages(
    path: Path,
    topics: Sequence[str],
    backend: str = "rosbags",
) -> Iterable[tuple[str, int, Any]]:
    """(topic, bag time ns, message) in bag order; backend 'rosbags' (AnyReader) or 'mcap'."""
    if backend == "mcap":
        yield from _iter_mcap(path, topics)
        return
    from rosbags.highlevel import AnyReader

    with AnyReader([path], default_typestore=jazzy_typestore()) as reader:
        conns = [c for c in reader.connections if c.topic in topics]
        for conn, stamp, raw in reader.messages(connections=conns):
            yield conn.topic, stamp, reader.deserialize(raw, conn.msgtype)


def _iter_mcap(path: Path, topics: Sequence[str]) -> Iterable[tuple[str, int, Any]]:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with _mcap_file(path).open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _, channel, message, decoded in reader.iter_decoded_messages(topics=list(topics)):
            yield channel.topic, message.log_time, decoded


def bag_custom_data(path: Path | str) -> dict[str, str]:
    """The custom data of a bag's metadata.yaml (e.g. ``system``); empty when it has none."""
    import yaml

    try:
        info = yaml.safe_load((Path(path) / "metadata.yaml").read_text())
        custom = info["rosbag2_bagfile_information"].get("custom_data") or {}
    except (OSError, yaml.YAMLError, KeyError, TypeError, AttributeError):
        return {}  # no or an unreadable metadata.yaml: bag_topics reports it
    return {str(k): str(v) for k, v in custom.items()} if isinstance(custom, dict) else {}


def bag_topics(path: Path | str) -> dict[str, tuple[str, int]]:
    """Topic -> (message type, message count) of a bag (AnyReader)."""
    from rosbags.highlevel import AnyReader

    path = Path(path)
    if not path.exists():
        raise BagError(f"bag {str(path)!r} does not exist")
    try:
        with AnyReader([path], default_typestore=jazzy_typestore()) as reader:
            out: dict[str, tuple[str, int]] = {}
            for c in reader.connections:
                n = out.get(c.topic, (c.msgtype, 0))[1]
                out[c.topic] = (c.msgtype, n + c.msgcount)
            return out
    except Exception as err:  # rosbags raises its own error classes for unreadable bags
        msg = (
            f"bag {str(path)!r} cannot be read: {err} "
            "(for a recording whose logger was killed: delay-comp bag recover PATH)"
        )
        raise BagError(msg) from err


def _prediction_topics(found: Mapping[str, tuple[str, int]], names: TopicNames) -> tuple[str, ...]:
    if names.predictions:
        return names.predictions
    base = names.odom.rsplit("/", 1)[0]
    pred = {}
    for topic in found:
        head, _, tail = topic.rpartition("/")
        index = prediction_index(tail)
        if head == base and index is not None and found[topic][1]:
            pred[index] = topic
    return tuple(pred[i] for i in sorted(pred))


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
    preds = _prediction_topics(found, names)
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
                (_stamp_s(msg.header.stamp), *_pose_row(msg), *_twist_row(msg.twist.twist))
            )
        else:
            has_header = hasattr(msg, "header")
            twist = msg.twist if has_header else msg
            rows[topic].append(
                (_stamp_s(msg.header.stamp) if has_header else math.nan, *_twist_row(twist))
            )
    run = _assemble(path, found, names, preds, rows, stamps, labels)
    run.metadata = bag_custom_data(path)
    return run


def _arr(rows: list[Any], width: int) -> FloatArray:
    return np.asarray(rows, dtype=np.float64).reshape(-1, width) if rows else np.zeros((0, width))


def input_count(preds: int, labels: Sequence[str], commands: FloatArray) -> int:
    """m of a recording: its prediction topics, else the e_i of its status rows, else the
    command fields in use (at least u_1, u_2; ``commands`` holds every field of CMD_FIELDS)."""
    if preds:
        return preds
    live = sum(1 for c in labels if c.startswith("e_"))
    if live:
        return live
    used = np.nonzero(np.any(commands != 0.0, axis=0))[0] if commands.size else np.zeros(0)
    return max(MIN_CMD_FIELDS, int(used[-1]) + 1 if used.size else 0)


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
    status = _status_series(rows[names.status], logs(names.status))
    cmd, how = _align_cmd(c[:, : 1 + m], logs(names.cmd), odom, status)
    ap = _arr(rows[names.applied], 1 + fields)
    applied = Series(ap[:, 0], ap[:, 1 : 1 + m], logs(names.applied))
    predictions = [
        _prediction_series(_arr(rows[t], 1 + n + fields)[:, : 1 + n], logs(t), odom) for t in preds
    ]
    counts = {t: len(v) for t, v in rows.items()}
    types = {t: ty for t, (ty, _) in found.items()}
    return Run(path, types, odom, twist, cmd, applied, predictions, status, labels, dt, how, counts)


def _status_series(rows: list[list[float]], log_ns: NDArray[np.int64]) -> Series:
    width = max((len(r) for r in rows), default=0)
    values = np.full((len(rows), width), np.nan)
    for j, r in enumerate(rows):
        values[j, : len(r)] = r
    t = values[:, 0] if width else np.zeros(len(rows))
    return Series(t, values, log_ns)


#: how much later than a command its odometry may be received (the two arrive by different
#: readers, so a command can be stamped a little before the odometry it answers)
RECEIVE_SKEW_NS = 5_000_000


#: a command received this long after the latest odometry answers none (a watchdog's command)
STALE_CMD_NS = 250_000_000


def _align_cmd(
    c: FloatArray, log_ns: NDArray[np.int64], odom: Series, status: Series
) -> tuple[Series, str]:
    """Step times of the commands: their stamps, else the status rows, else the odometry.

    With as many status rows as commands (no command outside a step), the i-th row is the i-th
    command's: the logger may take the two topics in either order under load. Otherwise the
    predictor publishes a step's command, then its status row, from one process, so they
    reach the logger in that order: a status row belongs to the last command received before it
    (and after the previous row). Without status rows, each command belongs to the latest
    odometry received before it, moved on to the next step when that one is taken and the next
    odometry arrived within RECEIVE_SKEW_NS. A command that belongs to no step (a watchdog's
    zero command, or one received more than STALE_CMD_NS after the odometry) gets t = NaN.
    """
    if c.shape[0] and np.all(np.isfinite(c[:, 0])):
        return Series(c[:, 0], c[:, 1:], log_ns), "stamp"
    n = c.shape[0]
    if n and status.t.shape[0] == n:  # one row per command: paired in order, whatever the
        return Series(status.t.copy(), c[:, 1:], log_ns), "status rows"  # interleaving
    if n and status.t.shape[0]:
        t = np.full(n, np.nan)
        row = np.searchsorted(status.log_ns, log_ns, side="left")
        last = {int(r): i for i, r in enumerate(row.tolist()) if r < status.t.shape[0]}
        for r, i in last.items():
            t[i] = status.t[r]
        return Series(t, c[:, 1:], log_ns), "status rows"
    t = np.full(n, np.nan)
    logs = odom.log_ns
    taken = -1
    for i, lc in enumerate(log_ns.tolist()):
        j = int(np.searchsorted(logs, lc, side="right")) - 1
        if j <= taken:
            nxt = taken + 1
            j = nxt if nxt < logs.size and logs[nxt] - lc <= RECEIVE_SKEW_NS else -1
        elif lc - logs[j] > STALE_CMD_NS:
            j = -1
        if j >= 0:
            t[i], taken = odom.t[j], j
    return Series(t, c[:, 1:], log_ns), "receive time"


def _prediction_series(p: FloatArray, log_ns: NDArray[np.int64], odom: Series) -> Series:
    """P_i with its yaw unwrapped to the branch of the true yaw at the predicted time."""
    values = p[:, 1:].copy()
    if values.shape[0] and odom.t.shape[0]:
        ref = np.interp(p[:, 0], odom.t, odom.values[:, YAW])
        values[:, YAW] = ref + wrap_angle(values[:, YAW] - ref)
    return Series(p[:, 0], values, log_ns)


def state_at(run: Run, t: FloatArray) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Recorded states at times t (exact step match within dt/2) and which exist."""
    k_odom = run.steps(run.odom.t)
    k = run.steps(t)
    pos = np.searchsorted(k_odom, k)
    pos = np.clip(pos, 0, max(len(k_odom) - 1, 0))
    ok = (k_odom[pos] == k) if len(k_odom) else np.zeros(len(k), dtype=bool)
    return run.odom.values[pos] if len(k_odom) else np.zeros((len(k), run.n)), ok


def state_error(p: FloatArray, x: FloatArray) -> FloatArray:
    """|p - x| per row with the yaw difference taken modulo 2 pi."""
    d = np.asarray(p, dtype=np.float64) - np.asarray(x, dtype=np.float64)
    d[..., YAW] = wrap_angle(d[..., YAW])
    norm: FloatArray = np.linalg.norm(d, axis=-1)
    return norm


def realised_errors(
    run: Run,
    predictions: Sequence[Series] | None = None,
) -> list[tuple[FloatArray, FloatArray]]:
    """e_i(t) = |P_i(t - D_i) - X(t)|: (t, e_i) for every prediction whose target was recorded."""
    out = []
    for series in run.predictions if predictions is None else predictions:
        x, ok = state_at(run, series.t)
        out.append((series.t[ok], state_error(series.values[ok], x[ok])))
    return out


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
