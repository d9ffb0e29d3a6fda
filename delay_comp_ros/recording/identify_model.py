"""One input's whole actuator model from a recording: dead time, gain, lag and, where the
commands were clipped, the rate limit and the saturation (core/actuators.py's order).

For a model (D, tau, max_rate, max_value) the commands pass the actuator's filter on their grid
(rate limit, saturation, lag; from rest), are delayed by D and measured as the dead-time fit
measures them (identify_cost.DelayCost); the gain is the least-squares factor of that
prediction (closed form), the cost 1 - R^2. The search starts at the dead time and lag of
identify.identify_input, scans each limit over the range the commands span, and ends with a
Nelder-Mead search over all of them. Then the kinematic plant's own forward model takes over
(identify_forward.PlantInput: where a dead time is off the command grid the plant cuts every
step where a command starts to act, and the actuator acts on each piece): the dead time's
offset is scanned and all refined, each input on the cuts of the others' dead times, in rounds
until none moves. A limit the fitted model never reaches, or one whose removal leaves the fit
as good, is not excited: it is left out with a sentence saying what to record. The intervals
are a bootstrap over contiguous segments, linearised at the fit (one Gauss-Newton step per
draw).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from delay_comp_ros.core.types import FloatArray
from delay_comp_ros.recording.identify_forward import ModelCost, Shape, off_grid
from delay_comp_ros.recording.identify_refine import (
    PIECE_STEP,
    on_pieces,
    present,
    refine,
    scan,
    tidy,
    with_value,
)
from delay_comp_ros.recording.identify_search import segment_weights
from delay_comp_ros.recording.identify_signals import Signals

#: the units of the inputs the shipped systems name
UNITS = {"omega": "rad/s", "v": "m/s"}
#: ... and of their rates
RATE_UNITS = {"omega": "rad/s^2", "v": "m/s^2"}
#: a limit is kept when leaving it out raises the cost 1 - R^2 by this much (relative, absolute)
KEEP_RELATIVE, KEEP_ABSOLUTE = 0.05, 1e-7
#: a 1 - R^2 below this is taken as this (the fit is exact but for the search's tolerance)
TINY = 1e-9
#: the dead times' offsets scanned this many times, on the cuts of the others' latest
PIECE_SCANS = 2
#: at most this many rounds refine each input on the cuts of the others' latest dead times
PIECE_ROUNDS = 8
#: the model's parameters in the order of the YAML entry
PARAMETERS = ("delay", "gain", "tau", "max_rate", "max_value")


@dataclass
class Parameter:
    """An identified value, its bootstrap standard deviation and 95 % interval."""

    value: float
    std: float = math.nan
    interval: tuple[float, float] = (math.nan, math.nan)

    def to_dict(self) -> dict[str, Any]:
        """Plain figures."""
        return {"value": self.value, "std": self.std, "interval_95": list(self.interval)}


@dataclass
class ModelEstimate:
    """One input's actuator model: parameters found, R^2, and what the recording did not show."""

    index: int
    name: str
    source: str
    fit: float = math.nan
    params: dict[str, Parameter] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    evals: int = 0
    t: FloatArray = field(default_factory=lambda: np.zeros(0))  # measurement times, s
    measured: FloatArray = field(default_factory=lambda: np.zeros(0))  # at t
    modelled: FloatArray = field(default_factory=lambda: np.zeros(0))  # the model's, at t
    commands: FloatArray = field(default_factory=lambda: np.zeros(0))  # held from h * k

    def entry(self) -> dict[str, Any]:
        """The input's entry of a robot-model file (the keys of ActuatorModel.from_dict)."""
        out: dict[str, Any] = {"name": self.name}
        for key in PARAMETERS[1:]:
            if key in self.params:
                out[key] = _round(self.params[key].value)
        return out

    def to_dict(self) -> dict[str, Any]:
        """Figures for the file's ``identified`` section and the JSON."""
        return {
            "source": self.source,
            "fit_r2": self.fit,
            **{key: p.to_dict() for key, p in self.params.items()},
            "not_identified": list(self.notes),
        }


