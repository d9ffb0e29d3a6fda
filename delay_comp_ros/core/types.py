"""Names every layer shares: the array type, stamp -> step rounding, the divergence bound."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

#: a loop whose state leaves |X| <= DIVERGED_NORM (or turns non-finite) has diverged
DIVERGED_NORM = 50.0


def step_of_ns(ns: int, dt_ns: int) -> int:
    """The step index k = round(t / dt) of a time t = ns nanoseconds (halves round up)."""
    return (ns + dt_ns // 2) // dt_ns
