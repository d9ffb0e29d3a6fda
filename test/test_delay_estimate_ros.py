"""The predictor node with estimate_delays (nodes/delay_estimate.py) and varying_exact over ROS."""

from __future__ import annotations

import json
import re
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import Child

from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import build, simulate
from delay_comp_ros.recording.messages import read_bag_topics

pytestmark = [pytest.mark.ros, pytest.mark.timing]
DELAY_COMP = [sys.executable, "-m", "delay_comp_ros.cli"]
#: both delays step at t = 1.5 s; the estimator (window 0.1 s) follows before t = 3.5 s
STEP = {
    "inputs": [
        {"nominal": 0.25, "changes": [{"kind": "step", "at": 1.5, "to": 0.35}]},
        {"nominal": 0.6, "changes": [{"kind": "step", "at": 1.5, "to": 0.45}]},
    ]
}
T = 4.0


def _run(
    spawn: Callable[..., Child], tmp_path: Path, predictor: list[str]
) -> tuple[dict, np.ndarray]:
    """A lockstep episode on a figure-eight behind STEP; its summary and the commands sent.

    The predictor answers every odometry, so the simulator may wait long for a command: with the
    default 1 s, a loaded machine once had step 0's command come late (the first delivery after
    discovery), the simulator held for that step, and the run was no longer the offline one."""
    schedule = tmp_path / "schedule.yaml"
    schedule.write_text(yaml.safe_dump(STEP))
    out = tmp_path / "summary.json"
    params = [
        "simulator_node:dt:=0.01",
        "simulator_node:lockstep_timeout:=20.0",
        "predictor_node:dt:=0.01",
        f"simulator_node:delay_schedule:={schedule}",
        "predictor_node:reference:=figure8",
        "predictor_node:odom_timeout:=5.0",
        *(p.replace("SCHEDULE", str(schedule)) for p in predictor),
    ]
    args = ["run", "--mode", "lockstep", "--T", str(T), "--bag-dir", str(tmp_path / "bags")]
    args += ["--json", str(out), "--keep-logs", *(f"--param={p}" for p in params)]
    child = spawn([*DELAY_COMP, *args], name="run")
    assert child.wait(300) == 0, child.tail(60)
    summary = json.loads(out.read_text())
    data = read_bag_topics(Path(summary["bag"]), ["cmd_vel"])
    u = np.array([[m.angular.z, m.linear.x] for m in data["cmd_vel"]])
    n = round(T / 0.01)
    assert len(u) >= n - 2, f"{len(u)} of {n} commands in the bag\n{node_logs(child.output())}"
    return summary, u[: n - 1]  # the last step's command may miss the bag


def node_logs(output: str, lines: int = 25) -> str:
    """The tails of the nodes' logs that ``delay-comp run --keep-logs`` names in its output."""
    found = re.search(r"node output in (\S+)\)", output)
    logs = sorted(Path(found.group(1)).glob("*.log")) if found else []
    return "".join(
        f"--- {log.name}:\n" + "\n".join(log.read_text().splitlines()[-lines:]) + "\n"
        for log in logs
    )


def _offline(**kw) -> Scenario:
    return Scenario(reference="figure8", dt=0.01, T=T, delay_schedule=STEP, **kw)


def test_the_node_retargets_live_as_offline(spawn: Callable[..., Child], tmp_path: Path) -> None:
    summary, u = _run(spawn, tmp_path, ["predictor_node:estimate_delays:=true"])
    scen = _offline(estimate_delays=True)
    _, _, _, predictor = build(scen)
    reference = simulate(scen, predictor=predictor)
    assert predictor.policy.retargets > 0  # type: ignore[attr-defined]
    n = reference.u.shape[0]
    assert summary["steps"] == n and len(u) >= n - 2, summary
    assert summary["simulator_counters"]["misses"] == 0, summary
    assert np.abs(u - reference.u[: len(u)]).max() <= 1e-9
    fixed = simulate(_offline())
    assert np.abs(u - fixed.u[: len(u)]).max() > 1e-3  # the retargets changed the commands


def test_varying_exact_runs_over_ros(spawn: Callable[..., Child], tmp_path: Path) -> None:
    params = ["predictor_node:predictor:=varying_exact", "predictor_node:delay_schedule:=SCHEDULE"]
    summary, u = _run(spawn, tmp_path, params)
    reference = simulate(_offline(predictor="varying_exact"))
    assert np.abs(u - reference.u[: len(u)]).max() <= 1e-9
    assert abs(summary["l2"] - reference.summary()["l2"]) <= 1e-9


def test_estimate_delays_with_the_timer_trigger_exits_2(
    spawn: Callable[..., Child], tmp_path: Path
) -> None:
    cmd = [sys.executable, "-m", "delay_comp_ros.nodes.predictor_node", "--ros-args"]
    cmd += ["-p", "estimate_delays:=true", "-p", "trigger:=timer"]
    child = spawn(cmd, name="bad_estimate")
    assert child.wait(60) == 2, child.tail(20)
    lines = [line for line in child.output().splitlines() if line.startswith("error:")]
    assert len(lines) == 1 and "parameter 'estimate_delays'" in lines[0], child.output()
