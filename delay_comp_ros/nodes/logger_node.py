"""logger_node: record the stack's topics as raw CDR into a rosbag2 bag with MCAP storage.

One bag folder per run, ``<output_dir>/<bag_name or UTC time stamp>``. Messages are stamped with
their reception time (rmw receive time, system clock), written through
:class:`delay_comp_ros.recording.writer.BagRecorder` and flushed to disk every ``flush_period``
seconds, so a killed logger leaves a bag readable up to the last flush after
``delay-comp bag recover PATH``. SIGINT and SIGTERM stop the node, take every message still queued,
and finalise the bag (MCAP summary + metadata.yaml). A write that fails is reported and ends the
node with exit code 1; a bag that cannot be created ends it with exit code 2.

The default ``topics`` are the stack's for the ``system`` parameter's m inputs (``prediction_1``
.. ``prediction_m``). With ``summary_file`` the node writes its state there (``recording``, with
the topics and their publisher counts, then ``stopped``, with the message counts and the bag).
"""

from __future__ import annotations

import signal
import sys
import time
from collections.abc import Callable
from typing import Any

import rclpy
from rclpy.callback_groups import CallbackGroup
from rclpy.exceptions import InvalidTopicNameException, ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from delay_comp_ros.nodes.logger_config import (
    EXIT_CONFIG,
    EXIT_WRITE,
    LoggerError,
    bag_path,
    check_free,
    import_msg_class,
    logger_params,
    make_qos,
    parse_topic_entry,
)
from delay_comp_ros.nodes.params import NodeConfigError, declare_all, declare_system
from delay_comp_ros.nodes.spin import SingleExecutor
from delay_comp_ros.nodes.summary import write_summary
from delay_comp_ros.recording.storage import BagError
from delay_comp_ros.recording.writer import BagRecorder


class _PolledGroup(CallbackGroup):
    """Keeps the recorded subscriptions out of the executor's wait set: they are polled."""

    def can_execute(self, entity: Any) -> bool:
        return False


def _never_called(_msg: Any) -> None:
    """Callback of a polled subscription (the executor never runs it)."""


class LoggerNode(Node):
    """Raw subscriptions to a list of topics, written into one MCAP bag."""

    def __init__(self) -> None:
        super().__init__("logger_node")
        try:
            system = declare_system(self)
            p = declare_all(self, logger_params(system.m))
        except (NodeConfigError, ParameterException, InvalidTopicNameException) as err:
            raise LoggerError(str(err), EXIT_CONFIG) from err
        self.summary_file = str(p["summary_file"])
        self.flush_period = float(p["flush_period"])
        self._pending = self._topics(p["topics"])
        self.topics = list(self._pending)
        self.qos = make_qos(int(p["qos_depth"]), str(p["reliability"]))
        self.path = bag_path(str(p["output_dir"]), str(p["bag_name"]))
        check_free(self.path.parent, float(p["min_free_mb"]))
        try:
            self.recorder = BagRecorder(self.path, fsync=bool(p["fsync"]))
            self.recorder.annotate("system", str(self.get_parameter("system").value))
        except BagError as err:
            raise LoggerError(f"parameter 'output_dir': {err}", EXIT_CONFIG) from err
        self.error: LoggerError | None = None
        self._subs: dict[str, Any] = {}
        self._polled = _PolledGroup()
        self._takers: list[tuple[Any, Any, Any]] = []
        self._matched: dict[str, int] = {}
        self.poll_period = float(p["poll_period"])
        self.discovery_period = float(p["discovery_period"])
        try:
            self.resolve()
        except LoggerError:
            self.recorder.close()
            raise
        self.get_logger().info(
            f"recording {len(self._pending) + len(self._subs)} topics to {self.path} "
            f"(flush every {self.flush_period:g} s)"
        )
        self._write_recording()

    def _write_recording(self) -> None:
        write_summary(
            self.summary_file,
            {
                "node": self.get_name(),
                "state": "recording",
                "topics": self.topics,
                "matched": {t: self._matched.get(t, 0) for t in self._subs},
            },
        )

    def _topics(self, entries: list[str]) -> dict[str, str | None]:
        """Resolved topic name -> configured type (None: discover); types checked at once."""
        out: dict[str, str | None] = {}
        for entry in entries:
            name, msgtype = parse_topic_entry(entry)
            try:
                full = self.resolve_topic_name(name)
            except Exception as err:  # rclpy raises RCLError for an invalid name
                msg = f"parameter 'topics': {name!r} is not a valid topic name ({err})"
                raise LoggerError(msg, EXIT_CONFIG) from err
            if msgtype is not None:
                try:
                    import_msg_class(msgtype)
                except LoggerError as err:
                    raise LoggerError(f"parameter 'topics': {err}", EXIT_CONFIG) from err
            out[full] = msgtype
        return out

    def resolve(self) -> None:
        """Subscribe to every pending topic whose type is configured or now visible in the graph."""
        if not self._pending:
            return
        graph = dict(self.get_topic_names_and_types()) if None in self._pending.values() else {}
        for topic, msgtype in list(self._pending.items()):
            if msgtype is None:
                types = graph.get(topic, [])
                if not types:
                    continue
                if len(types) > 1:
                    self.get_logger().warning(
                        f"{topic} has several types {types}; recording {types[0]}"
                    )
                msgtype = types[0]
                try:
                    self._subscribe(topic, msgtype)
                except LoggerError as err:  # a discovered type this node cannot record
                    self.get_logger().error(f"{topic} not recorded: {err}")
            else:
                self._subscribe(topic, msgtype)
            del self._pending[topic]

    def _subscribe(self, topic: str, msgtype: str) -> None:
        cls = import_msg_class(msgtype)
        try:
            conn = self.recorder.add_topic(topic, msgtype)
        except BagError as err:
            raise LoggerError(f"parameter 'topics': {err}", EXIT_CONFIG) from err
        sub = self.create_subscription(
            cls, topic, _never_called, self.qos, raw=True, callback_group=self._polled
        )
        self._subs[topic] = sub
        self._takers.append((sub.handle, cls, conn))
        self.get_logger().debug(f"subscribed {topic} [{msgtype}]")

    def report_matches(self) -> None:
        """Log each change of a recorded topic's publisher count (start-up tools wait for it);
        the summary file is rewritten on a change."""
        changed = False
        for topic, sub in self._subs.items():
            count = sub.get_publisher_count()
            if count != self._matched.get(topic, 0):
                self._matched[topic] = count
                changed = True
                self.get_logger().info(f"{topic}: {count} publisher(s)")
        if changed:
            self._write_recording()

    def poll(self) -> None:
        """Take and write every message queued on every topic (receive time from rmw)."""
        write = self.recorder.write
        for handle, cls, conn in self._takers:
            while (taken := handle.take_message(cls, True)) is not None:
                write(conn, taken[1]["received_timestamp"], taken[0])

    def guarded(self, func: Callable[..., Any], *args: Any) -> None:
        """Call func(*args) unless an error is recorded; a BagError is recorded (exit 1)."""
        if self.error is not None:
            return
        try:
            func(*args)
        except BagError as err:
            self.error = LoggerError(str(err), EXIT_WRITE)

    def flush(self) -> None:
        """Flush the bag to disk (guarded)."""
        n = self.recorder.flushed
        self.guarded(self.recorder.flush)
        if self.recorder.flushed != n:
            self.get_logger().debug(f"flushed {self.recorder.flushed} messages")

    def finish(self) -> None:
        """Close the bag (summary + metadata.yaml)."""
        self.recorder.close()
        counts = ", ".join(f"{t}={c}" for t, c in self.recorder.counts.items())
        self.get_logger().info(
            f"bag closed: {self.path} ({self.recorder.written} messages: {counts})"
        )


