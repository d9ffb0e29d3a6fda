"""Plants dX/dt = f(X, U_1, ..., U_m) and their one-step maps under held (zero-order-hold) inputs.

A system gives ``f`` vectorised over leading batch axes and ``step`` (the state after one step
``dt`` with the inputs held). Systems that also give a numba ``step_kernel`` run the compiled
predictors; any other system runs the numpy ones.

Each formula is written once, in the kernels' layout: the state along the first axis, so that
``x[j]`` is a float inside a numba kernel and a batch of values in numpy. The numpy methods run
the same functions (``.py_func`` of a kernel, or ``rk4``) on transposed arrays (``on_arrays``).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Any

import numba
import numpy as np

from delay_comp_ros.core.types import FloatArray

#: numba kernel signature: step_kernel(x (n,), u (m,), dt, out (n,)) writes the next state into out.
StepKernel = Any
#: rates(x, u, out): dX/dt in the kernels' layout (state along the first axis), written into out
Rates = Callable[[Any, Any, Any], None]
#: step(x, u, dt, out): the state after dt in the kernels' layout, written into out
OneStep = Callable[[Any, Any, float, Any], None]


def rk4(rates: Rates, substeps: int) -> OneStep:
    """step(x, u, dt, out): classical RK4 of ``rates`` on ``substeps`` substeps; out may alias x.

    Written once for both paths: System.step calls it on numpy arrays, and a step kernel is the
    same function compiled by numba.njit around a numba ``rates`` (see chain3_step_kernel).
    """

    def step(x: Any, u: Any, dt: float, out: Any) -> None:
        h = dt / substeps
        s = x.copy()
        k1, k2, k3, k4 = np.empty_like(s), np.empty_like(s), np.empty_like(s), np.empty_like(s)
        tmp = np.empty_like(s)
        n = s.shape[0]
        for _ in range(substeps):
            rates(s, u, k1)
            for j in range(n):
                tmp[j] = s[j] + 0.5 * h * k1[j]
            rates(tmp, u, k2)
            for j in range(n):
                tmp[j] = s[j] + 0.5 * h * k2[j]
            rates(tmp, u, k3)
            for j in range(n):
                tmp[j] = s[j] + h * k3[j]
            rates(tmp, u, k4)
            for j in range(n):
                s[j] = s[j] + (h / 6.0) * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
        for j in range(n):
            out[j] = s[j]

    return step


def on_arrays(
    fn: Callable[..., None], x: FloatArray, u: FloatArray, n: int, *args: float
) -> FloatArray:
    """fn(x.T, u.T, *args, out.T) for states (..., n) and inputs (..., m): out (..., n)."""
    x, u = np.asarray(x, dtype=np.float64), np.asarray(u, dtype=np.float64)
    if x.ndim == 1 and u.ndim == 1:  # one state: the same call, without the broadcasting
        out1 = np.empty(n)
        fn(x, u, *args, out1)
        return out1
    batch = np.broadcast_shapes(x.shape[:-1], u.shape[:-1])
    out = np.empty((*batch, n))
    x, u = np.broadcast_to(x, (*batch, x.shape[-1])), np.broadcast_to(u, (*batch, u.shape[-1]))
    fn(x.T, u.T, *args, out.T)
    return out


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

    def rates(self, x: FloatArray, u: FloatArray, out: FloatArray) -> None:
        """f in the kernels' layout (x, u and out transposed: state first), written into out."""
        out[...] = np.asarray(self.f(x.T, u.T), dtype=np.float64).T

    def step(self, x: FloatArray, u: FloatArray, dt: float) -> FloatArray:
        """State after dt with u held: classical RK4 on ``substeps`` fine steps (``rk4``)."""
        return on_arrays(rk4(self.rates, self.substeps), x, u, self.n, dt)

    @property
    def step_kernel(self) -> StepKernel | None:
        """A numba kernel of ``step`` (same arithmetic), or None to use numpy."""
        return None

    #: True when a group acts on the states and leaves the dynamics invariant, with the inputs
    #: unchanged: f(g x, u) = dg f(x, u) (``to_frame`` / ``from_frame``; core/invariance.py)
    has_frame: bool = False

    def to_frame(self, x_ref: FloatArray, x: FloatArray) -> FloatArray:
        """States x (..., n) in the frame of x_ref (..., n), where x_ref is the identity."""
        raise NotImplementedError(f"system {self.name!r} offers no group action")

    def from_frame(self, x_ref: FloatArray, z: FloatArray) -> FloatArray:
        """States z (..., n) in the frame of x_ref mapped back (the inverse of ``to_frame``)."""
        raise NotImplementedError(f"system {self.name!r} offers no group action")


