"""The predictor node's trigger ``timer``: a control step every dt on its own clock (/clock with
``use_sim_time``, else ROS time; ``nodes/timebase.py``; docs/timing.md).

At t_c = k dt the step takes the latest sane odometry stamped t_m <= t_c and carries it to t_c
with the commands acting on [t_m, t_c) (core ``PredictorFeedback.step_measured``); the command
is stamped t_c. No step is sent from odometry older than ``max_odom_age``.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.subscription import Subscription
from rosgraph_msgs.msg import Clock as ClockMsg

from delay_comp_ros.conventions import CLOCK_TOPIC
from delay_comp_ros.core.timing import MeasurementBuffer
from delay_comp_ros.nodes.convert import OdomSample, stamp_ns
from delay_comp_ros.nodes.odom_gate import OdomGate, odom_of
from delay_comp_ros.nodes.predictor_step import StepTail
from delay_comp_ros.nodes.timebase import ControlClock, TimerWaiter


class TimerTrigger:
    """Odometry into the buffer, clock readings into control steps (each step fires once)."""

    def __init__(
        self,
        node: Node,
        parts: tuple[OdomGate, StepTail, MeasurementBuffer],
        odom_sub: Subscription,
        clock_qos: QoSProfile | None,
        restart: Callable[[int], None],
    ) -> None:
        self.node = node
        self.gate, self.tail, self.buffer = parts
        self.odom_sub, self.restart = odom_sub, restart
        self.clock_sub: Subscription | None = None  # with sim time: /clock, given its QoS
        if clock_qos is not None:
            self.clock_sub = node.create_subscription(
                ClockMsg, CLOCK_TOPIC, self.on_clock, clock_qos
            )
        self.dt = self.tail.fb.delays.dt
        self.reset()

    def reset(self) -> None:
        """A new episode: no clock reading yet."""
        self.clock = ControlClock(self.gate.dt_ns)

    def now_ns(self) -> int | None:
        """The node's clock: the last /clock received with sim time (None before it), else ROS
        time."""
        if self.clock_sub is not None:
            return self.clock.last_ns
        return int(self.node.get_clock().now().nanoseconds)

    def on_odom(self, msg: bytes | Odometry) -> None:
        """An odometry message (raw CDR or deserialised) for the next control steps."""
        self.take(odom_of(msg))

    def take(self, odom: OdomSample) -> None:
        """A sane sample goes into the buffer for the next control steps."""
        if self.gate.rejected(self.gate.timer_fault(odom, self.now_ns())):
            return
        x = self.gate.state(odom)
        self.tail.references.plan(x, odom.stamp_ns * 1e-9)  # goal_law approach
        self.buffer.push(odom.stamp_ns * 1e-9, x)
        self.gate.passed(odom.stamp_ns, x)
        self.tail.watchdog.fed()

    def on_clock(self, msg: ClockMsg) -> None:
        """A /clock message (sim time): odometry received so far first, then the step, if due."""
        while (odom := TimerWaiter.take(self.odom_sub)) is not None:
            self.on_odom(odom)
        self.read_clock(stamp_ns(msg.clock))

    def on_wall(self) -> None:
        """The step due on ROS time (without sim time)."""
        self.read_clock(int(self.node.get_clock().now().nanoseconds))

    def wall_due_s(self) -> float:
        """Seconds of ROS time to the next control step (trigger timer without sim time)."""
        return (self.clock.next_due_ns() - int(self.node.get_clock().now().nanoseconds)) * 1e-9

    def read_clock(self, now_ns: int) -> None:
        """A clock reading: a jump back restarts the episode; a new step fires."""
        k, jumped = self.clock.read(now_ns)
        if jumped:
            self.restart(now_ns)
        if k is not None:
            self.tick(k)

    def tick(self, k: int) -> None:
        """The control step at t_c = k dt from the latest sane odometry with t_m <= t_c."""
        start = time.perf_counter()
        t_c = k * self.dt
        sample = self.buffer.latest(t_c, self.dt)
        if sample is None:
            return  # no odometry yet (or none since a timeout / clock jump)
        ns = k * self.gate.dt_ns
        if ns - round(sample.t * 1e9) > round(self.gate.max_odom_age * 1e9):
            self.tail.counters["skipped_steps"] += 1
            self.node.get_logger().warn(
                f"step {k}: latest odometry is {t_c - sample.t:.3f} s old; nothing sent",
                throttle_duration_sec=1.0,
            )
            return
        flags = self.tail.begin(k)
        step = self.tail.fb.step_measured(sample.x, sample.t, k, new=not sample.used)
        sample.used = True
        if not np.isnan(step.errors).all():
            self.tail.errors = step.errors
        self.tail.finish(k, ns, step, flags, start)

    def zero_step(self) -> int:
        """The step of the node's clock from which a zero command after a timeout acts; the
        steps resume from odometry received after it."""
        k_zero = (self.now_ns() or 0) // self.gate.dt_ns
        self.buffer.clear()
        return k_zero

    def clock_past(self, ns: int) -> bool:
        """Whether the node's clock has been read past ns."""
        now = self.now_ns()
        return now is not None and now > ns
