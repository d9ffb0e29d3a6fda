"""Predictors P_i(t) = X(t + D_i) of the cascade (SPEC §3), behind one interface.

* ``exact``: the discrete-time cascade; reproduces the plant step by step (round-off), with the
  plant's actuator model (core/actuators.py) when it is given one.
* ``fixed_point`` (core/fixed_point.py): the paper's numerical baseline, successive
  approximation of the implicit integral equation on a grid of spacing dx over each window
  (trapezoidal quadrature).
* ``published``: the published code's variant, which takes the undecided inputs 1..i-1 on window i
  as zero instead of kappa along the prediction. Only for comparison: it is wrong.
* ``none``: no compensation, P_i = X_k and u_k = kappa(X_k, t_k) (a baseline, SPEC §6).
* ``equalized``: every input padded to the longest delay D_m, one horizon predicted exactly (the
  best a single-delay compensator can do; a baseline, SPEC §6).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from delay_comp_ros.core import kernels
from delay_comp_ros.core.actuator_params import actuator_params
from delay_comp_ros.core.actuators import ActuatorModel, ActuatorTrack
from delay_comp_ros.core.controllers import Controller
from delay_comp_ros.core.delays import CommandHistory, Delays, require_grid
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.off_grid import cascade_off_grid, split_samples
from delay_comp_ros.core.systems import System
from delay_comp_ros.core.types import FloatArray


@dataclass
class Prediction:
    """P (m, n): P_i predicts X(t_k + D_i). windows[i]: the trajectory on window i, if asked."""

    P: FloatArray
    windows: list[FloatArray] | None = None
    iterations: int = 0


class Predictor(ABC):
    """Maps the measured state X_k and the commands in flight to P_1..P_m."""

    name = "predictor"

    def __init__(self, system: System, controller: Controller, delays: Delays) -> None:
        if delays.m != system.m or controller.m != system.m:
            raise ConfigError(
                f"delays: {delays.m} given, system {system.name!r} has {system.m} inputs "
                f"(controller {controller.name!r} gives {controller.m}); give one delay per input"
            )
        self.system, self.controller, self.delays = system, controller, delays
        self._delays_s = delays.seconds_array()

    def retarget(self, delays: Delays) -> None:
        """Assume ``delays`` (same m and dt) from the next call on, as if built at them; cheap."""
        if delays.m != self.delays.m or delays.dt != self.delays.dt:
            raise ConfigError(
                f"delays: {list(delays.seconds)} s at dt {delays.dt:g} s not accepted; give "
                f"{self.delays.m} delays at the predictor's dt {self.delays.dt:g} s"
            )
        self.delays = delays
        self._delays_s = delays.seconds_array()

    @abstractmethod
    def predict(
        self, x: FloatArray, k: int, history: CommandHistory, windows: bool = False
    ) -> Prediction:
        """P_i,k for the state x measured at step k and the history of commands before k."""

    def commands(self, p: FloatArray, k: int) -> FloatArray:
        """u_i,k = kappa_i(P_i,k, t_k + D_i)."""
        t = k * self.delays.dt + self._delays_s
        return np.asarray(self.controller(p, t).diagonal(), dtype=np.float64).copy()

    def warmup(self) -> None:
        """Compile or load whatever the first call would (so that call is not slow)."""
        self.control(np.zeros(self.system.n), 0, CommandHistory(self.delays))
        self.reset()

    def reset(self) -> None:  # noqa: B027 (a no-op unless a predictor keeps state)
        """Start a new episode (predictors that keep state between steps clear it)."""

    def control(
        self, x: FloatArray, k: int, history: CommandHistory
    ) -> tuple[FloatArray, Prediction]:
        """One control step: the predictions and the commands computed from them."""
        prediction = self.predict(x, k, history)
        return self.commands(prediction.P, k), prediction


#: the compiled off-grid cascade's actuator arguments without a model
_NO_STATE, _NO_PARAMS = np.zeros((2, 0)), np.zeros((0, 10))


def _split_windows(traj: FloatArray, steps: tuple[int, ...]) -> list[FloatArray]:
    starts = (0, *steps[:-1])
    return [traj[a : b + 1].copy() for a, b in zip(starts, steps, strict=True)]


class ExactPredictor(Predictor):
    """The exact discrete-time cascade; compiled when the system and controller give kernels.

    ``actuators`` (the plant's actuator model, core/actuators.py): every input's values over the
    horizon, the commands in flight and the future kappa_j along the prediction alike, pass the
    model's filter from the actuator state at step k, which an ActuatorTrack keeps from the
    command history (compiled: ``cascade_actuated``; numpy where windows are asked).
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
        self._fit_delays()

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
        self._params = kernels.params_of(self.controller)
        self._steps = self.delays.steps_array()
        self._traj = np.empty((self.delays.max_steps + 1, self.system.n))
        self._track = (
            ActuatorTrack(self.actuators, self.delays) if self.actuators is not None else None
        )
        self._act = (
            actuator_params(self.actuators, self.delays.dt) if self.actuators is not None else None
        )

    def predict(
        self, x: FloatArray, k: int, history: CommandHistory, windows: bool = False
    ) -> Prediction:
        hist = history.window(k)
        t0 = k * self.delays.dt
        if not self.delays.on_grid:
            return self._predict_off_grid(x, k, history, windows)
        p = np.empty((self.system.m, self.system.n))
        if self._k is not None and self._track is not None and not windows:
            self._cascade_actuated(x, k, history, hist, p)
        elif self._k is not None and self._track is None:
            x = np.ascontiguousarray(x, dtype=np.float64)
            self._k.cascade(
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
        """The compiled cascade through the actuator model from its state at step k."""
        assert self._k is not None and self._track is not None and self._act is not None
        state = self._track.at(k, history)
        x = np.ascontiguousarray(x, dtype=np.float64)
        dt = self.delays.dt
        args = (self._steps, dt, self.mode, p, self._params, state, self._act)
        self._k.cascade_actuated(x, k * dt, hist, *args)

    def _predict_off_grid(
        self, x: FloatArray, k: int, history: CommandHistory, windows: bool
    ) -> Prediction:
        """Delays off the dt grid (core/off_grid.py): compiled unless windows are asked; the
        actuator model, if any, on every piece from its state at step k."""
        hist = history.window(k)
        state = self._track.at(k, history) if self._track is not None else None
        if self._k is not None and not windows:
            p = np.empty((self.system.m, self.system.n))
            x = np.ascontiguousarray(x, dtype=np.float64)
            acting = (state, self._act) if state is not None else (_NO_STATE, _NO_PARAMS)
            self._k.cascade_pieces(x, k, hist, *self._pieces, self.mode, p, self._params, *acting)
            return Prediction(p)
        future = self.mode == kernels.FUTURE_KAPPA
        model = None if self.actuators is None or state is None else (self.actuators, state)
        args = (self.system, self.controller, self.delays, x, k, hist, future, model)
        p, samples = cascade_off_grid(*args)
        t0 = k * self.delays.dt
        return Prediction(p, split_samples(samples, self.delays, t0) if windows else None)

    def control(
        self, x: FloatArray, k: int, history: CommandHistory
    ) -> tuple[FloatArray, Prediction]:
        if self._k is None:
            return super().control(x, k, history)
        if self._track is not None and self.delays.on_grid:
            hist = history.window(k)
            p = np.empty((self.system.m, self.system.n))
            self._cascade_actuated(x, k, history, hist, p)
            u = np.empty(self.system.m)
            self._k.commands(p, k * self.delays.dt, self._delays_s, u, self._params)
            return u, Prediction(p)
        if not self.delays.on_grid:
            prediction = self._predict_off_grid(x, k, history, False)
            u = np.empty(self.system.m)
            t0, params = k * self.delays.dt, self._params
            self._k.commands(prediction.P, t0, self._delays_s, u, params)
            return u, prediction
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

    def _cascade_numpy(
        self,
        x0: FloatArray,
        t0: float,
        hist: FloatArray,
        p: FloatArray,
        windows: bool,
        state: FloatArray | None = None,
    ) -> None:
        """The cascade; ``state`` (2, m): the actuator state at step k (advanced in place)."""
        m, dt, steps = self.system.m, self.delays.dt, self.delays.steps
        length = hist.shape[0]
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


class NoPredictor(Predictor):
    """No compensation: P_i = X_k, and the delay-free law as it stands, u_k = kappa(X_k, t_k)."""

    name = "none"

    def predict(
        self, x: FloatArray, k: int, history: CommandHistory, windows: bool = False
    ) -> Prediction:
        p = np.tile(np.asarray(x, dtype=np.float64), (self.system.m, 1))
        wins = (
            [np.tile(x, (b - a + 1, 1)) for a, b in _pairs(self.delays.steps)] if windows else None
        )
        return Prediction(p, wins)

    def commands(self, p: FloatArray, k: int) -> FloatArray:
        """u_k = kappa(X_k, t_k) (every row of p is X_k)."""
        return np.asarray(self.controller(p[0], k * self.delays.dt), dtype=np.float64).copy()


def _pairs(steps: tuple[int, ...]) -> list[tuple[int, int]]:
    return list(zip((0, *steps[:-1]), steps, strict=True))


def _padded(delays: Delays) -> Delays:
    """Every input at the longest delay D_m."""
    return Delays((delays.seconds[-1],) * delays.m, delays.dt)


class EqualizedPredictor(Predictor):
    """Every input padded to the longest delay: one horizon D_m predicted exactly.

    The commands are all computed at step k from X_{k+d_m} (predicted exactly with the commands
    in flight), u = kappa(X_{k+d_m}, t_k + D_m), and input i's is sent d_m - d_i steps later,
    so that every input acts D_m after it was computed: the command sent for input i at step k
    is the one computed at k - (d_m - d_i). The computed commands not yet sent are this
    predictor's state (cleared by ``reset``; before any, the initial history). P_i is the
    predicted state at t_k + D_i on the same horizon.
    """

    name = "equalized"

    def __init__(self, system: System, controller: Controller, delays: Delays) -> None:
        require_grid(delays, "the equalized predictor")
        super().__init__(system, controller, delays)
        self.horizon = ExactPredictor(system, controller, _padded(delays))
        self._offsets = np.asarray(delays.steps)
        self._computed: CommandHistory | None = None

    def retarget(self, delays: Delays) -> None:
        """The new horizon D_m; computed commands not yet sent are dropped (as on ``reset``)."""
        require_grid(delays, "the equalized predictor")
        super().retarget(delays)
        self.horizon.retarget(_padded(delays))
        self._offsets = np.asarray(delays.steps)
        self._computed = None

    def reset(self) -> None:
        self._computed = None

    def _pending(self, k: int, history: CommandHistory) -> CommandHistory:
        if self._computed is None:
            self._computed = CommandHistory(self.delays, history.window(k).copy(), capacity=64)
            self._computed.next_step = k  # its initial rows stand for steps k-d_m .. k-1
        return self._computed

    def _inputs(self, k: int, history: CommandHistory) -> FloatArray:
        """(d_m, m): what the plant applies on steps k .. k+d_m-1 (sent, else computed)."""
        dm = self.delays.max_steps
        applied = self._pending(k, history).window(k).copy()
        sent = history.window(k)
        for i, d in enumerate(self.delays.steps):
            applied[:d, i] = sent[dm - d :, i]
        return applied

    def predict(
        self, x: FloatArray, k: int, history: CommandHistory, windows: bool = False
    ) -> Prediction:
        hist = CommandHistory(self.horizon.delays, self._inputs(k, history), capacity=1)
        whole = self.horizon.predict(x, 0, hist, windows=True)
        assert whole.windows is not None
        traj = whole.windows[0]
        p = traj[self._offsets].copy()
        wins = [traj[a : b + 1].copy() for a, b in _pairs(self.delays.steps)] if windows else None
        return Prediction(p, wins)

    def control(
        self, x: FloatArray, k: int, history: CommandHistory
    ) -> tuple[FloatArray, Prediction]:
        prediction = self.predict(x, k, history)
        t = k * self.delays.dt + self.delays.seconds[-1]
        computed = np.asarray(self.controller(prediction.P[-1], t), dtype=np.float64)
        pending = self._pending(k, history)
        earlier = pending.window(k).copy()
        pending.record(k, computed)
        u = np.empty(self.system.m)
        for i, d in enumerate(self.delays.steps):
            u[i] = computed[i] if d == self.delays.max_steps else earlier[d, i]
        return u, prediction
