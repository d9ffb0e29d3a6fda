"""Predictors in the measured state's frame (core/invariance.py): the group action and exactness."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from delay_comp_ros.core import references as refs
from delay_comp_ros.core.controllers import GuidedController
from delay_comp_ros.core.delays import CommandHistory, Delays
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.registry import make_controller, make_predictor
from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import simulate
from delay_comp_ros.core.systems import Chain3, Unicycle

DT = 0.01  # 10 ms: the point is the frame, not dt
DELAYS = (0.25, 0.6)


def test_se2_round_trip_and_identity():
    """from_frame(r, to_frame(r, x)) = x, to_frame(x, x) = 0, and the action is SE(2)'s."""
    rng = np.random.default_rng(0)
    system = Unicycle()
    r = rng.uniform(-3, 3, (50, 3))
    x = rng.uniform(-3, 3, (50, 7, 3))
    z = system.to_frame(r[:, None], x)
    assert np.max(np.abs(system.from_frame(r[:, None], z) - x)) <= 1e-12
    assert np.array_equal(system.to_frame(r, r), np.zeros_like(r))
    # distances and heading differences are invariant
    d_world = np.hypot(*(x[:, 1, :2] - x[:, 0, :2]).T)
    d_frame = np.hypot(*(z[:, 1, :2] - z[:, 0, :2]).T)
    assert np.max(np.abs(d_world - d_frame)) <= 1e-12
    # the plant commutes with the action: step in the frame, then back = step in the world
    u = rng.uniform(-1, 1, (50, 2))
    world = system.step(x[:, 0], u, 0.05)
    framed = system.from_frame(r, system.step(system.to_frame(r, x[:, 0]), u, 0.05))
    assert np.max(np.abs(world - framed)) <= 1e-12


def test_a_system_without_a_group_action_refuses_the_frame():
    system = Chain3()
    with pytest.raises(ConfigError, match="no group action"):
        make_predictor(
            "exact_frame", system, make_controller(None, system), Delays((0.1, 0.2, 0.3), DT)
        )


def _history(delays: Delays, rng: np.random.Generator, k: int) -> CommandHistory:
    hist = CommandHistory(delays)
    for j in range(k):
        hist.record(j, rng.uniform([-1.5, -0.2], [1.5, 1.0]))
    return hist


@pytest.mark.parametrize(
    "reference",
    [refs.figure_eight(1.0, 0.5), refs.goal(1.5, -0.5, 2.0), None],
    ids=["figure8", "goal", "pomet"],
)
def test_wrapped_exact_predicts_as_exact(reference):
    """exact_frame = exact to 1e-12 on random states and commands in flight, with any law."""
    rng = np.random.default_rng(1)
    system, delays = Unicycle(), Delays(DELAYS, DT)
    controller = GuidedController()
    controller.set_reference(reference)
    exact = make_predictor("exact", system, controller, delays)
    framed = make_predictor("exact_frame", system, controller, delays)
    assert framed.name == "exact_frame"
    k = delays.max_steps + 5
    for _ in range(5):
        hist, x = _history(delays, rng, k), rng.uniform(-2, 2, 3)
        ue, pe = exact.control(x, k, hist)
        uf, pf = framed.control(x, k, hist)
        assert np.max(np.abs(pf.P - pe.P)) <= 1e-12
        assert np.max(np.abs(uf - ue)) <= 1e-12
        we = exact.predict(x, k, hist, windows=True).windows
        wf = framed.predict(x, k, hist, windows=True).windows
        assert we is not None and wf is not None
        assert max(float(np.max(np.abs(a - b))) for a, b in zip(we, wf, strict=True)) <= 1e-12


