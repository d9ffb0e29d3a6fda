"""A closed-loop scenario: what to simulate, validated with messages that name the parameter."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

from delay_comp_ros.core.defaults import DT, DX
from delay_comp_ros.core.defaults import T as T_END
from delay_comp_ros.core.delays import Delays, validate_dt
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.registry import PREDICTORS, make_controller, make_system

__all__ = ["ConfigError", "Scenario"]


def _floats(name: str, values: Any, length: int | None = None) -> tuple[float, ...]:
    try:
        out = tuple(float(v) for v in values)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}: {values!r} is not a list of numbers") from None
    if length is not None and len(out) != length:
        raise ConfigError(f"{name}: {len(out)} values given, {length} expected")
    if not all(math.isfinite(v) for v in out):
        raise ConfigError(f"{name}: {list(out)} has a value that is not finite")
    return out


@dataclass
class Scenario:
    """The paper's scenario by default: unicycle, Pomet, D = (0.25, 0.6) s, dt = 1 ms, T = 10 s."""

    system: str = "unicycle"
    controller: str | None = None
    predictor: str = "exact"
    delays: tuple[float, ...] | None = None
    dt: float = DT
    T: float = T_END
    x0: tuple[float, ...] | None = None
    initial_history: tuple[float, ...] | None = None
    noise: float = 0.0
    seed: int = 0
    dx: float = DX
    options: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        sys_ = make_system(self.system)
        make_controller(self.controller, sys_)  # validates the name
        if self.controller is None:
            self.controller = sys_.default_controller
        if self.predictor not in PREDICTORS:
            raise ConfigError(
                f"predictor: unknown {self.predictor!r}; accepted: {', '.join(PREDICTORS)}"
            )
        self.dt = validate_dt(self.dt)
        if not math.isfinite(self.T) or self.T <= 0:
            raise ConfigError(f"T: {self.T!r} not accepted; give a positive duration in seconds")
        self.delays = _floats(
            "delays", self.delays if self.delays is not None else sys_.default_delays, sys_.m
        )
        self.x0 = _floats("x0", self.x0 if self.x0 is not None else sys_.default_x0, sys_.n)
        if self.initial_history is not None:
            self.initial_history = _floats("initial_history", self.initial_history, sys_.m)
        if not math.isfinite(self.noise) or self.noise < 0:
            raise ConfigError(
                f"noise: {self.noise!r} not accepted; give an amplitude >= 0 (0 = off)"
            )
        Delays(self.delays, self.dt)  # validates multiples of dt and the order

    @property
    def n_steps(self) -> int:
        """Number of control steps in [0, T)."""
        return round(self.T / self.dt)

    def make_delays(self) -> Delays:
        """The validated delays."""
        assert self.delays is not None
        return Delays(self.delays, self.dt)

    def to_dict(self) -> dict[str, Any]:
        """Plain-type dictionary (JSON / YAML)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Scenario:
        """Build from a mapping; unknown keys are a ConfigError that lists the accepted ones."""
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(
                f"scenario: unknown key(s) {unknown}; accepted: {', '.join(sorted(known))}"
            )
        return cls(**data)
