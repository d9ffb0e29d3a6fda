"""Trajectory metrics (SPEC §5) and realised prediction errors."""

from __future__ import annotations

import numpy as np

from delay_comp_ros.core.delays import Delays
from delay_comp_ros.core.types import FloatArray

#: the published code integrates |X|^2 with dx = 0.01 in place of dt
PUBLISHED_DX = 0.01


def trajectory_l2(x: FloatArray, dt: float, t: FloatArray | None = None) -> float:
    """||X||_L2(0,T) = sqrt(int |X(t)|^2 dt), trapezoidal rule over the samples x (N+1, n),
    spaced dt, or taken at the times t (samples at any rate)."""
    sq = np.sum(np.asarray(x) ** 2, axis=-1)
    if t is not None:
        return float(np.sqrt(np.trapezoid(sq, x=np.asarray(t, dtype=np.float64), axis=-1)))
    return float(np.sqrt(np.trapezoid(sq, dx=dt, axis=-1)))


def trajectory_l2_published(x: FloatArray) -> float:
    """Published convention: sqrt(sum_k |X_k|^2 * 0.01), about sqrt(10) times the correct one."""
    sq = np.sum(np.asarray(x) ** 2, axis=-1)
    return float(np.sqrt(np.sum(sq, axis=-1) * PUBLISHED_DX))


def prediction_errors(xs: FloatArray, ps: FloatArray, steps: tuple[int, ...]) -> list[FloatArray]:
    """e_i,k = |P_i,k - X_{k+d_i}| for every k whose target lies inside the run.

    xs (N+1, n) states, ps (N, m, n) predictions; returns one array per predictor.
    """
    n_steps = ps.shape[0]
    errors = []
    for i, d in enumerate(steps):
        count = max(min(n_steps, xs.shape[0] - d), 0)
        errors.append(np.linalg.norm(ps[:count, i] - xs[d : d + count], axis=-1))
    return errors


def prediction_errors_within(
    xs: FloatArray, within: FloatArray, ps: FloatArray, delays: Delays
) -> list[FloatArray]:
    """``prediction_errors`` off the dt grid: P_i,k against X(t_k + D_i), the plant's state
    ``within`` (N, m, n) step k + d_i - 1 where the offset is not zero, else X_{k+d_i}."""
    n_steps = ps.shape[0]
    errors = []
    for i, (d, offset) in enumerate(zip(delays.steps, delays.offsets, strict=True)):
        target = within[d - 1 :, i] if offset else xs[d:]
        count = max(min(n_steps, target.shape[0]), 0)
        errors.append(np.linalg.norm(ps[:count, i] - target[:count], axis=-1))
    return errors