def _round(value: float) -> float:
    """Six significant digits (what a recording identifies; the YAML stays readable)."""
    return float(f"{value:.6g}")


def _unexcited(
    model: ModelCost,
    shape: Shape,
    name: str,
    tops: dict[str, float],
    keys: tuple[str, ...],
    refit: bool = False,
) -> tuple[Shape, list[str]]:
    """The shape without the limits among ``keys`` that it lacks or that fit no better than
    none (without them as they are, or with ``refit`` refitted), refitted without them, and a
    sentence for each."""
    notes = []
    for key in keys:
        value = getattr(shape, key)
        with_it = model.cost(shape)[0]
        other = with_value(shape, key, None)
        if refit:
            other = refine(model, other, PIECE_STEP, shape.tau > 0.0)
        without = model.cost(other)[0]
        if value is None or without - with_it <= max(KEEP_RELATIVE * with_it, KEEP_ABSOLUTE):
            binding = value is not None and without != with_it
            notes.append(_not_excited(key, name, tops[key], model.h, value if binding else None))
            if value is not None:
                shape = other if refit else refine(model, other)
    return shape, notes


@dataclass
class _Fit:
    """One input's fit in progress: its cost, shape, the sentences and its commands' ranges."""

    model: ModelCost
    shape: Shape
    notes: list[str]
    tops: dict[str, float]
    name: str


def _coarse(sig: Signals, i: int, name: str, keep: NDArray[np.bool_], start: Any) -> _Fit:
    """The model on the command grid (the commands filtered, then delayed): limits scanned,
    all refined, the unexcited limits left out."""
    model = ModelCost(sig, i, keep)
    u = sig.u[:, i]
    top_value = float(np.max(np.abs(u)))
    top_rate = float(np.max(np.abs(np.diff(np.concatenate([[model.initial], u]))))) / sig.h
    tops = {"max_rate": top_rate, "max_value": top_value}
    shape = Shape(start[0], start[1])
    for key in ("max_rate", "max_value", "max_rate"):
        shape = scan(model, shape, key, tops[key])
    shape = refine(model, shape)
    shape, notes = _unexcited(model, shape, name, tops, ("max_rate", "max_value"))
    return _Fit(model, tidy(model, shape), notes, tops, name)


def fit_models(
    sig: Signals,
    inputs: list[tuple[int, str, NDArray[np.bool_], tuple[float, float]]],
    seed: int = 0,
    progress: bool = False,
) -> list[ModelEstimate]:
    """Each input's model, (index, name, samples, the dead time and lag of the dead-time fit)
    per input: on the command grid first, then on the plant's pieces, where the other inputs'
    dead times cut the steps too: the offsets scanned on the others' latest cuts (twice), the
    unexcited limits left out, rounds on the others' latest until none moves, and dead times
    held on the grid where that fits better (``_on_the_grid``)."""
    from tqdm import tqdm

    bar = tqdm(total=3 * len(inputs), desc="actuator models", unit="stage", disable=not progress)
    fits = []
    for i, name, keep, start in inputs:
        fits.append(_coarse(sig, i, name, keep, start))
        bar.update()
    coarse = [f.shape.delay for f in fits]
    for _ in range(PIECE_SCANS):
        latest = [f.shape.delay for f in fits]
        for j, fit in enumerate(fits):
            fit.model.pieces, fit.model.others = True, _others(latest, j)
            fit.shape = on_pieces(fit.model, fit.shape)
    for fit in fits:
        shape, more = _unexcited(fit.model, fit.shape, fit.name, fit.tops, present(fit.shape), True)
        fit.shape, fit.notes = tidy(fit.model, shape), fit.notes + more
        bar.update()
    _rounds(fits)
    if any(off_grid(f.shape.delay, sig.h) for f in fits):
        _on_the_grid(fits, coarse)
    _cut(fits)
    for fit in fits:
        fit.notes += _within_a_period(fit)
    bar.update(len(inputs))
    bar.close()
    return [_estimate(sig, i, f, seed) for (i, *_), f in zip(inputs, fits, strict=True)]


