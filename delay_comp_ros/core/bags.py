"""rosbag2 (MCAP storage) recording, recovery and reading; pure (rosbags, mcap, numpy; no rclpy).

* :class:`BagRecorder` writes CDR bytes into a bag with rosbags ``Writer`` (metadata version 9)
  and makes :meth:`BagRecorder.flush` real: rosbags' MCAP writer keeps the current chunk in memory
  until it exceeds 1 MiB, so a flush closes the pending chunk, flushes the file and fsyncs it.
* :func:`recover_bag` repairs a bag whose writer was killed: it cuts the MCAP file after its last
  complete record, appends a DataEnd record and a footer, and rebuilds ``metadata.yaml``.
* :func:`read_run` reads a recorded run of the stack into numpy arrays (see :class:`Run`).
"""

from __future__ import annotations

import math
import os
import struct
from collections.abc import Callable, Iterable, Mapping, Sequence
from contextlib import suppress
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rosbags.interfaces import Connection
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.errors import WriterError
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

MCAP_MAGIC = b'\x89MCAP0\r\n'
_OP_HEADER, _OP_FOOTER, _OP_CHUNK, _OP_DATA_END = 0x01, 0x02, 0x06, 0x0F
FloatArray = NDArray[np.float64]


class BagError(Exception):
    """A bag cannot be written, repaired or read; the message says which and why."""


def jazzy_typestore() -> Typestore:
    """Typestore with the ROS 2 Jazzy message definitions."""
    return get_typestore(Stores.ROS2_JAZZY)


def _share_msg_text(msgtype: str) -> str | None:
    """Text of ``share/<pkg>/msg/<Type>.msg`` found through AMENT_PREFIX_PATH, if any."""
    pkg, _, name = msgtype.split('/')
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        path = Path(prefix, 'share', pkg, 'msg', f'{name}.msg')
        if prefix and path.is_file():
            return path.read_text()
    return None


def ensure_type(typestore: Typestore, msgtype: str, depth: int = 0) -> None:
    """Register ``msgtype`` (and what it uses) from the ament share folders if it is unknown."""
    if msgtype in typestore.types:
        return
    text = _share_msg_text(msgtype)
    if text is None or depth > 32:
        msg = (f'message type {msgtype!r} is unknown: not a Jazzy type and no .msg file '
               'on AMENT_PREFIX_PATH')
        raise BagError(msg)
    typs = get_types_from_msg(text, msgtype)
    for _, fields in typs[msgtype][1]:
        for token in str(fields).replace("'", ' ').replace(',', ' ').replace('(', ' ').split():
            if token.count('/') == 2 and token != msgtype:
                ensure_type(typestore, token, depth + 1)
    typestore.register(typs)


def _mcap_file(path: Path) -> Path:
    files = sorted(path.glob('*.mcap'))
    if not files:
        msg = f'bag {str(path)!r}: no .mcap file in it'
        raise BagError(msg)
    return files[0]


class BagRecorder:
    """Write serialized messages into a new rosbag2 bag (MCAP, version 9) with real flushes."""

    def __init__(self, path: Path | str, *, fsync: bool = True) -> None:
        self.path = Path(path)
        self.fsync = fsync
        self.typestore = jazzy_typestore()
        self.counts: dict[str, int] = {}
        self.written = 0
        self.flushed = 0
        self._conns: dict[str, Connection] = {}
        self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        try:
            self._writer.open()
            self._flush_file()
        except (OSError, WriterError) as err:
            msg = f'cannot create bag {str(self.path)!r}: {_reason(err)}'
            raise BagError(msg) from err

    def add_topic(self, topic: str, msgtype: str) -> Connection:
        """Add a topic of ``msgtype`` ('pkg/msg/Type'); returns the connection to write to."""
        ensure_type(self.typestore, msgtype)
        conn = self._writer.add_connection(topic, msgtype, typestore=self.typestore)
        self._conns[topic] = conn
        self.counts[topic] = 0
        return conn

    def write(self, conn: Connection, stamp_ns: int, data: bytes | memoryview) -> None:
        """Append one message (CDR bytes) received at ``stamp_ns``."""
        try:
            self._writer.write(conn, stamp_ns, data)
        except OSError as err:
            raise BagError(f'write to bag {str(self.path)!r} failed: {_reason(err)}') from err
        self.counts[conn.topic] += 1
        self.written += 1

    def flush(self) -> int:
        """Move every message written so far into the file (fsync if set); returns the count."""
        storage: Any = self._writer.storage
        if storage is None:
            return self.flushed
        try:
            if storage.chunk.msgs:
                storage.close_chunk()
            self._flush_file()
        except OSError as err:
            raise BagError(f'write to bag {str(self.path)!r} failed: {_reason(err)}') from err
        self.flushed = self.written
        return self.flushed

    def _flush_file(self) -> None:
        storage: Any = self._writer.storage
        storage.bio.flush()
        if self.fsync:
            os.fsync(storage.bio.fileno())

    def close(self) -> None:
        """Finalise the MCAP summary and write metadata.yaml."""
        if self._writer.storage is None:
            return
        try:
            self._writer.close()
        except OSError as err:
            with suppress(OSError):
                self._writer.abort()
            self._writer.storage = None
            raise BagError(f'closing bag {str(self.path)!r} failed: {_reason(err)}') from err
        self.flushed = self.written


