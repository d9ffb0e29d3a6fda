"""Delays, command history, delay line, plant steps and configuration errors."""

from __future__ import annotations

import numpy as np
import pytest

from delay_comp_ros.core.controllers import Pomet
from delay_comp_ros.core.delays import CommandHistory, Delays
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.loop import DelayedPlant, DelayLine
from delay_comp_ros.core.metrics import trajectory_l2, trajectory_l2_published
from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.systems import Chain3, FunctionSystem, System, Unicycle


def test_delays_are_integer_steps():
    delays = Delays((0.25, 0.6), 1e-3)
    assert delays.steps == (250, 600)
    assert delays.max_steps == 600


@pytest.mark.parametrize(
    ("seconds", "dt", "needle"),
    [
        ((0.6, 0.25), 1e-3, "sorted"),
        ((0.25, -1.0), 1e-3, "positive"),
        ((0.25, 0.6), 0.0, "dt"),
        ((0.25, 0.6), float("nan"), "dt"),
    ],
)
def test_bad_delays_are_config_errors(seconds, dt, needle):
    with pytest.raises(ConfigError, match=needle):
        Delays(seconds, dt)


def test_history_holds_missing_steps():
    delays = Delays((0.002, 0.003), 1e-3)
    hist = CommandHistory(delays, initial=[7.0, 8.0], capacity=2)
    hist.record(0, [1.0, 2.0])
    hist.record(3, [4.0, 5.0])  # steps 1, 2 missed: the plant held (1, 2)
    assert hist.window().tolist() == [[1.0, 2.0], [1.0, 2.0], [4.0, 5.0]]
    hist.record(4, [6.0, 6.0])
    assert hist.window(5).tolist() == [[1.0, 2.0], [4.0, 5.0], [6.0, 6.0]]
    with pytest.raises(ValueError):
        hist.record(2, [0.0, 0.0])


def test_delay_line_applies_each_input_after_its_own_delay():
    delays = Delays((0.002, 0.004), 1e-3)
    line = DelayLine(delays, initial_history=[-1.0, -2.0])
    applied = [line.push(k, np.array([k, 10.0 * k])).tolist() for k in range(6)]
    assert applied == [[-1, -2], [-1, -2], [0, -2], [1, -2], [2, 0], [3, 10]]


def test_unicycle_closed_form_matches_fine_rk4():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(50, 3))
    u = rng.normal(size=(50, 2)) * np.array([[5.0, 2.0]])
    u[:5, 0] = 0.0  # straight segments
    exact = Unicycle().step(x, u, 1e-3)
    fine = System.step(FunctionSystem(Unicycle().f, 3, 2, substeps=200), x, u, 1e-3)
    assert np.max(np.abs(exact - fine)) < 1e-13


def test_chain3_step_kernel_matches_numpy_step():
    rng = np.random.default_rng(2)
    x, u = rng.normal(size=3), rng.normal(size=3)
    out = np.empty(3)
    Chain3().step_kernel(x, u, 1e-3, out)
    assert np.max(np.abs(out - Chain3().step(x, u, 1e-3))) < 1e-15


def test_pomet_kernel_matches_numpy_controller():
    rng = np.random.default_rng(3)
    x, t = rng.normal(size=3), 0.37
    out = np.empty(2)
    Pomet().kappa_kernel(x, t, out)
    assert np.allclose(out, Pomet()(x, t), atol=1e-15, rtol=0)


def test_disturbance_is_seeded_and_bounded():
    delays = Delays((0.25, 0.6), 1e-3)
    a = DelayedPlant(Unicycle(), delays, [1, 1, 1], noise=0.2, seed=4)
    b = DelayedPlant(Unicycle(), delays, [1, 1, 1], noise=0.2, seed=4)
    still = DelayedPlant(Unicycle(), delays, [1, 1, 1])
    for _ in range(10):
        a.step(np.zeros(2))
        b.step(np.zeros(2))
        still.step(np.zeros(2))
    assert np.array_equal(a.x, b.x)
    assert np.array_equal(still.x, [1, 1, 1])
    assert 0 < np.max(np.abs(a.x - 1.0)) <= 10 * 0.2 * 1e-3


def test_l2_metrics():
    x = np.ones((10001, 3))
    assert trajectory_l2(x, 1e-3) == pytest.approx(np.sqrt(3 * 10.0))
    assert trajectory_l2_published(x) == pytest.approx(np.sqrt(3 * 10001 * 0.01))


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"system": "boat"}, "system"),
        ({"predictor": "magic"}, "predictor"),
        ({"x0": (1.0,)}, "x0"),
        ({"delays": (0.25,)}, "delays"),
        ({"T": -1.0}, "T"),
        ({"noise": -0.1}, "noise"),
    ],
)
def test_scenario_validation_names_the_parameter(kwargs, needle):
    with pytest.raises(ConfigError, match=needle):
        Scenario(**kwargs)


def test_scenario_from_dict_rejects_unknown_keys():
    with pytest.raises(ConfigError, match="unknown key"):
        Scenario.from_dict({"sytem": "unicycle"})
