"""Where the model grid meets the dt grid (SPEC §3, "input histories must be resampled").

Window i covers prediction steps lo = d_{i-1} .. hi = d_i (d_0 = 0); grid point s_l = l/(NX-1)
sits at the fractional step lo + s_l (hi - lo).

* held inputs are sampled by zero-order hold: the command acting at step
  j_l = clip(floor(lo + s_l (hi - lo)), lo, hi - 1), the convention of ``fixed_point``
  ("point", the default); or, with ``input_resampling = "average"``, by cell average: grid
  point l gets the overlap-weighted mean of the held commands over its cell
  [s_l - h/2, s_l + h/2] (h the grid spacing) clipped to the window, so no command is skipped
  and oscillations faster than the grid are averaged instead of aliased;
* state trajectories (targets, and windows returned to callers) are interpolated linearly
  between the dt points, and back from the grid to the dt points the same way.

So a model trained on NX points serves any dt whose delays are whole steps.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.types import FloatArray

IntArray = NDArray[np.int64]


def window_bounds(steps: tuple[int, ...], i: int) -> tuple[int, int]:
    """(lo, hi) prediction steps of window i (0-based)."""
    return (steps[i - 1] if i > 0 else 0), steps[i]


def zoh_index(lo: int, hi: int, nx: int) -> IntArray:
    """Prediction step whose held command acts at each grid point (nx,)."""
    pos = lo + np.linspace(0.0, 1.0, nx) * (hi - lo)
    return np.clip(np.floor(pos + 1e-9).astype(np.int64), lo, max(hi - 1, lo))


RESAMPLINGS = ("point", "average")


def check_resampling(name: str) -> str:
    """The name, or ConfigError listing the accepted ones."""
    if name not in RESAMPLINGS:
        raise ConfigError(
            f"input_resampling: {name!r} not accepted; give one of {', '.join(RESAMPLINGS)}"
        )
    return name


def average_matrix(lo: int, hi: int, nx: int) -> FloatArray:
    """Cell-average weights (nx, hi - lo): row l averages the commands held on steps lo..hi-1
    over [s_l - h/2, s_l + h/2] clipped to the window (rows sum to 1)."""
    width = hi - lo
    if width < 1:
        raise ValueError(f"window ({lo}, {hi}) has no step")
    centre = np.linspace(0.0, 1.0, nx) * width
    half = 0.5 * width / (nx - 1)
    a = np.clip(centre - half, 0.0, width)[:, None]
    b = np.clip(centre + half, 0.0, width)[:, None]
    j = np.arange(width, dtype=np.float64)[None, :]
    overlap = np.clip(np.minimum(b, j + 1.0) - np.maximum(a, j), 0.0, None)
    return overlap / overlap.sum(axis=1, keepdims=True)


def interp_weights(lo: int, hi: int, nx: int) -> tuple[IntArray, FloatArray]:
    """Left dt point (relative to lo) and weight of the right one for each grid point."""
    pos = np.linspace(0.0, 1.0, nx) * (hi - lo)
    left = np.clip(np.floor(pos + 1e-9).astype(np.int64), 0, max(hi - lo - 1, 0))
    return left, pos - left


def history_rows(steps: tuple[int, ...], i: int, nx: int) -> IntArray:
    """Rows of the (d_m, m) history window for inputs i..m-1 at the grid points: (nx, m - i).

    Input l acts at prediction step j with the command of step k + j - d_l, which is row
    d_m + j - d_l of ``CommandHistory.window(k)``.
    """
    lo, hi = window_bounds(steps, i)
    j = zoh_index(lo, hi, nx)
    return np.stack([steps[-1] + j - steps[ll] for ll in range(i, len(steps))], axis=1)


def history_slices(steps: tuple[int, ...], i: int) -> list[tuple[int, int]]:
    """For inputs i..m-1: the (start, stop) rows of the history window holding the commands
    acting at prediction steps lo..hi-1 of window i (see ``history_rows``)."""
    lo, hi = window_bounds(steps, i)
    return [(steps[-1] + lo - steps[ll], steps[-1] + hi - steps[ll]) for ll in range(i, len(steps))]


def grid_to_steps(values: FloatArray, n_points: int) -> FloatArray:
    """Linear interpolation of grid values (..., NX, n) to n_points equally spaced points."""
    nx = values.shape[-2]
    src = np.linspace(0.0, 1.0, nx)
    dst = np.linspace(0.0, 1.0, n_points)
    idx = np.clip(np.searchsorted(src, dst, side="right") - 1, 0, nx - 2)
    w = ((dst - src[idx]) / (src[idx + 1] - src[idx]))[:, None]
    return values[..., idx, :] * (1.0 - w) + values[..., idx + 1, :] * w
