"""The actuator model: the filter, the plant behind it, the exact predictor that knows it."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from delay_comp_ros.cli import main
from delay_comp_ros.core.actuator_track import ActuatorTrack
from delay_comp_ros.core.actuators import Actuator, ActuatorModel
from delay_comp_ros.core.delays import CommandHistory, Delays
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.limiter import DriveLimits, SpeedLimiter
from delay_comp_ros.core.loop import DelayedPlant
from delay_comp_ros.core.predictors import ExactPredictor
from delay_comp_ros.core.registry import make_controller, make_system
from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import simulate

DT = 0.01
PAPER = (0.25, 0.6)
#: gain only, lag only, and lag + gain + rate limit + saturation
SETS = {
    "gain": {"inputs": [{"name": "omega", "gain": 0.8}, {"name": "v", "gain": 1.15}]},
    "lag": {"inputs": [{"tau": 0.05}, {"tau": 0.1}]},
    "all": {
        "inputs": [
            {"name": "omega", "gain": 0.9, "tau": 0.05, "max_rate": 6.0, "max_value": 2.0},
            {"name": "v", "gain": 1.1, "tau": 0.1, "max_rate": 1.5, "max_value": 0.8},
        ]
    },
}


# -- the filter on hand-computed cases ---------------------------------------------------------
def test_lag_step_response_is_one_minus_a_to_the_n() -> None:
    act = Actuator(tau=0.1)
    a = math.exp(-DT / 0.1)
    out, limited, lag = act.filter(np.ones(5), 0.0, 0.0, DT)
    np.testing.assert_allclose(out, [1.0 - a ** (n + 1) for n in range(5)], rtol=0, atol=1e-15)
    assert limited == 1.0 and lag == out[-1]


def test_gain_scales_the_lag_output_and_identity_passes_through() -> None:
    out, _, lag = Actuator(gain=0.5, tau=0.1).filter([2.0, 2.0], 0.0, 0.0, DT)
    a = math.exp(-DT / 0.1)
    np.testing.assert_allclose(out, [0.5 * 2 * (1 - a), 0.5 * 2 * (1 - a * a)], atol=1e-15)
    assert lag == pytest.approx(2 * (1 - a * a), abs=1e-15)
    w = np.array([0.3, -7.0, 1e3, 0.0])
    model = ActuatorModel.identity(2)
    assert not model.active and model.m == 2
    state = model.rest()
    np.testing.assert_array_equal(model.filter(np.column_stack([w, -w]), state, DT)[:, 1], -w)
    assert Actuator(gain=0.5).filter([4.0], 0.0, 0.0, DT)[0][0] == 2.0  # no lag: k w


def test_rate_limit_then_saturation_before_the_lag() -> None:
    act = Actuator(limiter=SpeedLimiter(max_velocity=0.05, max_acceleration=2.0))
    out, limited, _ = act.filter([1.0, 1.0, 1.0, -1.0], 0.0, 0.0, DT)
    np.testing.assert_allclose(out, [0.02, 0.04, 0.05, 0.03], rtol=0, atol=1e-15)
    assert limited == pytest.approx(0.03, abs=1e-15)
    lagged = Actuator(gain=2.0, tau=0.1, limiter=SpeedLimiter(max_acceleration=2.0))
    a = math.exp(-DT / 0.1)
    out, _, _ = lagged.filter([1.0, 1.0], 0.0, 0.0, DT)
    y1 = (1 - a) * 0.02
    np.testing.assert_allclose(out, [2 * y1, 2 * (a * y1 + (1 - a) * 0.04)], atol=1e-15)


def test_from_dict_builds_the_yaml_shape() -> None:
    model = ActuatorModel.from_dict(SETS["all"], 2)
    assert model.active and model.m == 2
    omega = model.inputs[0]
    assert (omega.gain, omega.tau) == (0.9, 0.05) and omega.limiter is not None
    assert omega.limiter.max_acceleration == 6.0 and omega.limiter.max_velocity == 2.0
    assert omega.limiter.min_velocity == -2.0
    assert not ActuatorModel.from_dict({"inputs": [{}, {"gain": 1}]}, 2).active


def test_the_track_equals_the_filter_of_the_whole_history_with_gaps() -> None:
    model = ActuatorModel.from_dict(SETS["all"], 2)
    delays = Delays(PAPER, DT)
    rng = np.random.default_rng(3)
    commands = rng.uniform(-3, 3, (200, 2))
    initial = rng.uniform(-1, 1, (60, 2))
    hist = CommandHistory(delays, initial)
    track = ActuatorTrack(model, delays)
    every = np.vstack([initial, commands])  # command steps -60 .. 199
    calls = [0, 1, 2, 5, 6, 30, 31, 89, 150, 151]
    for k in range(200):
        if k in calls:
            got = track.at(k, hist)
            want = model.rest()
            for i, d in enumerate(delays.steps):  # steps -d_i .. k-1-d_i through input i
                seq = every[60 - d : 60 + k - d, i]
                _, want[0, i], want[1, i] = model.inputs[i].filter(seq, 0.0, 0.0, DT)
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-15)
        hist.record(k, commands[k])


# -- the plant behind it -----------------------------------------------------------------------
def test_the_kinematic_plant_applies_the_filtered_delayed_commands() -> None:
    scen = Scenario(dt=DT, T=2.0, actuators=SETS["all"], initial_history=(0.3, -0.2))
    run = simulate(scen)
    delays, model = run.delays, ActuatorModel.from_dict(SETS["all"], 2)
    queued = np.empty_like(run.u)
    for i, d in enumerate(delays.steps):
        queued[:d, i] = scen.initial_history[i] if scen.initial_history else 0.0
        queued[d:, i] = run.u[:-d, i]
    np.testing.assert_array_equal(run.applied, model.filter(queued, model.rest(), DT))
    limiter = model.inputs[1].limiter
    assert limiter is not None
    unlimited = ActuatorModel((model.inputs[0], Actuator(gain=1.1, tau=0.1)))
    assert np.abs(unlimited.filter(queued, unlimited.rest(), DT) - run.applied).max() > 1e-3


def test_limits_only_is_the_drive_limits_arithmetic() -> None:
    """DelayedPlant(limits=): the model with only rate limit and saturation, as DriveLimits."""
    system, delays = make_system("unicycle"), Delays(PAPER, DT)
    limits = DriveLimits(SpeedLimiter(max_velocity=0.5, max_acceleration=3.0), None)
    plain = DelayedPlant(system, delays, (1.0, 1.0, 1.0))
    limited = DelayedPlant(system, delays, (1.0, 1.0, 1.0), limits=limits)
    model = ActuatorModel.from_limiters((limits.angular, None))
    modelled = DelayedPlant(system, delays, (1.0, 1.0, 1.0), actuators=model)
    want = np.zeros(2)
    rng = np.random.default_rng(0)
    for _ in range(100):
        u = rng.uniform(-2, 2, 2)
        for plant in (plain, limited, modelled):
            plant.step(u)
        want = limits.limit(plain.applied, want, DT)  # the drive limits against the last applied
        np.testing.assert_array_equal(limited.applied, want)
        np.testing.assert_array_equal(modelled.applied, want)
        np.testing.assert_array_equal(modelled.x, limited.x)


def test_drive_limits_beside_a_model_are_refused() -> None:
    system, delays = make_system("unicycle"), Delays(PAPER, DT)
    limits = DriveLimits(SpeedLimiter(max_velocity=0.5), None)
    model = ActuatorModel((Actuator(gain=0.5), Actuator()))
    with pytest.raises(ConfigError, match="^limits: drive limits not accepted beside"):
        DelayedPlant(system, delays, (1.0, 1.0, 1.0), limits=limits, actuators=model)


def test_no_model_is_bit_identical() -> None:
    base = simulate(Scenario(dt=DT, T=1.0))
    for actuators in (None, {"inputs": [{}, {"gain": 1.0, "tau": 0.0}]}):
        run = simulate(Scenario(dt=DT, T=1.0, actuators=actuators))
        for got, want in ((run.x, base.x), (run.u, base.u), (run.P, base.P)):
            np.testing.assert_array_equal(got, want)
    system = make_system("unicycle")
    pred = ExactPredictor(
        system, make_controller(None, system), Delays(PAPER, DT), ActuatorModel.identity(2)
    )
    assert pred.actuators is None and pred.compiled


# -- exactness ---------------------------------------------------------------------------------
def _max_error(run) -> float:
    return max(float(e.max()) for e in run.prediction_errors())


@pytest.mark.parametrize("name", sorted(SETS))
def test_the_exact_predictor_that_knows_the_model_is_exact(name: str) -> None:
    scen = Scenario(dt=DT, T=3.0, delays=PAPER, actuators=SETS[name])
    aware = simulate(scen)
    assert "controlled" not in aware.extra and _max_error(aware) <= 1e-12  # the odom loop
    assert np.nanmax(aware.extra["realised"]) <= 1e-12  # as the loop measured them online
    system = make_system("unicycle")
    unaware = ExactPredictor(system, make_controller(None, system), Delays(PAPER, DT))
    blind = simulate(scen, predictor=unaware)
    assert _max_error(blind) > 1e-4
    timed = simulate(Scenario(dt=DT, T=1.0, actuators=SETS[name], trigger="timer"))
    assert max(timed.extra["max_realised_error"]) <= 1e-12


def test_reset_and_retarget_restart_the_actuator_state() -> None:
    system = make_system("unicycle")
    controller = make_controller(None, system)
    model = ActuatorModel.from_dict(SETS["all"], 2)
    other = (0.12, 0.31)
    scen = Scenario(dt=DT, T=1.0, delays=other, actuators=SETS["all"])
    fresh = simulate(scen, predictor=ExactPredictor(system, controller, Delays(other, DT), model))
    moved = ExactPredictor(system, controller, Delays(PAPER, DT), model)
    simulate(Scenario(dt=DT, T=0.5, actuators=SETS["all"]), predictor=moved)
    moved.retarget(Delays(other, DT))
    again = simulate(scen, predictor=moved)
    np.testing.assert_array_equal(again.P, fresh.P)
    assert _max_error(again) <= 1e-12


# -- bad input ---------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("mapping", "needle"),
    [
        ({"inputs": [{}, {}], "lag": 1}, r"^actuators: unknown key\(s\) \['lag'\]"),
        ({"inputs": [{"taus": 0.1}, {}]}, r"^actuators.inputs\[0\]: unknown key\(s\) \['taus'\]"),
        ({"inputs": [{}, {"tau": -0.1}]}, r"^actuators.inputs\[1\].tau: -0.1 not accepted; give"),
        ({"inputs": [{"max_rate": 0.0}, {}]}, r"^actuators.inputs\[0\].max_rate: 0.0 not acc"),
        ({"inputs": [{}, {"max_value": -2}]}, r"^actuators.inputs\[1\].max_value: -2.0 not acc"),
        ({"inputs": [{"gain": 0}, {}]}, r"^actuators.inputs\[0\].gain: 0.0 not accepted"),
        ({"inputs": [{"gain": "x"}, {}]}, r"^actuators.inputs\[0\].gain: 'x' not accepted"),
        ({"inputs": [{}, {}, {}]}, r"^actuators.inputs: 3 entries not accepted for a system wi"),
        ({"inputs": [{}, {"min_value": 1.0}]}, r"give max_value too"),
        ([1, 2], r"^actuators: \[1, 2\] not accepted; give a mapping"),
    ],
)
def test_bad_models_are_one_line_errors(mapping, needle) -> None:
    with pytest.raises(ConfigError, match=needle) as err:
        ActuatorModel.from_dict(mapping, 2)
    assert "\n" not in str(err.value)
    with pytest.raises(ConfigError, match=needle):
        Scenario(actuators=mapping)


def test_a_model_for_another_number_of_inputs_is_refused() -> None:
    system, delays = make_system("unicycle"), Delays(PAPER, DT)
    three = ActuatorModel((Actuator(gain=0.5), Actuator(), Actuator()))
    with pytest.raises(ConfigError, match="^actuators: a model of 3 inputs not accepted"):
        DelayedPlant(system, delays, (1.0, 1.0, 1.0), actuators=three)
    with pytest.raises(ConfigError, match="^actuators: a model of 3 inputs not accepted"):
        ExactPredictor(system, make_controller(None, system), delays, three)


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("inputs:\n  - {gain: 0.9, tau: -1}\n  - {}\n", "actuators.inputs[0].tau: -1.0"),
        ("inputs:\n  - {gain: 0.9, speed: 1}\n  - {}\n", "unknown key(s) ['speed']"),
        ("inputs: [{}, {}, {}]\n", "3 entries not accepted"),
        ("inputs: [{max_rate: 0}, {}]\n", "max_rate: 0.0 not accepted"),
        ("inputs: [{: 1\n", "not accepted ("),
        ("- 1\n", "not accepted; give a mapping"),
    ],
)
def test_bad_yaml_in_the_cli_is_one_line_exit_2(tmp_path, capsys, text, needle) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    assert main(["simulate", "--dt", "0.01", "--T", "0.05", "--actuators", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and needle in err and "Traceback" not in err


def test_the_cli_runs_a_model_and_refuses_a_missing_file(tmp_path) -> None:
    good = tmp_path / "act.yaml"
    good.write_text(
        "inputs:\n  - {name: omega, gain: 0.9, tau: 0.05, max_rate: 6.0, max_value: 2.0}\n"
        "  - {name: v, gain: 1.0, tau: 0.1}\n"
    )
    cmd = [sys.executable, "-m", "delay_comp_ros.cli", "simulate", "--dt", "0.01", "--T", "0.5"]
    summary = tmp_path / "run.json"
    out = subprocess.run(
        [*cmd, "--actuators", str(good), "--json", str(summary)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert out.returncode == 0, out.stderr
    assert max(json.loads(summary.read_text())["max_prediction_error"]) <= 1e-12
    out = subprocess.run(
        [*cmd, "--actuators", str(tmp_path / "no.yaml")],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert out.returncode == 2 and out.stderr.count("\n") == 1
    assert "Traceback" not in out.stderr and "actuators:" in out.stderr


@pytest.mark.parametrize("reference", [None, "figure8"])
def test_timer_trigger_carries_through_the_actuators(reference: str | None) -> None:
    """Odometry 50 Hz, 30 ms late, a step every dt: the carry to t_k passes the model too."""
    model = {
        "inputs": [
            {"gain": 0.9, "tau": 0.08, "max_rate": 3.0, "max_value": 1.2},
            {"gain": 1.1, "tau": 0.15, "max_rate": 1.0, "max_value": 1.0},
        ]
    }
    x0 = (0.0, 0.0, 0.785) if reference else None
    scenario = Scenario(
        dt=0.01,
        T=6.0,
        actuators=model,
        trigger="timer",
        odom_period=0.02,
        odom_latency=0.03,
        reference=reference,
        x0=x0,
    )
    summary = simulate(scenario).summary()
    assert max(summary["max_prediction_error"]) <= 1e-12, summary
    assert max(summary["max_realised_error"]) <= 1e-12, summary


def test_the_actuator_study_rows() -> None:
    from delay_comp_ros.studies import actuators as study

    scenario = Scenario(dt=0.01, T=6.0, reference="figure8", x0=(0.0, 0.0, 0.785))
    results = study.runs(scenario, study.MODELS["gain and lag"])
    rows = {r["row"]: r for r in study.figures(scenario, results)}
    assert set(rows) == {"exact, model known", "exact, model unknown", "none"}
    assert max(rows["exact, model known"]["max_e"]) <= 1e-12
    assert min(rows["exact, model unknown"]["max_e"]) > 1e-2
    known, unknown = (rows[f"exact, model {w}"]["rms_position_error"] for w in ("known", "unknown"))
    assert known < unknown
