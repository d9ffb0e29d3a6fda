"""Training pairs from recorded runs: (measured state, command history) -> the state measured
D_i later, beside the robot model's prediction of it from the same commands (the base whose
error a learned correction learns; docs/learned.md)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from delay_comp_ros.core.actuators import ActuatorModel
from delay_comp_ros.core.correction_features import base_features, chained, frame_error
from delay_comp_ros.core.delays import Delays
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.model_rollout import applied_pieces, rollout
from delay_comp_ros.core.systems import System
from delay_comp_ros.core.types import FloatArray
from delay_comp_ros.recording.identify_signals import signals_from_run
from delay_comp_ros.recording.run import read_run


@dataclass
class RecordedPairs:
    """Per predictor P_i: features (S, F) and targets (S, n); ``run`` (S,): the recording of
    each sample, ``step`` (S,): its command step in that recording, ``names`` the recordings."""

    features: list[FloatArray]
    targets: list[FloatArray]
    run: NDArray[np.int64]
    names: list[str] = field(default_factory=list)
    step: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    @property
    def size(self) -> int:
        """Number of samples."""
        return int(self.run.size)


def _interpolate(t: FloatArray, x: FloatArray, at: FloatArray) -> FloatArray:
    """x (K, n) sampled at t (K,), linearly at times ``at`` (S,)."""
    return np.stack([np.interp(at, t, x[:, c]) for c in range(x.shape[1])], axis=1)


def run_pairs(
    path: Path | str,
    system: System,
    delays: Delays,
    actuators: ActuatorModel | None,
    base: str,
    every: int = 1,
    block: int = 1,
    motion_steps: int = 0,
) -> tuple[list[FloatArray], list[FloatArray], NDArray[np.int64]]:
    """The pairs of one recording at every ``every``-th odometry sample with a measured future
    (the commands before the recording's first taken as zero: the robot standing); ``base``
    'model' (the model's open-loop prediction from the recorded commands) or 'none' (the
    measured state itself); ``block``: history steps averaged per feature; ``motion_steps``: the
    measured motion over that many steps before each sample; last, each sample's command step."""
    run = read_run(path)
    with np.errstate(invalid="ignore", divide="ignore"):  # only the commands' grid is used
        sig = signals_from_run(run, source="pose")
    if not math.isclose(sig.h, delays.dt, rel_tol=1e-6):
        raise ConfigError(
            f"from-bags: {str(path)!r} has commands every {sig.h:g} s; the model's dt is "
            f"{delays.dt:g} s; give --dt {sig.h:g}"
        )
    t_od, x_od = run.odom.t, run.odom.values[:, : system.n]
    d_hist, horizon = delays.max_steps, max(delays.seconds)
    j = np.rint((t_od - sig.t0) / sig.h).astype(np.int64)
    ok = (j >= 0) & (t_od + horizon <= t_od[-1]) & (j < sig.u.shape[0])
    idx = np.nonzero(ok)[0][:: max(int(every), 1)]
    if idx.size == 0:
        none = np.zeros(0, dtype=np.int64)
        return [np.zeros((0, 0))] * delays.m, [np.zeros((0, system.n))] * delays.m, none
    js, xs = j[idx], x_od[idx]
    # before the first command the robot stood (the plants' initial history: zero commands)
    padded = np.concatenate([np.zeros((d_hist, sig.u.shape[1])), sig.u])
    hist = np.stack([padded[js + r] for r in range(d_hist)], axis=1)  # (S, d, m)
    pieces = applied_pieces(delays, sig.u, actuators) if base == "model" else None
    recent = (  # before the first sample: held (no motion), as the predictor holds it
        np.stack(
            [x_od[np.maximum(idx - motion_steps + r, 0)] for r in range(motion_steps + 1)], axis=1
        )
        if motion_steps
        else None
    )
    feats, targs = [], []
    last: tuple[FloatArray, FloatArray] | None = None  # P_{i-1}: measured, the base's
    for d in delays.seconds:
        measured = _interpolate(t_od, x_od, t_od[idx] + d)
        own = xs if pieces is None else rollout(system, pieces, xs, js, d)
        predicted = own if last is None or pieces is None else chained(system, *last, own)
        seen = predicted if pieces is not None else None
        feats.append(base_features(system, hist, xs, seen, block, recent))
        targs.append(frame_error(system, predicted, measured))
        last = (measured, own)
    return feats, targs, js


def recorded_pairs(
    paths: Sequence[Path | str],
    system: System,
    delays: Delays,
    actuators: ActuatorModel | None,
    base: str,
    every: int = 1,
    block: int = 1,
    motion_steps: int = 0,
) -> RecordedPairs:
    """The pairs of every recording in ``paths`` (bag folders), run by run."""
    feats: list[list[FloatArray]] = [[] for _ in range(delays.m)]
    targs: list[list[FloatArray]] = [[] for _ in range(delays.m)]
    runs, steps = [], []
    for r, path in enumerate(paths):
        f, g, js = run_pairs(path, system, delays, actuators, base, every, block, motion_steps)
        for i in range(delays.m):
            if f[i].shape[0]:
                feats[i].append(f[i])
                targs[i].append(g[i])
        runs.append(np.full(f[0].shape[0], r, dtype=np.int64))
        steps.append(js)
    if not any(len(f) for f in feats):
        raise ConfigError(
            f"from-bags: no sample in {len(paths)} recordings (each needs odometry and commands "
            f"over more than {2 * max(delays.seconds):g} s); record longer runs"
        )
    return RecordedPairs(
        [np.concatenate(f) for f in feats],
        [np.concatenate(g) for g in targs],
        np.concatenate(runs),
        [str(p) for p in paths],
        np.concatenate(steps),
    )
