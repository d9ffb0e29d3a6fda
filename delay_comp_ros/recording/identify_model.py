"""One input's whole actuator model from a recording: dead time, gain, lag and, where the
commands were clipped, the rate limit and the saturation (core/actuators.py's order).

For a model (D, tau, max_rate, max_value) the commands pass the actuator's filter on their grid
(rate limit, saturation, lag; from rest), are delayed by D and measured as the dead-time fit
measures them (identify_cost.DelayCost); the gain is the least-squares factor of that
prediction (closed form), the cost 1 - R^2. The search starts at the dead time and lag of
identify.identify_input, scans each limit over the range the commands span, and ends with a
Nelder-Mead search over all of them. A limit the fitted model never reaches, or one whose
removal leaves the fit as good, is not excited: it is left out with a sentence saying what to
record. The intervals are a bootstrap over contiguous segments, linearised at the fit (one
Gauss-Newton step per draw).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

from delay_comp_ros.core.types import FloatArray
from delay_comp_ros.recording.identify_cost import DelayCost
from delay_comp_ros.recording.identify_search import golden, nelder_mead, segment_weights
from delay_comp_ros.recording.identify_signals import Signals

#: the units of the inputs the shipped systems name
UNITS = {"omega": "rad/s", "v": "m/s"}
#: ... and of their rates
RATE_UNITS = {"omega": "rad/s^2", "v": "m/s^2"}
#: candidate limits scanned per limit, from this fraction of the commands' range to all of it
SCAN, SCAN_FROM = 16, {"max_rate": 1.0 / 300.0, "max_value": 1.0 / 20.0}
#: a limit is kept when leaving it out raises the cost 1 - R^2 by this much (relative, absolute)
KEEP_RELATIVE, KEEP_ABSOLUTE = 0.05, 1e-7
#: the model's parameters in the order of the YAML entry
PARAMETERS = ("delay", "gain", "tau", "max_rate", "max_value")


@dataclass(frozen=True)
class Shape:
    """What shapes the unit-gain prediction: dead time, lag and limits (None: none)."""

    delay: float
    tau: float = 0.0
    max_rate: float | None = None
    max_value: float | None = None


def _limited_lag(
    u: FloatArray, a: float, limited: bool, step: float, limit: float, initial: float
) -> FloatArray:  # compiled by numba below
    out = np.empty(u.size)
    r = initial
    y = initial
    b = 1.0 - a
    for k in range(u.size):
        if limited:
            dv = u[k] - r
            if dv > step:
                dv = step
            elif dv < -step:
                dv = -step
            r = r + dv
            if r > limit:
                r = limit
            elif r < -limit:
                r = -limit
        else:
            r = u[k]
        y = a * y + b * r
        out[k] = y
    return out


_Kernel = Callable[[FloatArray, float, bool, float, float, float], FloatArray]
_compiled: _Kernel = numba.njit(cache=True)(_limited_lag)


def actuator_filter(u: FloatArray, shape: Shape, h: float, initial: float = 0.0) -> FloatArray:
    """Rate limit, saturation and lag of the held commands u (core Actuator.step, unit gain),
    from the state (initial, initial)."""
    a = math.exp(-h / shape.tau) if shape.tau > 0.0 else 0.0
    limited = shape.max_rate is not None or shape.max_value is not None
    if not limited and not a:
        return u
    step = shape.max_rate * h if shape.max_rate is not None else math.inf
    limit = shape.max_value if shape.max_value is not None else math.inf
    return _compiled(u, a, limited, step, limit, float(initial))


class ModelCost:
    """The cost 1 - R^2 of a Shape against one input's measurements, the gain profiled out."""

    def __init__(self, sig: Signals, i: int, keep: NDArray[np.bool_]) -> None:
        self.delay_cost = DelayCost(sig, i, keep)
        self.u = np.ascontiguousarray(sig.u[:, i], dtype=np.float64)
        self.h = sig.h
        self.initial = self.delay_cost.initial
        self.y = self.delay_cost.y
        self.sst = max(self.delay_cost.sst, 1e-300)
        self.evals = 0

    def predict(self, shape: Shape) -> FloatArray:
        """(J,) the unit-gain prediction of the measurements."""
        self.evals += 1
        self.delay_cost.use(actuator_filter(self.u, shape, self.h, self.initial))
        out: FloatArray = self.delay_cost.predict(np.array([max(shape.delay, 0.0)]))[:, 0]
        return out

    def cost(self, shape: Shape) -> tuple[float, float]:
        """(1 - R^2, gain) at the least-squares gain."""
        p = self.predict(shape)
        pp = float(p @ p)
        gain = float(self.y @ p) / pp if pp > 0 else 0.0
        residual = self.y - gain * p
        return float(residual @ residual) / self.sst, gain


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


