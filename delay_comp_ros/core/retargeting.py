"""Live retargeting: a predictor that follows the estimated delays (core/delay_estimator.py).

``RetargetPolicy`` decides when the delays assumed move: only to good estimates, only when one
moved by more than ``min_change`` from the delays in use (a dead band: the hysteresis), by at
most ``max_rate`` s per s of run time (the delays slew, so the command moves by what the new
horizon changes in one step; the loop's command limiter bounds it as any other command), never
outside (0, ``max_delay``] or out of order; an estimate that drifts is followed by any move
(good or held on its drift) and landed on once its drift ends. ``EstimatingPredictor`` wraps any
predictor: on every control step it feeds the estimator from the state and the command history,
asks the policy, calls ``retarget`` and predicts from a history as long as the new delays need.
``in_flight`` says how the commands in flight act: ``current`` (the default), every stamp in
flight and every future one at the delays in use now moved along the estimate's drift;
``sent``, each at the delays in use when it was sent (the future ones on the drift:
core/varying_sent.py); both through the oracle's arrivals (core/varying_exact.py), and while
those delays are all one and none drifts, the inner predictor; or ``retarget``, the inner
predictor's way (every one at the delays in use now; the policy ignores the drift).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from delay_comp_ros.core.delay_estimator import (
    DelayEstimate,
    DelayEstimator,
    EstimatorConfig,
    unicycle_inputs,
)
from delay_comp_ros.core.delays import CommandHistory, Delays
from delay_comp_ros.core.drift_exact import LineKernel, line_arrivals, predict_on_line
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.positive_settings import WHERE, PositiveSettings
from delay_comp_ros.core.predictors import Prediction, Predictor
from delay_comp_ros.core.realised import Forward, RealisedErrors
from delay_comp_ros.core.safety import CommandLimits
from delay_comp_ros.core.timing import carry_from
from delay_comp_ros.core.types import FloatArray
from delay_comp_ros.core.varying import commands_before
from delay_comp_ros.core.varying_exact import VaryingExactPredictor
from delay_comp_ros.core.varying_sent import SentDelays

__all__ = ["EstimatingPredictor", "RetargetConfig", "RetargetPolicy", "estimating"]

#: a target within this of a multiple of dt is put on it (round-off of an exact fit, not rounding)
SNAP = 1e-7
#: inputs measured over one plant step from the states at its ends, per system
MEASURES: dict[str, Callable[[FloatArray, FloatArray, float], FloatArray]] = {
    "unicycle": unicycle_inputs,
}


@dataclass(frozen=True)
class RetargetConfig(PositiveSettings):
    """When the delays in use follow the estimate."""

    min_change: float = 0.001  # s: a smaller move of the estimate is not followed
    max_rate: float = 10.0  # s per s: how fast the delays in use may move
    in_flight: str = "current"  # the delays the commands in flight act at (CHOICES)

    CHOICES: ClassVar[dict[str, tuple[str, ...]]] = {"in_flight": ("retarget", "sent", "current")}


def parse_options(options: Any) -> tuple[EstimatorConfig, RetargetConfig]:
    """The settings of ``estimate_delays``: true (the defaults) or a mapping of them."""
    if options is True:
        options = {}
    if not isinstance(options, Mapping):
        raise ConfigError(
            f"{WHERE}: {options!r} not accepted; give true or a mapping of its settings"
        )
    accepted = (*EstimatorConfig.names(), *RetargetConfig.names())
    unknown = sorted(str(k) for k in options if k not in accepted)
    if unknown:
        raise ConfigError(
            f"{WHERE}: unknown key(s) {unknown} not accepted; accepted: {', '.join(accepted)}"
        )
    policy = {k: options[k] for k in RetargetConfig.names() if k in options}
    return EstimatorConfig.from_dict(options), RetargetConfig(**policy)


class RetargetPolicy:
    """The delays to switch to, or None (counts ``retargets`` and ``refused``)."""

    def __init__(self, config: RetargetConfig, dt: float, max_delay: float) -> None:
        self.config, self.dt, self.max_delay = config, float(dt), float(max_delay)
        self.retargets = 0
        self.refused = 0
        #: per input: when its estimate last drifted (s of run time, by the calls' dt)
        self.drifted: FloatArray | None = None
        self.clock = 0.0

    def decide(
        self,
        current: tuple[float, ...],
        estimate: DelayEstimate,
        drift: FloatArray | None = None,
    ) -> tuple[float, ...] | None:
        """The next delays: each input with a good estimate that moved by more than
        ``min_change`` steps towards it by at most ``max_rate`` dt; None if nothing moves.
        With ``drift`` (per input, 0: none): an input whose estimate drifts follows it, good or
        held, by any move, and for ``max_delay`` after its drift ends (no dead band: it lands
        on the estimate)."""
        now = np.asarray(current, dtype=np.float64)
        drifting = np.zeros(now.size, dtype=bool) if drift is None else np.asarray(drift) != 0
        self.clock += self.dt
        if self.drifted is None:
            self.drifted = np.full(now.size, -np.inf)
        self.drifted[drifting] = self.clock
        gap = np.where(estimate.good | drifting, estimate.delay - now, 0.0)
        landing = self.clock - self.drifted <= self.max_delay  # after a drift: no dead band
        follow = (np.abs(gap) > self.config.min_change) | (landing & (np.abs(gap) > SNAP))
        if not np.any(follow):
            return None
        most = self.config.max_rate * self.dt
        target = now + np.clip(np.where(follow, gap, 0.0), -most, most)
        target = np.clip(target, 0.0, self.max_delay)
        grid = np.round(target / self.dt) * self.dt
        target = np.where(np.abs(target - grid) <= SNAP, grid, target)
        if np.any(target <= 0) or np.any(np.diff(target) < 0):
            self.refused += 1  # an input would have no delay, or the order would change
            return None
        return tuple(float(d) for d in target)


class EstimatingPredictor(Predictor):
    """``inner`` at the delays the estimator finds; ``estimate`` is the latest estimate,
    ``policy`` counts the retargets. The loop keeps the history that ``max_delay`` needs
    (``history_keep``); its realised errors follow the delays in use (``realised_errors``)."""

    def __init__(
        self,
        inner: Predictor,
        estimator: EstimatorConfig | None = None,
        policy: RetargetConfig | None = None,
    ) -> None:
        super().__init__(inner.system, inner.controller, inner.delays)
        self.inner, self.name = inner, inner.name
        self.nominal = inner.delays
        measure = MEASURES.get(inner.system.name)
        if measure is None:
            raise ConfigError(
                f"{WHERE}: system {inner.system.name!r} not accepted; give one whose inputs "
                f"the states measure: {', '.join(MEASURES)}"
            )
        self.measure = measure
        config = estimator or EstimatorConfig()
        dt = inner.delays.dt
        if config.max_delay < inner.delays.seconds[-1]:
            raise ConfigError(
                f"{WHERE}.max_delay: {config.max_delay!r} s not accepted; give at least the "
                f"longest delay {inner.delays.seconds[-1]:g} s"
            )
        self.estimator = DelayEstimator(dt, inner.delays.seconds, config)
        self.policy = RetargetPolicy(policy or RetargetConfig(), dt, config.max_delay)
        self.bound = math.ceil(config.max_delay / dt - 1e-9) + 1
        self.history_keep = self.bound + 2 + int(getattr(inner, "history_keep", 0))
        self.sent: SentDelays | None = None
        self.scheduled: VaryingExactPredictor | None = None
        if self.policy.config.in_flight != "retarget":
            self.sent = SentDelays(inner.delays.seconds, dt, config.max_delay, self.bound + 3)
            known = self.sent.schedule(np.zeros(inner.delays.m))
            self.scheduled = VaryingExactPredictor(
                inner.system, inner.controller, inner.delays, known
            )
        self.line_kernel = LineKernel(inner.system, inner.controller)
        self.estimate = self.estimator.estimate
        self._last: tuple[int, FloatArray] | None = None
        self._seen: int | None = None  # the newest step whose command the estimator has

    def reset(self) -> None:
        """A new episode: the estimator's window starts over (its good estimates stay)."""
        self.inner.reset()
        self.estimator.reset()
        self._last, self._seen = None, None
        if self.sent is not None:
            self.sent.reset(self.delays.seconds)

    def warmup(self) -> None:
        """The inner predictor's warm-up and the compile of the prediction on a drift's line
        (the estimator is numpy only)."""
        self.inner.warmup()
        if self.sent is not None:
            cfg = self.estimator.config
            delays = self.inner.delays
            self.line_kernel.warmup(delays.seconds, delays.dt, cfg.max_delay)

    def limit_commands(self, limits: CommandLimits | None) -> None:
        """The loop's command limiter, told to the inner predictor."""
        self.inner.limit_commands(limits)

    def retarget(self, delays: Delays) -> None:
        """Assume ``delays`` from the next call on (the inner predictor too)."""
        self.inner.retarget(delays)
        super().retarget(self.inner.delays)

    def realised_errors(self, history: CommandHistory) -> FollowingRealisedErrors:
        """Realised errors at the delays in use when each prediction was made."""
        return FollowingRealisedErrors(self, history)

    def _view(self, k: int, history: CommandHistory) -> CommandHistory:
        """The history as the inner predictor's delays need it (steps k - d_m .. k - 1)."""
        d = self.inner.delays.max_steps
        if d == history.length:
            return history
        history.window(k)
        view = CommandHistory(self.inner.delays, history.span(k - d, k).copy(), capacity=1)
        view.next_step = k
        return view

    def observe(self, x: FloatArray, k: int, history: CommandHistory) -> DelayEstimate:
        """Feed the estimator the commands up to step k - 1 and the inputs measured over step
        k - 1 (from the state of the previous step, if it was k - 1)."""
        history.window(k)
        oldest = max(history.next_step - history.length - history.keep, -history.length)
        first = max(oldest, k - self.estimator.rows - self.estimator.lags)
        if self._seen is not None:
            first = max(first, self._seen + 1)
        if first < k:
            rows = history.span(first, k)
            for j in range(first, k):
                self.estimator.command(j, rows[j - first])
            self._seen = k - 1
        if self._last is not None and self._last[0] == k - 1 and self._seen == k - 1:
            self.estimator.measure(k - 1, self.measure(self._last[1], x, self.delays.dt))
        self._last = (k, np.array(x, dtype=np.float64))
        self.estimate = self.estimator.update(k)
        return self.estimate

    def predict(
        self, x: FloatArray, k: int, history: CommandHistory, windows: bool = False
    ) -> Prediction:
        """The inner prediction at the delays in use (``sent``: unless a command in flight
        was sent under other delays, or they drift)."""
        sent, scheduled = self.sent, self.scheduled
        if sent is None or scheduled is None:
            return self.inner.predict(x, k, self._view(k, history), windows)
        sent.record(k, self.delays.seconds)
        drift = self.drift()
        current = self.policy.config.in_flight == "current"
        if (current or sent.constant_since(k) > self.bound) and not drift.any():
            return self.inner.predict(x, k, self._view(k, history), windows)
        length = scheduled.length
        if current and k - length >= sent.first:  # every stamp in flight on the line
            first, last = k - length, k + length
            cfg = self.estimator.config
            line = line_arrivals(k, first, last, self.delays.seconds, drift, sent.dt, cfg.max_delay)
            window = commands_before(history, k, length)
            if self.line_kernel.usable(line):
                return Prediction(self.line_kernel.predict(x, k, window, line, sent.dt))
            return Prediction(
                predict_on_line(self.system, self.controller, x, k, window, line, sent.dt)
            )
        scheduled.schedule = sent.schedule(drift, k - self.bound - 1 if current else None)
        return scheduled.predict(x, k, history)

    def drift(self) -> FloatArray:
        """The estimate's drift per input, 0 where it moves a delay by less than
        ``min_change`` over ``max_delay``."""
        drift = self.estimator.drift
        drift[np.abs(drift) * self.estimator.config.max_delay < self.policy.config.min_change] = 0
        return drift

    def commands(self, p: FloatArray, k: int) -> FloatArray:
        """The inner commands at the delays in use."""
        return self.inner.commands(p, k)

    def control(
        self, x: FloatArray, k: int, history: CommandHistory
    ) -> tuple[FloatArray, Prediction]:
        """Observe, retarget if the policy says so, then the inner control step."""
        estimate = self.observe(x, k, history)
        drift = None if self.sent is None else self.drift()
        target = self.policy.decide(self.delays.seconds, estimate, drift)
        if target is not None:
            try:
                self.retarget(Delays(target, self.delays.dt))
                self.policy.retargets += 1
            except ConfigError:
                self.policy.refused += 1  # e.g. a predictor that takes the dt grid only
        if self.sent is None:
            return self.inner.control(x, k, self._view(k, history))
        prediction = self.predict(x, k, history)
        return self.commands(prediction.P, k), prediction