class _Stop:
    """SIGINT / SIGTERM set a flag that the polling loop sees within one poll period."""

    def __init__(self) -> None:
        self.signum = 0
        signal.signal(signal.SIGINT, self._set)
        signal.signal(signal.SIGTERM, self._set)

    def _set(self, signum: int, _frame: Any) -> None:
        self.signum = signum


def run(node: LoggerNode, executor: SingleThreadedExecutor, stop: _Stop) -> None:
    """Poll the subscriptions every ``poll_period`` until a signal; flush and discover on time.

    The loop sleeps between polls (a signal interrupts the sleep), and spins the executor without
    waiting ten times a second for the parameter services: a message costs one take, not a wake-up.
    """
    now = time.monotonic()
    next_flush, next_graph, next_spin = now + node.flush_period, now, now
    while rclpy.ok() and not stop.signum and node.error is None:
        node.guarded(node.poll)
        now = time.monotonic()
        if now >= next_flush:
            node.flush()
            next_flush = max(next_flush + node.flush_period, now)
        if now >= next_graph:
            node.resolve()
            node.report_matches()
            next_graph = now + node.discovery_period
        if now >= next_spin:
            executor.spin_once(timeout_sec=0.0)
            next_spin = now + 0.1
        time.sleep(max(0.0, node.poll_period - (time.monotonic() - now)))


def _drain(node: LoggerNode, quiet_s: float = 0.5, limit_s: float = 5.0) -> None:
    """Take what is still queued until nothing arrives for ``quiet_s`` (at most ``limit_s``)."""
    end = time.monotonic() + limit_s
    last, since = node.recorder.written, time.monotonic()
    while time.monotonic() < end and time.monotonic() - since < quiet_s and node.error is None:
        node.guarded(node.poll)
        if node.recorder.written != last:
            last, since = node.recorder.written, time.monotonic()
        time.sleep(0.01)


def main(args: list[str] | None = None) -> int:
    """Entry point: ``logger_node [--ros-args ...]``; returns the exit code."""
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = _Stop()
    node: LoggerNode | None = None
    code = 0
    try:
        node = LoggerNode()
        executor = SingleExecutor()
        executor.add_node(node)
        run(node, executor, stop)
        if node.error is None:
            _drain(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except LoggerError as err:
        print(f"logger_node: error: {err}", file=sys.stderr)
        code = err.code
    if node is not None:
        code = _finish(node) or code
        node.destroy_node()
    rclpy.try_shutdown()
    return code


def _finish(node: LoggerNode) -> int:
    err = node.error
    try:
        node.finish()
    except BagError as exc:
        err = err or LoggerError(str(exc), EXIT_WRITE)
    write_summary(
        node.summary_file,
        {
            "node": node.get_name(),
            "state": "stopped",
            "messages": dict(node.recorder.counts),
            "bag": str(node.path),
        },
    )
    if err is not None:
        print(f"logger_node: error: {err} (output_dir {node.path.parent})", file=sys.stderr)
        return err.code
    return 0


if __name__ == "__main__":
    sys.exit(main())
