"""The physics comparison's report: its table, realised-error plot, results files and README."""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from delay_comp_ros.core.supervisor import SupervisorConfig
from delay_comp_ros.recording.plots import plot_errors
from delay_comp_ros.studies.physics import UNIT_GAIN, Loop, Row


def _fmt(v: float) -> str:
    return "—" if not np.isfinite(v) else f"{v:.4g}"


def tracking_keys(rows: Sequence[Row]) -> list[str]:
    """The numerical tracking figures the rows share, in the order they report them."""
    keys: list[str] = []
    for r in rows:
        for k, v in r.tracking.items():
            if k not in keys and (isinstance(v, float | int) or v is None) and k != "diverged_at_s":
                keys.append(k)
    return keys


def same_run_cells(row: Row, m: int) -> list[str]:
    """ "robot / unit-gain (ratio)" of the models' own max and mean e_i on the row's run."""
    if not row.same_run:
        return ["—"] * (2 * m)
    ours, unit = row.same_run["robot model"], row.same_run[UNIT_GAIN]
    cells = []
    for key in ("max_error", "mean_error"):
        for a, b in zip(ours[key], unit[key], strict=True):
            cells.append(f"{_fmt(a)} / {_fmt(b)} ({a / b:.2f})" if b > 0 else f"{_fmt(a)} / 0")
    return cells


