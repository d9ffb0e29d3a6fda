"""``delay-comp excite --ros``: the excitation sent to a robot's cmd_vel over real DDS.

The robot is a real simulator_node (realtime, stamped commands, the kinematic plant behind
delays of 0.25 / 0.6 s); the experiment runs as its own process, writes its bag, and identify
reads the bag back: the dead times as the simulator applies them. Without a robot nothing is
sent and nothing written; a robot whose odometry stops, or Ctrl-C, gets a zero command and the
bag keeps what was recorded; options that set a simulated truth are refused in one line.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from delay_comp_ros.cli import main
from delay_comp_ros.recording.run import read_run

pytestmark = pytest.mark.ros

DELAYS = (0.25, 0.6)


def simulator(node_cmd: Any, T: float) -> list[str]:  # noqa: N803
    """simulator_node in realtime, stamped commands, the delays above, for T s."""
    return node_cmd(
        "simulator_node",
        "--ros-args",
        "-p", "mode:=realtime",
        "-p", "dt:=0.01",
        "-p", f"T:={T}",
        "-p", "use_stamped_cmd:=true",
        "-p", f"delays:=[{DELAYS[0]}, {DELAYS[1]}]",
        "-p", "wait_for_subscribers:=1",
    )  # fmt: skip


def excite(ros_env: dict[str, str], out: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    """delay-comp excite --ros as its own process."""
    cmd = [sys.executable, "-m", "delay_comp_ros.cli", "excite", "--ros", "--out", str(out)]
    return subprocess.run(
        [*cmd, *extra], env=ros_env, capture_output=True, text=True, timeout=120, check=False
    )


def test_the_experiment_over_ros_is_what_identify_reads(
    tmp_path: Path, ros_env: dict[str, str], spawn: Any, node_cmd: Any
) -> None:
    sim = spawn(simulator(node_cmd, 30.0), name="simulator")
    out = tmp_path / "excite"
    proc = excite(ros_env, out, "--use-sim-time", "--T", "6", "--tail-s", "1")
    assert proc.returncode == 0, proc.stdout + proc.stderr + sim.tail()
    assert "600 of 600 steps sent over ROS" in proc.stdout, proc.stdout
    run = read_run(out)
    # 600 steps, 100 zeros of the tail, one zero at the end: as sent, in order, zero last
    assert run.cmd.t.shape[0] == 701
    np.testing.assert_allclose(np.diff(run.cmd.t), 0.01, atol=1e-9)  # stamped on the grid
    np.testing.assert_array_equal(run.cmd.values[-101:], 0.0)
    assert np.abs(run.cmd.values[:600]).max() > 0.3
    report = tmp_path / "identify.json"
    assert main(["identify", str(out), "--json", str(report)]) == 0
    found = json.loads(report.read_text())
    assert found["command_times"] == "stamps"
    for entry, d in zip(found["inputs"], DELAYS, strict=True):
        assert abs(entry["delay_s"] - d) <= 2e-3, entry
        assert entry["fit_r2"] > 0.99, entry


def test_no_robot_sends_nothing_and_writes_nothing(tmp_path: Path, ros_env: dict[str, str]) -> None:
    out = tmp_path / "excite"
    proc = excite(ros_env, out, "--T", "2", "--wait-s", "1")
    assert proc.returncode == 1
    assert "nothing sent, nothing written" in proc.stdout
    assert len(proc.stdout.strip().splitlines()) == 1
    assert not out.exists()


def test_odometry_that_stops_ends_the_run_with_a_zero_and_keeps_the_bag(
    tmp_path: Path, ros_env: dict[str, str], spawn: Any, node_cmd: Any
) -> None:
    spawn(simulator(node_cmd, 2.0), name="simulator")  # its episode ends before the experiment
    out = tmp_path / "excite"
    proc = excite(ros_env, out, "--use-sim-time", "--T", "10", "--odom-timeout", "0.3")
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "odom_lost" in proc.stdout and "the bag keeps what was recorded" in proc.stdout
    run = read_run(out)
    assert 0 < run.cmd.t.shape[0] < 1000
    np.testing.assert_array_equal(run.cmd.values[-1], 0.0)
    assert run.odom.t.shape[0] > 50


def test_ctrl_c_sends_zero_and_keeps_the_bag(
    tmp_path: Path, ros_env: dict[str, str], spawn: Any, node_cmd: Any
) -> None:
    sim = spawn(simulator(node_cmd, 60.0), name="simulator")
    out = tmp_path / "excite"
    cmd = [sys.executable, "-m", "delay_comp_ros.cli", "excite", "--ros", "--out", str(out)]
    proc = subprocess.Popen(
        [*cmd, "--use-sim-time", "--T", "30"], env=ros_env, stdout=subprocess.PIPE, text=True
    )
    sim.wait_for(r"simulator_node ready", 60)  # it has seen the experiment's node
    time.sleep(2.0)  # sending or still waiting for odometry: either way the stop is the same
    proc.send_signal(signal.SIGINT)
    stdout, _ = proc.communicate(timeout=30)
    assert proc.returncode == 1, stdout
    assert "interrupted" in stdout and "zero sent" in stdout, stdout
    run = read_run(out, require=("cmd",))
    assert run.cmd.t.shape[0] < 3000  # stopped before the plan's end
    np.testing.assert_array_equal(run.cmd.values[-5:], 0.0)  # the zeros of the stop


@pytest.mark.parametrize(
    "flags",
    [["--delays", "0.2,0.5"], ["--plant", "husky"], ["--noise", "0.1"], ["--wait-s", "0"]],
)
def test_truth_options_and_bad_waits_refused_with_ros(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], flags: list[str]
) -> None:
    out = tmp_path / "excite"
    assert main(["excite", "--ros", "--out", str(out), *flags]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not accepted" in err[0], err
    assert not out.exists()
