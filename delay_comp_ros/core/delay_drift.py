"""The drift of an estimated delay: dD/dt per input from its run of good fits (a least-squares
line through the latest of them against their stamps, core/delay_estimator.py)."""

from __future__ import annotations

from collections import deque

import numpy as np
from numpy.typing import NDArray

from delay_comp_ros.core.types import FloatArray

__all__ = ["DelayDrift"]


class DelayDrift:
    """Per input, the slope of the last ``span`` good fits against their stamps (0 until there
    are ``span`` of them), refitted every ``period`` updates, clipped to +-``max_drift``; a run
    starts over where the fit broke or jumped by more than ``jump``."""

    def __init__(self, m: int, span: int, period: int, jump: float, max_drift: float) -> None:
        self.m, self.span, self.period = m, span, period
        self.jump, self.max_drift = float(jump), float(max_drift)
        self.reset()

    def reset(self) -> None:
        """No runs of good fits."""
        self.runs: list[deque[tuple[float, float]]] = [
            deque(maxlen=self.span) for _ in range(self.m)
        ]  # (stamp, raw) per input over its run of good fits
        self.slope = np.zeros(self.m)

    def update(
        self,
        fit: int,
        stamp: FloatArray,
        raw: FloatArray,
        good: NDArray[np.bool_],
        broken: NDArray[np.bool_],
    ) -> FloatArray:
        """The slopes after fit number ``fit``: ``raw`` per input at its ``stamp`` (s), ``good``
        where it was trusted, ``broken`` where the delay changed (a new run)."""
        for i, run in enumerate(self.runs):
            jump = good[i] and run and abs(raw[i] - run[-1][1]) > self.jump
            if broken[i] or jump:
                run.clear()
                self.slope[i] = 0.0
            if not good[i]:
                continue
            run.append((float(stamp[i]), float(raw[i])))
            if len(run) >= self.span and fit % self.period == 0:
                t, d = np.array(run).T
                t = t - t.mean()
                slope = float(t.dot(d - d.mean()) / t.dot(t))
                self.slope[i] = min(max(slope, -self.max_drift), self.max_drift)
        return self.slope
