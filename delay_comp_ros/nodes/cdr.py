"""Messages of fixed layout written and read as CDR bytes: the nodes' per-step messages.

``publish(msg)`` of an rclpy message converts it field by field to C and serialises it; at 1 kHz
that is a large part of a node's step. A :class:`CdrTemplate` is ``serialize_message`` of a
message with the byte offsets of its fixed-size fields found once (each field set to a sentinel
and looked up in the bytes), so a step only packs numbers into the template and publishes the
bytes. Encoding and padding stay rclpy's; the bytes equal ``serialize_message`` of the message
with those values (test/test_cdr.py).
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from typing import Any

from geometry_msgs.msg import Twist, TwistStamped
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray

from delay_comp_ros.conventions import CMD_FIELDS, NS

_CDR_LE = b"\x00\x01"
_SENTINEL = 0x5A17_0000


def _parent(msg: Any, path: str) -> tuple[Any, str]:
    *head, last = path.split(".")
    for name in head:
        msg = getattr(msg, name)
    return msg, last


def _get(msg: Any, path: str) -> Any:
    if path.endswith("]"):
        name, index = path[:-1].split("[")
        obj, last = _parent(msg, name)
        return getattr(obj, last)[int(index)]
    obj, last = _parent(msg, path)
    return getattr(obj, last)


def _set(msg: Any, path: str, value: Any) -> None:
    if path.endswith("]"):
        name, index = path[:-1].split("[")
        obj, last = _parent(msg, name)
        seq = list(getattr(obj, last))
        seq[int(index)] = value
        setattr(obj, last, seq)
        return
    obj, last = _parent(msg, path)
    setattr(obj, last, value)


class CdrTemplate:
    """The CDR bytes of a message and the offsets of some fixed-size fields (kind ``'d'``
    float64, ``'i'`` int32, ``'I'`` uint32), named by attribute path or ``'seq[j]'``."""

    def __init__(self, msg: Any, fields: Sequence[tuple[str, str]]) -> None:
        from rclpy.serialization import serialize_message

        name = type(msg).__name__
        saved = [_get(msg, path) for path, _ in fields]
        probes = []
        for j, (path, kind) in enumerate(fields):
            value: int | float = _SENTINEL + j if kind in "iI" else _SENTINEL + j + 0.5
            probes.append(struct.pack("<" + kind, value))
            _set(msg, path, value)
        raw = bytes(serialize_message(msg))
        for (path, _), value in zip(fields, saved, strict=True):
            _set(msg, path, value)
        self.buf = bytearray(serialize_message(msg))
        if raw[:2] != _CDR_LE or len(raw) != len(self.buf):
            raise RuntimeError(f"{name}: not serialised as little-endian CDR of fixed size here")
        self.offsets: list[int] = []
        for (path, _), probe in zip(fields, probes, strict=True):
            at = raw.find(probe)
            if at < 0 or raw.find(probe, at + 1) >= 0:
                raise RuntimeError(f"{name}.{path}: no unique offset in its CDR")
            self.offsets.append(at)


class TwistWriter:
    """cmd_vel as CDR: Twist, or TwistStamped (stamped per message) with ``stamped``."""

    def __init__(self, m: int, stamped: bool, frame_id: str = "") -> None:
        msg: Twist | TwistStamped = TwistStamped() if stamped else Twist()
        prefix = ""
        fields = []
        if isinstance(msg, TwistStamped):
            msg.header.frame_id = frame_id
            prefix = "twist."
            fields = [("header.stamp.sec", "i"), ("header.stamp.nanosec", "I")]
        fields += [(f"{prefix}{group}.{axis}", "d") for group, axis in CMD_FIELDS[:m]]
        self.template = CdrTemplate(msg, fields)
        self.stamped = stamped
        offsets = self.template.offsets
        self._stamp = offsets[:2] if stamped else []
        self._u = offsets[2:] if stamped else offsets

    def write(self, u: Sequence[float], ns: int = 0) -> bytes:
        """The message of command u (u_1 = angular.z, u_2 = linear.x, ...), stamped ns."""
        buf = self.template.buf
        for off, value in zip(self._u, u, strict=False):
            struct.pack_into("<d", buf, off, float(value))
        if self.stamped:
            sec, nanosec = divmod(ns, NS)
            struct.pack_into("<i", buf, self._stamp[0], sec)
            struct.pack_into("<I", buf, self._stamp[1], nanosec)
        return bytes(buf)


class ArrayWriter:
    """A Float64MultiArray of fixed length (its layout set once) as CDR."""

    def __init__(self, msg: Float64MultiArray, length: int) -> None:
        msg.data = [0.0] * length
        self.template = CdrTemplate(msg, [(f"data[{j}]", "d") for j in range(length)])
        start = self.template.offsets[0]
        if self.template.offsets != [start + 8 * j for j in range(length)]:
            raise RuntimeError("Float64MultiArray: data not contiguous in its CDR")
        self._fmt, self._start = f"<{length}d", start

    def write(self, values: Sequence[float]) -> bytes:
        """The message with data = values (exactly ``length`` numbers)."""
        struct.pack_into(self._fmt, self.template.buf, self._start, *values)
        return bytes(self.template.buf)


class ClockWriter:
    """rosgraph_msgs/Clock as CDR."""

    def __init__(self) -> None:
        self.template = CdrTemplate(Clock(), [("clock.sec", "i"), ("clock.nanosec", "I")])
        self._sec, self._nanosec = self.template.offsets

    def write(self, ns: int) -> bytes:
        sec, nanosec = divmod(ns, NS)
        struct.pack_into("<i", self.template.buf, self._sec, sec)
        struct.pack_into("<I", self.template.buf, self._nanosec, nanosec)
        return bytes(self.template.buf)


_TWIST_ORDER = ("linear.x", "linear.y", "linear.z", "angular.x", "angular.y", "angular.z")
_TWIST_INDEX = [_TWIST_ORDER.index(f"{group}.{axis}") for group, axis in CMD_FIELDS]


def parse_twist_cdr(data: bytes, m: int, stamped: bool) -> tuple[int, tuple[float, ...]]:
    """(stamp ns, (u_1..u_m)) of a Twist (stamp 0) or TwistStamped from its CDR bytes; other
    encodings go through rclpy's deserialisation."""
    if bytes(data[:2]) != _CDR_LE:
        from rclpy.serialization import deserialize_message

        if stamped:
            msg = deserialize_message(bytes(data), TwistStamped)
            twist, ns = msg.twist, msg.header.stamp.sec * NS + msg.header.stamp.nanosec
        else:
            twist, ns = deserialize_message(bytes(data), Twist), 0
        return ns, tuple(getattr(getattr(twist, g), a) for g, a in CMD_FIELDS[:m])
    ns, off = 0, 0
    if stamped:
        sec, nanosec = struct.unpack_from("<iI", data, 4)
        ns = sec * NS + nanosec
        off = (8 + 3) & ~3
        (size,) = struct.unpack_from("<I", data, 4 + off)
        off = (off + 4 + size + 7) & ~7
    six = struct.unpack_from("<6d", data, 4 + off)
    return ns, tuple(six[j] for j in _TWIST_INDEX[:m])
