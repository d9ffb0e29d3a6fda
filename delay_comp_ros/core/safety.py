"""Command safety: never a non-finite command; magnitude and rate limits per input."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from delay_comp_ros.core.types import FloatArray

from .errors import ConfigError


@dataclass(frozen=True)
class CommandLimits:
    """|u_i| <= magnitude[i] and |u_i,k - u_i,k-1| / dt <= rate[i]; 0 turns a limit off."""

    magnitude: tuple[float, ...]
    rate: tuple[float, ...]

    @classmethod
    def off(cls, m: int) -> CommandLimits:
        """No limit on any of m inputs."""
        return cls((0.0,) * m, (0.0,) * m)

    def __post_init__(self) -> None:
        for name, values in (("magnitude", self.magnitude), ("rate", self.rate)):
            if not all(isinstance(v, int | float) and math.isfinite(v) and v >= 0 for v in values):
                raise ConfigError(
                    f"limits.{name}: {list(values)} not accepted; give numbers >= 0 (0 = no limit)"
                )
        if len(self.magnitude) != len(self.rate):
            raise ConfigError(
                f"limits: {len(self.magnitude)} magnitude and {len(self.rate)} rate limits; "
                "give one of each per input"
            )

    @property
    def active(self) -> bool:
        """True when any limit is on."""
        return any(self.magnitude) or any(self.rate)


@dataclass(frozen=True)
class Safe:
    """A command after the safety: the command, and whether it was clipped or not finite."""

    u: FloatArray
    limited: bool = False
    nonfinite: bool = False


class CommandLimiter:
    """Applies CommandLimits to each step's command; rate limits act against the last command."""

    def __init__(
        self, limits: CommandLimits, dt: float, initial: Sequence[float] | ArrayLike
    ) -> None:
        self.limits, self.dt = limits, dt
        self.previous = np.array(initial, dtype=np.float64)
        if self.previous.shape != (len(limits.magnitude),):
            raise ConfigError(
                f"limits: {len(limits.magnitude)} inputs limited, {self.previous.size} commands"
            )

    def apply(self, u: FloatArray) -> Safe:
        """The safe command for u (zero if u is not finite), remembered for the rate limit."""
        nonfinite = not all(map(math.isfinite, u.tolist()))
        if nonfinite:
            u = np.zeros_like(u)
        limited = False
        if self.limits.active:
            out = u.copy()
            for i, (mag, rate) in enumerate(
                zip(self.limits.magnitude, self.limits.rate, strict=True)
            ):
                step = rate * self.dt
                if step > 0:
                    out[i] = min(max(out[i], self.previous[i] - step), self.previous[i] + step)
                if mag > 0:
                    out[i] = min(max(out[i], -mag), mag)
            limited = not np.array_equal(out, u)
            u = out
        self.previous = u
        return Safe(u, limited, nonfinite)

    def reset(self, u: FloatArray) -> None:
        """A command sent outside the control step (a zero after a timeout) is the last one."""
        self.previous = np.array(u, dtype=np.float64)
