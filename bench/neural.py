"""ms per control step (P_1 then P_2, then the commands), batch 1, for the neural predictors
beside ``exact``, at 1 and 2 threads and grids of 101, 201, 1001, 2001 points per window.

    .venv/bin/python bench/neural.py [--samples 300] [--grids 101,201,1001,2001] [--kinds ...]

fno and deeponet_compact run the shipped models at each grid (the FNO's weights are per mode,
the compact DeepONet resamples its inputs onto its sensors); the paper's DeepONet is tied to its
grid, so at grids other than 101 a model of the same architecture with random weights is timed.
exact runs at dt = D_1 / (NX - 1), i.e. NX points on its first window.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from typing import Any

import numpy as np
import torch

from delay_comp_ros.core.controllers import Controller
from delay_comp_ros.core.delays import CommandHistory, Delays
from delay_comp_ros.core.neural.models import DeepONetPaper, OperatorModel
from delay_comp_ros.core.neural.predictor import NeuralPredictor
from delay_comp_ros.core.predictors import Predictor
from delay_comp_ros.core.registry import make_controller, make_predictor, make_system
from delay_comp_ros.core.systems import System


def history(delays: Delays, k: int, rng: np.random.Generator) -> CommandHistory:
    h = CommandHistory(delays, np.zeros(delays.m))
    for j in range(k):
        h.record(j, [0.5 * np.sin(0.01 * j) + 0.05 * rng.standard_normal(), 0.3])
    return h


def time_steps(pred: Predictor, delays: Delays, samples: int, budget_s: float = 3.0) -> float:
    """Median ms of pred.control over up to `samples` calls (stops after budget_s)."""
    rng = np.random.default_rng(0)
    k = delays.max_steps + 5
    h = history(delays, k, rng)
    x = np.array([1.0, 0.9, 1.1])
    for _ in range(5):
        pred.control(x, k, h)
    times = []
    start = time.perf_counter()
    for _ in range(samples):
        t0 = time.perf_counter()
        pred.control(x + 0.01 * rng.standard_normal(3), k, h)
        times.append(time.perf_counter() - t0)
        if time.perf_counter() - start > budget_s and len(times) >= 20:
            break
    return 1e3 * statistics.median(times)


def neural(
    kind: str, nx: int, system: System, controller: Controller, delays: Delays
) -> NeuralPredictor:
    """The shipped model of ``kind`` at nx points; the paper's DeepONet off 101: random weights."""
    if kind == "deeponet" and nx != 101:
        shipped = NeuralPredictor(system, controller, delays, kind)
        models: list[tuple[OperatorModel, dict[str, Any]]] = []
        for model, ckpt in zip(shipped.models, shipped.checkpoints, strict=True):
            fresh = DeepONetPaper(model.n, model.c, nx)
            fresh.eval()
            models.append((fresh, {**ckpt, "nx": nx}))
        return NeuralPredictor(system, controller, delays, kind, nx=nx, models=models)
    return NeuralPredictor(system, controller, delays, kind, nx=nx)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=300)
    ap.add_argument("--grids", default="101,201,1001,2001")
    ap.add_argument("--kinds", default="exact,fno,deeponet,deeponet_compact")
    ap.add_argument("--threads", default="1,2")
    args = ap.parse_args(argv)
    grids = [int(g) for g in args.grids.split(",")]
    kinds = args.kinds.split(",")
    threads = [int(t) for t in args.threads.split(",")]
    system, controller = make_system("unicycle"), make_controller("pomet")
    base = Delays((0.25, 0.6), 1e-3)
    rows = []
    for kind in kinds:
        for nx in grids:
            if kind == "exact":
                pred: Predictor = make_predictor(
                    "exact", system, controller, Delays((0.25, 0.6), 0.25 / (nx - 1))
                )
                delays = pred.delays
            else:
                pred, delays = neural(kind, nx, system, controller, base), base
            cells = []
            for nt in threads:
                torch.set_num_threads(nt)
                cells.append(time_steps(pred, delays, args.samples))
            rows.append((kind, nx, cells))
            print(
                f"{kind:18s} NX {nx:5d}: " + "  ".join(f"{c:8.3f} ms" for c in cells),
                file=sys.stderr,
                flush=True,
            )
    head = "| predictor | " + " | ".join(f"NX {g} ({t} thr)" for g in grids for t in threads) + " |"
    print(head)
    print("|" + "---|" * (head.count("|") - 1))
    for kind in kinds:
        cells = [c for k, _, cs in rows if k == kind for c in cs]
        print(f"| {kind} | " + " | ".join(f"{c:.3f}" for c in cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
