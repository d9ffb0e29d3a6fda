"""An actuator model as the numbers the compiled cascade reads (``cascade_actuated``)."""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

from delay_comp_ros.core.actuators import ActuatorModel
from delay_comp_ros.core.types import FloatArray

#: columns: gain, has lag, pole a, has rate limit, min rate, max rate, has saturation, min, max,
#: tau (the pole of a piece shorter than dt off the grid)
COLUMNS = 10
#: the compiled kernels' actuator arguments without a model: no state, no rows of numbers
NO_STATE, NO_PARAMS = np.zeros((2, 0)), np.zeros((0, COLUMNS))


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
def actuate_one(v: float, i: int, state: Any, prm: Any, h: float, on_dt: bool) -> float:
    """Input i's command v through the model over h: what it applies; state (2, m) advanced."""
    a = 0.0
    if prm[i, 1] > 0.0:
        a = prm[i, 2] if on_dt else math.exp(-h / prm[i, 9])
    return actuate_pole(v, i, state, prm, h, a)


@numba.njit(cache=True)
def actuate_pole(v: float, i: int, state: Any, prm: Any, h: float, a: float) -> float:
    """``actuate_one`` with the lag's pole a over h given (a piece's, computed once)."""
    if prm[i, 3] > 0.0:
        v0 = state[0, i]
        v = v0 + min(max(v - v0, prm[i, 4] * h), prm[i, 5] * h)
    if prm[i, 6] > 0.0:
        v = min(max(v, prm[i, 7]), prm[i, 8])
    y = v
    if prm[i, 1] > 0.0:
        y = a * state[1, i] + (1.0 - a) * v
    state[0, i] = v
    state[1, i] = y
    return y if prm[i, 0] == 1.0 else prm[i, 0] * y


@numba.njit(cache=True)
def piece_poles(prm: Any, starts: Any, ends: Any) -> Any:
    """(pieces, m): each input's lag pole exp(-h / tau) over each piece [starts, ends) (0
    without a lag), as ``actuate_one`` computes it off the grid."""
    out = np.zeros((starts.size, prm.shape[0]))
    for pc in range(starts.size):
        h = ends[pc] - starts[pc]
        for i in range(prm.shape[0]):
            if prm[i, 1] > 0.0:
                out[pc, i] = math.exp(-h / prm[i, 9])
    return out


@numba.njit(cache=True)
def actuate_poles(w: Any, state: Any, prm: Any, h: float, poles: Any, out: Any) -> None:
    """``actuate`` over a piece of length h whose poles (m,) are given (``piece_poles``)."""
    for i in range(w.size):
        out[i] = actuate_pole(w[i], i, state, prm, h, poles[i])


@numba.njit(cache=True)
def actuate(w: Any, state: Any, prm: Any, h: float, on_dt: bool, out: Any) -> None:
    """The actuator model of core/actuators.py over a step or piece of length h (its arithmetic,
    in its order): rate limit, saturation, lag, gain; state (2, m) advanced in place; prm:
    actuator_params (the lag's pole over dt when ``on_dt``, else exp(-h / tau))."""
    for i in range(w.size):
        out[i] = actuate_one(w[i], i, state, prm, h, on_dt)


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


def flight_memo(m: int, longest: int) -> tuple[FloatArray, FloatArray, NDArray[np.int64]]:
    """Empty memory for ``in_flight`` (nothing kept): values and states (3, m, 2 (longest + 1)),
    the last call's (longest, m) commands, and (valid, step, start of each input's run)."""
    memo, seen = np.zeros((3, m, 2 * (longest + 1))), np.zeros((longest, m))
    return memo, seen, np.zeros(2 + m, dtype=np.int64)


@numba.njit(cache=True)
def _agree(a: Any, b: Any) -> int:
    """How many of a's first entries equal b's."""
    for r in range(a.size):
        if a[r] != b[r]:
            return r
    return a.size


@numba.njit(cache=True)
def _equal(a: Any, b: Any) -> bool:
    """Whether two int64 arrays of a size are equal (no early exit: vectorized)."""
    acc = 0
    for r in range(a.size):
        acc |= a[r] ^ b[r]
    return acc == 0


@numba.njit(cache=True)
def in_flight(
    hist: Any, steps: Any, k: int, state: Any, prm: Any, dt: float, memo: Any, seen: Any,
    at: Any,
) -> None:  # fmt: skip
    """memo[0, i, at[2 + i] + j] (j < d_i): what input i applies on prediction step j, its
    command in flight hist[L - d_i + j, i] through the model from ``state`` at step k; ``state``
    is left past them (per input).

    memo, seen, at (``flight_memo``) keep the last call's applied values and states after each
    command, per input (memo[0..2]; the state before the first at at[2 + i] - 1), its commands
    (hist) and (valid, step k). A later call takes from them the longest run of commands from
    the start whose start state and commands are bit for bit the same (the same arithmetic on
    the same numbers) and filters the rest.
    """
    length, m, width, shift = hist.shape[0], steps.size, memo.shape[2], k - at[1]
    new, old = hist.view(np.int64), seen.view(np.int64)
    kept, start = memo.view(np.int64), state.view(np.int64)
    valid = at[0] == 1 and 0 <= shift <= length
    same = valid and _equal(
        new.reshape(length * m)[: (length - shift) * m], old.reshape(length * m)[shift * m :]
    )
    for i in range(m):
        d, base, reuse = steps[i], 1, 0
        if valid and shift <= d:
            base = at[2 + i] + shift
            if kept[1, i, base - 1] == start[0, i] and kept[2, i, base - 1] == start[1, i]:
                head = old[length - d + shift :, i]
                reuse = d - shift if same else _agree(new[length - d : length - shift, i], head)
            if base + d > width:  # the kept run to the front
                memo[:, i, : reuse + 1] = memo[:, i, base - 1 : base + reuse].copy()
                base = 1
        if reuse == 0:
            memo[1, i, base - 1], memo[2, i, base - 1] = state[0, i], state[1, i]
        state[0, i], state[1, i] = memo[1, i, base + reuse - 1], memo[2, i, base + reuse - 1]
        for j in range(base + reuse, base + d):
            y = actuate_one(hist[length - d + j - base, i], i, state, prm, dt, True)
            memo[0, i, j], memo[1, i, j], memo[2, i, j] = y, state[0, i], state[1, i]
        at[2 + i] = base
    seen.reshape(length * m)[:] = hist.reshape(length * m)
    at[0], at[1] = 1, k
