"""A delay-generic neural predictor over a grid of delay pairs inside its box (Table-I loops).

At every pair (D_1, D_2) of the grid the held-out closed loops of Table I (``evaluate-models``:
x0 uniform in (1, 1, 1) +/- 0.2, test seed 1000, no disturbance) run under the exact predictor
and under each neural predictor asked, all loops of a predictor at once; a cell holds the mean
trajectory L2, its difference from exact's in %, the loops that diverged and the largest
realised errors. Pairs run in spawned worker processes, one torch thread each.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from delay_comp_ros.core import defaults
from delay_comp_ros.core.delays import Delays
from delay_comp_ros.core.environment import environment
from delay_comp_ros.core.errors import ConfigError

#: the grid of the shipped generic model's record: D_1 across its box, D_2 > max D_1
D1_GRID = (0.1, 0.175, 0.25, 0.325, 0.4)
D2_GRID = (0.5, 0.6, 0.7, 0.8, 0.9)


@dataclass
class GridConfig:
    """What the grid evaluation runs."""

    predictors: tuple[str, ...] = ("fno_generic",)
    d1: tuple[float, ...] = D1_GRID
    d2: tuple[float, ...] = D2_GRID
    trajectories: int = 25
    seed: int = 1000
    T: float = defaults.T
    models_dir: str | None = None
    workers: int = 2
    #: also run these predictors at the pairs where they serve (e.g. the paper-delay fno at
    #: the paper's pair), for comparison
    compare: tuple[str, ...] = ("fno",)
    extra: dict[str, Any] = field(default_factory=dict)

    def pairs(self) -> list[tuple[float, float]]:
        """Every (D_1, D_2) of the grid, D_1 fastest."""
        return [(a, b) for b in self.d2 for a in self.d1]

    def validate(self) -> None:
        """ConfigError naming the first bad field."""
        for a, b in self.pairs():
            Delays((a, b), defaults.DT)
            if not b > a:
                raise ConfigError(f"grid: pair ({a:g}, {b:g}) s not accepted; give D_1 < D_2")
        if self.trajectories < 1 or self.workers < 1:
            raise ConfigError("trajectories/workers: give integers >= 1")


def evaluate_pair(pair: tuple[float, float], cfg_dict: dict[str, Any]) -> dict[str, Any]:
    """The rows of ``evaluate_models`` at one pair (exact first); predictors that refuse the
    pair are left out. Runs in a worker process (one torch thread)."""
    from delay_comp_ros.studies.evaluate import evaluate_models

    cfg = GridConfig(**cfg_dict)
    names = ["exact", *cfg.predictors]
    paper = tuple(float(d) for d in (0.25, 0.6))
    if pair == paper:
        names += [c for c in cfg.compare if c not in names]
    start = time.perf_counter()
    rows = evaluate_models(
        names,
        cfg.trajectories,
        cfg.seed,
        cfg.T,
        0.0,
        cfg.models_dir,
        1,
        delays_s=pair,
    )
    for r in rows:
        r.pop("l2_each", None)
        r.pop("ok_each", None)
    return {"delays": list(pair), "rows": rows, "wall_s": time.perf_counter() - start}


def run_grid(
    cfg: GridConfig, progress: Callable[[dict[str, Any]], None] | None = None
) -> list[dict[str, Any]]:
    """One result per pair, in grid order (spawned workers; in this process if they cannot
    start)."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    cfg.validate()
    pairs = cfg.pairs()
    results: dict[tuple[float, float], dict[str, Any]] = {}
    with environment(dict.fromkeys(_THREADS, "1")):  # one thread per worker process
        try:
            with ProcessPoolExecutor(cfg.workers, mp_context=mp.get_context("spawn")) as pool:
                futures = {pool.submit(evaluate_pair, p, asdict(cfg)): p for p in pairs}
                for future, pair in futures.items():
                    results[pair] = future.result()
                    if progress:
                        progress(results[pair])
        except BrokenProcessPool:
            for pair in pairs:
                if pair not in results:
                    results[pair] = evaluate_pair(pair, asdict(cfg))
                    if progress:
                        progress(results[pair])
    return [results[p] for p in pairs]


_THREADS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")


def row_of(result: dict[str, Any], name: str) -> dict[str, Any] | None:
    """The row of predictor ``name`` at one pair, or None."""
    return next((r for r in result["rows"] if r["predictor"] == name), None)


def summary(
    results: Sequence[dict[str, Any]], name: str, tolerance_pct: float = 2.0
) -> dict[str, Any]:
    """Worst |L2 vs exact| %, loops diverged, pairs within tolerance, and at the paper's pair
    the difference from the comparison predictors."""
    cells = [(res["delays"], row_of(res, name)) for res in results]
    rel = [abs(r["l2_vs_exact_pct"]) for _, r in cells if r is not None]
    out: dict[str, Any] = {
        "predictor": name,
        "pairs": len(cells),
        "evaluated": len(rel),
        "worst_abs_l2_vs_exact_pct": max(rel) if rel else float("nan"),
        "mean_abs_l2_vs_exact_pct": float(np.mean(rel)) if rel else float("nan"),
        "within_tolerance": int(sum(v <= tolerance_pct for v in rel)),
        "tolerance_pct": tolerance_pct,
        "diverged": int(sum(r["diverged"] for _, r in cells if r is not None)),
        "loops": int(sum(r["trajectories"] for _, r in cells if r is not None)),
    }
    for res in results:
        mine = row_of(res, name)
        if mine is None:
            continue
        for other in res["rows"]:
            if other["predictor"] in ("exact", name):
                continue
            out[f"paper_pair_vs_{other['predictor']}_pct"] = 100.0 * (
                mine["l2_mean"] / other["l2_mean"] - 1.0
            )
            out["paper_pair"] = res["delays"]
    return out


