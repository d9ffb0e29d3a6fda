"""The varying-delays study's table, plots and README (studies/varying.py)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from delay_comp_ros.recording.figures import pyplot
from delay_comp_ros.studies.varying import EARLY_STEP, ERR_TOL, EST_TOL, METHODS, SCHEDULES, Run

#: a note on the run over ROS kept beside the study's files and appended to its README
ROS_NOTE = "ros_realtime.md"
COLORS = {
    "oracle": "tab:green",
    "first_effect": "tab:orange",
    "estimated": "tab:blue",
    "estimated_sent": "tab:purple",
    "estimated_retarget": "tab:cyan",
    "fixed": "tab:red",
}
#: issue 24: RMS within this of the oracle's, and this many times better than fixed delays
ORACLE_FACTOR, FIXED_FACTOR = 1.2, 3.0


def _num(value: Any, digits: int = 3) -> str:
    if value is None:
        return "never"
    if isinstance(value, float):
        return f"{value:.{digits}g}"
    return str(value)


def table_markdown(runs: list[Run]) -> str:
    """One row per schedule and method."""
    head = (
        "| schedule | method | estimate within 5 ms (s after) | max estimate "
        "error after the change (ms) | e_2 below 1e-3 (s after) | max e_2 after the change | "
        "RMS position error after lap 1 (m) | ratio to oracle | ratio to first_effect | "
        "retargets |\n"
        "|---|---|---|---|---|---|---|---|---|---|"
    )
    rows = [head]
    for r in runs:
        f = r.figures
        rows.append(
            f"| {r.schedule} | {r.method} | {_num(f['estimate_within_5ms_s'])} | "
            f"{_num(f['max_estimate_error_ms_after_change'])} | {_num(f['e2_below_1e-3_s'])} | "
            f"{_num(f['max_e2_after_change'])} | "
            f"{_num(f['rms_position_error_after_first_lap'])} | "
            f"{_num(f['rms_ratio_to_oracle'])} | {_num(f['rms_ratio_to_first_effect'])} | "
            f"{f.get('retargets', '-')} |"
        )
    return "\n".join(rows)


def acceptance(runs: list[Run]) -> list[str]:
    """Issue 24's two lines per schedule, and whether the causal bound can meet the first."""
    lines = [
        "## The acceptance lines",
        "",
        f"RMS position error after lap 1 within {ORACLE_FACTOR:g}x of the oracle's, and at "
        f"least {FIXED_FACTOR:g}x better than the fixed-delay predictor's. `first_effect` is "
        "the oracle told each piece of the schedule (a step; a ramp's start and its end; every "
        "knot of the walk) only from the first sample after that piece first acts on the plant "
        '(docs/timing.md, "The first effect of a change"): the best a causal estimator could '
        "do.",
        "",
    ]
    for name in dict.fromkeys(r.schedule for r in runs):
        f = {r.method: r.figures for r in runs if r.schedule == name}
        if not {"first_effect", "estimated", "fixed"} <= f.keys():
            continue
        rms = {m: v["rms_position_error_after_first_lap"] for m, v in f.items()}
        bound, est = f["first_effect"]["rms_ratio_to_oracle"], f["estimated"]["rms_ratio_to_oracle"]
        better = rms["fixed"] / rms["estimated"]
        verdict = "met" if est <= ORACLE_FACTOR else "not met"
        line = (
            f"- {name}: `estimated` {est:.3g}x the oracle ({verdict}), {better:.3g}x better than "
            f"`fixed` ({'met' if better >= FIXED_FACTOR else 'not met'}); the bound "
            f"`first_effect` {bound:.3g}x the oracle"
        )
        if bound > ORACLE_FACTOR:
            line += (
                f": above {ORACLE_FACTOR:g}x, so no causal estimator can meet the first line "
                f"here; `estimated` is {f['estimated']['rms_ratio_to_first_effect']:.3g}x the "
                "bound."
            )
        else:
            line += f"; `estimated` is {f['estimated']['rms_ratio_to_first_effect']:.3g}x it."
        lines.append(line)
        modes = [m for m in ("estimated_sent", "estimated_retarget") if m in f]
        if modes:
            lines.append(
                "  - in flight: "
                + ", ".join(
                    f"`{m}` {f[m]['rms_ratio_to_oracle']:.3g}x the oracle "
                    f"({f[m]['rms_ratio_to_first_effect']:.3g}x the bound)"
                    for m in modes
                )
            )
    return [*lines, ""]


