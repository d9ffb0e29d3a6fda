"""NeuralPredictor: the learned cascade behind the Predictor interface of ``exact``.

P_1 from the measured X_k and the commands in flight, then P_i from P_{i-1}(1) (continuity
enforced: the next window starts exactly where the previous one ends), each window's inputs
sampled from the command history onto the model grid by zero-order hold, or by cell average
for checkpoints whose ``input_resampling`` is "average" (see ``grids``; checkpoints without the
field keep point sampling), the time channels along the window for i >= 2, then the reference
channels for checkpoints with ``reference_features`` (the controller's
``reference_features(times)``: a ``FramedController``, core/invariance.py). Only P_i(1) is
computed unless windows are asked.

A delay-generic cascade (``fno_generic``: checkpoints with a ``delay_box``) serves any delays
inside its box: the windows, their lengths phi (a model input) and the history rows follow the
delays asked; delays outside the box are refused with the box in the message.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from delay_comp_ros.core.controllers import Controller
from delay_comp_ros.core.delays import CommandHistory, Delays
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.neural import grids
from delay_comp_ros.core.neural.checkpoint import check_compatible, load_checkpoint
from delay_comp_ros.core.neural.models import KINDS, FastInference, OperatorModel, fast_inference
from delay_comp_ros.core.predictors import Prediction, Predictor
from delay_comp_ros.core.systems import System
from delay_comp_ros.core.types import FloatArray

MODELS_DIR = Path(__file__).resolve().parents[2] / "models"
#: delay-generic predictors: name -> model kind (checkpoints ``{name}_p{i}.pt``)
GENERIC = {"fno_generic": "fno"}
NAMES = (*KINDS, *GENERIC)


def model_kind(name: str) -> str:
    """The model kind behind a neural predictor's name (fno_generic -> fno)."""
    return GENERIC.get(name, name)


def default_model_paths(kind: str, m: int) -> list[Path]:
    """The shipped checkpoints of ``kind``: delay_comp_ros/models/{kind}_p{i}.pt."""
    return [MODELS_DIR / f"{kind}_p{i}.pt" for i in range(1, m + 1)]


