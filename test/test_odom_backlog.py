"""The predictor's ``odom_backlog: latest`` over real ROS: a burst of odometry is taken newest
first, every message is either one step or counted as dropped, and the commands stay finite."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from conftest import Child, RosProbe
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from std_msgs.msg import Float64MultiArray

from delay_comp_ros.conventions import FLAG_GAP
from delay_comp_ros.nodes.convert import fill_odometry, make_odometry

pytestmark = [pytest.mark.ros, pytest.mark.timing]
DT_NS = 1_000_000
BURST = 400


def test_latest_backlog_drops_the_older_and_counts_them(
    spawn: Callable[..., Child],
    node_cmd: Callable[..., list[str]],
    ros_probe: RosProbe,
    tmp_path: Path,
) -> None:
    summary = tmp_path / "predictor.json"
    child = spawn(
        node_cmd(
            "predictor_node",
            "--ros-args",
            "-p",
            "odom_backlog:=latest",
            "-p",
            "predictor:=fixed_point",  # ~10 ms a step: the burst always waits behind a step
            "-p",
            "odom_timeout:=30.0",
            "-p",
            f"summary_file:={summary}",
        ),
        name="predictor",
    )
    child.wait_for(r"predictor_node ready", timeout=60)
    cmds = ros_probe.collect(Twist, "cmd_vel")
    status = ros_probe.collect(Float64MultiArray, "predictor/status")
    pub = ros_probe.node.create_publisher(Odometry, "odom", 1000)
    assert ros_probe.spin_until(lambda: pub.get_subscription_count() > 0, 30)
    ros_probe.spin(0.3)
    x = np.array([1.0, 1.0, 1.0])
    for k in range(BURST):  # far faster than the node's steps
        msg = make_odometry("odom", "base_link")
        fill_odometry(msg, k * DT_NS, x)
        pub.publish(msg)
    # the last message is always taken: its step is the last status row
    assert ros_probe.spin_until(
        lambda: bool(status) and round(status[-1].data[0] / 1e-3) == BURST - 1, 30
    ), len(status)
    ros_probe.spin(0.3)
    assert child.stop(30) == 0, child.tail(40)
    counters = json.loads(summary.read_text())["counters"]
    assert counters["steps"] + counters["odom_dropped"] == BURST, counters
    assert 0 < counters["steps"] < BURST and counters["steps"] == len(status) == len(cmds)
    steps = [round(s.data[0] / 1e-3) for s in status]
    assert steps == sorted(set(steps))  # increasing: each the newest waiting
    # a step after dropped odometry is flagged a gap (drops before the first step are not gaps)
    jumps = [
        b
        for a, b in zip(status[:-1], status[1:], strict=True)
        if round((b.data[0] - a.data[0]) / 1e-3) > 1
    ]
    assert jumps or steps[0] > 0, steps
    assert all(int(s.data[-1]) & FLAG_GAP for s in jumps)
    assert all(math.isfinite(c.angular.z) and math.isfinite(c.linear.x) for c in cmds)
