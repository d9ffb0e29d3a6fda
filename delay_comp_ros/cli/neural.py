"""`delay-comp dataset | train | evaluate-models`: the neural predictor operators (SPEC §4, §5)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from delay_comp_ros.core import defaults

COMMANDS = ("dataset", "train", "evaluate-models", "evaluate-grid")


class UsageError(Exception):
    """Bad input: printed as one line, exit code 2."""


def _floats(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(v) for v in text.replace(",", " ").split())
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: give numbers separated by commas") from None


def _box(text: str) -> tuple[tuple[float, float], ...]:
    try:
        pairs = [part.split(":") for part in text.replace(" ", "").split(",") if part]
        return tuple((float(lo), float(hi)) for lo, hi in pairs)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r}: give one lo:hi interval of seconds per input, e.g. 0.1:0.4,0.3:0.9"
        ) from None


def add_device(p: argparse.ArgumentParser, what: str) -> None:
    """The --device option (auto, cpu, cuda)."""
    p.add_argument(
        "--device",
        default="auto",
        help=f"{what}: auto (CUDA when torch sees a GPU, else the CPU; default), cpu or cuda; "
        "checkpoints are saved from CPU tensors and load on the CPU",
    )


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
        "deeponet_compact, fno_generic) for on-policy pairs; the targets are always the exact "
        "operator's; with --delay-box, a delay-generic model whose box holds the data's "
        "(fno_generic), its loops closed in this process, 16 at a time",
    )
    p.add_argument(
        "--rollout-models",
        default="",
        help="folder with the rollout's {kind}_p{i}.pt (default: the shipped models)",
    )
    p.add_argument(
        "--delay-box",
        type=_box,
        default=None,
        metavar="LO:HI,...",
        help="one interval of seconds per input, e.g. 0.1:0.4,0.3:0.9: every trajectory draws "
        "its own delays inside it (D_1 < D_2 ...), the data of a delay-generic model; "
        "--delays is then ignored (the box's centre is recorded)",
    )
    p.add_argument(
        "--draw-box",
        type=_box,
        default=None,
        metavar="LO:HI,...",
        help="with --delay-box: the trajectories draw their delays inside this sub-box (more "
        "pairs where a model is weak); the files record --delay-box, so they train together "
        "with the box's other files",
    )
    p.add_argument(
        "--frame",
        default=None,
        metavar="F8,CIRCLE,GOAL",
        help="loops per reference kind: the unicycle's guided controller on seeded figure-eights, "
        "circles and goals, every sample in its X_k's frame (the data of fno_frame; "
        "core/neural/frame_dataset.py); uses --delays --dt --T --noise --fraction --nx --seed "
        "--input-resampling",
    )
    add_device(p, "checked and recorded (the loops run on the CPU whatever it says)")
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
    p.add_argument(
        "--time-limit",
        type=float,
        default=0.0,
        help="stop after the epoch that ends past this many seconds, keeping the best epoch "
        "(default 0 = no limit)",
    )
    add_device(p, "where the training runs")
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
    p.add_argument(
        "--delays",
        type=_floats,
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
    p.add_argument("--d1", type=_floats, default=None, help="D_1 values, s (default 0.1..0.4)")
    p.add_argument("--d2", type=_floats, default=None, help="D_2 values, s (default 0.5..0.9)")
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


def cmd_dataset(args: argparse.Namespace) -> int:
    from delay_comp_ros.core.neural.dataset import (
        DatasetConfig,
        box_centre,
        check_box,
        check_sub_box,
        generate_and_save,
    )
    from delay_comp_ros.core.neural.device import check_name, resolve_device
    from delay_comp_ros.core.registry import make_controller, make_system

    check_name(args.device)
    if args.device == "cuda":  # auto and cpu need no torch here (the loops run on the CPU)
        resolve_device(args.device)
    if args.frame:
        return _frame_dataset(args)
    system = make_system(args.system)
    controller = args.controller or system.default_controller
    make_controller(controller, system)
    delays = tuple(args.delays or system.default_delays)
    box: tuple[tuple[float, float], ...] = ()
    if args.delay_box:
        box = check_box(args.delay_box, system.m, args.dt)
        delays = box_centre(box, args.dt)
    cfg = DatasetConfig(
        system=args.system,
        controller=controller,
        delays=delays,
        delay_box=box,
        draw_box=check_sub_box(args.draw_box, box, system.m, args.dt) if args.draw_box else (),
        device=args.device,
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


def _frame_dataset(args: argparse.Namespace) -> int:
    from delay_comp_ros.core.errors import ConfigError
    from delay_comp_ros.core.neural.frame_dataset import FrameDatasetConfig, generate_and_save

    try:
        loops = _floats(args.frame)
    except argparse.ArgumentTypeError:
        loops = ()
    if len(loops) != 3 or any(v != int(v) for v in loops):
        raise ConfigError(
            f"frame: {args.frame!r} not accepted; give three loop counts F8,CIRCLE,GOAL"
        )
    cfg = FrameDatasetConfig(
        delays=tuple(args.delays or (0.25, 0.6)),
        dt=args.dt,
        T=args.T,
        loops=(int(loops[0]), int(loops[1]), int(loops[2])),
        noise=args.noise,
        sample_fraction=args.fraction,
        nx=args.nx,
        seed=args.seed,
        input_resampling=args.input_resampling,
    )
    say = None if args.no_progress else (lambda s: print(s, file=sys.stderr, flush=True))
    paths, wall = generate_and_save(cfg, args.out, say)
    for path in paths:
        print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB)")
    print(f"dataset: {sum(cfg.loops)} loops in the frame, wall time {wall:.1f} s")
    return 0


def cmd_train(args: argparse.Namespace) -> int:
    from delay_comp_ros.core.neural.device import resolve_device
    from delay_comp_ros.core.neural.fit import fit
    from delay_comp_ros.core.neural.train import TrainConfig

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
    from delay_comp_ros.core.errors import ConfigError

    try:
        return int(args.func(args))
    except (ConfigError, UsageError) as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
