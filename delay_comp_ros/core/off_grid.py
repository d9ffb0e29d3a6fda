"""The exact cascade for dead times off the dt grid (D_i = (d_i - 1) dt + offset_i).

The plant's steps are cut at the offsets (``Delays.pieces``); the prediction integrates the
same pieces from X_k. Input i applies, on a piece of step k + j, the command of step
q = k + j - lag_i: from the history if q < k, else the command the controller will send at
step q, kappa_i(X(t_q + D_i), t_q + D_i), evaluated when it starts to act (the piece that
starts at t_q + D_i), or zero in the published variant. P_i = X(t_k + D_i), where a piece
of step k + d_i - 1 begins (or step k + d_i ends, on the grid).
"""

from __future__ import annotations

import numpy as np

from delay_comp_ros.core.actuators import ActuatorModel
from delay_comp_ros.core.controllers import Controller
from delay_comp_ros.core.delays import Delays
from delay_comp_ros.core.systems import System
from delay_comp_ros.core.types import FloatArray


def cascade_off_grid(
    system: System,
    controller: Controller,
    delays: Delays,
    x0: FloatArray,
    k: int,
    hist: FloatArray,
    future_kappa: bool = True,
    actuated: tuple[ActuatorModel, FloatArray] | None = None,
    limits: FloatArray | None = None,
) -> tuple[FloatArray, list[tuple[float, FloatArray]]]:
    """(P (m, n), samples): P_i = X(t_k + D_i) and (t, X(t)) at every cut of the horizon;
    ``actuated``: the actuator model and its (2, m) state at step k, applied on every piece;
    ``limits`` (m, 2): the command limiter's magnitude and rate the future commands pass."""
    model, state = (None, None) if actuated is None else (actuated[0], actuated[1].copy())
    m, dt, d_m = delays.m, delays.dt, delays.max_steps
    seconds, steps, offsets = delays.seconds, delays.steps, delays.offsets
    x = np.array(x0, dtype=np.float64)
    p = np.full((m, system.n), np.nan)
    samples = [(k * dt, x)]
    future: dict[tuple[int, int], float] = {}
    u = np.empty(m)
    for j in range(d_m):
        for piece in delays.pieces():
            for i in range(m):
                if offsets[i] and piece.start == offsets[i] and steps[i] - 1 == j:
                    p[i] = x
            for i, lag in enumerate(piece.lags):
                q = k + j - lag
                if q < k:
                    u[i] = hist[d_m - (k - q), i]
                    continue
                if (i, q) not in future:
                    future[(i, q)] = (
                        float(controller(x, q * dt + seconds[i])[i]) if future_kappa else 0.0
                    )
                    if limits is not None:
                        last = future.get((i, q - 1), hist[-1, i])
                        future[(i, q)] = limit_command(future[(i, q)], last, limits[i], dt)
                u[i] = future[(i, q)]
            applied = u if model is None or state is None else model.step(u, state, piece.h)
            x = np.asarray(system.step(x, applied, piece.h), dtype=np.float64)
            samples.append(((k + j) * dt + piece.end, x))
        for i in range(m):
            if not offsets[i] and steps[i] - 1 == j:
                p[i] = x
        if not np.isnan(p[:, 0]).any():
            break
    return p, samples


def split_samples(
    samples: list[tuple[float, FloatArray]], delays: Delays, t0: float
) -> list[FloatArray]:
    """The horizon's samples per window i: from t_0 + D_{i-1} (t_0 for i = 1) to t_0 + D_i."""
    times = np.array([t for t, _ in samples])
    states = np.array([x for _, x in samples])
    ends = [t0 + d for d in delays.seconds]
    starts = [t0, *ends[:-1]]
    tol = 1e-9 * delays.dt
    return [
        states[(times >= a - tol) & (times <= b + tol)].copy()
        for a, b in zip(starts, ends, strict=True)
    ]


def limit_command(value: float, previous: float, lim: FloatArray, dt: float) -> float:
    """A command through core/safety.CommandLimiter's arithmetic: lim = (magnitude, rate)."""
    step = lim[1] * dt
    if step > 0:
        value = min(max(value, previous - step), previous + step)
    if lim[0] > 0:
        value = min(max(value, -lim[0]), lim[0])
    return float(value)
