"""command_buffer_node: stamped commands released at stamp + B (a jittery link made a delay).

Robot side, between the network and the driver. Subscribes ``cmd_vel`` (TwistStamped, stamped
t_c by the predictor); publishes ``cmd_vel_buffered`` (Twist, or TwistStamped stamped with its
release time with ``output_stamped``) to the driver, each command at its stamp + ``buffer`` on
the node's clock (sim time with ``use_sim_time``, else the system clock: the sender's and this
host's clocks must agree, e.g. by chrony). Any link delay below B then costs nothing, and the
predictor is told D_i = B + the robot's own delay of input i. Remap both topics as usual.

* A command that arrives after its release time is ``too_late``: it is released at once unless
  a newer one has been released already (then it is ``dropped``).
* A stamp more than ``max_future`` s ahead of the release schedule (stamp + B > now + B +
  max_future: the clocks disagree) is rejected as ``future``; a non-finite one as ``rejected``.
* No command released for ``timeout`` s: ``silence_policy`` ``zero`` publishes one zero
  command (as diff_drive_controller's cmd_vel_timeout does), ``hold`` publishes nothing (the
  driver keeps the last); counted as ``silences``. The next command ends the silence.
* ``link_delay`` / ``link_jitter`` (s, seeded by ``seed``): an emulated network in front of the
  buffer for benches and tests: each received command is held back by link_delay +
  |U(-link_jitter, link_jitter)| of wall time before the buffer takes it. 0 = off.
"""

from __future__ import annotations

import heapq
import math
import time
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Twist, TwistStamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from delay_comp_ros.conventions import CMD_TOPIC, DIAGNOSTICS_TOPIC
from delay_comp_ros.nodes.convert import fill_twist, set_stamp, stamp_ns, twist_vector
from delay_comp_ros.nodes.params import (
    DIAGNOSTICS_PERIOD_PARAM,
    SUMMARY_FILE_PARAM,
    Param,
    declare_all,
    declare_system,
)
from delay_comp_ros.nodes.spin import SingleExecutor, run_node
from delay_comp_ros.nodes.summary import write_summary
from delay_comp_ros.nodes.validation import warn_unknown_parameters

#: the topic the buffered commands go to (the driver's, by remapping)
BUFFERED_TOPIC = "cmd_vel_buffered"
SILENCE_POLICIES = ("zero", "hold")
QOS_DEPTH = 1000
COUNTERS = ("received", "released", "too_late", "dropped", "future", "rejected", "silences")

BUFFER_PARAMS = (
    Param(
        "buffer", 0.1, "B: each command is released at its stamp + B, s", float_range=(0.0, 60.0)
    ),
    Param("output_stamped", False, "publish TwistStamped (stamped with the release time)"),
    Param(
        "max_future",
        1.0,
        "s a stamp may be ahead of this node's clock before it is rejected",
        float_range=(0.0, 3600.0),
    ),
    Param("timeout", 0.5, "s without a released command before the silence policy", (0.0, 3600.0)),
    Param(
        "silence_policy",
        "zero",
        "on silence: zero (one zero command) | hold",
        choices=SILENCE_POLICIES,
    ),
    Param("link_delay", 0.0, "emulated link: wall s each command is held back", (0.0, 3600.0)),
    Param("link_jitter", 0.0, "emulated link: extra |U(-j, j)| s (seeded)", (0.0, 3600.0)),
    Param("seed", 0, "emulated link seed", int_range=(0, 2**31 - 1)),
    DIAGNOSTICS_PERIOD_PARAM,
    SUMMARY_FILE_PARAM,
)


