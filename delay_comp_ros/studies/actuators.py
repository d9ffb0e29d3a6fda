"""How the lag is treated: compensated in the prediction (the exact predictor through the
actuator model) against a predictor that does not know it, on the kinematic plant."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from delay_comp_ros.core.references import tracking_error, tracking_summary
from delay_comp_ros.core.registry import make_predictor, make_system
from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import SimResult, simulate

#: the plants' actuator models of the study, by name: lag and gain, each alone, and both with
#: rate limits and saturation that bind on the figure-eight
MODELS: dict[str, dict[str, Any]] = {
    "gain and lag": {"inputs": [{"gain": 0.8, "tau": 0.2}, {"gain": 1.1, "tau": 0.3}]},
    "lag": {"inputs": [{"tau": 0.2}, {"tau": 0.3}]},
    "gain": {"inputs": [{"gain": 0.8}, {"gain": 1.1}]},
    "gain, lag and binding limits": {
        "inputs": [
            {"gain": 0.8, "tau": 0.2, "max_rate": 4.0, "max_value": 2.0},
            {"gain": 1.1, "tau": 0.3, "max_rate": 1.0, "max_value": 1.0},
        ]
    },
}
#: rows: the predictor, and whether it is given the plant's actuator model
ROWS = (("exact", True), ("exact", False), ("none", False))


def runs(scenario: Scenario, model: dict[str, Any]) -> dict[str, SimResult]:
    """The rows on the plant with the actuator model ``model``."""
    system = make_system(scenario.system)
    acting = replace(scenario, actuators=model)
    out = {}
    for name, aware in ROWS:
        known = acting.make_actuators(system.m) if aware else None
        predictor = make_predictor(
            name, system, acting.make_controller(), acting.make_delays(), known
        )
        label = f"{name}, {'model known' if aware else 'model unknown'}" if name != "none" else name
        out[label] = simulate(acting, predictor=predictor)
    return out


def figures(scenario: Scenario, results: dict[str, SimResult]) -> list[dict[str, Any]]:
    """Per row: tracking figures and the largest realised e_i after the first second."""
    reference = scenario.make_reference()
    rows = []
    for label, result in results.items():
        row: dict[str, Any] = {"row": label}
        if reference is not None:
            row.update(tracking_summary(reference, result.t, result.x))
        errors = result.prediction_errors()
        start = round(1.0 / scenario.dt)
        row["max_e"] = [float(np.nanmax(e[start:])) if e.size > start else None for e in errors]
        rows.append(row)
    return rows


def plot(scenario: Scenario, results: dict[str, SimResult], path: Path, title: str) -> Path:
    """Position error to the reference over time and the plan view, one line per row."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    reference = scenario.make_reference()
    fig, (ax_t, ax_xy) = plt.subplots(1, 2, figsize=(12, 4.5))
    for label, result in results.items():
        if reference is not None:
            pos, _ = tracking_error(reference, result.t, result.x)
            ax_t.plot(result.t, pos, label=label)
        ax_xy.plot(result.x[:, 0], result.x[:, 1], label=label)
    ax_t.set_xlabel("t [s]")
    ax_t.set_ylabel("position error to the reference [m]")
    ax_t.set_yscale("log")
    ax_t.legend()
    ax_xy.set_xlabel("x [m]")
    ax_xy.set_ylabel("y [m]")
    ax_xy.set_aspect("equal")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
