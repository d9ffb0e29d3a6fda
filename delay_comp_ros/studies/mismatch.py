"""Delay mismatch: the plant's true delays differ from the ones the predictor assumes.

Two studies on a grid of relative delay changes ``(s_1, ..., s_m)`` (``D_i -> (1 + s_i) D_i``,
rounded to a whole number of steps; the actual delays are reported):

* **mismatch**: the predictor assumes the nominal delays, the plant has the changed ones. Per
  cell: trajectory L2 (SPEC §5), its ratio to the matched cell, and the realised prediction
  error e_i,k = |P_i,k - X_{k+d_i}| at the horizon the predictor assumes (d_i nominal).
* **generalisation** (neural predictors): the predictor assumes the changed delays, which are
  not the ones it was trained at, and the plant has them too; compared with ``exact`` at the
  same delays. This asks whether a model that takes phi as an input serves other delays.

The grid and the per-cell results are in ``mismatch_cells``, the tables and figures in
``mismatch_report``. ``exact`` runs batched (compiled, all initial states at once); the other
predictors run step by step with ``simulate``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from delay_comp_ros.core import defaults
from delay_comp_ros.core.controllers import Controller
from delay_comp_ros.core.delays import Delays
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.metrics import trajectory_l2
from delay_comp_ros.core.predictors import Predictor
from delay_comp_ros.core.registry import (
    NEURAL_PREDICTORS,
    make_controller,
    make_predictor,
    make_system,
)
from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import simulate, simulate_batch
from delay_comp_ros.core.systems import System
from delay_comp_ros.core.types import FloatArray
from delay_comp_ros.studies.mismatch_cells import Cell, CellResult, relative_to_matched

DEFAULT_SCALES = (-0.4, -0.2, 0.0, 0.2, 0.4)
#: option of a neural predictor in a study: assume delays other than the training ones
ALLOW_OTHER_DELAYS = "allow_other_delays"


@dataclass
class StudyConfig:
    """What a study runs: the scenario, the initial states, and the grid per predictor."""

    system: str = "unicycle"
    delays: tuple[float, ...] | None = None
    dt: float = defaults.DT
    T: float = defaults.T
    x0: tuple[tuple[float, ...], ...] = ()
    noise: float = 0.0
    seed: int = 0
    dx: float = defaults.DX
    threads: int = 1  # torch threads of the neural predictors
    options: dict[str, dict[str, Any]] = field(default_factory=dict)  # per predictor

    def scenario(
        self, predictor: str, delays: tuple[float, ...], x0: tuple[float, ...], seed: int
    ) -> Scenario:
        """The closed loop of one initial state for one predictor."""
        return Scenario(
            system=self.system,
            predictor=predictor,
            delays=delays,
            dt=self.dt,
            T=self.T,
            x0=x0,
            noise=self.noise,
            seed=seed,
            dx=self.dx,
            options=dict(self.options.get(predictor, {})),
        )


class Study:
    """Runs predictors on cells; parts are built once."""

    def __init__(self, cfg: StudyConfig) -> None:
        self.cfg = cfg
        self.system: System = make_system(cfg.system)
        self.controller: Controller = make_controller(None, self.system)
        self.nominal = Delays(cfg.delays or self.system.default_delays, cfg.dt)
        self.x0 = np.asarray(cfg.x0 or (self.system.default_x0,), dtype=np.float64)
        self.seeds = cfg.seed + np.arange(self.x0.shape[0])
        self.n_steps = round(cfg.T / cfg.dt)

    def _exact(self, assumed: Delays, plant: Delays) -> tuple[FloatArray, FloatArray]:
        r = simulate_batch(
            self.system,
            self.controller,
            assumed,
            self.x0,
            self.n_steps,
            self.cfg.noise,
            self.seeds,
            plant_delays=plant,
        )
        return r.x, r.P

    def _stepwise(
        self, name: str, predictor: Predictor, assumed: Delays, plant: Delays
    ) -> tuple[FloatArray, FloatArray]:
        xs, ps = [], []
        for x0, seed in zip(self.x0, self.seeds, strict=True):
            # the scenario names exact: simulate builds its (cheap) default predictor too, and
            # a neural one at other delays would be refused there; ``predictor`` is what runs
            scen = self.cfg.scenario("exact", assumed.seconds, tuple(x0.tolist()), int(seed))
            r = simulate(scen, predictor=predictor, plant_delays=plant)
            xs.append(r.x)
            ps.append(r.P)
        return np.stack(xs), np.stack(ps)

    def predictor(self, name: str, assumed: Delays) -> Predictor:
        """A predictor assuming these delays (options from the config).

        A neural predictor refuses delays other than its training ones unless its options set
        ``allow_other_delays`` (see ``neural_at_other_delays``).
        """
        opts = {"dx": self.cfg.dx, **self.cfg.options.get(name, {})}
        if name in NEURAL_PREDICTORS:
            import torch

            torch.set_num_threads(self.cfg.threads)  # more threads than cores: much slower
        if opts.pop(ALLOW_OTHER_DELAYS, False) and name in NEURAL_PREDICTORS:
            return neural_at_other_delays(
                name, self.system, self.controller, assumed, opts.get("model_paths"), opts.get("nx")
            )
        return make_predictor(name, self.system, self.controller, assumed, **opts)

    def run(
        self, name: str, assumed: Delays, plant: Delays, predictor: Predictor | None = None
    ) -> tuple[FloatArray, FloatArray, float]:
        """States (B, N+1, n), predictions (B, N, m, n) and wall time of one cell."""
        start = time.perf_counter()
        if name == "exact":
            xs, ps = self._exact(assumed, plant)
        else:
            xs, ps = self._stepwise(
                name, predictor or self.predictor(name, assumed), assumed, plant
            )
        return xs, ps, time.perf_counter() - start

    def mismatch(
        self, name: str, cells: Sequence[Cell], progress: Callable[[], None] | None = None
    ) -> list[CellResult]:
        """Predictor ``name`` assumes the nominal delays; the plant has each cell's."""
        pred = None if name == "exact" else self.predictor(name, self.nominal)
        out = []
        for cell in cells:
            res = CellResult(name, cell.scales, cell.delays, self.nominal.seconds, note=cell.note)
            if cell.delays is not None:
                plant = Delays(cell.delays, self.cfg.dt)
                xs, ps, res.wall_time_s = self.run(name, self.nominal, plant, pred)
                res.fill(xs, ps, self.nominal.steps, self.cfg.dt)
            out.append(res)
            if progress:
                progress()
        relative_to_matched(out)
        return out

    def generalisation(
        self, name: str, cells: Sequence[Cell], progress: Callable[[], None] | None = None
    ) -> list[CellResult]:
        """Predictor ``name`` assumes each cell's delays and the plant has them (vs exact)."""
        out = []
        for cell in cells:
            res = CellResult(name, cell.scales, cell.delays, cell.delays or (), note=cell.note)
            if cell.delays is not None:
                delays = Delays(cell.delays, self.cfg.dt)
                try:
                    pred = self.predictor(name, delays)
                except ConfigError as exc:
                    res.note = f"refused: {exc}"
                    out.append(res)
                    continue
                xs, ps, res.wall_time_s = self.run(name, delays, delays, pred)
                res.fill(xs, ps, delays.steps, self.cfg.dt)
                ex, _, _ = self.run("exact", delays, delays)
                res.reference_l2 = float(np.mean([trajectory_l2(x, self.cfg.dt) for x in ex]))
                res.l2_rel = res.l2 / res.reference_l2
            out.append(res)
            if progress:
                progress()
        return out


