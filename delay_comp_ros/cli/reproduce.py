"""``delay-comp reproduce``: dataset -> training -> Table I -> Table II -> Figure 1, end to end.

Each stage is the repository's own function: that of ``delay-comp dataset`` (generation), of
``delay-comp train`` (``core.neural.fit``, one checkpoint per operator, P_1 and P_2 side by side
in worker processes; a quick run trains them in its own process), ``evaluate-models`` (Table
I), the predictor timing of ``bench predictors`` (Table II) and ``simulate`` (Figure 1). Writes
``table1.md``, ``table2.md``, ``figure1.png``, ``results.json`` and ``README.md`` under
``--out``.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.registry import NEURAL_PREDICTORS, make_predictor
from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import SimResult, build, simulate
from delay_comp_ros.studies import reproduce as rp

if TYPE_CHECKING:
    from delay_comp_ros.core.neural.train import TrainConfig

STAGES = ("dataset", "training", "table1", "table2", "figure1")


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
        choices=sorted(rp.RECIPES),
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


def _config(args: argparse.Namespace) -> rp.ReproduceConfig:
    cfg = rp.ReproduceConfig.quick_run() if args.quick else rp.ReproduceConfig()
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


class Run:
    """One pipeline run: its folders, stage timings and collected results."""

    def __init__(self, args: argparse.Namespace, cfg: rp.ReproduceConfig) -> None:
        self.args, self.cfg = args, cfg
        out = args.out or (
            tempfile.mkdtemp(prefix="delay_comp_reproduce_") if cfg.quick else "results"
        )
        self.out = Path(out)
        self.out.mkdir(parents=True, exist_ok=True)
        default_work = self.out / "work" if cfg.quick else Path("data/reproduce")
        self.work = Path(args.work_dir) if args.work_dir else default_work
        self.data_dir = self.work / "data"
        if cfg.use_shipped_models:
            self.models_dir: Path | None = Path(args.models_dir) if args.models_dir else None
        else:
            self.models_dir = Path(args.models_dir) if args.models_dir else self.work / "models"
        self.stages: list[dict[str, Any]] = []
        self.sizes: list[str] = []
        self.notes: list[str] = []
        self.results: dict[str, Any] = {}
        self.progress = not args.no_progress

    def model_paths(self, kind: str, m: int = 2) -> list[Path]:
        """Checkpoints of one kind: the run's models folder or the shipped ones."""
        from delay_comp_ros.core.neural.predictor import default_model_paths

        paths = default_model_paths(kind, m)
        return [self.models_dir / p.name for p in paths] if self.models_dir else paths

    def stage(self, name: str, what: str, fn: Callable[[], None]) -> None:
        """Run one stage and record its wall time."""
        start = time.perf_counter()
        fn()
        wall = time.perf_counter() - start
        self.stages.append({"name": name, "wall_s": wall, "what": what})
        print(f"reproduce: {name} done in {wall:.1f} s", file=sys.stderr, flush=True)


# ----------------------------------------------------------------------------------- stages


def stage_dataset(run: Run) -> None:
    """SPEC §4 datasets via the dataset module (``delay-comp dataset``), one per input
    resampling the recipe's kinds train on."""
    c = run.cfg
    run.results["dataset"] = {}
    for resampling in sorted({rp.resampling_of(c.recipe, kind) for kind in c.kinds}):
        info, wall, dcfg = _make_dataset(run, run.data_dir / resampling, resampling)
        run.results["dataset"][resampling] = {"config": dcfg, "files": info, "wall_s": wall}
        run.sizes.append(
            f"dataset ({resampling} inputs, {wall:.1f} s): {c.trajectories} closed loops x "
            f"{c.T_data} s under the exact predictor, x0 = (1, 1, 1) + U(-0.2, 0.2)^3, "
            f"disturbance U(-{c.noise}, {c.noise}) on dX/dt, 20 % of the steps sampled, NX = "
            f"{c.nx}, seed {c.seed}; pairs per predictor: "
            + "; ".join(
                f"P_{i + 1} {d['samples']:,} (train {d['train']:,} / val {d['val']:,} / "
                f"test {d['test']:,})"
                for i, d in enumerate(info)
            )
        )


