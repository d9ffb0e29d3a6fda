"""The ROS stack with real processes over real DDS: lockstep exactness, realtime, parameters."""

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
from delay_comp_ros.recording.messages import odom_states, read_bag_topics

pytestmark = pytest.mark.ros
DELAY_COMP = [sys.executable, "-m", "delay_comp_ros.cli"]


def run_stack(
    spawn: Callable[..., Child], tmp_path: Path, *args: str, timeout: float = 120.0
) -> dict:
    """`delay-comp run ... --json` as a child process; the parsed summary."""
    out = tmp_path / "summary.json"
    child = spawn([*DELAY_COMP, "run", "--json", str(out), *args], name="run")
    rc = child.wait(timeout)
    assert rc == 0, child.tail(60)
    return json.loads(out.read_text())


def test_lockstep_reproduces_offline_simulation(
    spawn: Callable[..., Child], tmp_path: Path
) -> None:
    # a loaded machine can stall the episode's end past the default odometry timeout (0.5 s
    # wall), whose zero command is then one cmd_vel more than status rows: give it room
    summary = run_stack(
        spawn,
        tmp_path,
        "--T",
        "2",
        "--bag-dir",
        str(tmp_path / "bags"),
        "--param",
        "predictor_node:odom_timeout:=5.0",
    )
    bag = Path(summary["bag"])
    data = read_bag_topics(bag, ["odom", "cmd_vel", "applied_cmd", "clock", "predictor/status"])
    reference = simulate(Scenario(T=2.0, x0=(1.0, 1.0, 1.0)))
    n = reference.u.shape[0]
    assert summary["steps"] == n == 2000
    assert len(data["odom"]) == n + 1 and len(data["clock"]) == n + 1
    assert len(data["applied_cmd"]) == n
    # the predictor is stopped when the episode ends: its reply to the final odometry (a command
    # for step n, which is never applied) and that reply's status row may or may not be out
    assert len(data["cmd_vel"]) in (n, n + 1)
    assert len(data["predictor/status"]) in (n, n + 1)
    xs = odom_states(data["odom"])
    assert np.abs(xs - reference.x).max() <= 1e-9
    stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in data["odom"]]
    assert stamps == [k * 1_000_000 for k in range(n + 1)]
    u = np.array([[m.angular.z, m.linear.x] for m in data["cmd_vel"][:n]])
    assert np.abs(u - reference.u).max() <= 1e-9
    applied = np.array([[m.twist.angular.z, m.twist.linear.x] for m in data["applied_cmd"]])
    assert np.abs(applied - reference.applied).max() <= 1e-9
    assert max(summary["max_prediction_error"]) <= 1e-9
    assert summary["simulator_counters"]["misses"] == 0
    assert summary["final_norm"] == pytest.approx(np.linalg.norm(reference.x[-1]), abs=1e-9)


@pytest.mark.timing
def test_realtime_drives_state_down(spawn: Callable[..., Child], tmp_path: Path) -> None:
    summary = run_stack(
        spawn,
        tmp_path,
        "--mode",
        "realtime",
        "--T",
        "3",
        "--no-logger",
        "--param",
        "simulator_node:dt:=0.01",
        "--param",
        "predictor_node:dt:=0.01",
    )
    assert summary["steps"] == 300
    # paced by the wall clock: never faster than 1/dt (beside other load it may run slower)
    assert 0.0 < summary["steps_per_s"] <= 110.0, summary
    assert summary["final_norm"] < 0.6 * np.sqrt(3.0), summary
    # under load ticks can be late; the loop must still work
    assert summary["simulator_counters"]["late"] <= 150, summary


def test_parameter_file_is_honoured(
    spawn: Callable[..., Child], tmp_path: Path, repo_root: Path
) -> None:
    text = (repo_root / "config" / "paper_scenario.yaml").read_text()
    text = text.replace("x0: [1.0, 1.0, 1.0]", "x0: [0.5, -0.3, 0.2]")
    text = text.replace("delays: [0.25, 0.6]", "delays: [0.1, 0.2]")
    assert text.count("[0.1, 0.2]") == 2 and "[0.5, -0.3, 0.2]" in text
    config = tmp_path / "scenario.yaml"
    config.write_text(text)
    summary = run_stack(spawn, tmp_path, "--config", str(config), "--T", "0.5", "--no-logger")
    reference = simulate(Scenario(T=0.5, x0=(0.5, -0.3, 0.2), delays=(0.1, 0.2)))
    assert summary["steps"] == 500
    assert summary["final_norm"] == pytest.approx(np.linalg.norm(reference.x[-1]), rel=1e-5)
    default = simulate(Scenario(T=0.5, x0=(0.5, -0.3, 0.2)))
    assert abs(np.linalg.norm(default.x[-1]) - summary["final_norm"]) > 1e-3


