"""``delay-comp record``: seeded closed loops of a simulated robot recorded as bags, the data
``delay-comp train --from-bags`` learns a predictor from (on a real robot: the logger's bags)."""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

from delay_comp_ros.cli.plant import add_plant_arguments, options_from_args
from delay_comp_ros.cli.simulate import (
    add_goal_law_arguments,
    add_scenario_arguments,
    scenario_from_args,
)
from delay_comp_ros.core.errors import ConfigError


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``record``."""
    p = sub.add_parser(
        "record",
        help="closed loops of a simulated robot on drawn references and goals, as bags",
        description="Each run drives a drawn figure-eight, circle or goal from a drawn start "
        "with --predictor (given --robot-model) on --plant, and is written as a bag with the "
        "stack's topics (pose-only odometry, stamped commands); runs.json says what each drove.",
    )
    add_scenario_arguments(p)
    add_plant_arguments(p)
    p.add_argument("--runs", type=int, default=20, help="closed loops (default 20)")
    p.add_argument(
        "--robot-model",
        type=Path,
        default=None,
        help="the predictor's robot model (a YAML from identify --robot-model-out); the plant "
        "stays behind --delays",
    )
    p.add_argument(
        "--actuators",
        type=Path,
        default=None,
        help="YAML actuator model of the kinematic plant (the truth; docs/timing.md)",
    )
    p.add_argument(
        "--model-paths",
        nargs="+",
        default=None,
        help="the predictor's checkpoints (a neural one's P_i files, or learned's one file)",
    )
    add_goal_law_arguments(p)  # the drawn goals'
    p.add_argument("--out", type=Path, required=True, help="a new folder for the bags")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run_record)


def run_record(args: argparse.Namespace) -> int:
    """Record the runs; nothing is written on bad input."""
    from delay_comp_ros.core.robot_model import RobotModel
    from delay_comp_ros.studies.recordings import record

    if args.runs < 1:
        raise ConfigError(f"runs: {args.runs} not accepted; give an integer >= 1")
    if args.out.exists():
        raise ConfigError(f"out: {str(args.out)!r} exists; give a new folder")
    if not args.out.parent.is_dir():
        raise ConfigError(f"out: folder {str(args.out.parent)!r} does not exist; create it first")
    model_path, args.robot_model = args.robot_model, None  # the predictor's, not the plant's
    base = scenario_from_args(args)
    if args.model_paths:
        base = replace(base, options={**base.options, "model_paths": list(args.model_paths)})
    model = RobotModel.load(model_path, base.make_delays().m) if model_path is not None else None
    options = options_from_args(args)
    index = record(base, args.plant, args.out, args.runs, args.seed, options, model, not args.quiet)
    bad = [row["bag"] for row in index if not row["finite"]]
    print(f"wrote {len(index)} bags in {args.out}" + (f" (not finite: {bad})" if bad else ""))
    return 0
