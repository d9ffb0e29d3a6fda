"""``delay-comp reproduce``: dataset -> training -> Table I -> Table II -> Figure 1, end to end.

Each stage is the repository's own function: that of ``delay-comp dataset`` (generation), of
``delay-comp train`` (``core.neural.fit``, one checkpoint per operator, P_1 and P_2 side by side
in worker processes; a quick run trains them in its own process), ``evaluate-models`` (Table
I), the predictor timing of ``bench predictors`` (Table II) and ``simulate`` (Figure 1). Writes
``table1.md``, ``table2.md``, ``figure1.png``, ``results.json`` and ``README.md`` under
``--out``. The stages are run by ``studies.reproduce_pipeline``; this module parses the command.
"""

from __future__ import annotations

import argparse

from delay_comp_ros.cli.provenance import command_line
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.registry import NEURAL_PREDICTORS
from delay_comp_ros.studies.reproduce import RECIPES, ReproduceConfig
from delay_comp_ros.studies.reproduce_pipeline import run_pipeline
from delay_comp_ros.studies.reproduce_run import Run


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``reproduce``."""
    p = sub.add_parser(
        "reproduce",
        help="the paper's Table I, Table II and Figure 1 from scratch, into results/",
        description="Dataset -> training -> Table I -> Table II -> Figure 1 at the paper's size "
        "(100 trajectories, 30 epochs, 25 test trajectories), writing table1.md, table2.md, "
        "figure1.png, results.json and README.md. --quick runs the same pipeline at a size CI "
        "affords.",
    )
    p.add_argument(
        "--out",
        default=None,
        help="results folder (default results/; with --quick a new temporary folder)",
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help="tiny sizes: 4 trajectories x 2 s, tiny models, 2 epochs, 2 test runs of 1 s",
    )
    p.add_argument(
        "--use-shipped-models",
        action="store_true",
        help="skip dataset and training; evaluate the shipped (or --models-dir) models",
    )
    p.add_argument(
        "--models-dir",
        default=None,
        help="checkpoints {kind}_p{i}.pt: read with --use-shipped-models "
        "(default: the shipped ones), else written here (default: WORK/models)",
    )
    p.add_argument(
        "--work-dir",
        default=None,
        help="dataset and trained models (default data/reproduce; quick: OUT/work)",
    )
    p.add_argument(
        "--kinds", default="fno,deeponet", help="neural operators (default fno,deeponet)"
    )
    p.add_argument("--trajectories", type=int, default=None, help="dataset trajectories")
    p.add_argument(
        "--epochs", type=int, default=None, help="override the epochs of every training stage"
    )
    p.add_argument(
        "--recipe",
        default="shipped",
        choices=sorted(RECIPES),
        help="training recipe: shipped (that of the shipped models, the model card; "
        "default), on_policy (the shipped FNO's second stage replaced by an "
        "on-policy round) or paper (30 epochs, batch 32, lr 1e-3, gamma 0.93 for "
        "every kind)",
    )
    p.add_argument("--test-trajectories", type=int, default=None, help="Table I closed loops")
    p.add_argument("--seed", type=int, default=0, help="dataset and training seed (default 0)")
    p.add_argument("--test-seed", type=int, default=1000, help="held-out test seed (default 1000)")
    p.add_argument("--threads", type=int, default=2, help="training threads (default 2)")
    p.add_argument(
        "--device",
        default="auto",
        help="where the trainings run: auto (CUDA when torch sees a GPU, else the CPU; "
        "default), cpu or cuda; checkpoints are saved from CPU tensors and load on the CPU",
    )
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=run_reproduce)


def reproduce_config(args: argparse.Namespace) -> ReproduceConfig:
    """The sizes and seeds of a run from its arguments (each checked)."""
    cfg = ReproduceConfig.quick_run() if args.quick else ReproduceConfig()
    cfg.kinds = tuple(k.strip() for k in args.kinds.split(",") if k.strip())
    bad = [k for k in cfg.kinds if k not in NEURAL_PREDICTORS]
    if bad:
        raise ConfigError(
            f"kinds: unknown {bad}; accepted: {', '.join(NEURAL_PREDICTORS)} "
            "(or '' for exact and fixed_point only)"
        )
    for key, name in (
        ("trajectories", "trajectories"),
        ("epochs", "epochs"),
        ("test_trajectories", "test-trajectories"),
    ):
        value = getattr(args, key)
        if value is not None:
            if value < 1:
                raise ConfigError(f"{name}: {value} not accepted; give an integer >= 1")
            setattr(cfg, key, value)
    if args.threads < 1:
        raise ConfigError(f"threads: {args.threads} not accepted; give an integer >= 1")
    cfg.seed, cfg.test_seed, cfg.train_threads = args.seed, args.test_seed, args.threads
    from delay_comp_ros.core.neural.device import resolve_device

    resolve_device(args.device)
    cfg.device = args.device
    cfg.use_shipped_models = args.use_shipped_models
    cfg.recipe = args.recipe
    cfg.figure_predictors = ("exact", *cfg.kinds)
    return cfg


def run_of(args: argparse.Namespace) -> Run:
    """The run the arguments ask for: its configuration, command line and folders."""
    return Run(
        reproduce_config(args),
        command_line(),
        out=args.out,
        work_dir=args.work_dir,
        models_dir=args.models_dir,
        progress=not args.no_progress,
    )


def run_reproduce(args: argparse.Namespace) -> int:
    """Run the stages in order and write the results folder."""
    return run_pipeline(run_of(args))
