"""Realised prediction errors e_i,k = |P_i,k-d_i - X_k| (SPEC §5), measured online.

Off the dt grid P_i,j predicts X(t_j + D_i), inside step j + d_i - 1: it is carried to the next
grid step k = j + d_i with the commands that acted in between (``forward``) and compared there.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from delay_comp_ros.core.types import FloatArray

from .delays import Delays

#: forward(p, j, rest): the state p at t = j dt + rest carried to the step being measured
Forward = Callable[[FloatArray, int, float], FloatArray]


class RealisedErrors:
    """Each P_i is kept at the step it predicts, k + d_i, and compared with X when that comes."""

    def __init__(self, delays: Delays, n: int, lookback: int = 0) -> None:
        self.steps, self.offsets = delays.steps, delays.offsets
        self._ring = delays.max_steps + 1 + max(int(lookback), 0)  # lookback: late measurements
        self._pred = np.full((delays.m, self._ring, n), np.nan)
        self._pred_k = np.full((delays.m, self._ring), -1, dtype=np.int64)
        self._offsets = np.asarray(delays.offsets, dtype=np.float64)
        self.errors = np.full(delays.m, np.nan)  # e_i at the last measured step
        self.max = np.zeros(delays.m)

    def store(self, p: FloatArray, k: int) -> None:
        """Keep P_i,k (rows of p; missing rows count as NaN) for step k + d_i."""
        for i, d in enumerate(self.steps):
            slot = (k + d) % self._ring
            self._pred[i, slot] = p[i] if p.shape[0] > i else np.nan
            self._pred_k[i, slot] = k + d

    def ring(self, k: int) -> tuple[int, FloatArray, NDArray[np.int64], FloatArray]:
        """(slot, predictions, their steps, offsets): where step k's are kept, as the compiled
        measurement (``timing.Carry.measure_due``) reads them."""
        return k % self._ring, self._pred, self._pred_k, self._offsets

    def measure(self, x: FloatArray, k: int, forward: Forward | None = None) -> FloatArray:
        """e_i,k at state x, step k: NaN where no prediction for k exists, inf if not finite.
        Off the grid ``forward(p, j, rest)`` carries p from t = j dt + rest to t_k."""
        slot = k % self._ring
        errors, largest = self.errors, self.max
        for i, found in enumerate((self._pred_k[:, slot] == k).tolist()):
            if found:
                p = self._pred[i, slot]
                if self.offsets[i] and forward is not None:
                    p = forward(p, k - 1, self.offsets[i])
                elif self.offsets[i]:
                    errors[i] = math.nan
                    continue
                d = p - x
                e = math.sqrt(d.dot(d))  # np.linalg.norm's own arithmetic, without its checks
                e = e if math.isfinite(e) else math.inf
                errors[i] = e
                if e > largest[i]:
                    largest[i] = e
            else:
                errors[i] = math.nan
        return errors
