"""``delay-comp physics``: the predictors on the kinematic plant and on the physics robot."""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

from delay_comp_ros.cli.plant import add_plant_arguments, options_from_args
from delay_comp_ros.cli.provenance import command_line
from delay_comp_ros.cli.simulate import (
    add_reference_arguments,
    add_scenario_arguments,
    scenario_from_args,
)
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.registry import PREDICTORS
from delay_comp_ros.core.supervisor import SupervisorConfig
from delay_comp_ros.physics.plants import PLANTS
from delay_comp_ros.studies import physics, physics_report


def _names(text: str) -> list[str]:
    return [v for v in text.replace(",", " ").split() if v]


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``physics``."""
    p = sub.add_parser(
        "physics",
        help="the predictors on the kinematic plant and on a physics-engine robot (table)",
        description="Closed loops of each predictor and of the delay-free loop on each plant: "
        "trajectory L2, final |X|, realised prediction errors; the physics plant's speed; the "
        "supervisor at its default bound and at the bound measured on the physics plant.",
    )
    add_scenario_arguments(p)
    add_reference_arguments(p)
    add_plant_arguments(p, plant=False)
    p.add_argument(
        "--predictors",
        type=_names,
        default=list(physics.PREDICTORS),
        help=f"rows, e.g. 'exact,fno' (default {','.join(physics.PREDICTORS)})",
    )
    p.add_argument(
        "--plants",
        type=_names,
        default=list(physics.PLANTS),
        help=f"columns: {', '.join(PLANTS)} (default both)",
    )
    p.add_argument(
        "--speed-T",
        type=float,
        default=5.0,
        help="s simulated at dt = 1 ms for the speed figure (0 = skip; default 5)",
    )
    p.add_argument(
        "--supervised",
        default="fno",
        help="primary predictor of the supervision rows ('' = skip; default fno)",
    )
    p.add_argument(
        "--speed-only", action="store_true", help="only the speed figure (speed.json in --out)"
    )
    p.add_argument(
        "--robot-model",
        type=Path,
        default=None,
        help="the exact (and published) predictor's robot model: a YAML from identify "
        "--robot-model-out (its dead times and actuators); the plant stays behind --delays",
    )
    p.add_argument(
        "--model-paths",
        nargs="+",
        default=None,
        help="checkpoints of the learned or neural predictor in --predictors (learned: the one "
        "file of train --from-bags)",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="folder for table.md, results.json, "
        "realised_errors.png and README.md (default: print only)",
    )
    p.set_defaults(func=run_physics)


def print_speed(speed: dict[str, float]) -> None:
    """The speed figures, one line."""
    print(
        f"physics plant at dt = 1 ms: {speed['plant_sim_s_per_wall_s']:.2f} simulated s per "
        f"wall s, {speed['plant_sim_s_per_cpu_s']:.2f} per CPU s (plant alone); "
        f"{speed['closed_loop_sim_s_per_wall_s']:.2f} and "
        f"{speed['closed_loop_sim_s_per_cpu_s']:.2f} (closed loop, exact predictor)"
    )


def run_physics(args: argparse.Namespace) -> int:
    """Run the comparison, print it, write the results."""
    model_path, args.robot_model = args.robot_model, None  # the predictor's, not the plant's
    scenario = scenario_from_args(args)
    args.robot_model = model_path
    if args.model_paths:
        scenario = replace(scenario, options={**scenario.options, "model_paths": args.model_paths})
    options = options_from_args(args)
    for name in args.predictors:
        if name not in PREDICTORS:
            raise ConfigError(f"predictors: {name!r} not accepted; give names of {PREDICTORS}")
    for name in args.plants:
        if name not in PLANTS:
            raise ConfigError(f"plants: {name!r} not accepted; give names of {PLANTS}")
    if args.out is not None and not args.out.parent.exists():
        raise ConfigError(f"out: folder {args.out.parent} does not exist; create it first")
    start = time.perf_counter()
    speed = None
    if args.speed_only:
        speed = physics.plant_speed(1e-3, args.speed_T or 5.0, options)
        print_speed(speed)
        if args.out is not None:
            args.out.mkdir(exist_ok=True)
            (args.out / "speed.json").write_text(json.dumps(speed, indent=2) + "\n")
        return 0
    print("closed loops:", flush=True)
    model = None
    if args.robot_model is not None:
        from delay_comp_ros.core.robot_model import RobotModel

        model = RobotModel.load(args.robot_model, 2)
    loops = physics.comparison(
        scenario, args.predictors, args.plants, options, progress=True, model=model
    )
    print(physics_report.table_markdown([lp.row for lp in loops]))
    if args.speed_T > 0 and "husky" in args.plants:
        speed = physics.plant_speed(1e-3, args.speed_T, options)
        print_speed(speed)
    supervision = []
    bound = None
    exact = [lp for lp in loops if lp.row.predictor == "exact" and lp.row.plant != "kinematic"]
    if args.supervised and exact:
        window = SupervisorConfig().window
        floor = physics.model_error_floor(exact[0], window)
        bound = round(1.5 * floor, 3)
        for b in (SupervisorConfig().error_bound, bound):
            plant = exact[0].row.plant
            s = physics.supervised_run(scenario, plant, b, options, args.supervised)
            s["exact_window_mean_max"] = floor
            supervision.append(s)
            print(
                f"supervised {args.supervised} on {s['plant']}, error_bound {b:g}: "
                f"{s['switches_to_fallback']} switches to the fallback, "
                f"{100 * s['fallback_fraction']:.1f} % of the steps on it, "
                f"on it at the end: {s['on_fallback_at_end']}, L2 {s['l2']:.4f}"
            )
    wall = time.perf_counter() - start
    print(f"wall time {wall:.1f} s")
    if args.out is not None:
        meta = {
            "command": command_line(),
            "wall_s": wall,
            "scenario": scenario.to_dict(),
            "physics": options.__dict__,
            "robot_model": None if model is None else model.to_dict(),
        }
        files = physics_report.write_results(args.out, loops, speed, supervision, meta, bound)
        readme = args.out / "README.md"
        readme.write_text(physics_report.readme(meta, [lp.row for lp in loops], speed, supervision))
        print("wrote", ", ".join(str(f) for f in [*files, readme]))
    return 0
