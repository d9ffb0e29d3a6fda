"""Timing helpers of the benchmarks: sampled states and the time of one control step."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from delay_comp_ros.core.delays import CommandHistory
from delay_comp_ros.core.predictors import Predictor
from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import build, simulate


def sample_states(scenario: Scenario, count: int) -> list[tuple[int, np.ndarray, CommandHistory]]:
    """States and command histories taken along a closed-loop run (where predictors are used)."""
    result = simulate(scenario)
    _, _, delays, _ = build(scenario)
    ks = np.linspace(delays.max_steps, result.u.shape[0] - 1, count).astype(int)
    samples = []
    for k in ks:
        hist = CommandHistory(delays, result.u[k - delays.max_steps : k])
        hist.next_step = int(k)
        samples.append((int(k), result.x[k], hist))
    return samples


def consecutive_states(result: Any, delays: Any, count: int) -> list[Any]:
    """The states of ``count`` consecutive steps of a run with one growing command history
    (what a predictor that keeps state, such as an actuator track, meets in a loop)."""
    first = delays.max_steps
    hist = CommandHistory(delays, result.u[:first], capacity=count + 8)
    hist.next_step = first
    out = []
    for k in range(first, min(first + count, result.u.shape[0])):
        out.append((k, result.x[k], hist))
        hist = _advanced(hist, k, result.u[k])
    return out


def _advanced(hist: CommandHistory, k: int, u: np.ndarray) -> CommandHistory:
    """A copy of the history with step k's command recorded."""
    nxt = CommandHistory(hist.delays, hist.window(k).copy(), capacity=4)
    nxt.next_step = k
    nxt.record(k, u)
    return nxt


def time_predictor(predictor: Predictor, samples: list[Any]) -> tuple[float, np.ndarray, float]:
    """Median ms per control step, the predictions, and mean iterations."""
    predictor.warmup()
    times, preds, iters = [], [], []
    for k, x, hist in samples:
        start = time.perf_counter()
        _, prediction = predictor.control(x, k, hist)
        times.append(time.perf_counter() - start)
        preds.append(prediction.P)
        iters.append(prediction.iterations)
    return 1e3 * float(np.median(times)), np.array(preds), float(np.mean(iters))
