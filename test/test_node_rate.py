"""The predictor node's decimated outputs over real ROS: ``prediction_period`` and
``status_period`` thin out prediction_i and predictor/status, while every step's command is
still computed and sent (the offline loop's), and a row's e_i is the largest since the last."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
from conftest import Child, RosProbe
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
from std_msgs.msg import Float64MultiArray

from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import simulate
from delay_comp_ros.nodes.convert import fill_odometry, make_odometry, stamp_ns

pytestmark = [pytest.mark.ros, pytest.mark.timing]
DT = 0.01
DT_NS = 10_000_000
STEPS = 60
PERIOD = 5
KICK = 32  # the state of this step is sent off by KICK_DX: e_1 of its row is that offset


def test_periods_thin_predictions_and_status_rows_not_commands(
    spawn: Callable[..., Child], node_cmd: Callable[..., list[str]], ros_probe: RosProbe
) -> None:
    child = spawn(
        node_cmd(
            "predictor_node",
            "--ros-args",
            *("-p", f"dt:={DT}", "-p", "use_stamped_cmd:=true", "-p", "odom_timeout:=30.0"),
            *("-p", f"prediction_period:={PERIOD}", "-p", f"status_period:={PERIOD}"),
        ),
        name="predictor",
    )
    child.wait_for(r"predictor_node ready", timeout=60)
    cmds = ros_probe.collect(TwistStamped, "cmd_vel")
    status = ros_probe.collect(Float64MultiArray, "predictor/status")
    preds = ros_probe.collect(Odometry, "prediction_1")
    pub = ros_probe.node.create_publisher(Odometry, "odom", 1000)
    assert ros_probe.spin_until(lambda: pub.get_subscription_count() > 0, 30)
    ros_probe.spin(0.3)
    offline = simulate(Scenario(dt=DT, T=STEPS * DT, x0=(1.0, 1.0, 1.0)))
    kick = np.array([0.006, -0.008, 0.0])  # |kick| = 0.01
    for k in range(STEPS):
        msg = make_odometry("odom", "base_link")
        fill_odometry(msg, k * DT_NS, offline.x[k] + (kick if k == KICK else 0.0))
        pub.publish(msg)
        ros_probe.spin(0.002)
    assert ros_probe.spin_until(
        lambda: len(cmds) == STEPS and len(status) == len(preds) == STEPS // PERIOD, 30
    )
    u = np.array([[c.twist.angular.z, c.twist.linear.x] for c in cmds])
    assert [stamp_ns(c.header.stamp) for c in cmds] == [k * DT_NS for k in range(STEPS)]
    assert np.abs(u[:KICK] - offline.u[:KICK]).max() <= 1e-9  # every step computed
    rows = np.array([list(s.data) for s in status])
    assert np.allclose(rows[:, 0], np.arange(0, STEPS, PERIOD) * DT)
    e_1 = dict(zip(np.round(rows[:, 0] / DT).astype(int).tolist(), rows[:, 2], strict=True))
    assert np.isnan(e_1[20]) and e_1[25] <= 1e-9 and e_1[30] <= 1e-9  # d_1 = 25 steps
    assert e_1[35] == pytest.approx(0.01, abs=1e-9)  # the kick at 32, the largest of 31..35
    assert len(preds) == STEPS // PERIOD
    assert [stamp_ns(p.header.stamp) for p in preds] == [
        k * DT_NS + 250_000_000 for k in range(0, STEPS, PERIOD)
    ]
