"""Batched closed loops under a neural predictor (one network call per step for all loops)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from delay_comp_ros.core.controllers import Controller
from delay_comp_ros.core.delays import Delays
from delay_comp_ros.core.simulate import disturbance
from delay_comp_ros.core.systems import System
from delay_comp_ros.core.types import DIVERGED_NORM as DIVERGED_NORM  # importers name it here too
from delay_comp_ros.core.types import FloatArray

if TYPE_CHECKING:
    from delay_comp_ros.core.neural.predictor import NeuralPredictor

BatchPredict = Callable[[FloatArray, int, FloatArray], FloatArray]


def rollout_batch(
    system: System,
    controller: Controller,
    delays: Delays | Sequence[Delays],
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
    diverging loop cannot overflow the others. ``delays`` may also be one Delays per loop (same
    dt and m): d_m is then the largest, and loop b's own inputs in flight are the last
    d_{m, b} rows of its hist (see :func:`mixed_delay_predict`).
    """
    per = [delays] * x0.shape[0] if isinstance(delays, Delays) else list(delays)
    b, n, m, length = x0.shape[0], system.n, per[0].m, max(q.max_steps for q in per)
    dt = per[0].dt
    if len(per) != b or any(q.m != m or q.dt != dt for q in per):
        raise ValueError("delays: give one Delays, or one per loop with the same m and dt")
    seeds = np.arange(b) if seeds is None else seeds
    w = disturbance(b, n_steps, n, noise, seeds)
    hist = np.zeros((b, length + n_steps, m))
    xs = np.empty((b, n_steps + 1, n))
    ps = np.empty((b, n_steps, m, n))
    x = np.array(x0, dtype=np.float64)
    xs[:, 0] = x
    rows: slice | NDArray[np.int64] = slice(None)
    if isinstance(delays, Delays):
        d, steps = delays.seconds_array(), delays.steps_array()
    else:
        d = np.array([q.seconds_array() for q in per])  # (B, m)
        steps = np.array([q.steps_array() for q in per])
        rows = np.arange(b)[:, None]
    cols = np.arange(m)
    alive = np.ones(b, dtype=bool)
    for k in range(n_steps):
        p = predict(x, k, hist[:, k : k + length])
        ps[:, k] = p
        u = np.diagonal(controller(p, k * dt + d), axis1=-2, axis2=-1)
        hist[:, k + length] = np.where(alive[:, None], u, 0.0)
        applied = hist[rows, k + length - steps, cols]
        nxt = system.step(x, applied, dt) + w[:, k] * dt
        x = np.where(alive[:, None], nxt, x)
        alive &= np.isfinite(x).all(axis=1) & (np.linalg.norm(x, axis=1) <= DIVERGED_NORM)
        xs[:, k + 1] = x
    return xs, ps, hist[:, length:]


def mixed_delay_predict(preds: Sequence[NeuralPredictor]) -> BatchPredict:
    """A BatchPredict for loops at their own delays: preds[b] (NeuralPredictors sharing one
    delay-generic cascade, each at loop b's delays) resamples loop b's inputs in flight (the
    last d_{m, b} rows of the padded history), and each P_i is one network call for all loops,
    every loop with its own window length phi."""
    import torch

    own = [p.delays.max_steps for p in preds]
    length, m, dt = max(own), preds[0].delays.m, preds[0].delays.dt
    phis = [torch.tensor([p.phi[i] for p in preds], dtype=torch.float32) for i in range(m)]
    fast = preds[0].fast

    def predict(x: FloatArray, k: int, hist: FloatArray) -> FloatArray:
        q = torch.from_numpy(np.asarray(x, dtype=np.float32).reshape(len(preds), -1))
        out = np.empty((len(preds), m, q.shape[1]))
        for i, net in enumerate(fast):
            f = np.concatenate(
                [
                    p.fields(i, k * dt, hist[j : j + 1, length - own[j] :])
                    for j, p in enumerate(preds)
                ]
            )
            q = net(q, torch.from_numpy(np.ascontiguousarray(f, dtype=np.float32)), phis[i], True)
            out[:, i] = q.numpy()
        return out

    return predict
