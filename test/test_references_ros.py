"""Goals and references over ROS: lockstep equals the offline loop; bad goals and paths."""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import Child

from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import simulate
from delay_comp_ros.recording.messages import odom_states, read_bag_topics

pytestmark = pytest.mark.ros
DELAY_COMP = [sys.executable, "-m", "delay_comp_ros.cli"]
DT = 0.01  # 10 ms steps keep the episodes short; the point is the reference, not dt


def lockstep(spawn: Callable[..., Child], tmp_path: Path, *args: str) -> tuple[dict, Path]:
    out = tmp_path / "summary.json"
    child = spawn(
        [
            *DELAY_COMP,
            "run",
            "--json",
            str(out),
            "--T",
            "2",
            "--bag-dir",
            str(tmp_path / "bags"),
            "--param",
            f"predictor_node:dt:={DT}",
            "--param",
            f"simulator_node:dt:={DT}",
            "--param",
            "predictor_node:odom_timeout:=5.0",
            *args,
        ],
        name="run",
    )
    assert child.wait(180) == 0, child.tail(60)
    summary = json.loads(out.read_text())
    return summary, Path(summary["bag"])


@pytest.mark.parametrize(
    ("args", "scenario"),
    [
        (("--goal", "1.5,-0.5,2.0", "--x0", "0,0,0"), {"goal": (1.5, -0.5, 2.0), "x0": (0, 0, 0)}),
        (
            (
                "--goal",
                "1.5,-0.5,2.0",
                "--x0",
                "0,0,0",
                "--param",
                "predictor_node:goal_law:=approach",
            ),
            {"goal": (1.5, -0.5, 2.0), "x0": (0, 0, 0), "goal_law": "approach"},
        ),
        (
            ("--reference", "figure8,1,0.5", "--x0", f"0,0,{math.pi / 4!r}"),
            {"reference": "figure8,1,0.5", "x0": (0.0, 0.0, math.pi / 4)},
        ),
    ],
    ids=["goal", "approach", "figure8"],
)
def test_lockstep_goal_and_figure_eight_equal_the_offline_loop(
    spawn: Callable[..., Child], tmp_path: Path, args: tuple[str, ...], scenario: dict
) -> None:
    summary, bag = lockstep(spawn, tmp_path, *args)
    offline = simulate(Scenario(T=2.0, dt=DT, **scenario))
    data = read_bag_topics(bag, ["odom", "predictor/status", "predictor/reference"])
    xs = odom_states(data["odom"])
    assert summary["steps"] == offline.u.shape[0] == 200
    assert xs.shape == offline.x.shape
    assert np.abs(xs - offline.x).max() <= 1e-9  # every step
    assert max(summary["max_prediction_error"]) <= 1e-9
    followed = data["predictor/reference"]
    assert len(followed) == 1
    first = followed[0].poses[0].pose.position
    if "goal_law" in scenario:  # the path planned at step 0 from X_0, as offline
        planned = Scenario(**scenario).make_reference()
        assert len(followed[0].poses) == int(planned.data[0]) > 100  # type: ignore[union-attr]
        last = followed[0].poses[-1].pose.position
        assert (first.x, first.y, last.x, last.y) == (0.0, 0.0, 1.5, -0.5)
    elif "goal" in scenario:
        assert len(followed[0].poses) == 1 and (first.x, first.y) == (1.5, -0.5)
    else:
        assert len(followed[0].poses) > 100 and abs(first.x) < 1e-12


@dataclass
class Probed:
    """A predictor node with the probe's publishers of goals, paths and odometry."""

    child: Child
    goal_pub: Any
    path_pub: Any
    odom_pub: Any
    cmds: list


def start_predictor(
    spawn: Callable[..., Child], node_cmd: Callable[..., list[str]], ros_probe: Any, *params: str
) -> Probed:
    """predictor_node at dt 10 ms with ``params``, and the probe matched to it."""
    from geometry_msgs.msg import PoseStamped, Twist
    from nav_msgs.msg import Odometry
    from nav_msgs.msg import Path as PathMsg

    args = ["--ros-args"]
    for param in ("dt:=0.01", "odom_timeout:=600.0", *params):
        args += ["-p", param]
    child = spawn(node_cmd("predictor_node", *args), name="predictor")
    child.wait_for(r"predictor_node ready", 90)
    node = ros_probe.node
    probed = Probed(
        child,
        node.create_publisher(PoseStamped, "goal_pose", 10),
        node.create_publisher(PathMsg, "reference_path", 10),
        node.create_publisher(Odometry, "odom", 10),
        ros_probe.collect(Twist, "cmd_vel"),
    )
    assert ros_probe.spin_until(
        lambda: probed.goal_pub.get_subscription_count()
        and probed.odom_pub.get_subscription_count(),
        30,
    )
    return probed


def odom_msg(k: int, x: float = 0.0, y: float = 0.0, yaw: float = 0.0) -> Any:
    """Odometry of step k (dt 10 ms) at rest at the pose (x, y, yaw)."""
    from nav_msgs.msg import Odometry

    msg = Odometry()
    msg.header.frame_id, msg.child_frame_id = "odom", "base_link"
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * 10_000_000, 10**9)
    msg.pose.pose.position.x, msg.pose.pose.position.y = x, y
    msg.pose.pose.orientation.z, msg.pose.pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
    return msg


def goal_msg(frame: str, x: float, y: float) -> Any:
    """A goal pose with heading 0."""
    from geometry_msgs.msg import PoseStamped

    msg = PoseStamped()
    msg.header.frame_id = frame
    msg.pose.position.x, msg.pose.position.y = x, y
    msg.pose.orientation.w = 1.0
    return msg


