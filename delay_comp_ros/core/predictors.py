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

import numpy as np

from delay_comp_ros.core.controllers import Controller
from delay_comp_ros.core.delays import CommandHistory, Delays, require_grid
from delay_comp_ros.core.exact import ExactPredictor, PublishedPredictor
from delay_comp_ros.core.predictor_base import Prediction, Predictor
from delay_comp_ros.core.systems import System
from delay_comp_ros.core.types import FloatArray

__all__ = [
    "EqualizedPredictor",
    "ExactPredictor",
    "NoPredictor",
    "Prediction",
    "Predictor",
    "PublishedPredictor",
]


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
