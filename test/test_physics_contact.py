"""The wheels' ground friction: the engine's own turns the skid-steer base by its heading in the
world, ``contact: isotropic`` (physics.tyres) at the same rate at every heading."""

from __future__ import annotations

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
