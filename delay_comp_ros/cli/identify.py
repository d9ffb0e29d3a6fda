"""``delay-comp identify BAG``: each input's delay from a recording's commands and odometry.

Reads cmd_vel (Twist or TwistStamped) and odom from a bag of the logger or of ``ros2 bag
record`` (MCAP or SQLite 3), estimates per input the dead time (and with ``--lag`` a first-order
lag), prints the fit and the uncertainty, and writes a parameter file for the simulator and
predictor nodes (``--yaml``), the whole actuator model as a robot-model file
(``--robot-model-out``), a plot of the cost against the delay (``--plot``) and the figures
as JSON (``--json``). A recording that does not excite an input, a bag that lacks a topic or a
bad option: one line, exit code 2.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from delay_comp_ros.cli.report import float_list
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.recording.identify import MAX_DELAY, MIN_FIT
from delay_comp_ros.recording.identify_model import RATE_UNITS, UNITS, ModelEstimate, Parameter
from delay_comp_ros.recording.identify_report import Identification, InputEstimate
from delay_comp_ros.recording.run import read_run
from delay_comp_ros.recording.storage import BagError
from delay_comp_ros.recording.topics import TopicNames


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``identify``."""
    p = sub.add_parser(
        "identify",
        help="identify each input's delay from a recording (commands and odometry)",
        description="Estimate each input's dead time (optionally a first-order lag) from the "
        "commands on cmd_vel and the odometry on odom: from the odometry's twist where it is "
        "filled, else from the pose. Prints the fit and the uncertainty; writes a parameter "
        "file with the delays for the simulator and predictor nodes.",
    )
    p.add_argument("bag", type=Path, help="bag folder (rosbag2, MCAP or SQLite 3 storage)")
    p.add_argument(
        "--topic",
        action="append",
        default=[],
        metavar="ROLE=TOPIC",
        help="remap a topic: odom or cmd (e.g. --topic odom=/robot/odom); repeatable",
    )
    p.add_argument(
        "--backend",
        choices=("rosbags", "mcap"),
        default="rosbags",
        help="reader: rosbags AnyReader (default, MCAP and SQLite 3) or mcap + mcap_ros2",
    )
    p.add_argument(
        "--source",
        choices=("auto", "twist", "pose"),
        default="auto",
        help="what measures the inputs: the odometry's twist, its pose (yaw rate and speed "
        "from consecutive poses), or auto (the twist where it is filled, default)",
    )
    p.add_argument("--lag", action="store_true", help="also fit a first-order lag per input")
    p.add_argument(
        "--max-delay",
        type=float,
        default=MAX_DELAY,
        help=f"longest dead time searched, s (default {MAX_DELAY:g}, at most half the recording)",
    )
    p.add_argument(
        "--min-fit",
        type=float,
        default=MIN_FIT,
        help=f"lowest R^2 accepted as an identification (default {MIN_FIT:g})",
    )
    p.add_argument(
        "--initial-history",
        type=float_list,
        default=None,
        help="inputs applied before the first command, per input (default zeros)",
    )
    p.add_argument("--yaml", type=Path, help="write a parameter file with the delays here")
    p.add_argument(
        "--base",
        type=Path,
        default=None,
        help="parameter file the --yaml output starts from (default: the paper scenario, "
        "config/paper_scenario.yaml); its delays are replaced",
    )
    p.add_argument(
        "--robot-model-out",
        type=Path,
        default=None,
        metavar="FILE.yaml",
        help="also identify each input's actuator (gain, lag and, where the commands were "
        "clipped, rate limit and saturation) and write the robot model here (docs/timing.md, "
        "'Robot model'; read by simulate --robot-model)",
    )
    p.add_argument(
        "--model-plot",
        type=Path,
        default=None,
        help="with --robot-model-out: write a PNG of each input's measurements against its "
        "identified model",
    )
    p.add_argument("--plot", type=Path, help="write a PNG of the cost against the delay")
    p.add_argument("--json", type=Path, help="write the figures as JSON")
    p.add_argument("--seed", type=int, default=0, help="seed of the bootstrap (default 0)")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(func=run_identify)


def _error(message: str) -> int:
    print(f"delay-comp identify: error: {message}", file=sys.stderr)
    return 2


def describe(e: InputEstimate, h: float) -> str:
    """One line of figures for an identified input."""
    lag = f", lag {e.lag:.4g} s" if e.lag > 0 else ""
    limit = " (at the search limit: give --max-delay larger)" if e.at_limit else ""
    lo, hi = e.interval
    return (
        f"  {e.label}: dead time {e.delay_fine:.4f} s ({e.steps} steps of {h:g} s){lag}, "
        f"fit R^2 {e.fit:.4f}, +/- {e.std:.2g} s (95 %: {lo:.4f} .. {hi:.4f}), "
        f"from the odometry {e.source}{limit}"
    )


def _interval(p: Parameter, unit: str) -> str:
    lo, hi = p.interval
    return f"{p.value:.4g}{unit} (95 %: {lo:.4g} .. {hi:.4g})"


def describe_model(e: ModelEstimate) -> str:
    """One line of an input's actuator model."""
    units = {
        "delay": " s",
        "tau": " s",
        "max_value": f" {UNITS.get(e.name, 'units')}",
        "max_rate": f" {RATE_UNITS.get(e.name, 'units/s')}",
    }
    parts = [f"{key} {_interval(p, units.get(key, ''))}" for key, p in e.params.items()]
    return f"  input {e.index + 1} ({e.name}) model: {', '.join(parts)}, fit R^2 {e.fit:.6f}"


