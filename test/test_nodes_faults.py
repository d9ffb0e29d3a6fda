"""Fault behaviour of the nodes (real processes): bad odometry, timeouts, limits, bad commands."""

from __future__ import annotations

import ast
import math
from collections.abc import Callable

import numpy as np
import pytest
from conftest import Child, RosProbe
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from std_msgs.msg import Float64MultiArray

from delay_comp_ros.conventions import FLAG_GAP, FLAG_LIMITED, FLAG_RESUMED
from delay_comp_ros.nodes.convert import fill_odometry, make_odometry, set_stamp

pytestmark = pytest.mark.ros
DT_NS = 1_000_000


def odom(k: int, x: tuple[float, float, float], frame: str = "odom") -> Odometry:
    msg = make_odometry(frame, "base_link")
    fill_odometry(msg, k * DT_NS, np.array(x))
    return msg


def test_predictor_rejects_bad_odometry_times_out_and_resumes(
    spawn: Callable[..., Child], node_cmd: Callable[..., list[str]], ros_probe: RosProbe
) -> None:
    child = spawn(
        node_cmd(
            "predictor_node",
            "--ros-args",
            "-p",
            "odom_timeout:=0.3",
            "-p",
            "max_v:=0.2",
            "-p",
            "max_omega_rate:=50.0",
        ),
        name="predictor",
    )
    child.wait_for(r"predictor_node ready", timeout=60)
    cmds = ros_probe.collect(Twist, "cmd_vel")
    status = ros_probe.collect(Float64MultiArray, "predictor/status")
    pub = ros_probe.node.create_publisher(Odometry, "odom", 100)
    assert ros_probe.spin_until(lambda: pub.get_subscription_count() > 0, 30)
    ros_probe.spin(0.3)

    x = (1.0, 1.0, 1.0)
    for k in range(5):
        pub.publish(odom(k, x))
        ros_probe.spin(0.01)
    assert ros_probe.spin_until(lambda: len(cmds) == 5, 10), len(cmds)
    bad = odom(5, x)
    bad.pose.pose.position.x = math.nan
    for msg in (bad, odom(4, x), odom(3, x), odom(5, x, frame="map")):  # NaN, repeat, back, frame
        pub.publish(msg)
    # no command for any of them, then one zero command after the timeout
    assert ros_probe.spin_until(lambda: len(cmds) == 6, 5), len(cmds)
    assert cmds[5].angular.z == 0.0 and cmds[5].linear.x == 0.0
    ros_probe.spin(0.5)
    assert len(cmds) == 6  # one zero command per timeout
    pub.publish(odom(9, x))
    assert ros_probe.spin_until(lambda: len(cmds) == 7 and len(status) == 6, 5)
    flags = int(status[-1].data[-1])
    assert flags & FLAG_RESUMED and flags & FLAG_GAP
    for msg in cmds:
        assert math.isfinite(msg.linear.x) and abs(msg.linear.x) <= 0.2 + 1e-12
    assert any(int(s.data[-1]) & FLAG_LIMITED for s in status)
    labels = status[0].layout.dim[0].label.split(",")
    assert labels == ["t", "compute_ms", "e_1", "e_2", "fault_flags"]
    assert child.stop(10) == 0
    report = child.output()
    for key in (
        "'odom_nonfinite': 1",
        "'odom_stamp_not_advancing': 2",
        "'odom_wrong_frame': 1",
        "'timeouts': 1",
        "'gaps': 1",
    ):
        assert key in report, report[-2000:]


def test_simulator_rejects_non_finite_commands(
    spawn: Callable[..., Child], node_cmd: Callable[..., list[str]], ros_probe: RosProbe
) -> None:
    child = spawn(
        node_cmd(
            "simulator_node",
            "--ros-args",
            "-p",
            "wait_for_subscribers:=1",
            "-p",
            "T:=0.02",
            "-p",
            "lockstep_timeout:=0.05",
        ),
        name="simulator",
    )
    odoms = ros_probe.collect(Odometry, "odom")
    pub = ros_probe.node.create_publisher(Twist, "cmd_vel", 100)
    nan_cmd = Twist()
    nan_cmd.linear.x = math.nan
    sent = 0

    def answer() -> bool:
        nonlocal sent
        while sent < len(odoms):
            pub.publish(nan_cmd if sent % 2 == 0 else Twist())
            sent += 1
        return not child.alive

    assert ros_probe.spin_until(answer, 60), child.tail()
    assert child.wait(10) == 0, child.tail()
    done = child.wait_for(r"episode done: 20 steps.*counters (\{[^}]*\})", timeout=1)
    counters = ast.literal_eval(done.group(1))
    assert counters["rejected"] >= 5 and counters["misses"] >= 5, counters
    assert len(odoms) == 21
    assert all(math.isfinite(m.pose.pose.position.x) for m in odoms)


def test_predictor_with_sim_time_waits_out_a_paused_simulation(
    spawn: Callable[..., Child], node_cmd: Callable[..., list[str]], ros_probe: RosProbe
) -> None:
    from rosgraph_msgs.msg import Clock

    child = spawn(
        node_cmd(
            "predictor_node", "--ros-args", "-p", "odom_timeout:=0.3", "-p", "use_sim_time:=true"
        ),
        name="predictor",
    )
    child.wait_for(r"predictor_node ready", timeout=60)
    cmds = ros_probe.collect(Twist, "cmd_vel")
    pub = ros_probe.node.create_publisher(Odometry, "odom", 100)
    clock_pub = ros_probe.node.create_publisher(Clock, "/clock", 10)
    assert ros_probe.spin_until(lambda: pub.get_subscription_count() > 0, 30)
    assert ros_probe.spin_until(lambda: clock_pub.get_subscription_count() > 0, 30)
    clock = Clock()
    for k in range(5):
        set_stamp(clock.clock, k * DT_NS)
        clock_pub.publish(clock)
        pub.publish(odom(k, (1.0, 1.0, 1.0)))
        ros_probe.spin(0.01)
    assert ros_probe.spin_until(lambda: len(cmds) == 5, 10), len(cmds)
    ros_probe.spin(0.8)  # paused: neither time nor odometry moves
    assert len(cmds) == 5
    set_stamp(clock.clock, 5 * DT_NS)  # time moves on, odometry does not
    clock_pub.publish(clock)
    assert ros_probe.spin_until(lambda: len(cmds) == 6, 3), len(cmds)
    assert cmds[5].angular.z == 0.0 and cmds[5].linear.x == 0.0
    assert child.stop(10) == 0
