"""Helpers shared by the nodes: message conversions, time stamps, parameters, the main() pattern.

Conventions (README, "Nodes and topics"):

* State X = (x, y, theta) <-> nav_msgs/Odometry: pose.position.{x, y}, yaw quaternion
  (z = sin(theta/2), w = cos(theta/2)); theta is unwrapped against the previous state, so the
  core sees a continuous angle. Odometry twist (child frame): linear.x = v, angular.z = omega.
* Command vector u <-> Twist: u_1 = omega = angular.z, u_2 = v = linear.x (further inputs of
  other systems: linear.y, linear.z, angular.x, angular.y).
* Step k <-> stamp: t_k = k dt with dt in integer nanoseconds, k = round(stamp / dt).
"""

from __future__ import annotations

import math
import struct
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry
from numpy.typing import NDArray
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.subscription import Subscription

from delay_comp_ros.core.errors import ConfigError

from .validation import check_ros_args, type_hint

FloatArray = NDArray[np.float64]
TWO_PI = 2.0 * math.pi
NS = 1_000_000_000
#: Twist fields carrying u_1, u_2, ... (u_1 = omega, u_2 = v for the unicycle).
CMD_FIELDS: tuple[tuple[str, str], ...] = (
    ("angular", "z"),
    ("linear", "x"),
    ("linear", "y"),
    ("linear", "z"),
    ("angular", "x"),
    ("angular", "y"),
)
EXIT_OK, EXIT_RUNTIME, EXIT_CONFIG = 0, 1, 2
T = TypeVar("T")


class NodeConfigError(ConfigError):
    """A parameter is invalid: the message names it and says what is accepted."""


# ---------------------------------------------------------------------------------------------
# time


def dt_to_ns(dt: float) -> int:
    """The step length in integer nanoseconds (stamps are exact multiples of it)."""
    return int(round(dt * NS))


def set_stamp(stamp: Time, ns: int) -> None:
    """Write a time in nanoseconds into a builtin_interfaces/Time."""
    stamp.sec, stamp.nanosec = divmod(ns, NS)


def stamp_ns(stamp: Time) -> int:
    """A builtin_interfaces/Time in nanoseconds."""
    return int(stamp.sec) * NS + int(stamp.nanosec)