class CommandBufferNode(Node):
    """Releases each stamped command at stamp + B on the node's clock."""

    def __init__(self) -> None:
        super().__init__("command_buffer_node")
        self.exit_code = 0
        self.system = declare_system(self)
        p = declare_all(self, BUFFER_PARAMS)
        self.buffer_ns = round(p["buffer"] * 1e9)
        self.output_stamped = bool(p["output_stamped"])
        self.max_future_ns = round(p["max_future"] * 1e9)
        self.timeout_ns = round(p["timeout"] * 1e9)
        self.silence_policy = p["silence_policy"]
        self.link_delay, self.link_jitter = p["link_delay"], p["link_jitter"]
        self.rng = np.random.default_rng(p["seed"])
        self.summary_file = p["summary_file"]
        self.counters = dict.fromkeys(COUNTERS, 0)
        self._queue: list[tuple[int, int, int, np.ndarray]] = []  # (release ns, seq, stamp, u)
        self._link: list[tuple[float, int, TwistStamped]] = []  # (wall release, seq, msg)
        self._seq = 0
        self._released_stamp = -(2**62)
        self._last_release_ns: int | None = None
        self._silent = False
        qos = QoSProfile(depth=QOS_DEPTH, reliability=ReliabilityPolicy.RELIABLE)
        out_type = TwistStamped if self.output_stamped else Twist
        self.pub = self.create_publisher(out_type, BUFFERED_TOPIC, qos)
        self._out: Any = out_type()
        self._out_twist = self._out.twist if self.output_stamped else self._out
        self.sub = self.create_subscription(TwistStamped, CMD_TOPIC, self._on_cmd, qos)
        self.diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, 10)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(p["diagnostics_period"], self._publish_diagnostics, clock=steady)
        warn_unknown_parameters(self)

    def now_ns(self) -> int:
        return int(self.get_clock().now().nanoseconds)

    # -- input -------------------------------------------------------------------------------
    def _on_cmd(self, msg: TwistStamped) -> None:
        if self.link_delay > 0.0 or self.link_jitter > 0.0:
            hold = self.link_delay + abs(self.rng.uniform(-1.0, 1.0)) * self.link_jitter
            self._seq += 1
            heapq.heappush(self._link, (time.monotonic() + hold, self._seq, msg))
            return
        self.take(msg)

    def take(self, msg: TwistStamped) -> None:
        """A command from the link: queue it for stamp + B (or release it now if late)."""
        u = twist_vector(msg.twist, self.system.m)
        self.counters["received"] += 1
        if not np.isfinite(u).all():
            self.counters["rejected"] += 1
            return
        stamp = stamp_ns(msg.header.stamp)
        now = self.now_ns()
        if stamp > now + self.max_future_ns:
            self.counters["future"] += 1
            self.get_logger().warn(
                f"cmd_vel: stamp {stamp * 1e-9:.6f} s is {(stamp - now) * 1e-9:.3f} s ahead of "
                "this clock (clocks not synchronised?): rejected",
                throttle_duration_sec=1.0,
            )
            return
        due = stamp + self.buffer_ns
        self._seq += 1
        if due < now:
            self.counters["too_late"] += 1
            if stamp < self._released_stamp:
                self.counters["dropped"] += 1
                return
            self._release(stamp, u, now)
            return
        heapq.heappush(self._queue, (due, self._seq, stamp, u))

    # -- output ------------------------------------------------------------------------------
    def _release(self, stamp: int, u: np.ndarray, now: int) -> None:
        self._released_stamp = stamp
        self._last_release_ns = now
        self._silent = False
        fill_twist(self._out_twist, u)
        if self.output_stamped:
            set_stamp(self._out.header.stamp, max(now, 0))
        self.pub.publish(self._out)
        self.counters["released"] += 1

    def service(self) -> float:
        """Release what is due, apply the silence policy; wall seconds to the next release."""
        now_wall = time.monotonic()
        while self._link and self._link[0][0] <= now_wall:
            self.take(heapq.heappop(self._link)[2])
        now = self.now_ns()
        while self._queue and self._queue[0][0] <= now:
            _, _, stamp, u = heapq.heappop(self._queue)
            if stamp >= self._released_stamp:
                self._release(stamp, u, now)
            else:
                self.counters["dropped"] += 1
        last = self._last_release_ns
        if last is not None and not self._silent and now - last > self.timeout_ns:
            self._silent = True
            self.counters["silences"] += 1
            self.get_logger().warn(
                f"no command released for {self.timeout_ns * 1e-9:g} s: {self.silence_policy}",
                throttle_duration_sec=1.0,
            )
            if self.silence_policy == "zero":
                fill_twist(self._out_twist, np.zeros(self.system.m))
                if self.output_stamped:
                    set_stamp(self._out.header.stamp, max(now, 0))
                self.pub.publish(self._out)
        wait = 0.01
        if self._queue:
            wait = min(wait, max((self._queue[0][0] - now) * 1e-9, 0.0))
        if self._link:
            wait = min(wait, max(self._link[0][0] - now_wall, 0.0))
        return wait

    def _publish_diagnostics(self) -> None:
        c = self.counters
        status = DiagnosticStatus(name="command_buffer_node: buffer", hardware_id=self.get_name())
        bad = c["too_late"] + c["future"] + c["rejected"]
        status.level = DiagnosticStatus.OK if bad == 0 else DiagnosticStatus.WARN
        status.message = f"buffer {self.buffer_ns * 1e-9:g} s, {c['released']} released" + (
            f", {c['too_late']} too late, {c['future']} from the future" if bad else ""
        )
        values = {"buffer_s": self.buffer_ns * 1e-9, "queued": len(self._queue), **c}
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(msg)
        self.write_summary("running")

    def write_summary(self, state: str) -> None:
        write_summary(
            self.summary_file,
            {"node": self.get_name(), "state": state, "counters": dict(self.counters)},
        )


def spin(node: Node) -> None:
    """Wait for commands and release them on time, until shut down."""
    assert isinstance(node, CommandBufferNode)
    executor = SingleExecutor()
    executor.add_node(node)
    node.write_summary("ready")
    node.get_logger().info(
        f"command_buffer_node ready: buffer {node.buffer_ns * 1e-9:g} s, "
        f"{'TwistStamped' if node.output_stamped else 'Twist'} on {BUFFERED_TOPIC}"
    )
    try:
        wait = 0.01
        while node.context.ok():
            executor.spin_once(timeout_sec=wait if math.isfinite(wait) else 0.01)
            wait = node.service()
    finally:
        node.write_summary("done")
        executor.remove_node(node)
        executor.shutdown()


def main(args: list[str] | None = None) -> int:
    return run_node(CommandBufferNode, args, spin)


if __name__ == "__main__":
    raise SystemExit(main())
