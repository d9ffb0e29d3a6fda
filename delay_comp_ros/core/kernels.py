"""Compiled (numba) cascades: the exact predictor, its commands and batched closed loops.

The system's one-step map and the controller's kappa are passed as numba functions, so any
system that supplies numba kernels gets the compiled path. (numba cannot cache functions that take
other jitted functions, so each process compiles them once, about 3 s.)
"""

from __future__ import annotations

from collections.abc import Callable
from functools import cache
from typing import Any

import numba
import numpy as np
from numba import prange

#: how undecided inputs 1..i-1 are filled on window i: along the prediction, or by zero
FUTURE_KAPPA = 0
FUTURE_ZERO = 1


@numba.njit
def cascade(
    x0: Any,
    t0: float,
    hist: Any,
    steps: Any,
    dt: float,
    mode: int,
    p_out: Any,
    traj: Any,
    want_traj: bool,
    step_fn: Any,
    kappa_fn: Any,
) -> None:
    """P_i for i = 1..m from x0 at t0; hist[L + j - d_l] is input l on prediction step j."""
    m = steps.size
    length = hist.shape[0]
    x = x0.copy()
    u = np.empty(m)
    kap = np.zeros(m)
    if want_traj:
        traj[0] = x
    start = 0
    for i in range(m):
        for j in range(start, steps[i]):
            if i > 0 and mode == FUTURE_KAPPA:
                kappa_fn(x, t0 + j * dt, kap)
            for ll in range(m):
                if ll < i:
                    u[ll] = kap[ll]
                else:
                    u[ll] = hist[length + j - steps[ll], ll]
            step_fn(x, u, dt, x)
            if want_traj:
                traj[j + 1] = x
        p_out[i] = x
        start = steps[i]


@numba.njit
def commands(p: Any, t0: float, delays_s: Any, u_out: Any, kappa_fn: Any) -> None:
    """u_i = kappa_i(P_i, t0 + D_i)."""
    m = delays_s.size
    kap = np.empty(m)
    for i in range(m):
        kappa_fn(p[i], t0 + delays_s[i], kap)
        u_out[i] = kap[i]


@numba.njit
def control_step(
    x0: Any,
    t0: float,
    hist: Any,
    steps: Any,
    delays_s: Any,
    dt: float,
    mode: int,
    p_out: Any,
    u_out: Any,
    step_fn: Any,
    kappa_fn: Any,
) -> None:
    """One whole control step: the cascade, then the commands."""
    dummy = np.empty((1, x0.size))
    cascade(x0, t0, hist, steps, dt, mode, p_out, dummy, False, step_fn, kappa_fn)
    commands(p_out, t0, delays_s, u_out, kappa_fn)


@numba.njit(parallel=True)
def closed_loop(
    x0: Any,
    u_init: Any,
    noise: Any,
    steps: Any,
    delays_s: Any,
    plant_steps: Any,
    dt: float,
    mode: int,
    xs: Any,
    us: Any,
    applied: Any,
    ps: Any,
    step_fn: Any,
    kappa_fn: Any,
) -> None:
    """B closed loops of N steps under the compiled predictor.

    x0 (B, n); u_init (B, L, m) initial histories, L >= the longest delay of either the predictor
    (steps, delays_s) or the plant (plant_steps, which may differ: a delay mismatch);
    noise (B, N, n) state-derivative disturbance (zeros for none). Outputs: xs (B, N+1, n),
    us (B, N, m) commands computed, applied (B, N, m), ps (B, N, m, n) predictions.
    """
    n_traj, n_steps = noise.shape[0], noise.shape[1]
    length, m = u_init.shape[1], u_init.shape[2]
    lead = length - steps[m - 1]
    for b in prange(n_traj):
        hist = np.empty((length + n_steps, m))
        hist[:length] = u_init[b]
        x = x0[b].copy()
        xs[b, 0] = x
        ua = np.empty(m)
        dummy = np.empty((1, x.size))
        for k in range(n_steps):
            t = k * dt
            cascade(
                x,
                t,
                hist[k + lead : k + length],
                steps,
                dt,
                mode,
                ps[b, k],
                dummy,
                False,
                step_fn,
                kappa_fn,
            )
            commands(ps[b, k], t, delays_s, us[b, k], kappa_fn)
            hist[k + length] = us[b, k]
            for ll in range(m):
                ua[ll] = hist[k + length - plant_steps[ll], ll]
            applied[b, k] = ua
            step_fn(x, ua, dt, x)
            for j in range(x.size):
                x[j] += noise[b, k, j] * dt
            xs[b, k + 1] = x


class Kernels:
    """The compiled cascade bound to one system's step kernel and one controller's kappa kernel."""

    def __init__(self, step_fn: Callable[..., None], kappa_fn: Callable[..., None]) -> None:
        self.step_fn, self.kappa_fn = step_fn, kappa_fn

    def cascade(self, *args: Any) -> None:
        """See :func:`cascade`."""
        cascade(*args, self.step_fn, self.kappa_fn)

    def commands(self, *args: Any) -> None:
        """See :func:`commands`."""
        commands(*args, self.kappa_fn)

    def control_step(self, *args: Any) -> None:
        """See :func:`control_step`."""
        control_step(*args, self.step_fn, self.kappa_fn)

    def closed_loop(self, *args: Any) -> None:
        """See :func:`closed_loop`."""
        closed_loop(*args, self.step_fn, self.kappa_fn)  # type: ignore[call-arg]


@cache
def build(step_fn: Callable[..., None], kappa_fn: Callable[..., None]) -> Kernels:
    """The compiled kernels for one system/controller pair (compiled on first call)."""
    return Kernels(step_fn, kappa_fn)
