"""A predictor that is stopped waits for its readers to acknowledge what it published."""

from __future__ import annotations

import signal
import sys
from collections.abc import Callable

import numpy as np
import pytest
from conftest import Child, RosProbe

from delay_comp_ros.nodes.convert import fill_odometry, make_odometry
from delay_comp_ros.nodes.spin import DRAIN_S

pytestmark = [pytest.mark.ros]

#: a reader of cmd_vel in its own process (reliable, as the logger): stopped with SIGSTOP, it
#: acknowledges nothing
READER = """
import rclpy
from geometry_msgs.msg import Twist
rclpy.init()
node = rclpy.create_node("stalled_reader")
node.create_subscription(Twist, "cmd_vel", lambda msg: print("got", flush=True), 1000)
print("reader ready", flush=True)
rclpy.spin(node)
"""


def test_stop_waits_for_a_stalled_reader_then_exits(
    spawn: Callable[..., Child], node_cmd: Callable[..., list[str]], ros_probe: RosProbe
) -> None:
    from geometry_msgs.msg import Twist
    from nav_msgs.msg import Odometry

    predictor = spawn(node_cmd("predictor_node", "--ros-args", "-p", "dt:=0.01"), name="pred")
    predictor.wait_for(r"predictor_node ready", timeout=60)
    reader = spawn([sys.executable, "-c", READER], name="reader")
    reader.wait_for(r"reader ready", timeout=60)
    cmds = ros_probe.collect(Twist, "cmd_vel")
    odom_pub = ros_probe.node.create_publisher(Odometry, "odom", 100)
    # the predictor sees both readers of its commands, and the probe's odometry
    assert ros_probe.spin_until(lambda: ros_probe.node.count_subscribers("cmd_vel") >= 2, 30)
    assert ros_probe.spin_until(lambda: odom_pub.get_subscription_count() > 0, 30)
    ros_probe.spin(0.3)
    msg = make_odometry("odom", "base_link")

    def step(k: int) -> None:
        fill_odometry(msg, k * 10_000_000, np.array([1.0, 1.0, 1.0]))
        odom_pub.publish(msg)
        ros_probe.spin(0.01)

    # steps until the reader has a command: the predictor's writer has matched it
    k = 0
    while "got" not in reader.output():
        assert k < 1000, reader.tail()
        step(k)
        k += 1
        ros_probe.spin(0.05)
    reader.proc.send_signal(signal.SIGSTOP)
    try:
        for j in range(k, k + 20):
            step(j)
        assert ros_probe.spin_until(lambda: len(cmds) == k + 20, 20), (len(cmds), k)
        # the stalled reader never acknowledges: the predictor waits (bounded), says so, exits
        assert predictor.stop(20) == 0, predictor.tail()
    finally:
        reader.proc.send_signal(signal.SIGCONT)
    output = predictor.output()
    warned = f"/cmd_vel: not every sample acknowledged within {DRAIN_S:g} s at the end"
    assert warned in output, output
    assert f"predictor_node stopped: {k + 20} steps" in output, output
