"""Minimisers of identification: golden-section search on an interval, Nelder-Mead in a few
dimensions, and the bootstrap's segments."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from delay_comp_ros.core.types import FloatArray

#: bootstrap: contiguous segments and draws
SEGMENTS, DRAWS = 20, 200


def golden(f: Callable[[float], float], lo: float, hi: float, tol: float) -> float:
    """The minimiser of a unimodal f on [lo, hi] to within tol (golden-section search)."""
    g = (math.sqrt(5.0) - 1.0) / 2.0
    a, b = lo, hi
    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = f(c), f(d)
    while b - a > tol:
        if fc <= fd:
            b, d, fd = d, c, fc
            c = b - g * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, d, fd
            d = a + g * (b - a)
            fd = f(d)
    return c if fc <= fd else d


def nelder_mead(
    f: Callable[[FloatArray], float],
    x0: FloatArray,
    steps: FloatArray,
    tol: float = 1e-9,
    max_evals: int = 600,
) -> tuple[FloatArray, float]:
    """A local minimiser of f from x0 (initial simplex x0 + steps_j e_j) and its value."""
    n = x0.size
    simplex = np.vstack([x0, x0 + np.diag(steps)])
    values = np.array([f(p) for p in simplex])
    evals = n + 1
    while evals < max_evals:
        order = np.argsort(values)
        simplex, values = simplex[order], values[order]
        spread = float(np.max(np.abs(simplex[1:] - simplex[0]) / np.maximum(np.abs(steps), 1e-300)))
        if spread < tol or values[-1] - values[0] <= 1e-15 * max(abs(values[0]), 1e-300):
            break
        centre = simplex[:-1].mean(axis=0)
        worst = simplex[-1]
        reflected = centre + (centre - worst)
        fr = f(reflected)
        evals += 1
        if fr < values[0]:
            expanded = centre + 2.0 * (centre - worst)
            fe = f(expanded)
            evals += 1
            simplex[-1], values[-1] = (expanded, fe) if fe < fr else (reflected, fr)
        elif fr < values[-2]:
            simplex[-1], values[-1] = reflected, fr
        else:
            inside = fr >= values[-1]
            contracted = centre + (0.5 if not inside else -0.5) * (centre - worst)
            fc = f(contracted)
            evals += 1
            if fc < min(fr, values[-1]):
                simplex[-1], values[-1] = contracted, fc
            else:  # shrink towards the best
                simplex[1:] = simplex[0] + 0.5 * (simplex[1:] - simplex[0])
                values[1:] = [f(p) for p in simplex[1:]]
                evals += n
    best = int(np.argmin(values))
    return simplex[best].copy(), float(values[best])


def segment_counts(size: int, seed: int) -> tuple[list[NDArray[np.int64]], NDArray[np.int64]]:
    """Contiguous segments of ``size`` samples and (DRAWS, segments) counts of each in a draw."""
    parts = np.array_split(np.arange(size), min(SEGMENTS, size))
    rng = np.random.default_rng(seed)
    counts = rng.multinomial(len(parts), np.full(len(parts), 1.0 / len(parts)), size=DRAWS)
    return parts, counts


def segment_weights(size: int, seed: int) -> FloatArray:
    """(DRAWS, size) bootstrap weights: per draw, how often each sample's segment was drawn."""
    parts, counts = segment_counts(size, seed)
    weights = np.zeros((counts.shape[0], size))
    for j, part in enumerate(parts):
        weights[:, part] = counts[:, j : j + 1]
    return weights
