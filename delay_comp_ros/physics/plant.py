"""A wheeled robot in a physics engine, behind the same delay queues as core.loop.DelayedPlant."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from delay_comp_ros.conventions import quaternion_yaw, unwrap
from delay_comp_ros.core.delays import Delays, require_grid
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.loop import DelayLine
from delay_comp_ros.core.types import FloatArray
from delay_comp_ros.physics.diff_drive import (
    DRIVE_OPTIONS,
    DRIVE_PRESETS,
    DriveController,
    DriveSettings,
    drive_settings,
)
from delay_comp_ros.physics.drive import DiffDrive, integrate_odometry
from delay_comp_ros.physics.engine import World, model_path
from delay_comp_ros.physics.tyres import CONTACTS, IsotropicTyres

ODOMETRY = ("truth", "wheels")
#: resolution of the wheel motors' rate setpoints, rad/s. The engine's contact solver turns
#: differences at round-off level into differences of 1e-6 within a second, so commands equal
#: to round-off (an odometry message's yaw quaternion and back) must give equal setpoints.
SETPOINT_RESOLUTION = 1e-6


def _in_range(name: str, value: float, low: float, high: float, give: str) -> float:
    if not isinstance(value, int | float) or not math.isfinite(value) or not low <= value <= high:
        raise ConfigError(f"{name}: {value!r} not accepted; give {give}")
    return float(value)


@dataclass(frozen=True)
class PhysicsOptions:
    """The physics plant's settings; 0 for track_width / wheel_radius means: from the model.

    ``drive`` names the robot-side drive controller (physics.diff_drive.DRIVE_PRESETS); its
    multipliers, limits and cmd_vel_timeout, when not 0, replace the preset's. ``contact``:
    the wheels' ground friction, the engine's own or isotropic Coulomb friction
    (physics.tyres.IsotropicTyres, with ``slip_velocity``).
    """

    model: str = "husky"
    max_wheel_torque: float = 40.0
    track_width: float = 0.0
    wheel_radius: float = 0.0
    physics_dt: float = 1e-3
    odometry: str = "truth"
    wheel_noise: float = 0.0
    drive: str = "none"
    wheel_separation_multiplier: float = 0.0
    wheel_radius_multiplier: float = 0.0
    max_angular_velocity: float = 0.0
    max_angular_acceleration: float = 0.0
    max_linear_velocity: float = 0.0
    max_linear_acceleration: float = 0.0
    cmd_vel_timeout: float = 0.0
    contact: str = "engine"
    slip_velocity: float = 0.05

    def __post_init__(self) -> None:
        _in_range("max_wheel_torque", self.max_wheel_torque, 1e-3, 1e4, "N m in [0.001, 10000]")
        _in_range("track_width", self.track_width, 0.0, 10.0, "m in (0, 10], or 0 (the model's)")
        _in_range("wheel_radius", self.wheel_radius, 0.0, 5.0, "m in (0, 5], or 0 (the model's)")
        _in_range("physics_dt", self.physics_dt, 1e-5, 0.01, "s in [1e-5, 0.01], e.g. 0.001")
        _in_range("wheel_noise", self.wheel_noise, 0.0, 100.0, "rad/s in [0, 100] (0 = off)")
        if self.odometry not in ODOMETRY:
            raise ConfigError(
                f"odometry: {self.odometry!r} not accepted; give {' or '.join(ODOMETRY)}"
            )
        for name, high, _ in DRIVE_OPTIONS:
            _in_range(name, getattr(self, name), 0.0, high, f"(0, {high:g}], or 0 (the drive's)")
        if self.contact not in CONTACTS:
            raise ConfigError(
                f"contact: {self.contact!r} not accepted; give {' or '.join(CONTACTS)}"
            )
        _in_range("slip_velocity", self.slip_velocity, 1e-4, 1.0, "m/s in [0.0001, 1]")
        if self.drive not in DRIVE_PRESETS:
            raise ConfigError(
                f"drive: {self.drive!r} not accepted; give one of {', '.join(DRIVE_PRESETS)}"
            )

    def drive_settings(self) -> DriveSettings:
        """The drive controller: the preset with the options that are not 0."""
        overrides = {name: getattr(self, name) for name, _, _ in DRIVE_OPTIONS}
        return drive_settings(self.drive, **overrides)


class PhysicsPlant:
    """The robot in PyBullet behind one FIFO per input (core.loop.DelayLine).

    Per control step: the applied (omega, v) become left / right wheel rate targets through the
    drive's inverse kinematics, the wheel motors track them in velocity control with a torque
    limit, the engine steps (``physics_dt`` substeps) with ground contacts (``contact``: the
    engine's friction or IsotropicTyres'), and the state is the
    base pose (x, y, yaw unwrapped), or the wheels' dead reckoning with ``odometry: wheels``.
    The drive controller (``options.drive``, physics.diff_drive) stands between the queues and
    the motors; with one, ``twist`` is the forward kinematics of the measured wheel rates.
    ``noise`` displaces the base by w_k dt (w_k ~ U(-noise, noise)^3, seeded) as in DelayedPlant.
    """

    def __init__(
        self,
        delays: Delays,
        x0: ArrayLike,
        initial_history: ArrayLike | None = None,
        noise: float = 0.0,
        seed: int = 0,
        options: PhysicsOptions | None = None,
    ) -> None:
        self.options = options = options or PhysicsOptions()
        require_grid(delays, "the physics plant")
        if delays.m != 2:
            raise ConfigError(
                f"plant: a wheeled robot takes 2 inputs (omega, v), not {delays.m}; "
                "give the unicycle's delays"
            )
        x0 = np.array(x0, dtype=np.float64)
        if x0.shape != (3,):
            raise ConfigError(f"x0: {x0.tolist()} not accepted; give (x, y, yaw)")
        self.delays = delays
        self.substeps = max(1, round(delays.dt / options.physics_dt))
        if abs(self.substeps * options.physics_dt - delays.dt) > 1e-9 * delays.dt:
            raise ConfigError(
                f"physics_dt: {options.physics_dt:g} s not accepted; give a divisor of "
                f"dt = {delays.dt:g} s"
            )
        self.world = World(model_path(options.model), options.physics_dt, (x0[0], x0[1], x0[2]))
        self.controller = DriveController(options.drive_settings(), self._drive(), delays)
        self.drive = self.controller.kinematics
        self.tyres = None
        if options.contact == "isotropic":
            self.tyres = IsotropicTyres(self.world, self.left + self.right, options.slip_velocity)
        self.measured = np.zeros(delays.m)
        self.k = 0
        self.noise = float(noise)
        self.rng = np.random.default_rng(seed)
        self.line = DelayLine(delays, initial_history)
        self.applied = np.zeros(delays.m)
        self.truth = x0.copy()
        self.x = x0.copy()
        pb = self.world.pb
        self._velocity_control = pb.VELOCITY_CONTROL
        # the joints' default velocity motors off, so that the torque limit is the one set here
        joints = self.left + self.right
        pb.setJointMotorControlArray(
            self.world.robot,
            joints,
            pb.VELOCITY_CONTROL,
            targetVelocities=[0.0] * len(joints),
            forces=[0.0] * len(joints),
            physicsClientId=self.world.client,
        )

    def _drive(self) -> DiffDrive:
        """Left and right wheel joints (revolute about the lateral axis) and the drive geometry."""
        wheels = [j for j in self.world.joints() if abs(abs(j[3][1]) - 1.0) < 1e-6]
        if len(wheels) < 2:
            self.world.close()
            raise ConfigError(
                f"model: {self.options.model!r} not accepted (it has {len(wheels)} wheel joints "
                "turning about y); give a differential or skid-steer drive"
            )
        mid = float(np.mean([j[2][1] for j in wheels]))
        self.left = [j[0] for j in wheels if j[2][1] > mid]
        self.right = [j[0] for j in wheels if j[2][1] < mid]
        self._sign = {j[0]: float(np.sign(j[3][1])) for j in wheels}
        if not self.left or not self.right:
            self.world.close()
            raise ConfigError(
                f"model: {self.options.model!r} not accepted (no left and right wheels); "
                "give a differential or skid-steer drive"
            )
        ys = {j[0]: j[2][1] for j in wheels}
        track = self.options.track_width or float(
            np.mean([ys[j] for j in self.left]) - np.mean([ys[j] for j in self.right])
        )
        radius = self.options.wheel_radius or self.world.wheel_radius(self.left[0])
        if radius <= 0.0:
            self.world.close()
            raise ConfigError(
                f"wheel_radius: the model {self.options.model!r} has no cylinder wheels; "
                "give wheel_radius in m"
            )
        return DiffDrive(track, radius)

    @property
    def t(self) -> float:
        """Time of the current step."""
        return self.k * self.delays.dt

    def base_pose(self) -> FloatArray:
        """Ground-truth (x, y, yaw) of the base, yaw unwrapped against the previous one."""
        pb, w = self.world.pb, self.world
        pos, q = pb.getBasePositionAndOrientation(w.robot, physicsClientId=w.client)
        yaw = unwrap(quaternion_yaw(*q), float(self.truth[2]))
        return np.array([pos[0], pos[1], yaw])

    def wheel_rates(self) -> tuple[float, float]:
        """Mean measured left and right wheel rates, rad/s (forward positive)."""
        pb, w = self.world.pb, self.world
        states = pb.getJointStates(w.robot, self.left + self.right, physicsClientId=w.client)
        rates = [s[1] * self._sign[j] for s, j in zip(states, self.left + self.right, strict=True)]
        n = len(self.left)
        return float(np.mean(rates[:n])), float(np.mean(rates[n:]))

    def drive_wheels(self, u: FloatArray) -> None:
        """Wheel rate targets for (omega, v) = u (to SETPOINT_RESOLUTION), each motor limited
        to max_wheel_torque."""
        rates = self.drive.wheel_speeds(float(u[0]), float(u[1]))
        left, right = (round(r / SETPOINT_RESOLUTION) * SETPOINT_RESOLUTION for r in rates)
        joints = self.left + self.right
        targets = [left * self._sign[j] for j in self.left]
        targets += [right * self._sign[j] for j in self.right]
        w = self.world
        w.pb.setJointMotorControlArray(
            w.robot,
            joints,
            self._velocity_control,
            targetVelocities=targets,
            forces=[self.options.max_wheel_torque] * len(joints),
            physicsClientId=w.client,
        )

    @property
    def twist(self) -> FloatArray:
        """The body rates an odometry message carries: from the wheels with a drive controller,
        else the command applied on the last step."""
        return self.measured if self.controller.active else self.applied

    def advance(self, u: FloatArray) -> FloatArray:
        """Hold u (not delayed; through the drive controller) over one control step and return
        the new state."""
        self.applied = u = self.controller.command(u)
        self.drive_wheels(u)
        w = self.world
        for _ in range(self.substeps):
            if self.tyres is not None:
                self.tyres.apply()
            w.pb.stepSimulation(physicsClientId=w.client)
        if self.noise > 0.0:
            self._displace(self.rng.uniform(-self.noise, self.noise, size=3) * self.delays.dt)
        self.truth = self.base_pose()
        wheels = self.options.odometry == "wheels"
        if wheels or self.controller.active:
            left, right = self.wheel_rates()
            if wheels and self.options.wheel_noise > 0.0:
                left, right = (left, right) + self.rng.normal(0.0, self.options.wheel_noise, 2)
            self.measured = np.array(self.drive.body_rates(left, right))
        if wheels:
            omega, v = self.measured
            self.x = integrate_odometry(self.x, omega, v, self.delays.dt)
        else:
            self.x = self.truth.copy()
        self.k += 1
        return self.x

    def step(self, u: FloatArray, fresh: bool = True) -> FloatArray:
        """Apply the current step's command (through the delays) and advance one step (fresh:
        whether u is a new command, for the drive's cmd_vel_timeout)."""
        queued = self.line.push(self.k, u)
        self.controller.receive(self.k, fresh)
        return self.advance(queued)

    def _displace(self, dx: FloatArray) -> None:
        """Move the base by (dx, dy, dyaw), keeping its velocity."""
        pb, w = self.world.pb, self.world
        pos, q = pb.getBasePositionAndOrientation(w.robot, physicsClientId=w.client)
        lin, ang = pb.getBaseVelocity(w.robot, physicsClientId=w.client)
        roll, pitch, yaw = pb.getEulerFromQuaternion(q)
        q2 = pb.getQuaternionFromEuler((roll, pitch, yaw + dx[2]))
        pos2 = (pos[0] + dx[0], pos[1] + dx[1], pos[2])
        pb.resetBasePositionAndOrientation(w.robot, pos2, q2, physicsClientId=w.client)
        pb.resetBaseVelocity(w.robot, lin, ang, physicsClientId=w.client)

    def close(self) -> None:
        """Release the engine."""
        self.world.close()

    def __del__(self) -> None:
        world: Any = getattr(self, "world", None)
        if world is not None:
            world.close()
