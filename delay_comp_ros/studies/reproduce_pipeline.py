"""``delay-comp reproduce``: dataset -> training -> Table I -> Table II -> Figure 1, in order."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable

from delay_comp_ros.studies.reproduce_evaluation import stage_models_and_table1, stage_table2
from delay_comp_ros.studies.reproduce_figure import stage_figure1
from delay_comp_ros.studies.reproduce_report import write_results
from delay_comp_ros.studies.reproduce_run import Run
from delay_comp_ros.studies.reproduce_training import stage_dataset, stage_training

STAGES = ("dataset", "training", "table1", "table2", "figure1")


def run_pipeline(run: Run) -> int:
    """Run the stages in order and write the results folder."""
    from tqdm import tqdm

    cfg = run.cfg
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
