"""``delay-comp varying``: delays that change while the robot drives (studies/varying.py).

Writes ``README.md`` (tables, command), ``results.json``, ``delays.png`` (true and estimated
delays) and ``realised_errors.png`` into ``--out``.
"""

from __future__ import annotations

import argparse
import math
import platform
import time
from pathlib import Path
from typing import Any

from tqdm import tqdm

from delay_comp_ros.cli.provenance import command_line
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.retargeting import RetargetConfig, parse_options
from delay_comp_ros.studies import varying, varying_report


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``varying``."""
    p = sub.add_parser(
        "varying",
        help="time-varying delays: the oracle, the estimated delays and the fixed ones (table)",
        description="A figure-eight on the kinematic plant behind a step, a ramp and a random "
        "walk of the delays: the oracle varying_exact, the exact predictor following the online "
        "delay estimate, and the exact predictor at the nominal delays; the paper scenario with "
        "the estimator on; the goal (2, 1, 0) behind the step.",
    )
    p.add_argument("--out", type=Path, default=Path("results/varying"), help="output folder")
    p.add_argument("--T", type=float, default=40.0, help="duration of each run (s)")
    p.add_argument("--dt", type=float, default=0.01, help="control step (s)")
    p.add_argument(
        "--schedules",
        default=",".join(varying.SCHEDULES),
        help=f"comma list from {', '.join(varying.SCHEDULES)}",
    )
    p.add_argument(
        "--estimator",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="an estimate_delays setting (repeatable; docs/timing.md), e.g. window=0.5 or "
        "in_flight=sent",
    )
    p.add_argument("--no-paper", action="store_true", help="skip the paper scenario")
    p.add_argument("--no-goal", action="store_true", help="skip the goal run")
    p.set_defaults(func=run_varying)


def _settings(items: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if sep and key.strip() in RetargetConfig.CHOICES:
            out[key.strip()] = value.strip()
            continue
        try:
            out[key.strip()] = float(value)
        except ValueError:
            sep = ""
        if not sep:
            raise ConfigError(f"--estimator: {item!r} not accepted; give KEY=NUMBER")
    parse_options(out)
    return out


def run_varying(args: argparse.Namespace) -> int:
    """Run the study and write its results."""
    names = tuple(s.strip() for s in str(args.schedules).split(",") if s.strip())
    unknown = [n for n in names if n not in varying.SCHEDULES]
    if unknown or not names:
        raise ConfigError(
            f"--schedules: {args.schedules!r} not accepted; give a comma list from "
            f"{', '.join(varying.SCHEDULES)}"
        )
    for flag, value in (("--T", args.T), ("--dt", args.dt)):
        if not math.isfinite(value) or value <= 0:
            raise ConfigError(f"{flag}: {value!r} not accepted; give seconds > 0")
    options = _settings(args.estimator)
    for name in names:  # every scenario is valid before anything runs
        varying.scenario(name, "oracle", args.dt, args.T)
        new = varying.SCHEDULES[name][2]
        if new >= args.T:
            reason = f"give a run past the change at {new} s"
            raise ConfigError(f"T: {args.T!r} s not accepted; {reason}")
    start = time.perf_counter()
    total = (
        len(varying.METHODS) * len(names) + (0 if args.no_paper else 1) + (0 if args.no_goal else 2)
    )
    with tqdm(total=total, desc="varying", unit="run") as bar:

        def progress(label: str) -> None:
            bar.set_postfix_str(label)
            bar.update(1)

        runs = varying.compare(names, args.dt, args.T, options or True, progress)
        paper = goal = early = None
        if not args.no_paper:
            paper = varying.paper_with_estimator(options or True)
            progress("paper scenario")
        if not args.no_goal:
            goal = varying.goal_with_step(args.dt, args.T, options or True)
            progress("goal")
            early = varying.goal_with_step(args.dt, args.T, options or True, varying.EARLY_STEP)
            progress("goal, the step while it drives")
    meta = {
        "command": command_line(),
        "wall_s": time.perf_counter() - start,
        "machine": f"{platform.machine()} {platform.processor() or platform.system()}",
        "dt": args.dt,
        "T": args.T,
        "estimator": options,
    }
    varying_report.write(args.out, runs, paper, goal, meta, early)
    print((args.out / "README.md").read_text())
    return 0
