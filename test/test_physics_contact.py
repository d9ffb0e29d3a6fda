"""The wheels' ground friction: the engine's own turns the skid-steer base by its heading in the
world, ``contact: isotropic`` (physics.tyres) at the same rate at every heading."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from test_robot_model_physics import heavy_husky

from delay_comp_ros.cli import main
from delay_comp_ros.core.delays import Delays
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.robot_model import RobotModel
from delay_comp_ros.physics.plant import PhysicsOptions, PhysicsPlant

DT = 0.01
COMMAND = np.array([1.0, 0.5])  # omega rad/s, v m/s: a circle of about 0.5 m radius


def turn_rates(contact: str, heading: float, steps: int = 300) -> np.ndarray:
    """The base's yaw rate per step under one constant command from rest at ``heading``."""
    options = PhysicsOptions(wheel_separation_multiplier=1.875, contact=contact)
    plant = PhysicsPlant(Delays((0.25, 0.6), DT), (0.0, 0.0, heading), options=options)
    yaw = [plant.x[2]] + [plant.advance(COMMAND)[2] for _ in range(steps)]
    plant.close()
    return np.diff(yaw) / DT


def test_isotropic_contact_turns_alike_at_every_heading() -> None:
    rates = [turn_rates("isotropic", h) for h in (0.0, 0.3, np.pi / 4)]
    for r in rates[1:]:
        assert np.abs(r[100:] - rates[0][100:]).max() < 0.01  # the same response, any heading
    steady = rates[0][100:]
    assert steady.std() < 0.02 and 0.9 < steady.mean() < 1.3  # a steady turn, near the command


def test_the_engine_contact_turns_by_the_heading() -> None:
    """What the isotropic contact is for: under one command the engine's friction turns the base
    at rates that swing by more than 2x as it turns through the world's axes."""
    steady = turn_rates("engine", 0.0, 500)[100:]
    assert steady.max() > 2.0 * steady.min() > 0.0


def test_isotropic_contact_takes_the_model_s_wheel_friction() -> None:
    plant = PhysicsPlant(
        Delays((0.25, 0.6), DT), (0.0, 0.0, 0.0), options=PhysicsOptions(contact="isotropic")
    )
    assert plant.tyres is not None
    assert set(plant.tyres.mu.values()) == {1.0}  # the Husky URDF's lateral_friction
    pb, w = plant.world.pb, plant.world
    assert all(
        pb.getDynamicsInfo(w.robot, j, physicsClientId=w.client)[1] == 0.0
        for j in plant.tyres.wheels
    )
    plant.close()


@pytest.mark.parametrize(
    ("kw", "name"),
    [
        ({"contact": "ode"}, "contact"),
        ({"contact": "isotropic", "slip_velocity": 0.0}, "slip_velocity"),
    ],
)
def test_bad_contact_options(kw: dict[str, object], name: str) -> None:
    with pytest.raises(ConfigError, match=f"^{name}: .* not accepted; give "):
        PhysicsOptions(**kw)  # type: ignore[arg-type]


def test_identify_fits_the_isotropic_husky_closely(tmp_path: Path) -> None:
    """excite + identify on the isotropic plant, on a Husky the package does not ship
    (heavy_husky: a 50 kg base, wheel friction 0.8, passed by --model; the shipped one's is in
    results/physics/isotropic): the one-gain-one-lag model fits what the robot does (R^2 above
    0.95; 0.81 on the engine's friction, results/physics/robot_model), and the skid's turning
    point lies behind the base frame."""
    (tmp_path / "urdf").mkdir()
    flags = ["--contact", "isotropic", "--drive", "none", "--wheel-separation-multiplier", "1.875"]
    flags += ["--model", str(heavy_husky(tmp_path / "urdf"))]
    bag, out = tmp_path / "excite", tmp_path / "model.yaml"
    args = ["excite", "--out", str(bag), "--plant", "husky", *flags, "--T", "10", "--pose-only"]
    assert main([*args, "--quiet"]) == 0
    assert main(["identify", str(bag), "--robot-model-out", str(out)]) == 0
    model = RobotModel.load(out, 2)
    assert model.delays == pytest.approx((0.25, 0.6), abs=0.015)
    omega, v = model.to_dict()["inputs"]
    assert 1.0 < omega["gain"] < 1.2 and 0.85 < v["gain"] < 1.0  # with the multiplier 1.875
    fits = model.identified["inputs"]
    assert fits["omega"]["fit_r2"] > 0.95 and fits["v"]["fit_r2"] > 0.95, fits
    assert 0.05 < model.icr_offset < 0.2  # the centre of mass is 0.0875 m behind the base frame


def test_the_ceiling_study_rigid_body_settles_as_the_plant(monkeypatch: pytest.MonkeyPatch) -> None:
    """scripts/model_ceiling.py's rigid body, read from the engine, settles under a held command
    near the plant's own body twist: straight on to 1 cm/s; turning, its yaw rate within 6 % and
    its speeds within 8 cm/s (it has no wheel dynamics: at (1, 0.5) it drives at 0.503 m/s, the
    plant at 0.454)."""
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "scripts" / "model_ceiling.py"
    spec = importlib.util.spec_from_file_location("model_ceiling", path)
    assert spec is not None and spec.loader is not None
    study = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "model_ceiling", study)  # its dataclass looks itself up
    spec.loader.exec_module(study)
    options = PhysicsOptions(wheel_separation_multiplier=1.875, contact="isotropic")
    body = study.rigid_base(options)
    assert abs(body.mass - 50.0) < 0.5 and body.com_x < 0.0 and body.normal.size >= 4
    for command, tolerance in (([0.0, 0.8], 0.01), (COMMAND, 0.08), ([-2.0, 0.0], 0.08)):
        plant = PhysicsPlant(Delays((0.25, 0.6), DT), (0.0, 0.0, 0.0), options=options)
        x = np.array([plant.x] + [plant.advance(np.array(command)).copy() for _ in range(250)])
        plant.close()
        yaw, fwd, side = study.body_twists(x[-101:], DT).mean(axis=0)
        twist = study.open_loop_twists(body, np.tile(command, (2500, 1)), 10)[-1]
        assert abs(twist[2] - yaw) <= max(0.06 * abs(yaw), 0.01), (command, twist, yaw)
        assert abs(twist[0] - fwd) <= tolerance, (command, twist, fwd)
        assert abs(twist[1] - side) <= tolerance, (command, twist, side)
