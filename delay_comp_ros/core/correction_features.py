"""What a learned correction of a predictor reads and gives: the command history with the base
prediction in the measured state's frame, and the error in the base prediction's frame (the
system's group action where it has one, else differences)."""

from __future__ import annotations

import numpy as np

from delay_comp_ros.core.systems import System
from delay_comp_ros.core.types import FloatArray


def relative(system: System, ref: FloatArray, x: FloatArray) -> FloatArray:
    """States x (..., n) seen from ref (..., n): in its frame, or x - ref without a group."""
    if system.has_frame:
        return system.to_frame(ref, x)
    return np.asarray(x, dtype=np.float64) - np.asarray(ref, dtype=np.float64)


def corrected(system: System, base: FloatArray, delta: FloatArray) -> FloatArray:
    """The inverse of ``relative``: the state delta (..., n) from base (..., n)."""
    if system.has_frame:
        return system.from_frame(base, delta)
    return np.asarray(base, dtype=np.float64) + np.asarray(delta, dtype=np.float64)


def motion(system: System, recent: FloatArray) -> FloatArray:
    """The measured motion over the last steps, (S, M n) from the states (S, M + 1, n) measured
    at steps k - M .. k: each step's end seen from its start, oldest first."""
    r = np.asarray(recent, dtype=np.float64)
    steps = [relative(system, r[:, j], r[:, j + 1]) for j in range(r.shape[1] - 1)]
    return np.concatenate(steps, axis=1) if steps else np.zeros((r.shape[0], 0))


def base_features(
    system: System,
    hist: FloatArray,
    x: FloatArray,
    predicted: FloatArray | None,
    block: int = 1,
    recent: FloatArray | None = None,
) -> FloatArray:
    """Features (S, F): the commands of the history (S, d, m) averaged over blocks of ``block``
    steps from the newest back (a shorter oldest block is left out), flattened; the base
    prediction (S, n) seen from the measured state x (S, n) where there is one; the measured
    motion of ``recent`` states (S, M + 1, n) where given."""
    h = np.asarray(hist, dtype=np.float64)
    s, d, m = h.shape
    count = d // block
    blocks = h[:, d - count * block :].reshape(s, count, block, m).mean(axis=2)
    parts = [blocks.reshape(s, -1)]
    if predicted is not None:
        parts.append(relative(system, x, predicted))
    if recent is not None:
        parts.append(motion(system, recent))
    return np.concatenate(parts, axis=1)


def chained(
    system: System, previous: FloatArray, previous_base: FloatArray, base: FloatArray
) -> FloatArray:
    """The base of P_i moved onto P_{i-1} as corrected (or measured, in training): the base's
    own step from P_{i-1} to P_i, taken from ``previous`` instead of ``previous_base``."""
    return corrected(system, previous, relative(system, previous_base, base))


def frame_error(system: System, base: FloatArray, measured: FloatArray) -> FloatArray:
    """What a correction must add to ``base`` to give ``measured`` (both (S, n))."""
    return relative(system, base, measured)
