"""The command limiter inside the prediction: the exact predictor stays exact when it clips."""

from __future__ import annotations

import numpy as np
import pytest

from delay_comp_ros.core.delays import Delays
from delay_comp_ros.core.exact import ExactPredictor
from delay_comp_ros.core.loop import DelayedPlant, PredictorFeedback
from delay_comp_ros.core.registry import make_controller, make_system
from delay_comp_ros.core.safety import CommandLimits


class Unaware(ExactPredictor):
    """The exact predictor that is not told of the limiter (what it was before)."""

    def limit_commands(self, limits: CommandLimits | None) -> None:
        del limits


def _loop(predictor: ExactPredictor, limits: CommandLimits, steps: int = 500) -> tuple:
    system, d = predictor.system, predictor.delays
    fb = PredictorFeedback(system, predictor.controller, d, predictor, limits=limits)
    plant = DelayedPlant(system, d, (1.0, 1.0, 1.0))
    clipped = 0
    for k in range(steps):
        step = fb.step(plant.x, k)
        clipped += int(step.limited)
        plant.step(step.u)
    return fb.realised.max, clipped, fb


@pytest.mark.parametrize("delays", [(0.25, 0.6), (0.137, 0.514)], ids=["grid", "off-grid"])
def test_the_prediction_passes_the_command_limiter(delays: tuple[float, float]) -> None:
    system = make_system("unicycle")
    controller = make_controller("pomet", system)
    d = Delays(delays, 0.01)
    limits = CommandLimits((1.0, 0.5), (2.0, 1.0))
    aware, clipped, _ = _loop(ExactPredictor(system, controller, d), limits)
    assert clipped > 400  # the limiter acts on most steps of this run
    assert max(aware) <= 1e-12
    blind, _, _ = _loop(Unaware(system, controller, d), limits)
    assert max(blind) > 0.1


def test_a_live_change_of_the_limits_reaches_the_predictor() -> None:
    system = make_system("unicycle")
    controller = make_controller("pomet", system)
    d = Delays((0.25, 0.6), 0.01)
    predictor = ExactPredictor(system, controller, d)
    _, _, fb = _loop(predictor, CommandLimits.off(2), steps=5)
    assert predictor.known_limits is None
    fb.limiter.limits = CommandLimits((0.8, 0.0), (0.0, 0.0))  # as the node's live change does
    fb.step(np.array([1.0, 1.0, 1.0]), 5)
    known = predictor.known_limits
    assert known is not None and known.tolist() == [[0.8, 0.0], [0.0, 0.0]]


@pytest.mark.parametrize("delays", [(0.25, 0.6), (0.137, 0.514)], ids=["grid", "off-grid"])
@pytest.mark.parametrize("acting", [False, True], ids=["plain", "actuators"])
def test_compiled_and_numpy_limited_cascades_agree(
    delays: tuple[float, float], acting: bool
) -> None:
    from delay_comp_ros.core.delays import CommandHistory
    from delay_comp_ros.core.scenario import Scenario

    system = make_system("unicycle")
    d = Delays(delays, 0.01)
    model = None
    if acting:
        inputs = [{"gain": 0.9, "tau": 0.08, "max_rate": 3.0}, {"tau": 0.15, "max_value": 1.0}]
        model = Scenario(actuators={"inputs": inputs}).make_actuators(2)
    predictor = ExactPredictor(system, make_controller("pomet", system), d, model)
    predictor.limit_commands(CommandLimits((1.0, 0.5), (2.0, 1.0)))
    rng = np.random.default_rng(2)
    history = CommandHistory(d, rng.uniform(-0.5, 0.5, size=(d.max_steps, 2)))
    x = np.array([1.0, 1.0, 1.0])
    for k in range(30):
        u, compiled = predictor.control(x, k, history)
        numpy_path = predictor.predict(x, k, history, windows=True)
        assert np.abs(compiled.P - numpy_path.P).max() <= 1e-12
        assert np.abs(u - predictor.commands(numpy_path.P, k)).max() <= 1e-12
        history.record(k, np.clip(u, -0.5, 0.5))
