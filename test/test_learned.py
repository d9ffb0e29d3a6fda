"""Predictors learned from recordings: the model's rollout, recorded pairs, a trained correction
and the predictor that serves it (docs/learned.md)."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from delay_comp_ros.cli import main
from delay_comp_ros.core.delays import CommandHistory, Delays
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.model_rollout import applied_pieces, rollout
from delay_comp_ros.core.neural.correction import CorrectionConfig, fit_one
from delay_comp_ros.core.registry import make_predictor, make_system
from delay_comp_ros.core.robot_model import RobotModel
from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import build, simulate
from delay_comp_ros.recording.recorded_pairs import recorded_pairs
from delay_comp_ros.studies.learned_training import train_from_bags
from delay_comp_ros.studies.physics import closed_loop
from delay_comp_ros.studies.recordings import record

ACTUATED = {
    "inputs": [
        {"name": "omega", "gain": 0.9, "tau": 0.05, "max_rate": 6.0, "max_value": 2.0},
        {"name": "v", "gain": 1.1, "tau": 0.1, "max_rate": 1.5, "max_value": 0.8},
    ]
}
#: the truth of the learning tests: the robot turns at 70 % of the command, drives at 100 %
TRUTH = {"inputs": [{"name": "omega", "gain": 0.7}, {"name": "v", "gain": 1.0}]}
UNIT = {"system": "unicycle", "delays": [0.25, 0.6], "inputs": [{"gain": 1.0}, {"gain": 1.0}]}


def test_the_rollout_is_the_plant_off_the_grid_with_actuators() -> None:
    sc = Scenario(dt=0.01, T=8.0, delays=(0.137, 0.514), actuators=ACTUATED, x0=(1.0, 1.0, 1.0))
    result = simulate(sc)
    system, _, delays, _ = build(sc)
    pieces = applied_pieces(delays, result.u, sc.make_actuators(2))
    ks = np.arange(60, 700, 7)
    for q in (1, 13, 51, 60):
        got = rollout(system, pieces, result.x[ks], ks, q * 0.01)
        assert np.abs(got - result.x[ks + q]).max() < 1e-12


@pytest.fixture(scope="module")
def bags(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Twelve recorded closed loops of the unit model's predictor on a plant that turns at 70 %."""
    out = tmp_path_factory.mktemp("learned") / "bags"
    base = Scenario(dt=0.01, T=12.0, delays=(0.25, 0.6), actuators=TRUTH)
    index = record(base, "kinematic", out, 12, 3, model=RobotModel.from_dict(UNIT), progress=False)
    assert len(index) == 12 and all(row["finite"] for row in index)
    return out


def test_pairs_of_the_true_model_have_no_error(bags: Path) -> None:
    truth = RobotModel.from_dict({**UNIT, **TRUTH})
    system, delays = make_system("unicycle"), Delays(truth.delays, 0.01)
    pairs = recorded_pairs(sorted(bags.glob("run_*")), system, delays, truth.actuators, "model")
    assert pairs.size > 12 * 500 and pairs.step.shape == pairs.run.shape
    for r in range(12):  # every sample's command step in its recording, from the start on
        steps = pairs.step[pairs.run == r]
        assert steps[0] == 0 and np.all(np.diff(steps) == 1)
    for target in pairs.targets:
        assert np.abs(target).max() < 1e-9
    unit = RobotModel.from_dict(UNIT)
    wrong = recorded_pairs(sorted(bags.glob("run_*")), system, delays, unit.actuators, "model")
    assert all(np.abs(t[:, 2]).max() > 0.01 for t in wrong.targets)  # the heading it misses


