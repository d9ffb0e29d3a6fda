"""An emulated network link: each message is held back by delay + |U(-jitter, jitter)| wall s."""

from __future__ import annotations

import heapq
import time
from collections.abc import Callable
from typing import Generic, TypeVar

import numpy as np

T = TypeVar("T")


class DelayLink(Generic[T]):
    """Messages held back by a seeded random wall-clock delay; they may overtake each other."""

    def __init__(self, delay: float, jitter: float, seed: int) -> None:
        self.delay, self.jitter = delay, jitter
        self._rng = np.random.default_rng(seed)
        # (release wall time, seq, message): the messages held back, earliest release first
        self._held: list[tuple[float, int, T]] = []
        self._seq = 0

    @property
    def enabled(self) -> bool:
        """Whether the link holds anything back at all (a delay or a jitter above 0)."""
        return self.delay > 0.0 or self.jitter > 0.0

    @property
    def next_release(self) -> float | None:
        """The wall time (monotonic) of the earliest release, None when nothing is held."""
        return self._held[0][0] if self._held else None

    def __len__(self) -> int:
        return len(self._held)

    def hold(self, message: T) -> None:
        """Hold a message back from now (monotonic clock) by a fresh random delay."""
        hold = self.delay + abs(self._rng.uniform(-1.0, 1.0)) * self.jitter
        self._seq += 1
        heapq.heappush(self._held, (time.monotonic() + hold, self._seq, message))

    def release(self, now: float, take: Callable[[T], None]) -> float | None:
        """Hand each message whose release time has come by ``now`` to ``take``; the next."""
        while self._held and self._held[0][0] <= now:
            take(heapq.heappop(self._held)[2])
        return self.next_release
