"""The robot model of the physics Husky: excite it, identify the model, give it to the predictor."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from delay_comp_ros.cli import main
from delay_comp_ros.core.robot_model import RobotModel

pytest.importorskip("pybullet")
SKID = ["--drive", "none", "--wheel-separation-multiplier", "1.875"]


@pytest.fixture(scope="module")
def model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("husky_model")
    bag, out = folder / "excite", folder / "husky.yaml"
    args = ["excite", "--out", str(bag), "--plant", "husky", *SKID, "--T", "40", "--pose-only"]
    assert main([*args, "--quiet"]) == 0
    assert main(["identify", str(bag), "--robot-model-out", str(out)]) == 0
    return out


def test_identify_finds_the_skid(model: Path) -> None:
    found = RobotModel.load(model, 2)
    assert found.delays == pytest.approx((0.25, 0.6), abs=0.01)
    omega, v = found.to_dict()["inputs"]
    assert 0.35 < omega["gain"] < 0.8  # the skid-steer base turns less than commanded
    assert 0.8 < v["gain"] < 1.05
    assert found.identified["inputs"]["omega"]["source"] == "pose"


def test_the_identified_model_predicts_the_robot_better(model: Path, tmp_path: Path) -> None:
    common = ["physics", "--x0", "0,0,0", "--reference", "figure8", "--T", "20", "--dt", "0.01"]
    common += ["--predictors", "exact", "--plants", "husky", "--speed-T", "0", "--supervised", ""]
    figures = {}
    for name, extra in (("unit", []), ("identified", ["--robot-model", str(model)])):
        out = tmp_path / name
        assert main([*common, *SKID, *extra, "--out", str(out)]) == 0
        rows = json.loads((out / "results.json").read_text())["rows"]
        figures[name] = next(r for r in rows if r["predictor"] == "exact")
    unit, identified = figures["unit"], figures["identified"]
    assert max(identified["max_error"]) < 0.8 * max(unit["max_error"]), figures
    assert max(identified["mean_error"]) < 0.8 * max(unit["mean_error"]), figures
    meta = json.loads((tmp_path / "identified" / "results.json").read_text())
    assert meta["robot_model"]["inputs"][0]["gain"] < 0.8
