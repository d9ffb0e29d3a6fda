"""Tracking a timed reference (Kanayama's law) through the delays: exactness and baselines."""

from __future__ import annotations

import numpy as np
import pytest

from delay_comp_ros.core import references as refs
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import build, simulate, simulate_delay_free

DT = 0.01  # 10 ms: the point is the law and the predictors, not dt
FIG8 = "figure8,1,0.5"  # size 1 m, mean speed 0.5 m/s
REF = refs.figure_eight(1.0, 0.5)
LAP = refs.lap_time(REF)
START = (0.0, 0.0, float(np.pi / 4))  # the reference's pose at t = 0


def tracking_error(result):
    r = REF.at(result.t)
    return np.hypot(result.x[:, 0] - r[:, 0], result.x[:, 1] - r[:, 1])


def rms_after_first_lap(result) -> float:
    err = tracking_error(result)
    return float(np.sqrt(np.mean(err[result.t >= LAP] ** 2)))


@pytest.fixture(scope="module")
def exact_run():
    scenario = Scenario(reference=FIG8, x0=START, T=round((LAP + 2.0) / DT) * DT, dt=DT)
    return scenario, simulate(scenario)


def test_figure_eight_equals_delay_free_loop_after_d_m(exact_run):
    """From D_2 on, the delayed loop under exact is the delay-free loop from X(D_2), 1e-9."""
    scenario, result = exact_run
    system, controller, delays, _ = build(scenario)
    d_m = delays.max_steps
    free = simulate_delay_free(
        system, controller, result.x[d_m], d_m * DT, DT, result.u.shape[0] - d_m
    )
    assert np.max(np.abs(free - result.x[d_m:])) <= 1e-9
    assert max(float(e.max()) for e in result.prediction_errors()) <= 1e-12


def test_rms_tracking_after_first_lap_exact_equalized_none(exact_run):
    _, exact = exact_run
    rms_exact = rms_after_first_lap(exact)
    assert rms_exact < 1e-3
    T = exact.t[-1]
    none = simulate(Scenario(predictor="none", reference=FIG8, x0=START, T=T, dt=DT))
    assert not np.all(np.isfinite(tracking_error(none))) or rms_after_first_lap(none) > 0.1
    eq = simulate(Scenario(predictor="equalized", reference=FIG8, x0=START, T=T, dt=DT))
    # noise-free, padding loses only the first D_2 - D_1 of steering: after a lap it is exact too
    assert abs(rms_after_first_lap(eq) - rms_exact) < 1e-6


def test_disturbed_tracking_exact_beats_equalized():
    """With a disturbance, padding the steering to D_2 reacts later than the cascade."""
    T = round((LAP + 2.0) / DT) * DT
    runs = {
        p: simulate(Scenario(predictor=p, reference=FIG8, x0=START, T=T, dt=DT, noise=1.0, seed=1))
        for p in ("exact", "equalized")
    }
    assert rms_after_first_lap(runs["exact"]) < rms_after_first_lap(runs["equalized"])


def test_figure_eight_feed_forward_matches_its_derivatives():
    t = np.linspace(0.5, 10.0, 400)
    r = REF.at(t)
    h = 1e-6
    a, b = REF.at(t - h), REF.at(t + h)
    vx, vy = (b[:, 0] - a[:, 0]) / (2 * h), (b[:, 1] - a[:, 1]) / (2 * h)
    assert np.allclose(np.hypot(vx, vy), r[:, 3], atol=1e-6)
    assert np.allclose(np.arctan2(vy, vx), r[:, 2], atol=1e-6)
    dth = np.angle(np.exp(1j * (b[:, 2] - a[:, 2])))
    assert np.allclose(dth / (2 * h), r[:, 4], atol=1e-4)
    assert np.isclose(np.mean(r[:, 3]), 0.5, rtol=0.2)


def test_sampled_path_interpolates_and_holds_its_ends():
    path = refs.sampled_path([1.0, 2.0, 4.0], [0.0, 1.0, 1.0], [0.0, 0.0, 2.0])
    r = path.at(np.array([0.0, 1.5, 3.0, 5.0]))
    assert np.allclose(r[1, :2], [0.5, 0.0]) and np.isclose(r[1, 3], 1.0) and r[1, 5] == 1.0
    assert np.allclose(r[2, :2], [1.0, 1.0]) and np.isclose(r[2, 3], 1.0)
    assert r[0, 5] == 0.0 and np.allclose(r[0, :2], [0.0, 0.0])
    assert r[3, 5] == 0.0 and np.allclose(r[3, :2], [1.0, 2.0])


def test_path_sampled_from_the_figure_eight_is_tracked():
    t = np.arange(0.0, 6.0, 0.05)
    r = REF.at(t)
    path = refs.sampled_path(t, r[:, 0], r[:, 1], r[:, 2])
    from delay_comp_ros.core.controllers import GuidedController
    from delay_comp_ros.core.delays import Delays
    from delay_comp_ros.core.simulate import simulate_batch
    from delay_comp_ros.core.systems import Unicycle

    c = GuidedController()
    c.set_reference(path)
    res = simulate_batch(Unicycle(), c, Delays((0.25, 0.6), DT), [START], 800)
    end = path.at(8.0)
    assert np.hypot(res.x[0, -1, 0] - end[0], res.x[0, -1, 1] - end[1]) < 0.02


@pytest.mark.parametrize(
    ("args", "reason"),
    [
        (([], [], []), "empty"),
        (([0.0, 2.0, 1.0], [0.0, 1.0, 2.0], [0.0, 0.0, 0.0]), "backwards"),
        (([0.0, np.nan], [0.0, 1.0], [0.0, 0.0]), "finite"),
    ],
)
def test_bad_paths_are_rejected_with_the_reason(args, reason):
    with pytest.raises(ConfigError, match=reason) as err:
        refs.sampled_path(*args)
    assert "\n" not in str(err.value)


def test_path_in_the_past_is_rejected():
    with pytest.raises(ConfigError, match="past"):
        refs.sampled_path([0.0, 1.0], [0.0, 1.0], [0.0, 0.0], now=5.0)


def test_reference_spec_parsing():
    assert refs.parse_reference("figure8").label.startswith("figure-eight a=1")
    assert refs.parse_reference("circle,2,0.4").data[2] == 2.0
    with pytest.raises(ConfigError, match="reference"):
        refs.parse_reference("spiral,1")
    with pytest.raises(ConfigError, match="one of goal and reference"):
        Scenario(goal=(1.0, 0.0, 0.0), reference="figure8")
