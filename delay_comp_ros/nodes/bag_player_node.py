"""bag_player_node: publish a recorded bag on its topics with /clock, to drive nodes from it.

Parameters (all read-only): ``bag`` (folder), ``topics`` (names to play; empty: every topic of the
bag), ``exclude`` (names not to play), ``rate`` (playback speed against the bag's time stamps;
0: as fast as the lockstep reply allows), ``publish_clock`` (publish /clock from the bag time when
the bag has no /clock of its own), ``lockstep_reply`` ('name:pkg/msg/Type', e.g.
'cmd_vel:geometry_msgs/msg/Twist': after each message on ``lockstep_topic`` wait until one message
arrives there, at most ``lockstep_timeout`` s), ``wait_for_subscribers`` (subscribers of
``lockstep_topic`` to wait for before the first message, at most ``startup_timeout`` s),
``qos_depth``. Messages are published as recorded (CDR bytes). Remap with ``-r /odom:=/other``.
The node exits with code 0 after the last message.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from delay_comp_ros.nodes.logger_node import LoggerError, import_msg_class, parse_topic_entry
from delay_comp_ros.nodes.params import NodeConfigError
from delay_comp_ros.nodes.spin import run_node
from delay_comp_ros.recording.run import bag_topics
from delay_comp_ros.recording.storage import BagError, jazzy_typestore

CLOCK = "/clock"


def _descr(text: str, **ranges: Any) -> ParameterDescriptor:
    return ParameterDescriptor(description=text, read_only=True, **ranges)


class BagPlayerNode(Node):
    """Publishes the messages of a bag in their recorded order and timing."""

    def __init__(self) -> None:
        super().__init__("bag_player_node")
        d = self.declare_parameter
        d("bag", "", _descr("bag folder to play"))
        d("topics", [""], _descr("topics to play (empty: all of the bag)"))
        d("exclude", [""], _descr("topics not to play"))
        d(
            "rate",
            1.0,
            _descr(
                "playback speed; 0: no pacing",
                floating_point_range=[FloatingPointRange(from_value=0.0, to_value=1000.0)],
            ),
        )
        d("publish_clock", True, _descr("publish /clock from bag time if the bag has none"))
        d("lockstep_topic", "/odom", _descr("topic after whose messages the reply is awaited"))
        d(
            "lockstep_reply",
            "",
            _descr("'name:pkg/msg/Type' to await after each lockstep_topic message (empty: off)"),
        )
        d(
            "lockstep_timeout",
            1.0,
            _descr(
                "s to wait for a reply",
                floating_point_range=[FloatingPointRange(from_value=0.001, to_value=60.0)],
            ),
        )
        d(
            "wait_for_subscribers",
            1,
            _descr(
                "subscribers of lockstep_topic to wait for",
                integer_range=[IntegerRange(from_value=0, to_value=100)],
            ),
        )
        d(
            "startup_timeout",
            30.0,
            _descr(
                "s to wait for them",
                floating_point_range=[FloatingPointRange(from_value=0.0, to_value=3600.0)],
            ),
        )
        d(
            "qos_depth",
            1000,
            _descr(
                "publisher history depth",
                integer_range=[IntegerRange(from_value=1, to_value=1000000)],
            ),
        )
        self._configure()

    def _configure(self) -> None:
        gp = self.get_parameter
        self.bag = Path(str(gp("bag").value))
        if not str(gp("bag").value):
            raise NodeConfigError("parameter 'bag': give the bag folder to play")
        try:
            found = bag_topics(self.bag)
        except BagError as err:
            raise NodeConfigError(f"parameter 'bag': {err}") from err
        wanted = [self._full(t) for t in gp("topics").value if t]
        unknown = [t for t in wanted if t not in found]
        if unknown:
            msg = f"parameter 'topics': {unknown} not in the bag; it has {sorted(found)}"
            raise NodeConfigError(msg)
        excluded = {self._full(t) for t in gp("exclude").value if t}
        self.play = [t for t in (wanted or sorted(found)) if t not in excluded]
        self.types = {t: found[t][0] for t in self.play}
        self.rate = float(gp("rate").value)
        self.lock_topic = self._full(str(gp("lockstep_topic").value))
        self.lock_timeout = float(gp("lockstep_timeout").value)
        self.wait_subs = int(gp("wait_for_subscribers").value)
        self.startup_timeout = float(gp("startup_timeout").value)
        self.synth_clock = bool(gp("publish_clock").value) and CLOCK not in self.play
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=int(gp("qos_depth").value),
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.VOLATILE,
        )
        try:
            self.pubs = {
                t: self.create_publisher(import_msg_class(ty), t, qos)
                for t, ty in self.types.items()
            }
            if self.synth_clock:
                self.pubs[CLOCK] = self.create_publisher(
                    import_msg_class("rosgraph_msgs/msg/Clock"), CLOCK, qos
                )
            self.replies = 0
            reply = str(gp("lockstep_reply").value)
            self.lockstep = bool(reply)
            if reply:
                name, rtype = parse_topic_entry(reply)
                if rtype is None:
                    raise NodeConfigError("parameter 'lockstep_reply': give 'name:pkg/msg/Type'")
                self.create_subscription(
                    import_msg_class(rtype), name, self._on_reply, qos, raw=True
                )
        except LoggerError as err:
            raise NodeConfigError(str(err)) from err
        self._clock_ts = jazzy_typestore()
        self.get_logger().info(f"playing {self.bag}: {', '.join(self.play)}")

    def _full(self, name: str) -> str:
        return self.resolve_topic_name(name)

    def _on_reply(self, _data: bytes) -> None:
        self.replies += 1

    def _clock_bytes(self, ns: int) -> bytes:
        t = self._clock_ts.types
        sec, nsec = divmod(ns, 1_000_000_000)
        msg = t["rosgraph_msgs/msg/Clock"](
            clock=t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)
        )
        return bytes(self._clock_ts.serialize_cdr(msg, "rosgraph_msgs/msg/Clock"))

    def wait_for_subscribers(self) -> bool:
        pub = self.pubs.get(self.lock_topic)
        if pub is None or self.wait_subs == 0:
            time.sleep(0.5)
            return True
        end = time.monotonic() + self.startup_timeout
        while pub.get_subscription_count() < self.wait_subs:
            if time.monotonic() > end:
                return False
            rclpy.spin_once(self, timeout_sec=0.05)
        time.sleep(0.3)  # let the other topics match too
        return True

    def play_all(self) -> int:
        """Publish every selected message; returns the exit code."""
        from rosbags.highlevel import AnyReader

        if not self.wait_for_subscribers():
            self.get_logger().error(
                f"{self.lock_topic}: fewer than {self.wait_subs} subscribers after "
                f"{self.startup_timeout:g} s"
            )
            return 1
        count, missed, last_clock = 0, 0, -1
        start_wall, start_bag = time.monotonic(), None
        with AnyReader([self.bag], default_typestore=jazzy_typestore()) as reader:
            conns = [c for c in reader.connections if c.topic in self.types]
            for conn, stamp, raw in reader.messages(connections=conns):
                start_bag = stamp if start_bag is None else start_bag
                if self.rate > 0:
                    delay = start_wall + (stamp - start_bag) / 1e9 / self.rate - time.monotonic()
                    if delay > 0:
                        time.sleep(delay)
                if self.synth_clock and stamp > last_clock:
                    self.pubs[CLOCK].publish(self._clock_bytes(stamp))
                    last_clock = stamp
                expected = self.replies + 1
                self.pubs[conn.topic].publish(bytes(raw))
                count += 1
                if self.lockstep and conn.topic == self.lock_topic:
                    missed += not self._await_reply(expected)
        rclpy.spin_once(self, timeout_sec=0.2)
        self.get_logger().info(
            f"played {count} messages in {time.monotonic() - start_wall:.2f} s"
            f"{f', {missed} replies missed' if self.lockstep else ''}"
        )
        return 0

    def _await_reply(self, expected: int) -> bool:
        end = time.monotonic() + self.lock_timeout
        while self.replies < expected:
            if time.monotonic() > end:
                return False
            rclpy.spin_once(self, timeout_sec=0.01)
        return True


def _spin(node: Node) -> None:
    assert isinstance(node, BagPlayerNode)
    node.exit_code = node.play_all()  # type: ignore[attr-defined]


def main(args: list[str] | None = None) -> int:
    """Entry point: ``bag_player_node --ros-args -p bag:=PATH ...``."""
    return run_node(BagPlayerNode, args, spin=_spin)


if __name__ == "__main__":
    sys.exit(main())