def _others(delays: list[float], j: int) -> tuple[float, ...]:
    """The dead times of the inputs other than j."""
    return tuple(delays[:j] + delays[j + 1 :])


def _cut(fits: list[_Fit]) -> list[float]:
    """Each input's steps cut at every other input's dead time; their 1 - R^2."""
    delays = [f.shape.delay for f in fits]
    for j, fit in enumerate(fits):
        fit.model.others = _others(delays, j)
    return [max(f.model.cost(f.shape)[0], TINY) for f in fits]


def _rounds(fits: list[_Fit]) -> None:
    """Each input refined on the cuts of the others' latest dead times, until none moves."""
    for _ in range(PIECE_ROUNDS):
        found = [f.shape.delay for f in fits]
        moved = False
        for j, fit in enumerate(fits):
            others = _others(found, j)
            if any(abs(a - b) > 1e-7 for a, b in zip(others, fit.model.others, strict=True)):
                fit.model.others, before = others, fit.shape.delay
                shape = refine(fit.model, fit.shape, PIECE_STEP / 4.0, fit.shape.tau > 0.0)
                fit.shape = tidy(fit.model, shape)
                moved = moved or abs(fit.shape.delay - before) > 1e-7
        if not moved:
            break


def _on_the_grid(fits: list[_Fit], coarse: list[float]) -> None:
    """Some dead times held on the multiple of the command period nearest the grid model's
    (no cuts; the rest refitted) where that fits all inputs better (the sum over the inputs of
    samples times log(1 - R^2), the Gaussian likelihood): each input's cuts move the others'
    fits, so noise in one dead time can hold the rounds away from the grid."""
    h = fits[0].model.h
    off = [j for j, f in enumerate(fits) if off_grid(f.shape.delay, h)]
    found = [f.shape for f in fits]
    sizes = np.array([f.model.y.size for f in fits], dtype=np.float64)

    def criterion(costs: list[float]) -> float:
        return float(sizes @ np.log(costs))

    costs = _cut(fits)
    if max(costs) <= TINY:  # no noise to explain
        return
    best, best_score = found, criterion(costs)
    for held in range(1, len(off) + 1):
        for subset in itertools.combinations(off, held):
            for j, (fit, shape) in enumerate(zip(fits, found, strict=True)):
                k = round(coarse[j] / h)
                fit.shape = replace(shape, delay=k * h) if j in subset and k > 0 else shape
            _cut(fits)
            for j, fit in enumerate(fits):
                step = 0.0 if j in subset else PIECE_STEP / 4.0
                fit.shape = refine(fit.model, fit.shape, step, fit.shape.tau > 0.0)
            score = criterion(_cut(fits))
            if score < best_score:
                best, best_score = [f.shape for f in fits], score
    for fit, shape in zip(fits, best, strict=True):
        fit.shape = shape


def _within_a_period(fit: _Fit) -> list[str]:
    """A sentence where the twist shows the dead time to a command period only (the cost the
    same half a period later): without a lag or a rate limit, what acts on a step's last piece
    is the same command for every dead time within a period."""
    model, shape, h = fit.model, fit.shape, fit.model.h
    if not model.twist:
        return []
    cost = model.cost(shape)[0]
    if abs(model.cost(replace(shape, delay=shape.delay + h / 2.0))[0] - cost) > 1e-9 * cost + 1e-15:
        return []
    return [
        f"delay of {fit.name}: known to a command period only from the twist (one sample "
        f"a period): any dead time from {shape.delay:.6g} to {shape.delay + h:.6g} s fits as "
        "well, as no lag or rate limit shows where within the period it lies; identify from "
        "the pose (--source pose)"
    ]


