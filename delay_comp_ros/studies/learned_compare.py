"""The robot model against predictors learned from the robot's recordings: realised prediction
errors on held-out recordings (each predictor fed the recorded states and commands) and in closed
loops on held-out tasks (docs/learned.md)."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from delay_comp_ros.core.delays import CommandHistory
from delay_comp_ros.core.registry import make_predictor
from delay_comp_ros.core.robot_model import RobotModel
from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import build
from delay_comp_ros.physics.plant import PhysicsOptions
from delay_comp_ros.recording.identify_signals import signals_from_run
from delay_comp_ros.recording.run import read_run
from delay_comp_ros.studies.physics import closed_loop, delay_free

#: the held-out tasks of the closed loops: (label, reference or None, goal or None)
TASKS: tuple[tuple[str, str | None, tuple[float, float, float] | None], ...] = (
    ("figure-eight", "figure8", None),
    ("goal (2, 1, 0)", None, (2.0, 1.0, 0.0)),
    ("goal (1, -1, 1.57)", None, (1.0, -1.0, 1.57)),
    ("goal (-1, 1, 3.14)", None, (-1.0, 1.0, 3.14)),
    ("goal (1.5, 0.5, -0.8)", None, (1.5, 0.5, -0.8)),
)


@dataclass(frozen=True)
class Variant:
    """A predictor of the comparison: its name, whether it takes the robot model, its file."""

    label: str
    predictor: str
    with_model: bool
    model_path: str = ""

    def scenario(self, base: Scenario) -> Scenario:
        """``base`` run by this variant (its checkpoint in the options)."""
        options = {"model_paths": [self.model_path]} if self.model_path else {}
        return replace(base, predictor=self.predictor, options=options)


def variants(corrected: list[str], data_only: list[str]) -> list[Variant]:
    """The unit-gain unicycle, the robot model, and the learned ones given (paths, each
    labelled by its file name where there are several)."""
    out = [Variant("unit-gain unicycle", "exact", False), Variant("robot model", "exact", True)]
    for paths, label in ((data_only, "learned, data only"), (corrected, "robot model + learned")):
        for path in paths:
            name = f"{label} ({Path(path).stem})" if len(paths) > 1 else label
            out.append(Variant(name, "learned", True, path))
    return out


def _scenario_of(entry: dict[str, Any], base: Scenario) -> Scenario:
    """The task a recording drove (its entry in record's runs.json; its goal law, polar where
    the entry names none, and its start, which an approach's path begins at)."""
    drives = str(entry["drives"])
    if drives.startswith("goal "):
        goal = tuple(float(v) for v in drives[5:].split(","))
        x0 = tuple(float(v) for v in entry.get("x0") or ()) or None
        law = str(entry.get("goal_law", "polar"))
        return replace(base, goal=goal, reference=None, goal_law=law, x0=x0)
    return replace(base, reference=drives.removeprefix("reference "), goal=None)


def replay(
    folder: Path, chosen: list[Variant], model: RobotModel, base: Scenario
) -> dict[str, dict[str, Any]]:
    """Each variant's realised e_i = |P_i,k - X(t_k + D_i)| over the recordings of ``folder``
    (record's bags and runs.json), fed the recorded odometry and commands step by step from
    the first (the errors from step d_m on)."""
    index = json.loads((folder / "runs.json").read_text())
    errors: dict[str, list[list[float]]] = {v.label: [[], []] for v in chosen}
    for entry in index:
        run = read_run(folder / entry["bag"])
        with np.errstate(invalid="ignore", divide="ignore"):  # only the commands' grid is used
            sig = signals_from_run(run, source="pose")
        t, x = run.odom.t, run.odom.values
        task = _scenario_of(entry, base)
        for v in chosen:
            sc = replace(task, delays=tuple(model.delays)) if v.with_model else task
            system, controller, delays, _ = build(replace(sc, predictor="exact"))
            system = model.predictor_system(system) if v.with_model else system
            acts = model.actuators if v.with_model and model.actuators.active else None
            options = {"model_paths": [v.model_path]} if v.model_path else {}
            pred = make_predictor(v.predictor, system, controller, delays, acts, **options)
            hist = CommandHistory(delays, capacity=sig.u.shape[0] + 8)
            horizon = max(delays.seconds)
            for k in range(min(sig.u.shape[0], t.size)):
                # every state goes in, as in the loop (a learned correction reads the measured
                # motion); the errors count from the first step with a full command history
                if t[k] + horizon <= t[-1]:
                    p = pred.predict(x[k], k, hist).P
                    for i, d in enumerate(delays.seconds if k >= delays.max_steps else ()):
                        truth = [np.interp(t[k] + d, t, x[:, c]) for c in range(system.n)]
                        errors[v.label][i].append(float(np.linalg.norm(p[i] - truth)))
                hist.record(k, sig.u[k])
    return {
        label: {
            "max_error": [max(e) for e in errs],
            "mean_error": [float(np.mean(e)) for e in errs],
            "samples": len(errs[0]),
        }
        for label, errs in errors.items()
    }


def closed_loops(
    chosen: list[Variant],
    model: RobotModel,
    base: Scenario,
    plant: str,
    options: PhysicsOptions | None,
    progress: bool = True,
) -> list[dict[str, Any]]:
    """Every variant on every held-out task, a closed loop each on ``plant``; then no
    compensation and the loop without delays (``delay-free``)."""
    rows = []
    extra = (Variant("none", "none", False), Variant("delay-free", "", False))
    for label, reference, goal in TASKS:
        task = replace(base, reference=reference, goal=goal, x0=(0.0, 0.0, 0.0))
        for v in (*chosen, *extra):
            if v.label == "delay-free":
                loop = delay_free(task, plant, options)
            else:
                with_model = model if v.with_model else None
                loop = closed_loop(v.scenario(task), plant, options, None, with_model)
            r = loop.row
            rows.append(
                {
                    "task": label,
                    "variant": v.label,
                    "max_error": r.max_error,
                    "mean_error": r.mean_error,
                    "tracking": r.tracking,
                    "l2": r.l2,
                    "finite": bool(all(math.isfinite(e) for e in r.max_error)),
                }
            )
            if progress:
                e2 = f"max e_2 {r.max_error[-1]:.4f}" if r.max_error else "no prediction"
                print(f"  {label:22s} {v.label:34s} {e2}", flush=True)
    return rows
