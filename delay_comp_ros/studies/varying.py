"""Delays that change while the robot drives: the oracle, its causal bound, the estimated delays,
the fixed ones.

Four methods on the kinematic plant behind a delay schedule (core/delay_schedule.py): the
oracle ``varying_exact`` (it knows the schedule), ``first_effect`` (the oracle told each change
only from the first sample after it first acts on the plant, core/varying_first_effect.py: the
best any causal estimator could do), ``estimated`` (the exact predictor following the online
estimate, core/retargeting.py: the commands in flight at the current estimate on its drift,
through the oracle's arrivals; ``estimated_sent``: each at the delays in use when it was sent,
``estimated_retarget``: every one at the delays in use now) and ``fixed`` (the exact
predictor at the nominal delays). Per schedule and method: when the estimate comes within
``EST_TOL`` of the truth to stay, when the realised e_2 = |P_2,k - X(t_k + D_2(t_k))| comes
back below ``ERR_TOL`` to stay (seconds after the new delays hold: the step, the ramp's end,
the walk's start), the RMS position error after the first lap and its ratios to the oracle's
and the bound's.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from delay_comp_ros.core.delay_estimator import DelayEstimate
from delay_comp_ros.core.delays import CommandHistory
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.predictors import Prediction
from delay_comp_ros.core.references import tracking_summary
from delay_comp_ros.core.retargeting import EstimatingPredictor, parse_options
from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import SimResult, build, simulate
from delay_comp_ros.core.types import FloatArray
from delay_comp_ros.core.varying_exact import VaryingExactPredictor
from delay_comp_ros.core.varying_first_effect import FirstEffectPredictor

METHODS = ("oracle", "first_effect", "estimated", "estimated_sent", "estimated_retarget", "fixed")
#: the estimating methods past ``estimated`` (the settings given) and their ``in_flight``
IN_FLIGHT = {"estimated_sent": "sent", "estimated_retarget": "retarget"}
#: the methods that run the oracle's predictor (with the whole schedule or its known part)
SCHEDULED = ("oracle", "first_effect")
#: the estimate is "in" within this of the truth (s); the realised e_2 "back" below this
EST_TOL, ERR_TOL = 0.005, 1e-3
PAPER_L2 = 2.046503
GOAL = (2.0, 1.0, 0.0)
#: s: the goal's step again, while the robot drives to it (it arrives at about 3.7 s)
EARLY_STEP = 1.5
#: per schedule: its YAML mapping, when its change starts and when its new value holds (the
#: walk: when it starts, both)
SCHEDULES: dict[str, tuple[dict[str, Any], float, float]] = {
    "step": (
        {
            "inputs": [
                {"nominal": 0.25, "changes": [{"kind": "step", "at": 15.0, "to": 0.35}]},
                {"nominal": 0.6, "changes": [{"kind": "step", "at": 15.0, "to": 0.45}]},
            ]
        },
        15.0,
        15.0,
    ),
    "ramp": (
        {
            "inputs": [
                {"nominal": 0.25},
                {"nominal": 0.6, "changes": [{"kind": "ramp", "start": 10, "end": 30, "to": 0.8}]},
            ]
        },
        10.0,
        30.0,
    ),
    "walk": (
        {
            "inputs": [
                {
                    "nominal": 0.25,
                    "changes": [
                        {"kind": "walk", "start": 5.0, "amplitude": 0.05, "period": 1.0,
                         "step": 0.005, "seed": 1}
                    ],
                },
                {
                    "nominal": 0.6,
                    "changes": [
                        {"kind": "walk", "start": 5.0, "amplitude": 0.05, "period": 1.0,
                         "step": 0.005, "seed": 2}
                    ],
                },
            ]
        },
        5.0,
        5.0,
    ),
}  # fmt: skip


class RecordingEstimator(EstimatingPredictor):
    """An EstimatingPredictor that keeps every step's estimate and the delays it used."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.trace: list[tuple[int, DelayEstimate, tuple[float, ...]]] = []

    def control(
        self, x: FloatArray, k: int, history: CommandHistory
    ) -> tuple[FloatArray, Prediction]:
        """The step, recorded."""
        out = super().control(x, k, history)
        self.trace.append((k, self.estimate, self.delays.seconds))
        return out