def _make_dataset(
    run: Run, out: Path, resampling: str, rollout: str = "exact", rollout_models: str = ""
) -> tuple[list[dict[str, Any]], float, dict[str, Any]]:
    """One ``delay-comp dataset`` into out; per-file split sizes, wall time, configuration."""
    from delay_comp_ros.core.neural.dataset import DatasetConfig, generate_and_save

    c = run.cfg
    dcfg = DatasetConfig(
        trajectories=c.trajectories,
        T=c.T_data,
        noise=c.noise,
        nx=c.nx,
        seed=c.seed,
        input_resampling=resampling,
        rollout=rollout,
        rollout_models=rollout_models,
        device=c.device,
    )
    paths, wall = generate_and_save(dcfg, out, progress=run.progress)
    info = []
    for path in paths:
        with np.load(path) as z:
            split = z["split"]
        info.append(
            {
                "path": _shown(path),
                "samples": int(split.size),
                "train": int((split == 0).sum()),
                "val": int((split == 1).sum()),
                "test": int((split == 2).sum()),
            }
        )
    return info, wall, dcfg.__dict__


#: train options of a recipe stage and their types (those of ``delay-comp train``)
STAGE_OPTIONS: dict[str, type[int] | type[float] | type[str]] = {
    "epochs": int,
    "batch": int,
    "lr": float,
    "gamma": float,
    "schedule": str,
    "warmup": float,
    "lr_floor": float,
    "epoch_fraction": float,
    "early_weight": float,
    "early_steps": int,
}


def _train_argv(
    kind: str, data: list[Path], out: Path, st: dict[str, Any], seed: int, init: Path | None
) -> list[str]:
    """``delay-comp train`` arguments of one stage for one predictor (the recorded command)."""
    argv = [a for d in data for a in ("--data", str(d))]
    argv = ["train", *argv, "--kind", kind, "--out", str(out), "--seed", str(seed)]
    for key in STAGE_OPTIONS:
        if key in st:
            argv += ["--" + key.replace("_", "-"), str(st[key])]
    for key, value in st.get("model", {}).items():
        argv += ["--model-opt", f"{key}={json.dumps(value)}"]
    if init is not None:
        argv += ["--init", str(init)]
    return argv


def _train_config(
    kind: str, st: dict[str, Any], seed: int, init: Path | None, threads: int, device: str = "cpu"
) -> TrainConfig:
    """The training configuration of one stage for one predictor, as ``delay-comp train``
    builds it from :func:`_train_argv` (options typed as its parser types them)."""
    from delay_comp_ros.core.neural.train import TrainConfig

    options: dict[str, Any] = {
        key: cast(st[key]) for key, cast in STAGE_OPTIONS.items() if key in st
    }
    model = {key: json.loads(json.dumps(value)) for key, value in st.get("model", {}).items()}
    return TrainConfig(
        kind=kind,
        seed=seed,
        threads=threads,
        init=str(init) if init else "",
        model=model,
        device=device,
        **options,
    )


