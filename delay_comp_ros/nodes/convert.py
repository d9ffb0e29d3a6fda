"""Messages <-> the core's arrays: Odometry, Twist, time stamps (rclpy message types)."""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry

from delay_comp_ros.conventions import CMD_FIELDS, NS, quaternion_yaw, unwrap, yaw_quaternion
from delay_comp_ros.core.types import FloatArray, step_of_ns


def set_stamp(stamp: Time, ns: int) -> None:
    """Write a time in nanoseconds into a builtin_interfaces/Time."""
    stamp.sec, stamp.nanosec = divmod(ns, NS)


def stamp_ns(stamp: Time) -> int:
    """A builtin_interfaces/Time in nanoseconds."""
    return int(stamp.sec) * NS + int(stamp.nanosec)


def step_of(stamp: Time, dt_ns: int) -> int:
    """The step index k = round(stamp / dt) (core.types.step_of_ns)."""
    return step_of_ns(stamp_ns(stamp), dt_ns)


def fill_odometry(msg: Odometry, ns: int, x: FloatArray, twist: FloatArray | None = None) -> None:
    """Write state x = (x, y, theta) at time ns, and the body twist u = (omega, v), into msg."""
    set_stamp(msg.header.stamp, ns)
    pose = msg.pose.pose
    pose.position.x = float(x[0])
    pose.position.y = float(x[1])
    pose.orientation.z, pose.orientation.w = yaw_quaternion(float(x[2]))
    if twist is not None:
        msg.twist.twist.angular.z = float(twist[0])
        msg.twist.twist.linear.x = float(twist[1])


@dataclass(slots=True)
class OdomSample:
    """The fields of an Odometry message the predictor uses."""

    stamp_ns: int
    frame_id: str
    child_frame_id: str
    pose: tuple[float, ...]  # position x, y, z, orientation x, y, z, w
    twist: tuple[float, ...]  # linear x, y, z, angular x, y, z

    def finite(self) -> bool:
        return all(map(math.isfinite, self.pose)) and all(map(math.isfinite, self.twist))

    def state(self, previous_theta: float | None) -> FloatArray:
        """(x, y, theta), theta unwrapped against previous_theta."""
        px, py, _, qx, qy, qz, qw = self.pose
        yaw = quaternion_yaw(qx, qy, qz, qw)
        if previous_theta is not None and math.isfinite(previous_theta):
            yaw = unwrap(yaw, previous_theta)
        return np.array((px, py, yaw))


def odom_sample(msg: Odometry) -> OdomSample:
    """OdomSample of a deserialised Odometry."""
    p, q, t = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist
    return OdomSample(
        stamp_ns(msg.header.stamp), msg.header.frame_id, msg.child_frame_id,
        (p.x, p.y, p.z, q.x, q.y, q.z, q.w),
        (t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z),
    )  # fmt: skip


_CDR_LE = b"\x00\x01"


def _cdr_string(buf: bytes | bytearray, off: int) -> tuple[str, int]:
    off = (off + 3) & ~3
    (size,) = struct.unpack_from("<I", buf, 4 + off)
    start = 4 + off + 4
    return bytes(buf[start : start + max(size - 1, 0)]).decode("utf-8", "replace"), off + 4 + size


def parse_odometry_cdr(data: bytes) -> OdomSample:
    """OdomSample straight from the CDR bytes of an Odometry (about 10x faster than
    deserialising the message with its two covariance arrays); other encodings fall back to
    rclpy's deserialisation."""
    if bytes(data[:2]) != _CDR_LE:
        from rclpy.serialization import deserialize_message

        return odom_sample(deserialize_message(bytes(data), Odometry))
    sec, nanosec = struct.unpack_from("<iI", data, 4)
    frame, off = _cdr_string(data, 8)
    child, off = _cdr_string(data, off)
    off = (off + 7) & ~7
    pose = struct.unpack_from("<7d", data, 4 + off)
    twist = struct.unpack_from("<6d", data, 4 + off + 56 + 36 * 8)
    return OdomSample(sec * NS + nanosec, frame, child, pose, twist)


class OdometryWriter:
    """Serialised Odometry messages written in place (stamp, pose, twist) from a CDR template.

    Publishing the bytes skips the Python-to-C conversion and serialisation of the message (two
    36-double covariance arrays): about half the cost of ``publish(msg)``. The template is
    ``serialize_message`` of a message with the given frames, so encoding and padding are
    rclpy's; only fixed-size fields are overwritten.
    """

    def __init__(self, frame_id: str, child_frame_id: str) -> None:
        from rclpy.serialization import serialize_message

        template = make_odometry(frame_id, child_frame_id)
        self.buf = bytearray(serialize_message(template))
        if bytes(self.buf[:2]) != _CDR_LE:
            raise RuntimeError("Odometry is not serialised as little-endian CDR here")
        _, off = _cdr_string(self.buf, 8)
        _, off = _cdr_string(self.buf, off)
        self._pose = 4 + ((off + 7) & ~7)
        self._twist = self._pose + 56 + 36 * 8

    def write(self, ns: int, x: FloatArray, twist: FloatArray | None = None) -> bytes:
        """The message for state x = (x, y, theta) at time ns, twist u = (omega, v)."""
        sec, nanosec = divmod(ns, NS)
        qz, qw = yaw_quaternion(float(x[2]))
        struct.pack_into("<iI", self.buf, 4, sec, nanosec)
        struct.pack_into("<2d", self.buf, self._pose, float(x[0]), float(x[1]))
        struct.pack_into("<2d", self.buf, self._pose + 40, qz, qw)
        if twist is not None:
            struct.pack_into("<d", self.buf, self._twist, float(twist[1]))
            struct.pack_into("<d", self.buf, self._twist + 40, float(twist[0]))
        return bytes(self.buf)


def odometry_state(msg: Odometry, previous_theta: float | None) -> FloatArray:
    """State (x, y, theta) of an Odometry message; theta unwrapped against previous_theta."""
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    yaw = quaternion_yaw(q.x, q.y, q.z, q.w)
    if previous_theta is not None and math.isfinite(previous_theta):
        yaw = unwrap(yaw, previous_theta)
    return np.array((p.x, p.y, yaw))


def make_odometry(frame_id: str, child_frame_id: str) -> Odometry:
    """A preallocated Odometry with its frames and identity orientation."""
    msg = Odometry()
    msg.header.frame_id = frame_id
    msg.child_frame_id = child_frame_id
    msg.pose.pose.orientation.w = 1.0
    return msg


def fill_twist(twist: Twist, u: Sequence[float] | FloatArray) -> None:
    """Write the command vector u into a Twist (u_1 = angular.z, u_2 = linear.x, ...)."""
    for (group, axis), value in zip(CMD_FIELDS, u, strict=False):
        setattr(getattr(twist, group), axis, float(value))


def twist_vector(twist: Twist, m: int, out: FloatArray | None = None) -> FloatArray:
    """The command vector of a Twist (inverse of fill_twist)."""
    out = np.empty(m) if out is None else out
    for i, (group, axis) in enumerate(CMD_FIELDS[:m]):
        out[i] = getattr(getattr(twist, group), axis)
    return out
