"""delay-comp report / replay on a bag written from an offline simulation (CLI in a subprocess)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import SimResult, simulate
from delay_comp_ros.recording.run import read_run
from delay_comp_ros.recording.series import unwrap_yaw
from delay_comp_ros.recording.synthetic import write_simulation_bag
from delay_comp_ros.recording.topics import MissingTopicsError, TopicNames

REPO = Path(__file__).resolve().parents[1]


def cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "delay_comp_ros.cli", *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=240,
    )


@pytest.fixture(scope="module")
def sim() -> SimResult:
    return simulate(Scenario(T=1.0))


@pytest.fixture(scope="module")
def sim_bag(sim: SimResult, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_simulation_bag(tmp_path_factory.mktemp("bags") / "offline", sim)


def _png_ok(path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    assert path.stat().st_size > 5000, path
    img = plt.imread(path)
    assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 300, (path, img.shape)
    assert float(img[..., :3].std()) > 0.01, f"{path} is a blank image"


def test_report_numbers_match_the_offline_simulation(sim, sim_bag, tmp_path):
    out = tmp_path / "report"
    res = cli("report", str(sim_bag), "--out", str(out))
    assert res.returncode == 0, res.stderr
    fig = json.loads((out / "report.json").read_text())
    ref = sim.summary()
    print(
        f"report: final |X| {fig['final_norm']:.12g} (offline {ref['final_norm']:.12g}), "
        f"L2 {fig['l2']:.12g} (offline {ref['l2']:.12g}), max e_i {fig['max_prediction_error']}"
    )
    assert fig["steps"] == sim.x.shape[0]
    assert fig["final_norm"] == pytest.approx(ref["final_norm"], abs=1e-12)
    assert fig["l2"] == pytest.approx(ref["l2"], abs=1e-12)
    assert fig["l2_published_convention"] == pytest.approx(
        ref["l2_published_convention"], abs=1e-12
    )
    assert fig["delays_s"] == [0.25, 0.6]
    np.testing.assert_allclose(fig["max_prediction_error"], ref["max_prediction_error"], atol=1e-12)
    assert fig["messages"]["odom_steps_without_cmd"] == 0
    assert fig["missing_odom_steps"] == 0
    for name in ("states", "commands", "predictions", "prediction_errors", "timing"):
        _png_ok(out / f"{name}.png")
    md = (out / "report.md").read_text()
    assert "![predictions](predictions.png)" in md and "| final_norm |" in md


def test_read_run_arrays_and_both_readers_agree(sim, sim_bag):
    run = read_run(sim_bag)
    np.testing.assert_allclose(run.odom.values, sim.x, atol=1e-15)
    np.testing.assert_array_equal(run.cmd.values, sim.u)
    np.testing.assert_array_equal(run.applied.values, sim.applied)
    assert len(run.predictions) == 2 and run.status.values.shape == (sim.u.shape[0], 5)
    other = read_run(sim_bag, backend="mcap")
    np.testing.assert_array_equal(other.odom.values, run.odom.values)
    np.testing.assert_array_equal(other.predictions[1].values, run.predictions[1].values)


def test_yaw_is_unwrapped():
    yaw = np.array([3.0, 3.1, -3.1, -3.0, 3.1, 2.9])
    np.testing.assert_allclose(
        unwrap_yaw(yaw), [3.0, 3.1, 2 * np.pi - 3.1, 2 * np.pi - 3.0, 3.1, 2.9]
    )


def test_missing_topic_lists_what_is_missing_and_exits_2(sim, tmp_path):
    bag = write_simulation_bag(tmp_path / "no_cmd", sim, skip=("/cmd_vel",))
    res = cli("report", str(bag))
    assert res.returncode == 2
    assert "Traceback" not in res.stderr
    line = res.stderr.strip()
    assert "lacks cmd (/cmd_vel)" in line and "/odom [nav_msgs/msg/Odometry" in line, line
    with pytest.raises(MissingTopicsError) as err:
        read_run(bag, TopicNames.from_overrides(["odom=/robot/odom"]))
    assert err.value.missing == ["odom (/robot/odom)", "cmd (/cmd_vel)"]


def test_remapped_topic_names(sim, tmp_path):
    bag = write_simulation_bag(tmp_path / "offline", sim)
    res = cli("report", str(bag), "--topic", "cmd=/nope")
    assert res.returncode == 2 and "lacks cmd (/nope)" in res.stderr
    res = cli("report", str(bag), "--topic", "bogus=/x")
    assert res.returncode == 2 and "ROLE=TOPIC" in res.stderr


def test_replay_reproduces_the_recorded_predictions(sim_bag, tmp_path):
    out = tmp_path / "replay"
    res = cli("replay", str(sim_bag), "--predictor", "exact", "--out", str(out))
    assert res.returncode == 0, res.stderr
    fig = json.loads((out / "replay.json").read_text())
    print(
        f"replay exact: max |P - P_recorded| {fig['max_abs_diff_to_live']}, "
        f"compared {fig['compared_to_live']}"
    )
    assert fig["compared_to_live"] == [1000, 1000]
    assert max(fig["max_abs_diff_to_live"]) < 1e-9
    _png_ok(out / "replay_errors.png")
    # another predictor on the same recording: the published variant misses X(t + D_2)
    res = cli("replay", str(sim_bag), "--predictor", "published", "--out", str(tmp_path / "pub"))
    assert res.returncode == 0, res.stderr
    pub = json.loads((tmp_path / "pub" / "replay.json").read_text())
    assert pub["max_prediction_error"][0] < 1e-9 < 1e-2 < pub["max_prediction_error"][1]
    res = cli("replay", str(sim_bag), "--predictor", "nonsense")
    assert res.returncode == 2 and "predictor: unknown 'nonsense'" in res.stderr


@pytest.mark.parametrize("skip", [("/predictor/status",), ()], ids=["no-status", "status"])
def test_unstamped_commands_received_before_their_odometry_are_aligned(sim, tmp_path, skip):
    # every command received 1 us before the odometry it answers, and a watchdog's zero command
    # after the last step: commands still land on their own steps, the zero on none
    bag = write_simulation_bag(
        tmp_path / "race", sim, skip=skip, cmd_skew_ns=-1000, trailing_zero_cmd=True
    )
    run = read_run(bag)
    assert run.cmd_alignment == ("status rows" if not skip else "receive time")
    n = sim.u.shape[0]
    np.testing.assert_array_equal(run.steps(run.cmd.t[:n]), np.arange(n))
    assert np.isnan(run.cmd.t[n]) and run.cmd.t.size == n + 1
    res = cli("replay", str(bag), "--predictor", "exact", "--out", str(tmp_path / "r"))
    assert res.returncode == 0, res.stderr
    fig = json.loads((tmp_path / "r" / "replay.json").read_text())
    assert max(fig["max_abs_diff_to_live"]) < 1e-9


def test_per_step_arrays(sim, sim_bag):
    table = read_run(sim_bag).per_step()
    n = sim.u.shape[0]
    np.testing.assert_array_equal(table["k"], np.arange(n + 1))
    np.testing.assert_array_equal(table["cmd"][:n], sim.u)
    assert np.isnan(table["cmd"][n]).all()
    np.testing.assert_allclose(table["P"][:n], sim.P, atol=1e-12)
    assert table["status_labels"] == ["t", "compute_ms", "e_1", "e_2", "fault_flags"]
