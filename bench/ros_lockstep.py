"""Lockstep steps per second of the ROS stack (simulator, predictor, logger as 3 processes).

Runs ``delay-comp run`` on the paper scenario (exact predictor, dt = 1 ms) and prints one row
per run: steps, wall time of the stepping loop, steps/s, the predictor's mean time per step.
Goal (issue 3): >= 1000 steps/s, i.e. a 10 s episode in <= 10 s wall. The figures depend on the
load of the machine: the 1-minute load average is printed beside them.

    python bench/ros_lockstep.py [--T 10] [--repeats 2] [--without-logger]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

GOAL = 1000.0


def run_once(T: float, logger: bool, workdir: Path) -> dict[str, Any]:  # noqa: N803
    """One ``delay-comp run`` episode; its JSON summary."""
    out = workdir / "summary.json"
    cmd = [
        sys.executable,
        "-m",
        "delay_comp_ros.cli",
        "run",
        "--T",
        str(T),
        "--json",
        str(out),
        "--bag-dir",
        str(workdir / "bags"),
    ]
    if not logger:
        cmd.append("--no-logger")
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120 + 20 * T)
    if proc.returncode != 0:
        raise SystemExit(f"run failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}")
    summary: dict[str, Any] = json.loads(out.read_text())
    return summary


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--T", type=float, default=10.0, help="episode length, s (default 10)")
    parser.add_argument("--repeats", type=int, default=2, help="runs per configuration")
    parser.add_argument(
        "--without-logger", action="store_true", help="also run the 2-process stack (no bag)"
    )
    args = parser.parse_args()
    configs = [("3 processes (logger on)", True)]
    if args.without_logger:
        configs.append(("2 processes (no logger)", False))
    print(f"lockstep ROS stack, paper scenario, exact predictor, dt = 1 ms, T = {args.T:g} s")
    print(
        f"{'configuration':<26}{'steps':>7}{'wall s':>9}{'steps/s':>9}{'rtt ms':>8}{'pred ms':>9}"
        f"{'load':>6}  goal >= {GOAL:.0f} steps/s"
    )
    best = 0.0
    with tempfile.TemporaryDirectory(prefix="bench_ros_") as tmp:
        for label, logger in configs:
            for _ in range(args.repeats):
                s = run_once(args.T, logger, Path(tmp))
                load = os.getloadavg()[0]
                compute = s.get("compute_ms_mean")
                rate = s["steps_per_s"]
                best = max(best, rate) if logger else best
                rtt = s.get("round_trip_ms_mean", float("nan"))
                print(
                    f"{label:<26}{s['steps']:>7}{s['wall_s']:>9.3f}{rate:>9.0f}{rtt:>8.3f}"
                    f"{compute if compute is not None else float('nan'):>9.4f}{load:>6.2f}"
                    f"  {'ok' if rate >= GOAL else 'below goal'}"
                )
    print(f"best 3-process rate: {best:.0f} steps/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
