"""The varying-delay study's goal run with the delays' step while the robot drives to the goal
(issue 24's goal line, harder than a step after the robot has arrived)."""

from __future__ import annotations

import pytest

from delay_comp_ros.core.references import tracking_summary
from delay_comp_ros.studies import varying

pytestmark = pytest.mark.slow


def test_the_goal_is_reached_with_the_step_while_it_drives() -> None:
    result, recorder, scen = varying.run_method(
        "step", "estimated", 0.01, 10.0, True, goal=True, at=varying.EARLY_STEP
    )
    schedule = scen.make_schedule()
    assert schedule is not None
    steps = round(varying.EARLY_STEP / 0.01)
    assert schedule.delays_at(steps - 1).tolist() == [0.25, 0.6]  # the step is at 1.5 s
    assert schedule.delays_at(steps + 1).tolist() == pytest.approx([0.35, 0.45])
    reference = scen.make_reference()
    assert reference is not None
    track = tracking_summary(reference, result.t, result.x)  # within 1 cm / 1 deg
    assert track["settled_s"] is not None, track
    assert track["settled_s"] > varying.EARLY_STEP  # it was still driving at the step
    assert recorder is not None
    estimate = recorder.estimate.delay  # type: ignore[union-attr]
    assert estimate.tolist() == pytest.approx([0.35, 0.45], abs=0.005)
