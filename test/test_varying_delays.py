"""Time-varying delays: the schedule, the plant behind it, the oracle varying_exact."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from delay_comp_ros.cli import main
from delay_comp_ros.core.delay_schedule import DelaySchedule
from delay_comp_ros.core.delays import Delays
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.loop import DelayedPlant, PredictorFeedback
from delay_comp_ros.core.registry import make_system
from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import build, make_plant, simulate
from delay_comp_ros.core.varying import VaryingDelayedPlant, VaryingDelayLine

DT = 0.01
STEP: dict[str, Any] = {
    "inputs": [
        {"nominal": 0.25, "changes": [{"kind": "step", "at": 1.5, "to": 0.35}]},
        {"nominal": 0.6, "changes": [{"kind": "step", "at": 1.5, "to": 0.45}]},
    ]
}
RAMP: dict[str, Any] = {
    "inputs": [
        {"nominal": 0.25, "changes": [{"kind": "ramp", "start": 0.5, "end": 2.5, "to": 0.4}]},
        {"nominal": 0.6, "changes": [{"kind": "ramp", "start": 1.0, "end": 3.0, "to": 0.45}]},
    ]
}
WALK: dict[str, Any] = {
    "inputs": [
        {"nominal": 0.25, "changes": [{"kind": "walk", "amplitude": 0.05, "period": 0.2}]},
        {
            "nominal": 0.6,
            "changes": [
                {"kind": "walk", "amplitude": 0.08, "period": 0.25, "step": 0.03, "seed": 2}
            ],
        },
    ],
    "max_delay": 1.0,
}
FIGURE8: dict[str, Any] = {"reference": "figure8", "x0": (0.0, 0.0, 0.785), "dt": DT, "T": 4.0}


def _constant(delays: tuple[float, ...]) -> dict[str, Any]:
    return {"inputs": [{"nominal": d} for d in delays]}


@pytest.mark.parametrize("delays", [(0.25, 0.6), (0.137, 0.514), (0.004, 0.6)])
def test_constant_schedule_is_the_constant_delay_plant_bit_for_bit(
    delays: tuple[float, float],
) -> None:
    system = make_system("unicycle")
    schedule = DelaySchedule.from_dict(_constant(delays), 2, DT)
    plain = DelayedPlant(system, Delays(delays, DT), (0.3, -0.2, 0.4), (0.1, 0.2), 0.5, 3)
    varying = VaryingDelayedPlant(system, schedule, (0.3, -0.2, 0.4), (0.1, 0.2), 0.5, 3)
    u = np.random.default_rng(7).uniform(-1, 1, size=(300, 2))
    for k in range(300):
        assert np.array_equal(plain.step(u[k]), varying.step(u[k])), k
        assert np.array_equal(plain.applied, varying.applied), k
    closed = {**FIGURE8, "T": 2.0, "delays": delays}
    a = simulate(Scenario(**closed))
    b = simulate(Scenario(**closed, delay_schedule=_constant(delays)))
    assert np.array_equal(a.x, b.x) and np.array_equal(a.u, b.u)
    assert np.array_equal(a.applied, b.applied)


def _reference_plant(schedule: DelaySchedule, u: np.ndarray, x0: np.ndarray) -> np.ndarray:
    """The plant from the rule itself: at time t input i applies the newest stamp q with
    q dt + D_i(q dt) <= t (the initial history before any), integrated between all arrivals."""
    system, dt, n = make_system("unicycle"), schedule.dt, u.shape[0]
    times = [[q * dt + schedule.delay(i, q * dt) for q in range(n)] for i in range(2)]
    xs, x = [x0], x0.copy()
    for k in range(n):
        cuts = sorted({k * dt, *(t for ts in times for t in ts if k * dt < t < (k + 1) * dt)})
        for a, b in zip(cuts, [*cuts[1:], (k + 1) * dt], strict=True):
            applied = np.zeros(2)
            for i in range(2):
                arrived = [q for q in range(k + 1) if times[i][q] <= a + 1e-12]
                applied[i] = u[max(arrived), i] if arrived else 0.0
            x = system.step(x, applied, b - a)
        xs.append(x)
    return np.array(xs)


def test_the_plant_follows_the_rule_through_reorders_and_walks() -> None:
    mapping = {"inputs": [WALK["inputs"][0], STEP["inputs"][1]], "max_delay": 1.0}
    schedule = DelaySchedule.from_dict(mapping, 2, DT)
    u = np.random.default_rng(1).uniform(-1, 1, size=(260, 2))
    plant = VaryingDelayedPlant(make_system("unicycle"), schedule, (0.0, 0.0, 0.3))
    xs = np.array([plant.x, *(plant.step(u[k]).copy() for k in range(260))])
    assert np.abs(xs - _reference_plant(schedule, u, np.array([0.0, 0.0, 0.3]))).max() <= 1e-12
    assert plant.line.queue.dropped == [0, 15]


def test_a_command_arriving_after_a_newer_one_is_dropped_and_counted() -> None:
    line = VaryingDelayLine(DelaySchedule.from_dict(STEP, 2, DT))
    applied = np.array([line.push(k, np.array([k, k], dtype=float)) for k in range(260)])
    # input 2: 0.60 -> 0.45 s at t = 1.5 s; stamps 1.35 .. 1.49 s would arrive from 1.95 s on,
    # as the command of 1.50 s does: they never act
    assert applied[194, 1] == 134 and applied[195, 1] == 150 and applied[259, 1] == 214
    assert set(range(135, 150)).isdisjoint(applied[:, 1])
    assert np.all(np.diff(applied[:, 1]) >= 0)
    # input 1: 0.25 -> 0.35 s: the command of 1.49 s holds until that of 1.50 s arrives
    assert applied[174, 0] == 149 and applied[184, 0] == 149 and applied[185, 0] == 150
    assert line.queue.dropped == [0, 15] and line.dropped == 15
    stamped = VaryingDelayLine(DelaySchedule.from_dict(STEP, 2, DT), stamped=True)
    for k in range(30):
        stamped.push(k, np.zeros(2))
    assert stamped.receive(2, np.array([5.0, 5.0]))  # due at step 27 and 62: late on input 1
    assert stamped.push(30, np.zeros(2))[0] == 5.0 and stamped.too_late == 1
    assert stamped.receive(3, np.array([6.0, 6.0]))  # late on input 1 too, and newer
    assert stamped.receive(1, np.array([7.0, 7.0]))  # late and older than 3: dropped there
    assert stamped.push(31, np.zeros(2))[0] == 6.0 and stamped.dropped == 1
    assert stamped.too_late == 3 and stamped.pending() == 28 + 3  # input 2: history, 1, 2, 3
    assert [stamped.push(k, np.zeros(2))[1] for k in range(60, 64)] == [0.0, 7.0, 5.0, 6.0]


def _feedback_run(scenario: Scenario) -> tuple[np.ndarray, int]:
    """The closed loop by hand: PredictorFeedback's own realised errors and their count."""
    system, controller, delays, predictor = build(scenario)
    fb = PredictorFeedback(system, controller, delays, predictor, scenario.initial_history)
    plant = make_plant(scenario, system, delays)
    measured = 0
    for k in range(scenario.n_steps):
        step = fb.step(plant.x, k)
        measured += int(np.isfinite(step.errors).sum())
        plant.step(step.u)
    return fb.realised.max.copy(), measured