def test_wrapped_exact_closed_loop_equals_exact():
    """A goal loop under exact_frame is the exact loop to 1e-12 (and predicts to round-off)."""
    kw = {"goal": (1.5, -0.5, 2.0), "x0": (0.3, 0.2, -1.0), "T": 1.0, "dt": DT}
    exact = simulate(Scenario(predictor="exact", **kw))
    framed = simulate(Scenario(predictor="exact_frame", **kw))
    assert np.max(np.abs(framed.x - exact.x)) <= 1e-12
    assert max(float(e.max()) for e in framed.prediction_errors()) <= 1e-12


def test_fno_in_the_frame_tracks_the_figure_eight_and_stays_in_its_ranges():
    """fno_frame (the FNO fine-tuned in the frame): on a 3 s figure-eight P_1 is accurate and the
    loop tracks; supervised, the range check (on the states in the frame) never fires."""
    from delay_comp_ros.core.simulate import build
    from delay_comp_ros.core.supervisor import SupervisedPredictor

    scenario = Scenario(
        predictor="fno_frame", reference="figure8,1,0.5", x0=(0.0, 0.0, np.pi / 4), T=3.0, dt=DT
    )
    result = simulate(scenario)
    errors = result.prediction_errors()
    r = refs.figure_eight(1.0, 0.5).at(result.t)
    tracking = np.hypot(result.x[:, 0] - r[:, 0], result.x[:, 1] - r[:, 1])
    assert float(errors[0].max()) < 0.01 and tracking[-1] < 0.01, (errors[0].max(), tracking[-1])
    system, controller, delays, primary = build(scenario)
    paths = [Path(p).name for p in primary.inner.paths]  # type: ignore[attr-defined]
    assert paths == ["fno_frame_p1.pt", "fno_frame_track_p2.pt"]  # a timed reference
    supervised = SupervisedPredictor(primary, make_predictor("exact", system, controller, delays))
    simulate(scenario, predictor=supervised)
    assert all(e.reason != "out_of_range" for e in supervised.events), [
        e.text() for e in supervised.events
    ]


def test_fno_frame_serves_goals_and_timed_references_with_their_own_p2() -> None:
    """The shipped fno_frame: P_2 for timed references reads the reference channels, the goals'
    does not; the model in charge follows the controller's reference from the next step (a goal
    given live), and the supervisor's region holds both models' training ranges."""
    from delay_comp_ros.core.invariance import FramePredictor
    from delay_comp_ros.core.simulate import build
    from delay_comp_ros.core.training_region import training_region

    scenario = Scenario(
        predictor="fno_frame", reference="figure8,1,0.5", x0=(0.0, 0.0, np.pi / 4), T=0.2, dt=DT
    )
    system, controller, delays, primary = build(scenario)
    assert isinstance(primary, FramePredictor) and primary.tracking()
    track, goal = primary.tracking_inner, primary.goal_inner
    assert track is not None and primary.inner is track
    assert track.checkpoints[1]["reference_features"] == 6  # type: ignore[attr-defined]
    assert "reference_features" not in goal.checkpoints[1]  # type: ignore[attr-defined]
    controller.set_reference(refs.goal(1.0, 0.5, 0.3))  # type: ignore[attr-defined]
    assert not primary.tracking() and primary.inner is goal
    x = np.array([0.2, -0.1, 0.4])
    history = CommandHistory(delays)
    u_goal, _ = primary.control(x, 0, history)
    u_inner, _ = goal.control(system.to_frame(x, x), 0, history)
    np.testing.assert_array_equal(u_goal, u_inner)
    region = training_region(primary)
    assert region is not None
    for i, ckpts in enumerate(zip(goal.checkpoints, track.checkpoints, strict=True)):  # type: ignore[attr-defined]
        for c in ckpts:
            lo, hi = np.asarray(c["ranges"]["state_min"]), np.asarray(c["ranges"]["state_max"])
            assert (region.states[i].lo <= lo).all() and (region.states[i].hi >= hi).all()
    paths = [str(p) for p in goal.paths]  # type: ignore[attr-defined]
    given = build(dataclasses.replace(scenario, options={"model_paths": paths}))[3]
    assert isinstance(given, FramePredictor) and given.tracking_inner is None
