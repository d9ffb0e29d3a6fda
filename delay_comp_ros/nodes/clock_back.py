"""A /clock that goes back before the last odometry (a simulation reset): the node restarts."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from rclpy.clock import JumpThreshold, TimeJump
from rclpy.duration import Duration
from rclpy.node import Node


def on_clock_back(
    node: Node, last_ns: Callable[[], int | None], restart: Callable[[int], None]
) -> Any:
    """Trigger odom with sim time: when /clock goes back before the last odometry (``last_ns``),
    ``restart(now_ns)`` (the history restarts, odometry on the new clock is taken again); the
    jump callback's handle (keep it: the callback lives as long as the handle)."""

    def jumped(jump: TimeJump) -> None:
        now_ns = int(node.get_clock().now().nanoseconds)
        last = last_ns()
        if jump.delta.nanoseconds < 0 and last is not None and now_ns < last:
            restart(now_ns)

    return node.get_clock().create_jump_callback(
        JumpThreshold(min_forward=None, min_backward=Duration(nanoseconds=-1)),
        post_callback=jumped,
    )
