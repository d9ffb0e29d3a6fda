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


#: a delay within this relative distance (on a 1 s scale at least) of a multiple of dt is on it
GRID_RTOL = 1e-9


def dead_time_steps(delay: float, dt: float, name: str = "delays") -> tuple[int, float]:
    """(s, offset) of a dead time D: D = s dt on the dt grid (offset 0), else D = (s - 1) dt +
    offset with 0 < offset < dt; s >= 1 commands are in flight. ConfigError unless D > 0."""
    if not isinstance(delay, int | float) or not math.isfinite(delay) or delay <= 0:
        raise ConfigError(
            f"{name}: {delay!r} s is not accepted; each delay must be a positive number"
        )
    steps = round(delay / dt)
    if steps >= 1 and abs(steps * dt - delay) <= GRID_RTOL * max(1.0, delay):
        return steps, 0.0
    steps = math.floor(delay / dt) + 1
    return steps, float(delay - (steps - 1) * dt)


def delay_steps(delay: float, dt: float, name: str = "delays") -> int:
    """Return D / dt as an integer, or raise ConfigError if D is not a positive multiple of dt."""
    steps, offset = dead_time_steps(delay, dt, name)
    if offset:
        raise ConfigError(
            f"{name}: {delay!r} s is not a multiple of dt = {dt!r} s; "
            f"use a multiple such as {max(round(delay / dt), 1) * dt:.6g}"
        )
    return steps


@dataclass(frozen=True)
class Piece:
    """Part [start, end) of a plant step on which input i applies the command sent
    ``lags[i]`` steps before the step's own."""

    start: float
    end: float
    lags: tuple[int, ...]

    @property
    def h(self) -> float:
        """The piece's length."""
        return self.end - self.start


@dataclass(frozen=True)
class Delays:
    """Input delays D_1 <= ... <= D_m in seconds and their step counts d_i.

    On the dt grid D_i = d_i dt. Off it (a dead time such as 0.137 s at dt 10 ms) D_i =
    (d_i - 1) dt + offsets[i]: the command of step j acts from inside step j + d_i - 1, at
    ``offsets[i]`` into it, and a plant step is split into ``pieces()`` at those offsets.
    """

    seconds: tuple[float, ...]
    dt: float
    steps: tuple[int, ...] = field(init=False)
    offsets: tuple[float, ...] = field(init=False)

    def __post_init__(self) -> None:
        dt = validate_dt(self.dt)
        seconds = tuple(float(d) for d in self.seconds)
        if not seconds:
            raise ConfigError("delays: empty; give one delay per input, e.g. [0.25, 0.6]")
        split = [dead_time_steps(d, dt) for d in seconds]
        steps, offsets = tuple(s for s, _ in split), tuple(o for _, o in split)
        exact = tuple(s * dt if not o else d for (s, o), d in zip(split, seconds, strict=True))
        if any(b < a for a, b in zip(exact, exact[1:], strict=False)):
            raise ConfigError(
                f"delays: {list(seconds)} must be sorted, D_1 <= ... <= D_m "
                "(order the inputs by delay)"
            )
        object.__setattr__(self, "seconds", exact)
        object.__setattr__(self, "dt", dt)
        object.__setattr__(self, "steps", steps)
        object.__setattr__(self, "offsets", offsets)

    @property
    def m(self) -> int:
        """Number of inputs."""
        return len(self.steps)

    @property
    def on_grid(self) -> bool:
        """Whether every delay is a multiple of dt (one piece per plant step)."""
        return not any(self.offsets)

    @property
    def max_steps(self) -> int:
        """d_m, the longest delay in steps (the length of the command history)."""
        return max(self.steps)

    def steps_array(self) -> NDArray[np.int64]:
        """d_i as an int64 array."""
        return np.asarray(self.steps, dtype=np.int64)

    def seconds_array(self) -> FloatArray:
        """D_i as a float array."""
        return np.asarray(self.seconds, dtype=np.float64)

    def pieces(self) -> tuple[Piece, ...]:
        """A plant step cut at every offset: on each piece input i applies the command of step
        j - lags[i] (on the grid: one piece, lags d_i)."""
        cuts = sorted({o for o in self.offsets if o})
        starts = [0.0, *cuts]
        ends = [*cuts, self.dt]
        out = []
        for a, b in zip(starts, ends, strict=True):
            lags = tuple(
                s - 1 if o and a >= o else s for s, o in zip(self.steps, self.offsets, strict=True)
            )
            out.append(Piece(a, b, lags))
        return tuple(out)


def require_grid(delays: Delays, what: str) -> None:
    """Refuse delays off the dt grid where ``what`` does not handle them yet."""
    if not delays.on_grid:
        raise ConfigError(
            f"delays: {list(delays.seconds)} s (not all multiples of dt = {delays.dt:g} s) not "
            f"accepted by {what}; give multiples of dt, or the predictor exact, published or none "
            "on the kinematic plant"
        )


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
