"""The estimating predictor's prediction while an estimate drifts (``in_flight: current``):
``LineKernel`` (core/drift_exact.py, compiled) against the oracle's ``VaryingExactPredictor``
told the same line as a schedule (core/varying_sent.py), on the same calls.

The study's ramp (or walk) on the figure-eight is run once with the estimated delays
(studies/varying.py); on every step whose estimate drifts both predict from the same state
and history, one after the other. Prints the calls, the largest difference of their P (they
are the same floats: 0) and the median and 99th percentile of each one's wall time.

    python bench/drift_predict.py [--schedule ramp] [--T 20]
"""

from __future__ import annotations

import argparse
import os
import time
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from delay_comp_ros.core.delays import CommandHistory  # noqa: E402
from delay_comp_ros.core.predictors import Prediction  # noqa: E402
from delay_comp_ros.core.retargeting import EstimatingPredictor  # noqa: E402
from delay_comp_ros.core.scenario import Scenario  # noqa: E402
from delay_comp_ros.core.simulate import build, simulate  # noqa: E402
from delay_comp_ros.core.types import FloatArray  # noqa: E402
from delay_comp_ros.studies import varying  # noqa: E402


class Both(EstimatingPredictor):
    """The estimating predictor that times its line prediction against the schedule's."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.times: dict[str, list[float]] = {"line (compiled)": [], "varying_exact": []}
        self.largest = 0.0

    def predict(
        self, x: FloatArray, k: int, history: CommandHistory, windows: bool = False
    ) -> Prediction:
        """Both predictions where the estimate drifts; the line's is returned."""
        start = time.perf_counter()
        out = super().predict(x, k, history, windows)
        took = time.perf_counter() - start
        sent, scheduled, drift = self.sent, self.scheduled, self.drift()
        if sent is None or scheduled is None or not drift.any() or k < 2 * self.bound:
            return out
        self.times["line (compiled)"].append(took)
        start = time.perf_counter()
        scheduled.schedule = sent.schedule(drift, k - self.bound - 1)
        other = scheduled.predict(x, k, history)
        self.times["varying_exact"].append(time.perf_counter() - start)
        self.largest = max(self.largest, float(np.abs(other.P - out.P).max()))
        return out


def main() -> None:
    """Run once, print the figures."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    p.add_argument("--schedule", choices=("ramp", "walk"), default="ramp")
    p.add_argument("--T", type=float, default=20.0)
    args = p.parse_args()
    mapping = varying.SCHEDULES[args.schedule][0]
    scen = Scenario(reference="figure8", dt=0.01, T=args.T, delay_schedule=mapping)
    _, _, _, inner = build(scen)
    both = Both(inner)
    simulate(scen, predictor=both)
    calls, load = len(both.times["varying_exact"]), os.getloadavg()[0]
    print(
        f"{args.schedule}, T = {args.T:g} s: {calls} drifting calls, largest |P difference| "
        f"{both.largest:.3g}; load average {load:.2f}"
    )
    if not calls:
        print("  no call drifted in this run: give a longer --T (the ramp starts at 10 s)")
        return
    for name, times in both.times.items():
        ms = np.array(times) * 1e3
        print(f"  {name:16s} median {np.median(ms):.3f} ms, p99 {np.percentile(ms, 99):.3f} ms")


if __name__ == "__main__":
    main()
