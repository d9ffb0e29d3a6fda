"""The exact discrete-time cascade (``exact``) and the published code's variant (``published``)."""

from __future__ import annotations

import numpy as np

from delay_comp_ros.core import kernels
from delay_comp_ros.core.actuator_params import NO_PARAMS, NO_STATE, actuator_params
from delay_comp_ros.core.actuator_track import ActuatorTrack
from delay_comp_ros.core.actuators import ActuatorModel
from delay_comp_ros.core.controllers import Controller
from delay_comp_ros.core.delays import CommandHistory, Delays
from delay_comp_ros.core.off_grid import cascade_off_grid, limit_command, split_samples
from delay_comp_ros.core.predictor_base import Prediction, Predictor
from delay_comp_ros.core.safety import CommandLimits
from delay_comp_ros.core.systems import System
from delay_comp_ros.core.types import FloatArray

#: the compiled cascades' command-limiter argument without a limiter
_NO_LIMITS = np.zeros((0, 2))
#: ``control_step_actuated``'s actuator arguments without a model (ActuatorTrack.kernel_args)
_NO_TRACK = (
    NO_PARAMS,
    NO_STATE,
    np.zeros((3, 0, 1)),
    np.zeros((0, 0)),
    np.zeros(2, dtype=np.int64),
)
_NO_ROWS = np.zeros((0, 0))
_NO_H = np.zeros(0)


def _split_windows(traj: FloatArray, steps: tuple[int, ...]) -> list[FloatArray]:
    starts = (0, *steps[:-1])
    return [traj[a : b + 1].copy() for a, b in zip(starts, steps, strict=True)]