def neural_at_other_delays(
    name: str,
    system: System,
    controller: Controller,
    delays: Delays,
    model_paths: Sequence[str | Path] | None = None,
    nx: int | None = None,
) -> Predictor:
    """Opt-in: a neural cascade asked to predict at delays other than its training ones.

    The checkpoints are loaded and checked at the delays they were trained at (system,
    controller, predictor index, grid); the predictor is then re-targeted to ``delays``: its
    windows, their lengths phi (a model input), the history rows and the time channels follow
    the new delays. Whether the models still predict well there is what the study measures.
    A delay-generic cascade (checkpoints with a ``delay_box``) is built at ``delays`` directly,
    and refuses delays outside its box (ConfigError).
    """
    from delay_comp_ros.core.neural.checkpoint import read_checkpoint
    from delay_comp_ros.core.neural.predictor import NeuralPredictor, default_model_paths

    paths = [Path(p) for p in model_paths] if model_paths else default_model_paths(name, delays.m)
    first = read_checkpoint(paths[0])
    if first.get("delay_box"):  # a delay-generic model: at these delays if inside its box
        return NeuralPredictor(
            system, controller, delays, kind=name, model_paths=list(paths), nx=nx
        )
    trained = Delays(tuple(float(d) for d in first["delays"]), delays.dt)
    pred = NeuralPredictor(system, controller, trained, kind=name, model_paths=list(paths), nx=nx)
    if trained.steps != delays.steps:
        pred.retarget(delays, allow_other_delays=True)
    return pred
