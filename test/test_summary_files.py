"""Summary files of the simulator, logger and bag player nodes (real processes)."""

from __future__ import annotations

import json
import signal
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from conftest import Child

from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import simulate
from delay_comp_ros.recording.synthetic import write_simulation_bag

pytestmark = pytest.mark.ros


def _read(path: Path) -> dict[str, Any]:
    data: dict[str, Any] = json.loads(path.read_text())
    return data


def test_simulator_writes_ready_then_done(
    spawn: Callable[..., Child], node_cmd: Callable[..., list[str]], tmp_path: Path
) -> None:
    summary = tmp_path / "simulator_node.json"
    args = ("T:=0.02", "wait_for_subscribers:=0", "lockstep_timeout:=0.01")
    child = spawn(
        node_cmd(
            "simulator_node",
            "--ros-args",
            *(a for p in args for a in ("-p", p)),
            "-p",
            f"summary_file:={summary}",
        ),
        name="simulator",
    )
    assert child.wait(60) == 0, child.tail()
    data = _read(summary)
    assert data["node"] == "simulator_node" and data["state"] == "done"
    assert data["steps"] == 20 and data["counters"]["misses"] == 20
    assert data["final_norm"] > 0 and data["steps_per_s"] > 0 and data["wall_s"] > 0
    assert {"round_trip_ms_mean", "round_trip_ms_max"} <= set(data)
    assert not summary.with_name(summary.name + ".tmp").exists()


def test_logger_records_every_prediction_of_the_system_and_summarises(
    spawn: Callable[..., Child], node_cmd: Callable[..., list[str]], tmp_path: Path
) -> None:
    summary = tmp_path / "logger_node.json"
    child = spawn(
        node_cmd(
            "logger_node",
            "--ros-args",
            "-p",
            f"output_dir:={tmp_path / 'bags'}",
            "-p",
            "bag_name:=run",
            "-p",
            "system:=chain3",
            "-p",
            f"summary_file:={summary}",
        ),
        name="logger",
    )
    child.wait_for(r"recording 13 topics", 30)  # 10, plus goal and reference topics
    data = _read(summary)
    assert data["state"] == "recording"
    expected = ["/prediction_1", "/prediction_2", "/prediction_3", "/predictor/status"]
    assert all(t in data["topics"] for t in expected), data
    assert "/prediction_4" not in data["topics"] and "/odom" in data["matched"]
    child.proc.send_signal(signal.SIGINT)
    assert child.wait(20) == 0, child.tail()
    data = _read(summary)
    assert data["state"] == "stopped" and data["bag"] == str(tmp_path / "bags" / "run")
    assert "/prediction_3" in data["messages"]


def test_logger_default_topics_for_the_unicycle(
    spawn: Callable[..., Child], node_cmd: Callable[..., list[str]], tmp_path: Path
) -> None:
    out = tmp_path / "bags"
    child = spawn(
        node_cmd("logger_node", "--ros-args", "-p", f"output_dir:={out}", "-p", "bag_name:=run"),
        name="logger",
    )
    child.wait_for(r"recording 12 topics", 30)
    assert child.stop(20) == 0, child.tail()
    meta = (out / "run" / "metadata.yaml").read_text()
    assert "/prediction_2" in meta and "/prediction_3" not in meta
    assert "/predictor/delay_estimate" in meta


def test_bag_player_writes_done(
    spawn: Callable[..., Child], node_cmd: Callable[..., list[str]], tmp_path: Path
) -> None:
    bag = write_simulation_bag(tmp_path / "bag", simulate(Scenario(T=0.01)))
    summary = tmp_path / "bag_player_node.json"
    child = spawn(
        node_cmd(
            "bag_player_node",
            "--ros-args",
            "-p",
            f"bag:={bag}",
            "-p",
            "rate:=0.0",
            "-p",
            "wait_for_subscribers:=0",
            "-p",
            f"summary_file:={summary}",
        ),
        name="player",
    )
    assert child.wait(60) == 0, child.tail()
    data = _read(summary)
    assert data == {"node": "bag_player_node", "state": "done", "messages": data["messages"]}
    assert data["messages"] > 10


def test_bag_player_refuses_a_bad_parameter_in_one_line(
    spawn: Callable[..., Child], node_cmd: Callable[..., list[str]]
) -> None:
    child = spawn(node_cmd("bag_player_node", "--ros-args", "-p", "rate:=-1.0"), name="player")
    assert child.wait(60) == 2, child.tail()
    lines = [line for line in child.output().splitlines() if line.startswith("error:")]
    assert lines == ["error: parameter 'rate': -1.0 not accepted; expected a number in [0, 1000]"]