class FollowingRealisedErrors(RealisedErrors):
    """e_i,k = |P_i,j - X_k| for the P_i,j that predicted step k at the delays in use at step j
    (inside a step: carried to the next grid step with the commands those delays apply)."""

    def __init__(self, owner: EstimatingPredictor, history: CommandHistory) -> None:
        d = owner.nominal
        super().__init__(Delays((owner.bound * d.dt,) * d.m, d.dt), owner.system.n)
        self.owner, self.history = owner, history
        self._due: dict[int, list[tuple[int, FloatArray, float, Delays]]] = {}
        self._measured = -self.owner.bound  # steps before this are gone from ``_due``

    def store(self, p: FloatArray, k: int) -> None:
        """Keep P_i,k for the grid step at or after t_k + D_i (the delays in use)."""
        delays = self.owner.delays
        for i, (steps, offset) in enumerate(zip(delays.steps, delays.offsets, strict=True)):
            row = np.array(p[i] if p.shape[0] > i else np.full(p.shape[-1], np.nan))
            self._due.setdefault(k + steps, []).append((i, row, offset, delays))

    def measure(self, x: FloatArray, k: int, forward: Forward | None = None) -> FloatArray:
        """e_i,k at state x, step k (NaN where no prediction lands there)."""
        del forward
        self.errors[:] = math.nan
        for old in range(max(self._measured, k - 4 * self.owner.bound), k):
            self._due.pop(old, None)
        self._measured = k
        for i, p, offset, delays in self._due.pop(k, []):
            if offset:
                self.history.window(k)
                p = carry_from(self.owner.system, delays, self.history, p, k - 1, offset, k)
            e = float(np.linalg.norm(p - x))
            e = e if math.isfinite(e) else math.inf
            self.errors[i] = e if math.isnan(self.errors[i]) else max(self.errors[i], e)
            self.max[i] = max(self.max[i], e)
        return self.errors


def estimating(predictor: Predictor, options: Any) -> Predictor:
    """``predictor`` wrapped in an EstimatingPredictor with the settings of ``options``
    (true or a mapping); false or None: the predictor itself."""
    if options is None or options is False:
        return predictor
    estimator, policy = parse_options(options)
    return EstimatingPredictor(predictor, estimator, policy)
