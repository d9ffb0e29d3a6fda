"""Speed limits of a robot-side drive: velocity and acceleration bounds per axis."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from delay_comp_ros.core.types import FloatArray

from .errors import ConfigError


def _number(name: str, value: float | None, give: str) -> float | None:
    """value as a float, or None; a non-finite or non-numeric value refused."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(f"{name}: {value!r} not accepted; give {give}")
    return float(value)


@dataclass(frozen=True)
class SpeedLimiter:
    """One axis: v within [min, max]_velocity and dv/dt within [min, max]_acceleration.

    None turns a bound off; a minimum left out is minus the maximum (a deceleration limit is
    min_acceleration < 0). ``limit`` clamps the acceleration against the previous command first,
    then the velocity, as ros2_controllers' SpeedLimiter does.
    """

    max_velocity: float | None = None
    max_acceleration: float | None = None
    min_velocity: float | None = None
    min_acceleration: float | None = None
    name: str = "limits"

    def __post_init__(self) -> None:
        n = self.name
        vmax = _number(f"{n}.max_velocity", self.max_velocity, "a number > 0, or none")
        amax = _number(f"{n}.max_acceleration", self.max_acceleration, "a number > 0, or none")
        vmin = _number(f"{n}.min_velocity", self.min_velocity, "a number, or none")
        amin = _number(f"{n}.min_acceleration", self.min_acceleration, "a number < 0, or none")
        if vmax is not None and vmax <= 0.0:
            raise ConfigError(f"{n}.max_velocity: {vmax!r} not accepted; give a number > 0")
        if amax is not None and amax <= 0.0:
            raise ConfigError(f"{n}.max_acceleration: {amax!r} not accepted; give a number > 0")
        if amin is not None and amin >= 0.0:
            raise ConfigError(
                f"{n}.min_acceleration: {amin!r} not accepted; give a number < 0 (a deceleration)"
            )
        if vmin is not None and vmax is None:
            raise ConfigError(f"{n}.min_velocity: {vmin!r} not accepted; give max_velocity too")
        if amin is not None and amax is None:
            raise ConfigError(
                f"{n}.min_acceleration: {amin!r} not accepted; give max_acceleration too"
            )
        if vmin is not None and vmax is not None and vmin > vmax:
            raise ConfigError(
                f"{n}.min_velocity: {vmin!r} not accepted; give at most max_velocity {vmax!r}"
            )
        if vmax is not None:
            object.__setattr__(self, "min_velocity", -vmax if vmin is None else vmin)
        if amax is not None:
            object.__setattr__(self, "min_acceleration", -amax if amin is None else amin)

    @property
    def has_velocity_limits(self) -> bool:
        """Whether the velocity is bounded."""
        return self.max_velocity is not None

    @property
    def has_acceleration_limits(self) -> bool:
        """Whether the acceleration is bounded."""
        return self.max_acceleration is not None

    def limit_acceleration(self, v: float, v0: float, dt: float) -> float:
        """v with (v - v0) / dt held to [min_acceleration, max_acceleration]."""
        if self.max_acceleration is None or self.min_acceleration is None:
            return v
        dv = min(max(v - v0, self.min_acceleration * dt), self.max_acceleration * dt)
        return v0 + dv

    def limit_velocity(self, v: float) -> float:
        """v held to [min_velocity, max_velocity]."""
        if self.max_velocity is None or self.min_velocity is None:
            return v
        return min(max(v, self.min_velocity), self.max_velocity)

    def limit(self, v: float, v0: float, dt: float) -> float:
        """The command v limited against the previous command v0 over dt."""
        return self.limit_velocity(self.limit_acceleration(v, v0, dt))


@dataclass(frozen=True)
class DriveLimits:
    """Limits of a unicycle's inputs (omega, v): the angular and the linear axis (None: free)."""

    angular: SpeedLimiter | None = None
    linear: SpeedLimiter | None = None

    @property
    def active(self) -> bool:
        """Whether any axis is limited."""
        return self.angular is not None or self.linear is not None

    def limit(self, u: FloatArray, previous: FloatArray, dt: float) -> FloatArray:
        """The command (omega, v) = u limited against the previously applied one."""
        out = np.array(u, dtype=np.float64)
        for i, axis in enumerate((self.angular, self.linear)):
            if axis is not None:
                out[i] = axis.limit(float(out[i]), float(previous[i]), dt)
        return out
