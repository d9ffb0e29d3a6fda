"""The online delay estimator (core/delay_estimator.py), live retargeting (core/retargeting.py)."""

from __future__ import annotations

import numpy as np
import pytest

from delay_comp_ros.core.delay_estimator import (
    OK,
    STANDING,
    DelayEstimate,
    DelayEstimator,
    EstimatorConfig,
    unicycle_inputs,
)
from delay_comp_ros.core.delays import Delays
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.loop import DelayedPlant
from delay_comp_ros.core.registry import make_system
from delay_comp_ros.core.retargeting import (
    EstimatingPredictor,
    RetargetConfig,
    RetargetPolicy,
    parse_options,
)
from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import build, simulate

DT = 0.01
PAPER_L2 = 2.046503
PAPER_L2_OFF = 2.0465034223029597  # the paper scenario without the estimator, as simulated


def _step(at: float) -> dict:
    return {
        "inputs": [
            {"nominal": 0.25, "changes": [{"kind": "step", "at": at, "to": 0.35}]},
            {"nominal": 0.6, "changes": [{"kind": "step", "at": at, "to": 0.45}]},
        ]
    }


RAMP = {
    "inputs": [
        {"nominal": 0.25},
        {"nominal": 0.6, "changes": [{"kind": "ramp", "start": 4.0, "end": 14.0, "to": 0.7}]},
    ]
}


def _replay(u: np.ndarray, x: np.ndarray, config: EstimatorConfig | None = None, twist=None):
    """The estimator fed a run's commands and states (or twists) step by step."""
    est = DelayEstimator(DT, (0.25, 0.6), config)
    out = []
    for k in range(1, u.shape[0] + 1):
        est.command(k - 1, u[k - 1])
        y = twist[k - 1] if twist is not None else unicycle_inputs(x[k - 1], x[k], DT)
        est.measure(k - 1, y)
        out.append(est.update(k))
    return out


def _figure8(T: float, **kw) -> Scenario:
    return Scenario(reference="figure8", dt=DT, T=T, **kw)


def test_constant_delays_are_found_to_the_microsecond_and_off_the_grid_too():
    for delays in ((0.25, 0.6), (0.2537, 0.6012)):
        r = simulate(_figure8(8.0, delays=delays))
        est = _replay(r.u, r.x)
        last = est[-1]
        states = np.array([e.state for e in est[-400:]])  # v varies slowly: ambiguous at times
        assert (states == OK).mean(axis=0).min() >= 0.8
        np.testing.assert_allclose(last.delay, delays, rtol=0, atol=2e-6)
        assert np.all(last.lower <= last.delay) and np.all(last.delay <= last.upper)
        assert np.all(last.upper - last.lower < EstimatorConfig().max_width)
        assert last.changes.tolist() == [0, 0]


def test_a_twist_sampled_at_the_step_end_resolves_the_grid_only():
    """The kinematic plant's twist (what acted on the step's last piece): floor(D / dt) dt."""
    system = make_system("unicycle")
    r = simulate(_figure8(8.0))
    for true, want in (((0.25, 0.6), (0.25, 0.6)), ((0.2537, 0.6012), (0.25, 0.6))):
        plant = DelayedPlant(system, Delays(true, DT), r.x[0])  # the commands replayed open loop
        twist = np.empty_like(r.u)
        for k, u in enumerate(r.u):
            plant.step(u)
            twist[k] = plant.twist
        last = _replay(r.u, r.x, twist=twist)[-1]
        np.testing.assert_allclose(last.delay, want, rtol=0, atol=1e-6)


def test_a_step_is_found_within_two_seconds_and_flagged_once():
    r = simulate(_figure8(10.0, delay_schedule=_step(4.0)))
    est = _replay(r.u, r.x)
    delay = np.array([e.delay for e in est])
    t = np.arange(1, len(est) + 1) * DT
    close = np.all(np.abs(delay - (0.35, 0.45)) <= 0.005, axis=1)
    first = t[np.argmax(close)]
    assert close[t >= first].all() and first - 4.0 <= 2.0
    np.testing.assert_allclose(delay[-1], (0.35, 0.45), rtol=0, atol=1e-5)
    before = delay[t < 4.0 + 0.25]
    np.testing.assert_allclose(before[-1], (0.25, 0.6), rtol=0, atol=1e-5)
    assert est[-1].changes.tolist() == [1, 1]
    assert sum(int(e.changed.sum()) for e in est) == 2