def _vector(shape: Shape, free: tuple[str, ...]) -> FloatArray:
    """The search coordinates: the dead time, then the logs of the others."""
    return np.array([shape.delay] + [math.log(getattr(shape, key)) for key in free[1:]])


def _shape(x: FloatArray, free: tuple[str, ...], base: Shape) -> Shape:
    values = {"delay": float(x[0])} | {
        k: math.exp(float(v)) for k, v in zip(free[1:], x[1:], strict=True)
    }
    return replace(base, **values)


def _refine(model: ModelCost, shape: Shape) -> Shape:
    """Nelder-Mead over the dead time, the lag and the limits present."""
    free = ("delay", "tau") + tuple(
        k for k in ("max_rate", "max_value") if getattr(shape, k) is not None
    )
    shape = replace(shape, tau=max(shape.tau, model.h))
    x0 = _vector(shape, free)
    steps = np.array([2.0 * model.h] + [0.3] * (len(free) - 1))

    def f(x: FloatArray) -> float:
        return model.cost(_shape(x, free, shape))[0] if x[0] >= 0 else math.inf

    x, _ = nelder_mead(f, x0, steps, tol=1e-7, max_evals=200 * len(free))
    x, _ = nelder_mead(f, x, steps / 20.0, tol=1e-9, max_evals=150 * len(free))
    return _shape(x, free, shape)


def _with(shape: Shape, key: str, value: float | None) -> Shape:
    """The shape with one parameter changed (a limit None: off)."""
    changes: dict[str, Any] = {key: value}
    return replace(shape, **changes)


def _scan(model: ModelCost, shape: Shape, key: str, top: float) -> Shape:
    """The limit ``key`` that fits best with the lag refitted, None among the candidates."""
    best, best_cost = _with(shape, key, None), math.inf
    for value in [None, *np.geomspace(top * SCAN_FROM[key], top, SCAN).tolist()]:
        trial = _with(shape, key, value)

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


def _tidy(model: ModelCost, shape: Shape) -> Shape:
    """No lag where none fits better; the dead time on the command grid where it fits as well."""
    cost = model.cost(shape)[0]
    if model.cost(replace(shape, tau=0.0))[0] <= cost * (1 + 1e-6) + 1e-12:
        shape = replace(shape, tau=0.0)
        cost = model.cost(shape)[0]
    on_grid = replace(shape, delay=round(shape.delay / model.h) * model.h)
    if model.cost(on_grid)[0] <= cost + 1e-10:
        shape = on_grid
    return shape


def fit_model(
    sig: Signals,
    i: int,
    name: str,
    keep: NDArray[np.bool_],
    start: tuple[float, float],
    seed: int = 0,
) -> ModelEstimate:
    """Input i's model from the dead time and lag ``start`` (s) of the dead-time fit."""
    model = ModelCost(sig, i, keep)
    u = sig.u[:, i]
    h = sig.h
    top_value = float(np.max(np.abs(u)))
    top_rate = float(np.max(np.abs(np.diff(np.concatenate([[model.initial], u]))))) / h
    tops = {"max_rate": top_rate, "max_value": top_value}
    shape = Shape(start[0], start[1])
    for key in ("max_rate", "max_value", "max_rate"):
        shape = _scan(model, shape, key, tops[key])
    shape = _refine(model, shape)
    notes = []
    for key in ("max_rate", "max_value"):
        value = getattr(shape, key)
        with_it = model.cost(shape)[0]
        without = model.cost(_with(shape, key, None))[0]
        if value is None or without - with_it <= max(KEEP_RELATIVE * with_it, KEEP_ABSOLUTE):
            binding = value is not None and without != with_it
            notes.append(_not_excited(key, name, tops[key], h, value if binding else None))
            if value is not None:
                shape = _refine(model, _with(shape, key, None))
    shape = _tidy(model, shape)
    est = ModelEstimate(i, name, sig.source[i])
    cost, gain = model.cost(shape)
    est.fit = 1.0 - cost
    values = {"delay": shape.delay, "gain": gain, "tau": shape.tau}
    values |= {k: v for k in ("max_rate", "max_value") if (v := getattr(shape, k)) is not None}
    if shape.tau <= 0.0:
        values.pop("tau")
        notes.append(
            f"tau of {name}: no lag shows (the response follows the delayed commands within "
            f"one command period, {h:g} s); the model has none"
        )
    est.params = _bootstrap(model, shape, values, seed)
    est.notes, est.evals = notes, model.evals
    est.t, est.measured = model.delay_cost.end - sig.t0, model.y
    est.modelled, est.commands = gain * model.predict(shape), u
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
        up = model.predict(_with(shape, key, values[key] + step))
        down = model.predict(_with(shape, key, max(values[key] - step, 0.0)))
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
