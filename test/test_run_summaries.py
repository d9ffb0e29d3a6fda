"""``delay-comp run`` reads the nodes' summary files (no ROS: stand-in child processes)."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import pytest

from delay_comp_ros.cli import run as cli_run
from delay_comp_ros.cli.processes import NodeProcess, in_state, read_summary

WRITER = """
import json, os, sys, time
path, delay = sys.argv[1], float(sys.argv[2])
for state in sys.argv[3:]:
    time.sleep(delay)
    with open(path + ".tmp", "w") as fh:
        json.dump(json.loads(state), fh)
    os.replace(path + ".tmp", path)
print("wrote", len(sys.argv) - 3, "states", flush=True)
time.sleep(float(os.environ.get("LINGER", "0")))
"""


def _child(folder: Path, delay: float, *states: dict, linger: float = 0.0) -> NodeProcess:
    folder.mkdir(exist_ok=True)
    summary = folder / "node.json"
    cmd = [sys.executable, "-c", WRITER, str(summary), str(delay)]
    cmd += [json.dumps(s) for s in states]
    env = {"LINGER": str(linger), "PATH": "/usr/bin:/bin"}
    return NodeProcess("node", cmd, folder / "node.log", env, summary)


def test_missing_half_written_or_other_files_are_not_yet(tmp_path: Path) -> None:
    path = tmp_path / "s.json"
    assert read_summary(path) is None
    path.write_text('{"node": "simulator_node", "sta')
    assert read_summary(path) is None
    path.write_text("[1, 2]")
    assert read_summary(path) is None
    path.write_text('{"node": "simulator_node", "state": "ready"}')
    assert read_summary(path) == {"node": "simulator_node", "state": "ready"}


def test_wait_summary_follows_the_states(tmp_path: Path) -> None:
    child = _child(tmp_path, 0.2, {"state": "ready"}, {"state": "done", "steps": 3}, linger=5.0)
    try:
        assert child.wait_summary(in_state("ready", "done"), 30) is not None
        done = child.wait_summary(in_state("done"), 30)
        assert done == {"state": "done", "steps": 3}
        assert child.proc.poll() is None  # found while the process still runs
    finally:
        child.stop(5)
    assert "wrote 2 states" in child.output()


def test_wait_summary_gives_up_when_the_process_exits(tmp_path: Path) -> None:
    child = _child(tmp_path, 0.0, {"state": "ready"})
    start = time.monotonic()
    assert child.wait_summary(in_state("done"), 30) is None
    assert time.monotonic() - start < 20
    assert child.stop(5) == 0


def test_episode_figures_come_from_the_simulator_summary() -> None:
    done = {
        "node": "simulator_node",
        "state": "done",
        "steps": 2000,
        "wall_s": 4.0,
        "steps_per_s": 500.0,
        "counters": {"misses": 0, "late": 0},
        "round_trip_ms_mean": 1.5,
        "round_trip_ms_max": 9.0,
        "final_norm": 0.25,
    }
    figures = cli_run.episode_figures(done)
    assert figures == {
        "steps": 2000,
        "wall_s": 4.0,
        "steps_per_s": 500.0,
        "final_norm_log": 0.25,
        "simulator_counters": {"misses": 0, "late": 0},
        "round_trip_ms_mean": 1.5,
        "round_trip_ms_max": 9.0,
    }


def test_logger_matching_is_read_from_its_summary(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    recording = {
        "node": "logger_node",
        "state": "recording",
        "topics": ["/odom", "/cmd_vel", "/predictor/status"],
    }
    child = _child(
        tmp_path,
        0.1,
        {**recording, "matched": {"/odom": 0, "/cmd_vel": 0, "/predictor/status": 0}},
        {**recording, "matched": {"/odom": 1, "/cmd_vel": 1, "/predictor/status": 1}},
        linger=5.0,
    )
    try:
        assert child.wait_summary(in_state("recording"), 30) is not None
        cli_run.wait_logger_matched(child, cli_run.PREDICTOR_TOPICS, 30.0)
        assert "warning" not in capsys.readouterr().err
        cli_run.wait_logger_matched(child, ("cmd_vel", "elsewhere"), 0.2)
        assert "warning" not in capsys.readouterr().err  # the logger does not record it
    finally:
        child.stop(5)
    stale = _child(
        tmp_path / "stale", 0.0, {**recording, "matched": {"/cmd_vel": 1, "/predictor/status": 0}}
    )
    assert stale.wait_summary(in_state("recording"), 30) is not None
    cli_run.wait_logger_matched(stale, cli_run.PREDICTOR_TOPICS, 0.2)
    err = capsys.readouterr().err
    assert "has not matched predictor/status" in err and "cmd_vel" not in err
    stale.stop(5)


def test_logger_matching_under_a_namespace(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    topics = ["/robot/odom", "/robot/cmd_vel", "/robot/predictor/status"]
    child = _child(
        tmp_path,
        0.0,
        {"state": "recording", "topics": topics, "matched": dict.fromkeys(topics, 1)},
    )
    assert child.wait_summary(in_state("recording"), 30) is not None
    cli_run.wait_logger_matched(child, cli_run.PREDICTOR_TOPICS, 5.0)
    assert "warning" not in capsys.readouterr().err
    child.stop(5)


def test_run_refuses_an_existing_bag_before_starting_a_node(tmp_path: Path) -> None:
    """The logger never overwrites a bag: ``run`` says so in one line (exit 2), nothing starts."""
    import subprocess

    (tmp_path / "taken").mkdir()
    (tmp_path / "taken" / "metadata.yaml").write_text("kept\n")
    cmd = [sys.executable, "-m", "delay_comp_ros.cli", "run", "--T", "1"]
    cmd += ["--bag-dir", str(tmp_path), "--bag-name", "taken"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2, done.stderr
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "exists already; give another --bag-name" in lines[0], lines
    assert (tmp_path / "taken" / "metadata.yaml").read_text() == "kept\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["taken"]
    (tmp_path / "fleet_robot1").mkdir()  # one robot's bag of a fleet run
    fleet = [*cmd[:-1], "fleet", "--robots", "2"]
    done = subprocess.run(fleet, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and "fleet_robot1 exists already" in done.stderr, done.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fleet_robot1", "taken"]
