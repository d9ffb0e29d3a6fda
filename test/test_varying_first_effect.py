"""The causal bound (core/varying_first_effect.py): each piece of the schedule known from the
first sample after its first effect."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from delay_comp_ros.core.delay_schedule import DelaySchedule
from delay_comp_ros.core.predictors import Predictor
from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import SimResult, build, simulate
from delay_comp_ros.core.varying_exact import VaryingExactPredictor
from delay_comp_ros.core.varying_first_effect import FirstEffectPredictor, Pieces

DT = 0.01
STEP = {
    "inputs": [
        {"nominal": 0.25, "changes": [{"kind": "step", "at": 1.5, "to": 0.35}]},
        {"nominal": 0.6, "changes": [{"kind": "step", "at": 1.5, "to": 0.45}]},
    ]
}
RAMP = {
    "inputs": [
        {"nominal": 0.25},
        {"nominal": 0.6, "changes": [{"kind": "ramp", "start": 10, "end": 30, "to": 0.8}]},
    ]
}


def test_a_rise_acts_where_the_old_delay_ends_a_drop_where_the_new_one_does() -> None:
    schedule = DelaySchedule.from_dict(STEP, 2, DT)
    rise, drop = (Pieces(schedule, i, 400, 1.0) for i in range(2))
    assert rise.starts == [0, 150] and drop.starts == [0, 150]
    assert rise.tau[1] == pytest.approx(1.5 + 0.25) and drop.tau[1] == pytest.approx(1.5 + 0.45)
    assert rise.reveal == [0, 176] and drop.reveal == [0, 196]  # the first t_k after tau
    assert rise.delay(0, 160) == 0.25 and rise.delay(1, 160) == pytest.approx(0.35)
    assert rise.delay(0, 140) == 0.25 and drop.delay(0, 160) == 0.6


def test_a_ramp_is_two_pieces_its_slope_kept_until_its_end_acts() -> None:
    schedule = DelaySchedule.from_dict(RAMP, 2, DT)
    flat, ramp = Pieces(schedule, 0, 4000, 1.0), Pieces(schedule, 1, 4000, 1.0)
    assert flat.starts == [0] and ramp.starts == [0, 1001, 3001]
    assert ramp.reveal == [0, 1062, 3082]
    assert ramp.slope[1] == pytest.approx(0.2 / 2000)
    assert ramp.delay(1, 3050) == pytest.approx(0.8 + 50 * 0.2 / 2000)  # continued past 30 s
    assert ramp.delay(2, 3050) == pytest.approx(0.8)
    assert ramp.delay(0, 2000) == pytest.approx(0.6)  # before 10.62 s: held


def _run(
    predictor: str, first_effect: bool = False, mapping: dict[str, Any] | None = None
) -> tuple[SimResult, Predictor]:
    scen = Scenario(
        reference="figure8", dt=DT, T=4.0, delay_schedule=mapping or STEP, predictor=predictor
    )
    _, _, _, pred = build(scen)
    if first_effect:
        assert isinstance(pred, VaryingExactPredictor)
        pred = FirstEffectPredictor(pred, 500, 1.0)
    return simulate(scen, predictor=pred), pred


def test_before_the_first_effect_it_is_the_fixed_predictor_after_it_the_oracle() -> None:
    bound, pred = _run("varying_exact", first_effect=True)
    fixed, _ = _run("exact")
    assert isinstance(pred, FirstEffectPredictor) and pred.reveal == [[176], [196]]
    np.testing.assert_allclose(bound.u[:176], fixed.u[:176], rtol=0, atol=1e-12)
    assert np.abs(bound.u[176:200] - fixed.u[176:200]).max() > 1e-3
    errors = bound.prediction_errors()
    assert max(float(e[196:].max()) for e in errors) < 1e-12  # known whole: exact
    assert float(errors[1][150:196].max()) > 0.05  # sent before the drop could be seen


def test_without_changes_it_is_the_oracle_float_for_float() -> None:
    constant = {"inputs": [{"nominal": 0.25}, {"nominal": 0.6}]}
    bound, _ = _run("varying_exact", first_effect=True, mapping=constant)
    oracle, _ = _run("varying_exact", mapping=constant)
    np.testing.assert_array_equal(bound.u, oracle.u)
