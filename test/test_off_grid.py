"""Dead times off the dt grid (0.137 / 0.514 s at dt 10 ms): plant, exact predictor, carry."""

from __future__ import annotations

import numpy as np
import pytest

from delay_comp_ros.cli import main
from delay_comp_ros.core.delays import CommandHistory, Delays
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.loop import DelayedPlant, DelayLine
from delay_comp_ros.core.registry import make_controller, make_predictor, make_system
from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import simulate
from delay_comp_ros.core.stamp_queue import StampQueue

DT = 0.01
OFF = (0.137, 0.514)


def test_delays_off_the_grid_keep_their_seconds() -> None:
    d = Delays(OFF, DT)
    assert d.seconds == OFF and d.steps == (14, 52) and not d.on_grid
    assert d.offsets == pytest.approx((0.007, 0.004), abs=1e-15)
    assert [(p.start, p.lags) for p in d.pieces()] == [
        (0.0, (14, 52)),
        (d.offsets[1], (14, 51)),
        (d.offsets[0], (13, 51)),
    ]
    assert sum(p.h for p in d.pieces()) == pytest.approx(DT, abs=1e-17)
    short = Delays((0.004, 0.25), DT)  # below dt: acts inside the step it was sent in
    assert short.steps == (1, 25) and [p.lags for p in short.pieces()] == [(1, 25), (0, 25)]
    grid = Delays((0.25, 0.6), DT)  # multiples of dt: as before, one piece
    assert grid.on_grid and grid.steps == (25, 60) and grid.offsets == (0.0, 0.0)
    assert grid.pieces()[0].h == DT and grid.seconds == (25 * DT, 60 * DT)


def test_plant_equals_the_same_commands_on_a_fine_grid() -> None:
    """At dt 1 ms the dead times are multiples: the 10 ms plant cut at its offsets must agree."""
    result = simulate(Scenario(delays=OFF, dt=DT, T=3.0))
    system = make_system("unicycle")
    fine = DelayedPlant(system, Delays(OFF, 0.001), result.x[0])
    grid, inside = [fine.x.copy()], []
    for u in result.u:
        for _ in range(10):
            inside.append(fine.x.copy())
            fine.step(u)
        grid.append(fine.x.copy())
    assert np.abs(np.array(grid) - result.x).max() <= 1e-12
    within, states = result.extra["within"], np.array(inside)
    assert np.abs(within[:, 0] - states[7::10]).max() <= 1e-12  # 7 ms into each step
    assert np.abs(within[:, 1] - states[4::10]).max() <= 1e-12  # 4 ms


@pytest.mark.parametrize(
    "scenario",
    [
        Scenario(delays=OFF, dt=DT, T=4.0),
        Scenario(delays=OFF, dt=DT, T=4.0, trigger="timer", odom_period=0.02, odom_latency=0.03),
        Scenario(delays=(0.004, 0.137), dt=DT, T=2.0),
        Scenario(delays=OFF, dt=DT, T=4.0, reference="figure8", x0=(0.0, 0.0, 0.785)),
    ],
    ids=["lockstep", "timer-latency", "below-dt", "figure8"],
)
def test_exact_predictor_is_exact_off_the_grid(scenario: Scenario) -> None:
    result = simulate(scenario)
    summary = result.summary()
    assert max(summary["max_prediction_error"]) <= 1e-12, summary
    if "max_realised_error" in summary:  # measured online by the loop, through the carry
        assert max(summary["max_realised_error"]) <= 1e-12, summary
    # the delays rounded to the grid (what was accepted before) predict the wrong instants
    rounded = tuple(max(round(d / DT), 1) * DT for d in scenario.delays)
    wrong = make_predictor(
        "exact",
        make_system("unicycle"),
        scenario.make_controller(),
        Delays(rounded, DT),
    )
    assert max(simulate(scenario, predictor=wrong).summary()["max_prediction_error"]) > 1e-3


