"""An actuator model as the numbers the compiled cascade reads (``cascade_actuated``)."""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np

from delay_comp_ros.core.actuators import ActuatorModel
from delay_comp_ros.core.types import FloatArray

#: columns: gain, has lag, pole a, has rate limit, min rate, max rate, has saturation, min, max,
#: tau (the pole of a piece shorter than dt off the grid)
COLUMNS = 10


def actuator_params(model: ActuatorModel, dt: float) -> FloatArray:
    """(m, COLUMNS): each input's gain, lag pole exp(-dt / tau), rate limit and saturation."""
    out = np.zeros((model.m, COLUMNS))
    for i, actuator in enumerate(model.inputs):
        out[i, 0] = actuator.gain
        out[i, 1], out[i, 2] = float(actuator.tau > 0.0), actuator.pole(dt)
        out[i, 9] = actuator.tau
        lim = actuator.limiter
        if lim is not None and lim.max_acceleration is not None:
            out[i, 3:6] = 1.0, lim.min_acceleration, lim.max_acceleration
        if lim is not None and lim.max_velocity is not None:
            out[i, 6:9] = 1.0, lim.min_velocity, lim.max_velocity
    return out


@numba.njit(cache=True)
def actuate(w: Any, state: Any, prm: Any, h: float, on_dt: bool, out: Any) -> None:
    """The actuator model of core/actuators.py over a step or piece of length h (its arithmetic,
    in its order): rate limit, saturation, lag, gain; state (2, m) advanced in place; prm:
    actuator_params (the lag's pole over dt when ``on_dt``, else exp(-h / tau))."""
    for i in range(w.size):
        v = w[i]
        if prm[i, 3] > 0.0:
            v0 = state[0, i]
            v = v0 + min(max(v - v0, prm[i, 4] * h), prm[i, 5] * h)
        if prm[i, 6] > 0.0:
            v = min(max(v, prm[i, 7]), prm[i, 8])
        y = v
        if prm[i, 1] > 0.0:
            a = prm[i, 2] if on_dt else math.exp(-h / prm[i, 9])
            y = a * state[1, i] + (1.0 - a) * v
        state[0, i] = v
        state[1, i] = y
        out[i] = y if prm[i, 0] == 1.0 else prm[i, 0] * y


@numba.njit(cache=True)
def advance_track(
    window: Any, first: int, start: int, stop: int, pieces_h: Any, pieces_lags: Any,
    state: Any, prm: Any, dt: float,
) -> None:  # fmt: skip
    """core/actuators.ActuatorTrack over plant steps start..stop-1: on each piece p of a step s,
    input i takes the command of step s - lags[p, i] (row s - lags[p, i] - first of window, all
    inside it) through ``actuate``; state (2, m) advanced in place."""
    m = state.shape[1]
    w = np.empty(m)
    out = np.empty(m)
    for s in range(start, stop):
        for p in range(pieces_h.size):
            for i in range(m):
                w[i] = window[s - pieces_lags[p, i] - first, i]
            h = pieces_h[p]
            actuate(w, state, prm, h, h == dt, out)
