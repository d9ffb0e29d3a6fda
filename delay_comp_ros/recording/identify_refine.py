"""The searches over one input's Shape: Nelder-Mead over the dead time, the lag and the
limits, a limit scanned over its range, the dead time's offset on the plant's pieces, and the
tidying of a fit (no lag, the grid, where they fit as well)."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

from delay_comp_ros.core.types import FloatArray
from delay_comp_ros.recording.identify_forward import ModelCost, Shape
from delay_comp_ros.recording.identify_search import golden, nelder_mead

#: candidate limits scanned per limit, from this fraction of the commands' range to all of it
SCAN, SCAN_FROM = 16, {"max_rate": 1.0 / 300.0, "max_value": 1.0 / 20.0}
#: on the plant's pieces: the dead times scanned (command periods around the grid model's), the
#: refinements started from the best minima among them, the refinement's first dead-time step
PIECE_SCAN, PIECE_STARTS, PIECE_STEP = np.arange(-2.0, 2.0 + 1e-9, 1.0 / 16.0), 2, 0.25


def _vector(shape: Shape, free: tuple[str, ...]) -> FloatArray:
    """The search coordinates: the dead time, then the logs of the others."""
    return np.array([shape.delay] + [math.log(getattr(shape, key)) for key in free[1:]])


def _shape(x: FloatArray, free: tuple[str, ...], base: Shape) -> Shape:
    values = {"delay": float(x[0])} | {
        k: math.exp(float(v)) for k, v in zip(free[1:], x[1:], strict=True)
    }
    return replace(base, **values)


def refine(model: ModelCost, shape: Shape, delay_step: float = 2.0, lag: bool = True) -> Shape:
    """Nelder-Mead over the dead time (first step ``delay_step`` command periods; 0: held),
    the lag (unless not ``lag``: none) and the limits present."""
    free = ("delay",) + (("tau",) if lag else ()) + present(shape)
    shape = replace(shape, tau=max(shape.tau, model.h) if lag else 0.0)
    x0 = _vector(shape, free)
    steps = np.array([delay_step * model.h] + [0.3] * (len(free) - 1))

    def f(x: FloatArray) -> float:
        return model.cost(_shape(x, free, shape))[0] if x[0] >= 0 else math.inf

    x, _ = nelder_mead(f, x0, steps, tol=1e-7, max_evals=200 * len(free))
    x, _ = nelder_mead(f, x, steps / 20.0, tol=1e-9, max_evals=150 * len(free))
    return _shape(x, free, shape)


def with_value(shape: Shape, key: str, value: float | None) -> Shape:
    """The shape with one parameter changed (a limit None: off)."""
    changes: dict[str, Any] = {key: value}
    return replace(shape, **changes)


def scan(model: ModelCost, shape: Shape, key: str, top: float) -> Shape:
    """The limit ``key`` that fits best with the lag refitted, None among the candidates."""
    best, best_cost = with_value(shape, key, None), math.inf
    for value in [None, *np.geomspace(top * SCAN_FROM[key], top, SCAN).tolist()]:
        trial = with_value(shape, key, value)

        def at(log_tau: float, trial: Shape = trial) -> float:
            return model.cost(replace(trial, tau=math.exp(log_tau)))[0]

        log_tau = golden(
            at,
            math.log(model.h / 4.0),
            math.log(max(shape.tau, model.h) * 4.0),
            0.05,
        )
        trial = replace(trial, tau=math.exp(log_tau))
        cost = model.cost(trial)[0]
        if cost < best_cost:
            best, best_cost = trial, cost
    return best


def present(shape: Shape) -> tuple[str, ...]:
    """The limits the shape has."""
    return tuple(k for k in ("max_rate", "max_value") if getattr(shape, k) is not None)


def on_pieces(model: ModelCost, shape: Shape) -> Shape:
    """The fit on the plant's pieces: the dead time scanned around the grid model's, every
    PIECE_SCAN of a command period, the others held (off the grid the cost has a minimum in
    each period, at the pieces' offset); then all refined from the best few and the start."""
    model.pieces = True
    delays = [shape.delay] + [d for d in (shape.delay + model.h * PIECE_SCAN).tolist() if d >= 0]
    costs = np.array([model.cost(replace(shape, delay=d))[0] for d in delays])
    scan = costs[1:]
    inner = (scan[1:-1] <= scan[:-2]) & (scan[1:-1] <= scan[2:])
    minima = [0, *(np.nonzero(inner)[0] + 1).tolist(), scan.size - 1]
    starts = [0] + [j + 1 for j in sorted(set(minima), key=lambda j: scan[j])[:PIECE_STARTS]]
    lag = shape.tau > 0.0
    found = [refine(model, replace(shape, delay=delays[j]), PIECE_STEP, lag) for j in starts]
    return min(found, key=lambda s: model.cost(s)[0])


def tidy(model: ModelCost, shape: Shape) -> Shape:
    """No lag where none fits better; the dead time on the command grid where it fits as well."""
    cost = model.cost(shape)[0]
    if model.cost(replace(shape, tau=0.0))[0] <= cost * (1 + 1e-6) + 1e-12:
        shape = replace(shape, tau=0.0)
        cost = model.cost(shape)[0]
    on_grid = replace(shape, delay=round(shape.delay / model.h) * model.h)
    if model.cost(on_grid)[0] <= cost + 1e-10:
        shape = on_grid
    return shape
