"""Differential (skid-steer) drive kinematics: (omega, v) <-> wheel angular velocities."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from delay_comp_ros.core.types import FloatArray


@dataclass(frozen=True)
class DiffDrive:
    """Track width (m, between the left and right wheel centres) and wheel radius (m)."""

    track_width: float
    wheel_radius: float

    def wheel_speeds(self, omega: float, v: float) -> tuple[float, float]:
        """Inverse kinematics: left and right wheel rates (rad/s) for (omega, v)."""
        half = 0.5 * self.track_width * omega
        return (v - half) / self.wheel_radius, (v + half) / self.wheel_radius

    def body_rates(self, left: float, right: float) -> tuple[float, float]:
        """Forward kinematics: (omega, v) of the base from the left and right wheel rates."""
        r = self.wheel_radius
        return r * (right - left) / self.track_width, 0.5 * r * (right + left)


def integrate_odometry(pose: FloatArray, omega: float, v: float, dt: float) -> FloatArray:
    """Dead reckoning of (x, y, yaw) over dt under constant (omega, v) (exact arc)."""
    x, y, yaw = pose
    if abs(omega) < 1e-12:
        return np.array([x + v * dt * np.cos(yaw), y + v * dt * np.sin(yaw), yaw])
    yaw2 = yaw + omega * dt
    r = v / omega
    return np.array(
        [x + r * (np.sin(yaw2) - np.sin(yaw)), y - r * (np.cos(yaw2) - np.cos(yaw)), yaw2]
    )
