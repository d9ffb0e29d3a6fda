"""``delay-comp simulate``: one offline closed-loop run with CSV, JSON and PNG outputs."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from delay_comp_ros.cli.plant import add_plant_arguments, factory_from_args
from delay_comp_ros.core import defaults
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.registry import PREDICTORS, SYSTEMS
from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import SimResult, simulate


def _float_list(text: str) -> list[float]:
    try:
        return [float(v) for v in text.replace(",", " ").split()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a list of numbers, e.g. '1,1,1'"
        ) from None


def add_scenario_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments that build a Scenario (shared by several subcommands)."""
    p.add_argument(
        "--system", default="unicycle", help=f"plant: {', '.join(SYSTEMS)} (default unicycle)"
    )
    p.add_argument(
        "--controller", default=None, help="delay-free controller (default: the system's)"
    )
    p.add_argument("--predictor", default="exact", help=f"{', '.join(PREDICTORS)} (default exact)")
    p.add_argument("--x0", type=_float_list, default=None, help="initial state, e.g. '1,1,1'")
    p.add_argument(
        "--T", type=float, default=defaults.T, help=f"duration in seconds (default {defaults.T:g})"
    )
    p.add_argument(
        "--dt",
        type=float,
        default=defaults.DT,
        help=f"control and simulation step in s (default {defaults.DT:g})",
    )
    p.add_argument(
        "--delays", type=_float_list, default=None, help="D_1..D_m in s, e.g. '0.25,0.6'"
    )
    p.add_argument(
        "--initial-history", type=_float_list, default=None, help="command before t=0, per input"
    )
    p.add_argument(
        "--noise", type=float, default=0.0, help="uniform disturbance amplitude (0 = off)"
    )
    p.add_argument("--seed", type=int, default=0, help="random seed of the disturbance")
    p.add_argument(
        "--odom-period", type=float, default=0.0, help="s between odometry samples (0 = every step)"
    )
    p.add_argument(
        "--odom-latency", type=float, default=0.0, help="s from a sample to the predictor (0)"
    )
    p.add_argument(
        "--trigger",
        choices=("odom", "timer"),
        default="odom",
        help="control step per odometry sample (odom, default) or every dt (timer)",
    )
    p.add_argument(
        "--max-odom-age", type=float, default=0.5, help="timer: oldest sample used, s (0.5)"
    )
    p.add_argument(
        "--dx",
        type=float,
        default=defaults.DX,
        help=f"grid spacing of fixed_point (default {defaults.DX:g})",
    )


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    """Scenario from parsed arguments (raises ConfigError)."""
    delays, actuators, offset = robot_model_parts(args)
    return Scenario(
        system=args.system,
        controller=args.controller,
        predictor=args.predictor,
        delays=delays,
        dt=args.dt,
        T=args.T,
        x0=tuple(args.x0) if args.x0 else None,
        initial_history=tuple(args.initial_history) if args.initial_history else None,
        noise=args.noise,
        seed=args.seed,
        dx=args.dx,
        odom_period=getattr(args, "odom_period", 0.0),
        odom_latency=getattr(args, "odom_latency", 0.0),
        trigger=getattr(args, "trigger", "odom"),
        max_odom_age=getattr(args, "max_odom_age", 0.5),
        goal=tuple(args.goal) if getattr(args, "goal", None) else None,
        reference=getattr(args, "reference", None),
        goal_law=getattr(args, "goal_law", "polar"),
        goal_tolerance=tuple(getattr(args, "goal_tolerance", None) or (0.01, 1.0)),
        actuators=actuators,
        delay_schedule=read_delay_schedule(getattr(args, "delay_schedule", None)),
        icr_offset=offset,
    )


def read_delay_schedule(path: Path | None) -> dict[str, Any] | None:
    """The delay schedule's mapping from a YAML file (core validates it), or None."""
    if path is None:
        return None
    from delay_comp_ros.core.delay_schedule import read_mapping

    data = read_mapping(path)
    if not isinstance(data, dict):
        raise ConfigError(
            f"delay_schedule: {str(path)!r} holds {data!r}, not accepted; give a mapping with "
            "inputs"
        )
    return data