def _reason(err: BaseException) -> str:
    if isinstance(err, OSError) and err.strerror:
        return err.strerror
    return str(err)


# ----------------------------------------------------------------------------------------------
# Recovery of a bag whose writer was killed


@dataclass
class RecoverResult:
    """What :func:`recover_bag` found and did."""

    path: Path
    messages: int
    counts: dict[str, int]
    dropped_bytes: int
    rewritten: bool
    metadata_written: bool


@dataclass
class _Scan:
    """The complete records of an MCAP file whose writer stopped without a summary."""

    schemas: dict[int, tuple[str, str, str]] = field(default_factory=dict)  # name, enc, data
    channels: dict[int, tuple[str, int]] = field(default_factory=dict)      # topic, schema id
    end: int = 0            # offset after the last complete record
    footer: bool = False    # a DataEnd or Footer record was reached


def _records(data: bytes | memoryview, pos: int) -> Iterable[tuple[int, int, int]]:
    """(opcode, body start, body end) of each complete record from ``pos`` on."""
    while pos + 9 <= len(data):
        op = data[pos]
        (size,) = struct.unpack_from('<Q', data, pos + 1)
        end = pos + 9 + size
        if op == 0 or end > len(data):
            return
        yield op, pos + 9, end
        pos = end


def _chunk_body(data: bytes | memoryview, start: int, end: int) -> bytes | None:
    """The records inside a chunk, or None if the chunk is damaged."""
    from rosbags.rosbag2.storage_mcap import decompress

    try:
        _, _, usize, crc = struct.unpack_from('<QQQI', data, start)
        (clen,) = struct.unpack_from('<I', data, start + 28)
        compression = bytes(data[start + 32:start + 32 + clen]).decode()
        (psize,) = struct.unpack_from('<Q', data, start + 32 + clen)
        payload = bytes(data[start + 40 + clen:start + 40 + clen + psize])
        if start + 40 + clen + psize != end:
            return None
        return bytes(decompress(payload, compression, usize, crc))
    except Exception:  # truncated, unknown compression or checksum mismatch
        return None


def _strings(body: bytes | memoryview, pos: int, count: int) -> tuple[list[str], int]:
    out = []
    for _ in range(count):
        (n,) = struct.unpack_from('<I', body, pos)
        out.append(bytes(body[pos + 4:pos + 4 + n]).decode())
        pos += 4 + n
    return out, pos


def _inner(scan: _Scan, data: bytes | memoryview, start: int, end: int,
           ) -> Iterable[tuple[int, int, bytes]]:
    """Register schemas and channels; yield (channel id, log time, CDR) of the messages."""
    for op, b0, b1 in _records(data[:end], start):
        body = data[b0:b1]
        if op == 0x03:
            (sid,) = struct.unpack_from('<H', body, 0)
            (name, enc), pos = _strings(body, 2, 2)
            (n,) = struct.unpack_from('<I', body, pos)
            scan.schemas[sid] = (name, enc, bytes(body[pos + 4:pos + 4 + n]).decode())
        elif op == 0x04:
            cid, sid = struct.unpack_from('<HH', body, 0)
            (topic,), _ = _strings(body, 4, 1)
            scan.channels[cid] = (topic, sid)
        elif op == 0x05:
            cid, _, log_time = struct.unpack_from('<HIQ', body, 0)
            yield cid, log_time, bytes(body[22:])


