"""The fleet over ROS: one fleet predictor and one fleet simulator for three robots.

Lockstep equals three offline loops (each robot its own x0, delays, goal), and one robot's bad
odometry or silence never touches another's commands.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import Child

from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import simulate
from delay_comp_ros.recording.run import read_run
from delay_comp_ros.recording.topics import TopicNames

pytestmark = [pytest.mark.ros, pytest.mark.timing]
T = 0.4
#: per robot: x0, delays, goal (None: the paper's regulation to the origin)
ROBOTS: dict[int, tuple[tuple[float, ...], tuple[float, float], tuple[float, ...] | None]] = {
    1: ((1.0, 1.0, 1.0), (0.25, 0.6), None),
    2: ((-0.8, 0.3, -1.0), (0.1, 0.3), None),
    3: ((0.2, -0.5, 0.4), (0.05, 0.2), (1.0, 0.5, 0.0)),
}


def ten_ms(repo_root: Path, tmp_path: Path) -> Path:
    text = (repo_root / "config" / "paper_scenario.yaml").read_text()
    text = text.replace("dt: 0.001 ", "dt: 0.01  ").replace("dt: 0.001\n", "dt: 0.01\n")
    config = tmp_path / "scenario.yaml"
    config.write_text(text.replace("dx: 0.001", "dx: 0.01"))
    return config


def _list(values: tuple[float, ...]) -> str:
    return "[" + ",".join(map(repr, map(float, values))) + "]"


def fleet_run(
    spawn: Callable[..., Child],
    repo_root: Path,
    tmp_path: Path,
    extra: list[str],
    logger: bool,
) -> dict[str, Any]:
    out = tmp_path / "fleet.json"
    cmd = [sys.executable, "-m", "delay_comp_ros.cli", "run", "--config"]
    cmd += [str(ten_ms(repo_root, tmp_path)), "--robots", "3", "--fleet", "--T", str(T)]
    cmd += ["--json", str(out), "--bag-dir", str(tmp_path / "bags"), "--bag-name", "fleet"]
    cmd += [] if logger else ["--no-logger"]
    for r, (x0, delays, goal) in ROBOTS.items():
        cmd += ["--param", f"robot{r}/simulator_node:x0:={_list(x0)}"]
        for node in ("simulator_node", "predictor_node"):
            cmd += ["--param", f"robot{r}/{node}:delays:={_list(delays)}"]
        if goal is not None:
            cmd += ["--param", f"robot{r}/predictor_node:goal:={','.join(map(str, goal))}"]
    cmd += ["--param", "predictor_node:odom_timeout:=5.0", *extra]
    child = spawn(cmd, name="fleet")
    assert child.wait(240) == 0, child.tail(60)
    result: dict[str, Any] = json.loads(out.read_text())
    assert [r["namespace"] for r in result["robots"]] == ["/robot1", "/robot2", "/robot3"]
    return result


def offline(r: int, length: float = T, goal_law: str = "polar") -> Any:
    x0, delays, goal = ROBOTS[r]
    sc = Scenario(dt=0.01, T=length, x0=x0, delays=delays, goal=goal, goal_law=goal_law)
    return simulate(sc)


def test_three_robots_in_lockstep_equal_three_offline_loops(
    spawn: Callable[..., Child], tmp_path: Path, repo_root: Path
) -> None:
    result = fleet_run(spawn, repo_root, tmp_path, [], logger=True)
    bag = Path(result["fleet"]["bag"])
    predictor = result["fleet"]["predictor"]
    assert predictor["batched_robots"] == ["/robot1", "/robot2", "/robot3"]
    for r, robot in zip(ROBOTS, result["robots"], strict=True):
        reference = offline(r)
        counters = robot["simulator_counters"]
        assert robot["steps"] == 40 and counters["commands"] == 40, robot
        assert counters["misses"] == counters["stale"] == 0, robot
        assert predictor["taken"][f"/robot{r}"] == robot["predictor_steps"] == 41, predictor
        run = read_run(bag, TopicNames().under(f"/robot{r}"), require=())
        assert run.cmd.values.shape == (41, 2), run.cmd.values.shape  # the last answers X_40
        np.testing.assert_allclose(run.cmd.values[:40], reference.u, rtol=0, atol=1e-9)
        np.testing.assert_allclose(run.odom.values, reference.x, rtol=0, atol=1e-9)
        assert max(robot["max_prediction_error"]) <= 1e-12, robot
    # the robots differ: the comparison cannot pass by one robot's commands standing for all
    finals = {round(float(r["final_norm"]), 6) for r in result["robots"]}
    assert len(finals) == 3


def test_a_goal_along_an_approach_in_the_fleet_equals_offline(
    spawn: Callable[..., Child], tmp_path: Path, repo_root: Path
) -> None:
    """Robot 3's goal under goal_law approach: planned at its first step (in the batch), its
    commands are the offline loop's; the other robots' are as before."""
    extra = ["--param", "robot3/predictor_node:goal_law:=approach"]
    result = fleet_run(spawn, repo_root, tmp_path, extra, logger=True)
    bag = Path(result["fleet"]["bag"])
    for r, robot in zip(ROBOTS, result["robots"], strict=True):
        reference = offline(r, goal_law="approach" if r == 3 else "polar")
        run = read_run(bag, TopicNames().under(f"/robot{r}"), require=())
        np.testing.assert_allclose(run.cmd.values[:40], reference.u, rtol=0, atol=1e-9)
        assert max(robot["max_prediction_error"]) <= 1e-12, robot
    polar = offline(3)
    assert np.abs(polar.u - offline(3, goal_law="approach").u).max() > 1e-3  # the laws differ


def test_one_robots_bad_odometry_and_anothers_silence_stay_their_own(
    spawn: Callable[..., Child], tmp_path: Path, repo_root: Path
) -> None:
    extra = ["--param", "robot2/simulator_node:odom_frame:=map"]  # every message rejected
    extra += ["--param", "robot3/simulator_node:T:=0.2"]  # its odometry stops at step 20
    extra += ["--param", "simulator_node:lockstep_timeout:=0.2"]
    result = fleet_run(spawn, repo_root, tmp_path, extra, logger=False)
    one, two, three = result["robots"]
    # robot 1: every command, its episode as offline
    assert one["steps"] == 40 and one["simulator_counters"]["commands"] == 40, one
    assert one["simulator_counters"]["misses"] == 0, one
    assert one["final_norm"] == pytest.approx(float(np.linalg.norm(offline(1).x[-1])), abs=1e-9)
    assert one["predictor_counters"]["odom_wrong_frame"] == 0, one
    # robot 2: no command at all, every odometry message rejected, misses counted
    assert two["simulator_counters"]["commands"] == 0, two
    assert two["simulator_counters"]["misses"] == 40, two
    assert two["predictor_steps"] == 0 and two["predictor_counters"]["odom_wrong_frame"] == 41
    # robot 3: 20 steps as offline, then silent
    assert three["steps"] == 20 and three["simulator_counters"]["commands"] == 20, three
    expected = float(np.linalg.norm(offline(3, 0.2).x[-1]))
    assert three["final_norm"] == pytest.approx(expected, abs=1e-9), three
