"""ms per neural step of the FNO cascade (predict_batch: P_1, then P_2 from P_1(1)) for a batch
of B states and histories, today's torch path beside the compiled kernel, on one torch thread.

    .venv/bin/python bench/neural_step.py [--batches 1,10,50] [--repeats 5] [--samples 200]
                                          [--predictor fno] [--nx 101]

Both paths run in one process, alternating within every repeat; each cell is the median over
repeats of the per-repeat median, with the range over repeats in brackets, and the ratio is the
median of the per-repeat ratios. The load average is printed beside the table.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import numpy as np
import torch

from delay_comp_ros.core.delays import Delays
from delay_comp_ros.core.neural.fno_inference import FNOInference
from delay_comp_ros.core.neural.predictor import NeuralPredictor
from delay_comp_ros.core.registry import make_controller, make_system


def step_ms(pred: NeuralPredictor, b: int, samples: int, rng: np.random.Generator) -> float:
    """Median ms of predict_batch over ``samples`` calls at batch b (seeded states, histories)."""
    k = pred.delays.max_steps + 5
    x = rng.uniform(0.5, 1.2, (b, pred.system.n))
    hist = rng.uniform(-1.0, 1.0, (b, pred.delays.max_steps, pred.delays.m))
    for _ in range(5):
        pred.predict_batch(x, k, hist)
    times = []
    for _ in range(samples):
        t0 = time.perf_counter()
        pred.predict_batch(x, k, hist)
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def cell(values: list[float]) -> str:
    return f"{statistics.median(values):.3f} [{min(values):.3f}-{max(values):.3f}]"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batches", default="1,10,50")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--samples", type=int, default=200)
    ap.add_argument("--predictor", default="fno")
    ap.add_argument("--nx", type=int, default=101)
    args = ap.parse_args(argv)
    batches = [int(b) for b in args.batches.split(",")]
    system, controller = make_system("unicycle"), make_controller("pomet")
    pred = NeuralPredictor(
        system, controller, Delays((0.25, 0.6), 1e-3), args.predictor, nx=args.nx, threads=1
    )
    fast = [f for f in pred.fast if isinstance(f, FNOInference)]
    kernels = [f.kernel for f in fast]
    if len(fast) != len(pred.fast) or any(k is None for k in kernels):
        print("neural_step: the compiled FNO path is not available here", file=sys.stderr)
        return 1
    times: dict[tuple[int, str], list[float]] = {}
    rng = np.random.default_rng(0)
    for rep in range(args.repeats):
        for b in batches:
            for path in ("torch", "compiled"):
                for f, kern in zip(fast, kernels, strict=True):
                    f.kernel = kern if path == "compiled" else None
                times.setdefault((b, path), []).append(step_ms(pred, b, args.samples, rng))
        print(f"repeat {rep + 1}/{args.repeats} done", file=sys.stderr, flush=True)
    load = " / ".join(f"{v:.2f}" for v in os.getloadavg())
    print(
        f"{args.predictor}, NX {args.nx}, torch threads {torch.get_num_threads()}, "
        f"{args.repeats} repeats x {args.samples} calls; load average {load}"
    )
    print(
        "| B | torch path, ms per step | compiled, ms per step | ratio | compiled, ms per state |"
    )
    print("|---|---|---|---|---|")
    for b in batches:
        old, new = times[(b, "torch")], times[(b, "compiled")]
        ratio = statistics.median(o / n for o, n in zip(old, new, strict=True))
        print(
            f"| {b} | {cell(old)} | {cell(new)} | {ratio:.2f} | {statistics.median(new) / b:.4f} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
