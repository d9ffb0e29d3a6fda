"""``delay-comp mismatch``: closed loops whose plant delays differ from the predictor's.

Writes ``README.md`` (tables, command, wall time), ``mismatch.json`` and one heat map per
predictor (``heatmap_<predictor>.png``; ``generalisation_<predictor>.png`` for the neural ones).
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from delay_comp_ros.cli.provenance import command_line
from delay_comp_ros.core import defaults
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.registry import NEURAL_PREDICTORS, PREDICTORS
from delay_comp_ros.core.types import DIVERGED_NORM
from delay_comp_ros.studies.mismatch import ALLOW_OTHER_DELAYS, DEFAULT_SCALES, Study, StudyConfig
from delay_comp_ros.studies.mismatch_cells import Cell, CellResult, make_cells, parse_scales
from delay_comp_ros.studies.mismatch_report import (
    generalisation_table,
    mismatch_table,
    plot_diagonal,
    plot_heatmap,
    results_json,
)

NEURAL_OTHER_DELAYS_OPTION = ALLOW_OTHER_DELAYS


def _csv(text: str) -> list[str]:
    return [s.strip() for s in text.split(",") if s.strip()]


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``mismatch``."""
    p = sub.add_parser(
        "mismatch",
        help="closed loops with plant delays other than the predictor's (table + heat maps)",
        description="Delay mismatch study: the plant's true delays are (1 + s_i) D_i (rounded to "
        "whole steps) while the predictor assumes D_i; trajectory L2 relative to the matched "
        "case and the realised prediction error per cell. For the neural predictors also the "
        "generalisation study: the predictor assumes delays it was not trained at (plant = "
        "assumed), compared with exact there.",
    )
    p.add_argument("--out", default="results/mismatch", help="output folder")
    p.add_argument(
        "--predictors",
        default="exact,fixed_point,fno,deeponet",
        help=f"comma list from {', '.join(PREDICTORS)}; neural ones without models "
        "are skipped with a note",
    )
    p.add_argument(
        "--scales",
        default=",".join(str(s) for s in DEFAULT_SCALES),
        help="relative delay changes per input for exact (grid over all inputs)",
    )
    p.add_argument(
        "--slow-scales",
        default="-0.4,0.4",
        help="grid for the step-by-step predictors (fixed_point, neural); the "
        "matched cell is always added",
    )
    p.add_argument(
        "--fixed-point-cells",
        choices=("diagonal", "grid", "none"),
        default="diagonal",
        help="fixed_point runs on the diagonal of --slow-scales (default) or all of it",
    )
    p.add_argument(
        "--generalisation-scales",
        default="-0.4,-0.2,0.2,0.4",
        help="assumed delay changes for the neural generalisation study, or 'none'",
    )
    p.add_argument(
        "--generalisation-cells",
        choices=("diagonal", "grid"),
        default="diagonal",
        help="the diagonal (both delays scaled alike, default) or the whole grid",
    )
    p.add_argument("--system", default="unicycle")
    p.add_argument("--delays", default=None, help="nominal D_1..D_m in s (default: the system's)")
    p.add_argument("--dt", type=float, default=defaults.DT)
    p.add_argument("--T", type=float, default=defaults.T)
    p.add_argument(
        "--trajectories",
        type=int,
        default=1,
        help="initial states: 1 = the system's x0; more = x0 + U(-0.2, 0.2) seeded",
    )
    p.add_argument("--noise", type=float, default=0.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--dx", type=float, default=defaults.DX, help=f"fixed_point grid (default {defaults.DX:g})"
    )
    p.add_argument("--models-dir", default=None, help="neural checkpoints (default: shipped)")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=run_mismatch)


def _config(args: argparse.Namespace) -> StudyConfig:
    if args.trajectories < 1:
        raise ConfigError(f"trajectories: {args.trajectories} not accepted; give an integer >= 1")
    delays = _delays(args.delays) if args.delays else None
    cfg = StudyConfig(
        system=args.system,
        delays=delays,
        dt=args.dt,
        T=args.T,
        noise=args.noise,
        seed=args.seed,
        dx=args.dx,
    )
    study = Study(cfg)
    x0 = np.asarray(study.system.default_x0, dtype=np.float64)
    if args.trajectories > 1:
        rng = np.random.default_rng(args.seed)
        x0s = x0 + rng.uniform(-0.2, 0.2, size=(args.trajectories, x0.size))
        cfg.x0 = tuple(tuple(float(v) for v in row) for row in x0s)
    if args.models_dir:
        for name in NEURAL_PREDICTORS:
            cfg.options[name] = {
                "model_paths": [
                    str(Path(args.models_dir) / f"{name}_p{i}.pt")
                    for i in range(1, study.nominal.m + 1)
                ]
            }
    return cfg


