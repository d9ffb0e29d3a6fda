"""The actuator state at each plant step, kept in step with a command history."""

from __future__ import annotations

import numpy as np

from delay_comp_ros.core.actuator_params import actuator_params, advance_track, flight_memo
from delay_comp_ros.core.actuators import ActuatorModel
from delay_comp_ros.core.delays import CommandHistory, Delays
from delay_comp_ros.core.types import FloatArray

__all__ = ["ActuatorTrack"]

#: ``pending``'s commands when the compiled step has none to filter
_NO_ROWS = np.zeros((0, 0))


class ActuatorTrack:
    """The actuator state at plant step k, kept in step with the command history it is shown.

    Input i's state at step k is the filter over the commands of steps -d_i .. k-1-d_i from
    rest (those that left its queue before step k; off the dt grid, piece by piece). Each call
    filters the commands that left since the last call. Commands before the history's window
    that were never seen are taken as held (the window's first row). A call for an earlier
    step than the last starts over from rest (a new episode). ``kernel_args`` and ``pending``
    are what the compiled control step takes to advance it and to filter the commands in flight
    (``actuator_params.in_flight``, with their memory of the last call).
    """

    def __init__(self, model: ActuatorModel, delays: Delays) -> None:
        model.check_inputs(delays.m, "delays")
        self.model, self.delays = model, delays
        self._pieces = [(p.h, p.lags) for p in delays.pieces()]  # one (dt, d) on the grid
        self._h = np.array([h for h, _ in self._pieces], dtype=np.float64)
        self._lags = np.array([lags for _, lags in self._pieces], dtype=np.int64).reshape(
            len(self._pieces), delays.m
        )
        self._lag_range = int(self._lags.min()), int(self._lags.max())
        self._prm = actuator_params(model, delays.dt)
        self._state = model.rest()
        memo, seen, self._memo_at = flight_memo(delays.m, delays.max_steps)
        #: the model's numbers, the state (advanced in place) and the memory of the commands in
        #: flight, as the compiled control step on the dt grid takes them
        self.kernel_args = (self._prm, self._state, memo, seen, self._memo_at)
        self.reset()

    @property
    def pieces_h(self) -> FloatArray:
        """Each piece's length, s, as ``advance_track`` takes them (one, dt, on the grid)."""
        return self._h

    def reset(self) -> None:
        """At rest before step 0, no command seen."""
        self._next = 0  # the next plant step whose commands are to be filtered
        self._state[:] = self.model.rest()
        self._memo_at[0] = 0

    def pending(self, k: int, history: CommandHistory) -> tuple[FloatArray, int, int]:
        """(rows, first, start): the compiled step filters plant steps start .. k-1 from the
        commands of steps first .. (rows) to bring the state to step k (from here on it counts
        as there); what the history does not hold in one piece is filtered here (start = k)."""
        if k < self._next:
            self.reset()
        rows = self._rows(k, history)
        if rows is None:
            self.at(k, history)
            return _NO_ROWS, 0, k
        first, start = self._next - self._lag_range[1], self._next
        self._next = k
        return rows, first, start

    def _command(self, history: CommandHistory, window: FloatArray, c: int, i: int) -> float:
        """Input i's command of step c."""
        first = history.next_step - self.delays.max_steps
        if c >= first:
            return float(window[c - first, i])
        try:
            return float(history.span(c, c + 1)[0, i])
        except ValueError:
            return float(window[0, i])

    def _rows(self, k: int, history: CommandHistory) -> FloatArray | None:
        """The commands of steps next - max lag .. next_step - 1 when the history holds every
        one that leaves a queue over steps next .. k-1 (else None: filtered one by one)."""
        low, high = self._lag_range
        if k <= self._next or k - 1 - low >= history.next_step:
            return None
        try:
            return history.span(self._next - high, history.next_step)
        except ValueError:
            return None

    def at(self, k: int, history: CommandHistory) -> FloatArray:
        """The (2, m) state at plant step k (a new array)."""
        if k < self._next:
            self.reset()
        if k > history.next_step:
            history.window(k)  # the held commands of the steps not recorded
        state = self._state
        rows = self._rows(k, history)
        if rows is not None:  # compiled, the same arithmetic
            first = self._next - self._lag_range[1]
            args = (self._h, self._lags, state, self._prm, self.delays.dt)
            advance_track(rows, first, self._next, k, *args)
            self._next = k
            return state.copy()
        window = history.window()
        for i, actuator in enumerate(self.model.inputs):
            limited, lag = float(state[0, i]), float(state[1, i])
            for s in range(self._next, k):
                for h, lags in self._pieces:
                    command = self._command(history, window, s - lags[i], i)
                    _, limited, lag = actuator.step(command, limited, lag, h)
            state[0, i], state[1, i] = limited, lag
        self._next = max(self._next, k)
        return state.copy()
