"""Goal law ``approach``: the planned path into a goal, held at its end; on the kinematic plant
and on the physics Husky with the model excite + identify produced."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from delay_comp_ros.core import references as refs
from delay_comp_ros.core.approach import MIN_DISTANCE, ApproachSettings, approach_path
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.robot_model import RobotModel
from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import simulate

DT = 0.01
#: the start and the goals of results/physics/approach (the four goals of results/physics)
START = (0.0, 0.0, 0.0)
GOALS = [(2.0, 1.0, 0.0), (1.0, -1.0, 1.57), (1.5, 0.5, -0.8), (-1.0, 1.0, 3.14)]
ROBOT_MODEL = Path(__file__).parents[1] / "results/physics/robot_model/husky_skid.yaml"


def errors(x: np.ndarray, goal: tuple[float, float, float]) -> tuple[float, float]:
    """Final position (m) and heading (deg) error."""
    head = (x[-1, 2] - goal[2] + np.pi) % (2 * np.pi) - np.pi
    return float(np.hypot(x[-1, 0] - goal[0], x[-1, 1] - goal[1])), float(np.degrees(abs(head)))


@pytest.mark.parametrize("goal", GOALS)
def test_the_path_runs_from_the_start_to_the_goal_from_rest_to_rest(goal: tuple) -> None:
    ref = approach_path(START, goal, 0.6)
    assert ref.kind == refs.KIND_APPROACH and ref.target is not None
    assert ref.target.data == pytest.approx(goal)
    t = np.linspace(0.0, ref.end_time + 1.0, 3001)
    r = ref.at(t)
    assert r[0, :3] == pytest.approx(START)  # held at the start before t0
    assert r[-1, :3] == pytest.approx((goal[0], goal[1], refs.wrap(goal[2])), abs=1e-12)
    assert np.all(r[:, 5] == 1.0)  # tracked throughout, at rest before and after
    assert np.abs(r[:, 3]).max() <= ApproachSettings().speed + 1e-9  # the cruise speed
    assert r[t < 0.6, 3].max() == 0.0 and r[t > ref.end_time, 3].max() == 0.0
    # from rest to rest on the acceleration: the speed near each end is small
    assert abs(r[np.searchsorted(t, 0.65), 3]) < 0.03  # 0.015 m/s, averaged over a segment
    assert abs(r[np.searchsorted(t, ref.end_time - 0.05), 3]) < 0.03
    # the last part is the straight run along the goal's heading
    last = r[(t > ref.end_time - 1.0) & (t < ref.end_time)]
    assert np.abs((last[:, 2] - goal[2] + np.pi) % (2 * np.pi) - np.pi).max() < 1e-9


@pytest.mark.parametrize("goal", GOALS)
def test_kinematic_goals_reached_along_the_approach_delayed_and_delay_free(goal: tuple) -> None:
    sc = Scenario(dt=DT, T=32.0, x0=START, goal=goal, goal_law="approach", delays=(0.25, 0.6))
    summary = refs.tracking_summary(sc.make_reference(), *_run(sc))
    assert summary["final_position_error"] < 2e-3, summary
    assert summary["final_heading_error_deg"] < 0.2, summary
    assert summary["settled_s"] is not None, summary


def _run(sc: Scenario) -> tuple[np.ndarray, np.ndarray]:
    res = simulate(sc)
    assert np.all(np.isfinite(res.u))
    return res.t, res.x


def test_a_goal_at_the_start_is_held_and_bad_settings_are_refused() -> None:
    near = (START[0] + 0.5 * MIN_DISTANCE, START[1], 1.0)
    assert approach_path(START, near, 0.0).kind == refs.KIND_GOAL  # nothing to drive: polar law
    with pytest.raises(ConfigError, match="approach: unknown 'sped'; accepted: speed"):
        ApproachSettings.from_dict({"sped": 1.0})
    with pytest.raises(ConfigError, match=r"approach speed: -1.0 not accepted; give \(0, 10\]"):
        ApproachSettings(speed=-1.0)
    with pytest.raises(ConfigError, match="approach: start"):
        approach_path((0.0, float("nan"), 0.0), (1.0, 1.0, 0.0), 0.0)
    with pytest.raises(ConfigError, match="approach: given with goal_law 'polar'"):
        Scenario(goal=(1.0, 1.0, 0.0), approach={"speed": 0.5})


def test_the_settings_shape_the_path() -> None:
    fast = ApproachSettings.from_dict({"speed": 0.6, "accel": 0.6, "lead": 0.5, "final_speed": 0})
    slow = approach_path(START, GOALS[0], 0.0)
    quick = approach_path(START, GOALS[0], 0.0, fast)
    assert quick.end_time < 0.6 * slow.end_time
    sc = Scenario(goal=GOALS[0], goal_law="approach", approach={"speed": 0.6, "final_speed": 0.3})
    assert sc.make_reference().end_time < slow.end_time  # type: ignore[union-attr]


@pytest.mark.slow
def test_physics_husky_goal_within_2_cm_and_2_deg_settled_with_the_identified_model() -> None:
    """Goal (2, 1, 0) from the origin on the physics Husky: the exact predictor with the robot
    model in results/physics/robot_model (excite + identify), and the delay-free loop."""
    pytest.importorskip("pybullet")
    from delay_comp_ros.physics.plant import PhysicsOptions
    from delay_comp_ros.studies import physics

    model = RobotModel.load(ROBOT_MODEL, 2)
    options = PhysicsOptions(drive="none", wheel_separation_multiplier=1.875)
    sc = Scenario(dt=DT, T=24.0, x0=START, goal=GOALS[0], goal_law="approach", delays=(0.25, 0.6))
    loops = [
        physics.closed_loop(replace(sc, predictor="exact"), "husky", options, None, model),
        physics.delay_free(sc, "husky", options),
    ]
    for loop in loops:
        summary = refs.tracking_summary(sc.make_reference(), loop.t, loop.x, 0.02, 2.0)  # type: ignore[arg-type]
        assert summary["final_position_error"] <= 0.02, (loop.row.predictor, summary)  # type: ignore[operator]
        assert summary["final_heading_error_deg"] <= 2.0, (loop.row.predictor, summary)  # type: ignore[operator]
        assert summary["settled_s"] is not None, (loop.row.predictor, summary)


def test_a_path_stamped_on_the_control_grid_is_predicted_exactly(tmp_path: Path) -> None:
    """Stamps at multiples of dt: the cascade's predicted times and the steps' own differ by
    round-off, and both must read the same segment of the path (its speed steps there)."""
    ref = approach_path(START, GOALS[1], 0.6)
    n = int(ref.data[0])
    poses = np.reshape(ref.data[1 : 1 + 4 * n], (4, n)).T  # t, x, y, theta: stamps every 50 ms
    csv = tmp_path / "path.csv"
    np.savetxt(csv, poses, delimiter=",", fmt="%.17g")
    for shift in (0.0, 0.003):  # on the grid, and off it
        shifted = poses.copy()
        shifted[:, 0] += shift
        np.savetxt(csv, shifted, delimiter=",", fmt="%.17g")
        res = simulate(Scenario(dt=DT, T=3.0, x0=START, reference=str(csv), delays=(0.25, 0.6)))
        assert max(float(e.max()) for e in res.prediction_errors()) <= 1e-12, shift
    approach = simulate(Scenario(dt=DT, T=3.0, x0=START, goal=GOALS[1], goal_law="approach"))
    assert max(float(e.max()) for e in approach.prediction_errors()) <= 1e-12
