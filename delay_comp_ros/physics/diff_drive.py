"""The robot-side drive controller between the delay queues and the wheel motors.

It does what ros2_controllers' diff_drive_controller does with a cmd_vel: a command older than
``cmd_vel_timeout`` becomes zero, the velocity and acceleration limits act per axis against the
previous limited command (core.limiter.SpeedLimiter), and the inverse kinematics use the
effective wheel separation and radius (multiplier x the geometry). The wheel odometry's forward
kinematics use the same effective geometry, so a skid-steer base whose turning is calibrated by
``wheel_separation_multiplier`` also reports the yaw rate it turns at.

``DRIVE_PRESETS["husky"]`` carries Clearpath's shipped Husky values: wheel_separation_multiplier
1.875 (husky_control, kept in Clearpath's ROS 2 configuration), the ROS 2 Jazzy A200 limits
(linear 1.0 m/s and 1.0 m/s^2, angular 1.0 rad/s and 1.0 rad/s^2: this package runs on Jazzy,
so these are the limits a Husky under this stack drives with; ROS 1 husky_control allowed
2.0 rad/s and 6.0 rad/s^2), and cmd_vel_timeout 0.25 s (husky_control's value; ros2_controllers'
own default is 0.5 s). ``none`` is no drive controller: no multipliers, limits or timeout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from delay_comp_ros.core.delays import Delays
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.limiter import DriveLimits, SpeedLimiter
from delay_comp_ros.core.loop import DelayLine
from delay_comp_ros.core.types import FloatArray
from delay_comp_ros.physics.drive import DiffDrive

#: the limit settings by name (None: no limit), in (omega, v) order
LIMIT_FIELDS = (
    "max_angular_velocity",
    "max_angular_acceleration",
    "max_linear_velocity",
    "max_linear_acceleration",
)

#: the physics plant's drive options (0: the preset's value): name, upper bound, what it is
DRIVE_OPTIONS = (
    ("wheel_separation_multiplier", 100.0, "effective / geometric wheel separation"),
    ("wheel_radius_multiplier", 100.0, "effective / geometric wheel radius"),
    ("max_angular_velocity", 1e3, "|omega| limit, rad/s"),
    ("max_angular_acceleration", 1e3, "|d omega / dt| limit, rad/s^2"),
    ("max_linear_velocity", 1e3, "|v| limit, m/s"),
    ("max_linear_acceleration", 1e3, "|dv / dt| limit, m/s^2"),
    ("cmd_vel_timeout", 1e3, "zero once the last command is older, s"),
)


def _positive(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{name}: {value!r} not accepted; give a number > 0")
    if not math.isfinite(value) or value <= 0.0:
        raise ConfigError(f"{name}: {value!r} not accepted; give a number > 0")
    return float(value)


@dataclass(frozen=True)
class DriveSettings:
    """diff_drive_controller's settings: multipliers, symmetric limits per axis (None: free) and
    cmd_vel_timeout (s, 0: off)."""

    wheel_separation_multiplier: float = 1.0
    wheel_radius_multiplier: float = 1.0
    max_angular_velocity: float | None = None
    max_angular_acceleration: float | None = None
    max_linear_velocity: float | None = None
    max_linear_acceleration: float | None = None
    cmd_vel_timeout: float = 0.0

    def __post_init__(self) -> None:
        _positive("wheel_separation_multiplier", self.wheel_separation_multiplier)
        _positive("wheel_radius_multiplier", self.wheel_radius_multiplier)
        for name in LIMIT_FIELDS:
            value = getattr(self, name)
            if value is not None:
                _positive(name, value)
        timeout = self.cmd_vel_timeout
        if not isinstance(timeout, int | float) or not math.isfinite(timeout) or timeout < 0.0:
            raise ConfigError(f"cmd_vel_timeout: {timeout!r} not accepted; give s >= 0 (0 = off)")

    @property
    def limits(self) -> DriveLimits:
        """The limits as a core DriveLimits (an axis with no limit is None)."""
        axes = []
        for axis in ("angular", "linear"):
            vmax = getattr(self, f"max_{axis}_velocity")
            amax = getattr(self, f"max_{axis}_acceleration")
            free = vmax is None and amax is None
            axes.append(None if free else SpeedLimiter(vmax, amax, name=axis))
        return DriveLimits(*axes)

    @property
    def active(self) -> bool:
        """Whether the drive changes anything: a multiplier, a limit or a timeout."""
        return (
            self.wheel_separation_multiplier != 1.0
            or self.wheel_radius_multiplier != 1.0
            or self.limits.active
            or self.cmd_vel_timeout > 0.0
        )


#: the drive controllers by name
DRIVE_PRESETS: dict[str, DriveSettings] = {
    "none": DriveSettings(),
    "husky": DriveSettings(
        wheel_separation_multiplier=1.875,
        max_angular_velocity=1.0,
        max_angular_acceleration=1.0,
        max_linear_velocity=1.0,
        max_linear_acceleration=1.0,
        cmd_vel_timeout=0.25,
    ),
}


def drive_settings(preset: str, **overrides: float) -> DriveSettings:
    """The preset's settings with the overrides that are not 0 (0: the preset's value)."""
    if preset not in DRIVE_PRESETS:
        raise ConfigError(f"drive: {preset!r} not accepted; give one of {', '.join(DRIVE_PRESETS)}")
    fields = {name: value for name, value in overrides.items() if value != 0.0}
    return replace(DRIVE_PRESETS[preset], **fields)


class DriveController:
    """The drive between the queue and the motors: timeout, limiter, effective kinematics.

    ``receive(k, fresh)`` tells it whether step k's command was a new one; a command comes out
    of input i's queue d_i steps after it was sent, and once the last new one to come out is
    older than cmd_vel_timeout the input is zero. ``command(u)`` is what the motors get.
    """

    def __init__(self, settings: DriveSettings, geometry: DiffDrive, delays: Delays) -> None:
        self.settings, self.dt = settings, delays.dt
        self.kinematics = DiffDrive(
            settings.wheel_separation_multiplier * geometry.track_width,
            settings.wheel_radius_multiplier * geometry.wheel_radius,
        )
        self.limits = settings.limits
        self.active = settings.active
        self.previous = np.zeros(delays.m)
        self.timeout_steps = settings.cmd_vel_timeout / delays.dt
        self._steps = delays.steps_array().astype(np.float64)
        # the step each input's last new command was sent; the initial history arrives at step 0
        self._sent = DelayLine(delays, -self._steps)
        self._last_new = -self._steps
        self.age = np.zeros(delays.m)  # steps since each input's last new command arrived

    def receive(self, k: int, fresh: bool) -> None:
        """Step k's command enters the queues: a new one (fresh) or the held last one."""
        if self.timeout_steps <= 0.0:
            return
        if fresh:
            self._last_new = np.full_like(self._steps, float(k))
        sent = self._sent.push(k, self._last_new)
        self.age = k - (sent + self._steps)

    def command(self, u: FloatArray) -> FloatArray:
        """The command the wheels get for the queue's u: timed out to zero, then limited."""
        if not self.active:
            return u
        out = np.array(u, dtype=np.float64)
        if self.timeout_steps > 0.0:
            out[self.age > self.timeout_steps] = 0.0
        if self.limits.active:
            out = self.limits.limit(out, self.previous, self.dt)
        self.previous = out
        return out
