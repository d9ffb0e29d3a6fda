"""Spinning and exit: the Jazzy main() pattern and the nodes' fast subscription loop."""

from __future__ import annotations

import gc
import signal
import sys
import time
from collections.abc import Callable, Iterable
from types import FrameType
from typing import Any

import rclpy
from rclpy.duration import Duration
from rclpy.exceptions import InvalidHandle
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.signals import SignalHandlerOptions
from rclpy.subscription import Subscription

from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.nodes.params import declare, describe

try:
    from rclpy.impl.implementation_singleton import rclpy_implementation as _impl

    _RCLError: type[Exception] = _impl.RCLError
except (ImportError, AttributeError):  # another rclpy: nothing extra to catch
    _RCLError = ExternalShutdownException
from delay_comp_ros.nodes.validation import check_ros_args

EXIT_OK, EXIT_RUNTIME, EXIT_CONFIG = 0, 1, 2
#: s between the executor's runs for a node's timers and services beside its hot loop: one run
#: builds the wait set of every entity in Python (about 0.3-0.7 ms of CPU here)
SERVICE_PERIOD_S = 0.05
#: s between the executor's runs beside a bare wait set that serves the node's timers,
#: subscriptions and services itself (``SubscriptionWaiter``): for the rest (QoS events)
BESIDE_FALLBACK_S = 0.5
#: parameter ``executor``: which rclpy executor serves a node's timers, services and other
#: subscriptions beside its hot loop (bench/executors.py; docs/benchmarks.md)
EXECUTOR_PARAM = "executor"
EXECUTORS = ("single", "events")
#: s a predictor waits at exit for its readers to acknowledge what it published (run_node)
DRAIN_S = 5.0


class SingleExecutor(SingleThreadedExecutor):
    """rclpy's SingleThreadedExecutor, whose ``__del__`` also survives an ``__init__`` cut short
    (a SIGINT between a node's "ready" and its spin): rclpy's reads ``_sigint_gc``, which its
    ``__init__`` sets last, and prints a traceback where it is missing."""

    _sigint_gc = None


def make_executor(name: str) -> Executor:
    """The executor of that name: ``events`` (rclpy.experimental.EventsExecutor) or ``single``
    (SingleThreadedExecutor); ``events`` falls back to ``single`` where rclpy lacks it."""
    if name == "events":
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError:  # another rclpy: the single-threaded one
            return SingleExecutor()
        return EventsExecutor()
    return SingleExecutor()


def node_executor(node: Node) -> Executor:
    """The executor the node's ``executor`` parameter names (declared here if the node has not
    declared it), with the node added."""
    if node.has_parameter(EXECUTOR_PARAM):
        name = str(node.get_parameter(EXECUTOR_PARAM).value)
    else:
        text = "executor of the timers, services and other subscriptions beside the hot loop"
        name = str(declare(node, EXECUTOR_PARAM, EXECUTORS[0], describe(text, choices=EXECUTORS)))
    executor = make_executor(name)
    executor.add_node(node)
    return executor


def bare_wait(executor: Executor) -> bool:
    """Whether a node's hot subscription is waited on in a bare wait set beside this executor
    (``single``); with ``events`` the executor delivers its messages to the callbacks too."""
    return isinstance(executor, SingleThreadedExecutor)


