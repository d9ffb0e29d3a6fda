"""N robots in one domain under namespaces: each its own simulator and predictor, no crosstalk."""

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
DOMAIN = "32"
X0 = {1: (1.0, 1.0, 1.0), 2: (-0.8, 0.3, -1.0)}


def test_two_robots_in_one_domain_do_not_cross_talk(
    spawn: Callable[..., Child], tmp_path: Path, repo_root: Path, ros_env: dict[str, str]
) -> None:
    text = (repo_root / "config" / "paper_scenario.yaml").read_text()
    text = text.replace("dt: 0.001 ", "dt: 0.01  ").replace("dt: 0.001\n", "dt: 0.01\n")
    config = tmp_path / "scenario.yaml"
    config.write_text(text.replace("dx: 0.001", "dx: 0.01"))
    out = tmp_path / "robots.json"
    cmd = [*(sys.executable, "-m", "delay_comp_ros.cli", "run"), "--config", str(config)]
    cmd += ["--robots", "2", "--T", "0.4", "--no-logger", "--json", str(out)]
    for r, x0 in X0.items():
        cmd += ["--param", f"robot{r}/simulator_node:x0:=[{','.join(map(str, x0))}]"]
    cmd += ["--param", "predictor_node:odom_timeout:=5.0"]
    child = spawn(cmd, name="robots", env={**ros_env, "ROS_DOMAIN_ID": DOMAIN})
    assert child.wait(240) == 0, child.tail(60)
    robots = json.loads(out.read_text())["robots"]
    assert [r["namespace"] for r in robots] == ["/robot1", "/robot2"]
    for r, robot in zip(X0, robots, strict=True):
        reference = simulate(Scenario(dt=0.01, T=0.4, x0=X0[r]))
        counters = robot["simulator_counters"]
        # one command per step, none from another robot (they would be stale or extra)
        assert robot["steps"] == 40 and counters["commands"] == 40, robot
        assert counters["stale"] == 0 and counters["misses"] == 0, robot
        expected = float(np.linalg.norm(reference.x[-1]))
        assert robot["final_norm"] == pytest.approx(expected, abs=1e-9), (r, robot)
