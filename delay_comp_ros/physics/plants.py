"""The plants by name: ``kinematic`` (core.loop.DelayedPlant) or a physics-engine robot."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from numpy.typing import ArrayLike

from delay_comp_ros.core.actuators import ActuatorModel
from delay_comp_ros.core.delays import Delays
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.loop import DelayedPlant
from delay_comp_ros.core.systems import System
from delay_comp_ros.physics.plant import PhysicsOptions, PhysicsPlant

#: plant names: the model itself, or the shipped Clearpath Husky in PyBullet
PLANTS = ("kinematic", "husky")

Plant = DelayedPlant | PhysicsPlant


def make_plant(
    name: str,
    system: System,
    delays: Delays,
    x0: ArrayLike,
    initial_history: ArrayLike | None = None,
    noise: float = 0.0,
    seed: int = 0,
    options: PhysicsOptions | None = None,
    actuators: ActuatorModel | None = None,
) -> Plant:
    """The plant ``name`` behind the delays (options: the physics plant's settings; the
    kinematic plant takes only the drive's limits, or an actuator model)."""
    if name == "kinematic":
        limits = options.drive_settings().limits if options is not None else None
        args = (system, delays, x0, initial_history, noise, seed, limits)
        return DelayedPlant(*args, actuators=actuators)
    if actuators is not None and actuators.active:
        raise ConfigError(
            f"robot_model: an actuator model not accepted for the plant {name!r} (the physics "
            "robot is its own truth); give a model without actuators, or the kinematic plant"
        )
    if name not in PLANTS:
        raise ConfigError(f"plant: {name!r} not accepted; give one of {', '.join(PLANTS)}")
    if system.n != 3 or system.m != 2:
        raise ConfigError(
            f"plant: {name!r} is a wheeled robot with state (x, y, yaw) and inputs (omega, v); "
            f"the system {system.name!r} has n = {system.n}, m = {system.m}; give the unicycle"
        )
    return PhysicsPlant(delays, x0, initial_history, noise, seed, options or PhysicsOptions())


def plant_factory(name: str, options: PhysicsOptions | None = None) -> Callable[..., Any]:
    """A factory with DelayedPlant's arguments (system, delays, x0, history, noise, seed)."""
    if name not in PLANTS:
        raise ConfigError(f"plant: {name!r} not accepted; give one of {', '.join(PLANTS)}")

    def factory(
        system: System,
        delays: Delays,
        x0: ArrayLike,
        initial_history: ArrayLike | None = None,
        noise: float = 0.0,
        seed: int = 0,
    ) -> Plant:
        return make_plant(name, system, delays, x0, initial_history, noise, seed, options)

    return factory