@dataclass
class Run:
    """One method on one schedule: figures and the series the plots draw."""

    schedule: str
    method: str
    figures: dict[str, Any]
    t: FloatArray  # control steps' times (N,)
    truth: FloatArray  # (N, m) D_i(t_k)
    estimate: FloatArray  # (N, m) the delays the method assumes (oracle: the truth)
    interval: FloatArray | None  # (N, m, 2) the estimator's interval (estimated only)
    errors: list[FloatArray] = field(default_factory=list)  # e_i,k per input


def settle_time(t: FloatArray, ok: NDArray[np.bool_], since: float) -> float | None:
    """Seconds after ``since`` from which ``ok`` holds to the end (None: not at the end)."""
    after = t >= since
    bad = np.flatnonzero(after & ~ok)
    if not ok.size or not ok[-1]:
        return None
    return float(max(t[bad[-1] + 1] if bad.size else since, since) - since)


def scenario(name: str, method: str, dt: float, duration: float) -> Scenario:
    """The figure-eight behind schedule ``name`` for ``method``."""
    mapping = SCHEDULES[name][0]
    predictor = "varying_exact" if method in SCHEDULED else "exact"
    return Scenario(
        reference="figure8", dt=dt, T=duration, delay_schedule=mapping, predictor=predictor
    )


def run_method(
    name: str,
    method: str,
    dt: float,
    duration: float,
    options: Any,
    goal: bool = False,
    at: float | None = None,
) -> tuple[SimResult, RecordingEstimator | FirstEffectPredictor | None, Scenario]:
    """One closed loop (``goal``: to GOAL in place of the figure-eight; ``at``: every change of
    the schedule at this time instead)."""
    scen = scenario(name, method, dt, duration)
    if goal:
        schedule = scen.delay_schedule
        if at is not None and schedule is not None:
            inputs = [
                {**i, "changes": [{**c, "at": at} for c in i.get("changes", [])]}
                for i in schedule["inputs"]
            ]
            schedule = {**schedule, "inputs": inputs}
        scen = Scenario(
            goal=GOAL,
            dt=dt,
            T=duration,
            delay_schedule=schedule,
            predictor=scen.predictor,
        )
    _, _, _, predictor = build(scen)
    recorder: RecordingEstimator | FirstEffectPredictor | None = None
    if method in IN_FLIGHT:
        options = {**(options if isinstance(options, dict) else {}), "in_flight": IN_FLIGHT[method]}
    estimator, policy = parse_options(options)
    if method.startswith("estimated"):
        recorder = RecordingEstimator(predictor, estimator, policy)
        predictor = recorder
    elif method == "first_effect":  # the delays the estimator considers, over the whole run
        assert isinstance(predictor, VaryingExactPredictor)
        steps = round(duration / dt) + predictor.length + 1
        recorder = predictor = FirstEffectPredictor(predictor, steps, estimator.max_delay)
    return simulate(scen, predictor=predictor), recorder, scen


