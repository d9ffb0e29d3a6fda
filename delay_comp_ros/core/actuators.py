"""The actuators behind the delay queues: per input a rate limit, saturation, lag and gain.

Discrete-time semantics on the control grid (normative; docs/timing.md, "Actuators"). Let w_i[s]
be the command of input i that leaves its delay queue at plant step s (u_{i, s-d_i}). Then

    r_i[s] = ratelimit_i(w_i[s], r_i[s-1]), then saturated to [min_value, max_value]
    y_i[s] = a_i y_i[s-1] + (1 - a_i) r_i[s],   a_i = exp(-dt / tau_i)   (tau_i = 0: y_i = r_i)
    applied_i[s] = k_i y_i[s]

held over step s (the plant integrates a piecewise-constant input). The rate limit and the
saturation are core/limiter.py's SpeedLimiter (max_rate is its acceleration bound, max_value its
velocity bound). Before step 0 the actuators are at rest: r_i[-1] = y_i[-1] = 0. Each input is
filtered on its own, independently of the state X, so the applied sequence is a filter of the
delayed command sequence: whoever knows the commands knows what acts, exactly.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.limiter import SpeedLimiter
from delay_comp_ros.core.types import FloatArray

__all__ = ["Actuator", "ActuatorModel", "INPUT_KEYS"]

#: the keys of one input's entry in ``ActuatorModel.from_dict``
INPUT_KEYS = ("name", "gain", "tau", "max_rate", "max_value", "min_rate", "min_value")


def _finite(name: str, value: Any, give: str) -> float:
    """value as a finite float; anything else refused."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(f"{name}: {value!r} not accepted; give {give}")
    return float(value)


@dataclass(frozen=True)
class Actuator:
    """One input after its delay queue: rate limit and saturation, a first-order lag, a gain."""

    gain: float = 1.0
    tau: float = 0.0
    limiter: SpeedLimiter | None = None
    name: str = "actuator"

    def __post_init__(self) -> None:
        gain = _finite(f"{self.name}.gain", self.gain, "a number > 0")
        if gain <= 0.0:
            raise ConfigError(f"{self.name}.gain: {gain!r} not accepted; give a number > 0")
        tau = _finite(f"{self.name}.tau", self.tau, "a time constant >= 0 s (0 = no lag)")
        if tau < 0.0:
            raise ConfigError(
                f"{self.name}.tau: {tau!r} not accepted; give a time constant >= 0 s (0 = no lag)"
            )
        object.__setattr__(self, "gain", gain)
        object.__setattr__(self, "tau", tau)

    @property
    def active(self) -> bool:
        """Whether the actuator changes anything (not unit gain, no lag and no limits)."""
        return self.gain != 1.0 or self.tau > 0.0 or self.limiter is not None

    def to_entry(self) -> dict[str, float]:
        """The keys of its entry in ``ActuatorModel.from_dict`` that differ from the defaults."""
        out: dict[str, float] = {}
        if self.gain != 1.0:
            out["gain"] = self.gain
        if self.tau > 0.0:
            out["tau"] = self.tau
        lim = self.limiter
        if lim is not None:
            for key, high, low in (
                ("rate", lim.max_acceleration, lim.min_acceleration),
                ("value", lim.max_velocity, lim.min_velocity),
            ):
                if high is not None:
                    out[f"max_{key}"] = high
                    if low is not None and low != -high:
                        out[f"min_{key}"] = low
        return out

    def pole(self, dt: float) -> float:
        """a = exp(-dt / tau), 0 without a lag."""
        return math.exp(-dt / self.tau) if self.tau > 0.0 else 0.0

    def step(self, w: float, limited: float, lag: float, dt: float) -> tuple[float, float, float]:
        """(applied, limited, lag) after one step with the command w leaving the queue."""
        if self.limiter is not None:
            w = self.limiter.limit(w, limited, dt)
        if self.tau > 0.0:
            a = self.pole(dt)
            y = a * lag + (1.0 - a) * w
        else:
            y = w
        return (y if self.gain == 1.0 else self.gain * y), w, y

    def filter(
        self, w: ArrayLike, limited: float, lag: float, dt: float
    ) -> tuple[FloatArray, float, float]:
        """The applied values of the commands w leaving the queue on successive steps, from the
        state (limited, lag), and the state after the last."""
        values = np.asarray(w, dtype=np.float64).reshape(-1)
        out = np.empty(values.size)
        for s, value in enumerate(values):
            out[s], limited, lag = self.step(float(value), limited, lag, dt)
        return out, limited, lag


def _limiter(where: str, entry: Mapping[str, Any]) -> SpeedLimiter | None:
    """The rate limit and saturation of one entry, validated under its own key names."""
    keys = ("max_rate", "max_value", "min_rate", "min_value")
    if all(entry.get(key) is None for key in keys):
        return None
    bounds: dict[str, float | None] = {}
    for key in ("max_rate", "max_value"):
        value = entry.get(key)
        bounds[key] = None if value is None else _finite(f"{where}.{key}", value, "a number > 0")
        if (limit := bounds[key]) is not None and limit <= 0.0:
            raise ConfigError(f"{where}.{key}: {limit!r} not accepted; give a number > 0")
    for key, bound, give in (
        ("min_rate", "max_rate", "a number < 0 (a deceleration)"),
        ("min_value", "max_value", "a number <= max_value"),
    ):
        value, high = entry.get(key), bounds[bound]
        bounds[key] = low = None if value is None else _finite(f"{where}.{key}", value, give)
        if low is None:
            continue
        if high is None:
            raise ConfigError(f"{where}.{key}: {low!r} not accepted; give {bound} too")
        if (key == "min_rate" and low >= 0.0) or (key == "min_value" and low > high):
            raise ConfigError(f"{where}.{key}: {low!r} not accepted; give {give}")
    return SpeedLimiter(
        max_velocity=bounds["max_value"],
        max_acceleration=bounds["max_rate"],
        min_velocity=bounds["min_value"],
        min_acceleration=bounds["min_rate"],
        name=where,
    )


