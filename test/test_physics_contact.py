"""The wheels' ground friction: the engine's own turns the skid-steer base by its heading in the
world, ``contact: isotropic`` (physics.tyres) at the same rate at every heading."""

from __future__ import annotations

import numpy as np
import pytest

from delay_comp_ros.core.delays import Delays
from delay_comp_ros.core.errors import ConfigError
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


def test_isotropic_contact_takes_the_model_s_wheel_friction(tmp_path: object) -> None:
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