def step_of(stamp: Time, dt_ns: int) -> int:
    """The step index k = round(stamp / dt)."""
    return (stamp_ns(stamp) + dt_ns // 2) // dt_ns


# ---------------------------------------------------------------------------------------------
# state <-> Odometry


def yaw_quaternion(yaw: float) -> tuple[float, float]:
    """(z, w) of the rotation by yaw about z."""
    half = 0.5 * yaw
    return math.sin(half), math.cos(half)


def quaternion_yaw(x: float, y: float, z: float, w: float) -> float:
    """Yaw of a quaternion in (-pi, pi]."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def unwrap(yaw: float, previous: float) -> float:
    """The angle equal to yaw modulo 2 pi that is nearest to previous."""
    return yaw + TWO_PI * round((previous - yaw) / TWO_PI)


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


def _cdr_string(buf: bytes, off: int) -> tuple[str, int]:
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


def odometry_finite(msg: Odometry) -> bool:
    """True when the pose and twist fields are all finite."""
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    t = msg.twist.twist
    values = (
        p.x,
        p.y,
        p.z,
        q.x,
        q.y,
        q.z,
        q.w,
        t.linear.x,
        t.linear.y,
        t.linear.z,
        t.angular.x,
        t.angular.y,
        t.angular.z,
    )
    return all(math.isfinite(v) for v in values)


def make_odometry(frame_id: str, child_frame_id: str) -> Odometry:
    """A preallocated Odometry with its frames and identity orientation."""
    msg = Odometry()
    msg.header.frame_id = frame_id
    msg.child_frame_id = child_frame_id
    msg.pose.pose.orientation.w = 1.0
    return msg


# ---------------------------------------------------------------------------------------------
# command vector <-> Twist / TwistStamped


def twist_of(msg: Twist | TwistStamped) -> Twist:
    """The Twist inside a Twist or TwistStamped."""
    return msg.twist if isinstance(msg, TwistStamped) else msg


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


# ---------------------------------------------------------------------------------------------
# parameters


def describe(
    text: str,
    *,
    read_only: bool = False,
    float_range: tuple[float, float] | None = None,
    int_range: tuple[int, int] | None = None,
    choices: Sequence[str] | None = None,
) -> ParameterDescriptor:
    """A ParameterDescriptor with description, optional range and the accepted choices."""
    if choices:
        text = f"{text} (one of: {', '.join(choices)})"
    descriptor = ParameterDescriptor(description=text, read_only=read_only)
    if choices:
        descriptor.additional_constraints = "one of: " + ", ".join(choices)
    if float_range is not None:
        lo, hi = float_range
        descriptor.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi)]
    if int_range is not None:
        lo_i, hi_i = int_range
        descriptor.integer_range = [IntegerRange(from_value=lo_i, to_value=hi_i, step=1)]
    return descriptor


def _accepted(default: Any, descriptor: ParameterDescriptor) -> str:
    if descriptor.floating_point_range:
        r = descriptor.floating_point_range[0]
        return f"a number in [{r.from_value:g}, {r.to_value:g}]"
    if descriptor.integer_range:
        r = descriptor.integer_range[0]
        return f"an integer in [{r.from_value}, {r.to_value}]"
    if descriptor.additional_constraints:
        return descriptor.additional_constraints
    kinds = {
        bool: "true or false",
        int: "an integer",
        float: "a floating-point number (1.0, not 1)",
        str: "a string",
    }
    if isinstance(default, list):
        item = type(default[0]) if default else float
        return f"a list of {kinds.get(item, 'values')} values"
    return kinds.get(type(default), "a value of the default's type")


def declare(node: Node, name: str, default: Any, descriptor: ParameterDescriptor) -> Any:
    """Declare a parameter and return its value; a bad override raises NodeConfigError."""
    try:
        value = node.declare_parameter(name, default, descriptor).value
    except ParameterException as err:
        given = _override_text(node, name)
        override = getattr(node, "_parameter_overrides", {}).get(name)
        hint = type_hint(override.value, default) if override is not None else ""
        raise NodeConfigError(
            f"parameter '{name}': {given} not accepted; expected "
            f"{_accepted(default, descriptor)}{hint}"
        ) from err
    choices = _choices(descriptor)
    if choices and value not in choices:
        raise NodeConfigError(
            f"parameter '{name}': {value!r} not accepted; expected one of: {', '.join(choices)}"
        )
    return value


def _choices(descriptor: ParameterDescriptor) -> list[str]:
    prefix = "one of: "
    text = descriptor.additional_constraints
    return text[len(prefix) :].split(", ") if text.startswith(prefix) else []


def _override_text(node: Node, name: str) -> str:
    override = getattr(node, "_parameter_overrides", {}).get(name)
    return repr(override.value) if override is not None else "the value"


def check_system(system: Any) -> Any:
    """The system, if the nodes can carry its state in an Odometry (n = 3: x, y, yaw)."""
    if system.n != 3 or system.m > len(CMD_FIELDS):
        raise NodeConfigError(
            f"parameter 'system': {system.name!r} has n = {system.n}, m = {system.m}; the nodes "
            f"carry states with n = 3 (x, y, yaw) and up to {len(CMD_FIELDS)} inputs"
        )
    return system


def config_call(build: Callable[[], T], name: str) -> T:
    """Run a core constructor; its ConfigError becomes a NodeConfigError naming the parameter."""
    try:
        return build()
    except NodeConfigError:
        raise
    except ConfigError as err:
        text = str(err).removeprefix(f"{name}: ")
        raise NodeConfigError(f"parameter '{name}': {text}") from None


def check_range(name: str, value: float, lo: float, hi: float) -> str | None:
    """A one-line reason when value is outside [lo, hi] or not finite, else None."""
    if not math.isfinite(value) or not lo <= value <= hi:
        return f"parameter '{name}': {value!r} not accepted; expected a number in [{lo:g}, {hi:g}]"
    return None


def set_result(reason: str | None) -> SetParametersResult:
    """SetParametersResult accepting (reason None) or rejecting with the reason."""
    return SetParametersResult(successful=reason is None, reason=reason or "")


# ---------------------------------------------------------------------------------------------
# executors and main()


class SubscriptionWaiter:
    """Waits for one subscription with a bare rcl wait set and takes its messages directly.

    The per-step path of the nodes uses this instead of an executor's spin_once (which builds a
    wait set of every entity of the node in Python on each call: about 0.15-0.25 ms). The node's
    other entities (timers, parameter services) are still served by a SingleThreadedExecutor:
    call ``service()`` regularly. SIGINT wakes the wait (the rclpy signal guard condition).
    """

    def __init__(self, node: Node, sub: Subscription, executor: SingleThreadedExecutor) -> None:
        self.sub, self.executor = sub, executor
        self._next_service = 0.0
        self._gc: Any = None
        self._ws: Any = None
        try:  # rclpy's own wait_for_message builds its wait set the same way
            from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
            from rclpy.signals import SignalHandlerGuardCondition

            self._gc = SignalHandlerGuardCondition(context=node.context)
            self._ws = _rclpy.WaitSet(1, 1, 0, 0, 0, 0, node.context.handle)
        except (ImportError, AttributeError, TypeError):  # another rclpy: use the executor
            self._ws = None

    def take(self, timeout_s: float) -> Any | None:
        """The next message, or None after timeout_s (or on a signal / shutdown). Without the
        bare wait set, the executor runs the subscription's callback and None is returned."""
        ws = self._ws
        if ws is None:
            self.executor.spin_once(timeout_sec=max(timeout_s, 0.0))
            return None
        ws.clear_entities()
        ws.add_subscription(self.sub.handle)
        ws.add_guard_condition(self._gc.handle)
        ws.wait(max(int(timeout_s * 1e9), 0))
        if ws.get_ready_entities("subscription"):
            info = self.sub.handle.take_message(self.sub.msg_type, self.sub.raw)
            if info is not None:
                return info[0]
        return None

    def service(self, period_s: float = 0.01) -> None:
        """Run the executor once (timers, parameters) if period_s has passed since the last."""
        now = time.monotonic()
        if now >= self._next_service:
            self._next_service = now + period_s
            self.executor.spin_once(timeout_sec=0.0)

    def destroy(self) -> None:
        if self._gc is not None:
            self._gc.destroy()


