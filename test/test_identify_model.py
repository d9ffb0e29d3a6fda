"""identify --robot-model-out: gain, lag, dead time and limits of known actuators; excite; the
robot-model file (round trip, bad input through the CLI, nothing written on failure)."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from delay_comp_ros.cli import main
from delay_comp_ros.core.actuators import ActuatorModel
from delay_comp_ros.core.delays import Delays
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.excitation import Excitation, drive_open_loop
from delay_comp_ros.core.registry import make_system
from delay_comp_ros.core.robot_model import RobotModel
from delay_comp_ros.recording.identify import identify
from delay_comp_ros.recording.identify_forward import PlantInput, Shape, actuator_filter
from delay_comp_ros.recording.run import read_run
from delay_comp_ros.recording.synthetic import write_simulation_bag

DT = 0.01
UNICYCLE = make_system("unicycle")
#: (plant delays, the two inputs' actuators); the excitation reaches |omega| 1.5, |v| 0.5
SETS: dict[str, tuple[tuple[float, float], list[dict[str, Any]]]] = {
    "gain and lag": ((0.13, 0.37), [{"gain": 0.8, "tau": 0.05}, {"gain": 1.2, "tau": 0.3}]),
    "all limits": (
        (0.05, 0.2),
        [
            {"gain": 1.0, "tau": 0.1, "max_rate": 6.0, "max_value": 1.2},
            {"gain": 1.1, "tau": 0.2, "max_rate": 1.5, "max_value": 0.4},
        ],
    ),
    "rate only, no lag": (
        (0.2, 0.2),
        [{"gain": 1.2, "max_rate": 4.0}, {"gain": 0.9, "tau": 0.15, "max_value": 0.35}],
    ),
}
#: dead times off the 10 ms grid (the plant cuts its steps where a command starts to act)
OFF_GRID: dict[str, tuple[tuple[float, float], list[dict[str, Any]]]] = {
    "gain and lag": ((0.137, 0.514), SETS["gain and lag"][1]),
    "rate limit; lag and saturation": ((0.2037, 0.2037), SETS["rate only, no lag"][1]),
    "lag and rate limit": (
        (0.333, 0.3367),
        [{"gain": 1.0, "tau": 0.05, "max_rate": 3.0}, {"gain": 1.0, "tau": 0.1, "max_rate": 1.0}],
    ),
}
LIMITS = ("max_rate", "max_value")


def _bag(
    path: Path,
    delays: tuple[float, ...],
    inputs: list[dict[str, Any]],
    noise: float = 0.0,
    **kwargs: Any,
) -> Path:
    plan = Excitation((1.5, 0.5), T=10.0, dt=DT, seed=1)
    truth = ActuatorModel.from_dict({"inputs": inputs}, 2)
    u = plan.commands()
    result = drive_open_loop(UNICYCLE, Delays(delays, DT), u, truth, noise=noise, seed=2)
    return write_simulation_bag(path, result, stamped_cmd=True, system="unicycle", **kwargs)


def _check(models: list[Any], delays: tuple[float, ...], inputs: list[dict[str, Any]]) -> None:
    for est, d, truth in zip(models, delays, inputs, strict=True):
        p = est.params
        assert abs(p["delay"].value - d) <= 0.002, est.name
        assert p["gain"].value == pytest.approx(truth["gain"], rel=0.02)
        if truth.get("tau"):
            assert p["tau"].value == pytest.approx(truth["tau"], rel=0.1)
        else:
            assert "tau" not in p and any(n.startswith(f"tau of {est.name}") for n in est.notes)
        for key in LIMITS:
            if key in truth:
                assert p[key].value == pytest.approx(truth[key], rel=0.03), (est.name, key)
            else:  # the truth has none: not excited, no value
                assert key not in p and key not in est.entry()
                assert any(n.startswith(f"{key} of {est.name}: not excited") for n in est.notes)
        lo, hi = p["gain"].interval
        assert lo <= hi and est.fit > 0.999


@pytest.mark.parametrize("name", list(SETS))
def test_known_actuators_from_the_twist(tmp_path: Path, name: str) -> None:
    delays, inputs = SETS[name]
    result = identify(read_run(_bag(tmp_path / "b", delays, inputs)), model=True)
    assert not result.reasons and len(result.models) == 2
    _check(result.models, delays, inputs)


def test_known_actuators_from_pose_only_odometry(tmp_path: Path) -> None:
    delays, inputs = SETS["all limits"]
    bag = _bag(tmp_path / "p", delays, inputs, twist=False, odom_every=2)
    result = identify(read_run(bag), model=True)
    assert [e.source for e in result.models] == ["pose", "pose"]
    _check(result.models, delays, inputs)


@pytest.mark.parametrize("name", list(OFF_GRID))
def test_known_actuators_off_the_grid_from_pose_only_odometry(tmp_path: Path, name: str) -> None:
    delays, inputs = OFF_GRID[name]
    result = identify(read_run(_bag(tmp_path / "o", delays, inputs, twist=False)), model=True)
    assert [e.source for e in result.models] == ["pose", "pose"]
    _check(result.models, delays, inputs)


def test_known_actuators_off_the_grid_from_the_twist(tmp_path: Path) -> None:
    delays, inputs = OFF_GRID["lag and rate limit"]
    result = identify(read_run(_bag(tmp_path / "t", delays, inputs)), model=True)
    assert [e.source for e in result.models] == ["twist", "twist"]
    _check(result.models, delays, inputs)


def test_the_forward_model_is_the_plant() -> None:
    """PlantInput predicts what the kinematic plant applies, piece by piece, cut at both
    inputs' dead times (the yaw rate from the poses: its integral over each step)."""
    inputs = SETS["all limits"][1]
    truth = ActuatorModel.from_dict({"inputs": inputs}, 2)
    omega = Shape(0.0, inputs[0]["tau"], inputs[0]["max_rate"], inputs[0]["max_value"])
    u = Excitation((1.5, 0.5), T=3.0, dt=DT, seed=1).commands()
    for delays in ((0.0537, 0.2071), (0.05, 0.2071), (0.0537, 0.2)):
        x = drive_open_loop(UNICYCLE, Delays(delays, DT), u, truth).x
        rate = np.diff(x[:, 2]) / DT
        plant = PlantInput(u[:, 0], DT, 0.0, 0.0, rate.size * DT)
        end, span = np.linspace(DT, rate.size * DT, rate.size), np.full(rate.size, DT)
        cut = plant.predict(
            replace(omega, delay=delays[0]), plant.pieces(delays[0], delays[1:]), end, span
        )
        assert np.max(np.abs(cut - rate)) < 1e-12, delays
        own = plant.predict(replace(omega, delay=delays[0]), plant.pieces(delays[0]), end, span)
        if delays[1] != 0.2:  # the other input's cut matters (a ramp's held values move)
            assert np.max(np.abs(own - rate)) > 1e-3, delays


