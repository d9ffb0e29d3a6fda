"""Measurement delay (SPEC §6): odometry X(t_m) carried to the control time t_c >= t_m.

Input i acting on the plant at time s was sent at s - D_i, so every command acting on
[t_m, t_c) is in the command history: the carry is the plant model run over that interval with
those commands, exact for the exact model (a partial first step when t_m is off the dt grid).
Also here: the odometry schedule of a plant that samples every p steps and publishes L steps
later (what the simulator node does), and the choice of the latest usable sample.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from delay_comp_ros.core import kernels
from delay_comp_ros.core.actuator_params import NO_PARAMS, NO_STATE, actuator_params
from delay_comp_ros.core.actuators import ActuatorModel
from delay_comp_ros.core.delays import CommandHistory, Delays
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.realised import RealisedErrors
from delay_comp_ros.core.systems import System
from delay_comp_ros.core.types import FloatArray

TRIGGERS = ("odom", "timer")
#: a stamp within this fraction of dt of a grid point is on the grid
GRID_TOLERANCE = 1e-6


def grid_step(t: float, dt: float) -> tuple[int, float]:
    """(j, rest): t = j dt + rest with 0 <= rest < dt; rest = 0 within GRID_TOLERANCE dt."""
    j = round(t / dt)
    if abs(t - j * dt) <= GRID_TOLERANCE * dt:
        return j, 0.0
    j = math.floor(t / dt)
    return j, t - j * dt


def lookback_steps(max_age: float, dt: float) -> int:
    """Steps of history beyond d_m that a carry over up to max_age seconds needs."""
    return math.ceil(max_age / dt - GRID_TOLERANCE) + 1 if max_age > 0 else 0


def carry(
    system: System,
    delays: Delays,
    history: CommandHistory,
    x_m: ArrayLike,
    t_m: float,
    k: int,
) -> FloatArray:
    """X^(t_k) from X(t_m), t_m <= t_k = k dt, with the commands acting on [t_m, t_k).

    On plant step j input i applies the command of step j - d_i; ``history`` must hold the
    steps up to k - 1 (``history.window(k)`` fills it) and d_m + (k - j_m) steps back.
    """
    j_m, rest = grid_step(t_m, delays.dt)
    return carry_from(system, delays, history, x_m, j_m, rest, k)


def carry_from(
    system: System,
    delays: Delays,
    history: CommandHistory,
    x_m: ArrayLike,
    j_m: int,
    rest: float,
    k: int,
    actuated: tuple[ActuatorModel, FloatArray] | None = None,
) -> FloatArray:
    """``carry`` from t_m = j_m dt + rest (0 <= rest < dt), on the pieces of every plant step
    when the delays are off the dt grid (``Delays.pieces``); ``actuated``: (model, its state at
    the start of step j_m), advanced over the pieces before t_m too."""
    dt = delays.dt
    x = np.array(x_m, dtype=np.float64)
    if j_m >= k:  # t_m = t_k (or ahead of it, within a tolerance): nothing to carry
        return x
    commands = history.span(j_m - delays.max_steps, k)  # steps j_m - d_m .. k-1
    columns = np.arange(delays.m)
    if delays.on_grid and actuated is None:
        offset = delays.max_steps - delays.steps_array()
        for j in range(j_m, k):
            u = commands[j - j_m + offset, columns]
            h = dt - rest if j == j_m and rest > 0.0 else dt
            x = np.asarray(system.step(x, u, h), dtype=np.float64)
        return x
    model, state = (None, None) if actuated is None else (actuated[0], actuated[1].copy())
    pieces = [(p.start, p.end, delays.max_steps - np.asarray(p.lags)) for p in delays.pieces()]
    for j in range(j_m, k):
        for start, end, offset in pieces:
            u = commands[j - j_m + offset, columns]
            if model is not None and state is not None:
                u = model.step(u, state, end - start)
            if j == j_m and end <= rest:
                continue
            h = end - (max(start, rest) if j == j_m else start)
            x = np.asarray(system.step(x, u, h), dtype=np.float64)
    return x


class Carry:
    """``carry_from`` compiled for one system, its delays and actuator model (the same
    arithmetic on the same pieces); ``compiled`` is False where the system has no step kernel,
    and a call is then ``carry_from`` itself."""

    def __init__(
        self, system: System, delays: Delays, actuators: ActuatorModel | None = None
    ) -> None:
        self.system, self.delays, self.actuators = system, delays, actuators
        step = system.step_kernel
        self._kernel = kernels.carry_kernel(step) if step is not None else None
        self._measure = kernels.carry_kernel(step, "measure_due") if step is not None else None
        pieces = delays.pieces()
        self._starts = np.array([p.start for p in pieces], dtype=np.float64)
        self._ends = np.array([p.end for p in pieces], dtype=np.float64)
        lags = np.array([p.lags for p in pieces], dtype=np.int64).reshape(len(pieces), delays.m)
        self._rows = delays.max_steps - lags
        active = actuators is not None and actuators.active
        self._prm = actuator_params(actuators, delays.dt) if active and actuators else None

    @property
    def compiled(self) -> bool:
        """Whether the compiled kernel carries (else ``carry_from``)."""
        return self._kernel is not None

    def __call__(
        self,
        history: CommandHistory,
        x_m: ArrayLike,
        j_m: int,
        rest: float,
        k: int,
        state: FloatArray | None = None,
    ) -> FloatArray:
        """``carry_from(system, delays, history, x_m, j_m, rest, k, (actuators, state))``;
        ``state``: the actuator state at the start of step j_m (with an actuator model)."""
        if self._kernel is None:
            acting = None if self.actuators is None or state is None else (self.actuators, state)
            return carry_from(self.system, self.delays, history, x_m, j_m, rest, k, acting)
        x = np.asarray(x_m, dtype=np.float64)  # the kernel copies it
        if j_m >= k:
            return x.copy()
        commands = history.span(j_m - self.delays.max_steps, k)
        out = np.empty(x.size)
        self._kernel(x, j_m, rest, k, commands, *self._geometry(state), out)
        return out

    def measure_due(
        self,
        errors: RealisedErrors,
        x: FloatArray,
        k: int,
        history: CommandHistory,
        state: FloatArray | None = None,
    ) -> FloatArray:
        """``errors.measure(x, k, forward)`` with every carry by this one, in one compiled call
        (k >= 1; ``state``: the actuator state at step k - 1); its ``errors`` array."""
        assert self._measure is not None  # compiled: the caller checks
        commands = history.span(k - 1 - self.delays.max_steps, k)
        x = np.ascontiguousarray(x, dtype=np.float64)
        geometry = self._geometry(state)
        self._measure(x, k, *errors.ring(k), commands, *geometry, errors.errors, errors.max)
        return errors.errors

    def _geometry(
        self, state: FloatArray | None
    ) -> tuple[FloatArray, FloatArray, NDArray[np.int64], FloatArray, FloatArray]:
        """The kernels' pieces, rows, actuator state and numbers (without a state: as
        ``carry_from`` without the model)."""
        if self._prm is None or state is None:
            return self._starts, self._ends, self._rows, NO_STATE, NO_PARAMS
        return self._starts, self._ends, self._rows, state, self._prm


@dataclass(frozen=True)
class OdomSchedule:
    """Odometry sampled at steps round(j p), p = period / dt (0: every step), and published
    round(latency / dt) steps later: the simulator node's ``odom_rate`` / ``odom_latency``."""

    dt: float
    period: float = 0.0
    latency: float = 0.0

    def __post_init__(self) -> None:
        if not math.isfinite(self.period) or self.period < 0:
            raise ConfigError(
                f"odom_period: {self.period!r} not accepted; give seconds >= 0 (0 = every step)"
            )
        if self.period and self.period < self.dt * (1 - 1e-9):
            raise ConfigError(
                f"odom_period: {self.period!r} not accepted; give at least dt = {self.dt!r} s "
                "or 0 for every step"
            )
        if not math.isfinite(self.latency) or self.latency < 0:
            raise ConfigError(
                f"odom_latency: {self.latency!r} not accepted; give seconds >= 0 (0 = none)"
            )

    @property
    def every_step(self) -> bool:
        """Sampled every step and published at once (the plain lockstep loop)."""
        return self.period == 0.0 and self.latency_steps == 0

    @property
    def period_steps(self) -> float:
        """p, the sampling period in steps (1 for every step)."""
        return self.period / self.dt if self.period else 1.0

    @property
    def latency_steps(self) -> int:
        """The latency in whole steps."""
        return round(self.latency / self.dt)


