"""Recovery of a bag whose writer was killed: cut the MCAP file after its last complete record,
append a DataEnd record and a footer, and rebuild ``metadata.yaml``.
"""

from __future__ import annotations

import struct
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

from rosbags.interfaces import Connection
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import get_types_from_msg
from rosbags.typesys.store import Typestore

from delay_comp_ros.recording.messages import bag_topics
from delay_comp_ros.recording.storage import (
    _OP_CHUNK,
    _OP_DATA_END,
    _OP_FOOTER,
    _OP_HEADER,
    MCAP_MAGIC,
    BagError,
    jazzy_typestore,
    mcap_file,
)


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
    channels: dict[int, tuple[str, int]] = field(default_factory=dict)  # topic, schema id
    end: int = 0  # offset after the last complete record
    footer: bool = False  # a DataEnd or Footer record was reached


def _records(data: bytes | memoryview, pos: int) -> Iterable[tuple[int, int, int]]:
    """(opcode, body start, body end) of each complete record from ``pos`` on."""
    while pos + 9 <= len(data):
        op = data[pos]
        (size,) = struct.unpack_from("<Q", data, pos + 1)
        end = pos + 9 + size
        if op == 0 or end > len(data):
            return
        yield op, pos + 9, end
        pos = end


def _chunk_body(data: bytes | memoryview, start: int, end: int) -> bytes | None:
    """The records inside a chunk, or None if the chunk is damaged."""
    from rosbags.rosbag2.storage_mcap import decompress

    try:
        _, _, usize, crc = struct.unpack_from("<QQQI", data, start)
        (clen,) = struct.unpack_from("<I", data, start + 28)
        compression = bytes(data[start + 32 : start + 32 + clen]).decode()
        (psize,) = struct.unpack_from("<Q", data, start + 32 + clen)
        payload = bytes(data[start + 40 + clen : start + 40 + clen + psize])
        if start + 40 + clen + psize != end:
            return None
        return bytes(decompress(payload, compression, usize, crc))
    except Exception:  # truncated, unknown compression or checksum mismatch
        return None


def _strings(body: bytes | memoryview, pos: int, count: int) -> tuple[list[str], int]:
    out = []
    for _ in range(count):
        (n,) = struct.unpack_from("<I", body, pos)
        out.append(bytes(body[pos + 4 : pos + 4 + n]).decode())
        pos += 4 + n
    return out, pos


def _inner(
    scan: _Scan,
    data: bytes | memoryview,
    start: int,
    end: int,
) -> Iterable[tuple[int, int, bytes]]:
    """Register schemas and channels; yield (channel id, log time, CDR) of the messages."""
    for op, b0, b1 in _records(data[:end], start):
        body = data[b0:b1]
        if op == 0x03:
            (sid,) = struct.unpack_from("<H", body, 0)
            (name, enc), pos = _strings(body, 2, 2)
            (n,) = struct.unpack_from("<I", body, pos)
            scan.schemas[sid] = (name, enc, bytes(body[pos + 4 : pos + 4 + n]).decode())
        elif op == 0x04:
            cid, sid = struct.unpack_from("<HH", body, 0)
            (topic,), _ = _strings(body, 4, 1)
            scan.channels[cid] = (topic, sid)
        elif op == 0x05:
            cid, _, log_time = struct.unpack_from("<HIQ", body, 0)
            yield cid, log_time, bytes(body[22:])


def _scan_messages(scan: _Scan, data: bytes) -> Iterable[tuple[int, int, bytes]]:
    """Messages of every complete chunk (and top-level message) in file order."""
    view = memoryview(data)
    if not data.startswith(MCAP_MAGIC) or len(data) < 9 or data[8] != _OP_HEADER:
        raise BagError("not an MCAP file (no MCAP header)")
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
    writer.set_custom_data("recovered_by", "delay-comp bag recover")
    writer.open()
    conns: dict[int, Connection] = {}
    counts: dict[str, int] = {}
    try:
        for cid, log_time, raw in _scan_messages(scan, data):
            if cid not in conns:
                topic, sid = scan.channels[cid]
                msgtype, _, msgdef = scan.schemas[sid]
                conns[cid] = writer.add_connection(
                    topic, msgtype, msgdef=msgdef, rihs01=_rihs01(typestore, msgtype, msgdef)
                )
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
        return "RIHS01_" + "0" * 64


def recover_bag(path: Path | str) -> RecoverResult:
    """Make a bag readable after its writer was killed.

    The complete chunks of the MCAP file (everything flushed) are copied in order into a new,
    indexed MCAP file with metadata.yaml, which then replaces the damaged one. A bag that is
    already complete is left alone (only a missing metadata.yaml is rebuilt).
    """
    import shutil

    path = Path(path)
    if not path.is_dir():
        raise BagError(f"bag {str(path)!r}: not a directory")
    mcap = mcap_file(path)
    data = mcap.read_bytes()
    scan = _Scan()
    try:
        for _ in _scan_messages(scan, data):
            pass
    except BagError as err:
        raise BagError(f"{str(mcap)!r}: {err}") from err
    if scan.footer and (path / "metadata.yaml").is_file():
        counts = {t: n for t, (_, n) in bag_topics(path).items()}
        return RecoverResult(path, sum(counts.values()), counts, 0, False, False)
    tmp = path / ".recovering"
    shutil.rmtree(tmp, ignore_errors=True)
    counts = _write_recovered(scan, data, tmp)
    (tmp / f"{tmp.name}.mcap").replace(mcap)
    (tmp / "metadata.yaml").write_text(
        (tmp / "metadata.yaml").read_text().replace(f"{tmp.name}.mcap", mcap.name)
    )
    (tmp / "metadata.yaml").replace(path / "metadata.yaml")
    tmp.rmdir()
    return RecoverResult(path, sum(counts.values()), counts, len(data) - scan.end, True, True)