def _scan_messages(scan: _Scan, data: bytes) -> Iterable[tuple[int, int, bytes]]:
    """Messages of every complete chunk (and top-level message) in file order."""
    view = memoryview(data)
    if not data.startswith(MCAP_MAGIC) or len(data) < 9 or data[8] != _OP_HEADER:
        raise BagError('not an MCAP file (no MCAP header)')
    scan.end = len(MCAP_MAGIC)
    for op, b0, b1 in _records(view, len(MCAP_MAGIC)):
        if op in (_OP_FOOTER, _OP_DATA_END):
            scan.footer = True  # the writer finished its data section
            scan.end = b1
            return
        if op == _OP_CHUNK:
            body = _chunk_body(view, b0, b1)
            if body is None:
                return
            yield from _inner(scan, body, 0, len(body))
        elif op in (0x03, 0x04, 0x05):
            yield from _inner(scan, view, b0 - 9, b1)
        scan.end = b1


def _write_recovered(scan: _Scan, data: bytes, out: Path) -> dict[str, int]:
    """Copy the messages found into a new bag at ``out``; returns the counts per topic."""
    typestore = jazzy_typestore()
    writer = Writer(out, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.set_custom_data('recovered_by', 'delay-comp bag recover')
    writer.open()
    conns: dict[int, Connection] = {}
    counts: dict[str, int] = {}
    try:
        for cid, log_time, raw in _scan_messages(scan, data):
            if cid not in conns:
                topic, sid = scan.channels[cid]
                msgtype, _, msgdef = scan.schemas[sid]
                conns[cid] = writer.add_connection(topic, msgtype, msgdef=msgdef,
                                                   rihs01=_rihs01(typestore, msgtype, msgdef))
                counts[topic] = 0
            writer.write(conns[cid], log_time, raw)
            counts[conns[cid].topic] += 1
        writer.close()
    except BaseException:
        writer.abort()
        raise
    return counts


def _rihs01(typestore: Typestore, msgtype: str, msgdef: str) -> str:
    try:
        if msgtype not in typestore.types:
            typestore.register(get_types_from_msg(msgdef, msgtype))
        return str(typestore.hash_rihs01(msgtype))
    except Exception:  # an unparsable definition: a placeholder hash (rosbag2 only displays it)
        return 'RIHS01_' + '0' * 64


def recover_bag(path: Path | str) -> RecoverResult:
    """Make a bag readable after its writer was killed.

    The complete chunks of the MCAP file (everything flushed) are copied in order into a new,
    indexed MCAP file with metadata.yaml, which then replaces the damaged one. A bag that is
    already complete is left alone (only a missing metadata.yaml is rebuilt).
    """
    import shutil

    path = Path(path)
    if not path.is_dir():
        raise BagError(f'bag {str(path)!r}: not a directory')
    mcap = _mcap_file(path)
    data = mcap.read_bytes()
    scan = _Scan()
    try:
        for _ in _scan_messages(scan, data):
            pass
    except BagError as err:
        raise BagError(f'{str(mcap)!r}: {err}') from err
    if scan.footer and (path / 'metadata.yaml').is_file():
        counts = {t: n for t, (_, n) in bag_topics(path).items()}
        return RecoverResult(path, sum(counts.values()), counts, 0, False, False)
    tmp = path / '.recovering'
    shutil.rmtree(tmp, ignore_errors=True)
    counts = _write_recovered(scan, data, tmp)
    (tmp / f'{tmp.name}.mcap').replace(mcap)
    (tmp / 'metadata.yaml').write_text(
        (tmp / 'metadata.yaml').read_text().replace(f'{tmp.name}.mcap', mcap.name))
    (tmp / 'metadata.yaml').replace(path / 'metadata.yaml')
    tmp.rmdir()
    return RecoverResult(path, sum(counts.values()), counts, len(data) - scan.end, True, True)


# ----------------------------------------------------------------------------------------------
# Reading a recorded run of the stack

TWO_PI = 2.0 * math.pi
NS = 1_000_000_000
ROLES = ('odom', 'cmd', 'applied', 'status', 'predictions')


@dataclass
class TopicNames:
    """Topic names of the stack in a bag; ``predictions`` empty means 'every prediction_<i>'."""

    odom: str = '/odom'
    cmd: str = '/cmd_vel'
    applied: str = '/applied_cmd'
    status: str = '/predictor/status'
    predictions: tuple[str, ...] = ()

    @classmethod
    def from_overrides(cls, items: Sequence[str]) -> TopicNames:
        """Names from 'role=/topic' strings (role: odom, cmd, applied, status, prediction_<i>)."""
        names = cls()
        preds: dict[int, str] = {}
        for item in items:
            role, sep, topic = item.partition('=')
            topic = topic if topic.startswith('/') else f'/{topic}'
            if role.startswith('prediction_') and role[11:].isdigit() and sep:
                preds[int(role[11:])] = topic
            elif role in ROLES[:4] and sep and topic != '/':
                setattr(names, role, topic)
            else:
                msg = (f"--topic {item!r}: expected ROLE=TOPIC, ROLE one of odom, cmd, applied, "
                       'status, prediction_<i>')
                raise BagError(msg)
        if preds:
            names.predictions = tuple(preds[i] for i in sorted(preds))
        return names


class MissingTopicsError(BagError):
    """The bag lacks topics a command needs; the message lists what is missing and what is there."""

    def __init__(self, path: Path, missing: Sequence[str],
                 found: Mapping[str, tuple[str, int]]) -> None:
        listing = ', '.join(f'{t} [{found[t][0]}, {found[t][1]} messages]'
                            for t in sorted(found)) or 'no topics'
        super().__init__(f'bag {str(path)!r} lacks {", ".join(missing)}; it has: {listing}')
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
    """A recorded run: odometry states (yaw unwrapped), commands, applied commands, P_i, status."""

    path: Path
    topics: dict[str, str]
    odom: Series                 # values: x, y, theta (unwrapped)
    odom_twist: Series           # values: omega, v (applied, from the odometry twist)
    cmd: Series                  # values: omega, v; t = time of the step that computed it
    applied: Series              # values: omega, v; t = step the commands were applied on
    predictions: list[Series]    # values: x, y, theta; t = the time predicted (t_k + D_i)
    status: Series               # values: the rows of predictor/status
    status_labels: list[str]
    dt: float
    cmd_alignment: str = ''
    counts: dict[str, int] = field(default_factory=dict)

    @property
    def m(self) -> int:
        return len(self.predictions) or self.cmd.values.shape[1]

    def steps(self, t: FloatArray) -> NDArray[np.int64]:
        """Step indices k = round(t / dt); -1 where t is NaN."""
        t = np.asarray(t, dtype=np.float64)
        ok = np.isfinite(t)
        return np.where(ok, np.rint(np.where(ok, t, 0.0) / self.dt), -1).astype(np.int64)

    def per_step(self, delays: Sequence[float] | None = None) -> dict[str, Any]:
        """Everything on the odometry's step grid (NaN where a step has no sample).

        k (K,), t (K,), x (K, 3), cmd and applied (K, m), P (K, m, 3) indexed by the step
        that computed it (its target minus D_i), status (K, columns).
        """
        k = self.steps(self.odom.t)
        d = estimate_delays(self) if delays is None else tuple(delays)
        m = max(len(self.predictions), self.cmd.values.shape[1])
        p = np.full((k.size, m, 3), np.nan)
        for i, series in enumerate(self.predictions):
            if i < len(d) and math.isfinite(d[i]):
                p[:, i] = _on_grid(k, self.steps(series.t - d[i]), series.values)
        return {
            'k': k, 't': self.odom.t, 'x': self.odom.values,
            'cmd': _on_grid(k, self.steps(self.cmd.t), self.cmd.values),
            'applied': _on_grid(k, self.steps(self.applied.t), self.applied.values),
            'P': p,
            'status': _on_grid(k, self.steps(self.status.t), self.status.values),
            'status_labels': list(self.status_labels),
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


def quaternion_yaw(x: float, y: float, z: float, w: float) -> float:
    """Yaw of a quaternion in (-pi, pi]."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def unwrap_yaw(yaw: FloatArray, start: float | None = None) -> FloatArray:
    """Continuous yaw: each sample moved by 2 pi k to the value nearest the previous one."""
    out = np.array(yaw, dtype=np.float64)
    prev = start
    for j, value in enumerate(out):
        if prev is not None:
            value += TWO_PI * round((prev - value) / TWO_PI)
            out[j] = value
        prev = value
    return out


def status_labels(msg: Any) -> list[str]:
    """Column labels of a status row: one dimension 't,compute_ms,...' or one per column."""
    dims = [str(d.label) for d in msg.layout.dim]
    return dims[0].split(',') if len(dims) == 1 else dims


def _stamp_s(stamp: Any) -> float:
    return (int(stamp.sec) * NS + int(stamp.nanosec)) / NS


def _pose_row(msg: Any) -> tuple[float, float, float]:
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    return float(p.x), float(p.y), quaternion_yaw(q.x, q.y, q.z, q.w)


def _twist_row(twist: Any) -> tuple[float, float]:
    return float(twist.angular.z), float(twist.linear.x)


def iter_messages(path: Path, topics: Sequence[str], backend: str = 'rosbags',
                  ) -> Iterable[tuple[str, int, Any]]:
    """(topic, bag time ns, message) in bag order; backend 'rosbags' (AnyReader) or 'mcap'."""
    if backend == 'mcap':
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

    with _mcap_file(path).open('rb') as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _, channel, message, decoded in reader.iter_decoded_messages(topics=list(topics)):
            yield channel.topic, message.log_time, decoded


def bag_topics(path: Path | str) -> dict[str, tuple[str, int]]:
    """Topic -> (message type, message count) of a bag (AnyReader)."""
    from rosbags.highlevel import AnyReader

    path = Path(path)
    if not path.exists():
        raise BagError(f'bag {str(path)!r} does not exist')
    try:
        with AnyReader([path], default_typestore=jazzy_typestore()) as reader:
            out: dict[str, tuple[str, int]] = {}
            for c in reader.connections:
                n = out.get(c.topic, (c.msgtype, 0))[1]
                out[c.topic] = (c.msgtype, n + c.msgcount)
            return out
    except Exception as err:  # rosbags raises its own error classes for unreadable bags
        msg = (f'bag {str(path)!r} cannot be read: {err} '
               '(for a recording whose logger was killed: delay-comp bag recover PATH)')
        raise BagError(msg) from err


def _prediction_topics(found: Mapping[str, tuple[str, int]], names: TopicNames) -> tuple[str, ...]:
    if names.predictions:
        return names.predictions
    base = names.odom.rsplit('/', 1)[0]
    pred = {}
    for topic in found:
        head, _, tail = topic.rpartition('/prediction_')
        if head == base and tail.isdigit() and found[topic][1]:
            pred[int(tail)] = topic
    return tuple(pred[i] for i in sorted(pred))


def read_run(path: Path | str, names: TopicNames | None = None,
             require: Sequence[str] = ('odom', 'cmd'), backend: str = 'rosbags') -> Run:
    """Read a run recorded from the stack; MissingTopicsError lists what a required role lacks."""
    path = Path(path)
    names = names or TopicNames()
    found = bag_topics(path)
    preds = _prediction_topics(found, names)
    wanted = {'odom': names.odom, 'cmd': names.cmd, 'applied': names.applied,
              'status': names.status}
    missing = [f'{role} ({wanted[role]})' for role in require
               if role in wanted and found.get(wanted[role], ('', 0))[1] == 0]
    if 'predictions' in require and not preds:
        missing.append(f'predictions ({names.odom.rsplit("/", 1)[0]}/prediction_<i>)')
    if missing:
        raise MissingTopicsError(path, missing, found)
    rows: dict[str, list[Any]] = {t: [] for t in (*wanted.values(), *preds)}
    stamps: dict[str, list[int]] = {t: [] for t in rows}
    labels: list[str] = []
    for topic, log_ns, msg in iter_messages(path, [t for t in rows if t in found], backend):
        stamps[topic].append(log_ns)
        if topic == names.status:
            labels = labels or status_labels(msg)
            rows[topic].append([float(v) for v in msg.data])
        elif topic in (names.odom, *preds):
            rows[topic].append((_stamp_s(msg.header.stamp), *_pose_row(msg),
                                *_twist_row(msg.twist.twist)))
        else:
            has_header = hasattr(msg, 'header')
            twist = msg.twist if has_header else msg
            rows[topic].append((_stamp_s(msg.header.stamp) if has_header else math.nan,
                                *_twist_row(twist)))
    return _assemble(path, found, names, preds, rows, stamps, labels)


def _arr(rows: list[Any], width: int) -> FloatArray:
    return np.asarray(rows, dtype=np.float64).reshape(-1, width) if rows else np.zeros((0, width))


def _assemble(path: Path, found: dict[str, tuple[str, int]], names: TopicNames,
              preds: tuple[str, ...],
              rows: dict[str, list[Any]], stamps: dict[str, list[int]], labels: list[str]) -> Run:
    def logs(topic: str) -> NDArray[np.int64]:
        return np.asarray(stamps[topic], dtype=np.int64)

    od = _arr(rows[names.odom], 6)
    order = np.argsort(od[:, 0], kind='stable')
    od, od_log = od[order], logs(names.odom)[order]
    od[:, 3] = unwrap_yaw(od[:, 3])
    dt = round(float(np.median(np.diff(od[:, 0]))) * NS) / NS if od.shape[0] > 1 else 1.0
    odom = Series(od[:, 0], od[:, 1:4], od_log)
    twist = Series(od[:, 0], od[:, 4:6], od_log)
    status = _status_series(rows[names.status], logs(names.status))
    cmd, how = _align_cmd(_arr(rows[names.cmd], 3), logs(names.cmd), odom, status)
    ap = _arr(rows[names.applied], 3)
    applied = Series(ap[:, 0], ap[:, 1:3], logs(names.applied))
    predictions = [_prediction_series(_arr(rows[t], 6), logs(t), odom) for t in preds]
    counts = {t: len(v) for t, v in rows.items()}
    types = {t: ty for t, (ty, _) in found.items()}
    return Run(path, types, odom, twist, cmd, applied, predictions, status, labels, dt, how,
               counts)


def _status_series(rows: list[list[float]], log_ns: NDArray[np.int64]) -> Series:
    width = max((len(r) for r in rows), default=0)
    values = np.full((len(rows), width), np.nan)
    for j, r in enumerate(rows):
        values[j, :len(r)] = r
    t = values[:, 0] if width else np.zeros(len(rows))
    return Series(t, values, log_ns)


#: how much later than a command its odometry may be received (the two arrive by different
#: readers, so a command can be stamped a little before the odometry it answers)
RECEIVE_SKEW_NS = 5_000_000
#: a command received this long after the latest odometry answers none (a watchdog's command)
STALE_CMD_NS = 250_000_000


def _align_cmd(c: FloatArray, log_ns: NDArray[np.int64], odom: Series,
               status: Series) -> tuple[Series, str]:
    """Step times of the commands: their stamps, else the status rows, else the odometry.

    The predictor publishes a step's command, then its status row, from one process, so they
    reach the logger in that order: a status row belongs to the last command received before it
    (and after the previous row). Without status rows, each command belongs to the latest
    odometry received before it, moved on to the next step when that one is taken and the next
    odometry arrived within RECEIVE_SKEW_NS. A command that belongs to no step (a watchdog's
    zero command, or one received more than STALE_CMD_NS after the odometry) gets t = NaN.
    """
    if c.shape[0] and np.all(np.isfinite(c[:, 0])):
        return Series(c[:, 0], c[:, 1:3], log_ns), 'stamp'
    n = c.shape[0]
    if n and status.t.shape[0]:
        t = np.full(n, np.nan)
        row = np.searchsorted(status.log_ns, log_ns, side='left')
        last = {int(r): i for i, r in enumerate(row.tolist()) if r < status.t.shape[0]}
        for r, i in last.items():
            t[i] = status.t[r]
        return Series(t, c[:, 1:3], log_ns), 'status rows'
    t = np.full(n, np.nan)
    logs = odom.log_ns
    taken = -1
    for i, lc in enumerate(log_ns.tolist()):
        j = int(np.searchsorted(logs, lc, side='right')) - 1
        if j <= taken:
            nxt = taken + 1
            j = nxt if nxt < logs.size and logs[nxt] - lc <= RECEIVE_SKEW_NS else -1
        elif lc - logs[j] > STALE_CMD_NS:
            j = -1
        if j >= 0:
            t[i], taken = odom.t[j], j
    return Series(t, c[:, 1:3], log_ns), 'receive time'


def _prediction_series(p: FloatArray, log_ns: NDArray[np.int64], odom: Series) -> Series:
    """P_i with its yaw unwrapped to the branch of the true yaw at the predicted time."""
    values = p[:, 1:4].copy()
    if values.shape[0] and odom.t.shape[0]:
        ref = np.interp(p[:, 0], odom.t, odom.values[:, 2])
        values[:, 2] = ref + wrap_angle(values[:, 2] - ref)
    return Series(p[:, 0], values, log_ns)


def state_at(run: Run, t: FloatArray) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Recorded states at times t (exact step match within dt/2) and which exist."""
    k_odom = run.steps(run.odom.t)
    k = run.steps(t)
    pos = np.searchsorted(k_odom, k)
    pos = np.clip(pos, 0, max(len(k_odom) - 1, 0))
    ok = (k_odom[pos] == k) if len(k_odom) else np.zeros(len(k), dtype=bool)
    return run.odom.values[pos] if len(k_odom) else np.zeros((len(k), 3)), ok


def state_error(p: FloatArray, x: FloatArray) -> FloatArray:
    """|p - x| per row with the yaw difference taken modulo 2 pi."""
    d = np.asarray(p, dtype=np.float64) - np.asarray(x, dtype=np.float64)
    d[..., 2] = wrap_angle(d[..., 2])
    return np.linalg.norm(d, axis=-1)


def realised_errors(run: Run, predictions: Sequence[Series] | None = None,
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
    if run.cmd.t.shape[0] == n and run.cmd_alignment != 'receive time':
        return run.cmd.t
    ok = np.isfinite(run.cmd.t)
    if int(ok.sum()) == n:
        return run.cmd.t[ok]
    if run.odom.t.shape[0] - n in (0, 1):
        return run.odom.t[:n]
    idx = np.searchsorted(run.odom.log_ns, series.log_ns, side='right') - 1
    return np.where(idx >= 0, run.odom.t[np.clip(idx, 0, None)], np.nan)


# ----------------------------------------------------------------------------------------------
# A bag from an offline simulation (the topics and conventions of the stack)


class _Msgs:
    """Builders of the stack's messages with the rosbags typestore (CDR without rclpy)."""

    def __init__(self, typestore: Typestore) -> None:
        self.ts = typestore
        self.t = typestore.types

    def time(self, ns: int) -> Any:
        sec, nsec = divmod(int(ns), NS)
        return self.t['builtin_interfaces/msg/Time'](sec=sec, nanosec=nsec)

    def header(self, ns: int, frame: str) -> Any:
        return self.t['std_msgs/msg/Header'](stamp=self.time(ns), frame_id=frame)

    def twist(self, u: FloatArray) -> Any:
        vec = self.t['geometry_msgs/msg/Vector3']
        return self.t['geometry_msgs/msg/Twist'](linear=vec(x=float(u[1]), y=0.0, z=0.0),
                                                 angular=vec(x=0.0, y=0.0, z=float(u[0])))

    def odometry(self, ns: int, x: FloatArray, u: FloatArray) -> bytes:
        t = self.t
        half = 0.5 * float(x[2])
        pose = t['geometry_msgs/msg/Pose'](
            position=t['geometry_msgs/msg/Point'](x=float(x[0]), y=float(x[1]), z=0.0),
            orientation=t['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=math.sin(half),
                                                          w=math.cos(half)))
        msg = t['nav_msgs/msg/Odometry'](
            header=self.header(ns, 'odom'), child_frame_id='base_link',
            pose=t['geometry_msgs/msg/PoseWithCovariance'](pose=pose, covariance=np.zeros(36)),
            twist=t['geometry_msgs/msg/TwistWithCovariance'](twist=self.twist(u),
                                                             covariance=np.zeros(36)))
        return bytes(self.ts.serialize_cdr(msg, 'nav_msgs/msg/Odometry'))

    def twist_stamped(self, ns: int, u: FloatArray) -> bytes:
        msg = self.t['geometry_msgs/msg/TwistStamped'](header=self.header(ns, 'base_link'),
                                                       twist=self.twist(u))
        return bytes(self.ts.serialize_cdr(msg, 'geometry_msgs/msg/TwistStamped'))

    def twist_bytes(self, u: FloatArray) -> bytes:
        return bytes(self.ts.serialize_cdr(self.twist(u), 'geometry_msgs/msg/Twist'))

    def status(self, row: Sequence[float], labels: Sequence[str]) -> bytes:
        t = self.t
        dims = [t['std_msgs/msg/MultiArrayDimension'](label=','.join(labels), size=len(labels),
                                                      stride=len(labels))]
        msg = t['std_msgs/msg/Float64MultiArray'](
            layout=t['std_msgs/msg/MultiArrayLayout'](dim=dims, data_offset=0),
            data=np.asarray(row, dtype=np.float64))
        return bytes(self.ts.serialize_cdr(msg, 'std_msgs/msg/Float64MultiArray'))

    def clock(self, ns: int) -> bytes:
        msg = self.t['rosgraph_msgs/msg/Clock'](clock=self.time(ns))
        return bytes(self.ts.serialize_cdr(msg, 'rosgraph_msgs/msg/Clock'))


def write_simulation_bag(path: Path | str, result: Any, *, stamped_cmd: bool = False,
                         wall_step_ns: int = 100_000, skip: Sequence[str] = (),
                         cmd_skew_ns: int = 2, trailing_zero_cmd: bool = False) -> Path:
    """Record an offline closed loop (core SimResult) as the stack would: odom, cmd_vel, ...

    Bag time stamps advance ``wall_step_ns`` per step (a pretend wall clock); a command is
    received ``cmd_skew_ns`` after its odometry (negative: before it, as two readers may);
    ``trailing_zero_cmd`` adds a zero command after the last step (a watchdog's); topics named
    in ``skip`` ('/odom', '/cmd_vel', ...) are left out. Returns the bag path.
    """
    path = Path(path)
    rec = BagRecorder(path, fsync=False)
    b = _Msgs(rec.typestore)
    dt_ns = round(result.delays.dt * NS)
    d_ns = [round(s * NS) for s in result.delays.seconds]
    m = len(d_ns)
    labels = ['t', 'compute_ms', *[f'e_{i + 1}' for i in range(m)], 'fault_flags']
    kinds = {'/clock': 'rosgraph_msgs/msg/Clock', '/odom': 'nav_msgs/msg/Odometry',
             '/cmd_vel': 'geometry_msgs/msg/TwistStamped' if stamped_cmd
             else 'geometry_msgs/msg/Twist',
             '/applied_cmd': 'geometry_msgs/msg/TwistStamped',
             **{f'/prediction_{i + 1}': 'nav_msgs/msg/Odometry' for i in range(m)},
             '/predictor/status': 'std_msgs/msg/Float64MultiArray'}
    conns = {t: rec.add_topic(t, ty) for t, ty in kinds.items() if t not in skip}
    errors = result.prediction_errors()
    n_steps = result.u.shape[0]

    def put(topic: str, log: int, make: Callable[..., bytes], *args: Any) -> None:
        if topic in conns:
            rec.write(conns[topic], log, make(*args))

    cmd_bytes = b.twist_stamped if stamped_cmd else (lambda _ns, u: b.twist_bytes(u))
    for k in range(n_steps + 1):
        ns, log = k * dt_ns, 1_000_000_000 + k * wall_step_ns
        put('/clock', log, b.clock, ns)
        put('/odom', log + 1, b.odometry, ns, result.x[k],
            result.applied[k - 1] if k else np.zeros(m))
        if k == n_steps:
            break
        put('/applied_cmd', log + 2, b.twist_stamped, ns, result.applied[k])
        put('/cmd_vel', log + 1 + cmd_skew_ns, cmd_bytes, ns, result.u[k])
        for i in range(m):
            put(f'/prediction_{i + 1}', log + 4 + i, b.odometry, ns + d_ns[i], result.P[k, i],
                np.zeros(m))
        e = [float(errors[i][k - d]) if k >= d else math.nan
             for i, d in enumerate(result.delays.steps)]
        put('/predictor/status', log + 4 + m, b.status, [ns / NS, 0.05, *e, 0.0], labels)
    if trailing_zero_cmd:
        put('/cmd_vel', 2_000_000_000 + n_steps * wall_step_ns, cmd_bytes, n_steps * dt_ns,
            np.zeros(m))
    rec.close()
    return path
