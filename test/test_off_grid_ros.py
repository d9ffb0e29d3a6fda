"""Dead times off the dt grid over ROS: lockstep equals the offline loop; realtime stamped."""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from pathlib import Path

import pytest
import yaml
from conftest import Child, assert_bag_commands_equal

from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import simulate

pytestmark = [pytest.mark.ros, pytest.mark.timing]
DELAY_COMP = [sys.executable, "-m", "delay_comp_ros.cli"]
OFF = "[0.137,0.514]"
COMMON = [
    "simulator_node:dt:=0.01",
    "predictor_node:dt:=0.01",
    f"simulator_node:delays:={OFF}",
    f"predictor_node:delays:={OFF}",
    "predictor_node:odom_timeout:=5.0",
]


def _run(spawn: Callable[..., Child], tmp_path: Path, mode: str, extra: list[str]) -> dict:
    out = tmp_path / "summary.json"
    args = ["run", "--mode", mode, "--T", "2", "--bag-dir", str(tmp_path / "bags")]
    args += ["--json", str(out), *(f"--param={p}" for p in [*COMMON, *extra])]
    child = spawn([*DELAY_COMP, *args], name="run")
    assert child.wait(240) == 0, child.tail(60)
    summary: dict = json.loads(out.read_text())
    return summary


def test_lockstep_off_the_grid_equals_offline(spawn: Callable[..., Child], tmp_path: Path) -> None:
    summary = _run(spawn, tmp_path, "lockstep", [])
    reference = simulate(Scenario(delays=(0.137, 0.514), dt=0.01, T=2.0))
    assert summary["steps"] == reference.u.shape[0] == 200
    assert_bag_commands_equal(summary, reference.u)
    assert abs(summary["l2"] - reference.summary()["l2"]) <= 1e-9
    assert max(summary["max_prediction_error"]) <= 1e-12, summary


MODEL = """system: unicycle
delays: [0.137, 0.514]
inputs:
- {name: omega, gain: 0.9, tau: 0.08, max_rate: 3.0, max_value: 1.2}
- {name: v, gain: 1.1, tau: 0.15, max_rate: 1.0, max_value: 1.0}
"""


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_robot_model_on_both_nodes_is_exact(
    spawn: Callable[..., Child], tmp_path: Path, mode: str
) -> None:
    """The simulator's plant and the predictor take one robot-model file: dead times off the
    grid and an actuator model with every stage; the predictor stays at round-off."""
    path = tmp_path / "robot.yaml"
    path.write_text(MODEL)
    extra = [f"simulator_node:robot_model:={path}", f"predictor_node:robot_model:={path}"]
    if mode == "realtime":
        extra += ["simulator_node:use_stamped_cmd:=true", "predictor_node:use_stamped_cmd:=true"]
    summary = _run(spawn, tmp_path, mode, extra)
    assert max(summary["max_prediction_error"]) <= 1e-12, summary
    if mode == "lockstep":
        inputs = {"inputs": yaml.safe_load(MODEL)["inputs"]}
        scenario = Scenario(delays=(0.137, 0.514), dt=0.01, T=2.0, actuators=inputs)
        assert abs(summary["l2"] - simulate(scenario).summary()["l2"]) <= 1e-9


def test_a_skid_steer_robot_model_on_both_nodes_is_exact(
    spawn: Callable[..., Child], tmp_path: Path
) -> None:
    """With icr_offset the simulator's plant and the predictor's model are the skid-steer base
    (core/skid_steer.py): the predictor stays at round-off, and the run is not the unicycle's."""
    path = tmp_path / "robot.yaml"
    path.write_text(MODEL + "icr_offset: 0.12\n")
    extra = [f"simulator_node:robot_model:={path}", f"predictor_node:robot_model:={path}"]
    summary = _run(spawn, tmp_path, "lockstep", extra)
    assert max(summary["max_prediction_error"]) <= 1e-12, summary
    inputs = {"inputs": yaml.safe_load(MODEL)["inputs"]}
    unicycle = Scenario(delays=(0.137, 0.514), dt=0.01, T=2.0, actuators=inputs)
    # lockstep runs equal their offline loop to 1e-9: a difference 100 times that is the skid
    assert abs(summary["l2"] - simulate(unicycle).summary()["l2"]) > 1e-7
