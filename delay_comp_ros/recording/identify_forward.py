"""The kinematic plant's forward model of one input for identification: the commands through
its delay queue's pieces (core Delays.pieces) and the actuator model on every piece (core
actuate), as the plant applies them, and what the odometry measures of that."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

from delay_comp_ros.core.actuator_params import actuate, actuator_params
from delay_comp_ros.core.actuators import ActuatorModel
from delay_comp_ros.core.delays import Delays, dead_time_steps
from delay_comp_ros.core.types import FloatArray
from delay_comp_ros.recording.identify_cost import DelayCost
from delay_comp_ros.recording.identify_signals import Signals

#: a plant step's pieces: starts, lengths, one input's lags
Pieces = tuple[FloatArray, FloatArray, NDArray[np.int64]]
#: the integral's knots before the first and after the last piece, s (the held ends)
_FAR = 1e6


@dataclass(frozen=True)
class Shape:
    """What shapes the unit-gain prediction: dead time, lag and limits (None: none)."""

    delay: float
    tau: float = 0.0
    max_rate: float | None = None
    max_value: float | None = None

    @property
    def shaped(self) -> bool:
        """Whether the actuator changes the delayed commands (a lag or a limit)."""
        return self.tau > 0.0 or self.max_rate is not None or self.max_value is not None

    def params(self, h: float) -> FloatArray:
        """core actuator_params of the unit-gain actuator with this lag and these limits."""
        entry: dict[str, float] = {"tau": self.tau}
        entry |= {k: v for k in ("max_rate", "max_value") if (v := getattr(self, k)) is not None}
        return actuator_params(ActuatorModel.from_entries([entry], 1), h)


@numba.njit(cache=True)
def _through_pieces(
    u: Any, initial: float, hs: Any, lags: Any, dt: float, prm: Any, steps: int, out: Any
) -> None:
    """out[s, p]: what acts on piece p of plant step s, the command u[s - lags[p]] (initial
    before u[0], u's last after it) through core ``actuate``, from the state (initial,
    initial)."""
    state = np.full((2, 1), initial)
    w = np.empty(1)
    y = np.empty(1)
    last = u.size - 1
    for s in range(steps):
        for p in range(hs.size):
            c = s - lags[p]
            w[0] = initial if c < 0 else u[min(c, last)]
            actuate(w, state, prm, hs[p], hs[p] == dt, y)
            out[s, p] = y[0]


def actuator_filter(u: FloatArray, shape: Shape, h: float, initial: float = 0.0) -> FloatArray:
    """Rate limit, saturation and lag of the held commands u (core actuate, unit gain, one
    piece per step), from the state (initial, initial)."""
    if not shape.shaped:
        return u
    out = np.empty((u.size, 1))
    one = np.ones(1)
    u = np.ascontiguousarray(u, dtype=np.float64)
    _through_pieces(
        u, float(initial), one * h, np.zeros(1, np.int64), h, shape.params(h), u.size, out
    )
    return out[:, 0]


def off_grid(delay: float, h: float) -> bool:
    """Whether a dead time lies off the command grid (the plant cuts its steps into pieces)."""
    return delay > 0.0 and bool(dead_time_steps(delay, h)[1])


class PlantInput:
    """One input of the kinematic plant, its dead time off the command grid: per plant step the
    pieces of core ``Delays.pieces`` (the step cut where a command starts to act), on each the
    command that acts then through the actuator over the piece's length, as DelayedPlant
    applies it. A measurement ending at t over span is the mean of what acted over [t - span,
    t); the plant's twist is what acts on the step's last piece (``twist_span``)."""

    def __init__(self, u: FloatArray, h: float, t0: float, initial: float, t_end: float) -> None:
        self.u = np.ascontiguousarray(u, dtype=np.float64)
        self.h, self.t0, self.initial = h, t0, float(initial)
        self.steps = max(int(np.ceil((t_end - t0) / h)) + 1, 1)

    def pieces(self, delay: float, others: Sequence[float] = ()) -> Pieces:
        """(starts, lengths, this input's lags) of a plant step's pieces with this input's dead
        time and the other inputs' (each cuts the step where its commands start to act)."""
        seconds = sorted([delay, *(d for d in others if d > 0.0)])
        at = seconds.index(delay)
        pieces = Delays(tuple(seconds), self.h).pieces()
        starts = np.array([p.start for p in pieces])
        hs = np.array([p.h for p in pieces])
        lags = np.array([p.lags[at] for p in pieces], dtype=np.int64)
        return starts, hs, lags

    def predict(
        self, shape: Shape, pieces: Pieces, end: FloatArray, span: FloatArray
    ) -> FloatArray:
        """(J,) the unit-gain input applied on average over [end - span, end), on ``pieces``."""
        starts, hs, lags = pieces
        values = np.empty((self.steps, hs.size))
        prm = shape.params(self.h)
        _through_pieces(self.u, self.initial, hs, lags, self.h, prm, self.steps, values)
        grid = self.t0 + self.h * np.arange(self.steps)
        knots = (grid[:, None] + starts[None, :]).ravel()
        t_last = self.t0 + self.h * self.steps
        t = np.concatenate([[self.t0 - _FAR], knots, [t_last, t_last + _FAR]])
        c = np.concatenate([[0.0], np.cumsum((values * hs[None, :]).ravel())])
        c = np.concatenate([[-_FAR * self.initial], c, [c[-1] + _FAR * values[-1, -1]]])
        out: FloatArray = (np.interp(end, t, c) - np.interp(end - span, t, c)) / span
        return out


class ModelCost:
    """The cost 1 - R^2 of a Shape against one input's measurements, the gain profiled out."""

    def __init__(self, sig: Signals, i: int, keep: NDArray[np.bool_]) -> None:
        self.delay_cost = DelayCost(sig, i, keep)
        self.u = np.ascontiguousarray(sig.u[:, i], dtype=np.float64)
        self.h = sig.h
        self.initial = self.delay_cost.initial
        self.y = self.delay_cost.y
        self.sst = max(self.delay_cost.sst, 1e-300)
        self.evals = 0
        self.twist = sig.source[i] == "twist"
        end = self.delay_cost.end
        t_end = float(np.max(end, initial=sig.t0))
        self.plant = PlantInput(self.u, self.h, sig.t0, self.initial, t_end)
        self.pieces = False  # off the grid: the plant's pieces (else the delayed filter)
        self.others: tuple[float, ...] = ()  # the other inputs' dead times (their cuts)

    def predict(self, shape: Shape) -> FloatArray:
        """(J,) the unit-gain prediction of the measurements: the commands filtered on their
        grid and delayed by D; with ``pieces`` where any dead time is off the grid, the plant's
        (PlantInput: the others' cut the steps too)."""
        self.evals += 1
        delay = max(shape.delay, 0.0)
        cost = self.delay_cost
        cut = any(off_grid(d, self.h) for d in (delay, *self.others))
        if self.pieces and delay > 0.0 and cut:
            span = cost.span
            pieces = self.plant.pieces(delay, self.others)
            if self.twist:  # what acts on a step's last piece
                span = np.full(span.size, pieces[1][-1])
            return self.plant.predict(replace(shape, delay=delay), pieces, cost.end, span)
        cost.use(actuator_filter(self.u, shape, self.h, self.initial))
        out: FloatArray = cost.predict(np.array([delay]))[:, 0]
        return out

    def cost(self, shape: Shape) -> tuple[float, float]:
        """(1 - R^2, gain) at the least-squares gain."""
        p = self.predict(shape)
        pp = float(p @ p)
        gain = float(self.y @ p) / pp if pp > 0 else 0.0
        residual = self.y - gain * p
        return float(residual @ residual) / self.sst, gain
