"""Realised prediction errors of a recorded run: e_i(t) = |P_i(t - D_i) - X(t)|."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from delay_comp_ros.core.types import FloatArray
from delay_comp_ros.recording.run import Run
from delay_comp_ros.recording.series import YAW, Series, wrap_angle


def state_at(run: Run, t: FloatArray) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Recorded states at times t (exact step match within dt/2) and which exist."""
    k_odom = run.steps(run.odom.t)
    k = run.steps(t)
    pos = np.searchsorted(k_odom, k)
    pos = np.clip(pos, 0, max(len(k_odom) - 1, 0))
    ok = (k_odom[pos] == k) if len(k_odom) else np.zeros(len(k), dtype=bool)
    return run.odom.values[pos] if len(k_odom) else np.zeros((len(k), run.n)), ok


def state_error(p: FloatArray, x: FloatArray) -> FloatArray:
    """|p - x| per row with the yaw difference taken modulo 2 pi."""
    d = np.asarray(p, dtype=np.float64) - np.asarray(x, dtype=np.float64)
    d[..., YAW] = wrap_angle(d[..., YAW])
    norm: FloatArray = np.linalg.norm(d, axis=-1)
    return norm


def realised_errors(
    run: Run,
    predictions: Sequence[Series] | None = None,
) -> list[tuple[FloatArray, FloatArray]]:
    """e_i(t) = |P_i(t - D_i) - X(t)|: (t, e_i) for every prediction whose target was recorded."""
    out = []
    for series in run.predictions if predictions is None else predictions:
        x, ok = state_at(run, series.t)
        out.append((series.t[ok], state_error(series.values[ok], x[ok])))
    return out
