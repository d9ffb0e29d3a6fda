"""`delay-comp dataset | train | evaluate-models`: the neural predictor operators (SPEC §4, §5)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from delay_comp_ros.core import defaults

COMMANDS = ("dataset", "train", "evaluate-models")


class UsageError(Exception):
    """Bad input: printed as one line, exit code 2."""


def _floats(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(v) for v in text.replace(",", " ").split())
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: give numbers separated by commas") from None


def _kv(text: str) -> tuple[str, Any]:
    if "=" not in text:
        raise argparse.ArgumentTypeError(f"{text!r}: give key=value, e.g. width=64")
    key, value = text.split("=", 1)
    try:
        return key, json.loads(value)
    except json.JSONDecodeError:
        return key, value


def register(sub: Any) -> None:
    """Register the three subcommands on an argparse subparsers object."""
    p = sub.add_parser(
        "dataset",
        help="generate training data for the predictor operators (SPEC §4)",
        description="Closed loops under the exact predictor, sampled into one "
        "p{i}.npz file per predictor P_i.",
    )
    p.add_argument(
        "--out", default="data/unicycle", help="output directory (default: data/unicycle)"
    )
    p.add_argument("--system", default="unicycle")
    p.add_argument("--controller", default=None, help="default: the system's")
    p.add_argument(
        "--delays",
        type=_floats,
        default=None,
        help="seconds, e.g. 0.25,0.6 (default: the system's)",
    )
    p.add_argument("--dt", type=float, default=defaults.DT)
    p.add_argument(
        "--T",
        type=float,
        default=defaults.T,
        help=f"seconds per trajectory (default {defaults.T:g})",
    )
    p.add_argument("--trajectories", type=int, default=100)
    p.add_argument(
        "--x0-center", type=_floats, default=None, help="default: (1, 1, 1) or the system's x0"
    )
    p.add_argument("--x0-halfwidth", type=float, default=0.2)
    p.add_argument(
        "--noise", type=float, default=0.2, help="uniform disturbance amplitude on dX/dt (0 = off)"
    )
    p.add_argument(
        "--fraction", type=float, default=0.2, help="fraction of steps sampled (default 0.2)"
    )
    p.add_argument("--nx", type=int, default=101, help="model grid points per window (default 101)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--input-resampling",
        default="point",
        help="held inputs onto the grid: point (zero-order hold samples, default) or average "
        "(cell averages); stored in the data and in checkpoints trained on it",
    )
    p.add_argument(
        "--rollout",
        default="exact",
        help="predictor closing the loops: exact (default) or a neural kind (fno, deeponet, "
        "deeponet_compact) for on-policy pairs; the targets are always the exact operator's",
    )
    p.add_argument(
        "--rollout-models",
        default="",
        help="folder with the rollout's {kind}_p{i}.pt (default: the shipped models)",
    )
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=cmd_dataset)

    p = sub.add_parser(
        "train",
        help="train one predictor operator on a p{i}.npz file",
        description="Defaults are the paper's recipe (AdamW 1e-3, wd 1e-4, "
        "ExponentialLR 0.93, batch 32, 30 epochs, MSE).",
    )
    p.add_argument(
        "--data",
        required=True,
        action="append",
        help="a p{i}.npz written by `delay-comp dataset`; repeat to train on several files of "
        "the same predictor (e.g. exact and on-policy rollouts)",
    )
    p.add_argument("--kind", default="fno", help="fno, deeponet or deeponet_compact")
    p.add_argument("--out", required=True, help="checkpoint path (.pt)")
    p.add_argument("--epochs", type=int, default=30)
    p.add_argument("--batch", type=int, default=32)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--weight-decay", type=float, default=1e-4)
    p.add_argument("--gamma", type=float, default=0.93)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument(
        "--epoch-fraction",
        type=float,
        default=1.0,
        help="fraction of the training split drawn anew for each epoch (default 1 = all)",
    )
    p.add_argument(
        "--early-weight",
        type=float,
        default=1.0,
        help="draw training samples of steps < --early-steps with this weight (default 1)",
    )
    p.add_argument("--early-steps", type=int, default=0)
    p.add_argument(
        "--init", default="", help="fine-tune from this checkpoint (weights and normalisation)"
    )
    p.add_argument(
        "--model-opt",
        type=_kv,
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="model constructor option, e.g. width=64 (repeatable)",
    )
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser(
        "evaluate-models",
        help="SPEC §5 Table I: closed-loop test of the predictors",
        description="Closed loops from held-out seeds for each predictor; trajectory "
        "L2 (correct and published convention), realised prediction "
        "errors, parameters, training errors, beside the paper's figures.",
    )
    p.add_argument("--predictors", default="exact,fixed_point,fno,deeponet,deeponet_compact")
    p.add_argument("--trajectories", type=int, default=25)
    p.add_argument("--seed", type=int, default=1000, help="held-out seed (datasets use 0)")
    p.add_argument("--T", type=float, default=defaults.T)
    p.add_argument(
        "--noise", type=float, default=0.0, help="disturbance amplitude in the test loops"
    )
    p.add_argument("--models-dir", default=None, help="default: the shipped delay_comp_ros/models")
    p.add_argument("--json", default=None, help="also write the table as JSON here")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument(
        "--fixed-point-trajectories",
        type=int,
        default=25,
        help="run fixed_point (slow: ~4 ms per step) on the first N trajectories only",
    )
    p.set_defaults(func=cmd_evaluate)


def cmd_dataset(args: argparse.Namespace) -> int:
    from delay_comp_ros.core.neural.dataset import DatasetConfig, generate_and_save
    from delay_comp_ros.core.registry import make_controller, make_system

    system = make_system(args.system)
    controller = args.controller or system.default_controller
    make_controller(controller, system)
    cfg = DatasetConfig(
        system=args.system,
        controller=controller,
        delays=tuple(args.delays or system.default_delays),
        dt=args.dt,
        T=args.T,
        trajectories=args.trajectories,
        x0_center=tuple(args.x0_center or system.default_x0),
        x0_halfwidth=args.x0_halfwidth,
        noise=args.noise,
        sample_fraction=args.fraction,
        nx=args.nx,
        seed=args.seed,
        input_resampling=args.input_resampling,
        rollout=args.rollout,
        rollout_models=args.rollout_models,
    )
    paths, wall = generate_and_save(cfg, args.out, progress=not args.no_progress)
    for path in paths:
        print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB)")
    print(f"dataset: {cfg.trajectories} trajectories, wall time {wall:.1f} s")
    return 0


def cmd_train(args: argparse.Namespace) -> int:
    from delay_comp_ros.core.neural.fit import fit
    from delay_comp_ros.core.neural.train import TrainConfig

    cfg = TrainConfig(
        kind=args.kind,
        epochs=args.epochs,
        batch=args.batch,
        lr=args.lr,
        weight_decay=args.weight_decay,
        gamma=args.gamma,
        seed=args.seed,
        threads=args.threads,
        epoch_fraction=args.epoch_fraction,
        early_weight=args.early_weight,
        early_steps=args.early_steps,
        init=args.init,
        model=dict(args.model_opt),
    )
    print(fit(args.data, cfg, args.out, progress=not args.no_progress).summary())
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    from delay_comp_ros.studies.evaluate import evaluate_models, format_table

    names = [s.strip() for s in args.predictors.split(",") if s.strip()]
    rows = evaluate_models(
        names,
        args.trajectories,
        args.seed,
        args.T,
        args.noise,
        args.models_dir,
        args.threads,
        fixed_point_trajectories=args.fixed_point_trajectories,
    )
    print(format_table(rows))
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point when run on its own: python -m delay_comp_ros.cli.neural <command> ..."""
    parser = argparse.ArgumentParser(prog="delay-comp")
    register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return run(args, parser)


def run(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    """Run a parsed command; bad input exits 2 with one line."""
    from delay_comp_ros.core.errors import ConfigError

    try:
        return int(args.func(args))
    except (ConfigError, UsageError) as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