def twist_notes(run: Any, result: Identification) -> list[str]:
    """A line for each input identified from a twist that the pose does not confirm (off by
    more than TWIST_POSE_TOLERANCE): a wheel odometry that misses the base's skid."""
    from delay_comp_ros.recording.identify_signals import TWIST_POSE_TOLERANCE, twist_vs_pose

    out = []
    gains = twist_vs_pose(run)
    for e in result.inputs:
        g = gains[e.index] if e.index < len(gains) else None
        if e.source == "twist" and g is not None and abs(g - 1.0) > TWIST_POSE_TOLERANCE:
            out.append(
                f"  note: {e.label}: the odometry's pose moves {g:.3g} x what its twist says "
                "(a skid-steer base's wheel odometry?); these figures are the twist's: give "
                "--source pose to identify what the base does"
            )
    return out


def _write_model(args: argparse.Namespace, result: Identification, system: str) -> int:
    """Print the models and what was not excited; write the robot-model file."""
    from delay_comp_ros.cli.provenance import command_line

    if not args.quiet:
        for e in result.models:
            print(describe_model(e))
        offset = result.offset
        if offset is not None and offset.used:
            lo, hi = offset.interval
            print(
                f"  icr_offset: {offset.value:.4g} m (95 %: {lo:.4g} .. {hi:.4g}), the base frame "
                f"ahead of the point the base turns about, fit R^2 {offset.fit:.3f}"
            )
        elif offset is not None and offset.note is None:
            print("  icr_offset: none (under 5 mm: the base turns about its base frame)")
        for note in result.notes:
            print(f"  not identified: {note}")
    try:
        model = result.robot_model(system, {"command": command_line()})
    except ConfigError as err:
        return _error(f"the identified model is not a robot model: {err}")
    try:
        model.dump(
            args.robot_model_out,
            header=[f"Robot model identified by `delay-comp identify` from {result.path}"],
        )
    except OSError as err:
        return _error(f"--robot-model-out: {args.robot_model_out} cannot be written: {err}")
    if not args.quiet:
        print(f"robot model: {args.robot_model_out}")
    if args.model_plot is not None:
        from delay_comp_ros.recording.identify_report import plot_models

        plot_models(result, args.model_plot)
        if not args.quiet:
            print(f"model plot: {args.model_plot}")
    return 0


def _system(run_system: str | None, m: int) -> str | None:
    """The recorded system's name where it has m inputs (the unicycle when the bag names none)."""
    from delay_comp_ros.core.registry import make_system

    name = run_system or "unicycle"
    try:
        return name if make_system(name).m == m else None
    except (ConfigError, ImportError, ValueError):
        return None


def run_identify(args: argparse.Namespace) -> int:
    """Read, identify, print and write; exit code 2 on bad input or missing excitation."""
    from delay_comp_ros.recording.identify import identify
    from delay_comp_ros.recording.identify_report import parameter_file, plot_costs

    if not math.isfinite(args.max_delay) or args.max_delay <= 0:
        return _error(f"--max-delay: {args.max_delay!r} not accepted; give seconds > 0")
    if args.model_plot is not None and args.robot_model_out is None:
        return _error("--model-plot: not accepted without --robot-model-out; give both")
    try:
        names = TopicNames.from_overrides(args.topic)
        run = read_run(args.bag, names, require=("odom", "cmd"), backend=args.backend)
    except BagError as err:
        return _error(str(err))
    system = _system(run.system, run.m)
    if args.robot_model_out is not None and system is None:
        return _error(
            f"--robot-model-out: the bag's system {run.system!r} with {run.m} inputs not "
            "accepted; give a bag of a known system (custom data 'system')"
        )
    result: Identification = identify(
        run,
        source=args.source,
        max_delay=args.max_delay,
        lag=args.lag,
        initial=args.initial_history or (),
        min_fit=args.min_fit,
        seed=args.seed,
        model=args.robot_model_out is not None,
        progress=not args.quiet,
    )
    if args.json:
        from delay_comp_ros.recording.identify_signals import twist_vs_pose

        data = result.to_dict()
        data["twist_vs_pose_gain"] = twist_vs_pose(run)  # per input; None: no twist to compare
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(data, indent=2) + "\n")
    if args.plot:
        plot_costs(result, args.plot)
    if result.reasons:
        return _error("; ".join(result.reasons) + "; no delays identified")
    if not args.quiet:
        print(
            f"identify: {args.bag}: {result.samples} odometry samples, commands every "
            f"{result.h:g} s (times from {result.cmd_times})"
        )
        for e in result.inputs:
            print(describe(e, result.h))
        for line in twist_notes(run, result):
            print(line)
    if args.yaml:
        import yaml

        from delay_comp_ros.cli.run_plan import default_config

        base_path = args.base or default_config()
        try:
            base = yaml.safe_load(base_path.read_text()) or {}
            text, delays = parameter_file(result, base)
        except (OSError, yaml.YAMLError) as err:
            return _error(f"--base: {base_path} cannot be read: {err}")
        except ConfigError as err:
            return _error(f"the identified delays cannot configure the stack: {err}")
        args.yaml.parent.mkdir(parents=True, exist_ok=True)
        args.yaml.write_text(text)
        if not args.quiet:
            print(f"yaml: {args.yaml} (delays {list(delays)})")
    if args.robot_model_out is not None and system is not None:
        code = _write_model(args, result, system)
        if code:
            return code
    if args.plot and not args.quiet:
        print(f"plot: {args.plot}")
    return 0
