"""The plant behind time-varying delays: input i of the command stamped t_q acts from
t_q + D_i(t_q) (core/delay_schedule.py), each plant step cut at every arrival inside it.

At every instant input i applies the newest command (by stamp) that has arrived on it. A command
that arrives after a newer one (a delay that falls by more than dt between two stamps) never
acts: it is dropped and counted. Before step 0 the initial history acts, as commands of the
steps -L .. -1 (L = ``DelaySchedule.history_steps``).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike

from delay_comp_ros.core.delay_schedule import DelaySchedule
from delay_comp_ros.core.delays import CommandHistory, initial_history_array
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.loop import DelayedPlant, DelayLine
from delay_comp_ros.core.systems import System
from delay_comp_ros.core.types import FloatArray

#: two arrivals closer than this fraction of dt share one cut
CUT_TOLERANCE = 1e-9
#: (input, stamp, receipt order, value or None: a future command, evaluated when it acts)
Event = tuple[int, int, int, float | None]
#: (start, end, events at start) of one piece of a plant step
Cut = tuple[float, float, list[Event]]
#: evaluate(i, q, x): the value of input i of the future command q, where it starts to act
Evaluate = Callable[[int, int, FloatArray], float]


class ArrivalQueue:
    """Per input, the command acting (``value``, ``stamp``) and the commands on their way,
    keyed by the step in which they arrive."""

    def __init__(self, schedule: DelaySchedule, value: ArrayLike, stamp: int) -> None:
        self.schedule = schedule
        self.value = np.array(value, dtype=np.float64)
        self.stamp = [stamp] * schedule.m
        self.dropped = [0] * schedule.m
        self._due: list[dict[int, list[tuple[float, int, int, float | None]]]] = [
            {} for _ in range(schedule.m)
        ]
        self._seq = 0

    @classmethod
    def seeded(cls, schedule: DelaySchedule, k: int, window: FloatArray) -> ArrivalQueue:
        """The queue at t_k from the commands of steps k - len(window) .. k-1: those arrived
        before t_k decide what acts, the others are on their way."""
        length = window.shape[0]
        queue = cls(schedule, window[0], k - length - 1)
        for row, q in enumerate(range(k - length, k)):
            for i in range(schedule.m):
                j, offset = schedule.arrival(i, q)
                if j < k:
                    if q > queue.stamp[i]:
                        queue.value[i], queue.stamp[i] = window[row, i], q
                else:
                    queue.put(i, q, j, offset, float(window[row, i]))
        return queue

    def put(self, i: int, q: int, j: int, offset: float, value: float | None) -> None:
        """Input i of the command of step q arrives at ``offset`` into step j."""
        self._seq += 1
        self._due[i].setdefault(j, []).append((offset, q, self._seq, value))

    def add(self, q: int, values: ArrayLike | None, not_before: int | None = None) -> bool:
        """The command of step q (None: a future one); one that would act before step
        ``not_before`` acts from its start instead. True if it came that late on some input."""
        late = False
        row = None if values is None else np.asarray(values, dtype=np.float64)
        for i in range(self.schedule.m):
            j, offset = self.schedule.arrival(i, q)
            if not_before is not None and j < not_before:
                j, offset, late = not_before, 0.0, True
            self.put(i, q, j, offset, None if row is None else float(row[i]))
        return late

    def cuts(self, j: int) -> list[Cut]:
        """Step j cut at every arrival inside it: (start, end, the arrivals at start)."""
        events = []
        for i, due in enumerate(self._due):
            for offset, q, seq, value in due.pop(j, ()):
                events.append((offset, i, q, seq, value))
        dt = self.schedule.dt
        events.sort(key=lambda e: e[0])
        starts: list[float] = [0.0]
        groups: list[list[Event]] = [[]]
        for offset, i, q, seq, value in events:
            if offset > starts[-1] + CUT_TOLERANCE * dt:
                starts.append(offset)
                groups.append([])
            groups[-1].append((i, q, seq, value))
        ends = [*starts[1:], dt]
        return list(zip(starts, ends, groups, strict=True))

    def apply(self, events: list[Event], x: FloatArray, evaluate: Evaluate | None = None) -> None:
        """The arrivals of one instant: on each input the newest stamp acts (of several with one
        stamp, the last received) unless a newer one already does; older ones are dropped
        (counted)."""
        decided: set[int] = set()
        for i, q, _seq, value in sorted(events, key=lambda e: (e[1], e[2]), reverse=True):
            if q < self.stamp[i]:
                self.dropped[i] += 1
            elif i not in decided:
                if value is None:
                    value = evaluate(i, q, x) if evaluate is not None else np.nan
                self.value[i], self.stamp[i] = value, q
            decided.add(i)

    def pending(self) -> int:
        """Arrivals still to come (all inputs)."""
        return sum(len(v) for due in self._due for v in due.values())


class VaryingDelayLine(DelayLine):
    """``DelayLine``'s interface behind a delay schedule: ``pieces(k, u)`` takes the command of
    step k and gives (h, applied) per piece of step k; ``arrivals`` the (input, stamp) pairs
    arriving at each piece's start. ``stamped``: the commands come through ``receive`` (the
    simulator's stamp-indexed queue, SPEC §6) and the argument u is not used; a command whose
    arrival has passed acts from the next step unless a newer one acts (``too_late``)."""

    def __init__(
        self,
        schedule: DelaySchedule,
        initial_history: ArrayLike | None = None,
        stamped: bool = False,
    ) -> None:
        history = schedule.history_delays()
        super().__init__(history, initial_history)
        window = initial_history_array(initial_history, history)
        self.schedule, self.stamped = schedule, stamped
        self.queue = ArrivalQueue.seeded(schedule, 0, window)
        self.arrivals: list[list[tuple[int, int]]] = []
        self.too_late = 0
        self._next_k = 0

    @property
    def dropped(self) -> int:
        """Commands (per input) that arrived after a newer one and never acted."""
        return sum(self.queue.dropped)

    def receive(self, j: int, u: FloatArray) -> bool:
        """Take a command stamped at step j; True if it came too late for some input."""
        late = self.queue.add(j, u, self._next_k)
        self.too_late += int(late)
        return late

    def push(self, k: int, u: FloatArray) -> FloatArray:
        """Take the command of step k; what each input applies on the last piece of step k."""
        return self.pieces(k, u)[-1][1]

    def pieces(self, k: int, u: FloatArray) -> list[tuple[float, FloatArray]]:
        """Take the command of step k (unless stamped); (h, applied) per piece of step k."""
        if not self.stamped:
            self.queue.add(k, u)
        out, self.arrivals = [], []
        for start, end, events in self.queue.cuts(k):
            self.queue.apply(events, np.empty(0))
            self.arrivals.append([(i, q) for i, q, _, _ in events])
            out.append((end - start, self.queue.value.copy()))
        self._next_k = k + 1
        return out

    def pending(self) -> int:
        """Queued arrivals (all inputs)."""
        return self.queue.pending()


class VaryingDelayedPlant(DelayedPlant):
    """DelayedPlant behind a delay schedule (no actuator model, no drive limits).

    ``arrived``: (i, q, X(t_q + D_i(t_q))) for every arrival during the last step, dropped
    commands too: what the realised errors compare P_i,q with. With a constant schedule the
    trajectory equals DelayedPlant's at those delays, float for float.
    """

    def __init__(
        self,
        system: System,
        schedule: DelaySchedule,
        x0: ArrayLike,
        initial_history: ArrayLike | None = None,
        noise: float = 0.0,
        seed: int = 0,
    ) -> None:
        if schedule.m != system.m:
            raise ConfigError(
                f"delay_schedule: {schedule.m} inputs not accepted for system {system.name!r} "
                f"with m = {system.m}; give one entry per input"
            )
        super().__init__(system, schedule.nominal_delays(), x0, initial_history, noise, seed)
        self.schedule = schedule
        self.line: VaryingDelayLine = VaryingDelayLine(schedule, initial_history)
        self.arrived: list[tuple[int, int, FloatArray]] = []

    def step(self, u: FloatArray, fresh: bool = True) -> FloatArray:
        """Apply the current step's command (through the schedule) and advance one step."""
        del fresh
        x = self.x
        self.arrived = []
        pieces = self.line.pieces(self.k, u)
        for (h, applied), arrivals in zip(pieces, self.line.arrivals, strict=True):
            self.arrived.extend((i, q, x) for i, q in arrivals)
            x = np.asarray(self.system.step(x, applied, h), dtype=np.float64)
            self.applied = applied
        if self.noise > 0.0:
            x = x + self.rng.uniform(-self.noise, self.noise, size=self.system.n) * self.delays.dt
        self.x = np.asarray(x, dtype=np.float64)
        self.k += 1
        return self.x


