"""The drift of an estimated delay (core/delay_drift.py), the estimate held on it
(core/delay_estimator.py) and the policy that follows it (core/retargeting.py)."""

from __future__ import annotations

import numpy as np
import pytest

from delay_comp_ros.core.delay_drift import DelayDrift
from delay_comp_ros.core.delay_estimator import (
    OK,
    DelayEstimate,
    DelayEstimator,
    EstimatorConfig,
    unicycle_inputs,
)
from delay_comp_ros.core.retargeting import RetargetConfig, RetargetPolicy
from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import simulate

DT = 0.01
YES, NO = np.array([True]), np.array([False])


def _feed(drift: DelayDrift, stamps: np.ndarray, delays: np.ndarray, first: int = 0) -> list[float]:
    """The slope after each fit of (stamp, delay)."""
    out = []
    for n, (s, d) in enumerate(zip(stamps, delays, strict=True)):
        out.append(float(drift.update(first + n, np.array([s]), np.array([d]), YES, NO)[0]))
    return out


def test_a_line_gives_its_slope_once_the_span_is_full():
    drift = DelayDrift(1, span=10, period=1, jump=0.02, max_drift=0.5)
    t = np.arange(20) * DT
    slopes = _feed(drift, t, 0.6 + 0.01 * t)
    assert slopes[:9] == [0.0] * 9
    assert slopes[9:] == pytest.approx([0.01] * 11, abs=1e-12)


def test_a_break_or_a_jump_starts_a_new_run():
    drift = DelayDrift(1, span=10, period=1, jump=0.02, max_drift=0.5)
    t = np.arange(30) * DT
    assert _feed(drift, t[:15], 0.6 + 0.01 * t[:15])[-1] == pytest.approx(0.01, abs=1e-12)
    assert drift.update(15, t[15:16], np.array([0.7]), YES, NO)[0] == 0.0  # a jump: a new run
    assert drift.update(16, t[16:17], np.array([0.7]), NO, YES)[0] == 0.0  # a broken fit
    assert _feed(drift, t[17:26], np.full(9, 0.7), first=17) == [0.0] * 9  # not a span yet
    assert _feed(drift, t[26:27], np.full(1, 0.7), first=26) == [0.0]  # a span: flat


def test_the_slope_is_clipped_and_refitted_every_period():
    drift = DelayDrift(1, span=4, period=3, jump=1.0, max_drift=0.5)
    t = np.arange(12) * DT
    slopes = _feed(drift, t, 0.1 + 0.8 * t)
    assert slopes[3] == 0.5  # fit 3: a span, clipped
    assert slopes[2] == 0.0 and slopes[4] == 0.5 and slopes[5] == 0.5


def _estimate(delay, good=True) -> DelayEstimate:
    m = len(delay)
    z = np.zeros(m)
    state = np.full(m, OK if good else 2, dtype=np.int64)
    return DelayEstimate(0, np.array(delay), z, z, z, np.ones(m, bool), state, z, z.astype(int),
                         np.zeros(m, bool))  # fmt: skip


def test_the_policy_follows_a_drift_by_any_move_then_lands_and_keeps_its_dead_band():
    policy = RetargetPolicy(RetargetConfig(min_change=0.001), DT, 1.0)
    current = (0.25, 0.6)
    none, drifting = np.zeros(2), np.array([0.0, 0.01])
    assert policy.decide(current, _estimate((0.25, 0.6004))) is None  # the dead band
    assert policy.decide(current, _estimate((0.25, 0.6004)), none) is None
    assert policy.decide(current, _estimate((0.25, 0.6004)), drifting) == (0.25, 0.6004)
    held = _estimate((0.25, 0.6008), good=False)  # held on its drift: followed too
    assert policy.decide((0.25, 0.6004), held, drifting) == (0.25, 0.6008)
    # the drift ends: for max_delay (1 s, 100 calls) a good estimate is landed on by any move
    assert policy.decide((0.25, 0.6008), _estimate((0.25, 0.6003)), none) == (0.25, 0.6003)
    for _ in range(100):
        policy.decide((0.25, 0.6003), _estimate((0.25, 0.6003)), none)
    assert policy.decide((0.25, 0.6003), _estimate((0.25, 0.6)), none) is None
    assert policy.retargets == 0  # the policy only decides; the predictor counts


def test_on_a_ramp_the_estimate_held_moves_along_its_drift():
    ramp = {
        "inputs": [
            {"nominal": 0.25},
            {"nominal": 0.6, "changes": [{"kind": "ramp", "start": 2.0, "end": 8.0, "to": 0.66}]},
        ]
    }
    scen = Scenario(reference="figure8", dt=DT, T=8.0, delay_schedule=ramp)
    schedule = scen.make_schedule()
    assert schedule is not None
    r = simulate(scen)
    est = DelayEstimator(DT, (0.25, 0.6))
    held, error, inside = [], [], []
    for k in range(1, r.u.shape[0] + 1):
        est.command(k - 1, r.u[k - 1])
        est.measure(k - 1, unicycle_inputs(r.x[k - 1], r.x[k], DT))
        e = est.update(k)
        if k * DT >= 4.0:
            held.append(e.state[1] != OK)
            error.append(abs(e.delay[1] - schedule.delay(1, k * DT)))
            inside.append(bool(e.lower[1] <= e.delay[1] <= e.upper[1]))
    assert all(inside)  # the interval moves with the fit's extrapolation
    held_error = np.array(error)[np.array(held)]
    assert held_error.size >= 20  # the speed's fit is not trusted on some steps
    assert held_error.max() < 1e-3 and max(error) < 1e-3
    assert est.drift[1] == pytest.approx(0.01, abs=1e-3)


def _turn_errors(tolerance: float) -> float:
    """The largest error of D_2's estimate after a ramp that turns at 5.5 s (+10 ms/s, then
    -10 ms/s), the estimator replayed on the closed loop's data."""
    turn = {
        "inputs": [
            {"nominal": 0.25},
            {
                "nominal": 0.6,
                "changes": [
                    {"kind": "ramp", "start": 2.0, "end": 5.5, "to": 0.635},
                    {"kind": "ramp", "start": 5.5, "end": 8.5, "to": 0.605},
                ],
            },
        ]
    }
    scen = Scenario(reference="figure8", dt=DT, T=8.0, delay_schedule=turn)
    schedule = scen.make_schedule()
    assert schedule is not None
    r = simulate(scen)
    est = DelayEstimator(DT, (0.25, 0.6), EstimatorConfig(drift_tolerance=tolerance))
    error = []
    for k in range(1, r.u.shape[0] + 1):
        est.command(k - 1, r.u[k - 1])
        est.measure(k - 1, unicycle_inputs(r.x[k - 1], r.x[k], DT))
        e = est.update(k)
        if k * DT >= 5.5:
            error.append(abs(e.delay[1] - schedule.delay(1, k * DT)))
    return max(error)


def test_a_held_estimate_leaves_a_drift_that_its_fit_leaves() -> None:
    # the turn shows while the speed's fit is not trusted: kept on the old drift, the held
    # estimate runs on the wrong way; back at the last good one once the fit leaves the drift
    assert _turn_errors(EstimatorConfig().drift_tolerance) < 0.0145
    assert _turn_errors(1.0) > 0.016  # never leaves the drift