def test_a_correction_learns_what_the_model_misses(bags: Path, tmp_path: Path) -> None:
    unit_path = tmp_path / "unit.yaml"
    unit_path.write_text(yaml.safe_dump(UNIT))
    cfg = CorrectionConfig(width=32, epochs=25, batch=256, seed=0, threads=1)
    out = tmp_path / "corr.pt"
    card = train_from_bags(
        [bags],
        out,
        "model",
        RobotModel.from_dict(UNIT),
        str(unit_path),
        "unicycle",
        0.01,
        cfg,
        progress=False,
    )
    assert out.is_file() and out.with_suffix(".json").is_file()
    assert card["bags"] == 12 and card["samples"] > 5000
    for rec in card["records"]:
        got, base = np.linalg.norm(rec["rmse_val"]), np.linalg.norm(rec["rmse_val_base"])
        assert got < 0.3 * base
    # in the loop, on a new reference: the learned prediction beats the model it corrects
    sc = Scenario(
        dt=0.01,
        T=12.0,
        delays=(0.25, 0.6),
        actuators=TRUTH,
        reference="figure8",
        x0=(0.0, 0.0, 0.0),
    )
    model = RobotModel.from_dict(UNIT)
    learned = closed_loop(
        replace(sc, predictor="learned", options={"model_paths": [str(out)]}),
        "kinematic",
        model=model,
    )
    unit = closed_loop(sc, "kinematic", model=model)
    assert learned.row.predictor == "learned" and unit.row.predictor == "exact"
    # P_1 reads only commands already sent: corrected, it is several times closer in the loop
    assert learned.row.mean_error[0] < 0.3 * unit.row.mean_error[0]
    assert learned.row.max_error[0] < 0.5 * unit.row.max_error[0]
    # P_2 also reads the commands still to come: continued from the corrected P_1, it is closer
    assert learned.row.mean_error[1] < 0.85 * unit.row.mean_error[1]
    # the same checkpoint refuses another robot model, and other delays
    system, controller, delays, _ = build(replace(sc, actuators=None))
    truth = RobotModel.from_dict({**UNIT, **TRUTH})
    with pytest.raises(ConfigError, match="corrects the robot model"):
        make_predictor(
            "learned", system, controller, delays, truth.actuators, model_paths=[str(out)]
        )
    other = Delays((0.3, 0.6), 0.01)
    with pytest.raises(ConfigError, match="trained at delays"):
        make_predictor("learned", system, controller, other, model_paths=[str(out)])
    predictor = make_predictor("learned", system, controller, delays, model_paths=[str(out)])
    p = predictor.predict(np.array([0.5, -0.2, 0.3]), 100, CommandHistory(delays)).P
    assert p.shape == (2, 3) and np.all(np.isfinite(p))


