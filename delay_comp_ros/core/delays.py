"""Input delays as integer step counts, and the command history (the commands in flight)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.types import FloatArray


def validate_dt(dt: float) -> float:
    """Return dt as a float, or raise ConfigError if it is not a positive finite number."""
    if not isinstance(dt, int | float) or not math.isfinite(dt) or dt <= 0:
        raise ConfigError(
            f"dt: {dt!r} is not accepted; give a positive number of seconds, e.g. 0.001"
        )
    return float(dt)


def delay_steps(delay: float, dt: float, name: str = "delays") -> int:
    """Return D / dt as an integer, or raise ConfigError if D is not a positive multiple of dt."""
    if not math.isfinite(delay) or delay <= 0:
        raise ConfigError(
            f"{name}: {delay!r} s is not accepted; each delay must be a positive number"
        )
    steps = round(delay / dt)
    if steps < 1 or abs(steps * dt - delay) > 1e-9 * max(1.0, delay):
        raise ConfigError(
            f"{name}: {delay!r} s is not a multiple of dt = {dt!r} s; "
            f"use a multiple such as {max(steps, 1) * dt:.6g}"
        )
    return steps


@dataclass(frozen=True)
class Delays:
    """Input delays D_1 <= ... <= D_m in seconds and their step counts d_i = D_i / dt."""

    seconds: tuple[float, ...]
    dt: float
    steps: tuple[int, ...] = field(init=False)

    def __post_init__(self) -> None:
        dt = validate_dt(self.dt)
        seconds = tuple(float(d) for d in self.seconds)
        if not seconds:
            raise ConfigError("delays: empty; give one delay per input, e.g. [0.25, 0.6]")
        steps = tuple(delay_steps(d, dt) for d in seconds)
        if any(b < a for a, b in zip(steps, steps[1:], strict=False)):
            raise ConfigError(
                f"delays: {list(seconds)} must be sorted, D_1 <= ... <= D_m "
                "(order the inputs by delay)"
            )
        object.__setattr__(self, "seconds", tuple(s * dt for s in steps))
        object.__setattr__(self, "dt", dt)
        object.__setattr__(self, "steps", steps)

    @property
    def m(self) -> int:
        """Number of inputs."""
        return len(self.steps)

    @property
    def max_steps(self) -> int:
        """d_m, the longest delay in steps (the length of the command history)."""
        return self.steps[-1]

    def steps_array(self) -> NDArray[np.int64]:
        """d_i as an int64 array."""
        return np.asarray(self.steps, dtype=np.int64)

    def seconds_array(self) -> FloatArray:
        """D_i as a float array."""
        return np.asarray(self.seconds, dtype=np.float64)


def initial_history_array(initial: ArrayLike | None, delays: Delays) -> FloatArray:
    """Expand an initial history (None, one value per input, or a (d_m, m) array) to (d_m, m)."""
    length, m = delays.max_steps, delays.m
    if initial is None:
        return np.zeros((length, m))
    arr = np.asarray(initial, dtype=np.float64)
    if arr.shape == (m,):
        return np.tile(arr, (length, 1))
    if arr.shape == (length, m):
        return arr.copy()
    raise ConfigError(
        f"initial_history: shape {arr.shape} not accepted; give {m} values (one per input) "
        f"or a ({length}, {m}) array"
    )


class CommandHistory:
    """The commands of the last d_m steps for every input: the inputs in flight.

    Step k's command is recorded with ``record(k, u)``. Steps that were never recorded (a missed
    control step) are filled with the previous command: the plant holds the last command it got.
    """

    def __init__(
        self,
        delays: Delays,
        initial: ArrayLike | None = None,
        capacity: int = 4096,
        keep: int = 0,
    ) -> None:
        self.delays = delays
        self.length = delays.max_steps
        self.keep = max(int(keep), 0)  # steps kept beyond d_m, for span() (measurement delay)
        self._buf = np.empty((self.length + self.keep + max(capacity, 1), delays.m))
        self._buf[: self.length] = initial_history_array(initial, delays)
        self._pos = self.length  # row where the command of step `next_step` goes
        self.next_step = 0

    def _append(self, u: FloatArray) -> None:
        if self._pos == self._buf.shape[0]:
            kept = self.length + self.keep
            self._buf[:kept] = self._buf[self._pos - kept : self._pos]
            self._pos = kept
        self._buf[self._pos] = u
        self._pos += 1
        self.next_step += 1

    def fill_to(self, k: int) -> int:
        """Hold the last command for steps next_step .. k-1; return how many steps were filled."""
        missing = k - self.next_step
        held = min(missing, self.length + self.keep + 1)  # beyond: all the held value
        self.next_step += max(missing - held, 0)
        for _ in range(max(held, 0)):
            self._append(self._buf[self._pos - 1].copy())
        return max(missing, 0)

    def record(self, k: int, u: ArrayLike) -> None:
        """Record the command computed at step k (steps before k that are missing are held)."""
        if k < self.next_step:
            raise ValueError(
                f"command for step {k} arrives after step {self.next_step - 1} was recorded"
            )
        self.fill_to(k)
        self._append(np.asarray(u, dtype=np.float64))

    def window(self, k: int | None = None) -> FloatArray:
        """The (d_m, m) commands of steps k-d_m .. k-1 (a view; k defaults to next_step)."""
        if k is not None and k != self.next_step:
            self.fill_to(k)
            if k != self.next_step:
                raise ValueError(
                    f"history holds steps up to {self.next_step - 1}, asked for step {k}"
                )
        return self._buf[self._pos - self.length : self._pos]

    def last(self) -> FloatArray:
        """The most recent command (or the initial history's last row)."""
        return self._buf[self._pos - 1]

    def span(self, start: int, stop: int) -> FloatArray:
        """The (stop - start, m) commands of steps start .. stop-1 (a view; stop <= next_step,
        start >= next_step - d_m - keep)."""
        first = self._pos - (self.next_step - start)
        if stop > self.next_step or start > stop or first < 0:
            raise ValueError(
                f"history holds steps {self.next_step - self.length - self.keep} .. "
                f"{self.next_step - 1}, asked for {start} .. {stop - 1}"
            )
        return self._buf[first : first + (stop - start)]