def _actuator(where: str, entry: Any) -> Actuator:
    """One input's Actuator from its plain dict."""
    if not isinstance(entry, Mapping):
        raise ConfigError(f"{where}: {entry!r} not accepted; give a mapping such as {{gain: 0.9}}")
    unknown = sorted(str(key) for key in set(entry) - set(INPUT_KEYS))
    if unknown:
        raise ConfigError(
            f"{where}: unknown key(s) {unknown} not accepted; give {', '.join(INPUT_KEYS)}"
        )
    name = entry.get("name", where)
    if not isinstance(name, str):
        raise ConfigError(f"{where}.name: {name!r} not accepted; give a string")
    return Actuator(
        gain=entry.get("gain", 1.0),
        tau=entry.get("tau", 0.0),
        limiter=_limiter(where, entry),
        name=where,
    )


@dataclass(frozen=True)
class ActuatorModel:
    """One Actuator per input; the state is (2, m): the previous limited values, the lags."""

    inputs: tuple[Actuator, ...]

    @property
    def m(self) -> int:
        """Number of inputs."""
        return len(self.inputs)

    @property
    def active(self) -> bool:
        """Whether any input's actuator changes anything."""
        return any(a.active for a in self.inputs)

    @classmethod
    def identity(cls, m: int) -> ActuatorModel:
        """m inputs with unit gain, no lag and no limits."""
        return cls(tuple(Actuator(name=f"actuators.inputs[{i}]") for i in range(m)))

    @classmethod
    def from_limiters(cls, limiters: Sequence[SpeedLimiter | None]) -> ActuatorModel:
        """Rate limit and saturation only, one limiter (or None) per input."""
        return cls(
            tuple(
                Actuator(limiter=lim, name=f"actuators.inputs[{i}]")
                for i, lim in enumerate(limiters)
            )
        )

    @classmethod
    def from_dict(cls, mapping: Any, m: int, where: str = "actuators") -> ActuatorModel:
        """From ``{inputs: [{name, gain, tau, max_rate, max_value, min_rate, min_value}, ...]}``,
        one entry per input (validated; a ConfigError names the key, under ``where``)."""
        if not isinstance(mapping, Mapping):
            raise ConfigError(
                f"{where}: {mapping!r} not accepted; give a mapping with the key inputs"
            )
        unknown = sorted(str(key) for key in set(mapping) - {"inputs"})
        if unknown:
            raise ConfigError(f"{where}: unknown key(s) {unknown} not accepted; give inputs")
        return cls.from_entries(mapping.get("inputs"), m, f"{where}.inputs")

    @classmethod
    def from_entries(cls, entries: Any, m: int, where: str = "actuators.inputs") -> ActuatorModel:
        """From the list of one entry per input (the value of ``inputs``), validated."""
        if not isinstance(entries, list | tuple):
            raise ConfigError(f"{where}: {entries!r} not accepted; give a list of {m} entries")
        if len(entries) != m:
            raise ConfigError(
                f"{where}: {len(entries)} entries not accepted for a system with "
                f"{m} inputs; give one entry per input"
            )
        return cls(tuple(_actuator(f"{where}[{i}]", e) for i, e in enumerate(entries)))

    def to_dict(self, names: Sequence[str] = ()) -> dict[str, Any]:
        """The mapping ``from_dict`` reads back (``names``: the entries' labels, optional)."""
        entries = []
        for i, actuator in enumerate(self.inputs):
            entry: dict[str, Any] = {"name": names[i]} if i < len(names) and names[i] else {}
            entries.append({**entry, **actuator.to_entry()})
        return {"inputs": entries}

    def check_inputs(self, m: int, where: str) -> None:
        """Refuse a model for another number of inputs than m."""
        if self.m != m:
            raise ConfigError(
                f"actuators: a model of {self.m} inputs not accepted for {where} with {m} "
                "inputs; give one actuator per input"
            )

    def rest(self) -> FloatArray:
        """The state before step 0: at rest (previous limited values and lags zero)."""
        return np.zeros((2, self.m))

    def step(self, w: ArrayLike, state: FloatArray, dt: float) -> FloatArray:
        """The applied inputs of one step with the commands w leaving the queues; ``state`` (2, m)
        is advanced in place."""
        values = np.asarray(w, dtype=np.float64)
        out = np.empty(self.m)
        for i, actuator in enumerate(self.inputs):
            out[i], state[0, i], state[1, i] = actuator.step(
                float(values[i]), float(state[0, i]), float(state[1, i]), dt
            )
        return out

    def filter(self, commands: ArrayLike, state: FloatArray, dt: float) -> FloatArray:
        """(N, m) applied inputs of N successive steps' commands; ``state`` advanced in place."""
        rows = np.asarray(commands, dtype=np.float64).reshape(-1, self.m)
        out = np.empty(rows.shape)
        for i, actuator in enumerate(self.inputs):
            out[:, i], state[0, i], state[1, i] = actuator.filter(
                rows[:, i], float(state[0, i]), float(state[1, i]), dt
            )
        return out
