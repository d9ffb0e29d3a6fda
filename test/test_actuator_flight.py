"""The commands in flight through the actuator model: what the compiled step keeps of its last
call (``actuator_params.in_flight``) changes no bit of what it gives."""

from __future__ import annotations

import numpy as np

from delay_comp_ros.core.actuator_params import (
    actuate_one,
    actuator_params,
    flight_memo,
    in_flight,
)
from delay_comp_ros.core.actuators import ActuatorModel
from delay_comp_ros.core.delays import CommandHistory, Delays
from delay_comp_ros.core.predictors import ExactPredictor
from delay_comp_ros.core.registry import make_controller, make_system
from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import simulate

DT = 0.01
STEPS = np.array([3, 7])
#: input 0 through every stage; input 1 passes its command as it is (a signed zero shows)
MODEL = ActuatorModel.from_dict(
    {"inputs": [{"gain": 0.9, "tau": 0.05, "max_rate": 20.0, "max_value": 1.0}, {}]}, 2
)
ALL = {
    "inputs": [
        {"gain": 0.9, "tau": 0.05, "max_rate": 20.0, "max_value": 10.0},
        {"gain": 1.1, "tau": 0.1, "max_rate": 20.0, "max_value": 10.0},
    ]
}


def _bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a).view(np.int64)


def _applied(memo: np.ndarray, at: np.ndarray) -> list[np.ndarray]:
    return [memo[0, i, at[2 + i] : at[2 + i] + d].copy() for i, d in enumerate(STEPS)]


def _run(hist: np.ndarray, k: int, state: np.ndarray, kept: tuple) -> tuple[list, np.ndarray]:
    left = state.copy()
    in_flight(hist, STEPS, k, left, actuator_params(MODEL, DT), DT, *kept)
    return _applied(kept[0], kept[2]), left


def _track(commands: np.ndarray, k: int) -> np.ndarray:
    """The state at step k: input i's commands of steps -d_i .. k-1-d_i from rest (row s + 7 of
    ``commands`` is step s)."""
    state, prm = np.zeros((2, 2)), actuator_params(MODEL, DT)
    for s in range(k):
        for i, d in enumerate(STEPS):
            actuate_one(commands[s - d + 7, i], i, state, prm, DT, True)
    return state


def test_kept_or_fresh_the_commands_in_flight_are_the_same_bits() -> None:
    commands = np.random.default_rng(3).normal(scale=2.0, size=(60, 2))
    commands[17:20, 1] = 0.0  # steps 10 .. 12
    kept = flight_memo(2, int(STEPS[-1]))
    calls = [(10, None), (11, None), (11, None), (13, None), (14, "changed"), (15, "zero")]
    calls += [(16, "state"), (17, None), (18, None), (40, None), (41, None), (12, None)]
    compared = 0
    for k, change in calls:
        hist, state = commands[k : k + 7].copy(), _track(commands, k)  # steps k-7 .. k-1
        if change == "changed":
            hist[4, 0] += 1e-9
        if change == "zero":
            hist[-4, 1] = -0.0  # step 11's command of input 1, kept as +0.0
        if change == "state":
            state[1, 0] += 1e-12
        got, left = _run(hist, k, state, kept)
        want, want_left = _run(hist, k, state, flight_memo(2, int(STEPS[-1])))
        for g, w in zip(got, want, strict=True):
            np.testing.assert_array_equal(_bits(g), _bits(w))
        np.testing.assert_array_equal(_bits(left), _bits(want_left))
        compared += 1
    assert compared == len(calls) == 12
    assert _bits(np.array(-0.0)) != _bits(np.array(0.0))  # what the zero case tells apart


def test_a_kept_run_is_taken_and_a_changed_command_is_filtered_again() -> None:
    commands = np.random.default_rng(5).normal(size=(40, 2))
    prm = actuator_params(MODEL, DT)
    memo, seen, at = flight_memo(2, int(STEPS[-1]))
    in_flight(commands[10:17].copy(), STEPS, 10, _track(commands, 10), prm, DT, memo, seen, at)
    memo[0, 1, at[3] + 3] = 123.0  # input 1's 4th command of step 10 is its 3rd of step 11
    in_flight(commands[11:18].copy(), STEPS, 11, _track(commands, 11), prm, DT, memo, seen, at)
    assert memo[0, 1, at[3] + 2] == 123.0  # taken as kept, not filtered again
    other = commands[12:19].copy()
    other[0, 1] += 1.0  # input 1's first command in flight is not the kept one
    in_flight(other, STEPS, 12, _track(commands, 12), prm, DT, memo, seen, at)
    assert 123.0 not in memo[0, 1, at[3] : at[3] + 7]


def test_the_predictor_stepping_along_equals_one_built_at_each_step() -> None:
    scen = Scenario(dt=DT, T=2.0, actuators=ALL)
    run = simulate(scen)
    system = make_system("unicycle")
    controller = make_controller(None, system)
    delays = Delays((0.25, 0.6), DT)
    model = ActuatorModel.from_dict(ALL, 2)
    along = ExactPredictor(system, controller, delays, model)
    hist = CommandHistory(delays, keep=400)
    compared = 0
    for k in range(150):
        u, p = along.control(run.x[k], k, hist)
        once = ExactPredictor(system, controller, delays, model)
        u1, p1 = once.control(run.x[k], k, hist)
        np.testing.assert_array_equal(_bits(p.P), _bits(p1.P))
        np.testing.assert_array_equal(_bits(u), _bits(u1))
        hist.record(k, run.u[k])
        compared += 1
    assert compared == 150