class SubscriptionWaiter:
    """Waits for one subscription with a bare rcl wait set and takes its messages directly.

    The per-step path of the nodes uses this beside a SingleThreadedExecutor (parameter
    ``executor: single``), whose spin_once builds a wait set of every entity of the node in
    Python on each call (about 0.3 ms here). The bare wait set also holds the node's other
    subscriptions (/clock with sim time, goals, paths) and its services; ``service()`` (call it
    after each ``take``) hands those subscriptions' messages to their callbacks and calls the
    node's timers that are due itself, and runs the executor only when a service has a request,
    or every BESIDE_FALLBACK_S for whatever else the node holds (QoS events, entities made
    later). SIGINT wakes the wait (the rclpy signal guard condition). Beside the
    EventsExecutor (``executor: events``) there is no bare wait set: ``take`` runs the
    executor, which hands every message to the subscription's callback.
    """

    def __init__(self, node: Node, sub: Subscription, executor: Executor) -> None:
        self.node, self.sub, self.executor = node, sub, executor
        self._next_service = 0.0
        self._executor_due = False  # a service had a request
        self._gc: Any = None
        self._ws: Any = None
        self._timers: list[Any] = []
        self._beside: dict[int, Subscription] = {}  # the other subscriptions, by pointer
        self._ready: list[Subscription] = []  # those with a message at the last wait
        self._services: list[Any] = []
        if not bare_wait(executor):  # executor events: every message through its callback
            return
        try:  # rclpy's own wait_for_message builds its wait set the same way
            from rclpy.signals import SignalHandlerGuardCondition

            self._gc = SignalHandlerGuardCondition(context=node.context)
            self._refresh()
        except (ImportError, AttributeError, TypeError):  # another rclpy: use the executor
            self._ws = None

    def _refresh(self) -> None:
        """The wait set for the hot subscription, the node's other subscriptions and its
        services, and the timers to call (the node's entities as they are now)."""
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

        node = self.node
        self._timers = list(node.timers)
        self._beside = {s.handle.pointer: s for s in node.subscriptions if s is not self.sub}
        self._services = [s.handle for s in node.services]
        if self._ws is not None:
            self._ws.clear_entities()
            self._ws.destroy_when_not_in_use()
        subs, services = 1 + len(self._beside), len(self._services)
        self._ws = _rclpy.WaitSet(subs, 1, 0, 0, services, 0, node.context.handle)

    def take(self, timeout_s: float) -> Any | None:
        """The next message, or None after timeout_s (or on a signal / shutdown). Without the
        bare wait set, the executor runs the subscription's callback and None is returned."""
        ws = self._ws
        if ws is None:
            self.executor.spin_once(timeout_sec=max(timeout_s, 0.0))
            return None
        info = self.sub.handle.take_message(self.sub.msg_type, self.sub.raw)
        if info is not None or timeout_s <= 0.0:  # one queued already, or not to wait for one
            return None if info is None else info[0]
        ws.clear_entities()
        ws.add_subscription(self.sub.handle)
        for beside in self._beside.values():
            ws.add_subscription(beside.handle)
        for handle in self._services:
            ws.add_service(handle)
        ws.add_guard_condition(self._gc.handle)
        ws.wait(max(int(timeout_s * 1e9), 0))
        ready = ws.get_ready_entities("subscription")
        self._ready = [self._beside[p] for p in ready if p in self._beside]
        if self._services and ws.get_ready_entities("service"):
            self._executor_due = True
        if self.sub.handle.pointer in ready:
            info = self.sub.handle.take_message(self.sub.msg_type, self.sub.raw)
            if info is not None:
                return info[0]
        return None

    def service(self, period_s: float = SERVICE_PERIOD_S) -> None:
        """Beside the bare wait set: the other subscriptions' messages to their callbacks,
        the timers that are due called, and the executor run once if a service had a request
        or BESIDE_FALLBACK_S has passed. Without it: the executor run once if period_s has
        passed since the last."""
        now = time.monotonic()
        if self._ws is None:
            if now >= self._next_service:
                self._next_service = now + period_s
                self.executor.spin_once(timeout_sec=0.0)
            return
        for sub in self._ready:
            self._deliver(sub)
        self._ready = []
        for timer in self._timers:
            try:
                with timer.handle:
                    if not timer.handle.is_timer_ready():
                        continue
                    timer.handle.call_timer()
            except InvalidHandle:  # destroyed since: the list anew at the next fallback
                self._next_service = now
                continue
            timer.callback()
        if self._executor_due or now >= self._next_service:
            if now >= self._next_service:  # the fallback: and the node's entities anew
                self._next_service = now + BESIDE_FALLBACK_S
                self._refresh()
            self._executor_due = False
            self.executor.spin_once(timeout_sec=0.0)

    @staticmethod
    def _deliver(sub: Subscription) -> None:
        """Take one message of a beside subscription and hand it to its callback (as the
        executor does: with its MessageInfo where the callback takes one)."""
        try:
            with sub.handle:
                info = sub.handle.take_message(sub.msg_type, sub.raw)
        except InvalidHandle:  # destroyed since
            return
        if info is None:
            return
        if sub._callback_type is Subscription.CallbackType.MessageOnly:  # noqa: SLF001
            sub.callback(info[0])
        else:
            sub.callback(*info)

    def destroy(self) -> None:
        """Release the wait set and the guard condition (before the node and its context)."""
        if self._ws is not None:
            self._ws.clear_entities()
            self._ws.destroy_when_not_in_use()
        if self._gc is not None:
            self._gc.destroy()


