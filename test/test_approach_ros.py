"""Goal law ``approach`` in predictor_node: a goal message is planned at the next control step,
from that step's measured pose, starting when its commands act."""

from __future__ import annotations

import math
from collections.abc import Callable

import pytest
from conftest import Child

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def test_a_goal_message_is_planned_from_the_next_steps_pose(
    spawn: Callable[..., Child], node_cmd: Callable[..., list[str]], ros_probe
) -> None:
    from geometry_msgs.msg import PoseStamped, Twist
    from nav_msgs.msg import Odometry
    from nav_msgs.msg import Path as PathMsg
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    child = spawn(
        node_cmd(
            "predictor_node",
            "--ros-args",
            "-p",
            "goal_law:=approach",
            "-p",
            "without_goal:=hold",
            "-p",
            "dt:=0.01",
            "-p",
            "odom_timeout:=600.0",
        ),
        name="predictor",
    )
    child.wait_for(r"predictor_node ready", 90)
    node = ros_probe.node
    goal_pub = node.create_publisher(PoseStamped, "goal_pose", 10)
    odom_pub = node.create_publisher(Odometry, "odom", 10)
    cmds = ros_probe.collect(Twist, "cmd_vel")
    latched = QoSProfile(
        depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
    )
    followed: list = []
    node.create_subscription(PathMsg, "predictor/reference", followed.append, latched)
    assert ros_probe.spin_until(
        lambda: goal_pub.get_subscription_count() and odom_pub.get_subscription_count(), 30
    )

    def odom(k: int) -> None:  # at rest at (1, 2), heading 0.5 rad
        msg = Odometry()
        msg.header.frame_id, msg.child_frame_id = "odom", "base_link"
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * 10_000_000, 10**9)
        msg.pose.pose.position.x, msg.pose.pose.position.y = 1.0, 2.0
        msg.pose.pose.orientation.z, msg.pose.pose.orientation.w = math.sin(0.25), math.cos(0.25)
        odom_pub.publish(msg)

    for k in range(500, 503):
        odom(k)
        ros_probe.spin(0.2)
    assert ros_probe.spin_until(lambda: len(cmds) >= 3, 30)
    assert all(c.linear.x == 0.0 and c.angular.z == 0.0 for c in cmds)  # without_goal: hold
    goal = PoseStamped()
    goal.header.frame_id = "odom"
    goal.pose.position.x, goal.pose.position.y = 3.0, 2.0
    goal.pose.orientation.w = 1.0
    goal_pub.publish(goal)
    ros_probe.spin(0.5)
    assert not followed  # nothing planned before a control step
    odom(503)
    child.wait_for(r"goal accepted: following approach to \(3, 2, 0\)", 30)
    assert ros_probe.spin_until(lambda: len(followed) >= 1, 30)
    poses = followed[-1].poses
    first, last = poses[0], poses[-1]
    assert (first.pose.position.x, first.pose.position.y) == (1.0, 2.0)  # the step's pose
    stamp = first.header.stamp.sec + first.header.stamp.nanosec * 1e-9
    assert stamp == pytest.approx(5.03 + 0.6, abs=1e-9)  # when the step's commands act
    assert (last.pose.position.x, last.pose.position.y) == pytest.approx((3.0, 2.0), abs=1e-12)
    for k in range(504, 520):  # the robot stays at rest: the path starts from it
        odom(k)
        ros_probe.spin(0.05)
    assert ros_probe.spin_until(lambda: len(cmds) >= 20, 30)
    assert all(math.isfinite(c.angular.z) and math.isfinite(c.linear.x) for c in cmds)
    assert child.stop(20) == 0, child.tail()
    assert "Traceback" not in child.output()
