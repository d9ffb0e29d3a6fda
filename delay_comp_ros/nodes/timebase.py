"""The predictor's control timer (trigger ``timer``): a step every dt on the node's clock.

With ``use_sim_time`` the clock is /clock itself, read from the node's own subscription in the
same wait set as the odometry: each /clock message whose time enters a new step fires that step
once, after every odometry message already received has been taken. In lockstep (the simulator
publishes a step's odometry before its /clock and waits for its command) this fires exactly
once per dt of /clock, deterministically. Without sim time the clock is the node's ROS clock
(system time) and the steps fall due every dt of it. A clock that goes back is reported.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from rclpy.node import Node
from rclpy.subscription import Subscription

from delay_comp_ros.nodes.spin import SERVICE_PERIOD_S, bare_wait, node_executor


@dataclass
class ControlClock:
    """Step indices k = floor(now / dt) from clock readings; each step fires once."""

    dt_ns: int
    last_ns: int | None = None
    last_k: int | None = None

    def read(self, now_ns: int) -> tuple[int | None, bool]:
        """(the step to fire at this reading, or None; whether the clock went back)."""
        jumped = self.last_ns is not None and now_ns < self.last_ns
        if jumped:
            self.last_k = None
        self.last_ns = now_ns
        if now_ns < 0:
            return None, jumped
        k = now_ns // self.dt_ns
        if self.last_k is not None and k <= self.last_k:
            return None, jumped
        self.last_k = k
        return k, jumped

    def next_due_ns(self) -> int:
        """The clock time at which the next step falls due."""
        return 0 if self.last_k is None else (self.last_k + 1) * self.dt_ns


class TimerWaiter:
    """Waits on the odometry and (with sim time) the /clock subscription in one bare wait set,
    and hands their messages over odometry first (as ``SubscriptionWaiter`` does for one)."""

    def __init__(self, node: Node, subs: list[Subscription]) -> None:
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        from rclpy.signals import SignalHandlerGuardCondition

        self.subs = subs
        self._gc = SignalHandlerGuardCondition(context=node.context)
        self._ws = _rclpy.WaitSet(len(subs), 1, 0, 0, 0, 0, node.context.handle)

    def wait(self, timeout_s: float) -> None:
        """Block until a message or a signal arrives, or timeout_s passes."""
        ws = self._ws
        ws.clear_entities()
        for sub in self.subs:
            ws.add_subscription(sub.handle)
        ws.add_guard_condition(self._gc.handle)
        ws.wait(max(int(timeout_s * 1e9), 0))

    @staticmethod
    def take(sub: Subscription) -> Any | None:
        """One message of ``sub`` if one is waiting."""
        info = sub.handle.take_message(sub.msg_type, sub.raw)
        return None if info is None else info[0]

    def destroy(self) -> None:
        """Release the wait set and the guard condition (before the node and its context)."""
        self._ws.clear_entities()
        self._ws.destroy_when_not_in_use()
        self._gc.destroy()


def spin_timer(
    node: Node,
    odom_sub: Subscription,
    on_odom: Callable[[Any], None],
    clock_sub: Subscription | None,
    on_clock: Callable[[Any], None],
    on_wall: Callable[[], None],
    wall_due_s: Callable[[], float],
) -> None:
    """Spin the timer-triggered predictor: odometry messages to ``on_odom``; with sim time each
    /clock message to ``on_clock`` (after the odometry received so far); without, ``on_wall``
    whenever ``wall_due_s()`` (seconds to the next step) reaches zero. Timers and parameter
    services are served in between."""
    executor = node_executor(node)
    subs = [odom_sub] + ([clock_sub] if clock_sub is not None else [])
    waiter: TimerWaiter | None = None
    try:  # executor events, or another rclpy: the subscriptions' callbacks (the same
        waiter = TimerWaiter(node, subs) if bare_wait(executor) else None  # handlers)
    except (ImportError, AttributeError, TypeError):
        waiter = None
    next_service = 0.0

    def drain_odom(w: TimerWaiter) -> None:
        while (msg := w.take(odom_sub)) is not None:
            on_odom(msg)

    try:
        while node.context.ok():
            timeout = 0.01 if clock_sub is not None else min(max(wall_due_s(), 0.0), 0.01)
            if waiter is None:
                executor.spin_once(timeout_sec=timeout)
            else:
                waiter.wait(timeout)
                drain_odom(waiter)
                while clock_sub is not None and (msg := waiter.take(clock_sub)) is not None:
                    drain_odom(waiter)
                    on_clock(msg)
            if clock_sub is None and wall_due_s() <= 0.0:
                on_wall()
            now = time.monotonic()
            if waiter is not None and now >= next_service:
                next_service = now + SERVICE_PERIOD_S
                executor.spin_once(timeout_sec=0.0)
    finally:
        if waiter is not None:
            waiter.destroy()
        executor.remove_node(node)
        executor.shutdown()