@pytest.mark.parametrize("name", ["step", "ramp", "walk"])
def test_the_oracle_is_exact_the_fixed_delay_predictor_is_not(name: str) -> None:
    mapping: dict[str, Any] = {"step": STEP, "ramp": RAMP, "walk": WALK}[name]
    oracle = simulate(Scenario(**FIGURE8, predictor="varying_exact", delay_schedule=mapping))
    fixed = simulate(Scenario(**FIGURE8, predictor="exact", delay_schedule=mapping))
    errors = oracle.prediction_errors()
    assert [e.size for e in errors] == [e.size for e in fixed.prediction_errors()]
    assert min(e.size for e in errors) >= 345  # the arrivals inside the 4 s run
    assert max(e.max() for e in errors) <= 1e-12
    assert min(e.max() for e in fixed.prediction_errors()) > 1e-3
    assert oracle.summary()["dropped_commands"] == (15 if name == "step" else 0)
    live, measured = _feedback_run(
        Scenario(**FIGURE8, predictor="varying_exact", delay_schedule=mapping)
    )
    assert live.max() <= 1e-12 and measured >= 690


def test_the_walk_is_seeded_bounded_and_keeps_commands_in_order() -> None:
    one, two = (DelaySchedule.from_dict(WALK, 2, DT) for _ in range(2))
    s = np.arange(0, 3000) * DT
    d = np.array([[one.delay(i, t) for t in s] for i in range(2)])
    assert np.array_equal(d, [[two.delay(i, t) for t in s] for i in range(2)])
    assert np.abs(d[0] - 0.25).max() <= 0.05 and np.abs(d[1] - 0.6).max() <= 0.08
    assert np.abs(d[1] - 0.6).max() > 0.04  # it moves
    assert np.all(np.diff(s + d, axis=-1) > 0)
    assert one.history_steps == 101