def test_a_ramp_is_followed_within_five_ms_and_its_end_within_a_second():
    scen = _figure8(18.0, delay_schedule=RAMP)
    schedule = scen.make_schedule()
    assert schedule is not None
    r = simulate(scen)
    est = _replay(r.u, r.x)
    t = np.arange(1, len(est) + 1) * DT
    d2 = np.array([e.delay[1] for e in est])
    truth = np.array([schedule.delay(1, s) for s in t])
    error = np.abs(d2 - truth)
    assert error[(t >= 7.0) & (t <= 14.0)].max() <= 0.005  # its drift extrapolated
    assert error[t > 14.0].max() <= 0.012  # ... for a while after the ramp has ended
    assert error[t >= 15.5].max() <= 0.005 and error[t >= 16.5].max() <= 1e-4


def test_a_standing_robot_keeps_the_last_good_estimate_and_says_so():
    r = simulate(_figure8(6.0))
    u = np.concatenate([r.u, np.zeros((200, 2))])  # it stops: every command zero
    x = np.concatenate([r.x, np.repeat(r.x[-1:], 200, axis=0)])
    est = _replay(u, x)
    moving, standing = est[r.u.shape[0] - 1], est[-1]
    assert moving.state.tolist() == [OK, OK]
    assert standing.state.tolist() == [STANDING, STANDING]
    assert not standing.excited.any()
    np.testing.assert_array_equal(standing.delay, moving.delay)
    assert "no excitation" in standing.reason(0) and "kept" in standing.reason(1)


def test_the_running_sums_equal_a_fit_on_the_window_alone():
    """Incremental (rows added and removed, sums refreshed) = a fresh estimator fed only the
    window and the commands it reads."""
    rng = np.random.default_rng(3)
    u = np.cumsum(rng.normal(scale=0.05, size=(3000, 2)), axis=0)
    y = np.empty_like(u)
    y[:, 0], y[:, 1] = np.roll(u[:, 0], 25), 0.3 * np.roll(u[:, 1], 61) + 0.7 * np.roll(u[:, 1], 60)
    long, short = DelayEstimator(DT, (0.25, 0.6)), DelayEstimator(DT, (0.25, 0.6))
    for j in range(3000):
        long.command(j, u[j])
        long.measure(j, y[j])
    start = 3000 - short.rows - short.lags - 1
    for j in range(start, 3000):
        short.command(j, u[j])
        if j > 3000 - short.rows - 1:
            short.measure(j, y[j])
    a, b = long.update(3000), short.update(3000)
    np.testing.assert_allclose(a.raw, b.raw, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.raw, (0.25, 0.603), rtol=0, atol=1e-9)


def _estimate(delay, good=True) -> DelayEstimate:
    m = len(delay)
    state = np.full(m, OK if good else STANDING, dtype=np.int64)
    z = np.zeros(m)
    return DelayEstimate(0, np.array(delay), z, z, z, np.ones(m, bool), state, z, z.astype(int),
                         np.zeros(m, bool))  # fmt: skip


def test_the_policy_has_a_dead_band_a_rate_and_refuses_disorder():
    policy = RetargetPolicy(RetargetConfig(min_change=0.002, max_rate=1.0), DT, 1.0)
    current = (0.25, 0.6)
    for wiggle in (0.0, 0.001, -0.0019, 0.0015):  # inside the dead band: nothing
        assert policy.decide(current, _estimate((0.25 + wiggle, 0.6 - wiggle))) is None
    assert policy.decide(current, _estimate((0.4, 0.6), good=False)) is None  # not good
    steps = 0
    while (target := policy.decide(current, _estimate((0.35, 0.45)))) is not None:
        assert max(abs(a - b) for a, b in zip(target, current, strict=True)) <= DT + 1e-12
        current, steps = target, steps + 1
    assert steps == 15 and current == pytest.approx((0.35, 0.45), abs=1e-12)
    assert policy.decide((0.25, 0.26), _estimate((0.3, 0.26))) == pytest.approx((0.26, 0.26))
    assert policy.decide((0.26, 0.26), _estimate((0.3, 0.26))) is None  # D_1 > D_2: refused
    assert policy.refused == 1