def goal_markdown(goal: dict[str, dict[str, Any]]) -> str:
    """Final errors at the goal per method."""
    rows = ["| method | final position error (m) | final heading error (deg) | settled (s) |",
            "|---|---|---|---|"]  # fmt: skip
    for method, f in goal.items():
        rows.append(
            f"| {method} | {f['final_position_error_m']:.3g} | "
            f"{f['final_heading_error_deg']:.3g} | {_num(f['settled_s'])} |"
        )
    return "\n".join(rows)


def plot_delays(runs: list[Run], path: Path) -> None:
    """Per schedule and input: the true delay, the estimate (its interval shaded), fixed."""
    plt = pyplot()
    names = list(dict.fromkeys(r.schedule for r in runs))
    fig, axes = plt.subplots(len(names), 2, figsize=(13, 3.2 * len(names)), squeeze=False)
    for row, name in enumerate(names):
        mine = {r.method: r for r in runs if r.schedule == name}
        for i in range(2):
            ax = axes[row][i]
            oracle = mine["oracle"]
            ax.plot(oracle.t, oracle.truth[:, i], color="k", lw=2.0, label="true D_i(t)")
            bound = mine.get("first_effect")
            if bound is not None:
                ax.plot(bound.t, bound.estimate[:, i], ":", color=COLORS["first_effect"],
                        lw=1.5, label="first_effect knows")  # fmt: skip
            est = mine.get("estimated")
            if est is not None:
                ax.plot(est.t, est.estimate[:, i], color=COLORS["estimated"], label="estimate")
                if est.interval is not None:
                    lo, hi = est.interval[:, i, 0], est.interval[:, i, 1]
                    ok = np.isfinite(lo) & np.isfinite(hi)
                    band = (np.where(ok, lo, np.nan), np.where(ok, hi, np.nan))
                    ax.fill_between(
                        est.t, *band, color=COLORS["estimated"], alpha=0.25, label="interval"
                    )
            fixed = mine.get("fixed")
            if fixed is not None:
                ax.plot(fixed.t, fixed.estimate[:, i], "--", color=COLORS["fixed"], label="fixed")
            ax.set_title(f"{name}: D_{i + 1}")
            ax.set_xlabel("t (s)")
            ax.set_ylabel("s")
            ax.grid(alpha=0.3)
        axes[row][0].legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_errors(runs: list[Run], path: Path) -> None:
    """Per schedule: the realised e_2 of every method over time (log scale)."""
    plt = pyplot()
    names = list(dict.fromkeys(r.schedule for r in runs))
    fig, axes = plt.subplots(len(names), 1, figsize=(12, 3.0 * len(names)), squeeze=False)
    for row, name in enumerate(names):
        ax = axes[row][0]
        for r in runs:
            if r.schedule == name:
                e2 = r.errors[-1]
                ax.semilogy(r.t[: e2.size], np.maximum(e2, 1e-16), color=COLORS[r.method],
                            label=r.method, lw=1.0)  # fmt: skip
        ax.axhline(ERR_TOL, color="grey", ls=":", label="1e-3")
        ax.set_title(f"{name}: realised e_2 = |P_2,k - X(t_k + D_2(t_k))|")
        ax.set_xlabel("t_k (s)")
        ax.set_ylim(1e-16, 10)
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write(
    out: Path,
    runs: list[Run],
    paper: dict[str, Any] | None,
    goal: dict[str, dict[str, Any]] | None,
    meta: dict[str, Any],
    early: dict[str, dict[str, Any]] | None = None,
) -> None:
    """results.json, the two PNGs and README.md (``early``: the goal with the step while it
    drives)."""
    out.mkdir(parents=True, exist_ok=True)
    data = {
        "meta": meta,
        "runs": [{"schedule": r.schedule, "method": r.method, **r.figures} for r in runs],
        "paper_with_estimator": paper,
        "goal_with_step": goal,
        "goal_with_step_while_driving": early,
    }
    (out / "results.json").write_text(json.dumps(data, indent=2) + "\n")
    for name in dict.fromkeys(r.schedule for r in runs):  # the schedules, for delay-comp run
        (out / f"schedule_{name}.yaml").write_text(yaml.safe_dump(SCHEDULES[name][0]))
    plot_delays(runs, out / "delays.png")
    plot_errors(runs, out / "realised_errors.png")
    ros = out / ROS_NOTE  # the realtime run over ROS, measured apart (its command inside)
    extra = ros.read_text() if ros.is_file() else ""
    (out / "README.md").write_text(readme(runs, paper, goal, meta, early) + extra)