def test_a_correction_of_a_skid_steer_model(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A robot model with an icr_offset: the skid-steer is the base in training and in the
    predictor; the checkpoint records the offset and refuses a model without it."""
    skid = RobotModel.from_dict({**UNIT, "icr_offset": 0.1})
    path, bags, out = tmp_path / "skid.yaml", tmp_path / "bags", tmp_path / "corr.pt"
    skid.dump(path)
    truth = Scenario(dt=0.01, T=10.0, delays=(0.25, 0.6), actuators=TRUTH, icr_offset=0.1)
    assert len(record(truth, "kinematic", bags, 6, 3, model=skid, progress=False)) == 6
    # the true model's pairs have no error on the skid-steer (its rollout is the plant)
    exact = RobotModel.from_dict({**UNIT, **TRUTH, "icr_offset": 0.1})
    system, delays = exact.predictor_system(make_system("unicycle")), Delays(exact.delays, 0.01)
    runs = sorted(bags.glob("run_*"))
    for target in recorded_pairs(runs, system, delays, exact.actuators, "model").targets:
        assert np.abs(target).max() < 1e-9
    train = ["train", "--from-bags", str(bags), "--robot-model", str(path), "--out", str(out)]
    opts = ["--epochs", "20", "--width", "32", "--batch", "256", "--seed", "0", "--threads", "1"]
    assert main([*train, *opts, "--no-progress"]) == 0
    card = json.loads(out.with_suffix(".json").read_text())
    assert card["icr_offset"] == 0.1 and card["bags"] == 6
    for rec in card["records"]:
        assert np.linalg.norm(rec["rmse_val"]) < 0.5 * np.linalg.norm(rec["rmse_val_base"])
    sc = replace(truth, reference="figure8", x0=(0.0, 0.0, 0.0))
    learned = closed_loop(
        replace(sc, predictor="learned", options={"model_paths": [str(out)]}), "kinematic",
        model=skid,
    )  # fmt: skip
    plain = closed_loop(sc, "kinematic", model=skid)
    assert learned.row.mean_error[0] < 0.5 * plain.row.mean_error[0]
    # the unicycle's model (no offset) is refused, by the predictor and on the command line
    system, controller, delays, _ = build(replace(sc, icr_offset=0.0, actuators=None))
    with pytest.raises(ConfigError, match="its icr_offset: 0.1 m"):
        make_predictor("learned", system, controller, delays, model_paths=[str(out)])
    unit = tmp_path / "unit.yaml"
    unit.write_text(yaml.safe_dump(UNIT))
    capsys.readouterr()
    argv = ["record", "--out", str(tmp_path / "r2"), "--plant", "kinematic", "--robot-model",
            str(unit), "--predictor", "learned", "--model-paths", str(out), "--dt", "0.01",
            "--quiet"]  # fmt: skip
    assert main(argv) == 2 and not (tmp_path / "r2").exists()
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "icr_offset" in err[0], err


def test_bad_input_is_one_line_and_writes_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    unit_path = tmp_path / "unit.yaml"
    unit_path.write_text(yaml.safe_dump(UNIT))
    empty = tmp_path / "empty"
    empty.mkdir()
    out = tmp_path / "x.pt"
    args = ["train", "--from-bags", str(empty), "--robot-model", str(unit_path), "--out", str(out)]
    assert main(args) == 2
    assert "neither a bag nor a folder of bags" in capsys.readouterr().err
    assert not out.exists()
    assert main([*args[:3], "--out", str(out)]) == 2
    assert "robot-model: none given" in capsys.readouterr().err
    assert main(["train", "--out", str(out)]) == 2
    assert "data: none given" in capsys.readouterr().err
    for flag, value, text in (("--early-weight", "0", "early_weight: 0.0 not accepted"),
                              ("--early-steps", "-1", "early_steps: -1 not accepted")):  # fmt: skip
        assert main([*args[:2], str(tmp_path), *args[3:], flag, value]) == 2
        err = capsys.readouterr().err
        assert text in err and len(err.strip().splitlines()) == 1, err
    assert main(["record", "--runs", "1", "--out", str(empty)]) == 2
    assert "exists; give a new folder" in capsys.readouterr().err
    assert not out.exists() and not list(empty.iterdir())


@pytest.mark.parametrize(
    ("name", "robot_model"),
    [
        ("learned_husky", "results/physics/robot_model/husky_skid.yaml"),
        ("learned_husky_isotropic", "results/physics/isotropic/husky_isotropic.yaml"),
    ],
)
def test_the_shipped_husky_corrections_load_with_their_robot_models(
    name: str, robot_model: str
) -> None:
    """delay_comp_ros/models/learned_husky*.pt: each trained beside an identified Husky model
    (the isotropic one with its icr_offset: the skid-steer base), its card recording the
    command, the data and each predictor's validation error."""
    import json

    from delay_comp_ros.core.neural.predictor import MODELS_DIR

    root = Path(__file__).resolve().parents[1]
    model = RobotModel.load(root / robot_model, 2)
    card = json.loads((MODELS_DIR / f"{name}.json").read_text())
    assert card["command"].startswith("delay-comp train --from-bags")
    assert card["bags"] >= 60 and card["samples"] > 50_000 and card["base"] == "model"
    assert card["robot_model"] == robot_model
    assert card.get("icr_offset", 0.0) == model.icr_offset
    for rec in card["records"]:
        assert np.linalg.norm(rec["rmse_val"]) < 0.5 * np.linalg.norm(rec["rmse_val_base"])
    sc = Scenario(dt=0.01, delays=tuple(model.delays), reference="figure8")
    system, controller, delays, _ = build(sc)
    system = model.predictor_system(system)
    path = str(MODELS_DIR / f"{name}.pt")
    predictor = make_predictor(
        "learned", system, controller, delays, model.actuators, model_paths=[path]
    )
    hist = CommandHistory(delays, np.array([0.3, 0.4]))
    p = predictor.predict(np.array([0.1, 0.2, 0.3]), 80, hist).P
    assert p.shape == (2, 3) and np.all(np.isfinite(p))
    with pytest.raises(ConfigError, match="corrects the robot model"):
        make_predictor("learned", system, controller, delays, None, model_paths=[path])


def test_a_recorded_goal_is_replayed_with_its_own_law_and_start() -> None:
    from delay_comp_ros.studies.learned_compare import _scenario_of

    base = Scenario(dt=0.01, delays=(0.25, 0.6), goal_law="approach")
    entry = {"drives": "goal 1.000,2.000,0.500", "x0": [0.1, -0.2, 0.3], "goal_law": "approach"}
    replayed = _scenario_of(entry, base)
    assert replayed.goal == (1.0, 2.0, 0.5) and replayed.x0 == (0.1, -0.2, 0.3)
    assert replayed.goal_law == "approach"
    older = _scenario_of({"drives": "goal 1,2,0.5", "x0": [0.0, 0.0, 0.0]}, base)
    assert older.goal_law == "polar"  # an index written before record named the law
    reference = _scenario_of({"drives": "reference figure8,1.000,0.500", "x0": []}, base)
    assert reference.reference == "figure8,1.000,0.500" and reference.goal is None


def test_early_weights_weigh_a_recording_s_start_in_the_loss() -> None:
    cfg = CorrectionConfig(early_weight=10.0, early_steps=100, width=8, epochs=30, batch=100)
    steps = np.arange(1000) % 500  # two recordings of 500 steps
    weights = cfg.weights(steps)
    assert weights is not None and weights.sum() == 200 * 10 + 800
    assert CorrectionConfig().weights(steps) is None  # the default: all alike
    # one feature value, two targets: the start's 1, the rest's 0; the fit is the weighted mean
    x = np.zeros((1000, 1))
    y = (steps < 100).astype(np.float64)[:, None]
    val = (x[:10], y[:10])
    fitted = [fit_one(x, y, *val, c, "P_1", False, w) for c, w in ((cfg, weights), (cfg, None))]
    weighted, plain = (float(net(torch.zeros(1, 1))) for net, _ in fitted)
    assert 0.6 < weighted < 0.8 and 0.1 < plain < 0.3, (weighted, plain)  # 2000 / 2800 and 0.2
    for bad in ({"early_weight": float("nan")}, {"early_weight": -1.0}, {"early_steps": -2}):
        with pytest.raises(ConfigError, match="not accepted"):
            CorrectionConfig(**bad)


def test_the_replay_feeds_every_recorded_state(bags: Path, tmp_path: Path) -> None:
    """compare-learned's held-out replay gives each predictor every recorded state from the
    first step, as the loop does (a correction reads the measured motion of its last steps),
    and counts the errors from step d_m: its max e_1 is that of such a loop, by hand."""
    from delay_comp_ros.recording.identify_signals import signals_from_run
    from delay_comp_ros.recording.run import read_run
    from delay_comp_ros.studies import learned_compare

    unit = RobotModel.from_dict(UNIT)
    unit_path = tmp_path / "unit.yaml"
    unit_path.write_text(yaml.safe_dump(UNIT))
    out = tmp_path / "corr.pt"
    cfg = CorrectionConfig(width=16, epochs=3, batch=512, seed=0, threads=1)
    train_from_bags([bags], out, "model", unit, str(unit_path), "unicycle", 0.01, cfg,
                    motion_steps=2, progress=False)  # fmt: skip
    one = tmp_path / "one"
    one.mkdir()
    entry = json.loads((bags / "runs.json").read_text())[0]
    (one / "runs.json").write_text(json.dumps([entry]))
    (one / entry["bag"]).symlink_to(bags / entry["bag"])
    chosen = learned_compare.variants([str(out)], [])
    base = Scenario(dt=0.01, T=12.0, delays=(0.25, 0.6))
    replayed = learned_compare.replay(one, chosen, unit, base)["robot model + learned"]
    run = read_run(one / entry["bag"])
    with np.errstate(invalid="ignore", divide="ignore"):
        sig = signals_from_run(run, source="pose")
    t, x = run.odom.t, run.odom.values
    system, controller, delays, _ = build(base)
    predictor = make_predictor("learned", system, controller, delays, model_paths=[str(out)])
    hist, e1 = CommandHistory(delays, capacity=sig.u.shape[0] + 8), []
    for k in range(min(sig.u.shape[0], t.size)):
        if t[k] + 0.6 <= t[-1]:
            p = predictor.predict(x[k], k, hist).P
            if k >= delays.max_steps:
                truth = [np.interp(t[k] + 0.25, t, x[:, c]) for c in range(3)]
                e1.append(float(np.linalg.norm(p[0] - truth)))
        hist.record(k, sig.u[k])
    assert replayed["samples"] == len(e1) > 1000
    assert abs(replayed["max_error"][0] - max(e1)) <= 1e-12
    assert abs(replayed["mean_error"][0] - float(np.mean(e1))) <= 1e-12
