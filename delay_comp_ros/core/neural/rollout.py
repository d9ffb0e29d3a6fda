"""Batched closed loops under a neural predictor (one network call per step for all loops)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from delay_comp_ros.core.controllers import Controller
from delay_comp_ros.core.delays import Delays
from delay_comp_ros.core.simulate import disturbance
from delay_comp_ros.core.systems import System

FloatArray = NDArray[np.float64]


BatchPredict = Callable[[FloatArray, int, FloatArray], FloatArray]


DIVERGED_NORM = 50.0


def rollout_batch(
    system: System,
    controller: Controller,
    delays: Delays,
    x0: FloatArray,
    n_steps: int,
    predict: BatchPredict,
    noise: float = 0.0,
    seeds: NDArray[np.int64] | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """B closed loops with a batched predictor: xs (B, N+1, n), ps (B, N, m, n), us (B, N, m).

    predict(x (B, n), k, hist (B, d_m, m)) -> P (B, m, n); u_i = kappa_i(P_i, t_k + D_i); the
    plant applies u_{i, k - d_i} (zero initial history) and X += w_k dt. A trajectory whose
    state leaves |X| <= DIVERGED_NORM is frozen there (its later commands are zero), so one
    diverging loop cannot overflow the others.
    """
    b, n, m, length = x0.shape[0], system.n, delays.m, delays.max_steps
    seeds = np.arange(b) if seeds is None else seeds
    w = disturbance(b, n_steps, n, noise, seeds)
    hist = np.zeros((b, length + n_steps, m))
    xs = np.empty((b, n_steps + 1, n))
    ps = np.empty((b, n_steps, m, n))
    x = np.array(x0, dtype=np.float64)
    xs[:, 0] = x
    d = delays.seconds_array()
    steps = delays.steps_array()
    cols = np.arange(m)
    alive = np.ones(b, dtype=bool)
    for k in range(n_steps):
        p = predict(x, k, hist[:, k : k + length])
        ps[:, k] = p
        u = np.diagonal(controller(p, k * delays.dt + d), axis1=-2, axis2=-1)
        hist[:, k + length] = np.where(alive[:, None], u, 0.0)
        applied = hist[:, k + length - steps, cols]
        nxt = system.step(x, applied, delays.dt) + w[:, k] * delays.dt
        x = np.where(alive[:, None], nxt, x)
        alive &= np.isfinite(x).all(axis=1) & (np.linalg.norm(x, axis=1) <= DIVERGED_NORM)
        xs[:, k + 1] = x
    return xs, ps, hist[:, length:]
