"""The causal bound ``varying_first_effect``: the oracle told each piece of the delay schedule
only from the first sample after that piece first acts on the plant (docs/timing.md, "The first
effect of a change").

Per input the stamps' delays D(t_q) fall into affine pieces (a step starts one, held; a ramp one
at its start and one at its end; a walk one at every knot). A piece starting at stamp a changes
what was known before it, the previous piece continued affinely (held after a step, on its slope
after a ramp's start or a knot; clipped to [dt, ``max_delay``]), E(t_a), to D(t_a). Its first
effect is tau = t_a + min(E(t_a), D(t_a)): a longer delay leaves the older command acting where
command a would have started (the plant's queue, core/varying.py), a shorter one lets command a
act early, overtaking the commands in flight. Before tau the plant's inputs are those of the
continued piece, so no causal estimator can tell the new piece from it; the state at the first
grid step after tau is the first one it has moved. From that control step (``reveal``; never
before the piece before it) on the predictor knows the piece whole (its slope and where it ends
included; the next piece is again the continuation), in the oracle's arrival model, with no
slew: the best any estimator could do whose model of the delays is a jump held or a slope kept.
"""

from __future__ import annotations

import math

import numpy as np

from delay_comp_ros.core.delay_schedule import DelaySchedule
from delay_comp_ros.core.delays import CommandHistory
from delay_comp_ros.core.predictors import Prediction
from delay_comp_ros.core.types import FloatArray
from delay_comp_ros.core.varying_exact import ScheduledRealisedErrors, VaryingExactPredictor

__all__ = ["FirstEffectPredictor", "KnownSchedule", "Pieces"]

#: a stamp's delay this far (s) from its piece's continuation starts a new piece
SAME = 1e-9
#: a fraction of dt under which tau counts as on the grid
GRID_TOLERANCE = 1e-9


class Pieces:
    """One input's affine pieces over stamps 0 .. steps - 1: ``starts`` (stamps), each one's
    ``slope`` (s per stamp), ``tau`` (first effect, s) and ``reveal`` (control step)."""

    def __init__(self, schedule: DelaySchedule, i: int, steps: int, max_delay: float) -> None:
        self.schedule, self.i, self.dt, self.max_delay = schedule, i, schedule.dt, max_delay
        d = np.array([schedule.delay(i, q * self.dt) for q in range(steps)], dtype=np.float64)
        self.d = d
        self.starts, self.slope, self.tau, self.reveal = [0], [0.0], [-math.inf], [0]
        for q in range(1, steps):
            a = self.starts[-1]
            if q == a + 1:
                self.slope[-1] = float(d[q] - d[a])
                continue
            continued = self.continued(len(self.starts) - 1, q)
            if abs(d[q] - continued) <= SAME:
                continue
            tau = q * self.dt + min(continued, float(d[q]))
            step = math.floor(tau / self.dt + GRID_TOLERANCE) + 1
            self.starts.append(q)
            self.slope.append(0.0)
            self.tau.append(tau)
            self.reveal.append(max(step, self.reveal[-1]))

    def continued(self, p: int, q: int) -> float:
        """The delay of stamp q on piece p continued (clipped to [dt, max_delay])."""
        a = self.starts[p]
        value = float(self.d[a]) + self.slope[p] * (q - a)
        return min(max(value, self.dt), self.max_delay)

    def known(self, k: int) -> int:
        """The newest piece known at control step k."""
        return int(np.searchsorted(self.reveal, k, side="right")) - 1

    def delay(self, p: int, q: int) -> float:
        """D(t_q) as known while piece p is the newest known."""
        if q < 0 or (p + 1 < len(self.starts) and q < self.starts[p + 1]):
            return self.schedule.delay(self.i, q * self.dt)
        if q >= self.d.size and p + 1 == len(self.starts):
            return self.schedule.delay(self.i, q * self.dt)  # past the analysed stamps: the truth
        return self.continued(p, q)


class KnownSchedule(DelaySchedule):
    """The schedule as known with piece ``known[i]`` the newest of input i."""

    def __init__(self, pieces: list[Pieces], known: tuple[int, ...], max_delay: float) -> None:
        truth = pieces[0].schedule
        super().__init__(truth.inputs, truth.dt, max_delay)
        self.pieces, self.known = pieces, known

    def delay(self, i: int, s: float) -> float:
        """D_i(s) as known (s on the stamps' grid)."""
        return self.pieces[i].delay(self.known[i], round(s / self.dt))


class FirstEffectPredictor(VaryingExactPredictor):
    """``varying_exact`` on the schedule known at step k (``known``): the pieces of stamps
    0 .. ``steps`` - 1 analysed, delays up to ``max_delay`` considered (default: the
    schedule's); its realised errors are measured against the true schedule."""

    name = "varying_first_effect"

    def __init__(
        self, oracle: VaryingExactPredictor, steps: int, max_delay: float | None = None
    ) -> None:
        truth = oracle.schedule
        self.truth = truth
        self.max_delay = truth.max_delay if max_delay is None else max(max_delay, truth.max_delay)
        self.pieces = [Pieces(truth, i, steps, self.max_delay) for i in range(truth.m)]
        self._known: dict[tuple[int, ...], KnownSchedule] = {}
        super().__init__(oracle.system, oracle.controller, oracle.delays, self.known(0))

    @property
    def reveal(self) -> list[list[int]]:
        """Per input, the control steps from which each piece after the first is known."""
        return [p.reveal[1:] for p in self.pieces]

    def known(self, k: int) -> KnownSchedule:
        """The schedule known at control step k."""
        counts = tuple(p.known(k) for p in self.pieces)
        found = self._known.get(counts)
        if found is None:
            found = self._known[counts] = KnownSchedule(self.pieces, counts, self.max_delay)
        return found

    def predict(
        self, x: FloatArray, k: int, history: CommandHistory, windows: bool = False
    ) -> Prediction:
        """P_i,k = X(t_k + D_i(t_k)) under the schedule known at step k."""
        self.schedule = self.known(k)
        return super().predict(x, k, history, windows)

    def realised_errors(self, history: CommandHistory) -> ScheduledRealisedErrors:
        """Realised errors at the true schedule's arrivals."""
        return ScheduledRealisedErrors(self.system, self.truth, self.delays, history)