def table_markdown(rows: Sequence[Row]) -> str:
    """The comparison as a Markdown table, one line per (plant, predictor)."""
    m = max((len(r.max_error) for r in rows), default=2)
    extra = tracking_keys(rows)
    head = ["plant", "predictor", "trajectory L2", "final abs(X)", *extra]
    head += [f"max e_{i + 1}" for i in range(m)] + [f"mean e_{i + 1}" for i in range(m)]
    same = any(r.same_run for r in rows)
    if same:  # the models' own errors on the runs a robot model drove
        for what in ("max", "mean"):
            head += [f"model's {what} e_{i + 1} on the run: robot / unit-gain" for i in range(m)]
    head += ["wall s"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        pad = [float("nan")] * m
        l2 = f"{r.l2:.6f}" if abs(r.l2) < 1e6 else f"{r.l2:.3e}"  # a diverged loop
        cells = [r.plant, r.predictor, l2, f"{r.final_norm:.3e}"]
        for k in extra:
            v = r.tracking.get(k)
            cells.append("—" if v is None else _fmt(float(v)))
        cells += [_fmt(v) for v in (r.max_error or pad)] + [_fmt(v) for v in (r.mean_error or pad)]
        if same:
            cells += same_run_cells(r, m)
        cells += [f"{r.wall_s:.1f}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot_realised(loops: Sequence[Loop], path: Path, bound: float | None = None) -> Path:
    """e_i(t) of each predictor, one panel per plant and input (log scale)."""
    from delay_comp_ros.recording.figures import pyplot

    plt = pyplot()
    plants = list(dict.fromkeys(lp.row.plant for lp in loops))
    m = max((len(lp.errors) for lp in loops), default=1)
    fig, axes = plt.subplots(
        len(plants), m, figsize=(5 * m, 3.2 * len(plants)), sharex=True, squeeze=False
    )
    for a, plant in enumerate(plants):
        for lp in loops:
            if lp.row.plant != plant:
                continue
            for i, (t, e) in enumerate(lp.errors):
                axes[a][i].semilogy(t, np.maximum(e, 1e-17), lw=1, label=lp.row.predictor)
        for i in range(m):
            ax = axes[a][i]
            if bound is not None and plant != "kinematic":
                ax.axhline(bound, color="k", ls=":", lw=1, label=f"bound {bound:.3g}")
            ax.set_title(f"{plant}: e_{i + 1}(t) = |P_{i + 1}(t - D_{i + 1}) - X(t)|", fontsize=9)
            ax.grid(alpha=0.3, which="both")
            ax.legend(loc="best", fontsize=7)
        axes[a][0].set_ylabel("realised error")
    for i in range(m):
        axes[-1][i].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def write_results(
    out_dir: Path,
    loops: Sequence[Loop],
    speed: dict[str, float] | None,
    supervision: Sequence[dict[str, Any]],
    meta: dict[str, Any],
    bound: float | None = None,
) -> list[Path]:
    """table.md, results.json and realised_errors.png into ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = [lp.row for lp in loops]
    table = table_markdown(rows)
    data = {
        **meta,
        "rows": [asdict(r) for r in rows],
        "speed": speed,
        "supervision": list(supervision),
    }
    files = [out_dir / "table.md", out_dir / "results.json"]
    files[0].write_text(table)
    files[1].write_text(json.dumps(data, indent=2, default=float) + "\n")
    files.append(
        plot_realised([lp for lp in loops if lp.errors], out_dir / "realised_errors.png", bound)
    )
    for lp in loops:  # the report's plot of a run, for the exact predictor on a physics plant
        if lp.row.predictor == "exact" and lp.row.plant != "kinematic":
            path = out_dir / f"realised_errors_exact_{lp.row.plant}.png"
            files.append(plot_errors(lp.errors, path, bound=bound))
    return files


def _target(sc: dict[str, Any]) -> str:
    if sc.get("goal") is not None:
        return f", goal {sc['goal']} ({sc.get('goal_law', 'polar')} law)"
    return f", reference {sc['reference']}" if sc.get("reference") else ""


def readme(
    meta: dict[str, Any],
    rows: Sequence[Row],
    speed: dict[str, float] | None,
    supervision: Sequence[dict[str, Any]],
) -> str:
    """The results page: command, wall time, table, speed, supervision."""
    sc = meta["scenario"]
    lines = [
        "# Predictors on the kinematic plant and on the physics robot",
        "",
        f"Command: `{meta['command']}` (wall time {meta['wall_s']:.0f} s).",
        "",
        f"Scenario: {sc['system']}, delays {sc['delays']} s, dt {sc['dt']} s, T {sc['T']} s, "
        f"x0 {sc['x0']}{_target(sc)}. Physics plant: {meta['physics']}. "
        "e_i = |P_i(t - D_i) - X(t)|, the realised prediction error; on the kinematic plant "
        "it is the predictor's own error, on the physics plant it includes the model error. "
        "`delay_free`: u = kappa(X(t), t) without delays.",
        "",
        table_markdown(rows),
    ]
    if speed:
        lines += [
            f"Speed at dt = {speed['dt']:g} s over {speed['simulated_s']:g} simulated s: "
            f"{speed['plant_sim_s_per_wall_s']:.2f} simulated s per wall s (physics plant alone, "
            f"a constant command), {speed['closed_loop_sim_s_per_wall_s']:.2f} (closed loop with "
            "the exact predictor)"
            + (
                f"; per CPU second of the process: {speed['plant_sim_s_per_cpu_s']:.2f} and "
                f"{speed['closed_loop_sim_s_per_cpu_s']:.2f}."
                if "plant_sim_s_per_cpu_s" in speed
                else "."
            ),
            "",
        ]
    if supervision:
        lines += [
            "Supervision of the primary by the exact predictor on the physics plant "
            f"(largest {SupervisorConfig().window}-step mean of the exact predictor's e_i: "
            f"{supervision[0]['exact_window_mean_max']:.4g}):",
            "",
            "| error_bound | switches to fallback | steps on fallback | on it at the end | L2 |",
            "|---|---|---|---|---|",
        ]
        for s in supervision:
            lines.append(
                f"| {s['error_bound']:g} | {s['switches_to_fallback']} | "
                f"{100 * s['fallback_fraction']:.1f} % | {s['on_fallback_at_end']} | "
                f"{s['l2']:.4f} |"
            )
        lines.append("")
    lines.append("![realised errors](realised_errors.png)")
    return "\n".join(lines) + "\n"


def rerender(out_dir: Path) -> None:
    """table.md and README.md again from results.json (after a change of their layout)."""
    data = json.loads((out_dir / "results.json").read_text())
    rows = [Row(**r) for r in data["rows"]]
    meta = {k: data[k] for k in ("command", "wall_s", "scenario", "physics")}
    (out_dir / "table.md").write_text(table_markdown(rows))
    text = readme(meta, rows, data.get("speed"), data.get("supervision") or [])
    (out_dir / "README.md").write_text(text)
