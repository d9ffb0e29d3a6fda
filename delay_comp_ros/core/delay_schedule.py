"""Time-varying input delays: D_i(s), the dead time of input i for the command stamped s.

Each input has a nominal delay and a list of changes, applied in time order to the value the
schedule has before them: ``step`` (from ``at`` on, ``to``), ``ramp`` (linear from the value at
``start`` to ``to`` at ``end``, ``to`` after), ``walk`` (from ``start`` on, a seeded random walk
of +- ``amplitude`` about that value, linear between knots every ``period`` s whose increments
are at most ``step`` < ``period``, so that the arrival s + D_i(s) stays increasing). No change:
a constant delay. The YAML mapping (docs/timing.md, "Time-varying delays")::

    inputs:
      - {nominal: 0.25, changes: [{kind: step, at: 15.0, to: 0.35}]}
      - {nominal: 0.6, changes: [{kind: ramp, start: 10, end: 30, to: 0.8}]}
    max_delay: 1.0

Bad input is one ConfigError naming the key.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from delay_comp_ros.core.delays import Delays, dead_time_steps, validate_dt
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.types import FloatArray

__all__ = ["DelaySchedule", "InputSchedule", "Ramp", "Step", "Walk", "load_schedule"]

WHERE = "delay_schedule"
KINDS = ("step", "ramp", "walk")
TOP_KEYS = ("inputs", "max_delay")
INPUT_KEYS = ("nominal", "changes")
CHANGE_KEYS = {
    "step": ("kind", "at", "to"),
    "ramp": ("kind", "start", "end", "to"),
    "walk": ("kind", "start", "amplitude", "period", "step", "seed"),
}
#: arrivals cached per input before the cache starts over
CACHE_SIZE = 1 << 16


@dataclass(frozen=True)
class Step:
    """D = ``to`` from ``at`` on."""

    at: float
    to: float

    @property
    def start(self) -> float:
        """When the change begins."""
        return self.at

    def value(self, s: float, before: float) -> float:
        """D(s) given the value ``before`` this change."""
        return self.to if s >= self.at else before

    def bounds(self, lo: float, hi: float) -> tuple[float, float]:
        """The range of D after this change, given its range before."""
        return min(lo, self.to), max(hi, self.to)


@dataclass(frozen=True)
class Ramp:
    """D linear from its value at ``start`` (``begin``) to ``to`` at ``end``; ``to`` after."""

    start: float
    end: float
    to: float
    begin: float = math.nan

    def value(self, s: float, before: float) -> float:
        """D(s) given the value ``before`` this change."""
        if s < self.start:
            return before
        if s >= self.end:
            return self.to
        return self.begin + (self.to - self.begin) * (s - self.start) / (self.end - self.start)

    def bounds(self, lo: float, hi: float) -> tuple[float, float]:
        """The range of D after this change, given its range before."""
        return min(lo, self.to), max(hi, self.to)


@dataclass
class Walk:
    """D = before + w(s) from ``start`` on: w linear between knots every ``period`` s, w = 0 at
    the first, each next w_n = clip(w_{n-1} + U(-step, step), -amplitude, amplitude) (seeded)."""

    start: float
    amplitude: float
    period: float
    step: float
    seed: int = 0
    _knots: list[float] = field(default_factory=lambda: [0.0], repr=False)
    _rng: np.random.Generator | None = field(default=None, repr=False)

    def _knot(self, n: int) -> float:
        if self._rng is None:
            self._rng = np.random.default_rng(self.seed)
        while len(self._knots) <= n:
            w = self._knots[-1]
            for inc in self._rng.uniform(-self.step, self.step, size=256).tolist():
                w = min(max(w + inc, -self.amplitude), self.amplitude)
                self._knots.append(w)
        return self._knots[n]

    def offset(self, s: float) -> float:
        """w(s) (0 before ``start``)."""
        if s < self.start:
            return 0.0
        u = (s - self.start) / self.period
        n = math.floor(u)
        a, b = self._knot(n), self._knot(n + 1)
        return a + (b - a) * (u - n)

    def value(self, s: float, before: float) -> float:
        """D(s) given the value ``before`` this change."""
        return before + self.offset(s)

    def bounds(self, lo: float, hi: float) -> tuple[float, float]:
        """The range of D after this change, given its range before."""
        return lo - self.amplitude, hi + self.amplitude


Change = Step | Ramp | Walk


@dataclass
class InputSchedule:
    """One input's D(s): the nominal delay and its changes in time order."""

    nominal: float
    changes: tuple[Change, ...] = ()

    def __post_init__(self) -> None:
        fixed: list[Change] = []
        for change in self.changes:
            if isinstance(change, Ramp):  # it starts from the value the schedule has there
                before = _compose(self.nominal, fixed, change.start)
                change = Ramp(change.start, change.end, change.to, before)
            fixed.append(change)
        self.changes = tuple(fixed)

    def delay(self, s: float) -> float:
        """D(s) in seconds."""
        return _compose(self.nominal, self.changes, s)

    def bounds(self) -> tuple[float, float]:
        """Lower and upper bounds of D(s) over all s."""
        lo = hi = self.nominal
        for change in self.changes:
            lo, hi = change.bounds(lo, hi)
        return lo, hi


