"""``--plant`` and the physics plant's options, shared by ``simulate`` and ``physics``."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import Any

from delay_comp_ros.physics.diff_drive import DRIVE_OPTIONS, DRIVE_PRESETS
from delay_comp_ros.physics.plant import ODOMETRY, PhysicsOptions
from delay_comp_ros.physics.plants import PLANTS, plant_factory
from delay_comp_ros.physics.tyres import CONTACTS


def add_plant_arguments(p: argparse.ArgumentParser, plant: bool = True) -> None:
    """The plant behind the delays and the physics plant's settings."""
    d = PhysicsOptions()
    if plant:
        p.add_argument(
            "--plant",
            default="kinematic",
            help=f"plant behind the delays: {', '.join(PLANTS)} (default kinematic: the model)",
        )
    p.add_argument("--model", default=d.model, help="physics: husky or a URDF file (husky)")
    p.add_argument(
        "--max-wheel-torque",
        type=float,
        default=d.max_wheel_torque,
        help=f"physics: torque limit per wheel motor, N m ({d.max_wheel_torque:g})",
    )
    p.add_argument("--track-width", type=float, default=0.0, help="physics: m (0 = the model's)")
    p.add_argument("--wheel-radius", type=float, default=0.0, help="physics: m (0 = the model's)")
    p.add_argument(
        "--physics-dt",
        type=float,
        default=d.physics_dt,
        help=f"physics: engine step, a divisor of dt ({d.physics_dt:g} s)",
    )
    p.add_argument(
        "--odometry",
        default="truth",
        help=f"physics: {' or '.join(ODOMETRY)} (base pose, or wheel dead reckoning)",
    )
    p.add_argument(
        "--wheel-noise",
        type=float,
        default=0.0,
        help="physics: wheel-rate noise of wheel odometry, rad/s (0 = off; seeded by --seed)",
    )
    p.add_argument(
        "--contact",
        default=d.contact,
        help=f"physics: the wheels' ground friction, {' or '.join(CONTACTS)} ({d.contact}; "
        "isotropic: the same at every heading, docs/physics.md)",
    )
    p.add_argument(
        "--slip-velocity",
        type=float,
        default=d.slip_velocity,
        help=f"physics, contact isotropic: slip speed of full friction, m/s ({d.slip_velocity:g})",
    )
    p.add_argument(
        "--drive",
        default="none",
        help=f"robot-side drive controller: {', '.join(DRIVE_PRESETS)} (none; the kinematic "
        "plant takes its limits)",
    )
    for name, _, what in DRIVE_OPTIONS:
        flag = "--" + name.replace("_", "-")
        p.add_argument(flag, type=float, default=0.0, help=f"drive: {what} (0 = the drive's)")


def options_from_args(args: argparse.Namespace) -> PhysicsOptions:
    """PhysicsOptions from parsed arguments (raises ConfigError)."""
    return PhysicsOptions(
        model=args.model,
        max_wheel_torque=args.max_wheel_torque,
        track_width=args.track_width,
        wheel_radius=args.wheel_radius,
        physics_dt=args.physics_dt,
        odometry=args.odometry,
        wheel_noise=args.wheel_noise,
        drive=args.drive,
        contact=args.contact,
        slip_velocity=args.slip_velocity,
        **{name: getattr(args, name) for name, _, _ in DRIVE_OPTIONS},
    )


def factory_from_args(args: argparse.Namespace) -> Callable[..., Any] | None:
    """None for the kinematic plant without drive limits (core's DelayedPlant), else the
    plant's factory."""
    options = options_from_args(args)
    if args.plant == "kinematic" and not options.drive_settings().limits.active:
        return None
    return plant_factory(args.plant, options)