def test_the_loop_retargets_after_a_step_and_its_errors_come_back():
    scen = _figure8(10.0, delay_schedule=_step(4.0))
    _, _, _, fixed = build(scen)
    est = EstimatingPredictor(fixed)
    on, off = simulate(scen, predictor=est), simulate(scen)
    # at max_rate 10 s/s the delays in use move by at most 0.1 s a step: D_1's 0.1 s in one,
    # D_2's 0.15 s in two (its estimate settles 0.11 s later)
    assert est.policy.retargets == 3 and est.policy.refused == 0
    assert est.delays.seconds == pytest.approx((0.35, 0.45), abs=1e-9)
    e_on, e_off = on.prediction_errors(), off.prediction_errors()
    t = np.arange(e_on[1].size) * DT
    assert e_on[1][t >= 4.0 + 2.0].max() < 1e-3 < e_off[1][t >= 6.0].min()
    online = on.extra["realised"][int(7.0 / DT) :]
    assert np.nanmax(online) < 1e-9  # the loop's own errors, at the delays in use


def test_the_paper_scenario_is_not_disturbed():
    scen = Scenario(estimate_delays=True)
    _, _, _, predictor = build(scen)
    assert isinstance(predictor, EstimatingPredictor)
    l2 = simulate(scen, predictor=predictor).summary()["l2"]
    assert abs(l2 / PAPER_L2 - 1) < 1e-3
    assert predictor.policy.retargets == 0 and abs(l2 - PAPER_L2_OFF) <= 1e-12


@pytest.mark.parametrize(
    ("options", "needle"),
    [
        ({"window": -1}, "estimate_delays.window: -1 not accepted"),
        ({"min_change": 0}, "estimate_delays.min_change: 0 not accepted"),
        ({"windw": 1}, "unknown key(s) ['windw']"),
        ("yes", "estimate_delays: 'yes' not accepted"),
        ({"max_delay": 0.3}, "estimate_delays.max_delay: 0.3 s not accepted"),
    ],
)
def test_bad_settings_are_one_line(options, needle):
    with pytest.raises(ConfigError) as err:
        Scenario(estimate_delays=options)
        parse_options(options)
        build(Scenario(estimate_delays=options))
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_the_timer_trigger_is_refused():
    with pytest.raises(ConfigError, match="estimate_delays: not accepted with trigger 'timer'"):
        Scenario(estimate_delays=True, trigger="timer")


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--T", "-1"], "--T: -1.0 not accepted"),
        (["--schedules", "step,jump"], "--schedules: 'step,jump' not accepted"),
        (["--estimator", "window=-1"], "estimate_delays.window: -1.0 not accepted"),
        (["--estimator", "window"], "--estimator: 'window' not accepted"),
        (["--T", "10"], "T: 10.0 s not accepted; give a run past the change at 15.0 s"),
    ],
)
def test_the_study_refuses_bad_input_in_one_line_and_writes_nothing(tmp_path, capsys, args, needle):
    from delay_comp_ros.cli import main

    out = tmp_path / "out"
    assert main(["varying", "--out", str(out), "--no-paper", "--no-goal", *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err
    assert not out.exists()


def test_the_loop_tells_the_inner_predictor_its_command_limits():
    from delay_comp_ros.core.loop import PredictorFeedback
    from delay_comp_ros.core.safety import CommandLimits

    scen = _figure8(1.0)
    system, controller, delays, inner = build(scen)
    est = EstimatingPredictor(inner)
    limits = CommandLimits((2.0, 0.8), (5.0, 1.5))
    PredictorFeedback(system, controller, delays, est, limits=limits).step(np.zeros(3), 0)
    np.testing.assert_array_equal(inner.known_limits, [[2.0, 5.0], [0.8, 1.5]])
