"""The one control-step function shared by the offline simulator and the ROS nodes."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from delay_comp_ros.core.actuator_track import ActuatorTrack
from delay_comp_ros.core.actuators import ActuatorModel
from delay_comp_ros.core.controllers import Controller
from delay_comp_ros.core.delays import CommandHistory, Delays
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.limiter import DriveLimits
from delay_comp_ros.core.predictors import Prediction, Predictor
from delay_comp_ros.core.realised import Forward, RealisedErrors
from delay_comp_ros.core.safety import CommandLimiter, CommandLimits
from delay_comp_ros.core.systems import System
from delay_comp_ros.core.timing import Carry, carry, carry_from, grid_step
from delay_comp_ros.core.types import FloatArray

__all__ = ["DelayLine", "DelayedPlant", "Prediction", "PredictorFeedback", "Step"]


@dataclass
class Step:
    """One control step: the command sent, the prediction behind it, what the safety did, and
    the realised errors e_i,k measured at the step's state (NaN before a prediction for k exists).
    Unpacks as ``u, prediction``."""

    u: FloatArray
    prediction: Prediction
    errors: FloatArray
    limited: bool = False
    nonfinite: bool = False
    resumed: bool = False
    x: FloatArray | None = None  # the state the prediction started from (X^(t_k) when carried)

    def __iter__(self) -> Iterator[Any]:
        return iter((self.u, self.prediction))


class PredictorFeedback:
    """Predictor feedback u_i,k = kappa_i(P_i,k, t_k + D_i), keeping its own command history.

    ``step`` is the one control step of the offline loop and of the predictor node: realised
    errors, prediction, command safety, command history. ``step_measured`` is the same step
    from odometry stamped t_m <= t_k, carried to t_k first (SPEC §6); ``lookback`` is the
    largest t_k - t_m it must carry over, in steps.
    """

    def __init__(
        self,
        system: System,
        controller: Controller,
        delays: Delays,
        predictor: Predictor,
        initial_history: ArrayLike | None = None,
        limits: CommandLimits | None = None,
        lookback: int = 0,
        actuators: ActuatorModel | None = None,
    ) -> None:
        self.system, self.controller, self.delays = system, controller, delays
        active = actuators is not None and actuators.active
        self.actuators = actuators if active else None  # the carry's model of the robot
        self.lookback = max(int(lookback), 0)
        self.predictor = predictor
        self.initial_history = initial_history
        self.limiter = CommandLimiter(
            limits or CommandLimits.off(system.m), delays.dt, [0.0] * system.m
        )
        #: the realised errors' carry off the grid (``_forward``), compiled where it can be
        self._carry = None if delays.on_grid else Carry(system, delays, self.actuators)
        self._told: tuple[Predictor, CommandLimits] | None = None  # what the predictor knows
        self.reset()

    def reset(self) -> None:
        """Start a new episode: the initial command history, no predictions, no pending command."""
        keep = self.lookback + (0 if self.delays.on_grid else 1)  # off the grid: see _forward
        keep += getattr(self.predictor, "history_keep", 0)  # varying_exact: its longer history
        self.history = CommandHistory(self.delays, self.initial_history, keep=keep)
        self.limiter.reset(self.history.last())
        self.predictor.reset()  # a predictor's own state (equalized: commands not yet sent)
        own = getattr(self.predictor, "realised_errors", None)  # varying_exact: its arrivals
        self.realised = (
            own(self.history)
            if own is not None
            else RealisedErrors(self.delays, self.system.n, self.lookback)
        )
        self._sent_between: FloatArray | None = None
        self._sent_at = -1
        self._track = (
            ActuatorTrack(self.actuators, self.delays) if self.actuators is not None else None
        )

    def step(self, x: FloatArray, k: int) -> Step:
        """Predict from the state measured at step k, compute the safe u_k and record it."""
        resumed = self._resume(k)
        if self.delays.on_grid:
            errors = self.realised.measure(x, k).copy()
        else:
            self.history.window(k)  # the held commands of skipped steps, as the plant holds them
            errors = self._measure_off_grid(x, k).copy()
        return self._control(x, k, errors, resumed)

    def _measure_off_grid(self, x: FloatArray, k: int) -> FloatArray:
        """The realised errors at step k off the grid: in one compiled call where the carry
        is compiled (the same carries), else one ``forward`` per input."""
        carried, realised = self._carry, self.realised
        if k >= 1 and carried is not None and carried.compiled and type(realised) is RealisedErrors:
            state = None if self._track is None else self._track.at(k - 1, self.history)
            return carried.measure_due(realised, x, k, self.history, state)
        return realised.measure(x, k, self._forward(k))

    def _forward(self, k: int) -> Forward:
        """Off the grid: a prediction of X(j dt + rest) carried to t_k with the commands that
        acted in between, all in the history by step k (its last d_m + 1 steps)."""

        def forward(p: FloatArray, j: int, rest: float) -> FloatArray:
            track, carried = self._track, self._carry
            state = None if track is None else track.at(j, self.history)
            assert carried is not None  # made for delays off the grid
            return carried(self.history, p, j, rest, k, state)

        return forward

    def step_measured(self, x_m: FloatArray, t_m: float, k: int, new: bool = True) -> Step:
        """The step at t_k from X(t_m), t_m <= t_k: carried to t_k, then as ``step``. The
        realised errors are measured at the sample when it is ``new`` and on the grid."""
        resumed = self._resume(k)
        self.history.window(k)  # the held commands of skipped steps, as the plant holds them
        j_m, rest = grid_step(t_m, self.delays.dt)
        if new and rest == 0.0 and j_m <= k:  # first: the actuator track is asked in step order
            x_meas = np.asarray(x_m, dtype=np.float64)
            if self.delays.on_grid:
                errors = self.realised.measure(x_meas, j_m).copy()
            else:
                errors = self._measure_off_grid(x_meas, j_m).copy()
        else:
            errors = np.full(self.delays.m, np.nan)
        if self._track is not None and self.actuators is not None:
            state = self._track.at(min(j_m, k), self.history)
            args = (self.system, self.delays, self.history, x_m, j_m, rest, k)
            x = carry_from(*args, (self.actuators, state))
        else:
            x = carry(self.system, self.delays, self.history, x_m, t_m, k)
        return self._control(x, k, errors, resumed)

    def _resume(self, k: int) -> bool:
        resumed = self._sent_between is not None
        if self._sent_between is not None:
            at = max(self._sent_at, self.history.next_step)  # by default the first missing step
            if at < k:  # the plant applies it from there
                self.history.record(at, self._sent_between)
            self._sent_between = None
        return resumed

    def _control(self, x: FloatArray, k: int, errors: FloatArray, resumed: bool) -> Step:
        told = self._told  # live changes of the predictor or the limits reach it here
        if told is None or told[0] is not self.predictor or told[1] is not self.limiter.limits:
            self.predictor.limit_commands(self.limiter.limits)
            self._told = (self.predictor, self.limiter.limits)
        u, prediction = self.predictor.control(x, k, self.history)
        safe = self.limiter.apply(np.asarray(u, dtype=np.float64))
        self.history.record(k, safe.u)
        self.realised.store(np.asarray(prediction.P, dtype=np.float64), k)
        return Step(safe.u, prediction, errors, safe.limited, safe.nonfinite, resumed, x)

    def send_between(self, u: ArrayLike, k: int | None = None) -> None:
        """A command sent outside a control step (a zero after an odometry timeout): the next
        step records it for the steps it was acting on (from step k, default the first step
        not recorded; the last command is held before it) and rate-limits from it."""
        self._sent_between = np.array(u, dtype=np.float64)
        self._sent_at = -1 if k is None else int(k)
        self.limiter.reset(self._sent_between)


class DelayLine:
    """One FIFO per input: a command pushed at step k comes out at step k + d_i (off the dt
    grid: from inside step k + d_i - 1, on the pieces of ``Delays.pieces``)."""

    def __init__(self, delays: Delays, initial_history: ArrayLike | None = None) -> None:
        self.delays = delays
        self._queue = CommandHistory(delays, initial_history)
        self._offsets = delays.max_steps - delays.steps_array()
        self._columns = np.arange(delays.m)
        self._pieces = delays.pieces()

    def push(self, k: int, u: FloatArray) -> FloatArray:
        """Enqueue the command of step k and return what each input applies on step k (off the
        grid: on its last piece)."""
        if not self.delays.on_grid:
            return self.pieces(k, u)[-1][1]
        applied = self._queue.window(k)[self._offsets, self._columns].copy()
        self._queue.record(k, u)
        return applied

    def pieces(self, k: int, u: FloatArray) -> list[tuple[float, FloatArray]]:
        """Enqueue the command of step k; (h, applied) for each piece of step k in order."""
        if self.delays.on_grid:
            return [(self.delays.dt, self.push(k, u))]
        window, d_m = self._queue.window(k), self.delays.max_steps
        out = []
        for piece in self._pieces:
            applied = np.array(
                [u[i] if lag == 0 else window[d_m - lag, i] for i, lag in enumerate(piece.lags)],
                dtype=np.float64,
            )
            out.append((piece.h, applied))
        self._queue.record(k, u)
        return out


class DelayedPlant:
    """The plant behind its delay line, with an optional uniform disturbance (SPEC §4).

    X_{k+1} = step(X_k, u_{., k-d}) + w_k dt, w_k ~ U(-noise, noise)^n (seeded). ``actuators``
    (core/actuators.py, none by default) filter the commands that leave the delay line: rate
    limit, saturation, lag, gain; ``applied`` is what acts. ``limits`` (a unicycle's
    DriveLimits) are the actuator model with only the rate limit and saturation: they act on
    the command that leaves the delay line, against the previously applied one (zero before
    step 0: the robot at rest). No model: the plain delay line, as before.
    """

    def __init__(
        self,
        system: System,
        delays: Delays,
        x0: ArrayLike,
        initial_history: ArrayLike | None = None,
        noise: float = 0.0,
        seed: int = 0,
        limits: DriveLimits | None = None,
        actuators: ActuatorModel | None = None,
    ) -> None:
        self.system, self.delays = system, delays
        self.limits = limits if limits is not None and limits.active else None
        if self.limits is not None and system.m != 2:
            raise ConfigError(
                f"limits: the drive limits of a unicycle's (omega, v) not accepted for "
                f"{system.name!r} with m = {system.m}; give no limits"
            )
        if self.limits is not None and actuators is not None and actuators.active:
            raise ConfigError(
                "limits: drive limits not accepted beside an actuator model; give the limits "
                "in the model (max_rate, max_value)"
            )
        if actuators is not None:
            actuators.check_inputs(system.m, f"system {system.name!r}")
        if actuators is not None and actuators.active:
            self.actuators: ActuatorModel | None = actuators
        elif self.limits is not None:
            self.actuators = ActuatorModel.from_limiters((self.limits.angular, self.limits.linear))
        else:
            self.actuators = None
        self.x = np.array(x0, dtype=np.float64)
        self.k = 0
        self.noise = float(noise)
        self.rng = np.random.default_rng(seed)
        self.line = DelayLine(delays, initial_history)
        self.applied = np.zeros(delays.m)
        self.actuator_state = self.actuators.rest() if self.actuators is not None else None
        #: off the dt grid: X(t_k + offsets[i]) inside the last step, per input (NaN on the grid)
        self.within = np.full((delays.m, system.n), np.nan)
        self._cuts = [p.start for p in delays.pieces()]

    @property
    def t(self) -> float:
        """Time of the current step."""
        return self.k * self.delays.dt

    @property
    def twist(self) -> FloatArray:
        """The body rates an odometry message carries: the command applied on the last step."""
        return self.applied

    def step(self, u: FloatArray, fresh: bool = True) -> FloatArray:
        """Apply the current step's command (through the delays) and advance one step (fresh:
        whether u is a new command; the kinematic plant holds either way)."""
        del fresh
        if not self.delays.on_grid:
            x = self._step_pieces(u)
        else:
            applied = self.line.push(self.k, u)
            if self.actuators is not None and self.actuator_state is not None:
                applied = self.actuators.step(applied, self.actuator_state, self.delays.dt)
            self.applied = applied
            x = self.system.step(self.x, self.applied, self.delays.dt)
        if self.noise > 0.0:
            x = x + self.rng.uniform(-self.noise, self.noise, size=self.system.n) * self.delays.dt
        self.x = np.asarray(x, dtype=np.float64)
        self.k += 1
        return self.x

    def _step_pieces(self, u: FloatArray) -> FloatArray:
        """Off the dt grid: the step integrated piece by piece; ``within`` kept at the cuts."""
        x = self.x
        for start, (h, queued) in zip(self._cuts, self.line.pieces(self.k, u), strict=True):
            for i, offset in enumerate(self.delays.offsets):
                if offset and offset == start:
                    self.within[i] = x
            applied = queued
            if self.actuators is not None and self.actuator_state is not None:
                applied = self.actuators.step(queued, self.actuator_state, h)
            x = np.asarray(self.system.step(x, applied, h), dtype=np.float64)
            self.applied = applied
        return x
