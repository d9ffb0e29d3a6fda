"""Goal regulation (polar law, Pomet in the goal's frame) and the baselines none / equalized."""

from __future__ import annotations

import math

import numpy as np
import pytest

from delay_comp_ros.core import references as refs
from delay_comp_ros.core.controllers import DEFAULT_GAINS, GuidedController, Pomet
from delay_comp_ros.core.delays import Delays
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.loop import PredictorFeedback
from delay_comp_ros.core.registry import make_predictor
from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import simulate, simulate_batch
from delay_comp_ros.core.systems import Unicycle

DELAYS = (0.25, 0.6)
DT = 0.01  # 10 ms: the point is the law, not dt


def goal_errors(x: np.ndarray, g: tuple[float, float, float]) -> tuple[np.ndarray, np.ndarray]:
    """Position error (m) and heading error (deg) along a trajectory."""
    pos = np.hypot(x[:, 0] - g[0], x[:, 1] - g[1])
    head = np.degrees(np.abs((x[:, 2] - g[2] + np.pi) % (2 * np.pi) - np.pi))
    return pos, head


def test_ten_goals_reached_within_15_s_exact_paper_delays():
    """< 1 cm and < 1 degree at 15 s from 10 seeded start/goal pairs, exact predictor."""
    system, delays = Unicycle(), Delays(DELAYS, DT)
    for x0, g in refs.goal_pairs():
        controller = GuidedController()
        controller.set_reference(refs.goal(*g))
        res = simulate_batch(system, controller, delays, x0[None], round(15.0 / DT))
        pos, head = goal_errors(res.x[0], g)
        assert pos[-1] < 0.01 and head[-1] < 1.0, (x0, g, pos[-1], head[-1])
        assert np.all(np.isfinite(res.u))
        # speed limits respected by every command
        assert np.abs(res.u[0, :, 1]).max() <= DEFAULT_GAINS["v_max"] + 1e-12
        assert np.abs(res.u[0, :, 0]).max() <= DEFAULT_GAINS["w_max"] + 1e-12


def test_step_by_step_equals_batched_with_a_goal():
    """simulate (PredictorFeedback step by step) equals the compiled batch with a goal."""
    scenario = Scenario(goal=(1.5, -0.5, 2.0), x0=(0.0, 0.0, 0.0), T=2.0, dt=DT)
    res = simulate(scenario)
    controller = scenario.make_controller()
    batch = simulate_batch(Unicycle(), controller, Delays(DELAYS, DT), [0.0, 0.0, 0.0], 200)
    assert np.max(np.abs(batch.x[0] - res.x)) <= 1e-12
    errors = res.prediction_errors()
    assert max(float(e.max()) for e in errors) <= 1e-12


def test_pomet_in_the_goal_frame_is_pomet_at_the_origin_moved():
    """SE(2) invariance: the goal-frame Pomet loop is the origin loop, rotated and shifted."""
    g = (2.0, -1.0, 0.7)
    c, s = math.cos(g[2]), math.sin(g[2])
    xg0 = np.array([1.0, 1.0, 1.0])  # the paper's start, in the goal's frame
    x0 = np.array([g[0] + c * xg0[0] - s * xg0[1], g[1] + s * xg0[0] + c * xg0[1], xg0[2] + g[2]])
    system, delays = Unicycle(), Delays(DELAYS, DT)
    guided = GuidedController(goal_law="pomet")
    guided.set_reference(refs.goal(*g))
    moved = simulate_batch(system, guided, delays, x0[None], 300).x[0]
    origin = simulate_batch(system, Pomet(), delays, xg0[None], 300).x[0]
    dx, dy = moved[:, 0] - g[0], moved[:, 1] - g[1]
    back = np.column_stack([c * dx + s * dy, -s * dx + c * dy, moved[:, 2] - g[2]])
    assert np.max(np.abs(back - origin)) <= 1e-9