def _delays(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(v) for v in text.replace(",", " ").split())
    except ValueError:
        raise ConfigError(f"delays: {text!r} not accepted; give seconds, e.g. 0.25,0.6") from None


def _bar(total: int, desc: str, disable: bool) -> Any:
    from tqdm import tqdm

    return tqdm(
        total=total, desc=desc, unit="cell", disable=disable, file=sys.stderr, mininterval=0.5
    )


def _neural_available(study: Study, name: str) -> str:
    """'' if the neural predictor loads at the nominal delays, else why not."""
    try:
        study.predictor(name, study.nominal)
    except ConfigError as exc:
        return str(exc)
    except ImportError as exc:
        return f"neural predictors not available in this build: {exc}"
    return ""


def run_mismatch(args: argparse.Namespace) -> int:
    """Run the studies and write the folder."""
    start = time.perf_counter()
    names = _csv(args.predictors)
    unknown = [n for n in names if n not in PREDICTORS]
    if unknown:
        raise ConfigError(f"predictors: unknown {unknown}; accepted: {', '.join(PREDICTORS)}")
    cfg = _config(args)
    study = Study(cfg)
    m = study.nominal.m
    full = make_cells(study.nominal, [parse_scales(args.scales, "scales")] * m)
    slow_scales = parse_scales(args.slow_scales, "slow-scales")
    slow = _with_matched(make_cells(study.nominal, [(*slow_scales, 0.0)] * m))
    slow = [c for c in slow if c.matched or all(s != 0.0 for s in c.scales) or 0.0 in slow_scales]
    gen_cells: list[Cell] = []
    if args.generalisation_scales.strip().lower() != "none":
        gen_scales = parse_scales(args.generalisation_scales, "generalisation-scales")
        gen_cells = _with_matched(make_cells(study.nominal, [(*gen_scales, 0.0)] * m))
        if args.generalisation_cells == "diagonal":
            gen_cells = [c for c in gen_cells if len(set(c.scales)) == 1]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    mismatch: dict[str, list[CellResult]] = {}
    general: dict[str, list[CellResult]] = {}
    notes: list[str] = []
    for name in names:
        cells = _cells_for(name, full, slow, args.fixed_point_cells)
        if name in NEURAL_PREDICTORS:
            why = _neural_available(study, name)
            if why:
                notes.append(f"{name}: skipped ({why})")
                continue
        if not cells:
            continue
        bar = _bar(len(cells), f"mismatch {name}", args.no_progress)
        mismatch[name] = study.mismatch(name, cells, progress=bar.update)
        bar.close()
        if name in NEURAL_PREDICTORS and gen_cells:
            cfg.options.setdefault(name, {})[NEURAL_OTHER_DELAYS_OPTION] = True
            bar = _bar(len(gen_cells), f"generalisation {name}", args.no_progress)
            general[name] = study.generalisation(name, gen_cells, progress=bar.update)
            bar.close()
            cfg.options[name].pop(NEURAL_OTHER_DELAYS_OPTION)
    wall = time.perf_counter() - start
    _write(out, command_line(), study, mismatch, general, notes, wall)
    print((out / "README.md").read_text())
    return 0


def _with_matched(cells: list[Cell]) -> list[Cell]:
    """Drop duplicate cells, sorted by the changes; the matched cell is among them."""
    seen: dict[tuple[float, ...], Cell] = {}
    for c in cells:
        seen.setdefault(c.scales, c)
    return [seen[k] for k in sorted(seen)]


def _cells_for(name: str, full: list[Cell], slow: list[Cell], fp_cells: str) -> list[Cell]:
    if name == "exact":
        return full
    if name == "fixed_point":
        if fp_cells == "none":
            return []
        return [c for c in slow if fp_cells == "grid" or len(set(c.scales)) == 1]
    return slow


