"""``delay-comp excite --ros``: the excitation experiment sent to a robot's cmd_vel over ROS.

The commands of ``core.excitation.Excitation`` go out every dt of wall time (monotonic
schedule) on ``cmd_vel`` (TwistStamped; Twist with ``stamped`` False), the command of step k
stamped t_0 + k dt on the node's clock (t_0: the clock when the first is sent; a sim clock moves
in steps, so "now" would stamp two commands alike), and the robot's ``odom`` comes back; both
are written as they pass into an MCAP bag that ``delay-comp identify`` reads (the odometry as
received and logged at the node's clock, the commands as sent and logged at their stamps).
Safety: nothing is sent before a cmd_vel subscriber and the first odometry are there
(``wait_s``); after the last command zeros are sent for ``tail_s`` (the robot stops, the last
commands' effect is recorded); odometry silent for ``odom_timeout`` s, Ctrl-C or
SIGTERM: zero at once, the run ends, and the bag keeps what was recorded.
"""

from __future__ import annotations

import signal
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from delay_comp_ros.conventions import CMD_TOPIC, ODOM_TOPIC
from delay_comp_ros.core.types import FloatArray
from delay_comp_ros.nodes.cdr import TwistWriter
from delay_comp_ros.nodes.spin import SingleExecutor, interrupt
from delay_comp_ros.recording.topics import bag_topic
from delay_comp_ros.recording.writer import BagRecorder

#: zero commands sent when the run stops early (a lost one is not a moving robot)
ZERO_REPEATS = 5
QOS_DEPTH = 100
#: s the last commands may take to be acknowledged by the robot's driver
ACK_S = 2.0
NO_HANDLERS = SignalHandlerOptions.NO


@dataclass
class ExciteOutcome:
    """How an experiment over ROS ended: ``done``, ``interrupted``, ``odom_lost`` or
    ``no_robot`` (nothing sent, nothing written), with the counts recorded."""

    state: str
    commands: int = 0
    odometry: int = 0
    steps_sent: int = 0
    late: int = 0  # commands sent more than dt / 2 after their time on the schedule
    notes: list[str] = field(default_factory=list)


class Exciter(Node):
    """Sends the commands, records them and the odometry (see the module docstring)."""

    def __init__(self, m: int, stamped: bool, recorder: BagRecorder) -> None:
        super().__init__("excite")
        qos = QoSProfile(depth=QOS_DEPTH, reliability=ReliabilityPolicy.RELIABLE)
        cmd_type: Any = TwistStamped if stamped else Twist
        self.cmd_pub = self.create_publisher(cmd_type, CMD_TOPIC, qos)
        self.writer = TwistWriter(m, stamped)
        self.m = m
        self.recorder = recorder
        kind = "geometry_msgs/msg/TwistStamped" if stamped else "geometry_msgs/msg/Twist"
        self.cmd_conn = recorder.add_topic(bag_topic(CMD_TOPIC), kind)
        self.odom_conn = recorder.add_topic(bag_topic(ODOM_TOPIC), "nav_msgs/msg/Odometry")
        self.odometry = 0
        self.commands = 0
        self.last_odom = 0.0  # monotonic time of the last odometry
        self.create_subscription(Odometry, ODOM_TOPIC, self._on_odom, qos, raw=True)

    def now_ns(self) -> int:
        """The node's clock (ROS time, or sim time with use_sim_time)."""
        return int(self.get_clock().now().nanoseconds)

    def _on_odom(self, data: bytes) -> None:
        self.recorder.write(self.odom_conn, self.now_ns(), data)
        self.odometry += 1
        self.last_odom = time.monotonic()

    def send(self, u: FloatArray, ns: int) -> None:
        """Publish command u stamped ns, and record it as sent (logged at ns too)."""
        data = self.writer.write([float(v) for v in u], ns)
        self.cmd_pub.publish(data)
        self.recorder.write(self.cmd_conn, ns, data)
        self.commands += 1


