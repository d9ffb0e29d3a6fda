"""The nodes' ``executor`` parameter: the EventsExecutor runs the same lockstep episode."""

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

pytestmark = pytest.mark.ros


def ten_ms(repo_root: Path, tmp_path: Path) -> Path:
    text = (repo_root / "config" / "paper_scenario.yaml").read_text()
    text = text.replace("dt: 0.001 ", "dt: 0.01  ").replace("dt: 0.001\n", "dt: 0.01\n")
    config = tmp_path / "scenario.yaml"
    config.write_text(text.replace("dx: 0.001", "dx: 0.01"))
    return config


def test_events_executor_runs_the_lockstep_episode_as_offline(
    spawn: Callable[..., Child], tmp_path: Path, repo_root: Path, ros_env: dict[str, str]
) -> None:
    out = tmp_path / "run.json"
    cmd = [sys.executable, "-m", "delay_comp_ros.cli", "run", "--config"]
    cmd += [str(ten_ms(repo_root, tmp_path)), "--T", "0.4", "--no-logger", "--json", str(out)]
    for node in ("predictor_node", "simulator_node"):
        cmd += ["--param", f"{node}:executor:=events"]
    cmd += ["--param", "predictor_node:odom_timeout:=5.0"]
    child = spawn(cmd, name="events")
    assert child.wait(120) == 0, child.tail(60)
    result = json.loads(out.read_text())
    counters = result["simulator_counters"]
    assert result["steps"] == 40 and counters["commands"] == 40, result
    assert counters["misses"] == 0 and counters["stale"] == 0, result
    expected = float(np.linalg.norm(simulate(Scenario(dt=0.01, T=0.4)).x[-1]))
    assert result["final_norm"] == pytest.approx(expected, abs=1e-9), result


def test_an_unknown_executor_is_refused_with_exit_code_2(
    spawn: Callable[..., Child], tmp_path: Path, repo_root: Path
) -> None:
    cmd = [sys.executable, "-m", "delay_comp_ros.nodes.predictor_node", "--ros-args"]
    cmd += ["--params-file", str(ten_ms(repo_root, tmp_path)), "-p", "executor:=threads"]
    child = spawn(cmd, name="bad_executor")
    assert child.wait(60) == 2, child.tail(20)
    assert "parameter 'executor': 'threads' not accepted" in child.output(), child.tail(20)
