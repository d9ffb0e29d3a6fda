"""Operator pairs of closed loops: the exact cascade re-run at the sampled steps (SPEC §4).

For each sampled step k of a loop, the exact cascade is re-run from the measured X_k and the
history of commands (the targets are the predictor operator's outputs, not the disturbed
future), and one sample per predictor P_i is made: Q, the in-flight inputs U_i..U_m on the model
grid (zero-order hold point samples, or cell averages with ``input_resampling = "average"``, see
``grids``), the time features along the window (i >= 2), phi, and P_i on the grid (linear
between dt points).
"""

from __future__ import annotations

import json
from dataclasses import asdict
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from delay_comp_ros.core import kernels
from delay_comp_ros.core.controllers import Controller
from delay_comp_ros.core.delays import Delays
from delay_comp_ros.core.neural import grids
from delay_comp_ros.core.systems import System
from delay_comp_ros.core.types import FloatArray

if TYPE_CHECKING:
    from delay_comp_ros.core.neural.dataset import DatasetConfig


def assemble(
    cfg: DatasetConfig,
    system: System,
    controller: Controller,
    delays: Delays,
    xs: FloatArray,
    us: FloatArray,
    traj: NDArray[np.int64],
    step: NDArray[np.int64],
    split_of_traj: NDArray[np.int8],
) -> list[dict[str, Any]]:
    """The samples of loops (xs, us) at (traj, step), one dict of arrays per predictor."""
    m, n, nx, n_s = system.m, system.n, cfg.nx, traj.size
    q = np.empty((m, n_s, n))
    f = np.zeros((m, n_s, nx, m), dtype=np.float32)
    p = np.empty((m, n_s, nx, n), dtype=np.float32)
    kern = kernels.build(system.step_kernel, controller.kappa_kernel)
    hist0 = np.zeros((delays.max_steps, m))
    avg_w, avg_span = _average_tables(delays.steps, nx)
    kern.pairs(  # compiled once per system/controller pair and cached on disk (kernels.py)
        xs,
        us,
        hist0,
        traj,
        step,
        delays.steps_array(),
        delays.dt,
        kernels.FUTURE_KAPPA,
        nx,
        q,
        f,
        p,
        cfg.input_resampling == "average",
        avg_w,
        avg_span,
        kernels.params_of(controller),
    )
    s = np.linspace(0.0, 1.0, nx)
    out = []
    for i in range(m):
        lo = delays.steps[i - 1] if i > 0 else 0
        phi = (delays.steps[i] - lo) * delays.dt
        t0 = (step + lo) * delays.dt
        fields = f[i, :, :, i:]
        if i > 0 and controller.n_time_features:
            tf = controller.time_features(t0[:, None] + s[None, :] * phi).astype(np.float32)
            fields = np.concatenate([fields, tf], axis=2)
        out.append(
            {
                "q": q[i],
                "fields": np.ascontiguousarray(fields),
                "phi": np.full(n_s, phi),
                "t0": t0,
                "target": p[i],
                "traj": traj,
                "step": step,
                "split": split_of_traj[traj],
                "config": json.dumps(
                    {**asdict(cfg), "predictor_index": i + 1, "window_steps": [lo, delays.steps[i]]}
                ),
            }
        )
    return out


def _average_tables(steps: tuple[int, ...], nx: int) -> tuple[FloatArray, NDArray[np.int64]]:
    """Cell-average weights of every window, padded to (m, nx, W), and each row's nonzero
    span (m, nx, 2) as [first, last + 1) step relative to the window start."""
    m = len(steps)
    mats = [grids.average_matrix(*grids.window_bounds(steps, i), nx) for i in range(m)]
    w = np.zeros((m, nx, max(a.shape[1] for a in mats)))
    span = np.zeros((m, nx, 2), dtype=np.int64)
    for i, a in enumerate(mats):
        w[i, :, : a.shape[1]] = a
        nz = a > 0
        span[i, :, 0] = nz.argmax(axis=1)
        span[i, :, 1] = a.shape[1] - nz[:, ::-1].argmax(axis=1)
    return w, span


def split_trajectories(
    n_traj: int, split: tuple[float, float, float], rng: np.random.Generator
) -> NDArray[np.int8]:
    """Split label per trajectory (train/val/test by whole trajectories, shuffled)."""
    n_val = int(round(split[1] * n_traj))
    n_test = int(round(split[2] * n_traj))
    labels = np.zeros(n_traj, dtype=np.int8)
    order = rng.permutation(n_traj)
    labels[order[n_traj - n_val - n_test : n_traj - n_test]] = 1
    labels[order[n_traj - n_test :]] = 2
    return labels