def test_a_dead_time_the_twist_shows_to_a_period_only(tmp_path: Path) -> None:
    delays = (0.137, 0.514)
    bag = _bag(tmp_path / "d", delays, [{}, {}])
    twist = identify(read_run(bag), model=True).models
    assert [e.params["delay"].value for e in twist] == pytest.approx([0.13, 0.51], abs=1e-9)
    note = "delay of omega: known to a command period only from the twist (one sample a period)"
    assert any(n.startswith(note + ": any dead time from 0.13 to 0.14 s") for n in twist[0].notes)
    pose = identify(read_run(bag), model=True, source="pose").models
    assert [e.params["delay"].value for e in pose] == pytest.approx(delays, abs=1e-6)
    assert not any(n.startswith("delay of") for e in pose for n in e.notes)


def test_pose_only_with_the_disturbance_has_intervals(tmp_path: Path) -> None:
    delays, inputs = SETS["all limits"]
    bag = _bag(tmp_path / "n", delays, inputs, twist=False, odom_every=2, noise=0.02)
    result = identify(read_run(bag), model=True)
    for est, d, truth in zip(result.models, delays, inputs, strict=True):
        assert not est.notes and 0.99 < est.fit < 1.0
        for key, p in est.params.items():
            want = d if key == "delay" else truth[key]
            lo, hi = p.interval
            assert p.std > 0 and lo < hi, (est.name, key)
            assert lo - 2 * (hi - lo) <= want <= hi + 2 * (hi - lo), (est.name, key, p)
            assert abs(p.value - want) <= (0.003 if key == "delay" else 0.03 * want)


def test_filter_is_the_core_actuator() -> None:
    rng = np.random.default_rng(4)
    u = np.repeat(rng.uniform(-2, 2, 40), 7)
    for entry in ({"tau": 0.07, "max_rate": 3.0, "max_value": 1.1}, {"gain": 1.0}, {"tau": 0.2}):
        actuator = ActuatorModel.from_dict({"inputs": [entry]}, 1).inputs[0]
        expected, _, _ = actuator.filter(u, 0.0, 0.0, DT)
        shape = Shape(0.0, entry.get("tau", 0.0), entry.get("max_rate"), entry.get("max_value"))
        assert np.array_equal(actuator_filter(u, shape, DT), expected)