def test_without_a_goal_it_is_the_paper_controller_bit_for_bit():
    """GuidedController without a reference ('origin') gives Pomet's numbers exactly."""
    system, delays = Unicycle(), Delays(DELAYS, DT)
    a = simulate_batch(system, GuidedController(), delays, [1.0, 1.0, 1.0], 300)
    b = simulate_batch(system, Pomet(), delays, [1.0, 1.0, 1.0], 300)
    assert np.array_equal(a.x, b.x) and np.array_equal(a.u, b.u)
    hold = simulate_batch(system, GuidedController(without="hold"), delays, [1.0, 1.0, 1.0], 50)
    assert np.all(hold.u == 0.0)


def test_live_goal_change_takes_effect_at_the_next_step():
    system, delays = Unicycle(), Delays(DELAYS, DT)
    controller = GuidedController()
    controller.set_reference(refs.goal(1.0, 0.0, 0.0))
    fb = PredictorFeedback(
        system, controller, delays, make_predictor("exact", system, controller, delays)
    )
    x = np.array([0.0, 0.0, 0.0])
    for k in range(5):
        fb.step(x, k)
    controller.set_reference(refs.goal(-2.0, 1.0, 1.0))
    step = fb.step(x, 5)
    fresh = GuidedController()
    fresh.set_reference(refs.goal(-2.0, 1.0, 1.0))
    expected = fresh(step.prediction.P, 5 * DT + np.array(DELAYS)).diagonal()
    assert np.array_equal(step.u, expected)


def test_polar_law_is_safe_at_and_near_the_goal():
    controller = GuidedController()
    controller.set_reference(refs.goal(0.5, 0.5, 0.3))
    for x in ([0.5, 0.5, 0.3], [0.5 + 1e-12, 0.5, 0.3], [0.5, 0.5, -2.0], [0.5005, 0.5, 3.1]):
        u = controller(np.array(x), 0.0)
        assert np.all(np.isfinite(u))
        assert u[1] == 0.0  # within e_min: turn on the spot only
    assert controller(np.array([0.5, 0.5, 0.3]), 0.0)[0] == 0.0


@pytest.mark.parametrize(
    ("goal", "reason"),
    [((math.nan, 0.0, 0.0), "finite"), ((0.0, math.inf, 0.0), "finite")],
)
def test_non_finite_goal_is_rejected(goal, reason):
    with pytest.raises(ConfigError, match=reason):
        refs.goal(*goal)
    with pytest.raises(ConfigError, match="goal"):
        Scenario(goal=goal)


def test_goal_needs_the_unicycle():
    with pytest.raises(ConfigError, match="unicycle"):
        Scenario(system="chain3", goal=(1.0, 0.0, 0.0))


def test_none_baseline_is_the_uncompensated_law_and_diverges():
    """none: P_i = X, u = kappa(X_k, t_k); at the paper's delays it diverges (|X| > 1e6)."""
    res = simulate(Scenario(predictor="none", T=4.0, dt=DT))
    assert np.array_equal(res.P[:, 0], res.x[:-1]) and np.array_equal(res.P[:, 1], res.x[:-1])
    k = 17
    assert np.array_equal(res.u[k], Pomet()(res.x[k], k * DT))
    norms = np.linalg.norm(res.x, axis=1)
    assert norms.max() > 1e4


def test_equalized_baseline_pads_and_predicts_one_horizon_exactly():
    """equalized: input i sends the command computed d_m - d_i steps earlier; P_i exact."""
    scenario = Scenario(predictor="equalized", T=3.0, dt=DT)
    res = simulate(scenario)
    delays = scenario.make_delays()
    d1, d2 = delays.steps
    for err in res.prediction_errors():
        assert err.max() <= 1e-12
    # the command computed at k from P_2,k is kappa(P_2,k, t_k + D_2); omega is sent d2 - d1 later
    computed = Pomet()(res.P[:, 1], np.arange(res.u.shape[0]) * DT + DELAYS[1])
    assert np.array_equal(res.u[:, 1], computed[:, 1])
    assert np.array_equal(res.u[d2 - d1 :, 0], computed[: -(d2 - d1), 0])
    # it keeps state: a second run with the same predictor object (reset) is identical
    system, controller, _, predictor = __import__(
        "delay_comp_ros.core.simulate", fromlist=["build"]
    ).build(scenario)
    again = [simulate(scenario, predictor=predictor).x for _ in range(2)]
    assert np.array_equal(again[0], again[1]) and np.array_equal(again[0], res.x)