def _spin_until(executor: SingleThreadedExecutor, until: float) -> None:
    """Serve the node's callbacks until monotonic time ``until``."""
    while (left := until - time.monotonic()) > 0:
        executor.spin_once(timeout_sec=min(left, 0.005))


def excite_over_ros(
    commands: FloatArray,
    dt: float,
    out: Path,
    *,
    stamped: bool = True,
    wait_s: float = 10.0,
    odom_timeout: float = 0.5,
    tail_s: float = 2.0,
    storage: str = "mcap",
    args: list[str] | None = None,
) -> ExciteOutcome:
    """Run the experiment (rclpy initialised here with ``args``, e.g. ROS arguments such as
    ``-p use_sim_time:=true``) and write the bag ``out``; no_robot: nothing is written."""
    import rclpy

    commands = np.asarray(commands, dtype=np.float64)
    zero = np.zeros(commands.shape[1])
    recorder = BagRecorder(out, storage=storage)
    # rclpy's own SIGINT handler would shut the context down before the zero command is sent
    rclpy.init(args=["excite", "--ros-args", *(args or [])], signal_handler_options=NO_HANDLERS)
    previous = signal.signal(signal.SIGTERM, interrupt), signal.getsignal(signal.SIGINT)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    node = Exciter(commands.shape[1], stamped, recorder)
    executor = SingleExecutor()
    executor.add_node(node)
    outcome = ExciteOutcome("done")
    sent, t0_ns, dt_ns = 0, 0, round(dt * 1e9)
    try:
        end = time.monotonic() + wait_s
        while time.monotonic() < end and not (
            node.cmd_pub.get_subscription_count() > 0 and node.odometry > 0
        ):
            executor.spin_once(timeout_sec=0.01)
        if node.cmd_pub.get_subscription_count() == 0 or node.odometry == 0:
            missing = "no subscriber on cmd_vel" if node.odometry else "no odometry on odom"
            outcome = ExciteOutcome("no_robot", notes=[f"{missing} within {wait_s:g} s"])
            return outcome
        start, t0_ns = time.monotonic(), node.now_ns()
        steps = commands.shape[0] + int(round(tail_s / dt))
        for k in range(steps):
            _spin_until(executor, start + k * dt)
            if time.monotonic() - (start + k * dt) > dt / 2:
                outcome.late += 1
            if time.monotonic() - node.last_odom > odom_timeout:
                outcome.state = "odom_lost"
                outcome.notes.append(
                    f"odometry silent for over {odom_timeout:g} s at step {k}: zero sent"
                )
                break
            node.send(commands[k] if k < commands.shape[0] else zero, t0_ns + k * dt_ns)
            sent = k + 1
    except KeyboardInterrupt:  # Ctrl-C, or SIGTERM (spin.interrupt)
        outcome.state = "interrupted"
        outcome.notes.append(f"stopped at step {sent}: zero sent")
    finally:
        if outcome.state != "no_robot":
            last_ns = t0_ns + (sent - 1) * dt_ns if sent else node.now_ns() - dt_ns
            for j in range(ZERO_REPEATS if outcome.state != "done" else 1):
                node.send(zero, max(last_ns + (j + 1) * dt_ns, node.now_ns()))
                _spin_until(executor, time.monotonic() + dt)
            node.cmd_pub.wait_for_all_acked(Duration(seconds=ACK_S))
        outcome.commands, outcome.odometry = node.commands, node.odometry
        outcome.steps_sent = min(sent, commands.shape[0])
        executor.remove_node(node)
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
        signal.signal(signal.SIGTERM, previous[0])
        signal.signal(signal.SIGINT, previous[1])
        recorder.close()
        if outcome.state == "no_robot":
            _remove_bag(out)
    return outcome


def _remove_bag(out: Path) -> None:
    """Remove the bag folder of a run that recorded nothing."""
    import shutil

    shutil.rmtree(out, ignore_errors=True)
