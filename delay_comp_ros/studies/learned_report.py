"""The comparison of learned predictors as tables, JSON and a PNG (studies/learned_compare.py)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from delay_comp_ros.recording.figures import pyplot


def _g(values: list[float], i: int) -> str:
    return f"{float(values[i]):.4g}" if len(values) > i else "-"


def replay_table(replayed: dict[str, dict[str, Any]]) -> str:
    """Markdown: each variant's realised errors on the held-out recordings."""
    lines = [
        "| predictor | max e_1 | max e_2 | mean e_1 | mean e_2 | samples |",
        "|---|---|---|---|---|---|",
    ]
    for label, r in replayed.items():
        mx, mn = r["max_error"], r["mean_error"]
        lines.append(
            f"| {label} | {_g(mx, 0)} | {_g(mx, 1)} | {_g(mn, 0)} | {_g(mn, 1)} | {r['samples']} |"
        )
    return "\n".join(lines)


def _task_figure(row: dict[str, Any]) -> str:
    tr = row["tracking"]
    if "rms_position_error_after_first_lap" in tr:
        return f"RMS after lap 1 {tr['rms_position_error_after_first_lap']:.4f} m"
    if "final_position_error" in tr:
        settled = tr.get("settled_s")
        return (
            f"final {tr['final_position_error']:.3f} m / {tr['final_heading_error_deg']:.1f} deg"
            + ("" if settled is None else f", settled {settled:.1f} s")
        )
    return "-"


def loops_table(rows: list[dict[str, Any]]) -> str:
    """Markdown: each variant on each held-out task."""
    lines = [
        "| task | predictor | max e_1 | max e_2 | mean e_1 | mean e_2 | tracking |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        mx, mn = r["max_error"], r["mean_error"]
        lines.append(
            f"| {r['task']} | {r['variant']} | {_g(mx, 0)} | {_g(mx, 1)} | {_g(mn, 0)} | "
            f"{_g(mn, 1)} | {_task_figure(r)} |"
        )
    return "\n".join(lines)


def ratio_lines(rows: list[dict[str, Any]], reference: str) -> list[str]:
    """Per task and variant: max e_2 as a fraction of ``reference``'s on the same task."""
    out = []
    for task in dict.fromkeys(r["task"] for r in rows):
        mine = [r for r in rows if r["task"] == task]
        ref = next((r for r in mine if r["variant"] == reference), None)
        if ref is None or not ref["max_error"]:
            continue
        whole = ref["max_error"][-1]
        parts = [
            f"{r['variant']} {100 * r['max_error'][-1] / whole:.0f} %"
            if whole > 0
            else f"{r['variant']} {r['max_error'][-1]:.3g} (the reference's is 0)"
            for r in mine
            if r["variant"] not in (reference, "none", "delay-free") and r["max_error"]
        ]
        out.append(f"- {task}: max e_2 against the {reference}'s: " + ", ".join(parts))
    return out


def plot(rows: list[dict[str, Any]], replayed: dict[str, dict[str, Any]], path: Path) -> None:
    """Bars: mean and max realised e_2 per variant, on the recordings and per task."""
    plt = pyplot()
    tasks = ["held-out recordings", *dict.fromkeys(r["task"] for r in rows)]
    labels = list(replayed) or list(dict.fromkeys(r["variant"] for r in rows))
    fig, axes = plt.subplots(1, 2, figsize=(14, 5), sharey=False)
    width = 0.8 / max(len(labels), 1)
    for ax, key, title in zip(
        axes, ("mean_error", "max_error"), ("mean e_2", "max e_2"), strict=True
    ):
        for j, label in enumerate(labels):
            values = [replayed.get(label, {}).get(key, [np.nan, np.nan])[-1]]
            for task in tasks[1:]:
                row = next((r for r in rows if r["task"] == task and r["variant"] == label), None)
                values.append(row[key][-1] if row and row[key] else np.nan)
            ax.bar(np.arange(len(tasks)) + j * width, values, width, label=label)
        ax.set_xticks(np.arange(len(tasks)) + 0.4 - width / 2)
        ax.set_xticklabels(tasks, rotation=20, ha="right", fontsize=8)
        ax.set_title(f"realised {title} (state norm, heading in rad)")
        ax.grid(axis="y", alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write(
    out: Path,
    rows: list[dict[str, Any]],
    replayed: dict[str, dict[str, Any]],
    header: str,
) -> list[Path]:
    """README.md, results.json and errors.png in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(
        json.dumps({"closed_loops": rows, "replay": replayed}, indent=2, default=float) + "\n"
    )
    plot(rows, replayed, out / "errors.png")
    text = [
        header,
        "",
        "## On the held-out recordings",
        "",
        replay_table(replayed),
        "",
        "## In closed loops on held-out tasks",
        "",
        loops_table(rows),
        "",
        *ratio_lines(rows, "unit-gain unicycle"),
        "",
        "![realised e_2](errors.png)",
        "",
    ]
    (out / "README.md").write_text("\n".join(text))
    return [out / "README.md", out / "results.json", out / "errors.png"]
