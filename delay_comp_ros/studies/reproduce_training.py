"""The dataset and training stages of ``delay-comp reproduce`` (``dataset``, ``train``)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.studies.reproduce import recipe_stages, resampling_of
from delay_comp_ros.studies.reproduce_run import Run, shown

if TYPE_CHECKING:
    from delay_comp_ros.core.neural.train import TrainConfig


def stage_dataset(run: Run) -> None:
    """SPEC §4 datasets via the dataset module (``delay-comp dataset``), one per input
    resampling the recipe's kinds train on."""
    c = run.cfg
    run.results["dataset"] = {}
    for resampling in sorted({resampling_of(c.recipe, kind) for kind in c.kinds}):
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
    paths, wall = generate_and_save(dcfg, out, run.command, progress=run.progress)
    info = []
    for path in paths:
        with np.load(path) as z:
            split = z["split"]
        info.append(
            {
                "path": shown(path),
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


def train_argv(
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


def train_config(
    kind: str, st: dict[str, Any], seed: int, init: Path | None, threads: int, device: str = "cpu"
) -> TrainConfig:
    """The training configuration of one stage for one predictor, as ``delay-comp train``
    builds it from :func:`train_argv` (options typed as its parser types them)."""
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
    argvs = [train_argv(kind, d, o, st, seed, i) for d, o, i in zip(data, outs, inits, strict=True)]
    jobs = [
        FitJob(
            data=[str(p) for p in d],
            cfg=train_config(kind, st, seed, i, each, device),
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
        stages = recipe_stages(c.recipe, kind, c.quick, c.epochs)
        finals = run.model_paths(kind)
        base = run.data_dir / resampling_of(c.recipe, kind)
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
                    resampling_of(c.recipe, kind),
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
                {"path": shown(o), "stage": n, "command": "delay-comp " + " ".join(a)}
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
