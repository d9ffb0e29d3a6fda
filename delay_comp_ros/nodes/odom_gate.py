"""The predictor node's odometry checks, shared by both triggers (docs/faults.md).

A message is rejected when a field is not finite, its frames are not ``odom_frame`` /
``base_frame``, or its stamp is before t = 0 or not after the last sane one (trigger ``odom``:
nor in the step of the last control step). Trigger ``timer`` also rejects odometry older than
``max_odom_age`` or stamped more than dt + ``future_tolerance`` ahead of the node's clock. Each
rejected message is counted (``odom_<fault>``) and logged; it gets no status row.
"""

from __future__ import annotations

from nav_msgs.msg import Odometry
from rclpy.node import Node

from delay_comp_ros.core.types import FloatArray, step_of_ns
from delay_comp_ros.nodes.convert import OdomSample, odom_sample, parse_odometry_cdr


def odom_of(msg: bytes | Odometry) -> OdomSample:
    """The sample of an odometry message: raw CDR from the subscription, or deserialised."""
    return odom_sample(msg) if isinstance(msg, Odometry) else parse_odometry_cdr(msg)


class OdomGate:
    """Which odometry messages a step may use, and the last sane one (its stamp and heading)."""

    def __init__(
        self,
        node: Node,
        counters: dict[str, int],
        dt_ns: int,
        frames: tuple[str, str],
        max_odom_age: float,
        future_tolerance: float,
    ) -> None:
        self.logger = node.get_logger()
        self.counters = counters
        self.dt_ns = dt_ns
        self.odom_frame, self.base_frame = frames
        self.max_odom_age = max_odom_age
        self.future_tolerance = future_tolerance
        self.last_ns: int | None = None  # stamp of the last sane odometry
        self.theta: float | None = None  # its heading: the reference theta is unwrapped against

    def reset(self) -> None:
        """A new episode: no sane odometry yet."""
        self.last_ns = self.theta = None

    def fault(self, odom: OdomSample, last_k: int | None = None) -> str | None:
        """Why odom is not sane (None when it is); with last_k, a stamp in the step of the last
        control step does not advance either."""
        if not odom.finite():
            return "nonfinite"
        if odom.frame_id != self.odom_frame or odom.child_frame_id != self.base_frame:
            return "wrong_frame"
        if odom.stamp_ns < 0:  # before t = 0: no step of the history
            return "stamp_not_advancing"
        if self.last_ns is not None and odom.stamp_ns <= self.last_ns:
            return "stamp_not_advancing"
        if last_k is not None and step_of_ns(odom.stamp_ns, self.dt_ns) <= last_k:  # same step
            return "stamp_not_advancing"
        return None

    def timer_fault(self, odom: OdomSample, now_ns: int | None) -> str | None:
        """Trigger timer: the checks above, then against the node's clock now_ns (if read)."""
        if fault := self.fault(odom):
            return fault
        if now_ns is not None:
            if odom.stamp_ns > now_ns + self.dt_ns + round(self.future_tolerance * 1e9):
                return "future"
            if now_ns - odom.stamp_ns > round(self.max_odom_age * 1e9):
                return "too_old"
        return None

    def rejected(self, fault: str | None) -> bool:
        """Whether a message with this fault is rejected (counted and logged if so)."""
        if fault is None:
            return False
        self.counters[f"odom_{fault}"] += 1
        self.logger.warn(f"odom rejected: {fault.replace('_', ' ')}", throttle_duration_sec=1.0)
        return True

    def state(self, odom: OdomSample) -> FloatArray:
        """The state (x, y, theta) of sane odometry, theta unwrapped against the last one's."""
        return odom.state(self.theta)

    def passed(self, ns: int, x: FloatArray) -> None:
        """Sane odometry stamped ns with state x was taken."""
        self.last_ns, self.theta = ns, float(x[2])
