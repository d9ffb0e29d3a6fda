"""The compiled measurement carry (core/timing.py ``Carry``), written once for every system.

Not imported as such: ``kernels.instantiate`` runs this text once per system step kernel, as a
module of its own and cached on disk like ``_cascade_kernels.py`` (see kernels.py).
"""

import math
from typing import Any

import numba
import numpy as np

from delay_comp_ros.core.actuator_params import actuate_poles, piece_poles
from delay_comp_ros.core.kernels import pair_of

#: this instance's system one-step map and whether numba caches on disk (no controller)
step_fn, _, CACHE, _ = pair_of(__name__)


@numba.njit(cache=CACHE)
def carry_pieces(
    x0: Any, j_m: int, rest: float, k: int, commands: Any, starts: Any, ends: Any,
    rows: Any, state0: Any, prm: Any, x_out: Any,
) -> None:  # fmt: skip
    """core/timing.carry_from: X(j_m dt + rest) carried to t_k on the pieces [starts, ends) of
    each plant step j, input i taking row j - j_m + rows[pc, i] of ``commands`` (steps j_m - d_m
    .. k-1); prm not empty: through the actuator model from state0 (its state at the start of
    step j_m), on the pieces before t_m too."""
    m = rows.shape[1]
    x = x0.copy()
    state = state0.copy()
    u = np.empty(m)
    applied = np.empty(m)
    poles = piece_poles(prm, starts, ends)
    for j in range(j_m, k):
        for pc in range(starts.size):
            for i in range(m):
                u[i] = commands[j - j_m + rows[pc, i], i]
            if prm.shape[0] > 0:
                actuate_poles(u, state, prm, ends[pc] - starts[pc], poles[pc], applied)
            else:
                applied[:] = u
            if j == j_m and ends[pc] <= rest:
                continue
            h = ends[pc] - (max(starts[pc], rest) if j == j_m else starts[pc])
            step_fn(x, applied, h, x)
    x_out[:] = x


@numba.njit(cache=CACHE)
def measure_due(
    x: Any, k: int, slot: int, pred: Any, pred_k: Any, offsets: Any, commands: Any,
    starts: Any, ends: Any, rows: Any, state0: Any, prm: Any, errors: Any, largest: Any,
) -> None:  # fmt: skip
    """core/realised.RealisedErrors.measure off the grid, every input in one call: e_i,k =
    |P_i kept for step k (pred[i, slot]), carried from (k - 1) dt + offsets[i] to t_k by
    ``carry_pieces`` (commands of steps k - 1 - d_m .. k-1) - x|; NaN where none is kept for k,
    inf where not finite; largest[i] raised to it."""
    n = x.size
    moved = np.empty(n)
    for i in range(offsets.size):
        if pred_k[i, slot] != k:
            errors[i] = np.nan
            continue
        p = pred[i, slot]
        if offsets[i] > 0.0:
            carry_pieces(p, k - 1, offsets[i], k, commands, starts, ends, rows, state0, prm, moved)
            p = moved
        s = 0.0
        for c in range(n):
            d = p[c] - x[c]
            s += d * d
        e = math.sqrt(s)
        e = e if math.isfinite(e) else math.inf
        errors[i] = e
        if e > largest[i]:
            largest[i] = e
