"""Re-prediction of a recorded run: the recorded odometry and commands fed through a predictor.

:func:`replay` feeds the recorded odometry and command history through a core predictor step by
step and compares its P_i with what happened (e_i) and with the predictions recorded live.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from delay_comp_ros.core.delays import CommandHistory, Delays
from delay_comp_ros.core.registry import make_controller, make_predictor, make_system
from delay_comp_ros.core.types import FloatArray
from delay_comp_ros.recording.plots import plot_errors
from delay_comp_ros.recording.prediction_errors import realised_errors, state_error
from delay_comp_ros.recording.run import Run, estimate_delays
from delay_comp_ros.recording.series import Series

#: the system a replay assumes when neither its caller nor the bag names one
DEFAULT_SYSTEM = "unicycle"


@dataclass
class ReplayResult:
    """P_i of the replayed predictor per odometry step, its e_i, and the live comparison."""

    predictor: str
    delays: Delays
    t: FloatArray  # (K,) step times of the odometry fed in
    P: FloatArray  # (K, m, n) replayed predictions
    errors: list[tuple[FloatArray, FloatArray]]  # replayed (t target, e_i)
    live_errors: list[tuple[FloatArray, FloatArray]]  # recorded P_i (t target, e_i)
    live_diff: list[float]  # max |P_i replayed - P_i recorded| per i (NaN: none recorded)
    compared: list[int]  # how many predictions were compared per i
    wall_s: float

    def figures(self) -> dict[str, Any]:
        def mx(e: list[tuple[FloatArray, FloatArray]]) -> list[float]:
            return [float(v.max()) if v.size else math.nan for _, v in e]

        def mean(e: list[tuple[FloatArray, FloatArray]]) -> list[float]:
            return [float(v.mean()) if v.size else math.nan for _, v in e]

        steps = int(self.t.size)
        return {
            "predictor": self.predictor,
            "delays_s": list(self.delays.seconds),
            "dt": self.delays.dt,
            "steps": steps,
            "max_prediction_error": mx(self.errors),
            "mean_prediction_error": mean(self.errors),
            "live_max_prediction_error": mx(self.live_errors),
            "live_mean_prediction_error": mean(self.live_errors),
            "max_abs_diff_to_live": self.live_diff,
            "compared_to_live": self.compared,
            "wall_s": self.wall_s,
            "ms_per_prediction": 1e3 * self.wall_s / steps if steps else math.nan,
        }


def _cmd_by_step(run: Run) -> dict[int, FloatArray]:
    """The command of each step: the first one aligned to it (a later one is a watchdog's)."""
    ok = np.isfinite(run.cmd.t)
    out: dict[int, FloatArray] = {}
    for k, u in zip(run.steps(run.cmd.t[ok]).tolist(), run.cmd.values[ok], strict=True):
        out.setdefault(k, u)
    return out


def _extra_cmds(run: Run) -> list[tuple[int, FloatArray]]:
    """(receive time, command) of the commands that belong to no step, in order."""
    bad = ~np.isfinite(run.cmd.t)
    return list(zip(run.cmd.log_ns[bad].tolist(), run.cmd.values[bad], strict=True))


def replay(
    run: Run,
    predictor: str,
    *,
    delays: Sequence[float] | None = None,
    system: str | None = None,
    controller: str | None = None,
    initial_history: Sequence[float] | None = None,
    **options: Any,
) -> ReplayResult:
    """Feed the recorded odometry X_k and the recorded commands through ``predictor``.

    At every recorded odometry step k (in order) P_k = predictor.predict(X_k, k, history), then
    the command recorded for step k enters the history (a step without a recorded command holds
    the previous one, as the plant does; a command sent between steps, such as a watchdog's
    zero, holds from the step after the last one recorded). ``system``: by default the one the
    bag records, else DEFAULT_SYSTEM.
    """
    import time

    sys_ = make_system(system or run.system or DEFAULT_SYSTEM)
    ctrl = make_controller(controller, sys_)
    d = Delays(tuple(delays) if delays is not None else estimate_delays(run), run.dt)
    pred = make_predictor(predictor, sys_, ctrl, d, **options)
    history = CommandHistory(d, initial=initial_history)
    cmds = _cmd_by_step(run)
    extras = _extra_cmds(run)
    ks = run.steps(run.odom.t)
    out = np.full((ks.size, d.m, sys_.n), np.nan)
    pred.warmup()
    start = time.perf_counter()
    for j, k in enumerate(ks.tolist()):
        if k < history.next_step:
            continue  # a repeated step: the live node rejects it too
        while extras and extras[0][0] < run.odom.log_ns[j]:
            if history.next_step < k:  # sent between steps: it holds from the next step on
                history.record(history.next_step, extras[0][1])
            extras.pop(0)
        out[j] = pred.predict(run.odom.values[j], k, history).P
        u = cmds.get(k)
        if u is not None:
            history.record(k, u)
    wall = time.perf_counter() - start
    targets = [run.odom.t + s for s in d.seconds]
    series = [Series(targets[i], out[:, i], run.odom.log_ns) for i in range(d.m)]
    diff, compared = _compare_live(run, series)
    return ReplayResult(
        predictor,
        d,
        run.odom.t,
        out,
        realised_errors(run, series),
        realised_errors(run),
        diff,
        compared,
        wall,
    )


def _compare_live(run: Run, series: Sequence[Series]) -> tuple[list[float], list[int]]:
    """max |P replayed - P recorded| per predictor, matched by the predicted step."""
    diffs, counts = [], []
    for i, s in enumerate(series):
        if i >= len(run.predictions) or not run.predictions[i].t.size:
            diffs.append(math.nan)
            counts.append(0)
            continue
        live = run.predictions[i]
        k_rep = run.steps(s.t)
        pos = np.clip(np.searchsorted(k_rep, run.steps(live.t)), 0, k_rep.size - 1)
        ok = (k_rep[pos] == run.steps(live.t)) & np.isfinite(s.values[pos]).all(axis=1)
        d = state_error(s.values[pos][ok], live.values[ok]) if ok.any() else np.zeros(0)
        diffs.append(float(d.max()) if d.size else math.nan)
        counts.append(int(ok.sum()))
    return diffs, counts


def plot_replay(run: Run, result: ReplayResult, path: Path) -> Path:
    """e_i of the replayed predictor beside the predictor that ran live."""
    extra = [
        (f"e_{i + 1} replayed ({result.predictor})", t, e) for i, (t, e) in enumerate(result.errors)
    ]
    return plot_errors(result.live_errors, path, extra)