def _estimate(sig: Signals, i: int, fit: _Fit, seed: int) -> ModelEstimate:
    """The fit's figures: values, intervals, R^2 and what the model predicts."""
    model, shape, name, notes = fit.model, fit.shape, fit.name, fit.notes
    est = ModelEstimate(i, name, sig.source[i])
    cost, gain = model.cost(shape)
    est.fit = 1.0 - cost
    values = {"delay": shape.delay, "gain": gain, "tau": shape.tau}
    values |= {k: v for k in ("max_rate", "max_value") if (v := getattr(shape, k)) is not None}
    if shape.tau <= 0.0:
        values.pop("tau")
        notes.append(
            f"tau of {name}: no lag shows (the response follows the delayed commands within "
            f"one command period, {sig.h:g} s); the model has none"
        )
    est.params = _bootstrap(model, shape, values, seed)
    est.notes, est.evals = notes, model.evals
    est.t, est.measured = model.delay_cost.end - sig.t0, model.y
    est.modelled, est.commands = gain * model.predict(shape), sig.u[:, i]
    return est


def _not_excited(key: str, name: str, top: float, h: float, weak: float | None) -> str:
    """What the recording does not show of a limit, and what to record; ``weak``: a limit that
    clips some commands but fits no better than none."""
    unit = UNITS.get(name, "units")
    if weak is not None:
        what = "steps, larger and more of them" if key == "max_rate" else "more large commands"
        unit = RATE_UNITS.get(name, "units/s") if key == "max_rate" else unit
        return (
            f"{key} of {name}: not identified: a limit near {weak:.3g} {unit} fits no better "
            f"than none (within the noise of the measurements); record {what}, or a longer run"
        )
    if key == "max_rate":
        return (
            f"max_rate of {name}: not excited: the commands never changed faster than "
            f"{top:.3g} {RATE_UNITS.get(name, 'units/s')} and the robot followed; record steps "
            f"larger than {top * h:.3g} {unit} from one command to the next ({h:g} s apart)"
        )
    return (
        f"max_value of {name}: not excited: the commands never went beyond +/- {top:.3g} {unit} "
        f"and the robot followed; record commands larger than {top:.3g} {unit} (where safe)"
    )


def _bootstrap(
    model: ModelCost, shape: Shape, values: dict[str, float], seed: int
) -> dict[str, Parameter]:
    """Each parameter with the spread of one Gauss-Newton step per reweighted draw."""
    keys = list(values)
    gain = values["gain"]
    p = model.predict(shape)
    residual = model.y - gain * p
    columns = []
    for key in keys:
        if key == "gain":
            columns.append(p)
            continue
        step = 0.05 * model.h if key == "delay" else 1e-4 * values[key]
        up = model.predict(with_value(shape, key, values[key] + step))
        down = model.predict(with_value(shape, key, max(values[key] - step, 0.0)))
        columns.append(gain * (up - down) / (values[key] + step - max(values[key] - step, 0.0)))
    jac = np.stack(columns, axis=1)  # d(prediction)/d(parameter), (J, P)
    weights = segment_weights(model.y.size, seed)
    draws = np.empty((weights.shape[0], len(keys)))
    for b, w in enumerate(weights):
        jw = jac * w[:, None]
        try:
            draws[b] = np.linalg.lstsq(jw.T @ jac, jw.T @ residual, rcond=None)[0]
        except np.linalg.LinAlgError:
            draws[b] = np.nan
    out = {}
    for j, key in enumerate(keys):
        column = values[key] + draws[:, j]
        column = column[np.isfinite(column)]
        lo, hi = np.percentile(column, [2.5, 97.5]) if column.size else (math.nan, math.nan)
        out[key] = Parameter(values[key], float(np.std(column)), (float(lo), float(hi)))
    return out
