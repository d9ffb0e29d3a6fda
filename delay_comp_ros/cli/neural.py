"""`delay-comp dataset | train | evaluate-models | evaluate-grid`: the neural predictor operators
(SPEC §4, §5); `dataset` itself is in `neural_data`."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from delay_comp_ros.cli import neural_bags, neural_data
from delay_comp_ros.cli.neural_options import add_device, floats, kv
from delay_comp_ros.cli.provenance import command_line
from delay_comp_ros.core import defaults
from delay_comp_ros.core.errors import ConfigError

COMMANDS = ("dataset", "train", "evaluate-models", "evaluate-grid")


class UsageError(Exception):
    """Bad input: printed as one line, exit code 2."""


def register(sub: Any) -> None:
    """Register the four subcommands on an argparse subparsers object."""
    neural_data.register(sub)

    p = sub.add_parser(
        "train",
        help="train one predictor operator on a p{i}.npz file",
        description="Defaults are the paper's recipe (AdamW 1e-3, wd 1e-4, "
        "ExponentialLR 0.93, batch 32, 30 epochs, MSE).",
    )
    p.add_argument(
        "--data",
        default=[],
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
    p.add_argument("--gamma", type=float, default=0.93, help="per-epoch lr factor (exponential)")
    p.add_argument(
        "--schedule",
        default="exponential",
        help="learning-rate schedule: exponential (--gamma per epoch, default) or cosine "
        "(per batch from --lr down to --lr * --lr-floor over all epochs, after --warmup)",
    )
    p.add_argument(
        "--warmup", type=float, default=0.0, help="cosine: fraction of the batches warming up"
    )
    p.add_argument(
        "--lr-floor", type=float, default=0.0, help="cosine: final lr as a fraction of --lr"
    )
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
        help="draw training samples of steps < --early-steps with this weight (default 1; "
        "from-bags: they weigh this much in the loss, each recording's first steps)",
    )
    p.add_argument("--early-steps", type=int, default=0)
    p.add_argument(
        "--init", default="", help="fine-tune from this checkpoint (weights and normalisation)"
    )
    p.add_argument(
        "--model-opt",
        type=kv,
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="model constructor option, e.g. width=64 (repeatable)",
    )
    p.add_argument(
        "--time-limit",
        type=float,
        default=0.0,
        help="stop after the epoch that ends past this many seconds, keeping the best epoch "
        "(default 0 = no limit)",
    )
    add_device(p, "where the training runs")
    p.add_argument("--no-progress", action="store_true")
    neural_bags.add_arguments(p)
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
    p.add_argument(
        "--delays",
        type=floats,
        default=None,
        help="delays of the loops, e.g. 0.2,0.7 (default: the system's); a delay-generic model "
        "(fno_generic) serves any inside its box",
    )
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser(
        "evaluate-grid",
        help="a delay-generic predictor on a grid of delay pairs (Table-I loops, vs exact)",
        description="At every (D_1, D_2) of the grid, the held-out loops of evaluate-models "
        "under exact and the predictors; writes grid.md, grid.json and a heat map per predictor.",
    )
    p.add_argument("--predictors", default="fno_generic")
    p.add_argument("--d1", type=floats, default=None, help="D_1 values, s (default 0.1..0.4)")
    p.add_argument("--d2", type=floats, default=None, help="D_2 values, s (default 0.5..0.9)")
    p.add_argument("--trajectories", type=int, default=25, help="loops per pair (default 25)")
    p.add_argument("--seed", type=int, default=1000)
    p.add_argument("--T", type=float, default=defaults.T)
    p.add_argument("--models-dir", default=None, help="default: the shipped delay_comp_ros/models")
    p.add_argument("--workers", type=int, default=2, help="processes, one thread each")
    p.add_argument(
        "--compare",
        default="fno",
        help="predictors also run at the paper's pair (0.25, 0.6) (default fno; '' for none)",
    )
    p.add_argument("--out", default="results/generic", help="folder (default results/generic)")
    p.set_defaults(func=cmd_grid)


def cmd_train(args: argparse.Namespace) -> int:
    from delay_comp_ros.core.neural.device import resolve_device
    from delay_comp_ros.core.neural.fit import fit
    from delay_comp_ros.core.neural.train import TrainConfig

    if args.from_bags:
        return neural_bags.cmd_train_from_bags(args, command_line())
    if not args.data:
        raise ConfigError(
            "data: none given; give --data (a p{i}.npz of delay-comp dataset) or --from-bags"
        )
    resolve_device(args.device)
    cfg = TrainConfig(
        device=args.device,
        time_limit=args.time_limit,
        kind=args.kind,
        epochs=args.epochs,
        batch=args.batch,
        lr=args.lr,
        weight_decay=args.weight_decay,
        gamma=args.gamma,
        schedule=args.schedule,
        warmup=args.warmup,
        lr_floor=args.lr_floor,
        seed=args.seed,
        threads=args.threads,
        epoch_fraction=args.epoch_fraction,
        early_weight=args.early_weight,
        early_steps=args.early_steps,
        init=args.init,
        model=dict(args.model_opt),
    )
    fitted = fit(args.data, cfg, args.out, progress=not args.no_progress, command=command_line())
    print(fitted.summary())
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
        delays_s=args.delays,
    )
    print(format_table(rows))
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))
    return 0


def cmd_grid(args: argparse.Namespace) -> int:
    import time

    from delay_comp_ros.studies import generic

    cfg = generic.GridConfig(
        predictors=tuple(s.strip() for s in args.predictors.split(",") if s.strip()),
        d1=args.d1 or generic.D1_GRID,
        d2=args.d2 or generic.D2_GRID,
        trajectories=args.trajectories,
        seed=args.seed,
        T=args.T,
        models_dir=args.models_dir,
        workers=args.workers,
        compare=tuple(s.strip() for s in args.compare.split(",") if s.strip()),
    )
    start = time.perf_counter()

    def show(res: dict[str, Any]) -> None:
        cells = ", ".join(
            f"{r['predictor']} {r['l2_vs_exact_pct']:+.2f} %" for r in res["rows"][1:]
        )
        print(f"({res['delays'][0]:g}, {res['delays'][1]:g}) s: {cells} [{res['wall_s']:.0f} s]")

    results = generic.run_grid(cfg, progress=show)
    for path in generic.write_results(results, cfg, args.out, time.perf_counter() - start):
        print(f"wrote {path}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point when run on its own: python -m delay_comp_ros.cli.neural <command> ..."""
    parser = argparse.ArgumentParser(prog="delay-comp")
    register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return run(args, parser)


def run(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    """Run a parsed command; bad input exits 2 with one line."""
    try:
        return int(args.func(args))
    except (ConfigError, UsageError) as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
