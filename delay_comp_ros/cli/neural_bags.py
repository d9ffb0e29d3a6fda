"""``delay-comp train --from-bags``: corrections of a base predictor learned from recordings."""

from __future__ import annotations

import argparse
from pathlib import Path

from delay_comp_ros.core.errors import ConfigError


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The flags of the recorded-pairs path of ``train`` (``--epochs``, ``--batch``, ``--lr``,
    ``--seed``, ``--threads``, ``--out`` are shared with the operator path)."""
    p.add_argument(
        "--from-bags",
        nargs="+",
        default=None,
        metavar="DIR",
        help="learn corrections of a base predictor from recorded runs instead: bag folders, or "
        "folders of them (delay-comp run, record or the logger); needs --robot-model",
    )
    p.add_argument(
        "--robot-model",
        type=Path,
        default=None,
        help="from-bags: the robot model (identify --robot-model-out): its dead times are the "
        "horizons; with --base model the exact predictor with it is the base",
    )
    p.add_argument(
        "--base",
        default="model",
        help="from-bags: model (the robot model's prediction, corrected; default) or none "
        "(the whole displacement learned)",
    )
    p.add_argument("--system", default="unicycle", help="from-bags: the recorded system")
    p.add_argument("--dt", type=float, default=0.01, help="from-bags: the command step, s")
    p.add_argument(
        "--every", type=int, default=2, help="from-bags: a sample at every N-th odometry (2)"
    )
    p.add_argument(
        "--block", type=int, default=4, help="from-bags: history steps averaged per feature (4)"
    )
    p.add_argument(
        "--motion-steps",
        type=int,
        default=2,
        help="from-bags: the measured motion over this many steps before a sample (2; 0 = none)",
    )
    p.add_argument("--width", type=int, default=128, help="from-bags: hidden units (128)")
    p.add_argument("--depth", type=int, default=2, help="from-bags: hidden layers (2)")


def cmd_train_from_bags(args: argparse.Namespace, command: str) -> int:
    """Train and print the summary; nothing is written on bad input."""
    from delay_comp_ros.core.neural.correction import CorrectionConfig
    from delay_comp_ros.core.registry import make_system
    from delay_comp_ros.core.robot_model import RobotModel
    from delay_comp_ros.studies.learned_training import summary, train_from_bags

    out = Path(args.out)
    if not out.parent.is_dir():
        raise ConfigError(f"out: folder {str(out.parent)!r} does not exist; create it first")
    for name in ("every", "block"):
        if getattr(args, name) < 1:
            raise ConfigError(f"{name}: {getattr(args, name)} not accepted; give an integer >= 1")
    if args.motion_steps < 0:
        raise ConfigError(f"motion-steps: {args.motion_steps} not accepted; give an integer >= 0")
    cfg = CorrectionConfig(
        width=args.width,
        depth=args.depth,
        epochs=args.epochs,
        batch=args.batch,
        lr=args.lr,
        weight_decay=args.weight_decay,
        seed=args.seed,
        threads=args.threads,
        early_weight=args.early_weight,
        early_steps=args.early_steps,
    )
    m = make_system(args.system).m
    model = RobotModel.load(args.robot_model, m) if args.robot_model is not None else None
    card = train_from_bags(
        args.from_bags,
        out,
        args.base,
        model,
        str(args.robot_model),
        args.system,
        args.dt,
        cfg,
        every=args.every,
        block=args.block,
        motion_steps=args.motion_steps,
        command=command,
        progress=not args.no_progress,
    )
    print(summary(card))
    return 0
