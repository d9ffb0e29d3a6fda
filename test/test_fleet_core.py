"""The fleet's batched exact cascade: each robot's command is its own single step's."""

from __future__ import annotations

import numpy as np
import pytest

from delay_comp_ros.core import references as refs
from delay_comp_ros.core.delays import CommandHistory, Delays
from delay_comp_ros.core.fleet import FleetBatch, FleetMember, batchable, control_batch
from delay_comp_ros.core.loop import DelayedPlant, PredictorFeedback
from delay_comp_ros.core.predictors import ExactPredictor, PublishedPredictor
from delay_comp_ros.core.registry import make_controller, make_guided, make_predictor
from delay_comp_ros.core.safety import CommandLimits
from delay_comp_ros.core.systems import Unicycle

SYSTEM = Unicycle()
#: robots unlike each other: delays, dt, controller and reference, predictor variant
ROBOTS = [
    ((0.25, 0.6), 0.01, None, "exact"),
    ((0.05, 0.3), 0.01, refs.circle(1.0, 0.4), "exact"),
    ((0.1, 0.1), 0.002, refs.goal(0.5, -0.3, 1.0), "exact"),
    ((0.02, 0.5), 0.01, refs.figure_eight(1.2, 0.3), "published"),
    ((0.3, 0.32), 0.005, None, "exact"),
]


def member(
    delays: tuple[float, float], dt: float, ref: refs.Reference | None, name: str
) -> FleetMember:
    controller = make_guided("guided", SYSTEM, ref) if ref is not None else make_controller("pomet")
    inner = make_predictor(name, SYSTEM, controller, Delays(delays, dt))
    assert isinstance(inner, ExactPredictor) and batchable(inner)
    return FleetMember(inner)


def test_batch_equals_each_robots_own_control_step() -> None:
    rng = np.random.default_rng(3)
    members = [member(*robot) for robot in ROBOTS]
    inputs, histories = [], []
    for fleet_member in members:
        delays = fleet_member.delays
        history = CommandHistory(delays, rng.uniform(-1, 1, (delays.max_steps, 2)))
        k = int(rng.integers(0, 500))
        history.next_step = k  # its rows stand for steps k - d_m .. k - 1
        inputs.append((rng.uniform(-2, 2, 3), k, history.window(k).copy()))
        histories.append(history)
    u, p = np.empty((len(ROBOTS), 2)), np.empty((len(ROBOTS), 2, 3))
    for pair in {id(m.kernels) for m in members}:  # pomet's kernel, guided's kernel
        rows = [r for r, m in enumerate(members) if id(m.kernels) == pair]
        u[rows], p[rows] = control_batch([members[r] for r in rows], [inputs[r] for r in rows])
    assert len({id(m.kernels) for m in members}) == 2
    with pytest.raises(ValueError, match="one pair"):
        control_batch(members, inputs)
    for r, (fleet_member, (x, k, _), history) in enumerate(
        zip(members, inputs, histories, strict=True)
    ):
        u_one, prediction = fleet_member.inner.control(x, k, history)
        np.testing.assert_allclose(u[r], u_one, rtol=0, atol=1e-12)  # bit-identical here
        np.testing.assert_allclose(p[r], prediction.P, rtol=0, atol=1e-12)
    # the robots differ: no two commands alike
    assert len({tuple(np.round(row, 9)) for row in u}) == len(ROBOTS)


def closed_loops(
    batched: bool, limited: bool = False, steps: int = 150
) -> tuple[list[np.ndarray], list[int]]:
    """Every robot's commands over its closed loop; the fleet's through one batch a tick (with
    ``limited``, command limits the exact predictor predicts through: no batch)."""
    feedbacks, plants, members = [], [], []
    for r, (delays_s, dt, ref, name) in enumerate(ROBOTS):
        fleet_member = member(delays_s, dt, ref, name)
        delays = fleet_member.delays
        predictor = fleet_member if batched else fleet_member.inner
        limits = CommandLimits((2.0, 0.0), (0.0, 5.0)) if limited else None
        feedbacks.append(
            PredictorFeedback(SYSTEM, predictor.controller, delays, predictor, None, limits)
        )
        plants.append(
            DelayedPlant(SYSTEM, delays, (1.0 - 0.3 * r, 0.5, 0.2 * r), noise=0.1, seed=r)
        )
        members.append(fleet_member)
    commands: list[list[np.ndarray]] = [[] for _ in ROBOTS]
    batch = FleetBatch()
    for k in range(steps):
        if batched:
            for fb, plant, fleet_member in zip(feedbacks, plants, members, strict=True):
                added = batch.add(fleet_member, plant.x, k, fb.history)
                assert added is (k == 0 or not limited)  # step 0 tells it of the limits
            batch.run()
        for r, (fb, plant) in enumerate(zip(feedbacks, plants, strict=True)):
            step = fb.step(plant.x, k)
            commands[r].append(step.u.copy())
            plant.step(step.u)
    return [np.array(c) for c in commands], [m.taken for m in members]


@pytest.mark.parametrize("limited", [False, True])
def test_closed_loops_through_the_batch_equal_the_single_loops(limited: bool) -> None:
    single, _ = closed_loops(False, limited)
    fleet, taken = closed_loops(True, limited)
    # every step took the batch's command; with limits none (its own cascade)
    assert taken == [0 if limited else 150] * len(ROBOTS)
    for one, many in zip(single, fleet, strict=True):
        np.testing.assert_allclose(many, one, rtol=0, atol=1e-12)
    assert np.abs(single[0][:, 1]).max() > 0.1  # the loops move


def test_an_offer_for_other_inputs_is_not_taken() -> None:
    fleet_member = member(*ROBOTS[0])
    history = CommandHistory(fleet_member.delays)
    batch = FleetBatch()
    x = np.array([1.0, 1.0, 1.0])
    assert batch.add(fleet_member, x, 0, history) and batch.run() == 1
    u, _ = fleet_member.control(x + 1e-3, 0, history)  # another state: its own step
    u_own, _ = fleet_member.inner.control(x + 1e-3, 0, history)
    assert fleet_member.taken == 0
    np.testing.assert_array_equal(u, u_own)
    assert not batch.add(fleet_member, x, 5, history)  # a gap: the history ends at step 0


def test_not_batchable_off_the_grid_or_numpy() -> None:
    controller = make_controller("pomet")
    off_grid = make_predictor("exact", SYSTEM, controller, Delays((0.0125, 0.6), 0.01))
    assert not batchable(off_grid)
    assert batchable(PublishedPredictor(SYSTEM, controller, Delays((0.25, 0.6), 0.01)))
    assert not batchable(make_predictor("none", SYSTEM, controller, Delays((0.25, 0.6), 0.01)))


@pytest.mark.parametrize("count", [1, 3])
def test_one_robot_or_a_few_share_one_call(count: int) -> None:
    members = [member(*ROBOTS[0]) for _ in range(count)]
    assert len({id(m.kernels) for m in members}) == 1


def test_warmup_leaves_no_offer_and_the_robot_unchanged() -> None:
    fleet_member = member(*ROBOTS[1])
    fleet_member.warmup()
    assert fleet_member.offer is None and fleet_member.taken == 0
