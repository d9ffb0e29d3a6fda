"""A user's own system and controller, named ``module:Class``, offline and through the nodes."""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from conftest import Child

from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.registry import make_controller, make_system
from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import build, simulate, simulate_delay_free
from delay_comp_ros.recording.run import read_run

SYSTEM = "user_models.skew:SkewPlant"
CONTROLLER = "user_models.skew:SkewController"
TEST_DIR = Path(__file__).resolve().parent


def test_user_system_loads_by_name() -> None:
    system = make_system(SYSTEM)
    assert (system.name, system.n, system.m) == ("skew", 3, 2)
    assert system.step_kernel is None  # the numpy path: no compiled kernels needed
    assert make_controller(None, system).name == "skew"
    scenario = Scenario(system=SYSTEM)
    assert scenario.controller == CONTROLLER and scenario.delays == (0.2, 0.5)


@pytest.mark.parametrize(
    ("name", "reason"),
    [
        ("user_models.nowhere:Plant", "cannot be imported"),
        ("user_models.skew:Missing", "is not a subclass of System"),
        ("user_models.skew:SkewController", "is not a subclass of System"),
        (":Plant", "give module:Class"),
    ],
)
def test_bad_user_system_is_one_line(name: str, reason: str) -> None:
    with pytest.raises(ConfigError, match=reason) as err:
        make_system(name)
    assert str(err.value).startswith(f"system: {name!r} not accepted")
    assert "\n" not in str(err.value)


def test_user_system_offline_is_exact() -> None:
    """Exact predictor on the numpy path: P_i = X(t + D_i) to round-off, and after D_2 the loop
    equals the delay-free loop started from the state it reached (delay-free equivalence)."""
    scenario = Scenario(system=SYSTEM, T=3.0, dt=0.01)
    result = simulate(scenario)
    assert max(result.summary()["max_prediction_error"]) <= 1e-12
    assert np.linalg.norm(result.x[-1]) < 0.5 * np.linalg.norm(result.x[0])
    system, controller, delays, _ = build(scenario)
    d2 = delays.max_steps
    free = simulate_delay_free(
        system, controller, result.x[d2], d2 * delays.dt, delays.dt, scenario.n_steps - d2
    )
    assert np.abs(free - result.x[d2:]).max() <= 1e-9


CONFIG = f"""
simulator_node:
  ros__parameters: {{system: "{SYSTEM}", dt: 0.01, delays: [0.2, 0.5], T: 2.0,
                    x0: [0.6, -0.4, 0.3], initial_history: [0.0, 0.0]}}
predictor_node:
  ros__parameters: {{system: "{SYSTEM}", controller: "{CONTROLLER}", dt: 0.01,
                    delays: [0.2, 0.5], initial_history: [0.0, 0.0], use_sim_time: true,
                    odom_timeout: 5.0}}
logger_node:
  ros__parameters:
    topics: ["odom:nav_msgs/msg/Odometry", "cmd_vel:geometry_msgs/msg/Twist",
             "predictor/status:std_msgs/msg/Float64MultiArray"]
"""


@pytest.mark.ros
def test_user_system_over_ros_equals_offline(
    spawn: Callable[..., Child], tmp_path: Path, ros_env: dict[str, str]
) -> None:
    config = tmp_path / "skew.yaml"
    config.write_text(CONFIG)
    env = dict(ros_env)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(TEST_DIR), env.get("PYTHONPATH")]))
    out = tmp_path / "summary.json"
    cmd = [sys.executable, "-m", "delay_comp_ros.cli", "run", "--json", str(out)]
    child = spawn([*cmd, "--config", str(config), "--bag-dir", str(tmp_path)], env=env)
    assert child.wait(180) == 0, child.tail(60)
    summary = json.loads(out.read_text())
    run = read_run(summary["bag"])
    reference = simulate(Scenario(system=SYSTEM, T=2.0, dt=0.01))
    xs = run.odom.values
    assert xs.shape == reference.x.shape
    assert np.abs(xs - reference.x).max() <= 1e-9
    n = reference.u.shape[0]
    assert np.abs(run.cmd.values[:n] - reference.u).max() <= 1e-9
    assert max(summary["max_prediction_error"]) <= 1e-9
