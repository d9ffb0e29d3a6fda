"""Recorded closed loops: seeded references and goals driven on a plant, each written as a bag
with the stack's topics (the data ``train --from-bags`` learns from)."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from delay_comp_ros.core.robot_model import RobotModel
from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.physics.plant import PhysicsOptions
from delay_comp_ros.recording.synthetic import write_simulation_bag
from delay_comp_ros.studies.physics import loop_result

#: what a run drives, drawn per run: (kind, weight)
KINDS = (("figure8", 0.4), ("circle", 0.3), ("goal", 0.3))
#: ranges drawn from (uniform): figure-eight size and circle radius (m), speed (m/s), goal
#: position (m) and heading (rad), start offset (m) and heading (rad)
SIZE, SPEED, GOAL_XY, START_XY, START_YAW = (0.6, 1.6), (0.25, 0.7), 2.5, 0.3, 0.5


def drawn_scenario(base: Scenario, rng: np.random.Generator) -> Scenario:
    """``base`` with a drawn figure-eight, circle or goal and start pose."""
    kinds = [name for name, _ in KINDS]
    weights = np.array([weight for _, weight in KINDS])
    kind = kinds[int(rng.choice(len(kinds), p=weights / weights.sum()))]
    x0 = (
        float(rng.uniform(-START_XY, START_XY)),
        float(rng.uniform(-START_XY, START_XY)),
        float(rng.uniform(-START_YAW, START_YAW)),
    )
    if kind == "goal":
        goal = (
            float(rng.uniform(-GOAL_XY, GOAL_XY)),
            float(rng.uniform(-GOAL_XY, GOAL_XY)),
            float(rng.uniform(-math.pi, math.pi)),
        )
        return replace(base, goal=goal, reference=None, x0=x0)
    size, speed = float(rng.uniform(*SIZE)), float(rng.uniform(*SPEED))
    return replace(base, reference=f"{kind},{size:.3f},{speed:.3f}", goal=None, x0=x0)


def describe(scenario: Scenario) -> str:
    """What a run drives, in a few words."""
    if scenario.goal is not None:
        return "goal " + ",".join(f"{v:.3f}" for v in scenario.goal)
    return f"reference {scenario.reference}"


def record(
    base: Scenario,
    plant: str,
    out: Path,
    runs: int,
    seed: int,
    options: PhysicsOptions | None = None,
    model: RobotModel | None = None,
    progress: bool = True,
) -> list[dict[str, Any]]:
    """``runs`` seeded closed loops of ``base``'s predictor on ``plant`` (the predictor given
    ``model``), each written to ``out/run_NNN`` (pose-only odometry, stamped commands); an index
    ``out/runs.json`` says what each drove."""
    rng = np.random.default_rng(seed)
    index = []
    bar = tqdm(range(runs), desc="record", unit="run", disable=not progress)
    for r in bar:
        scenario = replace(drawn_scenario(base, rng), seed=seed + r)
        result, name = loop_result(scenario, plant, options, None, model)
        out.mkdir(parents=True, exist_ok=True)  # after the first loop: nothing on bad input
        path = write_simulation_bag(
            out / f"run_{r:03d}", result, stamped_cmd=True, system=scenario.system, twist=False
        )
        finite = bool(np.all(np.isfinite(result.x)))
        index.append(
            {
                "bag": path.name,
                "drives": describe(scenario),
                "x0": list(scenario.x0 or ()),
                "goal_law": scenario.goal_law,
                "predictor": name,
                "steps": int(result.u.shape[0]),
                "finite": finite,
            }
        )
        bar.set_postfix_str(describe(scenario))
    (out / "runs.json").write_text(json.dumps(index, indent=2) + "\n")
    return index
