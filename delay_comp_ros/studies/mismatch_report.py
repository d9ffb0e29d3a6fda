"""The tables, JSON rows and figures of a delay-mismatch study's results."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from delay_comp_ros.core.types import FloatArray
from delay_comp_ros.studies.mismatch_cells import CellResult


def _pct(s: float) -> str:
    return f"{100 * s:+.0f} %"


def _num(v: float, fmt: str = ".4f") -> str:
    return format(v, fmt) if math.isfinite(v) else "—"


def mismatch_table(results: Sequence[CellResult]) -> str:
    """Markdown: one row per predictor and cell."""
    m = len(results[0].assumed_delays) if results else 0
    head = ["predictor"] + [f"D_{i + 1} change" for i in range(m)]
    head += [f"true D_{i + 1} [s]" for i in range(m)] + ["L2", "L2 / matched"]
    head += [f"mean e_{i + 1}" for i in range(m)] + [f"max e_{i + 1}" for i in range(m)]
    head += ["status", "wall [s]"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in results:
        delays = r.plant_delays or (float("nan"),) * m
        div = bool(r.diverged)
        cells = [r.predictor] + [_pct(s) for s in r.scales] + [_num(d, ".3f") for d in delays]
        cells += ["diverged" if div else _num(r.l2), "diverged" if div else _num(r.l2_rel)]
        cells += [_num(e, ".2e") for e in r.pred_err_mean or [float("nan")] * m]
        cells += [_num(e, ".2e") for e in r.pred_err_max or [float("nan")] * m]
        cells += [r.status, _num(r.wall_time_s, ".1f")]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def generalisation_table(results: Sequence[CellResult]) -> str:
    """Markdown: neural predictor at delays other than its training ones vs exact there."""
    m = len(results[0].scales) if results else 0
    head = ["predictor"] + [f"D_{i + 1} change" for i in range(m)]
    head += [f"D_{i + 1} [s]" for i in range(m)]
    head += ["L2", "exact L2", "L2 / exact"] + [f"max e_{i + 1}" for i in range(m)] + ["status"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in results:
        delays = r.plant_delays or (float("nan"),) * m
        div = bool(r.diverged)
        cells = [r.predictor] + [_pct(s) for s in r.scales] + [_num(d, ".3f") for d in delays]
        cells += [
            "diverged" if div else _num(r.l2),
            _num(r.reference_l2),
            "diverged" if div else _num(r.l2_rel),
        ]
        cells += [_num(e, ".2e") for e in r.pred_err_max or [float("nan")] * m]
        cells.append(r.status)
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def results_json(results: Sequence[CellResult]) -> list[dict[str, Any]]:
    """Plain-type rows (non-finite numbers as None, for strict JSON)."""

    def clean(v: Any) -> Any:
        if isinstance(v, float):
            return v if math.isfinite(v) else None
        if isinstance(v, list | tuple):
            return [clean(x) for x in v]
        return v

    return [{**{k: clean(v) for k, v in asdict(r).items()}, "status": r.status} for r in results]


def plot_heatmap(
    results: Sequence[CellResult],
    path: Path,
    title: str = "",
    value: str = "l2_rel",
    label: str = "L2 / L2 matched",
    who: str = "plant",
) -> None:
    """Two panels over the (D_1, D_2) grid: ``value`` and the max realised error e_m.

    Diverged cells are black with 'div', cells not run are hatched grey. Only for m = 2.
    """
    from delay_comp_ros.recording.figures import pyplot

    rows = sorted({r.scales[0] for r in results})
    cols = sorted({r.scales[1] for r in results})
    grids = {v: np.full((len(rows), len(cols)), np.nan) for v in (value, "err")}
    state = np.zeros((len(rows), len(cols)), dtype=int)  # 0 not run, 1 ok, 2 diverged
    actual: dict[tuple[int, int], tuple[float, ...]] = {}
    for r in results:
        a, b = rows.index(r.scales[0]), cols.index(r.scales[1])
        if r.plant_delays is not None and r.trajectories:
            actual[a, b] = r.plant_delays
            state[a, b] = 2 if r.diverged else 1
            grids[value][a, b] = getattr(r, value)
            grids["err"][a, b] = r.pred_err_max[-1] if r.pred_err_max else np.nan
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(12, 5))
    titles = (label, f"max realised prediction error e_{len(results[0].scales)}")
    for ax, key, ttl in zip(axes, (value, "err"), titles, strict=True):
        _panel(plt, fig, ax, grids[key], state, rows, cols, actual, ttl, key == "err", who)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_diagonal(
    results: Sequence[CellResult],
    path: Path,
    title: str = "",
    label: str = "L2 / L2 of exact at these delays",
) -> None:
    """Cells where every delay changes alike: ``l2_rel`` and the max e_i against the change."""
    from delay_comp_ros.recording.figures import pyplot

    rows = sorted((r for r in results if r.trajectories), key=lambda r: r.scales[0])
    s = [100 * r.scales[0] for r in rows]
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    ok = [not r.diverged for r in rows]
    axes[0].plot(
        [v for v, g in zip(s, ok, strict=True) if g],
        [r.l2_rel for r, g in zip(rows, ok, strict=True) if g],
        "o-",
    )
    for v, r in zip(s, rows, strict=True):
        if r.diverged:
            for ax in axes:
                ax.axvline(v, color="red", ls=":")
                ax.text(
                    v,
                    0.5,
                    f"diverged {r.diverged}/{r.trajectories}",
                    color="red",
                    rotation=90,
                    ha="right",
                    va="center",
                    fontsize=8,
                    transform=ax.get_xaxis_transform(),
                )
    axes[0].axhline(1.0, color="0.5", lw=0.8)
    axes[0].set_ylabel(label)
    for i in range(len(rows[0].pred_err_max) if rows else 0):
        axes[1].semilogy(
            s, [max(r.pred_err_max[i], 1e-17) for r in rows], "o-", label=f"max e_{i + 1}"
        )
    axes[1].set_ylabel("max realised prediction error")
    axes[1].legend(fontsize=8)
    ticks = [
        f"{v:+.0f} %\n" + ", ".join(f"{d:.3f}" for d in (r.plant_delays or ()))
        for v, r in zip(s, rows, strict=True)
    ]
    for ax in axes:
        ax.set_xticks(s, ticks, fontsize=7)
        ax.set_xlabel("change of every delay; delays [s]")
        ax.grid(alpha=0.3)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _panel(
    plt: Any,
    fig: Any,
    ax: Any,
    grid: FloatArray,
    state: NDArray[np.int64],
    rows: list[float],
    cols: list[float],
    actual: dict[tuple[int, int], tuple[float, ...]],
    title: str,
    log: bool,
    who: str,
) -> None:
    from matplotlib.colors import LogNorm, Normalize

    ok = grid[state == 1]
    ok = ok[np.isfinite(ok) & (ok > 0)] if log else ok[np.isfinite(ok)]
    lo, hi = (float(ok.min()), float(ok.max())) if ok.size else (1.0, 1.0)
    if log:
        norm: Any = LogNorm(vmin=lo, vmax=hi if hi > lo else lo * 10)
        cmap = "viridis"
    else:  # a ratio: centred on 1
        half = max(abs(lo - 1.0), abs(hi - 1.0), 1e-3)
        norm, cmap = Normalize(vmin=1.0 - half, vmax=1.0 + half), "RdBu_r"
    shown = np.where(state == 1, grid, np.nan)
    if log:
        shown = np.where(shown > 0, shown, np.nan)
    im = ax.imshow(shown, origin="lower", cmap=cmap, norm=norm, aspect="auto")
    fig.colorbar(im, ax=ax)
    for (a, b), st in np.ndenumerate(state):
        if st == 0:
            ax.add_patch(
                plt.Rectangle(
                    (b - 0.5, a - 0.5), 1, 1, facecolor="0.85", hatch="//", edgecolor="0.6"
                )
            )
            ax.text(b, a, "not run", ha="center", va="center", fontsize=7, color="0.3")
        elif st == 2:
            ax.add_patch(plt.Rectangle((b - 0.5, a - 0.5), 1, 1, facecolor="black"))
            ax.text(b, a, "div", ha="center", va="center", fontsize=9, color="red", weight="bold")
        else:
            v = grid[a, b]
            txt = f"{v:.3g}" if math.isfinite(v) else "nan"
            level = float(norm(v)) if math.isfinite(v) and v > 0 else 0.0
            dark = level < 0.6 if log else abs(level - 0.5) > 0.3
            ax.text(
                b, a, txt, ha="center", va="center", fontsize=7, color="white" if dark else "black"
            )

    def ticks(axis: int, values: list[float]) -> list[str]:
        secs = [
            next((v[axis] for key, v in actual.items() if key[axis] == j), np.nan)
            for j in range(len(values))
        ]
        return [f"{_pct(s)}\n{_num(d, '.3f')}" for s, d in zip(values, secs, strict=True)]

    ax.set_yticks(range(len(rows)), ticks(0, rows))
    ax.set_xticks(range(len(cols)), ticks(1, cols))
    ax.set_ylabel(f"{who} D_1: change, seconds")
    ax.set_xlabel(f"{who} D_2: change, seconds")
    ax.set_title(title, fontsize=10)
