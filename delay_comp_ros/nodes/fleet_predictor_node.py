"""fleet_predictor_node: one process serving the predictors of many robots, batched.

Parameter ``robots`` names the robots' namespaces. Each robot is a predictor_node of its own in
its namespace (``/<robot>/predictor_node``: its parameters from that section of the parameter
file; its delays, controller, goal or reference, odometry gate, watchdog, status rows and
``PredictorFeedback``), subscribing ``/<robot>/odom`` and publishing ``/<robot>/cmd_vel``,
``/<robot>/prediction_i`` and ``/<robot>/predictor/status`` as predictor_node does.

All robots' odometry is waited on in one bare wait set. On each wake every robot with a message
waiting is due; the exact cascades and commands of all due robots (core ``FleetBatch``: one
compiled call) are computed first, then each robot's own control step runs and takes its
command from the batch (core ``FleetMember``: same step, state and history window, else it
computes its own). A robot's rejected odometry, silence (its watchdog's zero command) or
divergence stay its own. Trigger ``odom`` only; parameters are set at start-up (no live
changes). Reference: docs/nodes.md, section Fleet.
"""

from __future__ import annotations

import sys
import time
from typing import Any

from rclpy.node import Node

from delay_comp_ros.core.fleet import FleetBatch, FleetMember, batchable
from delay_comp_ros.core.predictors import ExactPredictor
from delay_comp_ros.core.types import step_of_ns
from delay_comp_ros.nodes.convert import OdomSample
from delay_comp_ros.nodes.fleet import (
    FleetWaiter,
    InNamespace,
    SideEntities,
    robot_namespaces,
    serve_sides,
)
from delay_comp_ros.nodes.odom_gate import odom_of
from delay_comp_ros.nodes.params import (
    DIAGNOSTICS_PERIOD_PARAM,
    SUMMARY_FILE_PARAM,
    NodeConfigError,
    declare_all,
)
from delay_comp_ros.nodes.predictor_node import PredictorNode
from delay_comp_ros.nodes.spin import DRAIN_S, SERVICE_PERIOD_S, node_executor, run_node
from delay_comp_ros.nodes.summary import write_summary


class RobotPredictor(PredictorNode, InNamespace):
    """One robot's predictor_node inside the fleet process, in the robot's namespace."""

    def __init__(self, namespace: str) -> None:
        self.fleet_namespace = "/" + namespace
        PredictorNode.__init__(self)
        if self.timer_mode:
            raise NodeConfigError(
                f"parameter 'trigger': 'timer' not accepted for {namespace} by the fleet "
                "predictor; give odom"
            )
        predictor = self.fb.predictor
        if isinstance(predictor, ExactPredictor) and batchable(predictor):
            self.fb.predictor = FleetMember(predictor)
            self.fb.predictor.warmup()

    @property
    def member(self) -> FleetMember | None:
        """The robot's predictor in the batch, if the batch computes its steps."""
        predictor = self.fb.predictor
        return predictor if isinstance(predictor, FleetMember) else None


