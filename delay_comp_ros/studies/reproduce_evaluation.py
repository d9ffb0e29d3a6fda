"""The Table I and Table II stages of ``delay-comp reproduce`` (``evaluate-models``, ``bench``)."""

from __future__ import annotations

from typing import Any

from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.registry import make_predictor
from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import build
from delay_comp_ros.studies.paper import PAPER_DX
from delay_comp_ros.studies.reproduce import grid_points
from delay_comp_ros.studies.reproduce_run import Run, shown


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
                    "path": shown(path),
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
                "nx": grid_points(dx) if dx else None,
                "ms": ms,
                "samples": len(subset),
                "iterations": iters or None,
                "note": "",
            }
        )

    timed("exact", None, make_predictor("exact", system, controller, delays), samples)
    for dx in PAPER_DX:
        fp = make_predictor("fixed_point", system, controller, delays, dx=dx)
        timed("fixed_point", dx, fp, samples[::every])
    for kind in c.kinds:
        paths = run.model_paths(kind)
        for dx in PAPER_DX:
            try:
                pred = make_predictor(
                    kind, system, controller, delays, model_paths=paths, nx=grid_points(dx)
                )
            except ConfigError as exc:
                rows.append(
                    {
                        "method": kind,
                        "dx": dx,
                        "nx": grid_points(dx),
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
