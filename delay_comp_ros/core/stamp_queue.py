"""Stamp-indexed delay queue (SPEC §6): input i of a command stamped s acts from s + D_i."""

from __future__ import annotations

import heapq

import numpy as np
from numpy.typing import ArrayLike

from delay_comp_ros.core.delays import Delays
from delay_comp_ros.core.loop import DelayLine
from delay_comp_ros.core.types import FloatArray


class StampQueue(DelayLine):
    """One queue per input, keyed by the step at which each command's input acts.

    A command stamped at step j = round(s / dt) is taken by :meth:`receive`; input i then acts
    from step j + d_i on, until a command with a later application step replaces it (the last
    received if several share one). A command received after its application step for an input
    is too late: it acts at once (from the step being applied next) unless a newer command
    already acts on that input, in which case it is dropped. :meth:`push` (called by the plant)
    returns what each input applies on step k; its argument is ignored, since the commands
    arrive through :meth:`receive`. Off the dt grid (D_i = (d_i - 1) dt + offset) input i acts
    from ``offset`` into step j + d_i - 1: :meth:`pieces` gives each piece of a step its values.
    """

    def __init__(self, delays: Delays, initial_history: ArrayLike | None = None) -> None:
        super().__init__(delays, initial_history)
        m = delays.m
        first = np.zeros(m) if initial_history is None else np.asarray(initial_history, float)
        self.current = np.array(first, dtype=np.float64).reshape(m)
        self._current_step = [-(2**62)] * m  # stamp step of the command acting on each input
        self._queues: list[list[tuple[int, int, int, float]]] = [[] for _ in range(m)]
        self._seq = 0
        self._next_k = 0
        self._at = [d - (1 if o else 0) for d, o in zip(delays.steps, delays.offsets, strict=True)]
        self.too_late = 0
        self.dropped = 0

    def receive(self, j: int, u: FloatArray) -> bool:
        """Take a command stamped at step j; True if it came too late for some input."""
        late = False
        self._seq += 1
        for i, d in enumerate(self._at):
            at = j + d
            if at < self._next_k:
                late = True
                if j >= self._current_step[i]:
                    self.current[i] = float(u[i])
                    self._current_step[i] = j
                else:
                    self.dropped += 1
            else:
                heapq.heappush(self._queues[i], (at, self._seq, j, float(u[i])))
        if late:
            self.too_late += 1
        return late

    def push(self, k: int, u: FloatArray) -> FloatArray:
        """What each input applies on step k (off the grid: on its last piece; the argument u
        is not used)."""
        if not self.delays.on_grid:
            return self.pieces(k, u)[-1][1]
        self._take(k, 0.0)
        self._next_k = k + 1
        return self.current.copy()

    def pieces(self, k: int, u: FloatArray) -> list[tuple[float, FloatArray]]:
        """(h, applied) for each piece of step k in order (the argument u is not used)."""
        if self.delays.on_grid:
            return [(self.delays.dt, self.push(k, u))]
        out = []
        for piece in self._pieces:
            self._take(k, piece.start)
            out.append((piece.h, self.current.copy()))
        self._next_k = k + 1
        return out

    def _take(self, k: int, start: float) -> None:
        """Apply the queued commands that act by ``start`` into step k."""
        for i, queue in enumerate(self._queues):
            offset = self.delays.offsets[i]
            while queue and (queue[0][0] < k or (queue[0][0] == k and start >= offset)):
                _, _, j, value = heapq.heappop(queue)
                if j >= self._current_step[i]:
                    self.current[i] = value
                    self._current_step[i] = j

    def pending(self) -> int:
        """Queued entries (all inputs)."""
        return sum(len(q) for q in self._queues)