# --------------------------------------------------------------------------------------------
# Unicycle (SPEC §1): x' = v cos(theta), y' = v sin(theta), theta' = omega; U_1 = omega, U_2 = v.


def _sinc(z: float) -> float:
    """sin(z) / z, by its Taylor series near 0 (so that z = 0 is exact too)."""
    if abs(z) < 1e-4:
        z2 = z * z
        return 1.0 - z2 / 6.0 + z2 * z2 / 120.0
    return float(np.sin(z) / z)


#: _sinc as a numpy ufunc compiled by numba: called on floats in kernels, on arrays in numpy
sinc: Callable[[Any], Any] = numba.vectorize(["float64(float64)"], cache=True)(_sinc)  # type: ignore[no-untyped-call]


@numba.njit(cache=True)
def unicycle_step_kernel(x: FloatArray, u: FloatArray, dt: float, out: FloatArray) -> None:
    """Closed-form unicycle step under held (omega, v): an arc of radius v / omega; out may alias x.

    Compiled for one state; ``Unicycle.step`` runs ``.py_func`` on arrays (state first).
    """
    omega, v = u[0], u[1]
    half = 0.5 * omega * dt
    mid = x[2] + half
    dist = v * dt * sinc(half)
    px = x[0] + dist * np.cos(mid)
    py = x[1] + dist * np.sin(mid)
    out[2] = x[2] + omega * dt
    out[0] = px
    out[1] = py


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
        """Exact solution after dt with (omega, v) held: ``unicycle_step_kernel`` on arrays."""
        return on_arrays(unicycle_step_kernel.py_func, x, u, self.n, dt)

    @property
    def step_kernel(self) -> StepKernel:
        return unicycle_step_kernel

    has_frame = True

    def to_frame(self, x_ref: FloatArray, x: FloatArray) -> FloatArray:
        """SE(2): (R(-theta_ref)(p - p_ref), theta - theta_ref); the heading is not wrapped."""
        r, x = np.asarray(x_ref, dtype=np.float64), np.asarray(x, dtype=np.float64)
        c, s = np.cos(r[..., 2]), np.sin(r[..., 2])
        dx, dy = x[..., 0] - r[..., 0], x[..., 1] - r[..., 1]
        zx, zy, zth = c * dx + s * dy, c * dy - s * dx, x[..., 2] - r[..., 2]
        return np.stack(np.broadcast_arrays(zx, zy, zth), axis=-1)

    def from_frame(self, x_ref: FloatArray, z: FloatArray) -> FloatArray:
        """SE(2): (p_ref + R(theta_ref) p_z, theta_z + theta_ref)."""
        r, z = np.asarray(x_ref, dtype=np.float64), np.asarray(z, dtype=np.float64)
        c, s = np.cos(r[..., 2]), np.sin(r[..., 2])
        px = r[..., 0] + c * z[..., 0] - s * z[..., 1]
        py = r[..., 1] + s * z[..., 0] + c * z[..., 1]
        return np.stack(np.broadcast_arrays(px, py, z[..., 2] + r[..., 2]), axis=-1)


# --------------------------------------------------------------------------------------------
# Chain3: a nonlinear three-input example with three distinct delays (see docs/systems.md).
#   x1' = u1,  x2' = u2 + x1 x3,  x3' = u3 + sin(x1) x2


@numba.njit(cache=True)
def chain3_rates(x: FloatArray, u: FloatArray, out: FloatArray) -> None:
    """Chain3's vector field (compiled for one state; ``.py_func`` on arrays, state first)."""
    out[0] = u[0]
    out[1] = u[1] + x[0] * x[2]
    out[2] = u[2] + np.sin(x[0]) * x[1]


#: rk4 of the compiled chain3_rates, compiled (a closure: called by the cached kernel below)
_chain3_rk4 = numba.njit()(rk4(chain3_rates, 10))


@numba.njit(cache=True)
def chain3_step_kernel(x: FloatArray, u: FloatArray, dt: float, out: FloatArray) -> None:
    """rk4 of chain3_rates on 10 substeps (Chain3.step's arithmetic); out may alias x."""
    _chain3_rk4(x, u, dt, out)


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
        return on_arrays(chain3_rates.py_func, x, u, self.n)

    def rates(self, x: FloatArray, u: FloatArray, out: FloatArray) -> None:
        chain3_rates.py_func(x, u, out)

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
