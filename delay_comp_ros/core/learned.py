"""LearnedPredictor: a base predictor corrected by networks learned from the robot's recordings
(``delay-comp train --from-bags``; docs/learned.md).

Base ``model``: the exact predictor with the robot model the networks were trained beside (its
dead times and actuators), P_i = b_i corrected by net_i(history, b_i seen from X_k), where b_1 is
the base's P_1 and b_i (i >= 2) the base continued from the corrected P_{i-1} (in training: the
model from the state measured there, driven by the recorded commands).
Base ``none``: P_i = X_k corrected by net_i(history): the whole map learned from the data.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from delay_comp_ros.core.actuators import ActuatorModel
from delay_comp_ros.core.controllers import Controller
from delay_comp_ros.core.correction_features import base_features, chained, corrected, relative
from delay_comp_ros.core.delays import CommandHistory, Delays
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.neural.correction import load_corrections
from delay_comp_ros.core.predictors import ExactPredictor, Prediction, Predictor
from delay_comp_ros.core.safety import CommandLimits
from delay_comp_ros.core.systems import System
from delay_comp_ros.core.types import FloatArray


def _mlp(layers: list[tuple[FloatArray, FloatArray]], f: FloatArray) -> FloatArray:
    """tanh hidden layers, a linear output (the folded CorrectionNet)."""
    for w, b in layers[:-1]:
        f = np.tanh(f @ w + b)
    w, b = layers[-1]
    return np.asarray(f @ w + b, dtype=np.float64)


class LearnedPredictor(Predictor):
    """The base of the checkpoint (``model`` or ``none``) plus one learned correction per P_i."""

    name = "learned"

    def __init__(
        self,
        system: System,
        controller: Controller,
        delays: Delays,
        actuators: ActuatorModel | None,
        model_path: str | Path,
    ) -> None:
        super().__init__(system, controller, delays)
        meta, nets = load_corrections(model_path)
        where = f"model_paths: {str(model_path)!r}"
        if meta["system"] != system.name or len(nets) != delays.m:
            raise ConfigError(
                f"{where} was trained for {meta['system']!r} with {len(nets)} predictors; give "
                f"one trained for {system.name!r} with {delays.m}"
            )
        trained = [float(d) for d in meta["delays"]]
        if not math.isclose(meta["dt"], delays.dt) or not np.allclose(
            trained, delays.seconds, atol=1e-9
        ):
            raise ConfigError(
                f"{where} was trained at delays {trained} s, dt {meta['dt']:g} s; give the robot "
                f"model it was trained with (its delays), or train one at {list(delays.seconds)}"
            )
        self.base_kind = str(meta["base"])
        self.base: ExactPredictor | None = None
        if self.base_kind == "model":
            mine = (actuators or ActuatorModel.identity(system.m)).to_dict()
            if mine != meta["actuators"]:
                raise ConfigError(
                    f"{where} corrects the robot model {meta['robot_model']!r}; give that model "
                    f"(its actuators: {meta['actuators']})"
                )
            offset = float(meta.get("icr_offset", 0.0))  # checkpoints before it: the unicycle
            if offset != float(getattr(system, "icr_offset", 0.0)):
                raise ConfigError(
                    f"{where} corrects the robot model {meta['robot_model']!r}; give that model "
                    f"(its icr_offset: {offset!r} m)"
                )
            self.base = ExactPredictor(system, controller, delays, actuators)
        #: the robot model's actuators the base predicts with (the supervisor's fallback's)
        self.actuators = self.base.actuators if self.base is not None else None
        self.meta: dict[str, Any] = meta
        self.layers = [net.layers() for net in nets]
        self.block = int(meta.get("history_block", 1))
        self.motion_steps = int(meta.get("motion_steps", 0))
        self._measured: dict[int, FloatArray] = {}  # the states measured at recent steps

    def retarget(self, delays: Delays) -> None:
        """Refused for other delays: the networks learned these."""
        if not np.allclose(delays.seconds, self.delays.seconds, atol=1e-9):
            raise ConfigError(
                f"delays: {list(delays.seconds)} s not accepted; the learned corrections are "
                f"for {list(self.delays.seconds)} s (train again at the new delays)"
            )

    def reset(self) -> None:
        self._measured.clear()
        if self.base is not None:
            self.base.reset()

    def _recent(self, x: FloatArray, k: int) -> FloatArray | None:
        """The states measured at steps k - M .. k (M = motion_steps), (1, M + 1, n); a step
        without one (the start, a gap) holds the next one measured (no motion)."""
        if not self.motion_steps:
            return None
        self._measured[k] = x
        for old in [j for j in self._measured if j < k - self.motion_steps or j > k]:
            del self._measured[old]
        rows, held = [], x
        for j in range(k, k - self.motion_steps - 1, -1):
            held = self._measured.get(j, held)
            rows.append(held)
        return np.array(rows[::-1])[None]

    def limit_commands(self, limits: CommandLimits | None) -> None:
        if self.base is not None:
            self.base.limit_commands(limits)

    def predict(
        self, x: FloatArray, k: int, history: CommandHistory, windows: bool = False
    ) -> Prediction:
        x = np.asarray(x, dtype=np.float64)
        hist = history.window(k)[None]
        recent = self._recent(x, k)
        m = self.delays.m
        base = self.base.predict(x, k, history).P if self.base is not None else np.tile(x, (m, 1))
        p = np.empty_like(base)
        for i in range(m):
            own = base[i][None]
            if self.base is not None and i > 0:
                own = self._from_corrected(x, k, history, p[i - 1], base[i - 1], own, i)
            seen = own if self.base is not None else None
            f = base_features(self.system, hist, x[None], seen, self.block, recent)
            p[i] = corrected(self.system, own, _mlp(self.layers[i], f))[0]
        return Prediction(p)

    def _from_corrected(
        self,
        x: FloatArray,
        k: int,
        history: CommandHistory,
        previous: FloatArray,
        previous_base: FloatArray,
        own: FloatArray,
        i: int,
    ) -> FloatArray:
        """The base's P_i continued from the corrected P_{i-1}: with a group action, the base
        run from X_k moved by the map taking its P_{i-1} onto the corrected one (the commands
        in flight act the same in any frame, so its P_{i-1} is the corrected one, and the future
        commands are those the controller gives from there); else its own step moved there."""
        assert self.base is not None
        if not self.system.has_frame:
            return chained(self.system, previous[None], previous_base[None], own)
        moved = corrected(self.system, previous[None], relative(self.system, previous_base, x))
        return np.asarray(self.base.predict(moved[0], k, history).P[i][None], dtype=np.float64)


def make_learned_predictor(
    system: System,
    controller: Controller,
    delays: Delays,
    actuators: ActuatorModel | None,
    options: dict[str, Any],
) -> LearnedPredictor:
    """Registry hook: option ``model_paths``, one checkpoint of ``train --from-bags``."""
    paths = options.get("model_paths") or []
    if len(paths) != 1:
        raise ConfigError(
            f"model_paths: {len(paths)} given; the predictor 'learned' takes one file written by "
            "delay-comp train --from-bags"
        )
    return LearnedPredictor(system, controller, delays, actuators, paths[0])