BAD_PARAMETERS = [
    ("predictor_node", "odom_timeout:=-1.0", "odom_timeout"),
    ("predictor_node", "predictor:=magic", "predictor"),
    ("simulator_node", "dt:=5.0", "dt"),
    ("simulator_node", "delays:=[0.6,0.25]", "delays"),
    ("simulator_node", "x0:=[1.0,2.0]", "x0"),
]


def test_bad_parameter_is_rejected_naming_it(
    spawn: Callable[..., Child], node_cmd: Callable[..., list[str]]
) -> None:
    # every case at once (one process each, started together): each must exit on its own
    children = [
        (spawn(node_cmd(exe, "--ros-args", "-p", override), name=f"{exe}-{i}"), name)
        for i, (exe, override, name) in enumerate(BAD_PARAMETERS)
    ]
    for child, name in children:
        assert child.wait(120) == 2, child.tail()
        lines = [line for line in child.output().splitlines() if line.startswith("error:")]
        assert len(lines) == 1 and f"parameter '{name}'" in lines[0], child.output()
        assert "Traceback" not in child.output()


def test_live_parameters_are_validated(
    spawn: Callable[..., Child],
    node_cmd: Callable[..., list[str]],
    ros_env: dict[str, str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import rclpy
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    child = spawn(node_cmd("predictor_node"), name="predictor")
    child.wait_for(r"predictor_node ready", timeout=60)
    for key in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "AMENT_PREFIX_PATH"):
        monkeypatch.setenv(key, ros_env[key])
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(ros_env["ROS_DOMAIN_ID"]))
    try:
        node = rclpy.create_node("parameter_probe", context=context)
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        executor.add_node(node)
        client = AsyncParameterClient(node, "predictor_node")
        assert client.wait_for_services(timeout_sec=30.0)

        def set_one(name: str, value: object) -> tuple[bool, str]:
            future = client.set_parameters([Parameter(name, value=value)])
            executor.spin_until_future_complete(future, timeout_sec=30.0)
            result = future.result().results[0]
            return result.successful, result.reason

        ok, reason = set_one("predictor", "magic")
        assert not ok and "parameter 'predictor'" in reason and "exact" in reason
        ok, reason = set_one("max_v", -1.0)
        assert not ok and "max_v" in reason
        ok, reason = set_one("dt", 0.01)
        assert not ok and "read-only" in reason
        ok, reason = set_one("predictor", "fixed_point")
        assert ok, reason
        ok, reason = set_one("max_v", 0.5)
        assert ok, reason
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    child.wait_for(r"predictor switched to fixed_point", timeout=10)
    assert child.stop(10) == 0, child.tail()


def test_spawn_cleans_up_children(spawn: Callable[..., Child]) -> None:
    child = spawn([sys.executable, "-c", "import time; time.sleep(60)"], name="sleeper")
    assert child.alive
    assert child.stop(timeout=2) != 0
    assert not child.alive


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["--config", "no/such/file.yaml"], "--config: no/such/file.yaml does not exist"),
        (["--T", "-1"], "--T: -1.0 not accepted"),
        (["--param", "odom_timeout=1"], "--param: 'odom_timeout=1' not accepted"),
    ],
)
def test_run_rejects_bad_options(args: list[str], expected: str, tmp_path: Path) -> None:
    import subprocess

    proc = subprocess.run(
        [*DELAY_COMP, "run", "--no-logger", *args],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=tmp_path,
    )
    assert proc.returncode == 2, proc.stderr
    assert expected in proc.stderr and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


CHAIN3 = """
simulator_node:
  ros__parameters: {system: chain3, dt: 0.001, delays: [0.1, 0.25, 0.4], T: 1.0,
                    x0: [1.0, -0.5, 0.8], initial_history: [0.0, 0.0, 0.0]}
predictor_node:
  ros__parameters: {system: chain3, controller: chain3, dt: 0.001, delays: [0.1, 0.25, 0.4],
                    initial_history: [0.0, 0.0, 0.0], use_sim_time: true}
logger_node:
  ros__parameters:
    topics: ["odom:nav_msgs/msg/Odometry", "cmd_vel:geometry_msgs/msg/Twist",
             "predictor/status:std_msgs/msg/Float64MultiArray"]
"""


def test_lockstep_three_inputs_reproduces_offline(
    spawn: Callable[..., Child], tmp_path: Path
) -> None:
    config = tmp_path / "chain3.yaml"
    config.write_text(CHAIN3)
    summary = run_stack(spawn, tmp_path, "--config", str(config), "--bag-dir", str(tmp_path))
    data = read_bag_topics(Path(summary["bag"]), ["odom", "cmd_vel"])
    reference = simulate(Scenario(system="chain3", T=1.0))
    xs = odom_states(data["odom"])
    assert xs.shape == reference.x.shape
    assert np.abs(xs - reference.x).max() <= 1e-9
    u = np.array([[m.angular.z, m.linear.x, m.linear.y] for m in data["cmd_vel"][:1000]])
    assert np.abs(u - reference.u).max() <= 1e-9
    assert len(summary["max_prediction_error"]) == 3
    assert max(summary["max_prediction_error"]) <= 1e-9
