"""The skid-steer base (core/skid_steer.py): exact steps, the exact predictor exact on it, its
offset in the robot model, and identify finding the offset from the poses."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from delay_comp_ros.cli import main
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.loop import DelayedPlant
from delay_comp_ros.core.registry import make_predictor
from delay_comp_ros.core.robot_model import RobotModel
from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import SimResult, build, simulate
from delay_comp_ros.core.skid_steer import SkidSteer
from delay_comp_ros.core.systems import FunctionSystem
from delay_comp_ros.recording.synthetic import write_simulation_bag

OFFSET = 0.12
DT = 0.01


def skid_loop(delays: tuple[float, float], offset: float = OFFSET, T: float = 3.0) -> SimResult:
    """The Pomet loop on a kinematic skid-steer plant, predicted with the same skid-steer."""
    scenario = Scenario(delays=delays, dt=DT, T=T, x0=(1.0, 1.0, 1.0))
    _, controller, d, _ = build(scenario)
    system = SkidSteer(offset)
    predictor = make_predictor("exact", system, controller, d)

    def plant(_system: Any, *args: Any) -> DelayedPlant:
        return DelayedPlant(system, *args)

    return simulate(scenario, predictor=predictor, plant_factory=plant)


def test_the_step_is_the_vector_field_s_flow() -> None:
    system = SkidSteer(OFFSET)
    rng = np.random.default_rng(0)
    x, u = rng.normal(size=(6, 3)), rng.normal(size=(6, 2))
    fine = FunctionSystem(system.f, 3, 2, substeps=200)
    flow = np.array([fine.step(a, b, DT) for a, b in zip(x, u, strict=True)])
    assert np.abs(system.step(x, u, DT) - flow).max() < 1e-12
    out = np.empty(3)
    for a, b, want in zip(x, u, system.step(x, u, DT), strict=True):
        system.step_kernel(a, b, DT, out)
        assert np.abs(out - want).max() < 1e-15  # the compiled kernel is the same formula


@pytest.mark.parametrize("delays", [(0.25, 0.6), (0.137, 0.514)])
def test_the_exact_predictor_is_exact_on_the_skid_steer(delays: tuple[float, float]) -> None:
    """On the grid and off it (dead times that are not multiples of dt)."""
    result = skid_loop(delays)
    errors = result.prediction_errors()
    assert all(e.size > 0 for e in errors)
    assert max(float(e.max()) for e in errors) < 1e-12
    assert np.isfinite(result.x).all()


def test_the_unicycle_s_predictor_misses_the_sideways_slip() -> None:
    """What the offset is for: the same plant predicted as a unicycle errs by centimetres."""
    scenario = Scenario(delays=(0.25, 0.6), dt=DT, T=3.0, x0=(1.0, 1.0, 1.0))

    def plant(_system: Any, *args: Any) -> DelayedPlant:
        return DelayedPlant(SkidSteer(OFFSET), *args)

    errors = simulate(scenario, plant_factory=plant).prediction_errors()
    assert max(float(e.max()) for e in errors) > 0.01


def test_the_robot_model_carries_the_offset(tmp_path: Path) -> None:
    entries = [{"name": "omega", "gain": 1.0}, {"name": "v", "gain": 1.0}]
    model = RobotModel.from_dict({"delays": [0.25, 0.6], "inputs": entries, "icr_offset": 0.1})
    assert model.icr_offset == 0.1
    system = model.predictor_system(SkidSteer(0.0))
    assert isinstance(system, SkidSteer) and system.icr_offset == 0.1
    again = RobotModel.load(model.dump(tmp_path / "m.yaml"), 2)
    assert again.icr_offset == 0.1
    plain = RobotModel.from_dict({"delays": [0.25, 0.6], "inputs": entries})
    assert plain.icr_offset == 0.0 and "icr_offset" not in plain.to_dict()


@pytest.mark.parametrize("value", ["a", float("nan"), 3.0, True])
def test_a_bad_offset_is_refused(value: object) -> None:
    entries = [{"gain": 1.0}, {"gain": 1.0}]
    with pytest.raises(ConfigError, match=r"^robot_model\.icr_offset: .* not accepted; give "):
        RobotModel.from_dict({"delays": [0.25, 0.6], "inputs": entries, "icr_offset": value})


def test_an_offset_for_another_system_is_refused() -> None:
    mapping = {"system": "chain3", "delays": [0.1, 0.2, 0.3], "inputs": [{}, {}, {}]}
    with pytest.raises(ConfigError, match=r"^robot_model\.icr_offset: .* for the system"):
        RobotModel.from_dict({**mapping, "icr_offset": 0.1})


def test_identify_finds_the_offset(tmp_path: Path) -> None:
    """From the poses of a skid-steer recording: the offset to round-off, written to the model
    (and used by physics, run and the predictor node); none for a unicycle."""
    delays = (0.25, 0.6)
    skid = write_simulation_bag(tmp_path / "skid", skid_loop(delays, T=4.0))
    out = tmp_path / "skid.yaml"
    assert main(["identify", str(skid), "--robot-model-out", str(out), "--quiet"]) == 0
    model = RobotModel.load(out, 2)
    assert model.icr_offset == pytest.approx(OFFSET, abs=1e-5)
    assert model.identified["icr_offset"]["fit_r2"] == pytest.approx(1.0, abs=1e-6)
    plain = write_simulation_bag(
        tmp_path / "plain", simulate(Scenario(delays=delays, dt=DT, T=4.0))
    )
    out = tmp_path / "plain.yaml"
    assert main(["identify", str(plain), "--robot-model-out", str(out), "--quiet"]) == 0
    assert RobotModel.load(out, 2).icr_offset == 0.0


def test_simulate_runs_a_model_with_an_offset_exactly(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """simulate --robot-model with an icr_offset: the kinematic plant and the predictor are the
    skid-steer base (Scenario.icr_offset), the loop skid_loop builds by hand, to the bit; excite
    (whose kinematic plant is a unicycle) refuses the model in one line."""
    path = tmp_path / "m.yaml"
    entries = [{"name": "omega"}, {"name": "v"}]
    model = {"delays": [0.137, 0.514], "inputs": entries, "icr_offset": OFFSET}
    RobotModel.from_dict(model).dump(path)
    args = ["--robot-model", str(path), "--dt", str(DT), "--T", "3", "--x0", "1,1,1", "--quiet"]
    assert main(["simulate", *args, "--json", str(tmp_path / "s.json")]) == 0
    summary = json.loads((tmp_path / "s.json").read_text())
    assert max(summary["max_prediction_error"]) < 1e-12
    sc = Scenario(delays=(0.137, 0.514), dt=DT, T=3.0, x0=(1.0, 1.0, 1.0), icr_offset=OFFSET)
    assert isinstance(sc.make_system(), SkidSteer)
    by_hand = skid_loop((0.137, 0.514))
    assert np.array_equal(simulate(sc).x, by_hand.x)
    assert summary["l2"] == pytest.approx(by_hand.summary()["l2"], rel=1e-12)
    assert not np.array_equal(simulate(replace(sc, icr_offset=0.0)).x, by_hand.x)
    capsys.readouterr()
    rc = main(["excite", "--out", str(tmp_path / "bag"), "--robot-model", str(path), "--T", "1"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "icr_offset" in err[0], err
    with pytest.raises(ConfigError, match="icr_offset"):
        Scenario(system="chain3", icr_offset=OFFSET)


def test_record_and_compare_learned_take_a_model_with_an_offset(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The robot model's skid-steer drives the recorded loops and is replayed on them beside the
    unit-gain unicycle (a learned correction of it: test_learned)."""
    path = tmp_path / "m.yaml"
    entries = [{"name": "omega"}, {"name": "v"}]
    RobotModel.from_dict({"delays": [0.25, 0.6], "inputs": entries, "icr_offset": OFFSET}).dump(
        path
    )
    rec, out = tmp_path / "rec", tmp_path / "cmp"
    common = ["--plant", "kinematic", "--robot-model", str(path)]
    args = ["record", "--out", str(rec), *common, "--runs", "1", "--T", "2", "--dt", str(DT)]
    assert main([*args, "--quiet"]) == 0
    assert (
        main(["compare-learned", *common, "--heldout", str(rec), "--T", "1", "--out", str(out)])
        == 0
    )
    data = json.loads((out / "results.json").read_text())
    replayed = data["replay"]
    # the plant is the unicycle: its own P_1 is exact there (P_2 also counts the steering the
    # replayed predictor expects to send, not what the skid-steer's sent), the skid-steer's not
    assert replayed["unit-gain unicycle"]["max_error"][0] < 1e-12
    assert replayed["robot model"]["max_error"][0] > 1e-3
    assert "(the reference's is 0)" in (out / "README.md").read_text()
    # the closed loops' goals by the approach law: other loops than the polar law's
    cmp = ["compare-learned", *common, "--heldout", str(rec), "--T", "1", "--goal-law", "approach"]
    assert main([*cmp, "--goal-tolerance", "0.02,2", "--out", str(tmp_path / "a")]) == 0
    approach = json.loads((tmp_path / "a" / "results.json").read_text())["closed_loops"]
    polar = data["closed_loops"]
    goals = [i for i, row in enumerate(polar) if row["task"].startswith("goal")]
    assert goals and all(approach[i]["l2"] != polar[i]["l2"] for i in goals)
    capsys.readouterr()
    assert main([*cmp, "--goal-tolerance", "0.02", "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "goal_tolerance" in err[0] and not (tmp_path / "b").exists(), err


def test_the_skid_steer_step_is_invariant_under_se2() -> None:
    """has_frame: the offset is fixed in the body, so moving the start moves the end alike."""
    system = SkidSteer(OFFSET)
    rng = np.random.default_rng(2)
    for _ in range(20):
        ref, x, u = rng.normal(size=3), rng.normal(size=3), rng.normal(size=2)
        moved = system.step(system.from_frame(ref, x), u, 0.05)
        assert np.abs(moved - system.from_frame(ref, system.step(x, u, 0.05))).max() < 1e-12
        assert np.abs(system.to_frame(ref, system.from_frame(ref, x)) - x).max() < 1e-12