def _run_trainings(
    kind: str,
    data: list[list[Path]],
    outs: list[Path],
    st: dict[str, Any],
    seed: int,
    inits: list[Path | None],
    threads: int,
    device: str = "cpu",
    in_process: bool = False,
) -> list[list[str]]:
    """The trainings of one stage, each in a worker process: side by side when there are
    threads for each (one thread each: small models gain little from a second one), else one
    after the other; with ``in_process`` (a quick run's tiny models, which train in less time
    than a worker takes to start) one after the other in this process, with the same
    configurations. Their ``delay-comp train`` arguments (without threads and progress)."""
    import torch

    from delay_comp_ros.core.neural.fit import FitJob, fit_all

    parallel = threads >= len(outs)
    each = max(1, threads // len(outs)) if parallel else threads
    argvs = [
        _train_argv(kind, d, o, st, seed, i) for d, o, i in zip(data, outs, inits, strict=True)
    ]
    jobs = [
        FitJob(
            data=[str(p) for p in d],
            cfg=_train_config(kind, st, seed, i, each, device),
            out=str(o),
            command=" ".join(
                ["delay-comp", *argv, "--threads", str(each), "--device", device, "--no-progress"]
            ),
        )
        for d, o, i, argv in zip(data, outs, inits, argvs, strict=True)
    ]
    for job in jobs:
        job.cfg.validate()
    if in_process:
        saved = torch.get_num_threads()
        try:
            lines = [job.run() for job in jobs]
        finally:
            torch.set_num_threads(saved)
    else:
        lines = fit_all(jobs, parallel)
    for line in lines:
        print(line, flush=True)
    return argvs


def stage_training(run: Run) -> None:
    """The recipe's ``delay-comp train`` stages for every kind and predictor (P_1, P_2 side by
    side), with on-policy datasets between stages where the recipe asks for them."""
    c = run.cfg
    assert run.models_dir is not None
    trained = []
    for kind in c.kinds:
        stages = rp.recipe_stages(c.recipe, kind, c.quick, c.epochs)
        finals = run.model_paths(kind)
        base = run.data_dir / rp.resampling_of(c.recipe, kind)
        data = [[base / f"p{i}.npz"] for i in range(1, len(finals) + 1)]
        previous: list[Path] | None = None
        for n, st in enumerate(stages, start=1):
            if st.get("on_policy"):
                if previous is None:
                    raise ConfigError(
                        f"recipe: {kind} stage {n} is on-policy but has no "
                        "previous stage to close the loops"
                    )
                out = run.work / "on_policy" / f"{kind}_stage{n}"
                info, wall, _ = _make_dataset(
                    run,
                    out,
                    rp.resampling_of(c.recipe, kind),
                    rollout=kind,
                    rollout_models=str(previous[0].parent),
                )
                data = [[*d, out / f"p{i}.npz"] for i, d in enumerate(data, start=1)]
                run.sizes.append(
                    f"{kind} stage {n}: on-policy dataset ({wall:.1f} s), loops "
                    f"closed by the stage-{n - 1} {kind}: "
                    + "; ".join(f"P_{i} {d['samples']:,}" for i, d in enumerate(info, start=1))
                )
            outs = (
                finals
                if n == len(stages)
                else [run.work / "stages" / f"stage{n}" / p.name for p in finals]
            )
            for path in outs:
                path.parent.mkdir(parents=True, exist_ok=True)
            inits = [previous[i] if st.get("init") and previous else None for i in range(len(outs))]
            argvs = _run_trainings(
                kind, data, outs, st, c.seed, inits, c.train_threads, c.device, c.quick
            )
            trained += [
                {"path": _shown(o), "stage": n, "command": "delay-comp " + " ".join(a)}
                for a, o in zip(argvs, outs, strict=True)
            ]
            previous = outs
        run.sizes.append(
            f"training {kind} ({c.recipe} recipe): "
            + "; ".join(
                f"stage {n}: " + ", ".join(f"{k} {v}" for k, v in st.items() if v != {})
                for n, st in enumerate(stages, start=1)
            )
            + f"; seed {c.seed}"
        )
    run.results["trained_models"] = trained


def _shown(path: Path) -> str:
    """A path relative to the working folder or the repository when it lies inside one."""
    resolved = Path(path).resolve()
    for base in (Path.cwd(), Path(__file__).resolve().parents[2]):
        if resolved.is_relative_to(base):
            return str(resolved.relative_to(base))
    return str(resolved)


def describe_models(run: Run) -> None:
    """Record what the evaluated checkpoints are (sizes, training record)."""
    from delay_comp_ros.core.neural.checkpoint import read_checkpoint

    models = {}
    for kind in run.cfg.kinds:
        rows = []
        for path in run.model_paths(kind):
            ck = read_checkpoint(path)
            tr = ck["training"]
            rows.append(
                {
                    "path": _shown(path),
                    "parameters": int(ck["parameter_count"]),
                    "config": ck["config"],
                    "errors": tr.get("errors"),
                    "train_wall_s": tr.get("wall_time_s"),
                    "samples": tr.get("samples"),
                    "recipe": tr.get("config"),
                    "data": ck.get("data"),
                }
            )
        models[kind] = rows
    run.results["models"] = models
    if run.cfg.use_shipped_models:
        for kind, rows in models.items():
            for i, r in enumerate(rows, start=1):
                d = r["data"] or {}
                rec = r["recipe"] or {}
                wall = r["train_wall_s"]
                run.sizes.append(
                    f"{kind} P_{i} ({r['path']}): {r['parameters']:,} parameters, trained on "
                    f"{d.get('trajectories', '?')} trajectories x {d.get('T', '?')} s "
                    f"({d.get('size', '?')} pairs; split {r['samples']}), seed "
                    f"{rec.get('seed', '?')}, {rec.get('epochs', '?')} epochs, batch "
                    f"{rec.get('batch', '?')}, lr {rec.get('lr', '?')}, gamma "
                    f"{rec.get('gamma', '?')}, epoch fraction {rec.get('epoch_fraction', 1.0)}; "
                    "training wall time "
                    f"{wall if wall is None else round(float(wall))} s"
                )


def stage_table1(run: Run) -> None:
    """SPEC §5 Table I via ``evaluate_models``."""
    from delay_comp_ros.studies.evaluate import evaluate_models

    c = run.cfg
    names = ["exact", "fixed_point", *c.kinds]
    rows = evaluate_models(
        names,
        c.test_trajectories,
        c.test_seed,
        c.T_test,
        0.0,
        str(run.models_dir) if run.models_dir else None,
        threads=1,
        fixed_point_trajectories=c.table1_fixed_point_trajectories,
    )
    run.results["table1"] = rows
    fp_loops = min(c.table1_fixed_point_trajectories, c.test_trajectories)
    run.sizes.append(
        f"Table I: {c.test_trajectories} closed loops x {c.T_test} s per predictor from the "
        f"held-out seed {c.test_seed} (initial states (1, 1, 1) + U(-0.2, 0.2)^3, no "
        "disturbance), fixed point at dx = 0.01"
        + (f" on the first {fp_loops}" if fp_loops < c.test_trajectories else "")
    )


def stage_models_and_table1(run: Run) -> None:
    """What the evaluated checkpoints are, then Table I."""
    describe_models(run)
    stage_table1(run)


def stage_table2(run: Run) -> None:
    """ms per control step, all methods side by side on one thread (``bench`` timing)."""
    import torch

    from delay_comp_ros.studies.bench import sample_states, time_predictor

    c = run.cfg
    torch.set_num_threads(1)
    scenario = Scenario(T=c.T_table2)
    system, controller, delays, _ = build(scenario)
    samples = sample_states(scenario, c.table2_samples)
    every = max(len(samples) // max(c.table2_fixed_point_samples, 1), 1)
    rows: list[dict[str, Any]] = []

    def timed(method: str, dx: float | None, predictor: Any, subset: list[Any]) -> None:
        ms, _, iters = time_predictor(predictor, subset)
        rows.append(
            {
                "method": method,
                "dx": dx,
                "nx": rp.grid_points(dx) if dx else None,
                "ms": ms,
                "samples": len(subset),
                "iterations": iters or None,
                "note": "",
            }
        )

    timed("exact", None, make_predictor("exact", system, controller, delays), samples)
    for dx in rp.PAPER_DX:
        fp = make_predictor("fixed_point", system, controller, delays, dx=dx)
        timed("fixed_point", dx, fp, samples[::every])
    for kind in c.kinds:
        paths = run.model_paths(kind)
        for dx in rp.PAPER_DX:
            try:
                pred = make_predictor(
                    kind, system, controller, delays, model_paths=paths, nx=rp.grid_points(dx)
                )
            except ConfigError as exc:
                rows.append(
                    {
                        "method": kind,
                        "dx": dx,
                        "nx": rp.grid_points(dx),
                        "ms": None,
                        "samples": 0,
                        "note": "n/a (grid-bound)",
                        "why": str(exc),
                    }
                )
                continue
            timed(kind, dx, pred, samples)
    run.results["table2"] = rows
    run.sizes.append(
        f"Table II: {len(samples)} control steps along a {c.T_table2} s closed loop for exact "
        f"and the networks, {len(samples[::every])} for fixed point; median ms, one thread"
    )


def stage_figure1(run: Run) -> None:
    """One test trajectory under each predictor, overlaid."""
    from delay_comp_ros.studies.evaluate import test_initial_states

    c = run.cfg
    x0s, _ = test_initial_states(c.test_trajectories, c.test_seed)
    x0 = tuple(float(v) for v in x0s[0])
    runs: dict[str, SimResult] = {}
    for name in c.figure_predictors:
        options: dict[str, Any] = {}
        if name not in ("exact", "fixed_point"):
            options = {"model_paths": [str(p) for p in run.model_paths(name)]}
        runs[name] = simulate(Scenario(predictor=name, x0=x0, T=c.T_test, options=options))
    system, _, _, _ = build(Scenario())
    rp.plot_figure1(
        runs,
        system.state_names,
        system.input_names,
        run.out / "figure1.png",
        f"Figure 1: closed loop from x0 = ({x0[0]:.3f}, {x0[1]:.3f}, {x0[2]:.3f}) "
        "(test trajectory 1), D = (0.25, 0.6) s",
    )
    run.results["figure1"] = {
        "x0": list(x0),
        "predictors": list(runs),
        "l2": {k: r.summary()["l2"] for k, r in runs.items()},
        "max_prediction_error": {k: r.summary()["max_prediction_error"] for k, r in runs.items()},
    }


# ----------------------------------------------------------------------------------- driver


def run_reproduce(args: argparse.Namespace) -> int:
    """Run the stages in order and write the results folder."""
    from tqdm import tqdm

    cfg = _config(args)
    run = Run(args, cfg)
    start = time.perf_counter()
    plan: list[tuple[str, str, Callable[[], None]]] = []
    if not cfg.kinds:
        run.notes.append("no neural operators asked (--kinds ''): exact and fixed_point only")
    elif not cfg.use_shipped_models:
        plan += [
            (
                "dataset",
                "closed loops under exact, sampled into operator pairs",
                lambda: stage_dataset(run),
            ),
            (
                "training",
                f"{len(cfg.kinds) * 2} operators ({', '.join(cfg.kinds)} x P_1, P_2)",
                lambda: stage_training(run),
            ),
        ]
    else:
        run.notes.append(
            "dataset and training skipped (--use-shipped-models): the evaluated "
            "checkpoints and their training records are listed under sizes"
        )
    plan += [
        (
            "table1",
            "closed-loop test of exact, fixed_point and the networks",
            lambda: stage_models_and_table1(run),
        ),
        ("table2", "ms per control step, one thread, side by side", lambda: stage_table2(run)),
        ("figure1", "one test trajectory per predictor", lambda: stage_figure1(run)),
    ]
    bar = tqdm(
        total=len(plan), desc="reproduce", unit="stage", disable=not run.progress, file=sys.stderr
    )
    for name, what, fn in plan:
        bar.set_postfix_str(name)
        run.stage(name, what, fn)
        bar.update()
    bar.close()
    write_results(run, time.perf_counter() - start)
    print((run.out / "table1.md").read_text())
    print((run.out / "table2.md").read_text())
    print(f"reproduce: results in {run.out} ({time.perf_counter() - start:.1f} s)")
    return 0


def write_results(run: Run, wall: float) -> None:
    """results.json, then the Markdown pages rendered from it."""
    command = "delay-comp " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    if run.cfg.quick:
        run.notes.append(
            "quick run: sizes far below the paper's; the numbers only show that "
            "the pipeline works end to end"
        )
    res = {
        "command": command,
        "wall_time_s": wall,
        "config": run.cfg.to_dict(),
        "machine": rp.machine(),
        "stages": run.stages,
        "sizes": run.sizes,
        "notes": run.notes,
        "seeds": {"dataset": run.cfg.seed, "training": run.cfg.seed, "test": run.cfg.test_seed},
        "models_dir": str(run.models_dir) if run.models_dir else "shipped",
        "paper": {
            "table1": rp.PAPER_TABLE_I,
            "table2_ms": rp.PAPER_TABLE_II,
            "table2_dx": list(rp.PAPER_DX),
        },
        **run.results,
    }
    (run.out / "results.json").write_text(json.dumps(rp.clean_json(res), indent=2))
    render(run.out)


def render(out: Path) -> None:
    """table1.md, table2.md and README.md from OUT/results.json (figure1.png is beside it)."""
    res = json.loads((out / "results.json").read_text())
    command = res["command"]
    t1 = rp.table1_markdown(res["table1"])
    t2 = rp.table2_markdown(res["table2"])
    (out / "table1.md").write_text(
        rp.table_file(
            "Table I: accuracy of the predictor approximations", t1, rp.TABLE1_NOTE, command
        )
    )
    (out / "table2.md").write_text(
        rp.table_file("Table II: computation time (ms)", t2, rp.TABLE2_NOTE, command)
    )
    fig = res["figure1"]
    caption = (
        "Closed loop from test initial state 1 under "
        + ", ".join(fig["predictors"])
        + "; trajectory L2: "
        + ", ".join(f"{k} {v:.4f}" for k, v in fig["l2"].items())
        + "."
    )
    md = {
        "table1_md": t1 + "\n\n" + rp.TABLE1_NOTE,
        "table2_md": t2 + "\n\n" + rp.TABLE2_NOTE,
        "figure1_caption": caption,
    }
    (out / "README.md").write_text(rp.readme_markdown({**res, **md}))