def readme(
    runs: list[Run],
    paper: dict[str, Any] | None,
    goal: dict[str, dict[str, Any]] | None,
    meta: dict[str, Any],
    early: dict[str, dict[str, Any]] | None = None,
) -> str:
    """The study's README: command, settings, tables."""
    lines = [
        "# Delays that change while the robot drives",
        "",
        f"Command: `{meta['command']}` ({meta['wall_s']:.0f} s wall on {meta['machine']}).",
        "",
        f"Figure-eight (size 1 m, 0.5 m/s), kinematic unicycle, dt = {meta['dt']:g} s, "
        f"T = {meta['T']:g} s, offline (`simulate`). Methods: "
        + ", ".join(f"`{m}`" for m in METHODS)
        + " = the oracle `varying_exact` (knows the schedule), the oracle told each piece of the "
        "schedule from the first sample after it first acts (the causal bound), the exact "
        "predictor following "
        "the online estimate (`Scenario.estimate_delays`, settings "
        f"`{json.dumps(meta['estimator'])}`; `in_flight: current`: the stamps in flight and the "
        "future ones at the current estimate moved along its drift, through the oracle's "
        "arrivals), the same with `in_flight: sent` (each command in flight at the delays in use "
        "when it was sent, through the oracle's arrivals) and with `in_flight: retarget` (after "
        "a retarget every command in flight acts at the new delays), the exact predictor at the "
        "nominal delays "
        "(0.25, 0.6) s. Schedules (docs/timing.md): step at t = 15 s (D_1 0.25 -> 0.35, "
        "D_2 0.60 -> 0.45); ramp of D_2 0.6 -> 0.8 over t = 10..30 s; bounded random walk "
        "of +-50 ms on both from t = 5 s (knots every 1 s, increments <= 5 ms, seeds 1, 2).",
        "",
        f"Times are seconds after the new delays hold (the step at 15 s, the ramp's end at 30 s, "
        f"the walk's start at 5 s) from which the figure holds to the end of the run; `never`: "
        f"it does not hold at the end; the maxima are over the time from the change's start on "
        f"(the ramp: 10 s). The estimate is "
        f"within {EST_TOL * 1e3:g} ms of the true D_i(t_k) on both inputs; e_2 is the realised "
        f"prediction error against the plant's state where the command arrives, "
        f"|P_2,k - X(t_k + D_2(t_k))|, below {ERR_TOL:g}.",
        "",
        table_markdown(runs),
        "",
        *acceptance(runs),
        "![true and estimated delays](delays.png)",
        "",
        "![realised errors](realised_errors.png)",
        "",
    ]
    if paper is not None:
        lines += [
            "## The paper scenario with the estimator on",
            "",
            f"Constant delays (0.25, 0.6) s, dt = 1 ms, T = 10 s: L2 = {paper['l2']:.7f} "
            f"(estimator off: {paper['l2_off']:.7f}; against 2.046503: "
            f"{paper['relative_to_2.046503'] * 100:+.5f} %), {paper['retargets']} retargets, "
            f"final estimate {[round(d, 6) for d in paper['estimate']]} s "
            f"({'; '.join(paper['state'])}); {paper['steps']} steps in {paper['wall_s']:.1f} s.",
            "",
        ]
    if goal is not None:
        lines += [
            "## The goal (2, 1, 0) behind the step",
            "",
            goal_markdown(goal),
            "",
        ]
    if early is not None:
        lines += [
            f"## The goal (2, 1, 0), the step at {EARLY_STEP:g} s while the robot drives to it",
            "",
            goal_markdown(early),
            "",
        ]
    return "\n".join(lines)