class OdomStream:
    """The plant's odometry as the predictor receives it: samples in, due samples out."""

    def __init__(self, schedule: OdomSchedule) -> None:
        self.schedule = schedule
        self._samples = 0
        self._queue: deque[tuple[int, float, FloatArray]] = deque()

    def sample(self, k: int, x: ArrayLike) -> None:
        """The plant is at step k with state x: sample it if the schedule says so."""
        if k >= round(self._samples * self.schedule.period_steps):
            self._samples += 1
            due = k + self.schedule.latency_steps
            self._queue.append((due, k * self.schedule.dt, np.array(x, dtype=np.float64)))

    def due(self, k: int) -> list[tuple[float, FloatArray]]:
        """(t_m, x_m) of the samples published at step k, oldest first."""
        out = []
        while self._queue and self._queue[0][0] <= k:
            _, t_m, x = self._queue.popleft()
            out.append((t_m, x))
        return out


@dataclass
class Measurement:
    """One odometry sample: X(t_m), and whether a control step has used it yet."""

    t: float
    x: FloatArray
    used: bool = False


class MeasurementBuffer:
    """Accepted odometry samples; ``latest(t_c)`` is the newest stamped t_m <= t_c."""

    def __init__(self) -> None:
        self._samples: deque[Measurement] = deque()

    def clear(self) -> None:
        """Forget every sample (a clock jump back, a reset)."""
        self._samples.clear()

    def push(self, t_m: float, x: ArrayLike) -> None:
        """Add a sample (stamps must advance: the caller rejects the others)."""
        self._samples.append(Measurement(float(t_m), np.array(x, dtype=np.float64)))

    @property
    def newest_stamp(self) -> float | None:
        """The newest stamp received, or None."""
        return self._samples[-1].t if self._samples else None

    def latest(self, t_c: float, dt: float) -> Measurement | None:
        """The newest sample with t_m <= t_c (on the dt grid's tolerance); older ones dropped."""
        limit = t_c + GRID_TOLERANCE * dt
        while len(self._samples) > 1 and self._samples[1].t <= limit:
            self._samples.popleft()
        if self._samples and self._samples[0].t <= limit:
            return self._samples[0]
        return None
