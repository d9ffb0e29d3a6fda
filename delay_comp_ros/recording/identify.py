"""Input delays identified from a recording: the commands against the odometry (no rclpy).

Each input i is modelled as its command, delayed by a dead time D_i and optionally passed
through a first-order lag of time constant tau_i, as the plant applies it (SPEC §6: the command
stamped s acts from s + D_i, held). The measured input is the odometry's twist where it is
filled (the input applied on the command step before the stamp), else the pose: the yaw rate
and the forward speed from consecutive poses (the input averaged over the interval between
them). For every candidate dead time on the command grid the model's prediction of the measured
samples is computed exactly from the cumulative integral of the held commands, and the cost is
the residual sum of squares over the total (1 - R^2); the minimum is refined off the grid.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from delay_comp_ros.conventions import CMD_FIELDS
from delay_comp_ros.core.types import FloatArray
from delay_comp_ros.recording.identify_cost import DelayCost
from delay_comp_ros.recording.identify_report import Identification, InputEstimate
from delay_comp_ros.recording.identify_search import golden, segment_counts
from delay_comp_ros.recording.identify_signals import (
    POSE_INPUTS,
    Signals,
    input_names,
    signals_from_run,
)
from delay_comp_ros.recording.run import Run

#: longest dead time searched by default, s
MAX_DELAY = 2.0
#: longest lag time constant searched, s
MAX_LAG = 1.0
#: measured samples used at most (evenly decimated above it)
MAX_SAMPLES = 4000
#: a fit below this R^2 is reported as 'the odometry does not follow the commands'
MIN_FIT = 0.5


def _constant(v: FloatArray) -> bool:
    v = v[np.isfinite(v)]
    return v.size < 2 or float(np.ptp(v)) <= 1e-9 * max(1.0, float(np.max(np.abs(v))))


def _excitation(sig: Signals, i: int, name: str) -> str | None:
    """Why input i cannot be identified from this recording, or None."""
    if sig.u.shape[0] < 2 or sig.end.size < 3:
        return "too few commands or odometry samples to identify a delay"
    if sig.source[i] == "pose" and i >= POSE_INPUTS:
        return (
            f"{CMD_FIELDS[i][0]}.{CMD_FIELDS[i][1]} cannot be measured from the pose; record "
            "an odometry whose twist is filled"
        )
    u = sig.u[:, i]
    if _constant(u):
        return f"the commands are constant ({float(u[0]):.6g} throughout); nothing to time"
    y = sig.y[:, i]
    y = y[np.isfinite(y)]
    if y.size < 3 or float(np.std(y)) <= 1e-6:
        return f"the robot never moved in {name} (its odometry {sig.source[i]} stays constant)"
    return None


def samples(sig: Signals, i: int, max_samples: int = MAX_SAMPLES) -> NDArray[np.bool_]:
    """The measurements of input i used: the finite ones, evenly decimated to max_samples."""
    finite = np.isfinite(sig.y[:, i])
    idx = np.nonzero(finite)[0]
    stride = max(1, math.ceil(idx.size / max_samples))
    keep = np.zeros(finite.size, dtype=bool)
    keep[idx[::stride]] = True
    return keep


def identify_input(
    sig: Signals,
    i: int,
    name: str,
    *,
    max_delay: float = MAX_DELAY,
    lag: bool = False,
    max_samples: int = MAX_SAMPLES,
    min_fit: float = MIN_FIT,
    seed: int = 0,
) -> InputEstimate:
    """Dead time (and lag) of input i: grid search, refinement, bootstrap over segments."""
    est = InputEstimate(i, name, sig.source[i])
    est.reason = _excitation(sig, i, name)
    if est.reason:
        return est
    model = DelayCost(sig, i, samples(sig, i, max_samples))
    h = sig.h
    length = float(sig.end[-1] - sig.t0)
    k_max = max(1, int(min(max_delay, 0.5 * length) / h + 1e-9))
    grid: FloatArray = h * np.arange(k_max + 1, dtype=np.float64)
    cost = model.cost(grid)
    tau = 0.0
    if lag:
        tau, cost = _fit_lag(model, grid, cost, h)
    k = int(np.argmin(cost))
    est.delays, est.cost = grid, cost
    est.steps, est.delay, est.lag = k, float(grid[k]), tau
    est.at_limit = k == k_max
    one = np.zeros(1)

    def at(d: float) -> float:
        one[0] = d
        return float(model.cost(one)[0])

    lo, hi = max(0.0, grid[k] - h), min(grid[-1], grid[k] + h)
    fine = golden(at, lo, hi, 1e-4 * h)
    est.delay_fine = float(fine) if at(fine) < cost[k] else est.delay
    est.fit = 1.0 - min(float(cost[k]), at(est.delay_fine))
    est.std, est.interval = _bootstrap(model, grid, seed)
    if est.fit < min_fit:
        est.reason = (
            f"the odometry does not follow the commands at any delay up to {grid[-1]:g} s "
            f"(best fit R^2 {est.fit:.2f}): too little excitation"
        )
    return est


def _fit_lag(
    model: DelayCost, grid: FloatArray, cost0: FloatArray, h: float
) -> tuple[float, FloatArray]:
    """Best lag time constant (and the cost curve at it): a log grid, then golden section.

    With a lag the dead time is shorter than the pure delay fitted without one, so only dead
    times up to that one (plus a step) are searched while the lag is fitted.
    """
    k0 = int(np.argmin(cost0))
    near = grid[: k0 + 2]

    def best(tau: float) -> float:
        model.prepare(tau)
        return float(model.cost(near).min())

    taus = np.concatenate([[0.0], np.geomspace(h, MAX_LAG, 24)])
    scores = np.array([best(float(t)) for t in taus])
    j = int(np.argmin(scores))
    tau = float(taus[j])
    if j > 0:
        lo, hi = math.log(float(taus[j - 1]) or h / 2), math.log(float(taus[min(j + 1, 24)]))
        tau = math.exp(golden(lambda s: best(math.exp(s)), lo, hi, 1e-3))
        if best(tau) > scores[j]:
            tau = float(taus[j])
    if tau <= h / 2 or best(tau) >= best(0.0):
        model.prepare(0.0)
        return 0.0, cost0
    tau = _refine_lag(model, grid, near, tau)
    model.prepare(tau)
    return tau, model.cost(grid)


def _refine_lag(model: DelayCost, grid: FloatArray, near: FloatArray, tau: float) -> float:
    """The lag at each dead time near the best (fixed, so the cost is smooth in the lag)."""
    model.prepare(tau)
    k = int(np.argmin(model.cost(near)))
    one = np.zeros(1)

    def at(log_tau: float, d: float) -> float:
        model.prepare(math.exp(log_tau))
        one[0] = d
        return float(model.cost(one)[0])

    found = []
    for j in range(max(0, k - 2), min(grid.size, k + 3)):
        d = float(grid[j])

        def at_d(v: float, d: float = d) -> float:
            return at(v, d)

        s = golden(at_d, math.log(tau / 2), math.log(tau * 2), 1e-4)
        found.append((at(s, d), math.exp(s)))
    return min(found)[1]


def _bootstrap(model: DelayCost, grid: FloatArray, seed: int) -> tuple[float, tuple[float, float]]:
    """Std and 95 % interval of the dead time over resampled contiguous segments."""
    parts, counts = segment_counts(model.y.size, seed)
    per_segment = model.sse(grid, parts)  # (S, K)
    best = grid[np.argmin(counts @ per_segment, axis=1)]
    lo, hi = np.percentile(best, [2.5, 97.5])
    return float(np.std(best)), (float(lo), float(hi))


def identify(
    run: Run,
    *,
    source: str = "auto",
    max_delay: float = MAX_DELAY,
    lag: bool = False,
    initial: Sequence[float] = (),
    max_samples: int = MAX_SAMPLES,
    min_fit: float = MIN_FIT,
    seed: int = 0,
    model: bool = False,
    progress: bool = False,
) -> Identification:
    """Every input's dead time (and lag) from a recorded run's commands and odometry; with
    ``model`` also its actuator model (gain, lag, limits; the lag is then always fitted)."""
    if source not in ("auto", "twist", "pose"):
        msg = f"source: {source!r} not accepted; give auto, twist or pose"
        raise ValueError(msg)
    sig = signals_from_run(run, source, initial)
    names = input_names(run)
    inputs = [
        identify_input(
            sig,
            i,
            names[i],
            max_delay=max_delay,
            lag=lag or model,
            max_samples=max_samples,
            min_fit=min_fit,
            seed=seed,
        )
        for i in range(run.m)
    ]
    result = Identification(run.path, sig.h, sig.cmd_times, int(sig.end.size), inputs)
    if model and not result.reasons:
        from delay_comp_ros.recording.identify_model import fit_models

        given = [
            (e.index, e.name, samples(sig, e.index, max_samples), (e.delay_fine, e.lag))
            for e in inputs
        ]
        result.models = fit_models(sig, given, seed, progress)
        if (run.system or "unicycle") == "unicycle" and run.odom.values.shape[1] == 3:
            from delay_comp_ros.recording.identify_icr import icr_offset

            result.offset = icr_offset(run.odom.t, run.odom.values, seed)
    return result