def robot_model_parts(
    args: argparse.Namespace,
) -> tuple[tuple[float, ...] | None, dict[str, Any] | None, float]:
    """The delays, the actuator mapping and the icr_offset (0 without one): from
    ``--robot-model`` where given (with neither --delays nor --actuators), else from those two."""
    path = getattr(args, "robot_model", None)
    actuators = getattr(args, "actuators", None)
    if path is None:
        return (tuple(args.delays) if args.delays else None), read_actuators(actuators), 0.0
    if args.delays or actuators is not None:
        given = "--delays" if args.delays else "--actuators"
        raise ConfigError(
            f"{given}: not accepted with --robot-model (the file holds the delays and the "
            "actuators); give one of them"
        )
    from delay_comp_ros.core.registry import make_system
    from delay_comp_ros.core.robot_model import RobotModel

    model = RobotModel.load(path, make_system(args.system).m)
    if model.system != args.system:
        raise ConfigError(
            f"--robot-model: a model of system {model.system!r} not accepted with --system "
            f"{args.system}; give --system {model.system}"
        )
    return model.delays, model.actuator_mapping(), model.icr_offset


def read_actuators(path: Path | None) -> dict[str, Any] | None:
    """The actuator model's mapping from a YAML file (core validates it), or None."""
    if path is None:
        return None
    import yaml

    try:
        data = yaml.safe_load(Path(path).read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as err:
        reason = " ".join(str(err).split())
        raise ConfigError(
            f"actuators: {str(path)!r} not accepted ({reason}); give a readable YAML file"
        ) from None
    if not isinstance(data, dict):
        raise ConfigError(
            f"actuators: {str(path)!r} holds {data!r}, not accepted; give a mapping with inputs"
        )
    return data


def add_reference_arguments(p: argparse.ArgumentParser) -> None:
    """--goal, --reference, --goal-law (docs/goals.md)."""
    p.add_argument(
        "--goal", type=_float_list, default=None, help="drive to the pose x,y,theta (unicycle)"
    )
    p.add_argument(
        "--reference",
        default=None,
        help="track figure8[,size[,speed]], circle[,radius[,speed]] or a CSV path (t,x,y[,theta])",
    )
    add_goal_law_arguments(p, ("polar", "pomet", "approach"))


def add_goal_law_arguments(
    p: argparse.ArgumentParser, laws: tuple[str, ...] = ("polar", "approach")
) -> None:
    """--goal-law and --goal-tolerance (docs/goals.md): simulate's, record's drawn goals',
    compare-learned's closed loops'."""
    p.add_argument(
        "--goal-law",
        choices=laws,
        default="polar",
        help="the goal's law (polar; approach: a planned path into the goal, docs/goals.md)",
    )
    p.add_argument(
        "--goal-tolerance",
        type=_float_list,
        default=None,
        help="m,deg within which a goal counts as settled (default 0.01,1)",
    )


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``simulate``."""
    p = sub.add_parser(
        "simulate",
        help="run one closed loop offline",
        description="Run one closed-loop simulation offline and print its summary.",
    )
    add_scenario_arguments(p)
    add_plant_arguments(p)
    add_reference_arguments(p)
    p.add_argument(
        "--actuators",
        type=Path,
        default=None,
        help="YAML actuator model of the plant, known to the exact predictor (docs/timing.md)",
    )
    p.add_argument(
        "--robot-model",
        type=Path,
        default=None,
        help="YAML robot model (delays and actuators, e.g. from identify --robot-model-out); "
        "not with --delays or --actuators",
    )
    p.add_argument(
        "--delay-schedule",
        type=Path,
        default=None,
        help="YAML schedule of time-varying delays D_i(t) for the plant (docs/timing.md); "
        "the predictor varying_exact knows it",
    )
    p.add_argument("--csv", type=Path, help="write one row per step")
    p.add_argument("--json", type=Path, help="write the summary")
    p.add_argument(
        "--plot", type=Path, help="write a PNG: states, commands, predictions vs shifted truth"
    )
    p.add_argument("--quiet", action="store_true", help="print nothing")
    p.set_defaults(func=run_simulate)


def csv_header(
    result: SimResult, state_names: tuple[str, ...], input_names: tuple[str, ...]
) -> list[str]:
    """Column names of the per-step CSV."""
    cols = ["t", *state_names]
    for name in input_names:
        cols += [f"{name}_computed", f"{name}_applied"]
    for i in range(result.delays.m):
        cols += [f"P{i + 1}_{s}" for s in state_names]
    return cols


def write_csv(
    path: Path, result: SimResult, state_names: tuple[str, ...], input_names: tuple[str, ...]
) -> None:
    """t, state, per input (computed, applied), then every P_i: one row per step."""
    n_steps = result.u.shape[0]
    m = result.delays.m
    cmd = np.empty((n_steps, 2 * m))
    cmd[:, 0::2], cmd[:, 1::2] = result.u, result.applied
    table = np.column_stack([result.t[:-1], result.x[:-1], cmd, result.P.reshape(n_steps, -1)])
    header = ",".join(csv_header(result, state_names, input_names))
    np.savetxt(path, table, delimiter=",", header=header, comments="", fmt="%.17g")


def run_simulate(args: argparse.Namespace) -> int:
    """Run, print the summary, write the requested outputs."""
    from delay_comp_ros.core.registry import make_system

    scenario = scenario_from_args(args)
    for path in (args.csv, args.json, args.plot):
        if path is not None and not path.parent.exists():
            raise ConfigError(
                f"output: folder {path.parent} does not exist; create it or choose another path"
            )
    result = simulate(scenario, plant_factory=factory_from_args(args))
    system = make_system(scenario.system)
    summary: dict[str, Any] = {"scenario": scenario.to_dict(), **result.summary()}
    reference = scenario.make_reference()
    if reference is not None:
        from delay_comp_ros.core.references import tracking_summary

        summary["tracking"] = tracking_summary(
            reference, result.t, result.x, *scenario.goal_tolerance
        )
    if args.csv:
        write_csv(args.csv, result, system.state_names, system.input_names)
    if args.json:
        args.json.write_text(json.dumps(summary, indent=2) + "\n")
    if args.plot:
        from delay_comp_ros.studies.plots import plot_run

        plot_run(
            result,
            system.state_names,
            system.input_names,
            args.plot,
            title=f"{scenario.predictor} predictor",
            reference=scenario.make_reference(),
        )
    if not args.quiet:
        print_summary(summary)
    return 0


def print_summary(summary: dict[str, Any]) -> None:
    """Human-readable summary."""
    sc = summary["scenario"]
    print(
        f"{sc['system']} / {sc['predictor']} predictor, delays {sc['delays']} s, "
        f"dt {sc['dt']} s, T {sc['T']} s"
    )
    print(
        f"  trajectory L2             {summary['l2']:.6f}   "
        f"(published convention {summary['l2_published_convention']:.4f})"
    )
    print(f"  final |X|                 {summary['final_norm']:.3e}")
    errs = ", ".join(f"P{i + 1}: {e:.3e}" for i, e in enumerate(summary["max_prediction_error"]))
    print(f"  max prediction error      {errs}")
    if "max_realised_error" in summary:
        real = ", ".join(f"e{i + 1}: {e:.3e}" for i, e in enumerate(summary["max_realised_error"]))
        print(f"  max realised error        {real} ({summary['controlled_steps']} steps sent)")
    print(f"  steps / wall time         {summary['steps']} / {summary['wall_time_s']:.3f} s")
    for key, value in summary.get("tracking", {}).items():
        shown = f"{value:.4g}" if isinstance(value, float) else value
        print(f"  {key.replace('_', ' '):<25} {shown}")  # a space after the longest label
