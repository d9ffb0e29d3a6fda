"""Plants dX/dt = f(X, U_1, ..., U_m) and their one-step maps under held (zero-order-hold) inputs.

A system gives ``f`` vectorised over leading batch axes and ``step`` (the state after one step
``dt`` with the inputs held). Systems that also give a numba ``step_kernel`` run the compiled
predictors; any other system runs the numpy ones.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
#: numba kernel signature: step_kernel(x (n,), u (m,), dt, out (n,)) writes the next state into out.
StepKernel = Any


class System(ABC):
    """A plant with n states and m scalar inputs; f(0, 0) = 0."""

    name: str = "system"
    n: int
    m: int
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    default_controller: str = ""
    default_delays: tuple[float, ...] = ()
    default_x0: tuple[float, ...] = ()
    #: fine substeps per dt for the generic RK4 step (its error is O((dt / substeps)^4) per step)
    substeps: int = 10

    @abstractmethod
    def f(self, x: FloatArray, u: FloatArray) -> FloatArray:
        """dX/dt for states x (..., n) and inputs u (..., m)."""

    def step(self, x: FloatArray, u: FloatArray, dt: float) -> FloatArray:
        """State after dt with u held: classical RK4 on ``substeps`` fine steps."""
        h = dt / self.substeps
        for _ in range(self.substeps):
            k1 = self.f(x, u)
            k2 = self.f(x + 0.5 * h * k1, u)
            k3 = self.f(x + 0.5 * h * k2, u)
            k4 = self.f(x + h * k3, u)
            x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        return x

    @property
    def step_kernel(self) -> StepKernel | None:
        """A numba kernel of ``step`` (same arithmetic), or None to use numpy."""
        return None


# --------------------------------------------------------------------------------------------
# Unicycle (SPEC §1): x' = v cos(theta), y' = v sin(theta), theta' = omega; U_1 = omega, U_2 = v.


@numba.njit(cache=True, fastmath=False)
def _sinc(z: float) -> float:
    if abs(z) < 1e-4:
        z2 = z * z
        return 1.0 - z2 / 6.0 + z2 * z2 / 120.0
    return np.sin(z) / z


@numba.njit(cache=True)
def unicycle_step_kernel(x: FloatArray, u: FloatArray, dt: float, out: FloatArray) -> None:
    """Closed-form unicycle step under held (omega, v); out may alias x."""
    omega, v = u[0], u[1]
    half = 0.5 * omega * dt
    mid = x[2] + half
    dist = v * dt * _sinc(half)
    px = x[0] + dist * np.cos(mid)
    py = x[1] + dist * np.sin(mid)
    out[2] = x[2] + omega * dt
    out[0] = px
    out[1] = py


def _sinc_np(z: FloatArray) -> FloatArray:
    small = np.abs(z) < 1e-4
    z2 = z * z
    safe = np.where(small, 1.0, z)
    return np.where(small, 1.0 - z2 / 6.0 + z2 * z2 / 120.0, np.sin(safe) / safe)


class Unicycle(System):
    """The paper's mobile robot (n = 3, m = 2), integrated in closed form under held inputs."""

    name = "unicycle"
    n = 3
    m = 2
    state_names = ("x", "y", "theta")
    input_names = ("omega", "v")
    default_controller = "pomet"
    default_delays = (0.25, 0.6)
    default_x0 = (1.0, 1.0, 1.0)

    def f(self, x: FloatArray, u: FloatArray) -> FloatArray:
        theta, omega, v = x[..., 2], u[..., 0], u[..., 1]
        return np.stack([v * np.cos(theta), v * np.sin(theta), omega], axis=-1)

    def step(self, x: FloatArray, u: FloatArray, dt: float) -> FloatArray:
        """Exact solution after dt with (omega, v) held: arc of radius v / omega."""
        omega, v = u[..., 0], u[..., 1]
        half = 0.5 * omega * dt
        mid = x[..., 2] + half
        dist = v * dt * _sinc_np(half)
        return np.stack(
            [
                x[..., 0] + dist * np.cos(mid),
                x[..., 1] + dist * np.sin(mid),
                x[..., 2] + omega * dt,
            ],
            axis=-1,
        )

    @property
    def step_kernel(self) -> StepKernel:
        return unicycle_step_kernel


# --------------------------------------------------------------------------------------------
# Chain3: a nonlinear three-input example with three distinct delays (see docs/systems.md).
#   x1' = u1,  x2' = u2 + x1 x3,  x3' = u3 + sin(x1) x2


@numba.njit(cache=True)
def _chain3_f(x: FloatArray, u: FloatArray, out: FloatArray) -> None:
    out[0] = u[0]
    out[1] = u[1] + x[0] * x[2]
    out[2] = u[2] + np.sin(x[0]) * x[1]


@numba.njit(cache=True)
def chain3_step_kernel(x: FloatArray, u: FloatArray, dt: float, out: FloatArray) -> None:
    """RK4 on 10 substeps (same arithmetic as Chain3.step); out may alias x."""
    substeps = 10
    h = dt / substeps
    s = x.copy()
    k1 = np.empty(3)
    k2 = np.empty(3)
    k3 = np.empty(3)
    k4 = np.empty(3)
    tmp = np.empty(3)
    for _ in range(substeps):
        _chain3_f(s, u, k1)
        for j in range(3):
            tmp[j] = s[j] + 0.5 * h * k1[j]
        _chain3_f(tmp, u, k2)
        for j in range(3):
            tmp[j] = s[j] + 0.5 * h * k2[j]
        _chain3_f(tmp, u, k3)
        for j in range(3):
            tmp[j] = s[j] + h * k3[j]
        _chain3_f(tmp, u, k4)
        for j in range(3):
            s[j] = s[j] + (h / 6.0) * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
    for j in range(3):
        out[j] = s[j]


class Chain3(System):
    """Three inputs with distinct delays: x1' = u1, x2' = u2 + x1 x3, x3' = u3 + sin(x1) x2."""

    name = "chain3"
    n = 3
    m = 3
    state_names = ("x1", "x2", "x3")
    input_names = ("u1", "u2", "u3")
    default_controller = "chain3"
    default_delays = (0.1, 0.25, 0.4)
    default_x0 = (1.0, -0.5, 0.8)

    def f(self, x: FloatArray, u: FloatArray) -> FloatArray:
        return np.stack(
            [
                u[..., 0],
                u[..., 1] + x[..., 0] * x[..., 2],
                u[..., 2] + np.sin(x[..., 0]) * x[..., 1],
            ],
            axis=-1,
        )

    @property
    def step_kernel(self) -> StepKernel:
        return chain3_step_kernel


class FunctionSystem(System):
    """A user-supplied vector field f(x, u) (numpy, vectorised), integrated with RK4 substeps."""

    def __init__(
        self,
        f: Callable[[FloatArray, FloatArray], FloatArray],
        n: int,
        m: int,
        name: str = "custom",
        substeps: int = 10,
    ) -> None:
        self._f = f
        self.n, self.m, self.name, self.substeps = n, m, name, substeps
        self.state_names = tuple(f"x{i + 1}" for i in range(n))
        self.input_names = tuple(f"u{i + 1}" for i in range(m))

    def f(self, x: FloatArray, u: FloatArray) -> FloatArray:
        return np.asarray(self._f(x, u), dtype=np.float64)
