"""On-policy loops of a dataset: closed by a neural predictor, their pairs labelled exactly.

With ``DatasetConfig.rollout`` a neural kind, the loops are closed by that network (fixed
delays: in worker processes, one per core; a delay box: a delay-generic cascade in this
process, ``BOX_ROLLOUT_BATCH`` loops at a time, each at its own delays) and the targets are the
exact operator's on the visited states and histories (DAgger-style). Loops that diverge are
left out.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from delay_comp_ros.core.controllers import Controller
from delay_comp_ros.core.delays import Delays, require_grid
from delay_comp_ros.core.environment import environment
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.registry import make_controller, make_system
from delay_comp_ros.core.systems import System
from delay_comp_ros.core.types import DIVERGED_NORM, FloatArray

if TYPE_CHECKING:
    from delay_comp_ros.core.neural.dataset import DatasetConfig

#: loops of a neural box rollout closed together (one network call per step for all of them,
#: each at its own delays)
BOX_ROLLOUT_BATCH = 16

BoxLoops = Callable[[list[Delays], FloatArray, NDArray[np.int64]], tuple[FloatArray, FloatArray]]


def box_loops(cfg: DatasetConfig, system: System, controller: Controller) -> BoxLoops:
    """(xs (B, N+1, n), us (B, N, m)) of loops from x0 (B, n), loop b at delays[b], closed by
    the delay-generic neural cascade of ``cfg.rollout`` whose box holds ``cfg.delay_box`` (in
    this process, one torch thread)."""
    from delay_comp_ros.core.neural.predictor import NeuralPredictor
    from delay_comp_ros.core.neural.rollout import mixed_delay_predict, rollout_batch

    n_steps = round(cfg.T / cfg.dt)
    models = rollout_models(cfg, system, controller)

    def neural(
        delays: list[Delays], x0: FloatArray, seeds: NDArray[np.int64]
    ) -> tuple[FloatArray, FloatArray]:
        preds = [
            NeuralPredictor(system, controller, d, kind=cfg.rollout, models=models, threads=1)
            for d in delays
        ]
        predict = mixed_delay_predict(preds)
        xs, _, us = rollout_batch(
            system, controller, delays, x0, n_steps, predict, cfg.noise, seeds
        )
        return xs, us

    return neural


def rollout_models(
    cfg: DatasetConfig, system: System, controller: Controller
) -> list[tuple[Any, dict[str, Any]]]:
    """The rollout's checkpoints (``cfg.rollout_models`` or the shipped ones), loaded once;
    ConfigError unless they are delay-generic and their box holds the data's box."""
    from delay_comp_ros.core.neural.checkpoint import box_text, load_checkpoint
    from delay_comp_ros.core.neural.predictor import default_model_paths, model_kind

    paths = default_model_paths(cfg.rollout, system.m)
    if cfg.rollout_models:
        paths = [Path(cfg.rollout_models) / p.name for p in paths]
    models = [
        load_checkpoint(
            path,
            kind=model_kind(cfg.rollout),
            system=system.name,
            controller=getattr(controller, "learned_with", controller.name),
            predictor_index=i + 1,
        )
        for i, path in enumerate(paths)
    ]
    want = [list(b) for b in cfg.delay_box]
    for path, (_, ck) in zip(paths, models, strict=True):
        box = ck.get("delay_box") or []
        covers = len(box) == len(want) and all(
            lo - 1e-9 <= a and b <= hi + 1e-9 for (lo, hi), (a, b) in zip(box, want, strict=True)
        )
        if not covers:
            held = f"covers {box_text(box)}" if box else "serves fixed delays only"
            raise ConfigError(
                f"rollout: {cfg.rollout!r} not accepted with delay box {box_text(want)}: "
                f"{str(path)!r} {held}; give a delay-generic model (fno_generic) whose box "
                "holds the data's"
            )
    return models


