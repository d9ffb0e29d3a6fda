"""The unicycle laws' gains within the robot's actuator limits (core/limit_aware.py)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from delay_comp_ros.core.actuators import ActuatorModel
from delay_comp_ros.core.controllers import DEFAULT_GAINS, GuidedController
from delay_comp_ros.core.limit_aware import DEMANDED_RATE, bandwidth, limit_aware_gains
from delay_comp_ros.core.references import tracking_summary
from delay_comp_ros.core.registry import make_predictor, make_system
from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import simulate
from delay_comp_ros.studies.actuators import MODELS

BINDING = MODELS["gain, lag and binding limits"]  # omega: 4 rad/s^2, 2 rad/s; v: 1 m/s^2, 1 m/s
FIGURE8 = Scenario(dt=0.01, T=30.0, reference="figure8", x0=(0.0, 0.0, 0.785))


def test_without_limits_the_gains_are_the_defaults() -> None:
    assert limit_aware_gains(None) == DEFAULT_GAINS
    lag_only = ActuatorModel.from_dict(MODELS["gain and lag"], 2)
    assert bandwidth(lag_only) == 1.0 and limit_aware_gains(lag_only) == DEFAULT_GAINS
    # a limit above what the laws ask changes nothing either
    loose = {"inputs": [{"max_rate": 20.0, "max_value": 5.0}, {"max_rate": 10.0, "max_value": 2.0}]}
    assert limit_aware_gains(ActuatorModel.from_dict(loose, 2)) == DEFAULT_GAINS


def test_binding_limits_scale_the_bandwidth_and_the_speed_limits() -> None:
    gains = limit_aware_gains(ActuatorModel.from_dict(BINDING, 2))
    c = min(math.sqrt(4.0 / DEMANDED_RATE[0]), math.sqrt(1.0 / DEMANDED_RATE[1]))
    assert math.isclose(c, math.sqrt(1.0 / 6.3))
    for key, power in (("kx", 1), ("ky", 2), ("ktheta", 1), ("gamma", 1), ("k", 1)):
        assert math.isclose(gains[key], DEFAULT_GAINS[key] * c**power), key
    assert gains["h"] == DEFAULT_GAINS["h"] and gains["e_min"] == DEFAULT_GAINS["e_min"]
    assert gains["w_max"] == 2.0 and gains["v_max"] == 1.0  # the saturation, below 3 rad/s


def _rms_after_lap(scenario: Scenario, controller: GuidedController) -> float:
    system = make_system("unicycle")
    known = scenario.make_actuators(system.m)
    predictor = make_predictor("exact", system, controller, scenario.make_delays(), known)
    result = simulate(scenario, predictor=predictor)
    reference = scenario.make_reference()
    assert reference is not None
    figures = tracking_summary(reference, result.t, result.x)
    assert np.all(np.isfinite(result.u))
    return float(figures["rms_position_error_after_first_lap"])  # type: ignore[arg-type]


def test_the_scenario_tracks_within_the_limits_where_the_defaults_do_not() -> None:
    acting = replace(FIGURE8, actuators=BINDING)
    aware = acting.make_controller()
    assert isinstance(aware, GuidedController) and aware.gains["w_max"] == 2.0
    default = GuidedController()
    default.set_reference(acting.make_reference())
    rms_aware, rms_default = _rms_after_lap(acting, aware), _rms_after_lap(acting, default)
    # measured: 0.056 m against 0.436 m (results/actuators)
    assert rms_aware < 0.1 < 0.3 < rms_default, (rms_aware, rms_default)