def spin_waiting(
    node: Node,
    sub: Subscription,
    handle: Callable[[Any], None],
    until: Callable[[], bool] = lambda: False,
) -> None:
    """Spin a node whose hot path is one subscription: messages go to ``handle``."""
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    waiter = SubscriptionWaiter(node, sub, executor)
    try:
        while node.context.ok() and not until():
            msg = waiter.take(0.01)
            if msg is not None:
                handle(msg)
            waiter.service()
    finally:
        waiter.destroy()
        executor.remove_node(node)
        executor.shutdown()


def run_node(
    make: Callable[[], Node],
    args: list[str] | None = None,
    spin: Callable[[Node], None] | None = None,
) -> int:
    """The Jazzy main() pattern: init, build, spin, clean shutdown on Ctrl-C / SIGTERM.

    ``spin`` defaults to rclpy.spin (a SingleThreadedExecutor). A
    NodeConfigError (or a core ConfigError) prints one line and returns exit code 2. The node's
    ``exit_code`` attribute, if any, is returned otherwise.
    """
    args = sys.argv if args is None else args
    if reason := check_ros_args(args):
        print(f"error: {reason}", file=sys.stderr, flush=True)
        return EXIT_CONFIG
    rclpy.init(args=args)
    node: Node | None = None
    code = EXIT_OK
    try:
        node = make()
        (spin or rclpy.spin)(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr, flush=True)
        code = EXIT_CONFIG
    finally:
        if node is not None:
            code = code or int(getattr(node, "exit_code", EXIT_OK))
            node.destroy_node()
        rclpy.try_shutdown()
    return code
