"""The oracle predictor ``varying_exact``: it knows the delay schedule (core/delay_schedule.py).

P_i,k = X(t_k + D_i(t_k)), integrated exactly from X_k over the pieces the plant integrates
(core/varying.py): the commands in flight and the future ones, each future kappa_i evaluated
where it starts to act, kappa_i(X(t_q + D_i(t_q)), t_q + D_i(t_q)), with the plant's rule for
commands that arrive after a newer one. u_i,k = kappa_i(P_i,k, t_k + D_i(t_k)). It needs
L = ceil(max_delay / dt) + 1 steps of command history (``history_keep`` beyond d_m, which
PredictorFeedback keeps), and measures its realised errors at the same arrivals
(``realised_errors``).
"""

from __future__ import annotations

import math

import numpy as np

from delay_comp_ros.core.controllers import Controller
from delay_comp_ros.core.delay_schedule import DelaySchedule
from delay_comp_ros.core.delays import CommandHistory, Delays
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.predictors import Prediction, Predictor
from delay_comp_ros.core.realised import Forward, RealisedErrors
from delay_comp_ros.core.systems import System
from delay_comp_ros.core.types import FloatArray
from delay_comp_ros.core.varying import ArrivalQueue, Evaluate, commands_before


def advance(
    system: System,
    queue: ArrivalQueue,
    x: FloatArray,
    j: int,
    begin: float = 0.0,
    evaluate: Evaluate | None = None,
    at_arrival: list[tuple[int, int, FloatArray]] | None = None,
) -> FloatArray:
    """X at the end of step j from x at ``begin`` into it (a cut), over the queue's pieces;
    ``at_arrival`` collects (i, q, X) at every arrival."""
    for start, end, events in queue.cuts(j):
        if at_arrival is not None:
            at_arrival.extend((i, q, x) for i, q, _, _ in events)
        queue.apply(events, x, evaluate)
        if end > begin:
            x = np.asarray(system.step(x, queue.value, end - max(start, begin)), dtype=np.float64)
    return x


class VaryingExactPredictor(Predictor):
    """The exact cascade under a known delay schedule (the oracle of time-varying delays)."""

    name = "varying_exact"

    def __init__(
        self, system: System, controller: Controller, delays: Delays, schedule: DelaySchedule
    ) -> None:
        super().__init__(system, controller, delays)
        if schedule.m != delays.m or not math.isclose(schedule.dt, delays.dt, rel_tol=1e-12):
            raise ConfigError(
                f"delay_schedule: {schedule.m} inputs at dt {schedule.dt:g} s not accepted; give "
                f"{delays.m} inputs at the predictor's dt {delays.dt:g} s"
            )
        self.schedule = schedule
        self.length = schedule.history_steps
        #: steps of command history beyond d_m it reads (PredictorFeedback keeps them)
        self.history_keep = max(self.length + 1 - delays.max_steps, 0)

    def retarget(self, delays: Delays) -> None:
        """New nominal delays (the schedule stays; the history kept follows them)."""
        super().retarget(delays)
        self.history_keep = max(self.length + 1 - delays.max_steps, 0)

    def predict(
        self, x: FloatArray, k: int, history: CommandHistory, windows: bool = False
    ) -> Prediction:
        """P_i,k = X(t_k + D_i(t_k)) (no windows: ``windows`` is not used)."""
        del windows
        schedule, controller = self.schedule, self.controller
        queue = ArrivalQueue.seeded(schedule, k, commands_before(history, k, self.length))
        m = schedule.m
        p = np.full((m, self.system.n), np.nan)

        def evaluate(i: int, q: int, xq: FloatArray) -> float:
            return float(controller(xq, schedule.arrival_time(i, q))[i])

        arrivals: list[tuple[int, int, FloatArray]] = []
        state = np.array(x, dtype=np.float64)
        found = 0
        for j in range(k, k + self.length + 1):
            queue.add(j, None)  # the command of step j, decided where it starts to act
            state = advance(self.system, queue, state, j, 0.0, evaluate, arrivals)
            for i, q, xa in arrivals:
                if q == k and np.isnan(p[i, 0]):
                    p[i], found = xa, found + 1
            arrivals.clear()
            if found == m:
                break
        return Prediction(p)

    def commands(self, p: FloatArray, k: int) -> FloatArray:
        """u_i,k = kappa_i(P_i,k, t_k + D_i(t_k))."""
        t = np.array([self.schedule.arrival_time(i, k) for i in range(self.schedule.m)])
        return np.asarray(self.controller(p, t).diagonal(), dtype=np.float64).copy()

    def warmup(self) -> None:
        """One step on a history as long as it needs."""
        self.control(np.zeros(self.system.n), 0, CommandHistory(self.delays, keep=self.length))
        self.reset()

    def realised_errors(self, history: CommandHistory) -> ScheduledRealisedErrors:
        """Realised errors at the schedule's arrivals, carried with ``history``'s commands."""
        return ScheduledRealisedErrors(self.system, self.schedule, self.delays, history)


class ScheduledRealisedErrors(RealisedErrors):
    """e_i,k under a delay schedule: P_i,j predicts X(t_j + D_i(t_j)); inside a step it is
    carried to the next grid step with the commands that acted (the plant's pieces) and
    compared with the state measured there."""

    def __init__(
        self, system: System, schedule: DelaySchedule, delays: Delays, history: CommandHistory
    ) -> None:
        super().__init__(delays, system.n)
        self.system, self.schedule, self.history = system, schedule, history
        self._pending: dict[int, list[tuple[int, FloatArray, float]]] = {}

    def store(self, p: FloatArray, k: int) -> None:
        """Keep P_i,k for the grid step at or after t_k + D_i(t_k)."""
        for i in range(self.schedule.m):
            j, offset = self.schedule.arrival(i, k)
            at = j + 1 if offset else j
            row = p[i] if p.shape[0] > i else np.full(self.system.n, np.nan)
            self._pending.setdefault(at, []).append((i, np.array(row, dtype=np.float64), offset))

    def measure(self, x: FloatArray, k: int, forward: Forward | None = None) -> FloatArray:
        """e_i,k at state x, step k: NaN where no prediction lands on [t_{k-1}, t_k)."""
        del forward
        errors, largest = self.errors, self.max
        errors[:] = math.nan
        for stale in [s for s in self._pending if s < k - 2 * self.schedule.history_steps]:
            del self._pending[stale]
        for i, p, offset in self._pending.pop(k, []):
            if offset:
                p = self._carry(p, k - 1, offset)
            d = p - x
            e = math.sqrt(d.dot(d))
            e = e if math.isfinite(e) else math.inf
            errors[i] = e if math.isnan(errors[i]) else max(errors[i], e)
            largest[i] = max(largest[i], e)
        return errors

    def _carry(self, p: FloatArray, j: int, offset: float) -> FloatArray:
        """p at ``offset`` into step j carried to t_{j+1} with the commands that acted."""
        length = self.schedule.history_steps
        window = commands_before(self.history, j + 1, length + 1)
        queue = ArrivalQueue.seeded(self.schedule, j, window[:-1])
        queue.add(j, window[-1])
        return advance(self.system, queue, p, j, offset)
