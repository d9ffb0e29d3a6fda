"""The robot model of a physics robot: excite it, identify the model, give it to the predictor.

Two robots: the shipped Husky and one the package does not ship (the Husky's URDF with a heavier
base and less wheel friction, built here and passed by ``--model``).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from delay_comp_ros.cli import main
from delay_comp_ros.core.robot_model import RobotModel

pybullet_data = pytest.importorskip("pybullet_data")
SKID = ["--drive", "none", "--wheel-separation-multiplier", "1.875"]


def heavy_husky(folder: Path) -> Path:
    """The Husky's URDF with a 50 kg base (33.5 shipped) and wheel friction 0.8 (1.0)."""
    shipped = Path(pybullet_data.getDataPath()) / "husky"
    (folder / "meshes").symlink_to(shipped / "meshes")
    text = (shipped / "husky.urdf").read_text()
    assert text.count('<mass value="33.455"/>') == 1 and text.count('lateral_friction value="1.0"')
    text = text.replace('<mass value="33.455"/>', '<mass value="50.0"/>')
    out = folder / "husky_heavy.urdf"
    out.write_text(text.replace('lateral_friction value="1.0"', 'lateral_friction value="0.8"'))
    return out


@pytest.fixture(scope="module")
def robots(tmp_path_factory: pytest.TempPathFactory) -> dict[str, list[str]]:
    """Per robot its physics flags and its identified model (excite, then identify)."""
    out: dict[str, list[str]] = {}
    for name in ("husky", "heavy"):
        folder = tmp_path_factory.mktemp(name)
        flags = [*SKID, "--model", str(heavy_husky(folder)) if name == "heavy" else "husky"]
        bag, model = folder / "excite", folder / "model.yaml"
        args = ["excite", "--out", str(bag), "--plant", "husky", *flags, "--T", "40"]
        assert main([*args, "--pose-only", "--quiet"]) == 0
        assert main(["identify", str(bag), "--robot-model-out", str(model)]) == 0
        out[name] = [*flags, "--robot-model", str(model)]
    return out


def _model(flags: list[str]) -> RobotModel:
    return RobotModel.load(flags[flags.index("--robot-model") + 1], 2)


@pytest.mark.parametrize("name", ["husky", "heavy"])
def test_identify_finds_the_skid(robots: dict[str, list[str]], name: str) -> None:
    found = _model(robots[name])
    assert found.delays == pytest.approx((0.25, 0.6), abs=0.01)
    omega, v = found.to_dict()["inputs"]
    assert 0.35 < omega["gain"] < 0.8  # the skid-steer base turns less than commanded
    assert 0.8 < v["gain"] < 1.1
    assert found.identified["inputs"]["omega"]["source"] == "pose"


@pytest.mark.parametrize("name", ["husky", "heavy"])
def test_the_identified_model_predicts_the_robot_better(
    robots: dict[str, list[str]], name: str, tmp_path: Path
) -> None:
    robot = robots[name]
    common = ["physics", "--x0", "0,0,0", "--reference", "figure8", "--T", "12", "--dt", "0.01"]
    common += ["--predictors", "exact", "--plants", "husky", "--speed-T", "0", "--supervised", ""]
    figures = {}
    for name, flags in (("unit", robot[:-2]), ("identified", robot)):
        out = tmp_path / name
        assert main([*common, *flags, "--out", str(out)]) == 0
        results = json.loads((out / "results.json").read_text())
        figures[name] = next(r for r in results["rows"] if r["predictor"] == "exact")
        assert (results["robot_model"] is None) == (name == "unit")
    unit, identified = figures["unit"], figures["identified"]
    assert max(identified["max_error"]) < 0.8 * max(unit["max_error"]), figures
    assert max(identified["mean_error"]) < 0.8 * max(unit["mean_error"]), figures


def test_the_heavier_robot_responds_slower(robots: dict[str, list[str]]) -> None:
    """Its model differs from the shipped one's where the physics says it should."""
    heavy, husky = (_model(robots[n]).to_dict()["inputs"] for n in ("heavy", "husky"))
    assert heavy[1]["tau"] > 1.2 * husky[1]["tau"], (heavy, husky)


@pytest.mark.parametrize("name", ["husky", "heavy"])
def test_the_goal_is_reached_and_held_along_the_approach(
    robots: dict[str, list[str]], name: str, tmp_path: Path
) -> None:
    """Goal (2, 1, 0) from the origin by the goal law approach, the exact predictor with the
    identified model and the delay-free loop: within 2 cm and 2 deg, and settled there."""
    args = ["physics", "--x0", "0,0,0", "--goal", "2,1,0", "--goal-law", "approach", "--T", "24"]
    args += ["--goal-tolerance", "0.02,2", "--dt", "0.01", "--predictors", "exact"]
    args += ["--plants", "husky", "--speed-T", "0", "--supervised", "", "--out", str(tmp_path)]
    assert main([*args, *robots[name]]) == 0
    rows = json.loads((tmp_path / "results.json").read_text())["rows"]
    assert [r["predictor"] for r in rows] == ["exact", "delay_free"]
    for row in rows:
        track = row["tracking"]
        assert track["final_position_error"] <= 0.02, (name, row["predictor"], track)
        assert track["final_heading_error_deg"] <= 2.0, (name, row["predictor"], track)
        assert track["settled_s"] is not None, (name, row["predictor"], track)
