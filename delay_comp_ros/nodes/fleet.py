"""What the fleet nodes share: one robot's node in its namespace inside a fleet process, its
timers and side subscriptions served without an executor, the list of robot namespaces.

A fleet process holds one node per robot (the single-robot node's class, in the robot's
namespace, its parameters from the parameter file's section ``/<robot>/<node name>``) beside
the fleet node, which takes the robots' hot messages from one bare wait set. The robot nodes
are on no executor: ``SideEntities`` runs their due timers and their other subscriptions'
messages. They start no parameter or type-description services (the parameters are set at
start-up only) and do not use sim time.
"""

from __future__ import annotations

import re
from typing import Any

from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.subscription import Subscription

from delay_comp_ros.nodes.params import NodeConfigError, Param, declare_all
from delay_comp_ros.nodes.timebase import TimerWaiter

#: the fleet nodes' list of robots
ROBOTS_PARAM = Param(
    "robots", ["robot1"], "the robots' namespaces, each with its own parameter file section"
)
_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]*")


class InNamespace(Node):
    """A node built in ``fleet_namespace`` (set before ``__init__``): no parameter services, no
    type-description service, no sim time (a robot's node inside a fleet process)."""

    fleet_namespace = ""

    def __init__(self, node_name: str, **kwargs: Any) -> None:
        overrides = [
            Parameter("use_sim_time", value=False),
            Parameter("start_type_description_service", value=False),
        ]
        super().__init__(
            node_name,
            namespace=self.fleet_namespace,
            parameter_overrides=overrides,
            start_parameter_services=False,
            **kwargs,
        )


def robot_namespaces(node: Node) -> list[str]:
    """The ``robots`` parameter, checked: names (letters, digits, _), each once."""
    robots = [str(r).strip("/") for r in declare_all(node, (ROBOTS_PARAM,))["robots"]]
    bad = [r for r in robots if not _NAME.fullmatch(r)]
    if bad or not robots or len(set(robots)) != len(robots):
        raise NodeConfigError(
            f"parameter 'robots': {robots} not accepted; give distinct namespace names "
            "(a letter, then letters, digits or _), at least one"
        )
    return robots


class FleetWaiter(TimerWaiter):
    """One bare wait set over every robot's hot subscription: ``ready`` says which have
    messages, so a wake takes only theirs (not a pass over all N robots per message)."""

    def __init__(self, node: Node, subs: list[Subscription]) -> None:
        super().__init__(node, subs)
        self._index = {sub.handle.pointer: i for i, sub in enumerate(subs)}
        self._handles = [sub.handle for sub in subs]

    def ready(self, timeout_s: float, among: list[int] | None = None) -> list[int]:
        """Block until a message or a signal arrives, or timeout_s passes; the indexes of the
        subscriptions with messages, in order. With ``among``, only those subscriptions are
        waited on (a wait costs O(subscriptions waited on)); the others' messages wait."""
        ws = self._ws
        ws.clear_entities()
        for i in range(len(self._handles)) if among is None else among:
            ws.add_subscription(self._handles[i])
        ws.add_guard_condition(self._gc.handle)
        ws.wait(max(int(timeout_s * 1e9), 0))
        found = ws.get_ready_entities("subscription")
        return sorted(self._index[p] for p in found if p in self._index)

    def take_at(self, i: int) -> Any | None:
        """One message of subscription i if one is waiting."""
        return self.take(self.subs[i])


#: timers of longer periods (diagnostics) are slow: run in the robot's own service slot
FAST_TIMER_S = 0.1
#: service passes over which the robots' slow timers are spread (one slot a pass)
SLOTS = 20


class SideEntities:
    """A node's timers and its subscriptions other than ``hot``, served without an executor:
    ``serve`` runs the due timers and hands the waiting messages to their callbacks. Timers
    slower than FAST_TIMER_S (diagnostics, summary files) run only when ``slow`` is given, so
    that a fleet spreads them over its passes instead of running every robot's at once."""

    def __init__(self, node: Node, hot: Subscription | None) -> None:
        timers = list(node.timers)
        self.fast = [t for t in timers if t.timer_period_ns <= FAST_TIMER_S * 1e9]
        self.slow = [t for t in timers if t.timer_period_ns > FAST_TIMER_S * 1e9]
        self.subs = [sub for sub in node.subscriptions if sub is not hot]

    def serve(self, slow: bool = True) -> None:
        """What an executor would do for them now (the slow timers only if ``slow``)."""
        for timer in self.fast + self.slow if slow else self.fast:
            left = timer.time_until_next_call()
            if left is not None and left <= 0 and not timer.is_canceled():
                timer.reset()
                timer.callback()
        for sub in self.subs:
            while (info := sub.handle.take_message(sub.msg_type, sub.raw)) is not None:
                sub.callback(info[0])


def serve_sides(sides: list[SideEntities], passes: int) -> None:
    """One service pass over a fleet's robots: every robot's fast timers and subscriptions,
    the slow timers of the robots in this pass's slot (robot i in slot i mod SLOTS)."""
    slot = passes % SLOTS
    for i, side in enumerate(sides):
        side.serve(i % SLOTS == slot)
