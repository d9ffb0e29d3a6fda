"""Writing a bag: :class:`BagRecorder` puts CDR bytes into rosbag2 MCAP storage (rosbags ``Writer``,
metadata version 9) and makes :meth:`BagRecorder.flush` real: rosbags' MCAP writer keeps the
current chunk in memory until it exceeds 1 MiB, so a flush closes the pending chunk, flushes the
file and fsyncs it.
"""

from __future__ import annotations

import os
from contextlib import suppress
from pathlib import Path
from typing import Any

from rosbags.interfaces import Connection
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.errors import WriterError

from delay_comp_ros.recording.storage import BagError, ensure_type, jazzy_typestore


class BagRecorder:
    """Write serialized messages into a new rosbag2 bag (MCAP, version 9) with real flushes."""

    def __init__(self, path: Path | str, *, fsync: bool = True, storage: str = "mcap") -> None:
        self.path = Path(path)
        self.fsync = fsync
        self.typestore = jazzy_typestore()
        self.counts: dict[str, int] = {}
        self.written = 0
        self.flushed = 0
        self._conns: dict[str, Connection] = {}
        plugin = StoragePlugin.SQLITE3 if storage == "sqlite3" else StoragePlugin.MCAP
        self._writer = Writer(self.path, version=9, storage_plugin=plugin)
        try:
            self._writer.open()
            self._flush_file()
        except (OSError, WriterError) as err:
            msg = f"cannot create bag {str(self.path)!r}: {_reason(err)}"
            raise BagError(msg) from err

    def add_topic(self, topic: str, msgtype: str) -> Connection:
        """Add a topic of ``msgtype`` ('pkg/msg/Type'); returns the connection to write to."""
        ensure_type(self.typestore, msgtype)
        conn = self._writer.add_connection(topic, msgtype, typestore=self.typestore)
        self._conns[topic] = conn
        self.counts[topic] = 0
        return conn

    def annotate(self, key: str, value: str) -> None:
        """Put ``key: value`` into the custom data of metadata.yaml (e.g. ``system``)."""
        self._writer.set_custom_data(key, value)

    def write(self, conn: Connection, stamp_ns: int, data: bytes | memoryview) -> None:
        """Append one message (CDR bytes) received at ``stamp_ns``."""
        try:
            self._writer.write(conn, stamp_ns, data)
        except OSError as err:
            raise BagError(f"write to bag {str(self.path)!r} failed: {_reason(err)}") from err
        self.counts[conn.topic] += 1
        self.written += 1

    def flush(self) -> int:
        """Move every message written so far into the file (fsync if set); returns the count."""
        storage: Any = self._writer.storage
        if storage is None:
            return self.flushed
        try:
            if getattr(getattr(storage, "chunk", None), "msgs", None):
                storage.close_chunk()
            self._flush_file()
        except OSError as err:
            raise BagError(f"write to bag {str(self.path)!r} failed: {_reason(err)}") from err
        self.flushed = self.written
        return self.flushed

    def _flush_file(self) -> None:
        storage: Any = self._writer.storage
        if not hasattr(storage, "bio"):  # SQLite 3 storage: the database writes itself
            return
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
            raise BagError(f"closing bag {str(self.path)!r} failed: {_reason(err)}") from err
        self.flushed = self.written


def _reason(err: BaseException) -> str:
    if isinstance(err, OSError) and err.strerror:
        return err.strerror
    return str(err)
