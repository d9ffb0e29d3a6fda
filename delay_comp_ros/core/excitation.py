"""Excitation experiments: open-loop steps and chirps per input, within given bounds.

Each input's commands are rest, then steps between random levels (large and small, either
sign, each held long enough for the robot to settle), then a chirp (a sine whose frequency
sweeps up), then rest again; all within |u_i| <= amplitude_i and, where a rate bound is given,
|u_i[k] - u_i[k-1]| <= rate_i dt. The levels and holds are seeded, independently per input.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from delay_comp_ros.core.actuators import ActuatorModel
from delay_comp_ros.core.delays import Delays
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.loop import DelayedPlant
from delay_comp_ros.core.simulate import SimResult
from delay_comp_ros.core.systems import System
from delay_comp_ros.core.types import FloatArray

__all__ = ["Excitation", "drive_open_loop"]

#: fractions of the duration: rest, steps, chirp (the rest of it: rest again)
REST, STEPS, CHIRP = 0.05, 0.55, 0.3
#: how long a step's level is held, s
HOLD = (0.4, 1.2)
#: the chirp's lowest frequency, Hz, and its highest (also at most a tenth of 1 / dt)
CHIRP_HZ = (0.1, 2.0)


def _positive(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(f"{name}: {value!r} not accepted; give a number > 0")
    if value <= 0:
        raise ConfigError(f"{name}: {value!r} not accepted; give a number > 0")
    return float(value)


@dataclass(frozen=True)
class Excitation:
    """Per input the largest command and (None: steps) the largest rate; duration, step, seed."""

    amplitude: tuple[float, ...]
    rate: tuple[float | None, ...] = ()
    T: float = 20.0
    dt: float = 0.01
    seed: int = 0

    def __post_init__(self) -> None:
        amplitude = tuple(_positive(f"amplitude[{i}]", a) for i, a in enumerate(self.amplitude))
        if not amplitude:
            raise ConfigError("amplitude: empty not accepted; give one bound per input")
        rate = tuple(self.rate) or (None,) * len(amplitude)
        if len(rate) != len(amplitude):
            raise ConfigError(
                f"rate: {len(rate)} bounds not accepted for {len(amplitude)} inputs; give one "
                "per input (or none)"
            )
        rate = tuple(None if r is None else _positive(f"rate[{i}]", r) for i, r in enumerate(rate))
        dt = _positive("dt", self.dt)
        if _positive("T", self.T) < 20 * dt:
            raise ConfigError(f"T: {self.T!r} not accepted; give at least 20 steps of dt")
        object.__setattr__(self, "amplitude", amplitude)
        object.__setattr__(self, "rate", rate)

    @property
    def m(self) -> int:
        """Number of inputs."""
        return len(self.amplitude)

    @property
    def n_steps(self) -> int:
        """Number of command steps in [0, T)."""
        return round(self.T / self.dt)

    def commands(self) -> FloatArray:
        """(N, m) commands, one row per step of dt."""
        seeds = np.random.SeedSequence(self.seed).spawn(self.m)
        out = np.empty((self.n_steps, self.m))
        for i in range(self.m):
            rng = np.random.default_rng(seeds[i])
            out[:, i] = self._input(rng, self.amplitude[i], self.rate[i])
        return out

    def _input(self, rng: np.random.Generator, amplitude: float, rate: float | None) -> FloatArray:
        n, dt = self.n_steps, self.dt
        u = np.zeros(n)
        start = round(REST * n)
        steps_end = start + round(STEPS * n)
        chirp_end = steps_end + round(CHIRP * n)
        k, j = start, 0
        while k < steps_end:
            hold = max(5, round(rng.uniform(*HOLD) / dt))
            size = rng.uniform(0.7, 1.0) if j % 2 == 0 else rng.uniform(0.1, 0.5)
            size = 1.0 if j == 0 else size  # the bound itself, once
            u[k : min(k + hold, steps_end)] = amplitude * size * rng.choice((-1.0, 1.0))
            k, j = k + hold, j + 1
        t = dt * np.arange(chirp_end - steps_end)
        if t.size:
            f0, f1 = CHIRP_HZ[0], min(CHIRP_HZ[1], 0.1 / dt)
            span = max(float(t[-1]), dt)
            phase = 2.0 * math.pi * (f0 * t + 0.5 * (f1 - f0) / span * t**2)
            u[steps_end:chirp_end] = 0.6 * amplitude * np.sin(phase)
        if rate is not None:
            u = _rate_limited(u, rate * dt)
        return np.clip(u, -amplitude, amplitude)


def _rate_limited(u: FloatArray, step: float) -> FloatArray:
    """u with every change from one command to the next held to |du| <= step (from rest)."""
    out = np.empty_like(u)
    previous = 0.0
    for k, value in enumerate(u.tolist()):
        previous += min(max(value - previous, -step), step)
        out[k] = previous
    return out


def drive_open_loop(
    system: System,
    delays: Delays,
    commands: ArrayLike,
    actuators: ActuatorModel | None = None,
    x0: Sequence[float] | None = None,
    noise: float = 0.0,
    seed: int = 0,
    plant: Any = None,
) -> SimResult:
    """The kinematic plant driven by the given commands (no predictor, no feedback).

    ``applied`` is what acts (after the queue and the actuators); P is zero (nothing predicted).
    ``plant``: another plant with DelayedPlant's ``x``, ``step`` and ``applied`` (a physics
    robot behind the same delays) instead.
    """
    u = np.asarray(commands, dtype=np.float64).reshape(-1, system.m)
    start = np.zeros(system.n) if x0 is None else np.asarray(x0, dtype=np.float64)
    if plant is None:
        plant = DelayedPlant(system, delays, start, None, noise, seed, actuators=actuators)
    n = u.shape[0]
    xs = np.empty((n + 1, system.n))
    applied = np.empty((n, system.m))
    xs[0] = plant.x
    for k in range(n):
        xs[k + 1] = plant.step(u[k])
        applied[k] = plant.applied
    t = delays.dt * np.arange(n + 1, dtype=np.float64)
    return SimResult(t, xs, u, applied, np.zeros((n, system.m, system.n)), delays)
