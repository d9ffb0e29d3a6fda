"""The physics plant in simulator_node over real DDS: lockstep equals the offline loop."""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from conftest import Child

from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import simulate
from delay_comp_ros.physics.plants import plant_factory
from delay_comp_ros.recording.messages import odom_states, read_bag_topics

pytestmark = pytest.mark.ros
DELAY_COMP = [sys.executable, "-m", "delay_comp_ros.cli"]


def test_lockstep_on_the_physics_plant_equals_the_offline_loop(
    spawn: Callable[..., Child], tmp_path: Path
) -> None:
    out = tmp_path / "summary.json"
    args = ["--T", "2", "--bag-dir", str(tmp_path / "bags"), "--json", str(out)]
    for node in ("simulator_node", "predictor_node"):
        args += ["--param", f"{node}:dt:=0.01"]
    args += [
        "--param",
        "simulator_node:plant:=husky",
        "--param",
        "predictor_node:odom_timeout:=5.0",
    ]
    child = spawn([*DELAY_COMP, "run", *args], name="run")
    assert child.wait(180) == 0, child.tail(60)
    summary = json.loads(out.read_text())
    data = read_bag_topics(Path(summary["bag"]), ["odom", "cmd_vel", "applied_cmd"])
    reference = simulate(Scenario(dt=0.01, T=2.0), plant_factory=plant_factory("husky"))
    n = reference.u.shape[0]
    assert summary["steps"] == n == 200
    xs = odom_states(data["odom"])
    assert xs.shape == reference.x.shape
    assert np.abs(xs - reference.x).max() <= 1e-9
    u = np.array([[m.angular.z, m.linear.x] for m in data["cmd_vel"][:n]])
    assert np.abs(u - reference.u).max() <= 1e-9
    applied = np.array([[m.twist.angular.z, m.twist.linear.x] for m in data["applied_cmd"]])
    assert np.abs(applied - reference.applied).max() <= 1e-9
    # the robot is not the model: the exact predictor's realised errors are its model error
    assert min(summary["max_prediction_error"]) > 1e-3
    assert summary["final_norm"] < 0.6 * np.sqrt(3.0)


BAD_PLANT_PARAMETERS = [
    ("max_wheel_torque:=-1.0", "parameter 'max_wheel_torque'"),
    ("model:=/nonexistent/robot.urdf", "model: '/nonexistent/robot.urdf' not accepted"),
]


def test_bad_plant_parameter_is_one_line_and_exit_code_2(
    spawn: Callable[..., Child], node_cmd: Callable[..., list[str]]
) -> None:
    # both cases at once (one process each, started together): each must exit on its own
    children = [
        (spawn(node_cmd("simulator_node", "--ros-args", "-p", o, "-p", "plant:=husky")), name)
        for o, name in BAD_PLANT_PARAMETERS
    ]
    for child, name in children:
        assert child.wait(120) == 2, child.tail()
        lines = [line for line in child.output().splitlines() if line.startswith("error:")]
        assert len(lines) == 1 and name in lines[0], child.output()
        assert "Traceback" not in child.output()
