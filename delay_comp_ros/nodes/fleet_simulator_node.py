"""fleet_simulator_node: one process simulating many robots, each behind its own delay queues.

Parameter ``robots`` names the robots' namespaces. Each robot is a simulator_node of its own in
its namespace (``/<robot>/simulator_node``: its parameters from that section of the parameter
file; its plant, queues, seed, counters and summary), subscribing ``/<robot>/cmd_vel`` and
publishing ``/<robot>/odom`` and ``/<robot>/applied_cmd`` as simulator_node does (applied_cmd
and /diagnostics only while a subscription is matched); only the first robot publishes
``/clock``. Every robot runs in the same mode at the same dt:

* ``lockstep``: every robot publishes X_k; the fleet waits until each has the command of step
  k (or the longest ``lockstep_timeout`` passed: a miss for those without, their hold policy),
  then steps them all. A silent robot slows the fleet's wall clock, never another's commands.
* ``realtime``: one wall-clock tick every dt steps every robot, each with its latest command
  (or its stamp queue), each tick starting one robot further down the list (no robot's
  odometry always goes out last); late and missed ticks are counted per robot.

The fleet exits with code 0 once every robot has reached its T. Reference: docs/nodes.md,
section Fleet.
"""

from __future__ import annotations

import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TwistStamped
from rclpy.node import Node

from delay_comp_ros.conventions import APPLIED_TOPIC, DIAGNOSTICS_TOPIC
from delay_comp_ros.nodes.fleet import (
    FleetWaiter,
    InNamespace,
    SideEntities,
    robot_namespaces,
    serve_sides,
)
from delay_comp_ros.nodes.listened import listened_publisher
from delay_comp_ros.nodes.params import (
    STARTUP_TIMEOUT_PARAM,
    SUMMARY_FILE_PARAM,
    NodeConfigError,
    declare_all,
)
from delay_comp_ros.nodes.simulator_episode import ACKED_TIMEOUT_S, LINGER_S, Episode
from delay_comp_ros.nodes.simulator_node import SimulatorNode
from delay_comp_ros.nodes.spin import EXIT_RUNTIME, SERVICE_PERIOD_S, node_executor, run_node
from delay_comp_ros.nodes.summary import write_summary


class RobotSimulator(SimulatorNode, InNamespace):
    """One robot's simulator_node inside the fleet process, in the robot's namespace."""

    def __init__(self, namespace: str, clock: bool) -> None:
        self.fleet_namespace = "/" + namespace
        SimulatorNode.__init__(self)
        self.publish_clock = self.publish_clock and clock
        qos = self.applied_pub.qos_profile  # applied_cmd, diagnostics: only when subscribed
        self.destroy_publisher(self.applied_pub)
        self.applied_pub = listened_publisher(self, TwistStamped, APPLIED_TOPIC, qos)
        self.destroy_publisher(self.diag_pub)
        self.diag_pub = listened_publisher(self, DiagnosticArray, DIAGNOSTICS_TOPIC, 10)


