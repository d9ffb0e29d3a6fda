"""The results folder of ``delay-comp reproduce``: results.json, the table pages and README.md."""

from __future__ import annotations

import json
import math
import os
import platform
from pathlib import Path
from typing import Any

import numpy as np

from delay_comp_ros.studies.paper import PAPER_DX, PAPER_TABLE_I, PAPER_TABLE_II
from delay_comp_ros.studies.reproduce_run import Run
from delay_comp_ros.studies.reproduce_tables import (
    TABLE1_NOTE,
    TABLE2_NOTE,
    table1_markdown,
    table2_markdown,
    table_file,
)


def machine() -> dict[str, Any]:
    """Cores, CPU model and software of this machine."""
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        affinity = len(os.sched_getaffinity(0))
    except AttributeError:
        affinity = os.cpu_count() or 0
    import numba
    import torch

    return {
        "cores": affinity,
        "cpu": cpu,
        "platform": platform.platform(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "torch": torch.__version__,
    }


def clean_json(v: Any) -> Any:
    """Non-finite floats to None, numpy scalars and tuples to plain types (strict JSON)."""
    if isinstance(v, dict):
        return {str(k): clean_json(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [clean_json(x) for x in v]
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, Path):
        return str(v)
    return v


def readme_markdown(res: dict[str, Any]) -> str:
    """results/README.md: command, stages and wall times, machine, seeds, sizes, the tables."""
    cfg, m = res["config"], res["machine"]
    lines = [
        "# Reproducing the paper: Table I, Table II, Figure 1",
        "",
        f"Command: `{res['command']}`  ",
        f"Total wall time: {res['wall_time_s']:.1f} s  ",
        f"Machine: {m['cores']} cores ({m['cpu']}), {m['platform']}; Python {m['python']}, "
        f"numpy {m['numpy']}, numba {m['numba']}, torch {m['torch']} (CPU)",
        "",
        "| stage | wall time [s] | what |",
        "|---|---|---|",
    ]
    for st in res["stages"]:
        lines.append(f"| {st['name']} | {st['wall_s']:.1f} | {st['what']} |")
    lines += ["", "## Sizes and seeds", ""]
    lines += [f"* {item}" for item in res["sizes"]]
    lines += [
        "",
        "## Table I",
        "",
        res["table1_md"],
        "",
        "## Table II",
        "",
        res["table2_md"],
        "",
        "## Figure 1",
        "",
        "![figure1](figure1.png)",
        "",
        res["figure1_caption"],
        "",
    ]
    if res.get("notes"):
        lines += ["## Notes", ""] + [f"* {n}" for n in res["notes"]] + [""]
    lines += [f"Configuration: `{cfg}`", ""]
    return "\n".join(lines)


def write_results(run: Run, wall: float) -> None:
    """results.json, then the Markdown pages rendered from it."""
    if run.cfg.quick:
        run.notes.append(
            "quick run: sizes far below the paper's; the numbers only show that "
            "the pipeline works end to end"
        )
    res = {
        "command": run.command,
        "wall_time_s": wall,
        "config": run.cfg.to_dict(),
        "machine": machine(),
        "stages": run.stages,
        "sizes": run.sizes,
        "notes": run.notes,
        "seeds": {"dataset": run.cfg.seed, "training": run.cfg.seed, "test": run.cfg.test_seed},
        "models_dir": str(run.models_dir) if run.models_dir else "shipped",
        "paper": {
            "table1": PAPER_TABLE_I,
            "table2_ms": PAPER_TABLE_II,
            "table2_dx": list(PAPER_DX),
        },
        **run.results,
    }
    (run.out / "results.json").write_text(json.dumps(clean_json(res), indent=2))
    render(run.out)


def render(out: Path) -> None:
    """table1.md, table2.md and README.md from OUT/results.json (figure1.png is beside it)."""
    res = json.loads((out / "results.json").read_text())
    command = res["command"]
    t1 = table1_markdown(res["table1"])
    t2 = table2_markdown(res["table2"])
    (out / "table1.md").write_text(
        table_file("Table I: accuracy of the predictor approximations", t1, TABLE1_NOTE, command)
    )
    (out / "table2.md").write_text(
        table_file("Table II: computation time (ms)", t2, TABLE2_NOTE, command)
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
        "table1_md": t1 + "\n\n" + TABLE1_NOTE,
        "table2_md": t2 + "\n\n" + TABLE2_NOTE,
        "figure1_caption": caption,
    }
    (out / "README.md").write_text(readme_markdown({**res, **md}))
