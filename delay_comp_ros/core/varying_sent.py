"""The delays the estimating predictor sent its commands under, as a delay schedule
(core/delay_schedule.py) for the oracle's arrival machinery (core/varying_exact.py).

``SentDelays`` keeps, per input, the delay in use at every control step (steps skipped hold the
last one; before the first: the delays in use when the episode began). ``schedule(k, drift)``
is the schedule known at step k: those delays for the stamps up to k, then the delay in use at
k moved by ``drift`` (s per s) for the future stamps, clipped to [dt, ``max_delay``].
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence

import numpy as np

from delay_comp_ros.core.delay_schedule import DelaySchedule, InputSchedule
from delay_comp_ros.core.types import FloatArray

__all__ = ["SentDelays", "SentSchedule"]


class SentSchedule(DelaySchedule):
    """D_i(t_q) as known at step ``k``: ``sent`` holds the stamps ``first`` .. k (older ones:
    ``before``), the later ones follow the delay at k on ``drift``."""

    def __init__(
        self,
        sent: Sequence[tuple[float, ...]],
        first: int,
        before: tuple[float, ...],
        drift: FloatArray,
        dt: float,
        max_delay: float,
        line: int | None = None,
    ) -> None:
        super().__init__([InputSchedule(d) for d in before], dt, max_delay)
        self.sent, self.first, self.before = sent, first, before
        self.k = first + len(sent) - 1
        self.drift = drift
        #: stamps from this on follow the delay at k on the drift (past ones too)
        self.line = self.k + 1 if line is None else min(line, self.k + 1)

    def delay(self, i: int, s: float) -> float:
        """D_i(s) as known (s on the stamps' grid)."""
        q = round(s / self.dt)
        if q < self.first:
            return self.before[i]
        if q < self.line:
            return self.sent[q - self.first][i]
        value = self.sent[-1][i] + float(self.drift[i]) * (q - self.k) * self.dt
        return min(max(value, self.dt), self.max_delay)


class SentDelays:
    """The delays in use per control step, the last ``keep`` steps of them."""

    def __init__(self, before: tuple[float, ...], dt: float, max_delay: float, keep: int) -> None:
        self.dt, self.max_delay = float(dt), float(max_delay)
        self.keep = keep
        self.reset(before)

    def reset(self, before: tuple[float, ...]) -> None:
        """A new episode: the commands before it acted at ``before``."""
        self.before = tuple(before)
        self.sent: deque[tuple[float, ...]] = deque(maxlen=self.keep)
        self.first = 0
        self.changed = -self.keep  # the last step whose delays differ from the step before

    def record(self, k: int, delays: tuple[float, ...]) -> None:
        """The delays in use at step k (the steps since the last one held what it had)."""
        if not self.sent:
            self.first = k
            if delays != self.before:
                self.changed = k
            self.sent.append(delays)
            return
        last = self.first + len(self.sent) - 1
        if k <= last:  # step k again: its delays as now
            if self.sent[-1] != delays:
                self.changed = k
            self.sent[-1 - (last - k)] = delays
            return
        held = self.sent[-1]
        for _ in range(last + 1, k):
            self.sent.append(held)
        if delays != held:
            self.changed = k
        self.sent.append(delays)
        self.first = k - len(self.sent) + 1

    def constant_since(self, k: int) -> int:
        """Steps up to k over which the delays in use have not changed."""
        return k - self.changed

    def schedule(self, drift: FloatArray, line: int | None = None) -> SentSchedule:
        """The schedule known at the last step recorded (stamps from ``line`` on: on the
        drift from it)."""
        return SentSchedule(
            tuple(self.sent),
            self.first,
            self.before,
            np.asarray(drift),
            self.dt,
            self.max_delay,
            line,
        )