def spin_waiting(
    node: Node,
    sub: Subscription,
    handle: Callable[[Any], None],
    until: Callable[[], bool] = lambda: False,
    latest: Callable[[], bool] = lambda: False,
    dropped: Callable[[int], None] = lambda n: None,
) -> None:
    """Spin a node whose hot path is one subscription: messages go to ``handle``.

    While ``latest()`` holds, the messages waiting behind the one taken are taken too and only
    the newest is handled; ``dropped(n)`` is told how many were passed over (``executor:
    single``; with ``events`` the executor hands every message to the subscription's callback).
    """
    executor = node_executor(node)
    waiter = SubscriptionWaiter(node, sub, executor)
    try:
        while node.context.ok() and not until():
            msg = waiter.take(0.01)
            if msg is not None and latest():
                skipped = 0
                while (newer := waiter.take(0.0)) is not None:
                    msg, skipped = newer, skipped + 1
                if skipped:
                    dropped(skipped)
            if msg is not None:
                handle(msg)
            waiter.service()
    finally:
        waiter.destroy()
        executor.remove_node(node)
        executor.shutdown()


def wait_acked(node: Node, publishers: Iterable[Publisher], seconds: float) -> bool:
    """Wait, at most ``seconds`` in all, until every reliable reader (a lagging logger too) has
    acknowledged every sample of these publishers: a node that exits earlier loses them. A
    reader that died without leaving (SIGKILL) never answers: hence the bound (warned)."""
    end = time.monotonic() + seconds
    for pub in publishers:
        left = max(0.0, end - time.monotonic())
        if not pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))):
            node.get_logger().warning(
                f"{pub.topic_name}: not every sample acknowledged within {seconds:g} s at the end"
            )
            return False
    return True


def interrupt(signum: int, frame: FrameType | None) -> None:
    """SIGTERM as Ctrl-C: the spin loop ends with KeyboardInterrupt, the context still up."""
    del signum, frame
    raise KeyboardInterrupt


def freeze_startup() -> None:
    """Move everything built so far (imports, compiled kernels, networks: about 10^5 objects)
    out of the garbage collector's reach: a full collection over them takes about 50 ms, three
    ticks of a 50 Hz loop, and none of them is garbage."""
    gc.collect()
    gc.freeze()


def run_node(
    make: Callable[[], Node],
    args: list[str] | None = None,
    spin: Callable[[Node], None] | None = None,
    drain_s: float = 0.0,
) -> int:
    """The Jazzy main() pattern: init, build, spin, clean shutdown on Ctrl-C / SIGTERM.

    ``spin`` defaults to rclpy.spin (a SingleThreadedExecutor). A
    NodeConfigError (or a core ConfigError) prints one line and returns exit code 2. The node's
    ``exit_code`` attribute, if any, is returned otherwise. ``drain_s`` > 0 (a spin that wakes
    at least every few ms): SIGINT / SIGTERM end the spin with the context still up, and the
    node waits up to ``drain_s`` for its readers to acknowledge what it published
    (``wait_acked``) before it is destroyed, so that a lagging logger loses nothing.
    """
    args = sys.argv if args is None else args
    if reason := check_ros_args(args):
        print(f"error: {reason}", file=sys.stderr, flush=True)
        return EXIT_CONFIG
    if drain_s > 0.0:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.signal(signal.SIGTERM, interrupt)
    else:
        rclpy.init(args=args)
    node: Node | None = None
    code = EXIT_OK
    try:
        node = make()
        freeze_startup()
        (spin or rclpy.spin)(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except _RCLError:  # a wait set made just as SIGINT / SIGTERM shut the context down
        if rclpy.ok():
            raise
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr, flush=True)
        code = EXIT_CONFIG
    finally:
        if node is not None:
            code = code or int(getattr(node, "exit_code", EXIT_OK))
            if drain_s > 0.0 and node.context.ok():
                wait_acked(node, list(node.publishers), drain_s)
            node.destroy_node()
        rclpy.try_shutdown()
    return code
