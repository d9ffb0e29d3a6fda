"""The predictor node's goals and references: ``goal_pose`` and ``reference_path``, validated.

The node's controller is the unicycle's ``GuidedController`` (core/controllers.py); this module
turns messages and parameters into its reference. A message that is rejected leaves the
reference as it was, with one log line naming the reason; an accepted one acts from the next
control step. Without any: ``without_goal`` (``origin``: the paper's regulation to the origin,
the default; ``hold``: zero commands). Reference: docs/goals.md.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from delay_comp_ros.conventions import (
    FOLLOWED_TOPIC,
    GOAL_TOPIC,
    NS,
    REFERENCE_PATH_TOPIC,
    quaternion_yaw,
    yaw_quaternion,
)
from delay_comp_ros.core import references as refs
from delay_comp_ros.core.approach import ApproachSettings, approach_path
from delay_comp_ros.core.controllers import GOAL_LAWS, WITHOUT_REFERENCE, Controller
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.registry import make_guided
from delay_comp_ros.core.systems import System
from delay_comp_ros.core.types import FloatArray
from delay_comp_ros.nodes.params import Param

COUNTERS = ("goal_accepted", "goal_rejected", "path_accepted", "path_rejected")
#: a periodic reference is published as one lap sampled at this rate (its last pose closes the lap)
FOLLOWED_RATE = 10.0


def reference_params() -> list[Param]:
    """The parameters of goals and references (read at start)."""
    return [
        Param("goal_law", "polar", "law that drives to a goal pose", choices=tuple(GOAL_LAWS)),
        Param(
            "without_goal",
            "origin",
            "without goal or reference: origin (the paper's regulation to the origin) or hold",
            choices=tuple(WITHOUT_REFERENCE),
        ),
        Param("goal", "", "goal pose x,y,theta from the start (empty: none)"),
        Param(
            "reference",
            "",
            "built-in reference from the start: figure8[,size[,speed]] or "
            "circle[,radius[,speed]] (empty: none)",
        ),
        Param("reference_start", 0.0, "time (s) a built-in reference starts", float_range=(0, 1e9)),
        Param(
            "path_speed",
            0.0,
            "m/s to time reference_path's poses from its arrival (0: the poses' stamps)",
            float_range=(0.0, 100.0),
        ),
        Param(
            "approach_speed", 0.25, "goal_law approach: cruise speed, m/s", float_range=(0.01, 10)
        ),
        Param(
            "approach_accel",
            0.3,
            "goal_law approach: acceleration and braking, m/s^2",
            float_range=(0.01, 20),
        ),
        Param(
            "approach_final_speed",
            0.1,
            "goal_law approach: speed on the straight run into the goal, m/s (0: approach_speed)",
            float_range=(0.0, 10),
        ),
        Param(
            "approach_lead",
            1.5,
            "goal_law approach: straight run into the goal, m (at most the distance)",
            float_range=(0.01, 100),
        ),
    ]


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def goal_of(msg: PoseStamped, frame: str) -> refs.Reference:
    """The goal a PoseStamped gives, or ConfigError naming what is wrong with it."""
    if msg.header.frame_id != frame:
        raise ConfigError(
            f"goal_pose: frame {msg.header.frame_id!r} not accepted; give the odometry frame "
            f"{frame!r} (no transform is applied)"
        )
    p, q = msg.pose.position, msg.pose.orientation
    if not _finite(p.x, p.y, p.z, q.x, q.y, q.z, q.w):
        raise ConfigError(
            f"goal_pose: ({p.x}, {p.y}) orientation ({q.x}, {q.y}, {q.z}, {q.w}) not accepted; "
            "give finite numbers"
        )
    if q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w < 1e-12:
        raise ConfigError("goal_pose: zero orientation quaternion not accepted; give a rotation")
    return refs.goal(p.x, p.y, quaternion_yaw(q.x, q.y, q.z, q.w))


def path_of(msg: Path, frame: str, now: float, speed: float) -> refs.Reference:
    """The timed reference a Path gives (stamps, or timed by ``speed`` from ``now``)."""
    if msg.header.frame_id != frame:
        raise ConfigError(
            f"reference_path: frame {msg.header.frame_id!r} not accepted; give the odometry "
            f"frame {frame!r}"
        )
    poses = list(msg.poses)
    if not poses:
        raise ConfigError("reference_path: empty; give at least 2 poses")
    for j, pose in enumerate(poses):
        if pose.header.frame_id not in ("", frame):
            raise ConfigError(
                f"reference_path: pose {j} in frame {pose.header.frame_id!r} not accepted; "
                f"give {frame!r}"
            )
    xs = [pose.pose.position.x for pose in poses]
    ys = [pose.pose.position.y for pose in poses]
    o = [pose.pose.orientation for pose in poses]
    th = [quaternion_yaw(q.x, q.y, q.z, q.w) for q in o]
    if not _finite(*xs, *ys, *th):
        raise ConfigError("reference_path: a pose that is not finite; give finite numbers")
    try:
        if speed > 0.0:
            timed = refs.timed_by_speed(xs, ys, speed, now)
            return refs.sampled_path(timed, xs, ys, th, now=now)
        ts = [pose.header.stamp.sec + pose.header.stamp.nanosec / NS for pose in poses]
        return refs.sampled_path(ts, xs, ys, th, now=now)
    except ConfigError as err:
        raise ConfigError(f"reference_{err}") from None


class NodeReferences:
    """The node's side of goals and references: parameters, subscriptions, the controller."""

    def __init__(
        self,
        node: Node,
        values: dict[str, Any],
        system: System,
        name: str,
        gains: dict[str, float] | None = None,
    ) -> None:
        self.node = node
        self.enabled = system.name == "unicycle" and name in ("pomet", "guided")
        self.path_speed = float(values["path_speed"])
        self.approach = ApproachSettings(
            float(values["approach_speed"]),
            float(values["approach_accel"]),
            float(values["approach_lead"]),
            final_speed=float(values["approach_final_speed"]),
        )
        #: goal_law approach: the goal to plan a path into at the next control step, and the
        #: time from a step to the first effect of its commands (the largest delay)
        self.due: tuple[float, float, float] | None = None
        self.lead_s = 0.0
        self.counters = dict.fromkeys(COUNTERS, 0)
        self.controller: Controller | None = None
        if not self.enabled:
            if values["reference"] or values["goal"]:
                raise ConfigError(
                    f"reference: not accepted with system {system.name!r}, controller "
                    f"{name!r}; give the unicycle with controller pomet or guided"
                )
            return
        built = None
        if values["goal"] and values["reference"]:
            raise ConfigError("goal: given with a reference; give one of goal and reference")
        if values["goal"]:
            try:
                xyt = [float(v) for v in str(values["goal"]).split(",")]
            except ValueError:
                xyt = []
            if len(xyt) != 3:
                raise ConfigError(f"goal: {values['goal']!r} not accepted; give x,y,theta")
            built = refs.goal(*xyt)
        if values["reference"]:
            built = refs.parse_reference(str(values["reference"]))
            start = float(values["reference_start"])
            if built.kind in (refs.KIND_CIRCLE, refs.KIND_FIGURE8) and start:
                data = list(built.data)
                data[4] = start
                built = refs.Reference(built.kind, tuple(data), built.label)
        law, without = str(values["goal_law"]), str(values["without_goal"])
        self.law = law
        if law == "approach" and built is not None and built.is_goal:
            self.due = (built.data[0], built.data[1], built.data[2])
        self.guided = make_guided(name, system, built, law, without, gains)
        self.controller = self.guided

    def plan(self, x: FloatArray, t: float) -> None:
        """At a control step at time t from state x: the path into a goal that waits for one
        (goal_law approach), starting when this step's commands first act."""
        if self.due is None:
            return
        goal, self.due = self.due, None
        try:
            self._accept("goal", approach_path(x, goal, t + self.lead_s, self.approach))
        except ConfigError as err:
            self._reject("goal", err)

    @property
    def label(self) -> str:
        """What the controller follows now."""
        if not self.enabled:
            return "none (controller without references)"
        ref = self.guided.reference
        return ref.label if ref is not None else f"none ({self.guided.without})"

    def make_io(self, frame: Callable[[], str], now: Callable[[], float]) -> None:
        """Subscribe to goal_pose and reference_path; ``frame()`` is the odometry frame, ``now()``
        the control time in s."""
        self._frame, self._now = frame, now
        self._followed: Path | None = None
        if self.enabled:
            self._build()
        self.pending = self._followed is not None and self.due is None  # approach: once planned
        latched = QoSProfile(
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        self.followed_pub = self.node.create_publisher(Path, FOLLOWED_TOPIC, latched)
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.goal_sub = self.node.create_subscription(PoseStamped, GOAL_TOPIC, self._on_goal, qos)
        self.path_sub = self.node.create_subscription(
            Path, REFERENCE_PATH_TOPIC, self._on_path, qos
        )

    def _reject(self, kind: str, err: Exception) -> None:
        self.counters[f"{kind}_rejected"] += 1
        self.node.get_logger().warn(f"{err}; keeping {self.label}")

    def publish(self) -> None:
        """The goal or reference followed, on predictor/reference (built when it was accepted)."""
        self.pending = False
        if self._followed is not None:
            self.followed_pub.publish(self._followed)

    def _build(self) -> None:
        """The message of the reference followed: a goal as one pose, a path as its poses, a
        circle or figure-eight as one lap (the last pose, at t0 + lap, equals the first)."""
        ref = self.guided.reference
        self._followed = None
        if ref is None:
            return
        if ref.is_goal:
            times = np.zeros(1)
        elif ref.kind in refs.SAMPLED_KINDS:
            n = int(ref.data[0])
            times = np.asarray(ref.data[1 : 1 + n], dtype=np.float64)
        else:
            lap = refs.lap_time(ref)
            count = max(int(math.ceil(lap * FOLLOWED_RATE)), 8)
            times = ref.data[4] + np.linspace(0.0, lap, count + 1)
        samples = ref.at(times)
        msg = Path()
        msg.header.frame_id = self._frame()
        for t, r in zip(times.tolist(), samples.tolist(), strict=True):
            pose = PoseStamped()
            pose.header.frame_id = msg.header.frame_id
            ns = int(round(max(t, 0.0) * NS))
            pose.header.stamp.sec, pose.header.stamp.nanosec = divmod(ns, NS)
            pose.pose.position.x, pose.pose.position.y = r[0], r[1]
            pose.pose.orientation.z, pose.pose.orientation.w = yaw_quaternion(r[2])
            msg.poses.append(pose)
        self._followed = msg

    def _accept(self, kind: str, ref: refs.Reference) -> None:
        self.guided.set_reference(ref)
        self._build()
        self.publish()
        self.counters[f"{kind}_accepted"] += 1
        self.node.get_logger().info(f"{kind} accepted: following {ref.label}")

    def _on_goal(self, msg: PoseStamped) -> None:
        if not self.enabled:
            self._reject("goal", ConfigError("goal_pose: not accepted by this controller"))
            return
        try:
            goal = goal_of(msg, self._frame())
        except ConfigError as err:
            self._reject("goal", err)
            return
        if self.law == "approach":  # planned from the state of the next control step
            self.due = (goal.data[0], goal.data[1], goal.data[2])
            return
        self._accept("goal", goal)

    def _on_path(self, msg: Path) -> None:
        if not self.enabled:
            self._reject("path", ConfigError("reference_path: not accepted by this controller"))
            return
        try:
            self._accept("path", path_of(msg, self._frame(), float(self._now()), self.path_speed))
        except ConfigError as err:
            self._reject("path", err)