def test_excitation_is_seeded_and_within_its_bounds() -> None:
    plan = Excitation((1.5, 0.5), (3.0, None), T=10.0, dt=DT, seed=7)
    u = plan.commands()
    assert u.shape == (1000, 2)
    assert np.array_equal(u, Excitation((1.5, 0.5), (3.0, None), T=10.0, dt=DT, seed=7).commands())
    assert not np.array_equal(u, Excitation((1.5, 0.5), T=10.0, dt=DT, seed=8).commands())
    assert np.max(np.abs(u[:, 0])) <= 1.5 and np.max(np.abs(u[:, 1])) == pytest.approx(0.5)
    assert np.max(np.abs(np.diff(u[:, 0]))) <= 3.0 * DT + 1e-12
    assert np.max(np.abs(np.diff(u[:, 1]))) > 0.5  # steps where no rate bound is given
    with pytest.raises(ConfigError, match=r"^rate\[0\]: -1.0 not accepted; give a number > 0$"):
        Excitation((1.0,), (-1.0,))


def _model_file(tmp_path: Path, **changes: Any) -> Path:
    data: dict[str, Any] = {
        "system": "unicycle",
        "delays": [0.1, 0.3],
        "inputs": [
            {"name": "omega", "gain": 0.9, "tau": 0.08, "max_rate": 5.0, "max_value": 1.2},
            {"name": "v", "gain": 1.15, "tau": 0.15},
        ],
        "identified": {"command": "delay-comp identify bag", "inputs": {"omega": {"fit": 1.0}}},
    }
    data.update(changes)
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_round_trip(tmp_path: Path) -> None:
    model = RobotModel.load(_model_file(tmp_path), 2)
    assert model.delays == (0.1, 0.3) and model.names == ("omega", "v")
    assert model.actuators.inputs[0].limiter is not None
    assert model.actuators.inputs[0].limiter.max_acceleration == 5.0
    again = RobotModel.load(model.dump(tmp_path / "again.yaml", header=["a comment"]), 2)
    assert again == model and again.to_dict() == model.to_dict()
    assert model.to_dict()["inputs"][1] == {"name": "v", "gain": 1.15, "tau": 0.15}
    assert (tmp_path / "again.yaml").read_text().startswith("# a comment\n")
    off_grid = RobotModel.from_dict({**model.to_dict(), "delays": [0.1234, 0.0]}, 2)
    assert off_grid.delays == (0.1234, 0.0)


