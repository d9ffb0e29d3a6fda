"""Figure 1 of ``delay-comp reproduce``: one test trajectory under each predictor, overlaid."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import SimResult, build, simulate
from delay_comp_ros.studies.reproduce_run import Run

FIGURE_COLOURS = {
    "exact": "black",
    "fixed_point": "tab:green",
    "fno": "tab:blue",
    "deeponet": "tab:orange",
    "deeponet_compact": "tab:purple",
    "published": "tab:red",
}


def plot_figure1(
    runs: dict[str, SimResult],
    state_names: tuple[str, ...],
    input_names: tuple[str, ...],
    path: Path,
    title: str = "",
) -> None:
    """States and inputs against time, one colour per predictor (the paper's Figure 1)."""
    from delay_comp_ros.recording.figures import pyplot as _pyplot

    plt = _pyplot()
    rows = len(state_names) + len(input_names)
    fig, axes = plt.subplots(rows, 1, figsize=(9, 2.0 * rows + 1), sharex=True)
    for k, (name, res) in enumerate(runs.items()):
        style = {
            "color": FIGURE_COLOURS.get(name, f"C{k}"),
            "lw": 1.6 if k == 0 else 1.2,
            "ls": "-" if k == 0 else ("--", ":", "-.")[(k - 1) % 3],
            "label": name,
        }
        for j in range(len(state_names)):
            axes[j].plot(res.t, res.x[:, j], **style)
        for j in range(len(input_names)):
            axes[len(state_names) + j].plot(res.t[:-1], res.u[:, j], **style)
    for ax, name in zip(axes, (*state_names, *input_names), strict=True):
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8, ncol=len(runs))
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def stage_figure1(run: Run) -> None:
    """One test trajectory under each predictor, overlaid."""
    from delay_comp_ros.studies.evaluate import test_initial_states

    c = run.cfg
    x0s, _ = test_initial_states(c.test_trajectories, c.test_seed)
    x0 = tuple(float(v) for v in x0s[0])
    runs: dict[str, SimResult] = {}
    for name in c.figure_predictors:
        options: dict[str, Any] = {}
        if name not in ("exact", "fixed_point"):
            options = {"model_paths": [str(p) for p in run.model_paths(name)]}
        runs[name] = simulate(Scenario(predictor=name, x0=x0, T=c.T_test, options=options))
    system, _, _, _ = build(Scenario())
    plot_figure1(
        runs,
        system.state_names,
        system.input_names,
        run.out / "figure1.png",
        f"Figure 1: closed loop from x0 = ({x0[0]:.3f}, {x0[1]:.3f}, {x0[2]:.3f}) "
        "(test trajectory 1), D = (0.25, 0.6) s",
    )
    run.results["figure1"] = {
        "x0": list(x0),
        "predictors": list(runs),
        "l2": {k: r.summary()["l2"] for k, r in runs.items()},
        "max_prediction_error": {k: r.summary()["max_prediction_error"] for k, r in runs.items()},
    }