def format_grid(results: Sequence[dict[str, Any]], name: str) -> str:
    """Markdown: L2 vs exact % of ``name`` per pair (rows D_2, columns D_1), then the detail."""
    d1 = sorted({r["delays"][0] for r in results})
    d2 = sorted({r["delays"][1] for r in results})
    cell = {tuple(r["delays"]): row_of(r, name) for r in results}
    head = "| D_2 \\ D_1 (s) | " + " | ".join(f"{a:g}" for a in d1) + " |"
    lines = [head, "|" + "---|" * (len(d1) + 1)]
    for b in d2:
        vals = []
        for a in d1:
            r = cell.get((a, b))
            vals.append(
                "—"
                if r is None
                else f"{r['l2_vs_exact_pct']:+.2f}"
                + (f" ({r['diverged']} div.)" if r["diverged"] else "")
            )
        lines.append(f"| {b:g} | " + " | ".join(vals) + " |")
    lines += [
        "",
        "| D_1 | D_2 | loops | exact L2 | "
        + name
        + " L2 | vs exact % | diverged | e1 max | e2 max | chatter v/omega | wall s |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for res in results:
        ex, r = row_of(res, "exact"), row_of(res, name)
        if ex is None or r is None:
            continue
        chatter = "/".join(f"{v:.1e}" for v in r.get("chatter", []))
        lines.append(
            f"| {res['delays'][0]:g} | {res['delays'][1]:g} | {r['trajectories']} "
            f"| {ex['l2_mean']:.4f} | {r['l2_mean']:.4f} | {r['l2_vs_exact_pct']:+.2f} "
            f"| {r['diverged']} | {r['e1_max']:.2e} | {r['e2_max']:.2e} | {chatter} "
            f"| {r['wall_s']:.0f} |"
        )
    return "\n".join(lines)


def heat_map(results: Sequence[dict[str, Any]], name: str, path: str | Path) -> Path:
    """PNG: L2 vs exact % of ``name`` over the grid, each cell annotated."""
    from delay_comp_ros.recording.figures import pyplot

    plt = pyplot()
    d1 = sorted({r["delays"][0] for r in results})
    d2 = sorted({r["delays"][1] for r in results})
    grid = np.full((len(d2), len(d1)), np.nan)
    for res in results:
        r = row_of(res, name)
        if r is not None:
            grid[d2.index(res["delays"][1]), d1.index(res["delays"][0])] = r["l2_vs_exact_pct"]
    lim = max(2.0, float(np.nanmax(np.abs(grid))) if np.isfinite(grid).any() else 2.0)
    fig, ax = plt.subplots(figsize=(6.0, 4.6))
    im = ax.imshow(grid, origin="lower", cmap="RdBu_r", vmin=-lim, vmax=lim, aspect="auto")
    for i in range(len(d2)):
        for j in range(len(d1)):
            if np.isfinite(grid[i, j]):
                ax.text(j, i, f"{grid[i, j]:+.2f}", ha="center", va="center", fontsize=9)
    ax.set_xticks(range(len(d1)), [f"{a:g}" for a in d1])
    ax.set_yticks(range(len(d2)), [f"{b:g}" for b in d2])
    ax.set_xlabel("D_1 (s)")
    ax.set_ylabel("D_2 (s)")
    ax.set_title(f"{name}: trajectory L2 vs exact (%)")
    fig.colorbar(im, ax=ax, label="%")
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def write_results(
    results: Sequence[dict[str, Any]], cfg: GridConfig, out_dir: str | Path, wall_s: float
) -> list[Path]:
    """grid.md, grid.json and one heat map per predictor under out_dir."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    text = [
        f"# Delay grid: {', '.join(cfg.predictors)}",
        "",
        f"{cfg.trajectories} held-out loops per pair (seed {cfg.seed}, T = {cfg.T:g} s, dt = "
        f"{defaults.DT:g} s, no disturbance), {len(results)} pairs, wall {wall_s:.0f} s.",
        "",
    ]
    sums = {}
    for name in cfg.predictors:
        sums[name] = summary(results, name)
        png = heat_map(results, name, out / f"{name}_grid.png")
        written.append(png)
        text += [f"## {name}", "", f"![{name}]({png.name})", "", format_grid(results, name), ""]
        text += ["```", json.dumps(sums[name], indent=2), "```", ""]
    md = out / "grid.md"
    md.write_text("\n".join(text))
    js = out / "grid.json"
    js.write_text(
        json.dumps({"config": asdict(cfg), "summary": sums, "results": list(results)}, indent=2)
    )
    return [md, js, *written]
