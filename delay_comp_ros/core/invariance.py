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

A learned P_i (i >= 2) may also read the controller's reference over its window as input
channels (``reference_channels``: the pose and feed-forward of r(t) at the window's grid times,
the pose in X_k's frame), built by the same function for the frame dataset and at run time
(``FramedController.reference_features``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numba
import numpy as np

from delay_comp_ros.core import references as refs
from delay_comp_ros.core.controllers import Controller, GuidedController
from delay_comp_ros.core.delays import CommandHistory, Delays
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.predictors import Prediction, Predictor
from delay_comp_ros.core.systems import System
from delay_comp_ros.core.types import FloatArray

#: a registry name ``<predictor>_frame`` is ``<predictor>`` in the measured state's frame
SUFFIX = "_frame"
#: reference channels: (x_r, y_r, cos theta_r, sin theta_r) in X_k's frame, v_r, omega_r
N_REFERENCE = 6
#: the reference of a controller without one: the origin, at rest
_ORIGIN = np.concatenate([np.zeros(refs.IDX_KIND), refs.goal(0.0, 0.0, 0.0).encoded()])


@numba.njit(cache=True)
def _reference_table(params: FloatArray, times: FloatArray, out: FloatArray) -> None:
    """out[j] = (x_r, y_r, theta_r, v_r, omega_r) of the reference in params at times[j]."""
    for j in range(times.shape[0]):
        xr, yr, th, v, w, _ = refs.reference_at(params, times[j])
        out[j, 0], out[j, 1], out[j, 2], out[j, 3], out[j, 4] = xr, yr, th, v, w


def reference_params(controller: Any) -> FloatArray:
    """The parameter array holding the controller's reference (the guided controller's; the
    origin at rest for a controller without one)."""
    inner = getattr(controller, "inner", controller)
    if isinstance(inner, GuidedController):
        return np.asarray(inner.kappa_params, dtype=np.float64)
    return _ORIGIN


def reference_channels(
    system: System, params: FloatArray, x_ref: FloatArray, times: FloatArray
) -> FloatArray:
    """(..., T, 6): r at times (..., T) as channels, the pose in the frame of x_ref (..., n)."""
    t = np.ascontiguousarray(times, dtype=np.float64)
    table = np.empty((t.size, 5))
    _reference_table(np.ascontiguousarray(params, dtype=np.float64), t.reshape(-1), table)
    table = table.reshape(*t.shape, 5)
    z = system.to_frame(np.asarray(x_ref, dtype=np.float64)[..., None, :], table[..., :3])
    return np.stack(
        [z[..., 0], z[..., 1], np.cos(z[..., 2]), np.sin(z[..., 2]), table[..., 3], table[..., 4]],
        axis=-1,
    )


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
        self.n_reference_features = N_REFERENCE

    def __call__(self, x: FloatArray, t: FloatArray | float) -> FloatArray:
        return self.inner(self.system.from_frame(self.x_ref, x), t)

    def time_features(self, t: FloatArray | float) -> FloatArray:
        return self.inner.time_features(t)

    def reference_features(self, t: FloatArray) -> FloatArray:
        """The reference channels at times t (T,), (T, 6), in the frame of ``x_ref``."""
        return reference_channels(self.system, reference_params(self.inner), self.x_ref, t)


class FramePredictor(Predictor):
    """An inner predictor run in the frame of the measured state, its predictions mapped back."""

    def __init__(
        self,
        system: System,
        controller: Controller,
        delays: Delays,
        make_inner: Callable[[FramedController], Predictor],
        make_tracking: Callable[[FramedController], Predictor] | None = None,
    ) -> None:
        """``make_inner(framed_controller)`` builds the inner predictor (with the controller
        moved into the frame); ``make_tracking``, if given, the one used while the controller
        follows a timed reference (a path, a figure-eight), ``make_inner``'s serving goals and
        the behaviour without a reference."""
        super().__init__(system, controller, delays)
        if not system.has_frame:
            raise ConfigError(
                f"predictor: *{SUFFIX} not accepted with system {system.name!r}, which offers no "
                "group action (System.to_frame); give a predictor without the suffix"
            )
        self.framed = FramedController(system, controller)
        self.goal_inner = make_inner(self.framed)
        self.tracking_inner = make_tracking(self.framed) if make_tracking else None
        self.name = f"{self.goal_inner.name}{SUFFIX}"

    @property
    def inner(self) -> Predictor:
        """The inner predictor in charge: the tracking one while a timed reference is followed
        (where there is one), else the goal one."""
        if self.tracking_inner is not None and self.tracking():
            return self.tracking_inner
        return self.goal_inner

    def tracking(self) -> bool:
        """Whether the controller follows a timed reference now (not a goal, not none)."""
        reference = getattr(self.framed.inner, "reference", None)
        return reference is not None and not reference.is_goal

    # -- what a supervisor reads of the inner predictor ---------------------------------------
    @property
    def checkpoints(self) -> list[dict[str, Any]] | None:
        """The checkpoints of the inner predictor in charge, if it has any."""
        ckpts: list[dict[str, Any]] | None = getattr(self.inner, "checkpoints", None)
        return ckpts

    @property
    def training_ranges(self) -> Any:
        """The inner predictor's training ranges; with a tracking inner predictor, per P_i the
        union of the two models' boxes of states and commands (the region the supervisor
        builds once and checks whichever is in charge against)."""
        if self.tracking_inner is None:
            return getattr(self.inner, "training_ranges", None)
        both = [getattr(p, "checkpoints", None) for p in (self.goal_inner, self.tracking_inner)]
        if not both[0] or not both[1]:
            return None
        return [_union(a["ranges"], b["ranges"]) for a, b in zip(*both, strict=True)]

    def frame_states(self, x: FloatArray, p: FloatArray) -> tuple[FloatArray, FloatArray]:
        """X_k and P (m, n) as the inner predictor sees them: in X_k's frame."""
        return self.system.to_frame(x, x), self.system.to_frame(x, p)

    # -- the Predictor interface --------------------------------------------------------------
    def enter(self, x: FloatArray) -> FloatArray:
        """X_k in its own frame (the origin), with the controller's reference set to that frame."""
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
        return self._back(self.inner.predict(self.enter(x), k, history, windows))

    def control(
        self, x: FloatArray, k: int, history: CommandHistory
    ) -> tuple[FloatArray, Prediction]:
        """The inner step in the frame; the commands are the same in every frame."""
        u, prediction = self.inner.control(self.enter(x), k, history)
        return u, self._back(prediction)

    def warmup(self) -> None:
        for inner in self._inners():
            inner.warmup()

    def reset(self) -> None:
        for inner in self._inners():
            inner.reset()

    def retarget(self, delays: Delays) -> None:
        """The inner predictors (goal and tracking) retargeted alike."""
        for inner in self._inners():
            inner.retarget(delays)
        super().retarget(delays)

    def _inners(self) -> list[Predictor]:
        return [p for p in (self.goal_inner, self.tracking_inner) if p is not None]


def _union(a: dict[str, Any], b: dict[str, Any]) -> dict[str, list[float]]:
    """The smallest ranges holding both (states; the fields both models have)."""
    out: dict[str, list[float]] = {}
    for key, pick in (("state_min", np.minimum), ("state_max", np.maximum),
                      ("field_min", np.minimum), ("field_max", np.maximum)):  # fmt: skip
        u, v = np.asarray(a[key], dtype=np.float64), np.asarray(b[key], dtype=np.float64)
        k = min(u.size, v.size)
        out[key] = [float(x) for x in pick(u[:k], v[:k])]
    return out