class FleetPredictorNode(Node):
    """The robots' predictors in one process; their due steps batched on each wake."""

    def __init__(self) -> None:
        super().__init__("fleet_predictor_node")
        self.exit_code = 0
        names = robot_namespaces(self)
        values = declare_all(self, (SUMMARY_FILE_PARAM, DIAGNOSTICS_PERIOD_PARAM))
        self.summary_file = str(values["summary_file"])
        self.robots: list[RobotPredictor] = []
        for name in names:
            self.robots.append(RobotPredictor(name))
        self.sides = [SideEntities(r, r.odom_sub) for r in self.robots]
        self.passes = 0
        self.batch = FleetBatch()
        self.ticks = self.batched = 0
        write_summary(self.summary_file, self.figures("ready"))
        self.get_logger().info(
            f"fleet_predictor_node ready: {len(self.robots)} robots, "
            f"{sum(r.member is not None for r in self.robots)} in the batch"
        )

    def figures(self, state: str) -> dict[str, Any]:
        """The fleet's summary: robots, wakes with a step, steps computed in the batch."""
        return {
            "node": self.get_name(),
            "state": state,
            "robots": [r.get_namespace() for r in self.robots],
            "batched_robots": [r.get_namespace() for r in self.robots if r.member is not None],
            "ticks": self.ticks,
            "batched_steps": self.batched,
            "taken": {r.get_namespace(): r.member.taken for r in self.robots if r.member},
        }

    def offer(self, robot: RobotPredictor, odom: OdomSample) -> None:
        """Put the robot in this wake's batch if its odometry will be a control step."""
        member = robot.member
        if member is None:
            return
        if robot.gate.fault(odom, robot.tail.last_k) is not None:
            return  # its step rejects it (counted there)
        k = step_of_ns(odom.stamp_ns, robot.dt_ns)
        x = robot.gate.state(odom)
        robot.references.plan(x, odom.stamp_ns * 1e-9)  # before the batch reads its reference
        self.batch.add(member, x, k, robot.fb.history)

    def tick(self, waiter: FleetWaiter, ready: list[int]) -> None:
        """One message of each robot with one (``ready``): the batch, then each robot's step."""
        due = []
        for i in ready:
            robot = self.robots[i]
            msg = waiter.take_at(i)
            if msg is None:
                continue
            if robot.odom_backlog == "latest":
                skipped = 0
                while (newer := waiter.take_at(i)) is not None:
                    msg, skipped = newer, skipped + 1
                robot.counters["odom_dropped"] += skipped
            odom = odom_of(msg)  # parsed once: for the batch and the robot's step
            self.offer(robot, odom)
            due.append((robot, odom))
        if not due:
            return
        self.ticks += 1
        self.batched += self.batch.run()
        for robot, odom in due:
            robot.odom_step(odom, time.perf_counter())

    def serve(self) -> None:
        """Wait for any robot's odometry; serve the robots' timers and the fleet's own
        parameters every SERVICE_PERIOD_S."""
        executor = node_executor(self)
        waiter = FleetWaiter(self, [r.odom_sub for r in self.robots])
        next_service = 0.0
        try:
            while self.context.ok():
                # one wait a wake (a wait costs O(robots)): what arrived during a tick is ready
                # at once on the next wait, a robot's next step in the next tick
                ready = waiter.ready(0.01)
                if ready:
                    self.tick(waiter, ready)
                now = time.monotonic()
                if now >= next_service:
                    next_service = now + SERVICE_PERIOD_S
                    serve_sides(self.sides, self.passes)
                    self.passes += 1
                    executor.spin_once(timeout_sec=0.0)
        finally:
            waiter.destroy()
            executor.remove_node(self)
            executor.shutdown()
            self.report()

    def report(self) -> None:
        """Every robot's summary and line, then the fleet's."""
        for robot in self.robots:
            robot.report()
        write_summary(self.summary_file, {**self.figures("stopped"), "cpu_s": time.process_time()})
        print(
            f"fleet_predictor_node stopped: {len(self.robots)} robots, {self.ticks} wakes with "
            f"a step, {self.batched} steps batched, cpu {time.process_time():.3f} s",
            file=sys.stderr,
            flush=True,
        )

    def destroy_node(self) -> None:
        """The robots' nodes first, then the fleet's."""
        for robot in self.robots:
            robot.destroy_node()
        super().destroy_node()


def spin(node: Node) -> None:
    """Run the fleet until shutdown (``FleetPredictorNode.serve``)."""
    assert isinstance(node, FleetPredictorNode)
    node.serve()


def main(args: list[str] | None = None) -> int:
    return run_node(FleetPredictorNode, args, spin, drain_s=DRAIN_S)


if __name__ == "__main__":
    raise SystemExit(main())
