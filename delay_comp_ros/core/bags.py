"""rosbag2 (MCAP storage) recording, recovery and reading; pure (rosbags, mcap, numpy; no rclpy).

* :class:`BagRecorder` writes CDR bytes into a bag with rosbags ``Writer`` (metadata version 9)
  and makes :meth:`BagRecorder.flush` real: rosbags' MCAP writer keeps the current chunk in memory
  until it exceeds 1 MiB, so a flush closes the pending chunk, flushes the file and fsyncs it.
* :func:`recover_bag` repairs a bag whose writer was killed: it cuts the MCAP file after its last
  complete record, appends a DataEnd record and a footer, and rebuilds ``metadata.yaml``.
* :func:`read_run` reads a recorded run of the stack into numpy arrays (see :class:`Run`).
"""

from __future__ import annotations

import os
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from io import StringIO
from pathlib import Path
from typing import Any

from rosbags.interfaces import Connection
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.errors import WriterError
from rosbags.rosbag2.metadata import dump_qos_v9
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

MCAP_MAGIC = b'\x89MCAP0\r\n'
_OP_HEADER, _OP_FOOTER, _OP_CHUNK, _OP_DATA_END = 0x01, 0x02, 0x06, 0x0F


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
            self._writer.abort()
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
    truncated_bytes: int
    repaired_file: bool


def _scan_records(data: bytes) -> tuple[int, bool]:
    """Offset after the last complete top-level record, and whether a footer was found."""
    pos = len(MCAP_MAGIC)
    good = pos
    while pos + 9 <= len(data):
        op = data[pos]
        (size,) = struct.unpack_from('<Q', data, pos + 1)
        end = pos + 9 + size
        if end > len(data) or op == 0:
            break
        if op == _OP_FOOTER:
            return len(data), True
        if op == _OP_CHUNK and not _chunk_ok(data, pos + 9, size):
            break
        good = pos = end
    return good, False


def _chunk_ok(data: bytes, start: int, size: int) -> bool:
    """A chunk record is complete: its compressed payload fits in the record."""
    if size < 40:
        return False
    (clen,) = struct.unpack_from('<I', data, start + 28)
    if start + 32 + clen + 8 > start + size:
        return False
    (psize,) = struct.unpack_from('<Q', data, start + 32 + clen)
    return start + 40 + clen + psize == start + size


def _repair_mcap(mcap: Path) -> tuple[int, bool]:
    """Cut a footer-less MCAP file after its last complete record and close it properly."""
    data = mcap.read_bytes()
    if not data.startswith(MCAP_MAGIC) or len(data) < 9 or data[8] != _OP_HEADER:
        msg = f'{str(mcap)!r} is not an MCAP file (no MCAP header)'
        raise BagError(msg)
    good, has_footer = _scan_records(data)
    if has_footer and data.endswith(MCAP_MAGIC):
        return 0, False
    tail = bytes([_OP_DATA_END]) + struct.pack('<QI', 4, 0)
    tail += bytes([_OP_FOOTER]) + struct.pack('<QQQI', 20, 0, 0, 0) + MCAP_MAGIC
    with mcap.open('r+b') as fh:
        fh.truncate(good)
        fh.seek(good)
        fh.write(tail)
        fh.flush()
        os.fsync(fh.fileno())
    return len(data) - good, True


def recover_bag(path: Path | str) -> RecoverResult:
    """Make a bag readable after its writer was killed: repair the MCAP, rebuild metadata.yaml."""
    from rosbags.rosbag2.storage_mcap import McapReader

    path = Path(path)
    if not path.is_dir():
        raise BagError(f'bag {str(path)!r}: not a directory')
    mcap = _mcap_file(path)
    cut, repaired = _repair_mcap(mcap)
    reader = McapReader(mcap)
    try:
        reader.open()
        conns = list(reader.connections)
        meta = reader.metadata
    except Exception as err:  # rosbags raises several error types on damaged files
        raise BagError(f'{str(mcap)!r} cannot be read after repair: {err}') from err
    finally:
        reader.close()
    counts = {c.topic: c.msgcount for c in conns}
    _write_metadata(path, mcap.name, conns, meta.start_time if meta.message_count else 0,
                    meta.end_time - 1 if meta.message_count else 0)
    return RecoverResult(path, int(sum(counts.values())), counts, cut, repaired)


def _rihs01(typestore: Typestore, conn: Connection) -> str:
    try:
        if conn.msgtype not in typestore.types:
            typestore.register(get_types_from_msg(conn.msgdef.data, conn.msgtype))
        return str(typestore.hash_rihs01(conn.msgtype))
    except Exception:  # an unparsable definition leaves the hash empty, as rosbag2 allows
        return ''


def _write_metadata(
    path: Path, fname: str, conns: Sequence[Connection], start: int, end: int,
) -> None:
    from ruamel.yaml import YAML

    typestore = jazzy_typestore()
    count = int(sum(c.msgcount for c in conns))
    duration = max(0, end - start)
    span = {'starting_time': {'nanoseconds_since_epoch': start},
            'duration': {'nanoseconds': duration}}
    info: dict[str, Any] = {
        'version': 9,
        'storage_identifier': 'mcap',
        'relative_file_paths': [fname],
        **span,
        'message_count': count,
        'topics_with_message_count': [
            {
                'topic_metadata': {
                    'name': c.topic,
                    'type': c.msgtype,
                    'serialization_format': 'cdr',
                    'offered_qos_profiles': dump_qos_v9(
                        list(getattr(c.ext, 'offered_qos_profiles', []))),
                    'type_description_hash': _rihs01(typestore, c),
                },
                'message_count': int(c.msgcount),
            }
            for c in conns
        ],
        'compression_format': '',
        'compression_mode': '',
        'files': [{'path': fname, **span, 'message_count': count}],
        'custom_data': {'recovered': 'true'},
        'ros_distro': 'rosbags',
    }
    yaml = YAML(typ='safe')
    yaml.default_flow_style = False
    out = StringIO()
    yaml.dump({'rosbag2_bagfile_information': info}, out)
    tmp = path / 'metadata.yaml.tmp'
    tmp.write_text(out.getvalue())
    tmp.replace(path / 'metadata.yaml')
