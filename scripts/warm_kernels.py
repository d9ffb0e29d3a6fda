"""Compile the kernels most runs use, once, before the test suite (``make test`` runs it beside
the lint, on the core the lint leaves idle).

The compiled cascades are cached on disk per system/controller pair (core/kernels.py), and
numba's own cache keeps the package's kernels beside their files. On a fresh machine each
process that needs one before it is cached compiles it: both pytest workers and every node and
CLI process they start. Run once in one process first, each is compiled once. This changes no
result: the tests run the same code, loaded instead of compiled.

    python scripts/warm_kernels.py
"""

from __future__ import annotations

import time

from delay_comp_ros.core.actuators import ActuatorModel
from delay_comp_ros.core.neural.dataset import DatasetConfig, generate
from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import simulate

#: short closed loops over the compiled paths: on and off the grid, the tracking and goal
#: laws, a second system, the actuator model
CASES: tuple[dict[str, object], ...] = (
    {},
    {"delays": (0.137, 0.514)},
    {"reference": "figure8", "x0": (0.0, 0.0, 0.0)},
    {"goal": (2.0, 1.0, 0.0), "goal_law": "approach", "x0": (0.0, 0.0, 0.0)},
    {"goal": (2.0, 1.0, 0.0), "x0": (0.0, 0.0, 0.0)},
    {"system": "chain3"},
)
LAG = ActuatorModel.from_entries([{"tau": 0.03, "gain": 1.1, "max_rate": 5.0}, {"tau": 0.05}], 2)


def main() -> None:
    start = time.perf_counter()
    for case in CASES:
        simulate(Scenario(dt=0.01, T=0.7, **case))  # type: ignore[arg-type]
    for delays in ((0.25, 0.6), (0.2442, 0.5914)):
        simulate(Scenario(dt=0.01, T=0.7, delays=delays, actuators=LAG.to_dict()))
    generate(DatasetConfig(trajectories=2, T=0.7, nx=11), progress=False)
    print(f"warm_kernels: {time.perf_counter() - start:.1f} s")


if __name__ == "__main__":
    main()
