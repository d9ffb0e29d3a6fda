"""Delay-free controllers kappa_i(X, t) (paper Assumption 1), all m at once."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
#: numba kernel signature: kappa_kernel(x (n,), t, out (m,)) writes kappa_1..kappa_m into out.
KappaKernel = Any


class Controller(ABC):
    """kappa(x, t) -> (..., m): the delay-free feedback for every input."""

    name: str = "controller"
    m: int
    #: number of time-feature channels (what a learned P_i, i >= 2, needs to see of the time)
    n_time_features: int = 0

    @abstractmethod
    def __call__(self, x: FloatArray, t: FloatArray | float) -> FloatArray:
        """All kappa_i at states x (..., n) and times t (broadcast to x's batch shape)."""

    def time_features(self, t: FloatArray | float) -> FloatArray:
        """Channels of t that the controller depends on, shape (..., n_time_features)."""
        return np.zeros((*np.shape(t), 0))

    @property
    def kappa_kernel(self) -> KappaKernel | None:
        """A numba kernel of ``__call__`` for one state, or None to use numpy."""
        return None


@numba.njit(cache=True)
def pomet_kernel(x: FloatArray, t: float, out: FloatArray) -> None:
    """Pomet's time-varying unicycle controller (SPEC §2) for one state."""
    c, s = np.cos(x[2]), np.sin(x[2])
    p = x[0] * c + x[1] * s
    q = x[0] * s - x[1] * c
    c3, s3 = np.cos(3.0 * t), np.sin(3.0 * t)
    omega = -5.0 * p * p * c3 - p * q * (1.0 + 25.0 * c3 * c3) - x[2]
    out[0] = omega
    out[1] = -p + 5.0 * q * (s3 - c3) + q * omega


class Pomet(Controller):
    """Pomet (1992) controller as in Bekiaris-Liberis & Krstic (2016, §V): (omega, v)."""

    name = "pomet"
    m = 2
    n_time_features = 2

    def __call__(self, x: FloatArray, t: FloatArray | float) -> FloatArray:
        c, s = np.cos(x[..., 2]), np.sin(x[..., 2])
        p = x[..., 0] * c + x[..., 1] * s
        q = x[..., 0] * s - x[..., 1] * c
        c3, s3 = np.cos(3.0 * np.asarray(t)), np.sin(3.0 * np.asarray(t))
        omega = -5.0 * p * p * c3 - p * q * (1.0 + 25.0 * c3 * c3) - x[..., 2]
        v = -p + 5.0 * q * (s3 - c3) + q * omega
        return np.stack(np.broadcast_arrays(omega, v), axis=-1)

    def time_features(self, t: FloatArray | float) -> FloatArray:
        t = np.asarray(t, dtype=np.float64)
        return np.stack([np.cos(3.0 * t), np.sin(3.0 * t)], axis=-1)

    @property
    def kappa_kernel(self) -> KappaKernel:
        return pomet_kernel


@numba.njit(cache=True)
def chain3_kernel(x: FloatArray, t: float, out: FloatArray) -> None:
    """Feedback-linearising controller of Chain3: closed loop x' = -x."""
    out[0] = -x[0]
    out[1] = -x[1] - x[0] * x[2]
    out[2] = -x[2] - np.sin(x[0]) * x[1]


class Chain3Controller(Controller):
    """u1 = -x1, u2 = -x2 - x1 x3, u3 = -x3 - sin(x1) x2 (time invariant)."""

    name = "chain3"
    m = 3

    def __call__(self, x: FloatArray, t: FloatArray | float) -> FloatArray:
        return np.stack(
            [
                -x[..., 0],
                -x[..., 1] - x[..., 0] * x[..., 2],
                -x[..., 2] - np.sin(x[..., 0]) * x[..., 1],
            ],
            axis=-1,
        )

    @property
    def kappa_kernel(self) -> KappaKernel:
        return chain3_kernel


class FunctionController(Controller):
    """A user-supplied kappa(x, t) -> (..., m) in numpy."""

    def __init__(
        self, kappa: Callable[[FloatArray, Any], FloatArray], m: int, name: str = "custom"
    ) -> None:
        self._kappa = kappa
        self.m, self.name = m, name

    def __call__(self, x: FloatArray, t: FloatArray | float) -> FloatArray:
        return np.asarray(self._kappa(x, t), dtype=np.float64)
