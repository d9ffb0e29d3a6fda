"""The estimating predictor's ``in_flight`` modes: each command in flight at the delays it was
sent under (``sent``) or at the current estimate on its drift (``current``), through the
oracle's arrivals (core/varying_sent.py, core/retargeting.py)."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from delay_comp_ros.core.delays import CommandHistory
from delay_comp_ros.core.drift_exact import line_arrivals, predict_on_line
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.retargeting import EstimatingPredictor, parse_options
from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import build, simulate
from delay_comp_ros.core.varying import commands_before
from delay_comp_ros.core.varying_exact import VaryingExactPredictor
from delay_comp_ros.core.varying_sent import SentDelays, SentSchedule

DT = 0.01
RAMP = {
    "inputs": [
        {"nominal": 0.25},
        {"nominal": 0.6, "changes": [{"kind": "ramp", "start": 2.0, "end": 8.0, "to": 0.66}]},
    ]
}


@functools.cache
def _ramp(mode: str, T: float = 8.0):
    scen = Scenario(
        reference="figure8", dt=DT, T=T, delay_schedule=RAMP, predictor="exact",
        estimate_delays={"in_flight": mode},
    )  # fmt: skip
    _, _, _, inner = build(scen)
    estimator, policy = parse_options(scen.estimate_delays)
    predictor = EstimatingPredictor(inner, estimator, policy)
    return simulate(scen, predictor=predictor), predictor


def test_the_true_delays_as_sent_give_the_oracle_on_a_ramp():
    scen = Scenario(
        reference="figure8", dt=DT, T=5.0, delay_schedule=RAMP, predictor="varying_exact"
    )
    result = simulate(scen)
    _, _, _, oracle = build(scen)
    truth = scen.make_schedule()
    assert isinstance(oracle, VaryingExactPredictor) and truth is not None
    length = oracle.length
    for k in (300, 450):
        history = CommandHistory(oracle.delays, keep=length + 5)
        for j in range(k - length - 3, k):
            history.record(j, result.u[j])
        first = k - length - 2
        sent = [tuple(truth.delays_at(q)) for q in range(first, k + 1)]
        known = SentSchedule(sent, first, truth.nominal, np.array([0.0, 0.01]), DT, 1.0)
        scheduled = VaryingExactPredictor(oracle.system, oracle.controller, oracle.delays, known)
        got = scheduled.predict(result.x[k], k, history).P
        np.testing.assert_allclose(got, result.P[k], rtol=0.0, atol=1e-12)
        assert known.delay(1, (k + 10) * DT) == pytest.approx(truth.delay(1, k * DT) + 0.001)


def test_sent_delays_hold_over_skipped_steps_and_keep_the_last():
    sent = SentDelays((0.25, 0.6), DT, 1.0, keep=4)
    sent.record(0, (0.25, 0.6))
    assert sent.constant_since(0) == 4
    sent.record(1, (0.25, 0.61))
    sent.record(4, (0.25, 0.62))
    known = sent.schedule(np.zeros(2))
    assert [known.delay(1, q * DT) for q in range(-1, 6)] == [
        0.6,
        0.6,
        0.61,
        0.61,
        0.61,
        0.62,
        0.62,
    ]
    assert sent.constant_since(4) == 0 and known.first == 1


@pytest.mark.parametrize("mode", ["sent", "current"])
def test_on_a_ramp_the_realised_e2_is_below_the_constant_delay_retargeting(mode):
    base, moved = _ramp("retarget")
    result, predictor = _ramp(mode)
    after = slice(round(2.0 / DT), None)  # from the ramp's start
    e2 = np.sqrt(np.mean(result.prediction_errors()[1][after] ** 2))
    e2_base = np.sqrt(np.mean(base.prediction_errors()[1][after] ** 2))
    assert predictor.policy.retargets > 20 and moved.policy.retargets > 20
    assert e2 < e2_base


def test_constant_delays_predict_as_the_inner_predictor():
    runs = {}
    for mode in ("retarget", "sent", "current"):
        scen = Scenario(T=1.0, estimate_delays={"in_flight": mode})
        runs[mode] = simulate(scen)
    for mode in ("sent", "current"):
        np.testing.assert_array_equal(runs[mode].u, runs["retarget"].u)
        np.testing.assert_array_equal(runs[mode].x, runs["retarget"].x)


def test_an_unknown_in_flight_is_one_line():
    with pytest.raises(ConfigError) as err:
        parse_options({"in_flight": "later"})
    message = str(err.value)
    assert "estimate_delays.in_flight: 'later' not accepted; give one of retarget, sent" in message
    assert "\n" not in message


@pytest.mark.parametrize("drift", [(0.0, 0.01), (-0.3, 0.2), (0.004, -0.45)])
def test_the_line_compiled_and_in_python_is_the_oracle_told_the_line(drift):
    scen = Scenario(reference="figure8", dt=DT, T=5.0)
    result = simulate(scen)
    _, _, _, inner = build(scen)
    predictor = EstimatingPredictor(inner)
    length, k = predictor.bound, 400
    history = CommandHistory(inner.delays, keep=length + 5)
    for j in range(k - length - 3, k):
        history.record(j, result.u[j])
    sent = SentDelays(inner.delays.seconds, DT, 1.0, length + 3)
    for q in range(k - length - 2, k + 1):
        sent.record(q, (0.2537, 0.6012))
    slope = np.array(drift)
    known = sent.schedule(slope, k - length - 1)
    oracle = VaryingExactPredictor(inner.system, inner.controller, inner.delays, known)
    want = oracle.predict(result.x[k], k, history).P
    line = line_arrivals(k, k - length, k + length, (0.2537, 0.6012), slope, DT, 1.0)
    window = commands_before(history, k, length)
    python = predict_on_line(inner.system, inner.controller, result.x[k], k, window, line, DT)
    assert predictor.line_kernel.usable(line)
    compiled = predictor.line_kernel.predict(result.x[k], k, window, line, DT)
    assert np.isfinite(want).all()
    np.testing.assert_array_equal(python, want)
    np.testing.assert_allclose(compiled, want, rtol=0.0, atol=1e-13)
    assert not predictor.line_kernel.usable(
        line_arrivals(k, k - length, k + length, (0.3, 0.6), np.array([-1.5, 0.0]), DT, 1.0)
    )  # a command would overtake another: the Python path