def _compose(nominal: float, changes: Sequence[Change], s: float) -> float:
    d = nominal
    for change in changes:
        d = change.value(s, d)
    return d


class DelaySchedule:
    """D_i(s) for every input, at step dt: the arrival of each command, and the history the
    predictor needs (``history_steps`` = ceil(max_delay / dt) + 1)."""

    def __init__(
        self, inputs: Sequence[InputSchedule], dt: float, max_delay: float | None = None
    ) -> None:
        self.inputs = tuple(inputs)
        self.dt = validate_dt(dt)
        if not self.inputs:
            raise ConfigError(f"{WHERE}.inputs: empty; give one entry per input")
        self.bounds = tuple(s.bounds() for s in self.inputs)
        peak = max(hi for _, hi in self.bounds)
        for i, (lo, _) in enumerate(self.bounds):
            if lo <= 0:
                raise ConfigError(
                    f"{WHERE}.inputs[{i}]: the delay may fall to {lo:g} s, not accepted; give "
                    "changes that keep it above 0"
                )
        self.max_delay = peak if max_delay is None else float(max_delay)
        if peak > self.max_delay:
            raise ConfigError(
                f"{WHERE}.max_delay: {self.max_delay!r} s not accepted; the schedule reaches "
                f"{peak:g} s; give max_delay >= {peak:g} or smaller delays"
            )
        self.history_steps = math.ceil(self.max_delay / self.dt - 1e-9) + 1
        self._cache: list[dict[int, tuple[int, float]]] = [{} for _ in self.inputs]

    @property
    def m(self) -> int:
        """Number of inputs."""
        return len(self.inputs)

    @property
    def nominal(self) -> tuple[float, ...]:
        """The nominal delays (what a fixed-delay predictor assumes)."""
        return tuple(s.nominal for s in self.inputs)

    @property
    def constant(self) -> bool:
        """Whether no input's delay changes."""
        return not any(s.changes for s in self.inputs)

    def nominal_delays(self) -> Delays:
        """The nominal delays as ``Delays``."""
        return Delays(self.nominal, self.dt)

    def history_delays(self) -> Delays:
        """Every input at ``history_steps`` dt: the length of the command history needed."""
        return Delays((self.history_steps * self.dt,) * self.m, self.dt)

    def delay(self, i: int, s: float) -> float:
        """D_i(s) in seconds."""
        return self.inputs[i].delay(s)

    def delays_at(self, q: int) -> FloatArray:
        """D_i(t_q) of every input for the command of step q."""
        return np.array([self.delay(i, q * self.dt) for i in range(self.m)], dtype=np.float64)

    def arrival_time(self, i: int, q: int) -> float:
        """t_q + D_i(t_q): when the command of step q starts to act on input i."""
        return q * self.dt + self.delay(i, q * self.dt)

    def arrival(self, i: int, q: int) -> tuple[int, float]:
        """(j, offset): the command of step q acts on input i from ``offset`` (0 <= offset < dt)
        into step j, as ``Delays`` places a constant dead time (on the grid: offset 0)."""
        cache = self._cache[i]
        found = cache.get(q)
        if found is None:
            if len(cache) >= CACHE_SIZE:
                cache.clear()
            steps, offset = dead_time_steps(self.delay(i, q * self.dt), self.dt, WHERE)
            found = (q + steps, 0.0) if not offset else (q + steps - 1, offset)
            cache[q] = found
        return found

    @classmethod
    def constant_at(
        cls, seconds: Sequence[float], dt: float, max_delay: float | None = None
    ) -> DelaySchedule:
        """Constant delays D_i (a schedule without changes)."""
        return cls([InputSchedule(float(d)) for d in seconds], dt, max_delay)

    @classmethod
    def from_dict(cls, mapping: Any, m: int, dt: float) -> DelaySchedule:
        """From the YAML mapping for a system with m inputs at step dt (ConfigError naming
        the key)."""
        if not isinstance(mapping, Mapping):
            raise ConfigError(
                f"{WHERE}: {mapping!r} not accepted; give a mapping with {', '.join(TOP_KEYS)}"
            )
        _known(WHERE, mapping, TOP_KEYS)
        entries = mapping.get("inputs")
        if not isinstance(entries, list | tuple) or len(entries) != m:
            count = len(entries) if isinstance(entries, list | tuple) else repr(entries)
            raise ConfigError(
                f"{WHERE}.inputs: {count} not accepted; give a list of {m} entries, one per input"
            )
        inputs = [_input(f"{WHERE}.inputs[{i}]", e) for i, e in enumerate(entries)]
        max_delay = mapping.get("max_delay")
        if max_delay is not None:
            max_delay = _number(f"{WHERE}.max_delay", max_delay, positive=True)
        schedule = cls(inputs, dt, max_delay)
        try:
            schedule.nominal_delays()
        except ConfigError as err:
            raise ConfigError(f"{WHERE}.inputs: nominal {err}") from None
        return schedule

    @classmethod
    def load(cls, path: str | Path, m: int, dt: float) -> DelaySchedule:
        """From a YAML file (ConfigError if it cannot be read or is not a schedule)."""
        return cls.from_dict(read_mapping(path), m, dt)