def test_bad_goals_and_paths_are_rejected_naming_the_reason(
    spawn: Callable[..., Child], node_cmd: Callable[..., list[str]], ros_probe
) -> None:
    from nav_msgs.msg import Path as PathMsg

    probed = start_predictor(spawn, node_cmd, ros_probe, "goal:=1.0,0.0,0.0")
    child, goal_pub, path_pub, cmds = probed.child, probed.goal_pub, probed.path_pub, probed.cmds
    sent = [500]  # the node's time is now 5 s (and up to 5.5 s)

    def three_commands() -> bool:
        """Odometry every 0.2 s until three commands came back: a sample sent before the
        node's side of the match is complete is lost (under load that can take a while)."""
        if sent[0] < 550:
            probed.odom_pub.publish(odom_msg(sent[0]))
            sent[0] += 1
        ros_probe.spin(0.2)
        return len(cmds) >= 3

    assert ros_probe.spin_until(three_commands, 30)

    def path(stamps: list[float]) -> PathMsg:
        msg = PathMsg()
        msg.header.frame_id = "odom"
        for j, t in enumerate(stamps):
            p = goal_msg("odom", float(j), 0.0)
            p.header.stamp.sec, p.header.stamp.nanosec = divmod(int(t * 1e9), 10**9)
            msg.poses.append(p)
        return msg

    cases = [
        (
            lambda: goal_pub.publish(goal_msg("map", 1.0, 1.0)),
            r"goal_pose: frame 'map' not accepted",
        ),
        (lambda: goal_pub.publish(goal_msg("odom", math.nan, 1.0)), r"goal_pose: .*give finite"),
        (
            lambda: goal_pub.publish(goal_msg("odom", math.inf, 1.0)),
            r"goal_pose: \(inf.*give finite",
        ),
        (lambda: path_pub.publish(path([])), r"reference_path: empty"),
        (lambda: path_pub.publish(path([6.0, 8.0, 7.0])), r"reference_path: stamps go backwards"),
        (lambda: path_pub.publish(path([1.0, 2.0])), r"reference_path: ends at 2 s, before now"),
    ]
    for send, pattern in cases:
        send()
        child.wait_for(pattern + r".*; keeping goal \(1, 0, 0\)", 30)
    for k in range(503, 506):  # still driving to the first goal, commands finite
        probed.odom_pub.publish(odom_msg(k))
        ros_probe.spin(0.2)
    assert ros_probe.spin_until(lambda: len(cmds) >= 6, 30)
    assert all(math.isfinite(c.angular.z) and math.isfinite(c.linear.x) for c in cmds)
    assert all(c.linear.x > 0.0 for c in cmds)  # towards (1, 0, 0) from the origin, heading 0
    goal_pub.publish(goal_msg("odom", -2.0, 0.0))
    child.wait_for(r"goal accepted: following goal \(-2, 0, 0\)", 30)
    assert child.stop(20) == 0, child.tail()
    assert "Traceback" not in child.output()


def test_a_goal_under_approach_is_planned_from_the_next_steps_pose(
    spawn: Callable[..., Child], node_cmd: Callable[..., list[str]], ros_probe
) -> None:
    """goal_law approach: a goal message is planned at the next control step, from that
    step's measured pose, starting when its commands act (t_k + D_2)."""
    from nav_msgs.msg import Path as PathMsg
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    params = ("goal_law:=approach", "without_goal:=hold")
    probed = start_predictor(spawn, node_cmd, ros_probe, *params)
    child, cmds = probed.child, probed.cmds
    latched = QoSProfile(
        depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
    )
    followed: list = []
    ros_probe.node.create_subscription(PathMsg, "predictor/reference", followed.append, latched)
    for k in range(500, 503):  # at rest at (1, 2), heading 0.5 rad
        probed.odom_pub.publish(odom_msg(k, 1.0, 2.0, 0.5))
        ros_probe.spin(0.2)
    assert ros_probe.spin_until(lambda: len(cmds) >= 3, 30)
    assert all(c.linear.x == 0.0 and c.angular.z == 0.0 for c in cmds)  # without_goal: hold
    probed.goal_pub.publish(goal_msg("odom", 3.0, 2.0))
    ros_probe.spin(0.5)
    assert not followed  # nothing planned before a control step
    probed.odom_pub.publish(odom_msg(503, 1.0, 2.0, 0.5))
    child.wait_for(r"goal accepted: following approach to \(3, 2, 0\)", 30)
    assert ros_probe.spin_until(lambda: len(followed) >= 1, 30)
    poses = followed[-1].poses
    first, last = poses[0], poses[-1]
    assert (first.pose.position.x, first.pose.position.y) == (1.0, 2.0)  # the step's pose
    stamp = first.header.stamp.sec + first.header.stamp.nanosec * 1e-9
    assert stamp == pytest.approx(5.03 + 0.6, abs=1e-9)  # when the step's commands act
    assert (last.pose.position.x, last.pose.position.y) == pytest.approx((3.0, 2.0), abs=1e-12)
    for k in range(504, 520):
        probed.odom_pub.publish(odom_msg(k, 1.0, 2.0, 0.5))
        ros_probe.spin(0.05)
    assert ros_probe.spin_until(lambda: len(cmds) >= 20, 30)
    assert all(math.isfinite(c.angular.z) and math.isfinite(c.linear.x) for c in cmds)
    assert child.stop(20) == 0, child.tail()
    assert "Traceback" not in child.output()