def analyse(
    name: str,
    method: str,
    result: SimResult,
    recorder: RecordingEstimator | FirstEffectPredictor | None,
    scen: Scenario,
) -> Run:
    """The figures of one run."""
    schedule = scen.make_schedule()
    assert schedule is not None
    since, new = SCHEDULES[name][1], SCHEDULES[name][2]
    n = result.u.shape[0]
    t = np.arange(n, dtype=np.float64) * scen.dt
    truth = np.array([schedule.delays_at(k) for k in range(n)])
    interval = None
    if method == "oracle":
        assumed = truth.copy()
    elif recorder is None:
        assumed = np.tile(schedule.nominal, (n, 1))
    elif isinstance(recorder, FirstEffectPredictor):
        assumed = np.array([recorder.known(k).delays_at(k) for k in range(n)])
    else:
        assumed = np.array([e.delay for _, e, _ in recorder.trace])
        interval = np.stack(
            [np.array([e.lower for _, e, _ in recorder.trace]),
             np.array([e.upper for _, e, _ in recorder.trace])], axis=-1
        )  # fmt: skip
    errors = result.prediction_errors()
    e2 = np.asarray(errors[-1], dtype=np.float64)
    t_e = t[: e2.size]
    within = np.all(np.abs(assumed - truth) <= EST_TOL, axis=1)
    ref = scen.make_reference()
    assert ref is not None
    track = tracking_summary(ref, result.t, result.x)
    lap = t >= since  # the estimate's error from the change on
    if not lap.any() or not (t_e >= since).any():
        raise ConfigError(f"T: {scen.T!r} s not accepted; give a run past the change at {since} s")
    figures: dict[str, Any] = {
        "estimate_within_5ms_s": 0.0 if method == "oracle" else settle_time(t, within, new),
        "max_estimate_error_ms_after_change": float(np.abs(assumed - truth)[lap].max() * 1e3),
        "e2_below_1e-3_s": settle_time(t_e, e2 < ERR_TOL, new),
        "max_e2_after_change": float(e2[t_e >= since].max()),
        "rms_position_error_after_first_lap": track.get("rms_position_error_after_first_lap"),
        "dropped_commands": int(result.extra.get("dropped", 0)),
        "wall_s": result.wall_time,
    }
    if isinstance(recorder, RecordingEstimator):
        figures["retargets"] = recorder.policy.retargets
        figures["changes_flagged"] = recorder.estimate.changes.tolist()
    elif isinstance(recorder, FirstEffectPredictor):
        figures["known_from_s"] = [[r * scen.dt for r in steps] for steps in recorder.reveal]
    return Run(name, method, figures, t, truth, assumed, interval, errors)


def compare(
    names: tuple[str, ...],
    dt: float,
    duration: float,
    options: Any,
    progress: Callable[[str], None] | None = None,
) -> list[Run]:
    """Every method on every schedule; ``rms_ratio_to_oracle`` and ``_first_effect`` added."""
    runs = []
    for name in names:
        for method in METHODS:
            result, recorder, scen = run_method(name, method, dt, duration, options)
            runs.append(analyse(name, method, result, recorder, scen))
            if progress is not None:
                progress(f"{name} {method}")
        mine = {r.method: r for r in runs if r.schedule == name}
        for base_method in SCHEDULED:
            base = mine[base_method].figures["rms_position_error_after_first_lap"]
            for r in mine.values():
                rms = r.figures["rms_position_error_after_first_lap"]
                r.figures[f"rms_ratio_to_{base_method}"] = rms / base if base else None
    return runs


def paper_with_estimator(options: Any) -> dict[str, Any]:
    """The paper scenario (constant delays) with the estimator on: L2 against 2.046503."""
    scen = Scenario()
    _, _, _, inner = build(scen)
    estimator, policy = parse_options(options)
    predictor = EstimatingPredictor(inner, estimator, policy)
    start = time.perf_counter()
    result = simulate(scen, predictor=predictor)
    wall = time.perf_counter() - start
    l2 = float(result.summary()["l2"])
    return {
        "l2": l2,
        "l2_off": float(simulate(Scenario()).summary()["l2"]),
        "relative_to_2.046503": l2 / PAPER_L2 - 1.0,
        "retargets": predictor.policy.retargets,
        "estimate": predictor.estimate.delay.tolist(),
        "state": [predictor.estimate.reason(i) for i in range(2)],
        "wall_s": wall,
        "steps": result.u.shape[0],
    }


def goal_with_step(
    dt: float, duration: float, options: Any, at: float | None = None
) -> dict[str, dict[str, Any]]:
    """The goal GOAL behind the step schedule (``at``: the step at this time, e.g. while the
    robot drives, instead of 15 s): final errors per method."""
    out: dict[str, dict[str, Any]] = {}
    figures: dict[str, Any]
    for method in METHODS:
        result, recorder, scen = run_method("step", method, dt, duration, options, True, at)
        ref = scen.make_reference()
        assert ref is not None
        track = tracking_summary(ref, result.t, result.x)
        out[method] = figures = {
            "final_position_error_m": track["final_position_error"],
            "final_heading_error_deg": track["final_heading_error_deg"],
            "settled_s": track["settled_s"],
        }
        if isinstance(recorder, RecordingEstimator):
            figures["retargets"] = recorder.policy.retargets
            figures["estimate"] = recorder.estimate.delay.tolist()
            figures["state"] = [recorder.estimate.reason(i) for i in range(2)]
    return out