def commands_before(history: CommandHistory, k: int, length: int) -> FloatArray:
    """(length, m): the commands of steps k - length .. k-1; the steps before the history's
    first (the initial history) hold its first row."""
    history.window(k)  # the held commands of skipped steps, as the plant holds them
    first = max(k - length, -history.length, history.next_step - history.length - history.keep)
    if first > k - length and first != -history.length:
        raise ConfigError(
            f"delay_schedule: {length} steps of command history needed, "
            f"{history.length + history.keep} kept; give the predictor's history_keep to "
            "PredictorFeedback"
        )
    held = history.span(first, k)
    if first == k - length:
        return held
    pad = np.repeat(held[:1], first - (k - length), axis=0)
    return np.concatenate([pad, held])


def arrival_errors(ps: FloatArray, arrived: FloatArray) -> list[FloatArray]:
    """e_i,k = |P_i,k - X(t_k + D_i(t_k))| per input, for the steps k up to the first whose
    arrival the run did not reach (``arrived`` (N, m, n), NaN there)."""
    errors = []
    for i in range(ps.shape[1]):
        missing = np.flatnonzero(np.isnan(arrived[:, i, 0]))
        count = int(missing[0]) if missing.size else arrived.shape[0]
        count = min(count, ps.shape[0])
        errors.append(np.linalg.norm(ps[:count, i] - arrived[:count, i], axis=-1))
    return errors
