"""``delay-comp compare-learned``: the robot model against predictors learned from recordings,
on held-out recordings and in closed loops on held-out tasks (docs/learned.md)."""

from __future__ import annotations

import argparse
from pathlib import Path

from delay_comp_ros.cli.plant import add_plant_arguments, options_from_args
from delay_comp_ros.cli.provenance import command_line
from delay_comp_ros.cli.simulate import add_goal_law_arguments
from delay_comp_ros.core.errors import ConfigError


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``compare-learned``."""
    p = sub.add_parser(
        "compare-learned",
        help="unit-gain model, robot model and learned predictors: realised e_1 / e_2",
        description="Each predictor fed the held-out recordings' states and commands, then in "
        "closed loops on the figure-eight and four goals on --plant; README.md, results.json, "
        "errors.png in --out.",
    )
    add_plant_arguments(p)
    p.add_argument("--robot-model", type=Path, required=True, help="identify's robot model")
    p.add_argument(
        "--corrected", nargs="*", default=[], help="train --from-bags --base model checkpoints"
    )
    p.add_argument(
        "--data-only", nargs="*", default=[], help="train --from-bags --base none checkpoints"
    )
    p.add_argument("--heldout", type=Path, required=True, help="a folder of delay-comp record")
    p.add_argument("--dt", type=float, default=0.01, help="control step, s (0.01)")
    p.add_argument("--delays", default="0.25,0.6", help="the plant's delays, s (0.25,0.6)")
    p.add_argument("--T", type=float, default=30.0, help="closed loops, s (30)")
    add_goal_law_arguments(p)  # the closed loops' goals
    p.add_argument("--out", type=Path, required=True, help="folder for the results")
    p.set_defaults(func=run_compare)


def run_compare(args: argparse.Namespace) -> int:
    """Run both comparisons and write them."""
    from delay_comp_ros.core.registry import make_system
    from delay_comp_ros.core.robot_model import RobotModel
    from delay_comp_ros.core.scenario import Scenario
    from delay_comp_ros.studies import learned_compare, learned_report

    if not (args.heldout / "runs.json").is_file():
        raise ConfigError(
            f"heldout: {str(args.heldout)!r} has no runs.json; give a folder delay-comp record "
            "wrote (it names the task each recording drove)"
        )
    for name in ("corrected", "data_only"):
        for path in getattr(args, name):
            if not Path(path).is_file():
                raise ConfigError(f"{name}: {path!r} is not a file; give a checkpoint")
    try:
        delays = tuple(float(v) for v in args.delays.split(","))
    except ValueError:
        raise ConfigError(
            f"delays: {args.delays!r} not accepted; give numbers, e.g. 0.25,0.6"
        ) from None
    model = RobotModel.load(args.robot_model, make_system("unicycle").m)
    tolerance = tuple(args.goal_tolerance or (0.01, 1.0))  # Scenario checks it
    base = Scenario(
        dt=args.dt, T=args.T, delays=delays, goal_law=args.goal_law, goal_tolerance=tolerance
    )
    chosen = learned_compare.variants(args.corrected, args.data_only)
    options = options_from_args(args)
    print("held-out recordings:", flush=True)
    replayed = learned_compare.replay(args.heldout, chosen, model, base)
    print(learned_report.replay_table(replayed), flush=True)
    print("closed loops:", flush=True)
    rows = learned_compare.closed_loops(chosen, model, base, args.plant, options)
    header = "# Predictors learned from the robot's recordings\n\nCommand: `" + command_line() + "`"
    for path in learned_report.write(args.out, rows, replayed, header):
        print(f"wrote {path}")
    return 0
