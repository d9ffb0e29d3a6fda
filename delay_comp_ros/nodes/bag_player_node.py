"""bag_player_node: publish a recorded bag on its topics with /clock, to drive nodes from it.

Parameters (all read-only): ``bag`` (folder), ``topics`` (names to play; empty: every topic of the
bag), ``exclude`` (names not to play), ``rate`` (playback speed against the bag's time stamps;
0: as fast as the lockstep reply allows), ``publish_clock`` (publish /clock from the bag time when
the bag has no /clock of its own), ``lockstep_reply`` ('name:pkg/msg/Type', e.g.
'cmd_vel:geometry_msgs/msg/Twist': after each message on ``lockstep_topic`` wait until one message
arrives there, at most ``lockstep_timeout`` s), ``wait_for_subscribers`` (subscribers of
``lockstep_topic`` to wait for before the first message, at most ``startup_timeout`` s),
``qos_depth``, ``summary_file`` (JSON state written at the end: ``done`` and the messages played).
Messages are published as recorded (CDR bytes). Remap with ``-r /odom:=/other``. The node exits
with code 0 after the last message.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from delay_comp_ros.conventions import CLOCK_TOPIC, NS, ODOM_TOPIC
from delay_comp_ros.nodes.logger_config import LoggerError, import_msg_class, parse_topic_entry
from delay_comp_ros.nodes.params import (
    STARTUP_TIMEOUT_PARAM,
    SUMMARY_FILE_PARAM,
    NodeConfigError,
    Param,
    declare_all,
)
from delay_comp_ros.nodes.spin import run_node
from delay_comp_ros.nodes.summary import write_summary
from delay_comp_ros.recording.messages import bag_topics
from delay_comp_ros.recording.storage import BagError, jazzy_typestore

#: the bag player's parameters
BAG_PLAYER_PARAMS = (
    Param("bag", "", "bag folder to play"),
    Param("topics", [""], "topics to play (empty: all of the bag)"),
    Param("exclude", [""], "topics not to play"),
    Param("rate", 1.0, "playback speed; 0: no pacing", float_range=(0.0, 1000.0)),
    Param("publish_clock", True, "publish /clock from bag time if the bag has none"),
    Param("lockstep_topic", f"/{ODOM_TOPIC}", "topic after whose messages the reply is awaited"),
    Param(
        "lockstep_reply",
        "",
        "'name:pkg/msg/Type' to await after each lockstep_topic message (empty: off)",
    ),
    Param("lockstep_timeout", 1.0, "s to wait for a reply", float_range=(0.001, 60.0)),
    Param(
        "wait_for_subscribers", 1, "subscribers of lockstep_topic to wait for", int_range=(0, 100)
    ),
    STARTUP_TIMEOUT_PARAM,
    Param("qos_depth", 1000, "publisher history depth", int_range=(1, 1000000)),
    SUMMARY_FILE_PARAM,
)


class BagPlayerNode(Node):
    """Publishes the messages of a bag in their recorded order and timing."""

    def __init__(self) -> None:
        super().__init__("bag_player_node")
        self.exit_code = 0
        self._configure(declare_all(self, BAG_PLAYER_PARAMS))

    def _configure(self, p: dict[str, Any]) -> None:
        self.summary_file = str(p["summary_file"])
        self.bag = Path(str(p["bag"]))
        if not str(p["bag"]):
            raise NodeConfigError("parameter 'bag': give the bag folder to play")
        try:
            found = bag_topics(self.bag)
        except BagError as err:
            raise NodeConfigError(f"parameter 'bag': {err}") from err
        wanted = [self._full(t) for t in p["topics"] if t]
        unknown = [t for t in wanted if t not in found]
        if unknown:
            msg = f"parameter 'topics': {unknown} not in the bag; it has {sorted(found)}"
            raise NodeConfigError(msg)
        excluded = {self._full(t) for t in p["exclude"] if t}
        self.play = [t for t in (wanted or sorted(found)) if t not in excluded]
        self.types = {t: found[t][0] for t in self.play}
        self.rate = float(p["rate"])
        self.lock_topic = self._full(str(p["lockstep_topic"]))
        self.lock_timeout = float(p["lockstep_timeout"])
        self.wait_subs = int(p["wait_for_subscribers"])
        self.startup_timeout = float(p["startup_timeout"])
        self.synth_clock = bool(p["publish_clock"]) and CLOCK_TOPIC not in self.play
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=int(p["qos_depth"]),
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.VOLATILE,
        )
        try:
            self.pubs = {
                t: self.create_publisher(import_msg_class(ty), t, qos)
                for t, ty in self.types.items()
            }
            if self.synth_clock:
                self.pubs[CLOCK_TOPIC] = self.create_publisher(
                    import_msg_class("rosgraph_msgs/msg/Clock"), CLOCK_TOPIC, qos
                )
            self.replies = 0
            reply = str(p["lockstep_reply"])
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
        sec, nsec = divmod(ns, NS)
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
                    self.pubs[CLOCK_TOPIC].publish(self._clock_bytes(stamp))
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
        write_summary(
            self.summary_file, {"node": self.get_name(), "state": "done", "messages": count}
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
    node.exit_code = node.play_all()


def main(args: list[str] | None = None) -> int:
    """Entry point: ``bag_player_node --ros-args -p bag:=PATH ...``."""
    return run_node(BagPlayerNode, args, spin=_spin)


if __name__ == "__main__":
    sys.exit(main())
