"""Settings that must be numbers > 0 or one of their words: the checks of ``estimate_delays``
(core/delay_estimator.py, core/retargeting.py)."""

from __future__ import annotations

import math
from dataclasses import fields
from typing import ClassVar

from delay_comp_ros.core.errors import ConfigError

__all__ = ["WHERE", "PositiveSettings"]

WHERE = "estimate_delays"


class PositiveSettings:
    """A frozen dataclass of settings that must all be numbers > 0, except those named in
    ``CHOICES``: one of their words (one-line ConfigError)."""

    CHOICES: ClassVar[dict[str, tuple[str, ...]]] = {}

    def __post_init__(self) -> None:
        for f in fields(self):  # type: ignore[arg-type]
            value = getattr(self, f.name)
            words = self.CHOICES.get(f.name)
            if words is not None:
                if value not in words:
                    raise ConfigError(
                        f"{WHERE}.{f.name}: {value!r} not accepted; give one of {', '.join(words)}"
                    )
                continue
            ok = isinstance(value, int | float) and not isinstance(value, bool)
            if not ok or not math.isfinite(value) or value <= 0:
                raise ConfigError(f"{WHERE}.{f.name}: {value!r} not accepted; give a number > 0")

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """The settings' names."""
        return tuple(f.name for f in fields(cls))  # type: ignore[arg-type]