class FleetSimulatorNode(Node):
    """The robots' plants in one process, stepped together."""

    def __init__(self) -> None:
        super().__init__("fleet_simulator_node")
        self.exit_code = 0
        names = robot_namespaces(self)
        values = declare_all(self, (SUMMARY_FILE_PARAM, STARTUP_TIMEOUT_PARAM))
        self.summary_file = str(values["summary_file"])
        self.startup_timeout = float(values["startup_timeout"])
        self.robots = [RobotSimulator(name, i == 0) for i, name in enumerate(names)]
        modes = {r.mode for r in self.robots}
        steps = {r.delays.dt for r in self.robots}
        if len(modes) > 1 or len(steps) > 1:
            raise NodeConfigError(
                f"parameter 'robots': modes {sorted(modes)} and dt {sorted(steps)} not accepted; "
                "give every robot the same mode and dt"
            )
        self.mode, self.dt = modes.pop(), steps.pop()
        self.sides = [SideEntities(r, r.cmd_sub) for r in self.robots]
        self.passes = 0
        self._next_service = 0.0
        self.get_logger().info(
            f"fleet_simulator_node: {len(self.robots)} robots, {self.mode}, dt={self.dt:g} s"
        )

    def figures(self, state: str, **data: Any) -> dict[str, Any]:
        """The fleet's summary: its robots and state."""
        robots = [r.get_namespace() for r in self.robots]
        return {"node": self.get_name(), "state": state, "robots": robots, **data}

    # -- the episode ----------------------------------------------------------------------------
    def run(self) -> None:
        """Wait for every robot's peers, run the episode, report, linger."""
        waiter = FleetWaiter(self, [r.cmd_sub for r in self.robots])
        self.service_executor = node_executor(self)
        try:
            if not self.wait_for_peers():
                self.exit_code = EXIT_RUNTIME
                return
            for robot in self.robots:
                robot.write_summary("ready")
            write_summary(self.summary_file, self.figures("ready"))
            start = time.monotonic()
            for robot in self.robots:
                robot.publish_state()
            if self.mode == "lockstep":
                self.lockstep(waiter)
            else:
                self.realtime(waiter)
            self.finish(time.monotonic() - start)
        finally:
            waiter.destroy()
            self.service_executor.remove_node(self)
            self.service_executor.shutdown()

    def wait_for_peers(self) -> bool:
        """Until every robot's odom subscribers and cmd_vel publisher are there (False after
        startup_timeout), then a short linger."""
        deadline = time.monotonic() + self.startup_timeout
        while not all(r.peers_ready() for r in self.robots):
            if time.monotonic() > deadline:
                missing = [r.get_namespace() for r in self.robots if not r.peers_ready()]
                self.get_logger().error(
                    f"startup: no predictor or odometry subscribers for {missing} after "
                    f"{self.startup_timeout:g} s; giving up"
                )
                return False
            self.linger(0.02)
        self.linger(0.2)
        return True

    def linger(self, seconds: float) -> None:
        """Serve the robots' timers and side subscriptions for ``seconds`` of wall time."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.service(force=True)
            time.sleep(min(0.01, max(end - time.monotonic(), 0.0)))

    def service(self, force: bool = False) -> None:
        """The robots' timers and the fleet's parameters, every SERVICE_PERIOD_S."""
        now = time.monotonic()
        if force or now >= self._next_service:
            self._next_service = now + SERVICE_PERIOD_S
            serve_sides(self.sides, self.passes)
            self.passes += 1
            self.service_executor.spin_once(timeout_sec=0.0)

    def finish(self, wall: float) -> None:
        """Every robot's summary (``done``) and diagnostics, the linger, the acknowledgements."""
        for robot in self.robots:
            if self.mode == "realtime":
                robot.counters["missed_ticks"] = robot.missed_ticks
        episodes = [Episode(robot) for robot in self.robots]
        for episode in episodes:
            episode.report(wall)
            episode.node.publish_diagnostics()
        self.linger(LINGER_S)
        end = time.monotonic() + ACKED_TIMEOUT_S
        for episode in episodes:
            episode.wait_acked(max(end - time.monotonic(), 0.0))
            episode.executor.remove_node(episode.node)
            episode.executor.shutdown()
        steps = sum(r.plant.k for r in self.robots)
        write_summary(
            self.summary_file,
            self.figures("done", wall_s=wall, steps=steps, cpu_s=time.process_time()),
        )

    # -- loops ----------------------------------------------------------------------------------
    def take(self, waiter: FleetWaiter, ready: list[int], lockstep: bool) -> None:
        """The waiting commands of the robots ``ready`` to their plants; in lockstep those after
        the command of this step are stale (dropped and counted)."""
        for i in ready:
            robot = self.robots[i]
            while (msg := waiter.take_at(i)) is not None:
                if lockstep and robot.cmd_ready:
                    robot.counters["stale"] += 1
                elif not robot.done:
                    robot.on_cmd(msg)

    def lockstep(self, waiter: FleetWaiter) -> None:
        """Step every robot once each has the command of its step (or a miss)."""
        while self.context.ok():
            active = [r for r in self.robots if not r.done]
            if not active:
                return
            deadline = time.monotonic() + max(r.lockstep_timeout for r in active)
            while True:
                self.take(waiter, waiter.ready(0.0), True)
                waiting = [r for r in active if not r.cmd_ready]
                remaining = deadline - time.monotonic()
                if not waiting or remaining <= 0.0:
                    break
                self.take(waiter, waiter.ready(min(remaining, 0.01), self.awaited([])), True)
                self.service()
            for robot in waiting:
                robot.counters["misses"] += 1
                robot.get_logger().warn(
                    f"lockstep: no command for step {robot.plant.k} in time; {robot.hold_policy}",
                    throttle_duration_sec=1.0,
                )
            self.take(waiter, waiter.ready(0.0), True)
            for robot in active:
                robot.advance(robot.cmd_ready)

    def awaited(self, linked: list[RobotSimulator]) -> list[int] | None:
        """The robots whose commands are waited on before the next step: those without a
        command for it (a later one is taken just before the step, at the same plant step);
        all while a link holds commands back (their arrival times count)."""
        if linked:
            return None
        return [i for i, r in enumerate(self.robots) if not (r.cmd_ready or r.done)]

    def realtime(self, waiter: FleetWaiter) -> None:
        """One wall-clock tick every dt for every robot; commands taken between ticks."""
        due = min(robot.start_ticks() for robot in self.robots) + self.dt
        linked = [r for r in self.robots if r.link_active]
        ticks = 0
        while self.context.ok():
            active = [r for r in self.robots if not r.done]
            if not active:
                return
            now = time.monotonic()
            for robot in linked:
                robot.release_link(now)
            if now < due:
                wake = min(due - now, 0.001 if linked else 0.01)
                self.take(waiter, waiter.ready(wake, self.awaited(linked)), False)
                self.service()
                continue
            self.take(waiter, waiter.ready(0.0), False)  # what has arrived, before the tick
            first = ticks % len(active)  # each tick starts one robot further: no robot last
            for robot in active[first:] + active[:first]:
                robot.realtime_tick(now - due)
            ticks += 1
            due += self.dt
            if now - due > 1.0:
                for robot in active:
                    robot.count_missed(int((now - due) / self.dt))
                due = now + self.dt

    def destroy_node(self) -> None:
        """The robots' nodes first, then the fleet's."""
        for robot in self.robots:
            robot.destroy_node()
        super().destroy_node()


def spin(node: Node) -> None:
    """Run the fleet's episode, then return (the node exits)."""
    assert isinstance(node, FleetSimulatorNode)
    node.run()


def main(args: list[str] | None = None) -> int:
    return run_node(FleetSimulatorNode, args, spin)


if __name__ == "__main__":
    raise SystemExit(main())
