"""Any predictor evaluated in the frame of the measured state, for systems with a group action.

If a group acts on the states and leaves the plant invariant with the inputs unchanged
(``System.has_frame``: f(g x, u) = dg f(x, u); the unicycle's is SE(2)), the prediction from X
with the commands in flight u is X (+) Delta(u), where Delta is the prediction from the
identity with the same commands. ``FramePredictor`` runs any predictor that way: the measured
X_k is moved to the identity (``to_frame(X_k, X_k)``), the inner predictor's cascade runs from
there (P_1 from the identity, P_i from P_{i-1}, all in X_k's frame) with the controller moved
into the same frame, kappa^F(z, t) = kappa(from_frame(X_k, z), t), and every prediction is
mapped back with X_k (``from_frame``). With an exact inner predictor it is exact (round-off);
a learned one then only ever sees the identity as its first state, whatever X_k is.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from delay_comp_ros.core.controllers import Controller
from delay_comp_ros.core.delays import CommandHistory, Delays
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.predictors import Prediction, Predictor
from delay_comp_ros.core.systems import System

FloatArray = NDArray[np.float64]
#: a registry name ``<predictor>_frame`` is ``<predictor>`` in the measured state's frame
SUFFIX = "_frame"


def base_name(name: str) -> str | None:
    """The inner predictor of a ``<name>_frame`` name, else None."""
    return name[: -len(SUFFIX)] if name.endswith(SUFFIX) and len(name) > len(SUFFIX) else None


class FramedController(Controller):
    """kappa in the frame of ``x_ref``: kappa^F(z, t) = kappa(from_frame(x_ref, z), t)."""

    def __init__(self, system: System, controller: Controller) -> None:
        self.system, self.inner = system, controller
        self.name, self.m = controller.name, controller.m
        self.n_time_features = controller.n_time_features
        self.learned_with = str(getattr(controller, "learned_with", controller.name))
        self.x_ref = np.zeros(system.n)

    def __call__(self, x: FloatArray, t: FloatArray | float) -> FloatArray:
        return self.inner(self.system.from_frame(self.x_ref, x), t)

    def time_features(self, t: FloatArray | float) -> FloatArray:
        return self.inner.time_features(t)


class FramePredictor(Predictor):
    """An inner predictor run in the frame of the measured state, its predictions mapped back."""

    def __init__(
        self,
        system: System,
        controller: Controller,
        delays: Delays,
        make_inner: Callable[[FramedController], Predictor],
    ) -> None:
        """``make_inner(framed_controller)`` builds the inner predictor (with the controller
        moved into the frame)."""
        super().__init__(system, controller, delays)
        if not system.has_frame:
            raise ConfigError(
                f"predictor: *{SUFFIX} not accepted with system {system.name!r}, which offers no "
                "group action (System.to_frame); give a predictor without the suffix"
            )
        self.framed = FramedController(system, controller)
        self.inner = make_inner(self.framed)
        self.name = f"{self.inner.name}{SUFFIX}"

    # -- what a supervisor reads of the inner predictor ---------------------------------------
    @property
    def checkpoints(self) -> list[dict[str, Any]] | None:
        """The inner predictor's checkpoints (its training ranges), if it has any."""
        ckpts: list[dict[str, Any]] | None = getattr(self.inner, "checkpoints", None)
        return ckpts

    @property
    def training_ranges(self) -> Any:
        """The inner predictor's training ranges, if it states them."""
        return getattr(self.inner, "training_ranges", None)

    def frame_states(self, x: FloatArray, p: FloatArray) -> tuple[FloatArray, FloatArray]:
        """X_k and P (m, n) as the inner predictor sees them: in X_k's frame."""
        return self.system.to_frame(x, x), self.system.to_frame(x, p)

    # -- the Predictor interface --------------------------------------------------------------
    def _enter(self, x: FloatArray) -> FloatArray:
        x = np.asarray(x, dtype=np.float64)
        self.framed.x_ref = x.copy()
        return np.asarray(self.system.to_frame(x, x), dtype=np.float64)

    def _back(self, prediction: Prediction) -> Prediction:
        x_ref = self.framed.x_ref
        wins = prediction.windows
        return Prediction(
            self.system.from_frame(x_ref, prediction.P),
            [self.system.from_frame(x_ref, w) for w in wins] if wins is not None else None,
            prediction.iterations,
        )

    def predict(
        self, x: FloatArray, k: int, history: CommandHistory, windows: bool = False
    ) -> Prediction:
        return self._back(self.inner.predict(self._enter(x), k, history, windows))

    def control(
        self, x: FloatArray, k: int, history: CommandHistory
    ) -> tuple[FloatArray, Prediction]:
        """The inner step in the frame; the commands are the same in every frame."""
        u, prediction = self.inner.control(self._enter(x), k, history)
        return u, self._back(prediction)

    def warmup(self) -> None:
        self.inner.warmup()

    def reset(self) -> None:
        self.inner.reset()