class NeuralPredictor(Predictor):
    """m learned operators in cascade (one checkpoint per predictor P_i)."""

    def __init__(
        self,
        system: System,
        controller: Controller,
        delays: Delays,
        kind: str = "fno",
        model_paths: list[str | Path] | None = None,
        nx: int | None = None,
        models: list[tuple[OperatorModel, dict[str, Any]]] | None = None,
        threads: int | None = 1,
    ) -> None:
        """Load one checkpoint per predictor (default: the shipped ones), or take ``models``
        as (model, checkpoint-like dict) pairs already in memory; nx: grid (default the model's)."""
        super().__init__(system, controller, delays)
        if threads is not None:
            # process-wide: batch-1 steps are a chain of small operations, and extra intra-op
            # threads only add wake-up latency (up to 100x slower on a loaded machine)
            if not (isinstance(threads, int) and threads >= 1):
                raise ConfigError(f"threads: {threads!r} not accepted; give an integer >= 1")
            torch.set_num_threads(threads)
        if kind not in NAMES:
            raise ConfigError(
                f"predictor: {kind!r} is not a neural predictor; accepted: {', '.join(NAMES)}"
            )
        self.name = kind
        paths = (
            [Path(p) for p in model_paths] if model_paths else default_model_paths(kind, delays.m)
        )
        if len(models or paths) != delays.m:
            raise ConfigError(
                f"model_paths: {len(models or paths)} given; {delays.m} needed, one per "
                f"predictor P_i"
            )
        if models is None:
            models = [
                load_checkpoint(
                    path,
                    kind=model_kind(kind),
                    system=system.name,
                    controller=getattr(controller, "learned_with", controller.name),
                    delays=delays.seconds,
                    predictor_index=i + 1,
                    nx=nx,
                )
                for i, path in enumerate(paths)
            ]
        self.models: list[OperatorModel] = [mdl for mdl, _ in models]
        self.checkpoints: list[dict[str, Any]] = [ck for _, ck in models]
        self.paths = paths
        self.nx = nx or self.models[0].nx
        self._setup()
        self._fit_delays()

    def retarget(self, delays: Delays, *, allow_other_delays: bool = False) -> None:
        """Windows, phi and history rows at ``delays`` (the networks are kept); ConfigError for
        delays the checkpoints do not cover (outside a delay-generic box, or other than the
        training delays) unless ``allow_other_delays``."""
        for path, ckpt in zip(self.paths, self.checkpoints, strict=False):
            if not allow_other_delays and ("delays" in ckpt or ckpt.get("delay_box")):
                check_compatible(ckpt, path, delays=delays.seconds)
        super().retarget(delays)
        self._fit_delays()

    def _setup(self) -> None:
        nx = self.nx
        self.fast: list[FastInference] = [fast_inference(mdl, nx) for mdl in self.models]
        self.s = np.linspace(0.0, 1.0, nx)
        self.n_tf = [int(c.get("time_features", 0)) for c in self.checkpoints]
        # reference channels (models trained in the frame with them; older checkpoints: none)
        self.n_rf = [int(c.get("reference_features", 0)) for c in self.checkpoints]
        self.reference_features: Callable[[FloatArray], FloatArray] | None = getattr(
            self.controller, "reference_features", None
        )
        if any(self.n_rf) and self.reference_features is None:
            raise ConfigError(
                f"model: {str(self.paths[self.n_rf.index(max(self.n_rf))])!r} reads the "
                "reference as input channels, built in the measured state's frame; give the "
                "predictor with the suffix _frame"
            )
        self.resampling = [
            grids.check_resampling(str(c.get("input_resampling", "point")))
            for c in self.checkpoints
        ]
        for i, mdl in enumerate(self.models):
            want = (self.delays.m - i) + self.n_tf[i] + self.n_rf[i]
            if mdl.c != want:
                raise ConfigError(
                    f"model: {str(self.paths[i])!r} reads {mdl.c} input channels, "
                    f"P_{i + 1} of this system gives {want}"
                )

    def _fit_delays(self) -> None:
        steps, dt, nx, m = self.delays.steps, self.delays.dt, self.nx, self.delays.m
        self.rows = [grids.history_rows(steps, i, nx) for i in range(m)]
        self.cols = [np.arange(i, m) for i in range(m)]
        self.bounds = [grids.window_bounds(steps, i) for i in range(m)]
        self.phi = [(hi - lo) * dt for lo, hi in self.bounds]
        self.phi_t = [torch.tensor([p], dtype=torch.float32) for p in self.phi]
        self.avg = [
            grids.average_matrix(lo, hi, nx).T if mode == "average" else None
            for (lo, hi), mode in zip(self.bounds, self.resampling, strict=True)
        ]
        self.slices = [grids.history_slices(steps, i) for i in range(m)]

    @property
    def delay_box(self) -> list[list[float]] | None:
        """The box of delays the models cover (delay-generic checkpoints), else None."""
        box = self.checkpoints[0].get("delay_box") if self.checkpoints else None
        return [list(b) for b in box] if box else None

    @property
    def ranges(self) -> list[dict[str, list[float]]]:
        """Training ranges (states, input fields) of each predictor's model, for supervision."""
        return [dict(c["ranges"]) for c in self.checkpoints]

    def parameter_count(self) -> int:
        """Parameters of all the cascade's models."""
        return sum(int(c["parameter_count"]) for c in self.checkpoints)

    def fields(self, i: int, t0: float, hist: FloatArray) -> FloatArray:
        """Model input fields of window i, (B, NX, c), from histories (B, d_m, m)."""
        avg = self.avg[i]
        if avg is None:
            f = hist[:, self.rows[i], self.cols[i]]
        else:
            f = np.stack(
                [
                    hist[:, a:b, ll] @ avg
                    for ll, (a, b) in zip(self.cols[i], self.slices[i], strict=True)
                ],
                axis=2,
            )
        if self.n_tf[i]:
            lo = self.bounds[i][0]
            tf = self.controller.time_features(t0 + lo * self.delays.dt + self.s * self.phi[i])
            f = np.concatenate([f, np.broadcast_to(tf, (f.shape[0], *tf.shape))], axis=2)
        if self.n_rf[i] and self.reference_features is not None:
            times = t0 + self.bounds[i][0] * self.delays.dt + self.s * self.phi[i]
            rf = self.reference_features(times)
            f = np.concatenate([f, np.broadcast_to(rf, (f.shape[0], *rf.shape))], axis=2)
        return f

    def predict_batch(
        self, x: FloatArray, k: int, hist: FloatArray, windows: bool = False
    ) -> tuple[FloatArray, list[FloatArray] | None]:
        """P (B, m, n) for states x (B, n) at step k and histories (B, d_m, m); windows on the
        dt grid (B, d_i - d_{i-1} + 1, n) per predictor if asked. (The folded weights carry no
        autograd state, so no inference-mode context is needed.)"""
        t0 = k * self.delays.dt
        q = torch.from_numpy(np.asarray(x, dtype=np.float32).reshape(-1, self.system.n))
        b = q.shape[0]
        p = np.empty((b, self.delays.m, self.system.n))
        wins: list[FloatArray] = []
        q64 = np.asarray(x, dtype=np.float64).reshape(b, -1)
        for i, fast in enumerate(self.fast):
            f = torch.from_numpy(np.ascontiguousarray(self.fields(i, t0, hist), dtype=np.float32))
            phi = self.phi_t[i].expand(b)
            out = fast(q, f, phi, endpoint=not windows)
            if windows:
                lo, hi = self.bounds[i]
                traj = grids.grid_to_steps(out.numpy().astype(np.float64), hi - lo + 1)
                traj[:, 0] = q64
                wins.append(traj)
                end = out[:, -1]
            else:
                end = out
            p[:, i] = end.numpy()
            q64 = p[:, i]
            q = end
        return p, (wins if windows else None)

    def predict(
        self, x: FloatArray, k: int, history: CommandHistory, windows: bool = False
    ) -> Prediction:
        hist = history.window(k)[None]
        p, wins = self.predict_batch(np.asarray(x, dtype=np.float64)[None], k, hist, windows)
        return Prediction(p[0], [w[0] for w in wins] if wins is not None else None)


def make_neural_predictor(
    name: str, system: System, controller: Controller, delays: Delays, **options: Any
) -> NeuralPredictor:
    """Registry hook: options ``model_paths`` (one per P_i), ``nx`` (grid), ``threads`` (torch
    intra-op threads, default 1); others ignored."""
    return NeuralPredictor(
        system,
        controller,
        delays,
        kind=name,
        model_paths=options.get("model_paths"),
        threads=options.get("threads", 1),
        nx=options.get("nx"),
    )
