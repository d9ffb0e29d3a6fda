"""Time-varying delays over ROS: the simulator node behind a delay schedule equals offline."""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import Child

from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import simulate
from delay_comp_ros.recording.messages import read_bag_topics

pytestmark = [pytest.mark.ros, pytest.mark.timing]
DELAY_COMP = [sys.executable, "-m", "delay_comp_ros.cli"]
#: input 2 falls by 0.15 s at t = 1.5 s: the commands of 1.35 .. 1.49 s are overtaken (15)
STEP = {
    "inputs": [
        {"nominal": 0.25, "changes": [{"kind": "step", "at": 1.5, "to": 0.35}]},
        {"nominal": 0.6, "changes": [{"kind": "step", "at": 1.5, "to": 0.45}]},
    ]
}


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_the_plant_behind_a_schedule_equals_offline(
    spawn: Callable[..., Child], tmp_path: Path, mode: str
) -> None:
    """Lockstep, and realtime with stamped commands (each acts from t_k + D_i(t_k))."""
    schedule = tmp_path / "schedule.yaml"
    schedule.write_text(yaml.safe_dump(STEP))
    out = tmp_path / "summary.json"
    params = [
        "simulator_node:dt:=0.01",
        "predictor_node:dt:=0.01",
        f"simulator_node:delay_schedule:={schedule}",
        "predictor_node:odom_timeout:=5.0",
    ]
    if mode == "realtime":
        params += ["simulator_node:use_stamped_cmd:=true", "predictor_node:use_stamped_cmd:=true"]
    args = ["run", "--mode", mode, "--T", "2.5", "--bag-dir", str(tmp_path / "bags")]
    args += ["--json", str(out), *(f"--param={p}" for p in params)]
    child = spawn([*DELAY_COMP, *args], name="run")
    assert child.wait(240) == 0, child.tail(60)
    summary = json.loads(out.read_text())
    reference = simulate(Scenario(dt=0.01, T=2.5, delay_schedule=STEP))
    n = reference.u.shape[0]
    assert summary["steps"] == n == 250
    counters = summary["simulator_counters"]
    assert counters["dropped"] == reference.summary()["dropped_commands"], counters
    assert counters.get("too_late", 0) == 0 and counters["misses"] == 0, counters
    assert reference.summary()["dropped_commands"] == 15
    data = read_bag_topics(Path(summary["bag"]), ["cmd_vel"])
    twists = [getattr(m, "twist", m) for m in data["cmd_vel"]]  # TwistStamped in realtime
    u = np.array([[t.angular.z, t.linear.x] for t in twists])[: n - 1]
    assert len(u) >= n - 2  # the last step's command may miss the bag
    assert np.abs(u - reference.u[: len(u)]).max() <= 1e-9
    assert abs(summary["l2"] - reference.summary()["l2"]) <= 1e-9