def diverged(xs: FloatArray) -> NDArray[np.bool_]:
    """Loops (B, N+1, n) that left |X| <= DIVERGED_NORM, as Table I counts them."""
    norms = np.linalg.norm(np.nan_to_num(xs, nan=np.inf), axis=-1)
    return np.asarray(norms.max(axis=1) > DIVERGED_NORM)


def say_left_out(count: int, total: int, rollout: str) -> None:
    """One line on stderr: how many of the loops closed by the network diverged."""
    print(
        f"dataset: {count} of {total} loops closed by {rollout} diverged; their pairs are left out",
        file=sys.stderr,
    )


def neural_loops(
    cfg: DatasetConfig, x0: FloatArray, seeds: NDArray[np.int64], bar: Any
) -> tuple[FloatArray, FloatArray]:
    """The loops closed by the neural predictor, in chunks over one process per core (one torch
    thread each: a second intra-op thread made a batched step several times slower here);
    ``bar`` counts the loops done."""
    n_traj = x0.shape[0]
    workers = max(1, min(n_traj, os.cpu_count() or 1))
    chunk = max(1, -(-n_traj // (2 * workers)))
    parts = [slice(a, a + chunk) for a in range(0, n_traj, chunk)]
    results: list[tuple[FloatArray, FloatArray]] = []
    # one BLAS thread per worker, read by the workers' BLAS at their start
    with environment(dict.fromkeys(_BLAS_THREADS, "1")):
        _pool_loops(cfg, x0, seeds, parts, workers, results, bar)
    return np.concatenate([r[0] for r in results]), np.concatenate([r[1] for r in results])


def _pool_loops(
    cfg: DatasetConfig,
    x0: FloatArray,
    seeds: NDArray[np.int64],
    parts: list[slice],
    workers: int,
    results: list[tuple[FloatArray, FloatArray]],
    bar: Any,
) -> None:
    """The loops of ``parts`` in spawned workers (in this process if they cannot start)."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    try:
        with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as pool:
            futures = [pool.submit(rollout_chunk, cfg, x0[p], seeds[p]) for p in parts]
            for future in futures:
                results.append(future.result())
                bar.update(results[-1][0].shape[0])
    except BrokenProcessPool as exc:
        # e.g. a calling script without an `if __name__ == "__main__":` guard, or one read from
        # stdin: spawned workers cannot start from it
        print(
            f"dataset: worker processes could not run ({exc}); closing the remaining loops "
            "in this process (slower)",
            file=sys.stderr,
        )
        for p in parts[len(results) :]:
            results.append(rollout_chunk(cfg, x0[p], seeds[p]))
            bar.update(results[-1][0].shape[0])


_BLAS_THREADS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def rollout_chunk(
    cfg: DatasetConfig, x0: FloatArray, seeds: NDArray[np.int64]
) -> tuple[FloatArray, FloatArray]:
    """(xs, us) of the loops from x0 closed by the configuration's neural predictor (one
    worker process, one torch thread)."""
    from delay_comp_ros.core.neural.predictor import NeuralPredictor, default_model_paths
    from delay_comp_ros.core.neural.rollout import rollout_batch

    system = make_system(cfg.system)
    controller = make_controller(cfg.controller, system)
    delays = Delays(tuple(cfg.delays), cfg.dt)
    require_grid(delays, "dataset generation")
    paths = default_model_paths(cfg.rollout, delays.m)
    if cfg.rollout_models:
        paths = [Path(cfg.rollout_models) / p.name for p in paths]
    pred = NeuralPredictor(
        system, controller, delays, kind=cfg.rollout, model_paths=list(paths), threads=1
    )

    def predict(x: FloatArray, k: int, h: FloatArray) -> FloatArray:
        return pred.predict_batch(x, k, h)[0]

    n_steps = round(cfg.T / cfg.dt)
    xs, _, us = rollout_batch(system, controller, delays, x0, n_steps, predict, cfg.noise, seeds)
    return xs, us
