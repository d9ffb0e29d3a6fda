"""Recordings of the real stack (simulator, predictor, logger in lockstep over DDS).

One 1 s episode of the paper scenario is recorded once for the module; on it: the report's numbers
match the offline simulation, replay reproduces the live predictions, and bag_player_node drives
a fresh predictor node to the same commands.
"""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from conftest import Child, ros_environment

from delay_comp_ros.cli.processes import cleanup_shm, shm_files
from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import simulate
from delay_comp_ros.recording.run import read_run

pytestmark = pytest.mark.ros

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "config" / "paper_scenario.yaml"
T = 1.0


class Stack:
    """Children of one ROS domain, stopped at teardown."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.env = ros_environment(root / "ros_log")
        self.children: list[Child] = []

    def start(self, name: str, module: str, *args: str) -> Child:
        log = self.root / f"{name}.log"
        with log.open("wb") as fh:
            proc = subprocess.Popen(
                [sys.executable, "-m", module, "--ros-args", *args],
                stdout=fh,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                env=self.env,
                cwd=REPO,
                start_new_session=True,
            )
        child = Child(name, proc, log)
        self.children.append(child)
        return child

    def node(self, name: str, exe: str, *args: str) -> Child:
        return self.start(name, f"delay_comp_ros.nodes.{exe}", *args)

    def stop_all(self) -> None:
        for child in reversed(self.children):
            child.stop(timeout=5.0)


@pytest.fixture(scope="module")
def stack_root(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    before = shm_files()
    root = tmp_path_factory.mktemp("stack")
    yield root
    cleanup_shm(before)


@pytest.fixture(scope="module")
def live_bag(stack_root: Path) -> Path:
    stack = Stack(stack_root / "procs_live")
    try:
        logger = stack.node(
            "logger",
            "logger_node",
            "--params-file",
            str(CONFIG),
            "-p",
            f"output_dir:={stack_root / 'bags'}",
            "-p",
            "bag_name:=live",
        )
        pred = stack.node("predictor", "predictor_node", "--params-file", str(CONFIG))
        logger.wait_for("recording", 30)
        pred.wait_for("ready", 60)
        for topic in ("/cmd_vel", "/prediction_1", "/prediction_2", "/predictor/status"):
            logger.wait_for(f"{topic}: 1 publisher", 30)  # the predictor is matched
        sim = stack.node(
            "simulator",
            "simulator_node",
            "--params-file",
            str(CONFIG),
            "-p",
            f"T:={T}",
            "-p",
            "wait_for_subscribers:=2",
        )
        assert sim.wait(120) == 0, sim.tail()
        print(sim.output().strip().splitlines()[-1])
        assert logger.stop(15) == 0, logger.tail()
    finally:
        stack.stop_all()
    return stack_root / "bags" / "live"


def cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "delay_comp_ros.cli", *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=240,
    )


def test_report_of_a_stack_recording_matches_offline(live_bag: Path, tmp_path: Path) -> None:
    ref = simulate(Scenario(T=T))
    run = read_run(live_bag)
    assert run.odom.values.shape == ref.x.shape
    err = float(np.abs(run.odom.values - ref.x).max())
    print(f"stack vs offline: max state difference {err:.3g} over {ref.x.shape[0]} steps")
    assert err < 1e-9
    res = cli("report", str(live_bag), "--out", str(tmp_path / "report"))
    assert res.returncode == 0, res.stderr
    print(res.stdout.strip())
    fig = json.loads((tmp_path / "report" / "report.json").read_text())
    summary = ref.summary()
    assert abs(fig["final_norm"] - summary["final_norm"]) < 1e-9
    assert abs(fig["l2"] - summary["l2"]) < 1e-9
    assert max(fig["max_prediction_error"]) < 1e-9
    assert fig["compute_ms"]["max"] > 0 and fig["steps_per_s"] > 0
    for name in ("states", "commands", "predictions", "prediction_errors", "timing"):
        assert (tmp_path / "report" / f"{name}.png").stat().st_size > 5000


def test_replay_with_the_live_predictor_reproduces_its_predictions(
    live_bag: Path, tmp_path: Path
) -> None:
    res = cli("replay", str(live_bag), "--predictor", "exact", "--out", str(tmp_path))
    assert res.returncode == 0, res.stderr
    fig = json.loads((tmp_path / "replay.json").read_text())
    print(
        f"replay vs live: max |P - P_live| {fig['max_abs_diff_to_live']} "
        f"over {fig['compared_to_live']} predictions"
    )
    assert min(fig["compared_to_live"]) >= int(T / 1e-3)
    assert max(fig["max_abs_diff_to_live"]) < 1e-9


def test_player_drives_a_predictor_to_the_original_commands(
    live_bag: Path, stack_root: Path
) -> None:
    stack = Stack(stack_root / "procs_replayed")
    try:
        logger = stack.node(
            "logger",
            "logger_node",
            "-p",
            f"output_dir:={stack_root / 'bags'}",
            "-p",
            "bag_name:=replayed",
            "-p",
            "topics:=['cmd_vel:geometry_msgs/msg/Twist']",
        )
        pred = stack.node("predictor", "predictor_node", "--params-file", str(CONFIG))
        logger.wait_for("recording", 30)
        pred.wait_for("ready", 60)
        logger.wait_for("/cmd_vel: 1 publisher", 30)
        player = stack.node(
            "player",
            "bag_player_node",
            "-p",
            f"bag:={live_bag}",
            "-p",
            "topics:=['/odom', '/clock']",
            "-p",
            "rate:=0.0",
            "-p",
            "lockstep_reply:=cmd_vel:geometry_msgs/msg/Twist",
            "-p",
            "wait_for_subscribers:=1",
        )
        assert player.wait(120) == 0, player.tail()
        print(player.output().strip().splitlines()[-1])
        assert "0 replies missed" in player.output()
        pred.stop(10)
        assert logger.stop(15) == 0, logger.tail()
    finally:
        stack.stop_all()
    original = read_run(live_bag).cmd.values
    from delay_comp_ros.recording.messages import iter_messages

    replayed = np.array(
        [
            (m.angular.z, m.linear.x)
            for _, _, m in iter_messages(stack_root / "bags" / "replayed", ["/cmd_vel"])
        ]
    )
    steps = int(T / 1e-3) + 1
    print(
        f"player-driven predictor: {len(replayed)} commands, max difference to the original "
        f"{np.abs(replayed[:steps] - original[:steps]).max():.3g}"
    )
    assert len(replayed) >= steps
    np.testing.assert_array_equal(replayed[:steps], original[:steps])


def test_player_paces_by_rate_and_selects_topics(live_bag: Path, stack_root: Path) -> None:
    import re

    from delay_comp_ros.recording.messages import bag_topics, iter_messages

    stamps = [s for _, s, _ in iter_messages(live_bag, ["/odom"])]
    span = (stamps[-1] - stamps[0]) / 1e9
    stack = Stack(stack_root / "procs_rate")
    try:
        player = stack.node(
            "player",
            "bag_player_node",
            "-p",
            f"bag:={live_bag}",
            "-p",
            "topics:=['/odom', '/clock']",
            "-p",
            "exclude:=['/clock']",
            "-p",
            "rate:=2.0",
            "-p",
            "wait_for_subscribers:=0",
        )
        assert player.wait(60) == 0, player.tail()
    finally:
        stack.stop_all()
    played = re.search(r"played (\d+) messages in ([\d.]+) s", player.output())
    assert played, player.tail()
    count, elapsed = int(played[1]), float(played[2])
    print(f"player at rate 2: {count} messages in {elapsed:.2f} s (recording span {span:.2f} s)")
    assert count == bag_topics(live_bag)["/odom"][1]
    assert elapsed >= 0.9 * span / 2.0
