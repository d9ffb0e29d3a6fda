"""ms per control step of the exact predictor with a robot model: the unicycle against the
skid-steer base (the model's icr_offset, core/skid_steer.py), side by side, three rounds.

The control step is ``PredictorFeedback.step`` (the cascade, the commands, the limiter, the
realised errors) on a kinematic plant, 1000 consecutive steps per round and system; the model's
actuators (and, unless ``--on-grid``, its dead times, off the 10 ms grid) as identified.

    python bench/skid_step.py [--model results/physics/isotropic/husky_isotropic.yaml]
        [--on-grid] [--reference figure8 | --reference '']
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from delay_comp_ros.core.delays import Delays  # noqa: E402
from delay_comp_ros.core.loop import DelayedPlant, PredictorFeedback  # noqa: E402
from delay_comp_ros.core.registry import make_predictor  # noqa: E402
from delay_comp_ros.core.robot_model import RobotModel  # noqa: E402
from delay_comp_ros.core.scenario import Scenario  # noqa: E402
from delay_comp_ros.core.simulate import build  # noqa: E402
from delay_comp_ros.core.skid_steer import SkidSteer  # noqa: E402
from delay_comp_ros.core.systems import System  # noqa: E402

DEFAULT_MODEL = "results/physics/isotropic/husky_isotropic.yaml"


def timed(scenario: Scenario, model: RobotModel, system: System, steps: int) -> tuple[float, float]:
    """(median, mean) ms per control step over ``steps`` consecutive steps."""
    _, controller, delays, _ = build(scenario)
    predictor = make_predictor("exact", system, controller, delays, model.actuators)
    actuators = model.actuators if model.actuators.active else None  # as predictor_node has it
    args = (system, controller, delays, predictor, scenario.initial_history)
    fb = PredictorFeedback(*args, actuators=actuators)
    plant = DelayedPlant(system, Delays((0.25, 0.6), scenario.dt), scenario.x0 or (0.0, 0.0, 0.0))
    predictor.warmup()
    x, times = plant.x, []
    for k in range(steps):
        start = time.perf_counter()
        u = fb.step(x, k).u
        times.append(time.perf_counter() - start)
        x = plant.step(u)
    return 1e3 * float(np.median(times)), 1e3 * float(np.mean(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default=DEFAULT_MODEL)
    parser.add_argument("--on-grid", action="store_true", help="dead times 0.25 / 0.6 s")
    parser.add_argument("--reference", default="figure8", help="'' for the Pomet law")
    parser.add_argument("--steps", type=int, default=1000)
    args = parser.parse_args()
    model = RobotModel.load(args.model, 2)
    delays = (0.25, 0.6) if args.on_grid else tuple(model.delays)
    scenario = Scenario(
        delays=delays, dt=0.01, T=10.0, x0=(0.0, 0.0, 0.0), reference=args.reference or None
    )
    plain, skid = build(scenario)[0], SkidSteer(model.icr_offset or 0.1)
    timed(scenario, model, plain, 50)  # compile / load both cascades
    timed(scenario, model, skid, 50)
    print(f"delays {list(delays)} s, icr_offset {skid.icr_offset} m, {args.steps} steps a round")
    print("| round | unicycle: median / mean ms | skid-steer: median / mean ms | ratio (median) |")
    print("|---|---|---|---|")
    for r in range(3):
        a = timed(scenario, model, plain, args.steps)
        b = timed(scenario, model, skid, args.steps)
        print(
            f"| {r + 1} | {a[0]:.4f} / {a[1]:.4f} | {b[0]:.4f} / {b[1]:.4f} | {b[0] / a[0]:.2f} |"
        )


if __name__ == "__main__":
    main()
