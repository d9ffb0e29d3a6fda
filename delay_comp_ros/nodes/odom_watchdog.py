"""The predictor node's odometry watchdog: a zero command after ``odom_timeout`` s without sane
odometry (wall time), once; the node resumes with the next sane message (docs/faults.md)."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
from geometry_msgs.msg import Twist, TwistStamped
from rclpy.node import Node

from delay_comp_ros.core.loop import PredictorFeedback
from delay_comp_ros.nodes.convert import fill_twist, set_stamp


class OdomWatchdog:
    """When odometry has timed out, and the zero command then sent (Twist or TwistStamped)."""

    def __init__(
        self,
        node: Node,
        counters: dict[str, int],
        odom_timeout: float,
        dt_ns: int,
        shape: tuple[int, bool],
    ) -> None:
        self.logger = node.get_logger()
        self.counters = counters
        self.odom_timeout, self.dt_ns = odom_timeout, dt_ns
        m, stamped = shape  # inputs, whether the commands are TwistStamped
        self.zero = np.zeros(m)
        self.stamped = stamped
        self.cmd: Any = TwistStamped() if stamped else Twist()
        self.reset()

    def reset(self) -> None:
        """Sane odometry just now, no timeout."""
        self.last_sane_wall = time.monotonic()
        self.timed_out = False

    def fed(self) -> None:
        """Sane odometry arrived (or a pause that is no odometry gap ended)."""
        self.last_sane_wall = time.monotonic()

    def expired(self, stepped: bool, clock_moved: Callable[[], bool]) -> bool:
        """Whether odometry has just timed out (counted): once a step was made, odom_timeout s
        (wall) after the last sane odometry, and only while ``clock_moved()`` (with sim time:
        sim time has passed the last odometry; a paused simulation is not a fault)."""
        if not stepped or self.timed_out:
            return False
        if time.monotonic() - self.last_sane_wall < self.odom_timeout:
            return False
        if not clock_moved():
            return False
        self.timed_out = True
        self.counters["timeouts"] += 1
        return True

    def send_zero(
        self, fb: PredictorFeedback, k_zero: int | None, now_ns: int, publish: Callable[[Any], None]
    ) -> None:
        """The zero command, recorded in fb's history and published: from step k_zero, stamped
        k_zero dt (trigger timer: the step of the node's clock), else from the first step not
        recorded, stamped now_ns."""
        fill_twist(self.cmd.twist if self.stamped else self.cmd, self.zero)
        fb.send_between(self.zero, k_zero)
        if self.stamped:
            set_stamp(self.cmd.header.stamp, now_ns if k_zero is None else k_zero * self.dt_ns)
        publish(self.cmd)
        since = "" if k_zero is None else f" (from step {k_zero})"
        self.logger.warn(
            f"no sane odometry for {self.odom_timeout:g} s: zero command sent{since}",
            throttle_duration_sec=1.0,
        )
