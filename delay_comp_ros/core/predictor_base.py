"""Predictors P_i(t) = X(t + D_i) of the cascade (SPEC §3): the interface every one implements."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from delay_comp_ros.core.controllers import Controller
from delay_comp_ros.core.delays import CommandHistory, Delays
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.safety import CommandLimits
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

    def limit_commands(self, limits: CommandLimits | None) -> None:  # noqa: B027
        """The command limiter the loop applies to every command (exact predictors predict
        the future commands through it; the others ignore it)."""

    def control(
        self, x: FloatArray, k: int, history: CommandHistory
    ) -> tuple[FloatArray, Prediction]:
        """One control step: the predictions and the commands computed from them."""
        prediction = self.predict(x, k, history)
        return self.commands(prediction.P, k), prediction
