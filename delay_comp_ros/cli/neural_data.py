"""``delay-comp dataset``: training data for the predictor operators (SPEC §4)."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from delay_comp_ros.cli.neural_options import add_device, floats, intervals
from delay_comp_ros.cli.provenance import command_line
from delay_comp_ros.core import defaults


def register(sub: Any) -> None:
    """Register ``dataset`` on an argparse subparsers object."""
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
        type=floats,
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
        "--x0-center", type=floats, default=None, help="default: (1, 1, 1) or the system's x0"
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
        type=intervals,
        default=None,
        metavar="LO:HI,...",
        help="one interval of seconds per input, e.g. 0.1:0.4,0.3:0.9: every trajectory draws "
        "its own delays inside it (D_1 < D_2 ...), the data of a delay-generic model; "
        "--delays is then ignored (the box's centre is recorded)",
    )
    p.add_argument(
        "--draw-box",
        type=intervals,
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


def cmd_dataset(args: argparse.Namespace) -> int:
    """Generate the dataset the arguments ask for (fixed delays, a delay box, or --frame)."""
    from delay_comp_ros.core.neural.dataset import DatasetConfig, generate_and_save
    from delay_comp_ros.core.neural.delay_box import box_centre, check_box, check_sub_box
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
    paths, wall = generate_and_save(cfg, args.out, command_line(), progress=not args.no_progress)
    for path in paths:
        print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB)")
    print(f"dataset: {cfg.trajectories} trajectories, wall time {wall:.1f} s")
    return 0


def _frame_dataset(args: argparse.Namespace) -> int:
    """``dataset --frame``: the loops of the guided controller, in the measured state's frame."""
    from delay_comp_ros.core.errors import ConfigError
    from delay_comp_ros.core.neural.frame_dataset import FrameDatasetConfig, generate_and_save

    try:
        loops = floats(args.frame)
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
    paths, wall = generate_and_save(cfg, args.out, command_line(), say)
    for path in paths:
        print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB)")
    print(f"dataset: {sum(cfg.loops)} loops in the frame, wall time {wall:.1f} s")
    return 0
