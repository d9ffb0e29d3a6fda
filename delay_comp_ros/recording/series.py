"""Samples of one recorded topic (:class:`Series`) and the yaw they carry (wrapped, unwrapped)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from delay_comp_ros.conventions import TWO_PI, unwrap
from delay_comp_ros.core.types import FloatArray

#: column of the yaw in an odometry state (x, y, theta)
YAW = 2


@dataclass
class Series:
    """Samples of one topic: t (K,) seconds, values (K, c), log_ns (K,) bag time stamps."""

    t: FloatArray
    values: FloatArray
    log_ns: NDArray[np.int64]

    @classmethod
    def empty(cls, width: int) -> Series:
        return cls(np.zeros(0), np.zeros((0, width)), np.zeros(0, dtype=np.int64))


def wrap_angle(a: FloatArray) -> FloatArray:
    """Angles mapped into [-pi, pi)."""
    return (np.asarray(a) + math.pi) % TWO_PI - math.pi


def unwrap_yaw(yaw: FloatArray, start: float | None = None) -> FloatArray:
    """Continuous yaw: each sample moved by 2 pi k to the value nearest the previous one."""
    out = np.array(yaw, dtype=np.float64)
    prev = start
    for j, value in enumerate(out.tolist()):
        if prev is not None:
            value = unwrap(value, prev)
            out[j] = value
        prev = value
    return out