def _write(
    out: Path,
    command: str,
    study: Study,
    mismatch: dict[str, list[CellResult]],
    general: dict[str, list[CellResult]],
    notes: list[str],
    wall: float,
) -> None:
    images = []
    for name, rows in mismatch.items():
        if study.nominal.m == 2:
            path = out / f"heatmap_{name}.png"
            plot_heatmap(
                rows,
                path,
                f"{name}: predictor assumes D = {study.nominal.seconds} s, "
                "plant has the delays on the axes",
            )
            images.append(path.name)
    for name, rows in general.items():
        if study.nominal.m == 2 and any(r.trajectories for r in rows):
            path = out / f"generalisation_{name}.png"
            title = (
                f"{name} trained at D = {study.nominal.seconds} s, assuming (and the "
                "plant having) other delays"
            )
            if all(len(set(r.scales)) == 1 for r in rows):
                plot_diagonal(rows, path, title)
            else:
                plot_heatmap(
                    rows,
                    path,
                    title,
                    label="L2 / L2 of exact at these delays",
                    who="assumed = plant",
                )
            images.append(path.name)
    data = {
        "command": command,
        "wall_time_s": wall,
        "config": {
            "system": study.system.name,
            "nominal_delays": list(study.nominal.seconds),
            "dt": study.cfg.dt,
            "T": study.cfg.T,
            "x0": study.x0.tolist(),
            "noise": study.cfg.noise,
            "seed": study.cfg.seed,
            "dx": study.cfg.dx,
            "divergence_bound": DIVERGED_NORM,
        },
        "mismatch": {k: results_json(v) for k, v in mismatch.items()},
        "generalisation": {k: results_json(v) for k, v in general.items()},
        "notes": notes,
        "machine": _machine(),
    }
    (out / "mismatch.json").write_text(json.dumps(data, indent=2))
    (out / "README.md").write_text(_readme(data, mismatch, general, images))


def _machine() -> dict[str, Any]:
    import os

    return {
        "cpus": os.cpu_count(),
        "platform": platform.platform(),
        "python": platform.python_version(),
    }


def _readme(
    data: dict[str, Any],
    mismatch: dict[str, list[CellResult]],
    general: dict[str, list[CellResult]],
    images: list[str],
) -> str:
    c = data["config"]
    lines = [
        "# Delay mismatch study",
        "",
        f"Command: `{data['command']}`  ",
        f"Wall time: {data['wall_time_s']:.1f} s on {data['machine']['cpus']} cores "
        f"({data['machine']['platform']})",
        "",
        f"{c['system']}, nominal delays {c['nominal_delays']} s, dt {c['dt']} s, T {c['T']} s, "
        f"{len(c['x0'])} initial state(s) {c['x0']}, noise {c['noise']}, fixed_point dx "
        f"{c['dx']}.",
        "",
        "A change s_i sets the plant's delay to (1 + s_i) D_i rounded to whole steps (the "
        "actual delays are listed). L2 is the trajectory norm sqrt(int |X|^2 dt) (mean over "
        "the initial states); e_i = |P_i,k - X_{k+d_i}| is the realised prediction error at "
        "the horizon the predictor assumes. A run is 'diverged' when |X| exceeds "
        f"{c['divergence_bound']} or is not finite.",
        "",
        "## Mismatch: predictor assumes the nominal delays, the plant has others",
        "",
    ]
    rows = [r for v in mismatch.values() for r in v]
    lines += [mismatch_table(rows) if rows else "(nothing ran)", ""]
    if general:
        lines += [
            "## Generalisation: neural predictor assumes delays it was not trained at",
            "",
            "The model trained at the nominal delays is asked to predict over other windows "
            f"(option `{NEURAL_OTHER_DELAYS_OPTION}`); the plant has the assumed delays, so an "
            "exact predictor would be exact. L2 / exact compares with `exact` at the same "
            "delays.",
            "",
            generalisation_table([r for v in general.values() for r in v]),
            "",
        ]
    if data["notes"]:
        lines += ["## Notes", ""] + [f"* {n}" for n in data["notes"]] + [""]
    if images:
        lines += ["## Heat maps", ""] + [f"![{p}]({p})" for p in images] + [""]
    return "\n".join(lines)
