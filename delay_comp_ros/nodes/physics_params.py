"""The simulator's plant parameters: ``plant`` and the physics plant's settings."""

from __future__ import annotations

from typing import Any

from delay_comp_ros.nodes.params import Param
from delay_comp_ros.physics.diff_drive import DRIVE_OPTIONS, DRIVE_PRESETS
from delay_comp_ros.physics.plant import ODOMETRY, PhysicsOptions
from delay_comp_ros.physics.plants import PLANTS
from delay_comp_ros.physics.tyres import CONTACTS

_D = PhysicsOptions()

#: plant behind the delays, then the physics plant's settings (read-only)
PLANT_PARAMS = (
    Param("plant", "kinematic", "plant behind the delays (kinematic: the model)", choices=PLANTS),
    Param("model", _D.model, "physics: husky or the path of a URDF file"),
    Param(
        "max_wheel_torque",
        _D.max_wheel_torque,
        "physics: torque limit per wheel motor, N m",
        float_range=(1e-3, 1e4),
    ),
    Param("track_width", 0.0, "physics: m (0: the model's)", float_range=(0.0, 10.0)),
    Param("wheel_radius", 0.0, "physics: m (0: the model's)", float_range=(0.0, 5.0)),
    Param(
        "physics_dt",
        _D.physics_dt,
        "physics: engine step, s (a divisor of dt)",
        float_range=(1e-5, 0.01),
    ),
    Param("odometry", "truth", "physics: base pose or wheel dead reckoning", choices=ODOMETRY),
    Param(
        "wheel_noise",
        0.0,
        "physics: wheel-rate noise of wheel odometry, rad/s (seeded)",
        float_range=(0.0, 100.0),
    ),
    Param("contact", _D.contact, "physics: the wheels' ground friction", choices=CONTACTS),
    Param(
        "slip_velocity",
        _D.slip_velocity,
        "physics, contact isotropic: slip speed of full friction, m/s",
        float_range=(1e-4, 1.0),
    ),
    Param(
        "drive", "none", "physics: the robot-side drive controller", choices=tuple(DRIVE_PRESETS)
    ),
    *(
        Param(name, 0.0, f"physics drive: {what} (0: the drive's)", float_range=(0.0, high))
        for name, high, what in DRIVE_OPTIONS
    ),
)


def physics_options(p: dict[str, Any]) -> PhysicsOptions:
    """PhysicsOptions from the declared values (a ConfigError names a bad one)."""
    return PhysicsOptions(
        model=p["model"],
        max_wheel_torque=p["max_wheel_torque"],
        track_width=p["track_width"],
        wheel_radius=p["wheel_radius"],
        physics_dt=p["physics_dt"],
        odometry=p["odometry"],
        wheel_noise=p["wheel_noise"],
        drive=p["drive"],
        contact=p["contact"],
        slip_velocity=p["slip_velocity"],
        **{name: p[name] for name, _, _ in DRIVE_OPTIONS},
    )
