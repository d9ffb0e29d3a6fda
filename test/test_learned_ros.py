"""The learned predictor in predictor_node: a lockstep ROS run equals the offline loop."""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import pytest
import yaml
from conftest import Child, assert_bag_commands_equal

from delay_comp_ros.core.neural.correction import CorrectionConfig
from delay_comp_ros.core.robot_model import RobotModel
from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.studies.learned_training import train_from_bags
from delay_comp_ros.studies.physics import loop_result
from delay_comp_ros.studies.recordings import record

pytestmark = [pytest.mark.ros, pytest.mark.timing]
DELAY_COMP = [sys.executable, "-m", "delay_comp_ros.cli"]
TRUTH = {"inputs": [{"name": "omega", "gain": 0.7}, {"name": "v", "gain": 1.0}]}
UNIT = {"system": "unicycle", "delays": [0.25, 0.6], "inputs": [{"gain": 1.0}, {"gain": 1.0}]}


def test_lockstep_with_the_learned_predictor_equals_offline(
    spawn: Callable[..., Child], tmp_path: Path
) -> None:
    unit, truth = tmp_path / "unit.yaml", tmp_path / "truth.yaml"
    unit.write_text(yaml.safe_dump(UNIT))
    truth.write_text(yaml.safe_dump({**UNIT, **TRUTH}))
    model = RobotModel.from_dict(UNIT)
    base = Scenario(dt=0.01, T=6.0, delays=(0.25, 0.6), actuators=TRUTH)
    record(base, "kinematic", tmp_path / "bags", 3, 5, model=model, progress=False)
    ckpt = tmp_path / "learned.pt"
    cfg = CorrectionConfig(width=16, epochs=3, batch=256, seed=0, threads=1)
    train_from_bags(
        [tmp_path / "bags"],
        ckpt,
        "model",
        model,
        str(unit),
        "unicycle",
        0.01,
        cfg,
        progress=False,
    )
    out = tmp_path / "summary.json"
    params = [
        "simulator_node:dt:=0.01",
        "predictor_node:dt:=0.01",
        f"simulator_node:robot_model:={truth}",
        f"predictor_node:robot_model:={unit}",
        "predictor_node:predictor:=learned",
        f"predictor_node:model_paths:=[{ckpt}]",
        "predictor_node:odom_timeout:=5.0",
    ]
    args = ["run", "--mode", "lockstep", "--T", "2", "--bag-dir", str(tmp_path / "run")]
    args += ["--json", str(out), *(f"--param={p}" for p in params)]
    child = spawn([*DELAY_COMP, *args], name="run")
    assert child.wait(240) == 0, child.tail(60)
    summary = json.loads(out.read_text())
    scenario = replace(base, T=2.0, predictor="learned", options={"model_paths": [str(ckpt)]})
    reference, name = loop_result(scenario, "kinematic", model=model)
    assert name == "learned"
    assert summary["steps"] == reference.u.shape[0] == 200
    assert_bag_commands_equal(summary, reference.u)
