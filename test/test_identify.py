"""delay-comp identify: delays from commands and odometry of real bags (MCAP and SQLite 3)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from delay_comp_ros.cli import main
from delay_comp_ros.cli.run_plan import load_config
from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import SimResult, simulate
from delay_comp_ros.recording.identify import identify
from delay_comp_ros.recording.run import read_run
from delay_comp_ros.recording.synthetic import simulate_lagged, write_simulation_bag

DT = 0.01
DELAYS = (0.13, 0.37)


@pytest.fixture(scope="module")
def loop() -> SimResult:
    return simulate(Scenario(delays=DELAYS, dt=DT, T=3.0))


@pytest.fixture(scope="module")
def bag(loop: SimResult, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_simulation_bag(tmp_path_factory.mktemp("identify") / "a", loop)


def _steps(result: object) -> list[int]:
    return [e.steps for e in result.inputs]  # type: ignore[attr-defined]


def test_twist_gives_the_exact_step(bag: Path) -> None:
    result = identify(read_run(bag))
    assert [e.source for e in result.inputs] == ["twist", "twist"]
    assert _steps(result) == [13, 37]
    assert result.delays == pytest.approx(DELAYS, abs=1e-9)
    assert all(e.fit > 1 - 1e-9 and e.std < 1e-12 for e in result.inputs)
    assert not result.reasons


def test_sqlite3_bag_reads_the_same(tmp_path: Path, loop: SimResult, bag: Path) -> None:
    mcap = identify(read_run(bag))
    db3 = write_simulation_bag(tmp_path / "s", loop, storage="sqlite3")
    assert list(db3.glob("*.db3")) and not list(db3.glob("*.mcap"))
    sqlite = identify(read_run(db3))
    assert sqlite.delays == mcap.delays
    assert [e.fit for e in sqlite.inputs] == [e.fit for e in mcap.inputs]


def test_pose_only_at_a_lower_rate_with_the_disturbance(tmp_path: Path) -> None:
    noisy = simulate(Scenario(delays=DELAYS, dt=DT, T=3.0, noise=0.2, seed=3))
    bag = write_simulation_bag(tmp_path / "b", noisy, odom_every=2, twist=False, stamped_cmd=True)
    result = identify(read_run(bag))
    assert [e.source for e in result.inputs] == ["pose", "pose"]
    assert result.cmd_times == "stamps"
    for e, d in zip(result.inputs, DELAYS, strict=True):
        assert abs(e.delay_fine - d) <= 2 * DT
        assert e.fit > 0.9


def test_first_order_lag(tmp_path: Path) -> None:
    lagged = simulate_lagged(Scenario(delays=DELAYS, dt=DT, T=3.0), (0.05, 0.05))
    run = read_run(write_simulation_bag(tmp_path / "c", lagged))
    result = identify(run, lag=True)
    for e, d in zip(result.inputs, DELAYS, strict=True):
        assert abs(e.delay_fine - d) <= 2 * DT
        assert e.lag == pytest.approx(0.05, rel=0.2)
    plain = identify(run)  # without a lag model the lag shows as extra dead time
    assert all(e.delay > d for e, d in zip(plain.inputs, DELAYS, strict=True))


def test_cli_writes_yaml_plot_and_json(tmp_path: Path, bag: Path, capsys) -> None:  # noqa: ANN001
    out = tmp_path / "robot.yaml"
    code = main(
        [
            "identify",
            str(bag),
            "--topic",
            "cmd=/cmd_vel",
            "--yaml",
            str(out),
            "--plot",
            str(tmp_path / "cost.png"),
            "--json",
            str(tmp_path / "id.json"),
        ]
    )
    assert code == 0
    text = capsys.readouterr().out
    assert "input 1 (omega): dead time 0.1300 s (13 steps" in text
    assert "input 2 (v): dead time 0.3700 s (37 steps" in text
    params = load_config(out)  # what delay-comp run --config reads
    assert params["simulator_node"]["delays"] == [0.13, 0.37]
    assert params["predictor_node"]["delays"] == [0.13, 0.37]
    assert (tmp_path / "cost.png").stat().st_size > 1000
    figures = json.loads((tmp_path / "id.json").read_text())
    assert [i["steps"] for i in figures["inputs"]] == [13, 37]
    assert yaml.safe_load(out.read_text())["predictor_node"]["ros__parameters"]["dt"] == 0.001


def _bag_of(tmp_path: Path, name: str, loop: SimResult, u: np.ndarray, x: np.ndarray) -> Path:
    fake = SimResult(loop.t, x, u, u, loop.P, loop.delays)
    return write_simulation_bag(tmp_path / name, fake)


def test_constant_commands_give_one_line_and_exit_2(
    tmp_path: Path,
    loop: SimResult,
    capsys,  # noqa: ANN001
) -> None:
    u = loop.u.copy()
    u[:, 0] = 0.3  # input 1 constant, input 2 as recorded
    bag = _bag_of(tmp_path, "const", loop, u, loop.x)
    assert main(["identify", str(bag), "--yaml", str(tmp_path / "no.yaml")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "input 1 (omega): the commands are constant (0.3 throughout)" in err[0]
    assert "input 2" not in err[0]
    assert not (tmp_path / "no.yaml").exists()


def test_still_robot_gives_one_line_and_exit_2(
    tmp_path: Path,
    loop: SimResult,
    capsys,  # noqa: ANN001
) -> None:
    still = np.broadcast_to(loop.x[0], loop.x.shape).copy()
    bag = _bag_of(tmp_path, "still", loop, loop.u, still)
    assert main(["identify", str(bag), "--source", "pose"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "input 1 (omega): the robot never moved in omega" in err[0]
    assert "input 2 (v): the robot never moved in v" in err[0]
    assert math.isnan(identify(read_run(bag), source="pose").inputs[0].delay)


def test_a_twist_the_pose_does_not_confirm_is_named(
    tmp_path: Path, loop: SimResult, bag: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A twist that says the base turns twice what its poses show (a skid-steer's wheel
    odometry) gets a note naming the input and --source pose; a consistent one gets none."""
    from dataclasses import replace

    from delay_comp_ros.recording.identify_signals import twist_vs_pose

    assert twist_vs_pose(read_run(bag)) == pytest.approx([1.0, 1.0], abs=0.02)
    assert main(["identify", str(bag)]) == 0
    assert "note:" not in capsys.readouterr().out
    wheels = np.asarray(loop.applied) * np.array([2.0, 1.0])  # the yaw rate the wheels report
    skid = write_simulation_bag(tmp_path / "skid", replace(loop, extra={"velocity": wheels}))
    assert twist_vs_pose(read_run(skid)) == pytest.approx([0.5, 1.0], abs=0.02)
    report = tmp_path / "skid.json"
    assert main(["identify", str(skid), "--json", str(report)]) == 0
    notes = [line for line in capsys.readouterr().out.splitlines() if "note:" in line]
    assert len(notes) == 1 and "(omega)" in notes[0] and "--source pose" in notes[0], notes
    gains = json.loads(report.read_text())["twist_vs_pose_gain"]  # the same gains in the JSON
    assert gains == pytest.approx([0.5, 1.0], abs=0.02)
