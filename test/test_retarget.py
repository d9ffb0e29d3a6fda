"""Predictor.retarget: a predictor moved to other delays predicts as one built at them."""

from __future__ import annotations

import numpy as np
import pytest

from delay_comp_ros.core.delays import CommandHistory, Delays
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.predictors import ExactPredictor
from delay_comp_ros.core.registry import make_controller, make_predictor, make_system
from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import simulate
from delay_comp_ros.core.systems import Unicycle

DT = 1e-3
BUILT, OTHER = (0.25, 0.6), (0.12, 0.31)
NAMES = ("exact", "published", "fixed_point", "none", "equalized", "exact_frame")


class NumpyUnicycle(Unicycle):
    """The unicycle without its numba kernel: the exact predictor's numpy cascade."""

    @property
    def step_kernel(self):
        return None


def _pair(name, first, then, system=None):
    """A predictor built at ``then`` and one built at ``first`` and retargeted to ``then``."""
    system = system or make_system("unicycle")
    controller = make_controller(None, system)
    fresh = make_predictor(name, system, controller, Delays(then, DT))
    moved = make_predictor(name, system, controller, Delays(first, DT))
    moved.retarget(Delays(then, DT))
    return fresh, moved


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize(("first", "then"), [(BUILT, OTHER), (OTHER, BUILT)])
def test_retargeted_loop_equals_the_loop_built_at_those_delays(name, first, then):
    fresh, moved = _pair(name, first, then)
    assert moved.delays == fresh.delays
    T = 0.04 if name.endswith("_frame") else 0.3  # the framed cascade runs in numpy: slow
    scen = Scenario(predictor=name, delays=then, T=T, initial_history=(0.3, -0.2))
    a, b = simulate(scen, predictor=fresh), simulate(scen, predictor=moved)
    for got, want in ((b.x, a.x), (b.u, a.u), (b.P, a.P)):
        np.testing.assert_allclose(got, want, rtol=0.0, atol=1e-12)


@pytest.mark.parametrize("numpy_path", [False, True])
@pytest.mark.parametrize("name", ["exact", "equalized", "fixed_point"])
def test_retarget_after_use_is_ready_for_the_next_call(name, numpy_path):
    """Used at its first delays, then retargeted: the next calls equal a fresh predictor's."""
    system = NumpyUnicycle() if numpy_path else None
    fresh, moved = _pair(name, BUILT, OTHER, system)
    if name == "exact":
        assert isinstance(moved, ExactPredictor) and moved.compiled is not numpy_path
    moved.retarget(Delays(BUILT, DT))
    rng = np.random.default_rng(4)
    used = CommandHistory(moved.delays, rng.uniform(-1, 1, (600, 2)))
    for k in range(3):
        u, _ = moved.control(np.array([1.0, 0.5, 0.2]), k, used)
        used.record(k, u)
    moved.retarget(Delays(OTHER, DT))
    hist = CommandHistory(fresh.delays, rng.uniform(-1, 1, (310, 2)))
    x = np.array([0.8, -0.4, 1.1])
    for k in range(5):
        w_f = fresh.predict(x, k, hist, windows=True).windows
        w_m = moved.predict(x, k, hist, windows=True).windows
        assert w_f is not None and w_m is not None
        for a, b in zip(w_m, w_f, strict=True):
            np.testing.assert_allclose(a, b, rtol=0.0, atol=1e-12)
        u_f, p_f = fresh.control(x, k, hist)  # (equalized: control records step k)
        u_m, p_m = moved.control(x, k, hist)
        np.testing.assert_allclose(p_m.P, p_f.P, rtol=0.0, atol=1e-12)
        np.testing.assert_allclose(u_m, u_f, rtol=0.0, atol=1e-12)
        hist.record(k, u_f)
        x = x + 0.01 * u_f.sum()


def test_retarget_refuses_another_number_of_inputs_or_dt():
    fresh, pred = _pair("exact", OTHER, BUILT)
    with pytest.raises(ConfigError, match="delays: .* not accepted; give 2 delays at"):
        pred.retarget(Delays((0.25,), DT))
    with pytest.raises(ConfigError, match="dt 0.001 s"):
        pred.retarget(Delays((0.25, 0.6), 5e-3))
    assert pred.delays == Delays(BUILT, DT)


def test_neural_retarget_inside_the_box_equals_built_there_and_refuses_outside():
    pytest.importorskip("torch")
    fresh, moved = _pair("fno_generic", BUILT, (0.15, 0.45))
    rng = np.random.default_rng(1)
    hist = CommandHistory(fresh.delays, rng.uniform(-1, 1, (450, 2)))
    x = np.array([1.0, 1.0, 1.0])
    for k in (0, 7):
        np.testing.assert_array_equal(moved.predict(x, k, hist).P, fresh.predict(x, k, hist).P)
    assert moved.phi == fresh.phi
    with pytest.raises(ConfigError, match="covers delays"):
        moved.retarget(Delays((0.5, 0.6), DT))
    assert moved.delays == fresh.delays  # refused: unchanged
    system = make_system("unicycle")
    trained = make_predictor("fno", system, make_controller(None, system), Delays(BUILT, DT))
    with pytest.raises(ConfigError, match="trained for delays"):
        trained.retarget(Delays(OTHER, DT))
    trained.retarget(Delays(OTHER, DT), allow_other_delays=True)
    assert trained.phi == pytest.approx([0.12, 0.19])


def test_supervised_retarget_moves_primary_and_fallback_and_restarts_its_errors():
    from delay_comp_ros.core.supervisor import SupervisedPredictor

    system = make_system("unicycle")
    controller = make_controller(None, system)

    def supervised(delays):
        d = Delays(delays, DT)
        return SupervisedPredictor(
            make_predictor("exact", system, controller, d),
            make_predictor("none", system, controller, d),
        )

    fresh, moved = supervised(OTHER), supervised(BUILT)
    scen = Scenario(delays=BUILT, T=0.7, initial_history=(0.3, -0.2))
    simulate(scen, predictor=moved)  # used at its first delays: errors measured there
    assert np.isfinite(moved.errors).all()
    moved.retarget(Delays(OTHER, DT))
    assert moved.primary.delays == moved.fallback.delays == fresh.delays
    assert np.isnan(moved.errors).all() and not moved.using_fallback
    scen = Scenario(delays=OTHER, T=0.5, initial_history=(0.3, -0.2))
    a, b = simulate(scen, predictor=fresh), simulate(scen, predictor=moved)
    for got, want in ((b.x, a.x), (b.u, a.u), (b.P, a.P)):
        np.testing.assert_allclose(got, want, rtol=0.0, atol=1e-12)
    assert not moved.using_fallback and np.abs(moved.errors).max() <= 1e-12