BAD = [
    ({"inputs": [{"nominal": 0.25}, {"nominal": 0.6}], "extra": 1}, "delay_schedule: unknown"),
    ({"inputs": [{"nominal": 0.25}]}, "delay_schedule.inputs: 1 not accepted"),
    ({"inputs": [{"nominal": -0.25}, {"nominal": 0.6}]}, "delay_schedule.inputs[0].nominal"),
    ({"inputs": [{"nominal": 0.25}, {"nominal": 0.6, "foo": 1}]}, "inputs[1]: unknown key"),
    (
        {"inputs": [{"nominal": 0.25}, {"nominal": 0.6}], "max_delay": 0.5},
        "delay_schedule.max_delay: 0.5",
    ),
    (
        {"inputs": [{"nominal": 0.25}, {"nominal": 0.6, "changes": [{"kind": "jump"}]}]},
        "inputs[1].changes[0].kind: 'jump'",
    ),
    (
        {
            "inputs": [
                {"nominal": 0.25, "changes": [{"kind": "step", "at": 1, "to": -1}]},
                {"nominal": 0.6},
            ]
        },
        "inputs[0].changes[0].to: -1",
    ),
    (
        {
            "inputs": [
                {"nominal": 0.25, "changes": [{"kind": "step", "at": float("nan"), "to": 1}]},
                {"nominal": 0.6},
            ]
        },
        "inputs[0].changes[0].at: nan",
    ),
    ({"inputs": [{"nominal": float("inf")}, {"nominal": 0.6}]}, "inputs[0].nominal: inf"),
    (
        {
            "inputs": [
                {"nominal": 0.25, "changes": [{"kind": "walk", "amplitude": 0.3, "period": 1}]},
                {"nominal": 0.6},
            ]
        },
        "inputs[0]: the delay may fall to",
    ),
    (
        {
            "inputs": [
                {
                    "nominal": 0.25,
                    "changes": [{"kind": "walk", "amplitude": 0.1, "period": 0.1, "step": 0.2}],
                },
                {"nominal": 0.6},
            ]
        },
        "changes[0].step: 0.2",
    ),
    (
        {
            "inputs": [
                {"nominal": 0.25, "changes": [{"kind": "ramp", "start": 2, "end": 1, "to": 0.3}]},
                {"nominal": 0.6},
            ]
        },
        "changes[0].end: 1",
    ),
    ({"inputs": [{"nominal": 0.6}, {"nominal": 0.25}]}, "delay_schedule.inputs: nominal delays"),
]


@pytest.mark.parametrize(("mapping", "start"), BAD)
def test_a_bad_schedule_is_one_line_naming_the_key(mapping: dict[str, Any], start: str) -> None:
    with pytest.raises(ConfigError) as err:
        DelaySchedule.from_dict(mapping, 2, DT)
    assert start in str(err.value) and "\n" not in str(err.value), str(err.value)


def test_scenarios_refuse_what_the_schedule_does_not_handle() -> None:
    with pytest.raises(ConfigError, match="^predictor: 'varying_exact' needs delay_schedule"):
        Scenario(predictor="varying_exact")
    with pytest.raises(ConfigError, match=r"^delays: \[0.3, 0.6\] not accepted with"):
        Scenario(delays=(0.3, 0.6), delay_schedule=STEP, dt=DT)
    with pytest.raises(ConfigError, match="^delay_schedule: not accepted with trigger"):
        Scenario(trigger="timer", delay_schedule=STEP, dt=DT)
    assert Scenario(delay_schedule=STEP, dt=DT).delays == (0.25, 0.6)


def test_cli_simulate_with_a_schedule(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    good, bad, out = tmp_path / "good.yaml", tmp_path / "bad.yaml", tmp_path / "out.json"
    good.write_text(yaml.safe_dump(STEP))
    bad.write_text("inputs: [{nominal: 0.25}, {nominal: 0.6, changes: [{kind: step, at: 1}]}]\n")
    common = ["simulate", "--reference", "figure8", "--x0", "0,0,0.785", "--dt", "0.01"]
    common += ["--T", "2.5", "--predictor", "varying_exact", "--quiet", "--json", str(out)]
    assert main([*common, "--delay-schedule", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "delay_schedule.inputs[1].changes[0].to: missing" in err
    assert not out.exists()
    assert main([*common, "--delay-schedule", str(tmp_path / "none.yaml")]) == 2
    assert "delay_schedule: " in capsys.readouterr().err and not out.exists()
    assert main([*common, "--delay-schedule", str(good)]) == 0
    summary = json.loads(out.read_text())
    assert max(summary["max_prediction_error"]) <= 1e-12
    assert summary["dropped_commands"] == 15 and summary["scenario"]["delay_schedule"] == STEP
