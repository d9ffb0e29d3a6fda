"""Measurement delay in the core: the carry from t_m to t_k, odometry schedules, the timer loop."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from delay_comp_ros.cli import main
from delay_comp_ros.core.actuator_track import ActuatorTrack
from delay_comp_ros.core.actuators import ActuatorModel
from delay_comp_ros.core.delays import CommandHistory, Delays
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.loop import DelayedPlant, PredictorFeedback
from delay_comp_ros.core.registry import make_controller, make_predictor, make_system
from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import simulate
from delay_comp_ros.core.skid_steer import SkidSteer
from delay_comp_ros.core.timing import (
    Carry,
    MeasurementBuffer,
    OdomSchedule,
    OdomStream,
    carry,
    carry_from,
    grid_step,
    lookback_steps,
)

DT = 0.01
DELAYS = (0.25, 0.6)


def parts(lookback: int = 0) -> tuple[object, PredictorFeedback, Delays]:
    system = make_system("unicycle")
    controller = make_controller(None, system)
    delays = Delays(DELAYS, DT)
    predictor = make_predictor("exact", system, controller, delays)
    fb = PredictorFeedback(system, controller, delays, predictor, lookback=lookback)
    return system, fb, delays


def test_timer_loop_with_late_sparse_odometry_is_exact() -> None:
    # odometry every 2nd step, 3 steps late, a control step every dt from the latest sample
    scenario = Scenario(
        dt=DT, T=3.0, delays=DELAYS, odom_period=2 * DT, odom_latency=3 * DT, trigger="timer"
    )
    result = simulate(scenario)
    controlled = result.extra["controlled"]
    assert not controlled[:3].any() and controlled[3:].all()  # the first sample arrives at step 3
    summary = result.summary()
    assert summary["controlled_steps"] == result.u.shape[0] - 3
    assert max(summary["max_prediction_error"]) <= 1e-9, summary
    assert max(summary["max_realised_error"]) <= 1e-9, summary
    # the delayed loop still converges like the plain one (the first 3 steps hold zero)
    plain = simulate(Scenario(dt=DT, T=3.0, delays=DELAYS))
    assert np.abs(result.x[-1] - plain.x[-1]).max() < 0.05


def test_timer_without_measurement_delay_equals_the_odometry_trigger() -> None:
    plain = simulate(Scenario(dt=DT, T=1.5, delays=DELAYS))
    timer = simulate(Scenario(dt=DT, T=1.5, delays=DELAYS, trigger="timer"))
    assert timer.extra["controlled"].all()
    assert np.array_equal(plain.x, timer.x) and np.array_equal(plain.u, timer.u)
    assert np.array_equal(plain.P, timer.P)


def test_carry_reproduces_the_plant_on_and_off_the_grid() -> None:
    system, fb, delays = parts(lookback=20)
    plant = DelayedPlant(system, delays, (1.0, 1.0, 1.0))
    xs = [plant.x.copy()]
    for k in range(120):
        step = fb.step(plant.x, k)
        xs.append(plant.step(step.u).copy())
    k = 120
    fb.history.window(k)
    for age in (0, 1, 7, 20):  # on the grid: bit for bit the plant's own steps
        x = carry(system, delays, fb.history, xs[k - age], (k - age) * DT, k)
        assert np.array_equal(x, xs[k]), age
    # off the grid: X(t_m) at t_m = t_j + 0.37 dt (the plant's step from X_j over 0.37 dt)
    j = k - 9
    applied = fb.history.span(j - delays.max_steps, j + 1)
    u = np.array([applied[delays.max_steps - d, i] for i, d in enumerate(delays.steps)])
    x_m = system.step(xs[j], u, 0.37 * DT)
    x = carry(system, delays, fb.history, x_m, (j + 0.37) * DT, k)
    assert np.abs(x - xs[k]).max() <= 1e-12
    # the step from that sample predicts exactly what the step from X_k predicts
    step = fb.step_measured(x_m, (j + 0.37) * DT, k)
    assert np.isnan(step.errors).all()  # no prediction exists for an off-grid time
    assert step.x is not None and np.abs(step.x - xs[k]).max() <= 1e-12


def test_step_measured_measures_realised_errors_at_the_sample() -> None:
    system, fb, delays = parts(lookback=10)
    plant = DelayedPlant(system, delays, (1.0, 1.0, 1.0))
    xs = {0: plant.x.copy()}
    latency = 4
    for k in range(100):
        sample = max(k - latency, 0)
        step = fb.step_measured(xs[sample], sample * DT, k, new=k >= latency)
        if k >= latency + delays.max_steps:
            assert np.nanmax(step.errors) <= 1e-12
        xs[k + 1] = plant.step(step.u).copy()
    assert fb.realised.max.max() <= 1e-12 and np.isfinite(fb.realised.errors).all()


def test_history_span_survives_wrapping() -> None:
    delays = Delays(DELAYS, DT)
    history = CommandHistory(delays, capacity=7, keep=5)
    for k in range(200):
        history.record(k, np.array([k, -k], dtype=float))
    start = 200 - delays.max_steps - 5
    rows = history.span(start, 200)
    assert np.array_equal(rows[:, 0], np.arange(start, 200))
    with pytest.raises(ValueError, match="history holds steps"):
        history.span(start - 100, 200)  # kept: at least d_m + keep steps back
    history.fill_to(260)  # held steps are kept too
    assert np.array_equal(history.span(200, 260)[:, 0], np.full(60, 199.0))


def test_schedule_stream_and_buffer() -> None:
    stream = OdomStream(OdomSchedule(DT, 0.02, 0.03))
    arrivals: dict[int, list[float]] = {}
    for k in range(10):
        stream.sample(k, np.full(3, float(k)))
        arrivals[k] = [round(t / DT) for t, _ in stream.due(k)]
    assert arrivals == {0: [], 1: [], 2: [], 3: [0], 4: [], 5: [2], 6: [], 7: [4], 8: [], 9: [6]}
    buffer = MeasurementBuffer()
    buffer.push(0.02, np.zeros(3))
    buffer.push(0.04, np.ones(3))
    assert buffer.latest(0.01, DT) is None
    sample = buffer.latest(0.039999999, DT)  # within the grid tolerance of 0.04
    assert sample is not None and sample.t == 0.04
    assert grid_step(0.0137, DT) == (1, pytest.approx(0.0037))
    assert lookback_steps(0.5, DT) == 51 and lookback_steps(0.0, DT) == 0


@pytest.mark.parametrize(
    ("fields", "name"),
    [
        ({"trigger": "clock"}, "trigger"),
        ({"odom_latency": 0.03}, "odom_latency"),  # with trigger odom
        ({"odom_period": 0.005, "trigger": "timer"}, "odom_period"),
        ({"odom_latency": -1.0, "trigger": "timer"}, "odom_latency"),
        ({"max_odom_age": 0.0, "trigger": "timer"}, "max_odom_age"),
    ],
)
def test_bad_timing_scenario_names_the_field(fields: dict[str, object], name: str) -> None:
    with pytest.raises(ConfigError, match=f"^{name}: "):
        Scenario(dt=DT, delays=DELAYS, **fields)  # type: ignore[arg-type]


def test_simulate_command_line_runs_the_timer_scenario(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "s.json"
    args = ["simulate", "--dt", "0.01", "--T", "2", "--odom-period", "0.02"]
    args += ["--odom-latency", "0.03", "--trigger", "timer", "--json", str(out)]
    assert main(args) == 0
    assert "max realised error" in capsys.readouterr().out
    assert main(["simulate", "--odom-latency", "0.03", "--quiet"]) == 2
    assert "odom_latency: 0.03 not accepted with trigger 'odom'" in capsys.readouterr().err
    summary = json.loads(out.read_text())
    assert summary["scenario"]["trigger"] == "timer" and summary["controlled_steps"] == 197
    assert max(summary["max_realised_error"]) <= 1e-9


@pytest.mark.parametrize("delays", [DELAYS, (0.2442, 0.5914), (0.137, 0.514)])
def test_the_compiled_carry_is_carry_from(delays: tuple[float, float]) -> None:
    """On and off the grid, with and without an actuator model (lag, gain, rate limit and
    saturation), unicycle and skid-steer: the same states to round-off."""
    rng = np.random.default_rng(3)
    entries = [{"tau": 0.03, "gain": 1.1, "max_rate": 5.0, "max_value": 1.0}, {"tau": 0.05}]
    model = ActuatorModel.from_entries(entries, 2)
    d = Delays(delays, DT)
    history = CommandHistory(d, capacity=400, keep=400)
    for k in range(300):
        history.record(k, rng.normal(size=2))
    for system in (make_system("unicycle"), SkidSteer(0.12)):
        for actuators in (None, model):
            carried = Carry(system, d, actuators)
            track = ActuatorTrack(actuators, d) if actuators is not None else None
            assert carried.compiled
            for j in range(100, 230, 13):
                state = track.at(j, history) if track is not None else None
                acting = None if actuators is None or state is None else (actuators, state)
                for rest in (0.0, 0.0042, 0.007):
                    x = rng.normal(size=3)
                    want = carry_from(system, d, history, x, j, rest, j + 60, acting)
                    got = carried(history, x, j, rest, j + 60, state)
                    assert np.abs(got - want).max() <= 1e-12
                    assert not np.allclose(got, x)  # it did carry
            assert np.array_equal(carried(history, x, 200, 0.0, 200, state), x)  # t_m = t_k
