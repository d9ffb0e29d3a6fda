"""The robot model driven by a known command sequence: what it applies on every piece of every
step (queue, then the actuator model), and its state a horizon after given steps (the open-loop
prediction from recorded commands, batched over the start steps)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from delay_comp_ros.core.actuators import ActuatorModel
from delay_comp_ros.core.delays import Delays
from delay_comp_ros.core.systems import System
from delay_comp_ros.core.types import FloatArray


@dataclass
class AppliedPieces:
    """applied[j, p]: the inputs acting on piece p of step j (lengths ``h[p]``, in order)."""

    applied: FloatArray  # (N, pieces, m)
    h: FloatArray  # (pieces,)
    dt: float


def applied_pieces(
    delays: Delays, commands: FloatArray, actuators: ActuatorModel | None = None
) -> AppliedPieces:
    """What acts on each piece of steps 0..N-1 for commands[j] sent at step j (the robot at
    rest before step 0: zero commands, actuators at rest)."""
    u = np.asarray(commands, dtype=np.float64)
    n_steps, m = u.shape
    pieces = delays.pieces()
    lags = np.array([p.lags for p in pieces], dtype=np.int64)  # (pieces, m)
    j = np.arange(n_steps)[:, None, None] - lags[None]  # (N, pieces, m): the command's step
    cols = np.broadcast_to(np.arange(m), j.shape)
    queued = np.where(j >= 0, u[np.clip(j, 0, None), cols], 0.0)
    h = np.array([p.h for p in pieces])
    if actuators is None or not actuators.active:
        return AppliedPieces(queued, h, delays.dt)
    state = actuators.rest()
    applied = np.empty_like(queued)
    for k in range(n_steps):
        for p, hp in enumerate(h):
            applied[k, p] = actuators.step(queued[k, p], state, float(hp))
    return AppliedPieces(applied, h, delays.dt)


def rollout(
    system: System,
    pieces: AppliedPieces,
    x: FloatArray,
    start: NDArray[np.int64],
    horizon: float,
) -> FloatArray:
    """States (S, n) ``horizon`` s after the start of steps ``start`` (S,), from states x (S, n),
    with what the model applies; a horizon inside a piece integrates its part."""
    x = np.array(x, dtype=np.float64)
    left = float(horizon)
    q = 0
    n_steps = pieces.applied.shape[0]
    while left > 1e-12:
        rows = np.minimum(start + q, n_steps - 1)
        for p, hp in enumerate(pieces.h):
            h = min(float(hp), left)
            if h <= 0.0:
                break
            with np.errstate(invalid="ignore"):  # sinc's vectorised loop at a zero turn
                x = np.asarray(system.step(x, pieces.applied[rows, p], h), dtype=np.float64)
            left -= h
        q += 1
    return x