def read_mapping(path: str | Path) -> Any:
    """The YAML mapping of a schedule file (ConfigError if it cannot be read)."""
    import yaml

    try:
        return yaml.safe_load(Path(path).read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as err:
        reason = " ".join(str(err).split())
        raise ConfigError(
            f"{WHERE}: {str(path)!r} not accepted ({reason}); give a readable YAML file"
        ) from None


def _known(where: str, mapping: Mapping[Any, Any], keys: Sequence[str]) -> None:
    unknown = sorted(str(k) for k in mapping if k not in keys)
    if unknown:
        raise ConfigError(
            f"{where}: unknown key(s) {unknown} not accepted; accepted: {', '.join(keys)}"
        )


def _number(where: str, value: Any, positive: bool = False) -> float:
    ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    if not ok:
        raise ConfigError(f"{where}: {value!r} not accepted; give a finite number")
    if positive and value <= 0:
        raise ConfigError(f"{where}: {value!r} not accepted; give a number > 0")
    return float(value)


def _input(where: str, entry: Any) -> InputSchedule:
    if not isinstance(entry, Mapping):
        raise ConfigError(f"{where}: {entry!r} not accepted; give a mapping with nominal, changes")
    _known(where, entry, INPUT_KEYS)
    if "nominal" not in entry:
        raise ConfigError(f"{where}.nominal: missing; give the nominal delay in s")
    nominal = _number(f"{where}.nominal", entry["nominal"], positive=True)
    changes = entry.get("changes") or []
    if not isinstance(changes, list | tuple):
        raise ConfigError(f"{where}.changes: {changes!r} not accepted; give a list of changes")
    out = [_change(f"{where}.changes[{c}]", change) for c, change in enumerate(changes)]
    starts = [c.start for c in out]
    if any(b < a for a, b in zip(starts, starts[1:], strict=False)):
        raise ConfigError(
            f"{where}.changes: start times {starts} not accepted; give the changes in time order"
        )
    return InputSchedule(nominal, tuple(out))


def _change(where: str, entry: Any) -> Change:
    if not isinstance(entry, Mapping) or entry.get("kind") not in KINDS:
        kind = entry.get("kind") if isinstance(entry, Mapping) else entry
        raise ConfigError(f"{where}.kind: {kind!r} not accepted; give one of {', '.join(KINDS)}")
    kind = str(entry["kind"])
    _known(where, entry, CHANGE_KEYS[kind])
    for key in CHANGE_KEYS[kind][1:]:
        if key not in entry and key not in ("step", "seed", "start"):
            raise ConfigError(f"{where}.{key}: missing; give it ({kind}: {CHANGE_KEYS[kind]})")

    def num(key: str, positive: bool = False, default: float | None = None) -> float:
        if key not in entry and default is not None:
            return default
        return _number(f"{where}.{key}", entry[key], positive)

    if kind == "step":
        return Step(num("at"), num("to", positive=True))
    if kind == "ramp":
        start, end = num("start"), num("end")
        if end <= start:
            raise ConfigError(f"{where}.end: {end!r} not accepted; give end > start = {start!r}")
        return Ramp(start, end, num("to", positive=True))
    amplitude, period = num("amplitude", positive=True), num("period", positive=True)
    step = num("step", positive=True, default=min(amplitude, period) / 2)
    if step >= period:
        raise ConfigError(
            f"{where}.step: {step!r} not accepted; give an increment below period = {period!r} s, "
            "so that commands keep their order"
        )
    seed = entry.get("seed", 0)
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise ConfigError(f"{where}.seed: {seed!r} not accepted; give an integer >= 0")
    return Walk(num("start", default=0.0), amplitude, period, step, seed)


def load_schedule(path: str | Path, m: int, dt: float) -> DelaySchedule | None:
    """The schedule of a YAML file, or None for an empty path (constant delays)."""
    return DelaySchedule.load(path, m, dt) if str(path) else None
