"""``delay-comp report``, ``delay-comp replay`` and ``delay-comp bag recover``: recorded runs.

* ``report BAG``: Markdown + JSON report and PNG plots of a run recorded by logger_node.
* ``replay BAG --predictor NAME``: re-predict the recorded run offline with any core predictor and
  compare its P_i with what happened (e_i) and with the predictor that ran live.
* ``bag recover PATH``: make a bag whose logger was killed readable again (MCAP footer and
  metadata.yaml rebuilt from what was flushed).

Bad input (a bag that lacks a needed topic, an unreadable bag, a bad option) prints one line and
exits with code 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from delay_comp_ros.recording.recover import recover_bag
from delay_comp_ros.recording.run import read_run
from delay_comp_ros.recording.storage import BagError
from delay_comp_ros.recording.topics import TopicNames


def float_list(text: str) -> list[float]:
    """Numbers separated by commas (or spaces), as a list (an argparse type)."""
    try:
        return [float(v) for v in text.replace(",", " ").split()]
    except ValueError:
        msg = f"{text!r} is not a list of numbers, e.g. 0.25,0.6"
        raise argparse.ArgumentTypeError(msg) from None


def _add_bag_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("bag", type=Path, help="bag folder (rosbag2, MCAP storage)")
    p.add_argument(
        "--topic",
        action="append",
        default=[],
        metavar="ROLE=TOPIC",
        help="remap a topic: odom, cmd, applied, status or prediction_<i> "
        "(e.g. --topic odom=/robot/odom); repeatable",
    )
    p.add_argument(
        "--delays",
        type=float_list,
        default=None,
        help="D_1..D_m in s (default: estimated from the recorded predictions)",
    )
    p.add_argument(
        "--backend",
        choices=("rosbags", "mcap"),
        default="rosbags",
        help="reader: rosbags AnyReader (default) or the mcap + mcap_ros2 reader",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="output folder (default: <BAG>_report or <BAG>_replay_<NAME>)",
    )


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``report``, ``replay`` and ``bag``."""
    p = sub.add_parser(
        "report",
        help="report and plots of a recorded run",
        description="Markdown + JSON report and PNG plots of a recorded run: "
        "states, commands computed and applied, P_i against the shifted truth, "
        "realised prediction errors, compute time, messages, achieved rate.",
    )
    _add_bag_arguments(p)
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(func=run_report)

    p = sub.add_parser(
        "replay",
        help="re-predict a recorded run with any predictor",
        description="Feed the recorded odometry and command history through a "
        "predictor step by step; compare its P_i with what happened and with the "
        "predictor that ran live.",
    )
    _add_bag_arguments(p)
    p.add_argument("--predictor", required=True, help="exact, fixed_point, published, fno, ...")
    p.add_argument("--dx", type=float, default=None, help="fixed_point grid spacing")
    p.add_argument(
        "--model",
        action="append",
        default=[],
        type=Path,
        metavar="PATH",
        help="model checkpoint of a neural predictor (one per P_i); repeatable",
    )
    p.add_argument(
        "--initial-history",
        type=float_list,
        default=None,
        help="commands before the first step, per input (default zeros)",
    )
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(func=run_replay)

    p = sub.add_parser("bag", help="bag utilities (recover)")
    bag_sub = p.add_subparsers(dest="bag_command", metavar="ACTION", required=True)
    r = bag_sub.add_parser(
        "recover",
        help="make a bag whose logger was killed readable",
        description="Copy the complete chunks of the MCAP file (all that "
        "was flushed before the kill) into an indexed MCAP file and rebuild "
        "metadata.yaml; a complete bag is left as it is.",
    )
    r.add_argument("path", type=Path, help="bag folder")
    r.set_defaults(func=run_recover)


def _error(command: str, err: Exception) -> int:
    print(f"delay-comp {command}: error: {err}", file=sys.stderr)
    return 2


def _names(args: argparse.Namespace) -> TopicNames:
    return TopicNames.from_overrides(args.topic)


def run_report(args: argparse.Namespace) -> int:
    """Read the bag, write the report; exit code 2 when a needed topic is missing."""
    from delay_comp_ros.recording.report import write_report

    try:
        run = read_run(args.bag, _names(args), require=("odom", "cmd"), backend=args.backend)
    except BagError as err:
        return _error("report", err)
    out = args.out or args.bag.parent / f"{args.bag.name}_report"
    fig, files = write_report(run, out, args.delays)
    if not args.quiet:
        print(f"report: {files[0]}")
        print(
            f"steps {fig['steps']}, final |X| {fig['final_norm']:.6g}, L2 {fig['l2']:.6g} "
            f"(published convention {fig['l2_published_convention']:.6g}), "
            f"max e_i {_short(fig['max_prediction_error'])}, "
            f"{fig['steps_per_s']:.0f} steps/s"
        )
    return 0


def _short(values: list[float]) -> str:
    return "[" + ", ".join(f"{v:.3g}" for v in values) + "]"


def run_replay(args: argparse.Namespace) -> int:
    """Re-predict, print and write the comparison; exit code 2 on bad input."""
    from delay_comp_ros.core.errors import ConfigError
    from delay_comp_ros.recording.replay import plot_replay, replay
    from delay_comp_ros.recording.report import json_safe

    try:
        run = read_run(args.bag, _names(args), require=("odom", "cmd"), backend=args.backend)
    except BagError as err:
        return _error("replay", err)
    options: dict[str, Any] = {}
    if args.dx is not None:
        options["dx"] = args.dx
    if args.model:
        options["model_paths"] = [str(p) for p in args.model]
    try:
        result = replay(
            run, args.predictor, delays=args.delays, initial_history=args.initial_history, **options
        )
    except (ConfigError, ValueError) as err:
        return _error("replay", err)
    out = args.out or args.bag.parent / f"{args.bag.name}_replay_{args.predictor}"
    out.mkdir(parents=True, exist_ok=True)
    fig = result.figures()
    (out / "replay.json").write_text(json.dumps(json_safe(fig), indent=2) + "\n")
    plot_replay(run, result, out / "replay_errors.png")
    if not args.quiet:
        print(f"replay: {out / 'replay.json'}")
        print(
            f"{args.predictor}: {fig['steps']} steps, max e_i "
            f"{_short(fig['max_prediction_error'])} (live "
            f"{_short(fig['live_max_prediction_error'])}), max |P - P_live| "
            f"{_short(fig['max_abs_diff_to_live'])}, {fig['ms_per_prediction']:.3g} ms/step"
        )
    return 0


def run_recover(args: argparse.Namespace) -> int:
    """Repair the bag and print what was kept."""
    try:
        res = recover_bag(args.path)
    except BagError as err:
        return _error("bag recover", err)
    if res.rewritten:
        state = (
            f"rewritten from its complete chunks ({res.dropped_bytes} bytes of unfinished "
            "records dropped), metadata.yaml rebuilt"
        )
    else:
        state = "complete, left as it was"
    counts = ", ".join(f"{t}={n}" for t, n in sorted(res.counts.items()))
    print(f"{res.path}: MCAP file {state}; {res.messages} messages ({counts})")
    return 0