def test_compiled_and_numpy_cascades_agree() -> None:
    system = make_system("unicycle")
    controller = make_controller("pomet", system)
    d = Delays(OFF, DT)
    predictor = make_predictor("exact", system, controller, d)
    history = CommandHistory(d, np.random.default_rng(3).normal(size=(d.max_steps, 2)))
    x = np.array([0.4, -0.3, 1.2])
    u, compiled = predictor.control(x, 0, history)
    numpy_path = predictor.predict(x, 0, history, windows=True)  # windows: the numpy path
    assert np.abs(compiled.P - numpy_path.P).max() <= 1e-12
    assert np.abs(u - predictor.commands(numpy_path.P, 0)).max() <= 1e-12
    assert numpy_path.windows is not None and len(numpy_path.windows) == 2
    assert np.abs(numpy_path.windows[1][-1] - numpy_path.P[1]).max() == 0.0


def test_stamp_queue_equals_the_delay_line_for_commands_in_order() -> None:
    d = Delays(OFF, DT)
    queue, line = StampQueue(d), DelayLine(d)
    rng = np.random.default_rng(0)
    for k in range(150):
        u = rng.normal(size=2)
        queue.receive(k, u)
        for (h1, a1), (h2, a2) in zip(queue.pieces(k, u), line.pieces(k, u), strict=True):
            assert h1 == h2 and np.array_equal(a1, a2)


@pytest.mark.parametrize("name", ["fixed_point", "equalized", "fno"])
def test_predictors_without_off_grid_support_refuse_in_one_line(name: str) -> None:
    system = make_system("unicycle")
    with pytest.raises(ConfigError, match="not all multiples of dt") as err:
        make_predictor(name, system, make_controller("pomet", system), Delays(OFF, DT))
    assert "\n" not in str(err.value)


def test_cli_simulate_off_the_grid(capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["simulate", "--dt", "0.01", "--delays", "0.137,0.514", "--T", "3"])
    assert code == 0 and "delays (0.137, 0.514) s" in capsys.readouterr().out
    code = main(["simulate", "--dt", "0.01", "--delays", "0.137,0.514", "--predictor", "equalized"])
    assert code == 2 and "not all multiples of dt" in capsys.readouterr().err


ACTING = {
    "inputs": [
        {"gain": 0.9, "tau": 0.08, "max_rate": 3.0, "max_value": 1.2},
        {"gain": 1.1, "tau": 0.15, "max_rate": 1.0, "max_value": 1.0},
    ]
}


@pytest.mark.parametrize(
    "extra",
    [{}, {"trigger": "timer", "odom_period": 0.02, "odom_latency": 0.03}, {"reference": "figure8"}],
    ids=["lockstep", "timer-latency", "figure8"],
)
def test_actuator_model_off_the_grid_is_exact(extra: dict[str, object]) -> None:
    """The model acts on every piece (its pole and rate limit over the piece's length)."""
    x0 = (0.0, 0.0, 0.785) if "reference" in extra else None
    scenario = Scenario(delays=OFF, dt=DT, T=5.0, actuators=ACTING, x0=x0, **extra)
    result = simulate(scenario)
    summary = result.summary()
    assert max(summary["max_prediction_error"]) <= 1e-12, summary
    if "max_realised_error" in summary:
        assert max(summary["max_realised_error"]) <= 1e-12, summary
    if "realised" in result.extra:  # lockstep: e_i measured by the loop, carried by the model
        online = result.extra["realised"]
        assert np.isfinite(online[-1]).all() and np.nanmax(online) <= 1e-12
    unaware = make_predictor(
        "exact", make_system("unicycle"), scenario.make_controller(), Delays(OFF, DT)
    )
    assert max(simulate(scenario, predictor=unaware).summary()["max_prediction_error"]) > 1e-2


def test_compiled_and_numpy_actuated_cascades_agree_off_the_grid() -> None:
    system = make_system("unicycle")
    d = Delays(OFF, DT)
    model = Scenario(actuators=ACTING).make_actuators(2)
    predictor = make_predictor("exact", system, make_controller("pomet", system), d, model)
    rng = np.random.default_rng(5)
    history = CommandHistory(d, rng.normal(size=(d.max_steps, 2)))
    x = np.array([0.3, 0.2, 0.1])
    for k in range(40):
        _, compiled = predictor.control(x, k, history)
        numpy_path = predictor.predict(x, k, history, windows=True)
        assert np.abs(compiled.P - numpy_path.P).max() <= 1e-12
        history.record(k, rng.normal(size=2))