BAD: dict[str, tuple[dict[str, Any], str]] = {
    "unknown key": ({"gains": [1, 1]}, "robot_model: unknown key(s) ['gains']"),
    "negative tau": (
        {"inputs": [{"tau": -0.1}, {}]},
        "robot_model.inputs[0].tau: -0.1 not accepted",
    ),
    "zero rate limit": (
        {"inputs": [{}, {"max_rate": 0.0}]},
        "robot_model.inputs[1].max_rate: 0.0 not accepted",
    ),
    "negative saturation": (
        {"inputs": [{"max_value": -1.0}, {}]},
        "robot_model.inputs[0].max_value: -1.0 not accepted",
    ),
    "wrong number of inputs": (
        {"inputs": [{}, {}, {}]},
        "robot_model.inputs: 3 entries not accepted for a system with 2 inputs",
    ),
    "negative delay": ({"delays": [-0.1, 0.3]}, "robot_model.delays[0]: -0.1 not accepted"),
    "non-finite delay": ({"delays": [0.1, math.inf]}, "robot_model.delays[1]: inf not accepted"),
    "wrong number of delays": ({"delays": [0.1]}, "robot_model.delays: 1 delays not accepted"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_robot_model_is_one_line_and_exit_2(tmp_path: Path, case: str, capsys: Any) -> None:
    changes, message = BAD[case]
    path = _model_file(tmp_path, **changes)
    with pytest.raises(ConfigError):
        RobotModel.load(path, 2)
    out = tmp_path / "run.json"
    assert main(["simulate", "--robot-model", str(path), "--json", str(out), "--T", "0.1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
    assert not out.exists()
    bag = tmp_path / "bag"
    assert main(["excite", "--out", str(bag), "--robot-model", str(path), "--T", "1"]) == 2
    assert message in capsys.readouterr().err and not bag.exists()


def test_simulate_robot_model_is_delays_and_actuators(tmp_path: Path, capsys: Any) -> None:
    path = _model_file(tmp_path)
    actuators = tmp_path / "act.yaml"
    actuators.write_text(yaml.safe_dump(RobotModel.load(path, 2).actuator_mapping()))
    common = ["simulate", "--dt", "0.01", "--T", "1", "--quiet", "--json"]
    assert main([*common, str(tmp_path / "a.json"), "--robot-model", str(path)]) == 0
    given = ["--delays", "0.1,0.3", "--actuators", str(actuators)]
    assert main([*common, str(tmp_path / "b.json"), *given]) == 0
    a, b = (json.loads((tmp_path / n).read_text()) for n in ("a.json", "b.json"))
    assert a["l2"] == b["l2"] and a["scenario"]["actuators"] == b["scenario"]["actuators"]
    for flag in given[::2]:
        value = given[given.index(flag) + 1]
        assert main([*common, str(tmp_path / "c.json"), "--robot-model", str(path), flag, value])
        err = capsys.readouterr().err.strip().splitlines()
        assert err == [
            f"delay-comp simulate: error: {flag}: not accepted with --robot-model (the file "
            "holds the delays and the actuators); give one of them"
        ]
    assert not (tmp_path / "c.json").exists()


def test_excite_then_identify_writes_the_model(tmp_path: Path, capsys: Any) -> None:
    truth = _model_file(tmp_path, delays=[0.1, 0.3])
    bag = tmp_path / "bag"
    # omega's rate bound (3 rad/s^2) keeps the commands below its actuator's max_rate (5)
    args = ["excite", "--out", str(bag), "--T", "10", "--robot-model", str(truth)]
    assert main([*args, "--max-omega", "1.5", "--max-alpha", "3", "--max-v", "0.5"]) == 0
    assert capsys.readouterr().out.startswith(f"excite: {bag}: 1000 steps of 0.01 s")
    out = tmp_path / "out" / "model.yaml"
    plot, figures = tmp_path / "fit.png", tmp_path / "i.json"
    given = ["--robot-model-out", str(out), "--json", str(figures), "--model-plot", str(plot)]
    assert main(["identify", str(bag), *given]) == 0
    text = capsys.readouterr().out
    assert "input 1 (omega) model: delay 0.1 s" in text
    assert (
        "not identified: max_rate of omega: not excited: the commands never changed faster" in text
    )
    found = RobotModel.load(out, 2)
    assert found.delays == pytest.approx((0.1, 0.3), abs=0.002)
    omega, v = found.to_dict()["inputs"]
    assert omega["gain"] == pytest.approx(0.9, rel=0.02) and "max_rate" not in omega
    assert omega["max_value"] == pytest.approx(1.2, rel=0.03)
    assert v["tau"] == pytest.approx(0.15, rel=0.1) and set(v) == {"name", "gain", "tau"}
    notes = found.identified["inputs"]["omega"]["not_identified"]
    assert len(notes) == 1 and notes[0].startswith("max_rate of omega: not excited")
    assert found.identified["command"].startswith("delay-comp ")
    assert found.identified["bag"] == str(bag) and found.identified["command_period_s"] == DT
    assert json.loads(figures.read_text())["models"][0]["fit_r2"] > 0.999
    assert plot.read_bytes().startswith(b"\x89PNG") and plot.stat().st_size > 10_000


def test_failed_identify_writes_no_model(tmp_path: Path, capsys: Any) -> None:
    delays, inputs = SETS["gain and lag"]
    plan = Excitation((1.5, 0.5), T=5.0, dt=DT)
    u = plan.commands()
    u[:, 0] = 0.3  # omega constant: nothing to time
    result = drive_open_loop(UNICYCLE, Delays(delays, DT), u)
    bag = write_simulation_bag(tmp_path / "c", result, stamped_cmd=True)
    out = tmp_path / "model.yaml"
    assert main(["identify", str(bag), "--robot-model-out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "input 1 (omega): the commands are constant" in err[0]
    assert not out.exists()
    assert main(["identify", str(bag), "--model-plot", str(tmp_path / "fit.png")]) == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        "delay-comp identify: error: --model-plot: not accepted without --robot-model-out; "
        "give both"
    ]
    assert not (tmp_path / "fit.png").exists()
