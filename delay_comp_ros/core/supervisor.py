"""Supervision of a predictor (issue 6): hand control to a trusted fallback when it fails.

``SupervisedPredictor`` wraps a primary predictor (a neural one, typically) and a fallback (the
exact predictor) behind the Predictor interface. On every control step k it

1. measures the primary's realised errors e_i,k = |P_i,k-d_i - X_k| (SPEC §5) from its own past
   predictions (a ring buffer of P_i stored at the step they predict; off the dt grid carried
   from the time they predict to the next step through the history and the actuator model);
2. runs the primary (while the fallback is in charge too, "shadow", so that recovery is judged
   on what the primary would do; ``shadow=False`` skips it and the quiet period then runs from
   the switch);
3. checks, in this order: the primary raised; its predictions or commands are not finite; its
   commands (in flight from the next step on), inputs (X_k, P_i-1 as the start of window i, the
   in-flight commands window i uses) or outputs P_i leave the training region widened by
   ``range_margin``; the mean of e_i over the last ``window`` steps exceeds ``error_bound``.

A primary run in the measured state's frame (``frame_states``: ``<name>_frame``,
core/invariance.py) is checked on the states it sees, X_k and P_i in X_k's frame.

The training region of a delay-generic primary also holds its box of delays: a primary at
delays outside it is refused when the supervisor is built (ConfigError naming the box), as the
neural predictor itself refuses them.

A violation while the primary is in charge switches to the fallback at the same step k: the
commands returned for step k are already the fallback's (switch latency 0 steps). Control goes
back to the primary only on ``reset()`` or after ``quiet_period`` seconds of control time
without a violation (0 = only on reset). Each switch is recorded as a ``SupervisorEvent``.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from delay_comp_ros.core.actuator_track import ActuatorTrack
from delay_comp_ros.core.delays import CommandHistory, Delays
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.predictors import Prediction, Predictor
from delay_comp_ros.core.realised import Forward, RealisedErrors
from delay_comp_ros.core.safety import CommandLimits
from delay_comp_ros.core.timing import Carry
from delay_comp_ros.core.training_region import TrainingRegion, training_region
from delay_comp_ros.core.types import FloatArray

PRIMARY, FALLBACK = "primary", "fallback"
#: reasons of a switch to the fallback, then of a switch back
REASONS = ("exception", "nonfinite", "out_of_range", "error_bound")
BACK_REASONS = ("reset", "quiet_period")


@dataclass(frozen=True)
class SupervisorConfig:
    """Thresholds of the supervision (see the module docstring)."""

    error_bound: float = 0.05  # bound on the window mean of e_i (state units); inf = off
    window: int = 100  # steps in the error window
    quiet_period: float = 1.0  # s of control time without a violation before switching back
    range_margin: float = 0.1  # fraction of each training range's span added on both sides
    shadow: bool = True  # keep running the primary while the fallback is in charge

    def validate(self) -> SupervisorConfig:
        """Self, or ConfigError naming the first bad field."""
        checks = [
            (
                "error_bound",
                _is_num(self.error_bound) and self.error_bound > 0,
                "a positive number (inf = off)",
            ),
            (
                "window",
                isinstance(self.window, int)
                and not isinstance(self.window, bool)
                and 1 <= self.window <= 100_000,
                "an integer in [1, 100000]",
            ),
            (
                "quiet_period",
                _is_num(self.quiet_period)
                and math.isfinite(self.quiet_period)
                and self.quiet_period >= 0,
                "a number of seconds >= 0 (0 = only reset)",
            ),
            (
                "range_margin",
                _is_num(self.range_margin)
                and math.isfinite(self.range_margin)
                and self.range_margin >= 0,
                "a number >= 0 (fraction of each range's span)",
            ),
        ]
        for name, ok, accepted in checks:
            if not ok:
                raise ConfigError(
                    f"supervisor.{name}: {getattr(self, name)!r} not accepted; give {accepted}"
                )
        return self


def _is_num(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and not math.isnan(value)


@dataclass
class SupervisorEvent:
    """A switch: step, time (s), to whom (``fallback`` / ``primary``), why, and the values."""

    step: int
    t: float
    to: str
    reason: str
    detail: str
    values: dict[str, float] = field(default_factory=dict)

    def text(self) -> str:
        """One line for a log."""
        vals = ", ".join(f"{k}={v:.4g}" for k, v in self.values.items())
        return (
            f"supervisor: step {self.step} (t={self.t:.4f} s): switched to {self.to} "
            f"({self.reason}: {self.detail})" + (f" [{vals}]" if vals else "")
        )


@dataclass
class _Violation:
    reason: str
    detail: str
    values: dict[str, float]


class SupervisedPredictor(Predictor):
    """A primary predictor watched online, with a fallback that takes over on a violation."""

    name = "supervised"

    def __init__(
        self,
        primary: Predictor,
        fallback: Predictor,
        config: SupervisorConfig | None = None,
        region: TrainingRegion | None = None,
    ) -> None:
        super().__init__(primary.system, primary.controller, primary.delays)
        if fallback.delays.seconds != primary.delays.seconds or fallback.system.n != self.system.n:
            raise ConfigError(
                "supervisor: the fallback predictor must have the primary's system and delays"
            )
        self.primary, self.fallback = primary, fallback
        self.config = (config or SupervisorConfig()).validate()
        self.name = f"supervised({primary.name}->{fallback.name})"
        base = region if region is not None else training_region(primary)
        self.region = base.widened(self.config.range_margin) if base is not None else None
        if self.region is not None and (why := self.region.delays_outside(self.delays.seconds)):
            raise ConfigError(f"supervisor: {primary.name}: {why}; give delays inside it")
        m, n = self.system.m, self.system.n
        self._steps = self.delays.steps
        self.realised = RealisedErrors(self.delays, n)  # of the primary's predictions
        #: the robot's actuator model (the primary's, else the fallback's): off the dt grid a
        #: prediction is carried through it to the step it is measured at (``_forward``)
        self.actuators = getattr(primary, "actuators", None) or getattr(fallback, "actuators", None)
        self._track: ActuatorTrack | None = None
        self._carry: Carry | None = None  # the realised errors' carry off the grid
        w = self.config.window
        self._err = np.full((m, w), np.nan)
        self._err_k = np.full((m, w), -1, dtype=np.int64)
        self.active = PRIMARY
        self.switches = 0
        self.events: deque[SupervisorEvent] = deque(maxlen=1000)
        self._pending: list[SupervisorEvent] = []
        self._last_violation_k: int | None = None
        self._last_k: int | None = None
        self._reset_requested = False

    # -- public -------------------------------------------------------------------------------
    @property
    def errors(self) -> FloatArray:
        """e_i of the primary at the last step (NaN where none was measured)."""
        return self.realised.errors

    @property
    def using_fallback(self) -> bool:
        """True while the fallback is in charge."""
        return self.active == FALLBACK

    def reset(self) -> None:
        """Give control back to the primary on the next step (and forget the error window)."""
        self._reset_requested = True

    def limit_commands(self, limits: CommandLimits | None) -> None:
        """Both predictors learn the loop's command limiter."""
        self.primary.limit_commands(limits)
        self.fallback.limit_commands(limits)

    def pop_events(self) -> list[SupervisorEvent]:
        """The events since the previous call (for a node to publish)."""
        out, self._pending = self._pending, []
        return out

    def error_means(self, k: int) -> FloatArray:
        """Mean e_i over the steps k-W+1..k (NaN where none was measured)."""
        recent = (self._err_k > k - self.config.window) & (self._err_k <= k)
        values = np.where(recent & np.isfinite(self._err), self._err, 0.0)
        count = (recent & np.isfinite(self._err)).sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(count > 0, values.sum(axis=1) / np.maximum(count, 1), np.nan)

    def retarget(self, delays: Delays) -> None:
        """Primary and fallback at the new delays (inside the primary's region, else refused);
        the realised errors and their window start afresh, since they measure old predictions."""
        if self.region is not None and (why := self.region.delays_outside(delays.seconds)):
            raise ConfigError(f"supervisor: {self.primary.name}: {why}; give delays inside it")
        self.primary.retarget(delays)
        self.fallback.retarget(delays)
        super().retarget(delays)
        self._steps = self.delays.steps
        self.realised = RealisedErrors(self.delays, self.system.n)
        self._track = None
        self._carry = None
        self._err.fill(np.nan)
        self._err_k.fill(-1)

    def warmup(self) -> None:
        self.primary.warmup()
        self.fallback.warmup()

    def predict(
        self, x: FloatArray, k: int, history: CommandHistory, windows: bool = False
    ) -> Prediction:
        _, prediction = self.control(x, k, history)
        if windows:
            chosen = self.fallback if self.using_fallback else self.primary
            prediction = chosen.predict(x, k, history, windows=True)
        return prediction

    def control(
        self, x: FloatArray, k: int, history: CommandHistory
    ) -> tuple[FloatArray, Prediction]:
        """Supervise one control step; the commands come from whoever is in charge after it."""
        x = np.asarray(x, dtype=np.float64)
        if self._last_k is None or k > self._last_k:
            self._measure(x, k, history)
        self._last_k = k
        if self._reset_requested:
            self._reset_requested = False
            self._err_k.fill(-1)
            self._last_violation_k = None
            if self.using_fallback:
                self._switch(k, PRIMARY, _Violation("reset", "requested", {}))
        run_primary = not self.using_fallback or self.config.shadow
        result: tuple[FloatArray, Prediction] | None = None
        violation: _Violation | None = None
        if run_primary:
            result, violation = self._run_primary(x, k, history)
        if violation is not None:
            self._last_violation_k = k
            if not self.using_fallback:
                self._switch(k, FALLBACK, violation)
        elif self.using_fallback and self._quiet(k):
            self._switch(k, PRIMARY, _Violation("quiet_period", self._quiet_text(), {}))
        if not self.using_fallback and result is not None:
            return result
        return self.fallback.control(x, k, history)

    # -- checks -------------------------------------------------------------------------------
    def _run_primary(
        self, x: FloatArray, k: int, history: CommandHistory
    ) -> tuple[tuple[FloatArray, Prediction] | None, _Violation | None]:
        try:
            u, prediction = self.primary.control(x, k, history)
        except Exception as err:  # any failure of the primary is a fault to act on
            text = f"{type(err).__name__}: {str(err).splitlines()[0][:120] if str(err) else ''}"
            return None, _Violation("exception", text, {})
        p = np.asarray(prediction.P, dtype=np.float64)
        u = np.asarray(u, dtype=np.float64)
        self.realised.store(p, k)
        violation = (
            self._check_finite(p, u)
            or self._check_region(x, p, history.window(k), u)
            or self._check_errors(k)
        )
        return (u, prediction), violation

    def _check_finite(self, p: FloatArray, u: FloatArray) -> _Violation | None:
        if p.shape != (self.system.m, self.system.n):
            return _Violation("nonfinite", f"prediction of shape {p.shape}", {})
        for i in range(self.system.m):
            if not np.isfinite(p[i]).all():
                return _Violation("nonfinite", f"P_{i + 1} = {p[i].tolist()}", {})
        if not np.isfinite(u).all():
            return _Violation("nonfinite", f"command {u.tolist()}", {})
        return None

    def _check_region(
        self, x: FloatArray, p: FloatArray, hist: FloatArray, u: FloatArray
    ) -> _Violation | None:
        region = self.region
        if region is None:
            return None
        frame = getattr(self.primary, "frame_states", None)
        if frame is not None:  # a primary in the measured state's frame: check what it sees
            x, p = frame(x, p)
        names = self.system.state_names
        inputs = self.system.input_names
        d_m = self.delays.max_steps

        for i in range(self.system.m):
            lo = self._steps[i - 1] if i > 0 else 0
            hi = self._steps[i]
            q = x if i == 0 else p[i - 1]
            for label, value in (("input Q", q), ("output P", p[i])):
                j = region.states[i].first_outside(value)
                if j is not None:
                    box = region.states[i]
                    return _Violation(
                        "out_of_range",
                        f"P_{i + 1} {label} {names[j]} = {value[j]:.4g} outside "
                        f"[{box.lo[j]:.4g}, {box.hi[j]:.4g}]",
                        {names[j]: float(value[j])},
                    )
            for c, ll in enumerate(range(i, self.system.m)):
                rows = hist[d_m - self._steps[ll] + lo : d_m - self._steps[ll] + hi, ll]
                box = region.inputs[i]
                if rows.size and (rows.min() < box.lo[c] or rows.max() > box.hi[c]):
                    worst = rows.min() if rows.min() < box.lo[c] else rows.max()
                    return _Violation(
                        "out_of_range",
                        f"P_{i + 1} in-flight {inputs[ll]} = {worst:.4g} outside "
                        f"[{box.lo[c]:.4g}, {box.hi[c]:.4g}]",
                        {inputs[ll]: float(worst)},
                    )
        box = region.inputs[0]  # the command of this step is in flight from the next one on
        j = box.first_outside(u)
        if j is not None:
            return _Violation(
                "out_of_range",
                f"command {inputs[j]} = {u[j]:.4g} outside [{box.lo[j]:.4g}, {box.hi[j]:.4g}]",
                {inputs[j]: float(u[j])},
            )
        return None

    def _check_errors(self, k: int) -> _Violation | None:
        bound = self.config.error_bound
        if not math.isfinite(bound):
            return None
        means = self.error_means(k)
        for i, mean in enumerate(means):
            if math.isfinite(mean) and mean > bound:
                return _Violation(
                    "error_bound",
                    f"mean e_{i + 1} over {self.config.window} steps = {mean:.4g} > {bound:.4g}",
                    {f"e_{i + 1}_mean": float(mean), f"e_{i + 1}": float(self.realised.errors[i])},
                )
        return None

    # -- bookkeeping --------------------------------------------------------------------------
    def _measure(self, x: FloatArray, k: int, history: CommandHistory) -> None:
        w = self.config.window
        forward = None if self.delays.on_grid else self._forward(k, history)
        errors = self.realised.measure(x, k, forward)
        for i in range(self.system.m):
            if not math.isnan(errors[i]):
                self._err[i, k % w] = errors[i]
                self._err_k[i, k % w] = k

    def _forward(self, k: int, history: CommandHistory) -> Forward:
        """Off the dt grid: a prediction of X(j dt + rest) carried to t_k with the commands that
        acted in between (all in the loop's history by step k), as the loop measures its own."""
        if self.actuators is not None and self._track is None:
            self._track = ActuatorTrack(self.actuators, self.delays)
        self._carry = self._carry or Carry(self.system, self.delays, self.actuators)
        carried, track = self._carry, self._track

        def forward(p: FloatArray, j: int, rest: float) -> FloatArray:
            state = None if track is None else track.at(j, history)
            return carried(history, p, j, rest, k, state)

        return forward

    def _quiet_steps(self) -> int:
        return max(1, round(self.config.quiet_period / self.delays.dt))

    def _quiet(self, k: int) -> bool:
        if self.config.quiet_period <= 0:
            return False
        since = self._last_violation_k if self.config.shadow else self.events[-1].step
        return since is None or k - since >= self._quiet_steps()

    def _quiet_text(self) -> str:
        return f"no violation for {self.config.quiet_period:g} s"

    def _switch(self, k: int, to: str, why: _Violation) -> None:
        self.active = to
        self.switches += 1
        event = SupervisorEvent(k, k * self.delays.dt, to, why.reason, why.detail, why.values)
        self.events.append(event)
        self._pending.append(event)
