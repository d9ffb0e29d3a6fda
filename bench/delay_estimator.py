"""The online delay estimator's cost per control step (core/delay_estimator.py).

For each dt a figure-eight closed loop is run once (exact predictor, D = (0.25, 0.6) s) and its
commands and states are fed to a DelayEstimator step by step, as EstimatingPredictor feeds it:
``command`` (the command of the step before), ``measure`` (the inputs measured over it, from two
poses) and ``update`` (the fit). Prints one row per dt: the median and the 99th percentile of
each call's wall time and of their sum per step (one thread, ``--repeats`` passes, the first
window of every pass left out), and the estimator's lag count N.

    python bench/delay_estimator.py [--dt 0.01 0.001] [--T 20] [--repeats 3] [--max-delay 1.0]
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from delay_comp_ros.core.delay_estimator import (  # noqa: E402
    DelayEstimator,
    EstimatorConfig,
    unicycle_inputs,
)
from delay_comp_ros.core.scenario import Scenario  # noqa: E402
from delay_comp_ros.core.simulate import simulate  # noqa: E402


def measure(dt: float, duration: float, repeats: int, max_delay: float) -> dict[str, float]:
    """Per-call times (microseconds) at step dt."""
    run = simulate(Scenario(reference="figure8", dt=dt, T=duration))
    config = EstimatorConfig(max_delay=max_delay)
    times: dict[str, list[float]] = {"command": [], "measure": [], "update": [], "step": []}
    clock = time.perf_counter
    lags = 0
    for _ in range(repeats):
        est = DelayEstimator(dt, (0.25, 0.6), config)
        lags = est.lags
        for k in range(1, run.u.shape[0] + 1):
            a = clock()
            est.command(k - 1, run.u[k - 1])
            b = clock()
            est.measure(k - 1, unicycle_inputs(run.x[k - 1], run.x[k], dt))
            c = clock()
            est.update(k)
            d = clock()
            if k > est.rows:
                for key, value in (("command", b - a), ("measure", c - b), ("update", d - c)):
                    times[key].append(value * 1e6)
                times["step"].append((d - a) * 1e6)
    out: dict[str, float] = {"lags": float(lags)}
    for key, values in times.items():
        out[f"{key}_median"] = float(np.median(values))
        out[f"{key}_p99"] = float(np.percentile(values, 99))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dt", type=float, nargs="+", default=[0.01, 0.001])
    parser.add_argument("--T", type=float, default=20.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--max-delay", type=float, default=1.0)
    args = parser.parse_args()
    print("| dt (s) | lags N | command (us) | measure (us) | update (us) | per step: median (us) "
          "| per step: p99 (us) | share of the tick (p99) |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")
    for dt in args.dt:
        r = measure(dt, args.T, args.repeats, args.max_delay)
        print(
            f"| {dt:g} | {r['lags']:.0f} | {r['command_median']:.1f} | {r['measure_median']:.1f} "
            f"| {r['update_median']:.1f} | {r['step_median']:.1f} | {r['step_p99']:.1f} | "
            f"{r['step_p99'] * 1e-6 / dt * 100:.1f} % |"
        )


if __name__ == "__main__":
    main()
