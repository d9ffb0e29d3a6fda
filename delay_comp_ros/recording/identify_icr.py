"""The point a skid-steer base turns about, from its poses: sideways slip against the turn.

Between two poses the base frame's chord has, across the midpoint heading, the component
2 d sin(dtheta / 2) when the base turns about a point d behind its base frame (a unicycle has
0; core/skid_steer.py). The least-squares d over the recording, with a segment bootstrap, is
``icr_offset``; it is reported only where it explains the sideways motion and stands clear of
its spread.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from delay_comp_ros.recording.identify_search import segment_weights

#: the yaw rate (rad/s) the recording must reach for the offset to be identifiable
MIN_TURN = 0.2
#: the share of the sideways motion the offset must explain, and how far clear of its spread
MIN_FIT = 0.5
MIN_SIGMAS = 5.0
#: below this (m) the base turns about its base frame: no offset is written
MIN_OFFSET = 0.005


@dataclass(frozen=True)
class OffsetEstimate:
    """icr_offset (m) with its bootstrap spread, its fit, and why it is not used (if so)."""

    value: float
    std: float
    interval: tuple[float, float]
    fit: float
    note: str | None = None

    @property
    def used(self) -> bool:
        """Whether the robot model takes it."""
        return self.note is None and abs(self.value) >= MIN_OFFSET

    def to_dict(self) -> dict[str, Any]:
        """JSON / YAML-ready figures."""
        return {
            "value": self.value,
            "std": self.std,
            "interval_95": list(self.interval),
            "fit_r2": self.fit,
            "note": self.note,
        }


def sideways(t: Any, x: Any) -> tuple[Any, Any]:
    """Per pose step: the chord across the midpoint heading, and 2 sin(dtheta / 2), both per s."""
    t, x = np.asarray(t, dtype=np.float64), np.asarray(x, dtype=np.float64)
    span, d = np.diff(t), np.diff(x, axis=0)
    keep = (span > 0) & np.all(np.isfinite(d), axis=1)
    span, d, theta = span[keep], d[keep], x[:-1, 2][keep]
    mid = theta + 0.5 * d[:, 2]
    across = (-d[:, 0] * np.sin(mid) + d[:, 1] * np.cos(mid)) / span
    turn = 2.0 * np.sin(0.5 * d[:, 2]) / span
    return across, turn


def icr_offset(t: Any, x: Any, seed: int = 0) -> OffsetEstimate:
    """The turning point's offset from the poses (x, y, theta) at times t."""
    across, turn = sideways(t, x)
    nan = (math.nan, math.nan)
    if turn.size < 10 or float(np.max(np.abs(turn), initial=0.0)) < MIN_TURN:
        quiet = (
            f"icr_offset: not excited: the base never turned faster than {MIN_TURN:g} rad/s; "
            "record turns while driving"
        )
        return OffsetEstimate(math.nan, math.nan, nan, math.nan, quiet)
    value = float(np.dot(across, turn) / np.dot(turn, turn))
    spread = float(np.var(across))
    fit = 1.0 - float(np.var(across - value * turn)) / spread if spread > 0.0 else 1.0
    draws = []
    for w in segment_weights(turn.size, seed):
        denom = float(np.dot(w * turn, turn))
        if denom > 0.0:
            draws.append(float(np.dot(w * across, turn)) / denom)
    column = np.asarray(draws)
    std = float(np.std(column)) if column.size else math.nan
    lo, hi = np.percentile(column, [2.5, 97.5]) if column.size else nan
    interval = (float(lo), float(hi))
    note = None
    if abs(value) >= MIN_OFFSET and (fit < MIN_FIT or not abs(value) > MIN_SIGMAS * std):
        note = (
            f"icr_offset: not identified: an offset of {value:.3g} m explains {fit:.0%} of the "
            "sideways motion, within its spread; record turns at several speeds, or a longer run"
        )
    return OffsetEstimate(value, std, interval, fit, note)