class ExactPredictor(Predictor):
    """The exact discrete-time cascade; compiled when the system and controller give kernels.

    ``actuators`` (the plant's actuator model, core/actuators.py): every input's values over the
    horizon, the commands in flight and the future kappa_j along the prediction alike, pass the
    model's filter from the actuator state at step k, which an ActuatorTrack keeps from the
    command history (compiled: ``cascade_actuated``; numpy where windows are asked). The loop's
    command limiter, when told of one (``limit_commands``), acts on the future commands too.
    """

    name = "exact"
    mode = kernels.FUTURE_KAPPA

    def __init__(
        self,
        system: System,
        controller: Controller,
        delays: Delays,
        actuators: ActuatorModel | None = None,
    ) -> None:
        super().__init__(system, controller, delays)
        if actuators is not None:
            actuators.check_inputs(system.m, f"system {system.name!r}")
        self.actuators = actuators if actuators is not None and actuators.active else None
        step_fn, kappa_fn = system.step_kernel, controller.kappa_kernel
        self.compiled = step_fn is not None and kappa_fn is not None
        self._k = kernels.build(step_fn, kappa_fn) if self.compiled else None
        self._lim: FloatArray | None = None  # (m, 2) magnitude and rate of the command limiter
        self._lim_k = _NO_LIMITS  # the same as the kernels take it
        self._fit_delays()

    def limit_commands(self, limits: CommandLimits | None) -> None:
        """Predict the future commands through the loop's command limiter."""
        self._lim = None
        if limits is not None and limits.active:
            self._lim = np.array([limits.magnitude, limits.rate], dtype=np.float64).T.copy()
        self._lim_k = _NO_LIMITS if self._lim is None else self._lim

    @property
    def known_limits(self) -> FloatArray | None:
        """(m, 2) magnitude and rate of the command limiter it predicts through (None: none)."""
        return self._lim

    def retarget(self, delays: Delays) -> None:
        """New window ends and trajectory buffer; the compiled kernels do not depend on delays;
        the actuator state starts over from rest (as in a predictor built at ``delays``)."""
        super().retarget(delays)
        self._fit_delays()

    def reset(self) -> None:
        """The actuator state at rest again."""
        if self._track is not None:
            self._track.reset()

    def _fit_delays(self) -> None:
        d, pieces = self.delays, self.delays.pieces()
        self._pieces = (
            d.steps_array(),
            d.seconds_array(),
            np.asarray(d.offsets, dtype=np.float64),
            np.array([p.start for p in pieces]),
            np.array([p.end for p in pieces]),
            np.array([p.lags for p in pieces], dtype=np.int64),
            d.dt,
        )
        self._steps = self.delays.steps_array()
        self._traj = np.empty((self.delays.max_steps + 1, self.system.n))
        self._track = (
            ActuatorTrack(self.actuators, self.delays) if self.actuators is not None else None
        )
        self._act = (
            actuator_params(self.actuators, self.delays.dt) if self.actuators is not None else None
        )
        self._flight = self._track.kernel_args if self._track is not None else _NO_TRACK
        self._on_grid = d.on_grid

    def predict(
        self, x: FloatArray, k: int, history: CommandHistory, windows: bool = False
    ) -> Prediction:
        hist = history.window(k)
        t0 = k * self.delays.dt
        if not self._on_grid:
            return self._predict_off_grid(x, k, history, windows)
        p = np.empty((self.system.m, self.system.n))
        kern = self._k
        if kern is not None and self._general and not windows:
            self._cascade_actuated(x, k, history, hist, p)
        elif kern is not None and not self._general:
            x = np.ascontiguousarray(x, dtype=np.float64)
            kern.cascade(
                x,
                t0,
                hist,
                self._steps,
                self.delays.dt,
                self.mode,
                p,
                self._traj,
                windows,
                kernels.params_of(self.controller),
            )
        else:
            state = self._track.at(k, history) if self._track is not None else None
            self._cascade_numpy(x, t0, hist, p, windows, state)
        wins = _split_windows(self._traj, self.delays.steps) if windows else None
        return Prediction(p, wins)

    def _cascade_actuated(
        self, x: FloatArray, k: int, history: CommandHistory, hist: FloatArray, p: FloatArray
    ) -> None:
        """The compiled cascade through the actuator model from its state at step k and the
        future commands through the command limiter (either, or both)."""
        assert self._k is not None
        x = np.ascontiguousarray(x, dtype=np.float64)
        dt, params = self.delays.dt, kernels.params_of(self.controller)
        state = self._track.at(k, history) if self._track is not None else NO_STATE
        prm, _, memo, seen, at = self._flight
        args = (self._steps, dt, self.mode, p, params, self._lim_k, k, prm, state, memo, seen, at)
        self._k.cascade_actuated(x, k * dt, hist, *args)

    @property
    def _general(self) -> bool:
        """Whether an actuator model or a command limiter is in the compiled cascade."""
        return self._track is not None or self._lim is not None

    def _acting(self, k: int, history: CommandHistory) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The actuator state at step k, the model's numbers and the command limits, as the
        compiled kernels take them (empty where there is none)."""
        if self._track is None or self._act is None:
            return NO_STATE, NO_PARAMS, self._lim_k
        return self._track.at(k, history), self._act, self._lim_k

    def _predict_off_grid(
        self, x: FloatArray, k: int, history: CommandHistory, windows: bool
    ) -> Prediction:
        """Delays off the dt grid (core/off_grid.py): compiled unless windows are asked; the
        actuator model, if any, on every piece from its state at step k."""
        hist = history.window(k)
        if self._k is not None and not windows:
            p = np.empty((self.system.m, self.system.n))
            x = np.ascontiguousarray(x, dtype=np.float64)
            acting = self._acting(k, history)
            params = kernels.params_of(self.controller)
            self._k.cascade_pieces(x, k, hist, *self._pieces, self.mode, p, params, *acting)
            return Prediction(p)
        state = self._track.at(k, history) if self._track is not None else None
        future = self.mode == kernels.FUTURE_KAPPA
        model = None if self.actuators is None or state is None else (self.actuators, state)
        args = (self.system, self.controller, self.delays, x, k, hist, future, model)
        p, samples = cascade_off_grid(*args, self._lim if future else None)
        t0 = k * self.delays.dt
        return Prediction(p, split_samples(samples, self.delays, t0) if windows else None)

    def control(
        self, x: FloatArray, k: int, history: CommandHistory
    ) -> tuple[FloatArray, Prediction]:
        if self._k is None:
            return super().control(x, k, history)
        if self._general and self._on_grid:
            return self._control_actuated(x, k, history)
        if not self._on_grid:
            return self._control_pieces(x, k, history)
        hist = history.window(k)
        p = np.empty((self.system.m, self.system.n))
        u = np.empty(self.system.m)
        x = np.ascontiguousarray(x, dtype=np.float64)
        self._k.control_step(
            x,
            k * self.delays.dt,
            hist,
            self._steps,
            self._delays_s,
            self.delays.dt,
            self.mode,
            p,
            u,
            kernels.params_of(self.controller),
        )
        return u, Prediction(p)

    def _control_pieces(
        self, x: FloatArray, k: int, history: CommandHistory
    ) -> tuple[FloatArray, Prediction]:
        """The whole control step off the dt grid in one compiled call: the actuator track
        advanced in it (if a model is given), the cascade on the pieces, the commands."""
        assert self._k is not None
        hist = history.window(k)
        p = np.empty((self.system.m, self.system.n))
        u = np.empty(self.system.m)
        x = np.ascontiguousarray(x, dtype=np.float64)
        params, track = kernels.params_of(self.controller), self._track
        if track is not None and self._act is not None:
            rows, first, start = track.pending(k, history)
            acting = (rows, first, start, track.pieces_h, track.kernel_args[1], self._act)
        else:
            acting = (_NO_ROWS, 0, k, _NO_H, NO_STATE, NO_PARAMS)
        steps, seconds, offsets, starts, ends, lags, dt = self._pieces
        args = (steps, seconds, offsets, starts, ends, lags, dt, self.mode, p, u, params)
        self._k.control_step_pieces(x, k, hist, *args, self._lim_k, *acting)
        return u, Prediction(p)

    def _control_actuated(
        self, x: FloatArray, k: int, history: CommandHistory
    ) -> tuple[FloatArray, Prediction]:
        """The whole control step through the actuator model and/or the command limiter in one
        compiled call (the actuator track advanced in it)."""
        assert self._k is not None
        hist = history.window(k)
        p = np.empty((self.system.m, self.system.n))
        u = np.empty(self.system.m)
        x = np.ascontiguousarray(x, dtype=np.float64)
        dt, params = self.delays.dt, kernels.params_of(self.controller)
        track = self._track
        rows, first, start = track.pending(k, history) if track is not None else (_NO_ROWS, 0, k)
        args = (self._delays_s, dt, self.mode, p, u, params, self._lim_k, k, rows, first, start)
        self._k.control_step_actuated(x, hist, self._steps, *args, *self._flight)
        return u, Prediction(p)

    def _cascade_numpy(
        self,
        x0: FloatArray,
        t0: float,
        hist: FloatArray,
        p: FloatArray,
        windows: bool,
        state: FloatArray | None = None,
    ) -> None:
        """The cascade; ``state`` (2, m): the actuator state at step k (advanced in place); the
        future commands through the command limiter, if one is set."""
        m, dt, steps = self.system.m, self.delays.dt, self.delays.steps
        length = hist.shape[0]
        lim = self._lim if self.mode == kernels.FUTURE_KAPPA else None
        prev = hist[-1].copy()  # each input's last command: what the limiter limits against
        x = np.array(x0, dtype=np.float64)
        self._traj[0] = x
        u = np.empty(m)
        start = 0
        for i in range(m):
            for j in range(start, steps[i]):
                kap = self.controller(x, t0 + j * dt) if i > 0 else None
                for ll in range(m):
                    if ll < i:
                        u[ll] = (
                            kap[ll]
                            if (kap is not None and self.mode == kernels.FUTURE_KAPPA)
                            else 0.0
                        )
                        if lim is not None and kap is not None:
                            u[ll] = prev[ll] = limit_command(u[ll], prev[ll], lim[ll], dt)
                    else:
                        u[ll] = hist[length + j - steps[ll], ll]
                if self.actuators is not None and state is not None:
                    x = self.system.step(x, self.actuators.step(u, state, dt), dt)
                else:
                    x = self.system.step(x, u, dt)
                self._traj[j + 1] = x
            p[i] = x
            start = steps[i]


class PublishedPredictor(ExactPredictor):
    """The published code's variant: undecided inputs on later windows are taken as zero."""

    name = "published"
    mode = kernels.FUTURE_ZERO
