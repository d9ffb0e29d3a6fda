"""Exactness of the predictor cascade (SPEC §3) on the unicycle (m = 2) and on Chain3 (m = 3)."""

from __future__ import annotations

import numpy as np
import pytest

from delay_comp_ros.core.delays import CommandHistory
from delay_comp_ros.core.registry import make_predictor
from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import build, simulate, simulate_batch, simulate_delay_free
from delay_comp_ros.core.systems import Unicycle

#: (system, x0, T): Chain3 over 3 s (its state is down to 6 % of |X_0| by then, 0.1 % at 7 s,
#: so the later steps add only near-zero states; its 10-substep cascade costs about 1.3 ms a step)
SYSTEMS = [("unicycle", (1.0, 1.0, 1.0), 10.0), ("chain3", None, 3.0)]


@pytest.fixture(scope="module", params=SYSTEMS, ids=[s for s, _, _ in SYSTEMS])
def exact_run(request):
    name, x0, horizon = request.param
    scenario = Scenario(system=name, x0=x0, T=horizon)
    return scenario, simulate(scenario)


def test_predictions_equal_the_future_state(exact_run):
    """max_k |P_i,k - X_{k+d_i}| <= 1e-12 for every predictor of the cascade."""
    scenario, result = exact_run
    errors = result.prediction_errors()
    assert len(errors) == result.delays.m
    for err in errors:
        assert err.size >= scenario.n_steps - result.delays.max_steps > 2000
        assert err.max() <= 1e-12


def test_delayed_loop_equals_delay_free_loop_after_d_m(exact_run):
    """From step d_m on, the delayed loop is the delay-free sampled loop started at X_{d_m}."""
    scenario, result = exact_run
    system, controller, delays, _ = build(scenario)
    d_m = delays.max_steps
    free = simulate_delay_free(
        system, controller, result.x[d_m], d_m * delays.dt, delays.dt, scenario.n_steps - d_m
    )
    assert np.max(np.abs(free - result.x[d_m:])) <= 1e-12
    assert np.linalg.norm(result.x[-1]) < 0.5 * np.linalg.norm(result.x[0])


def test_published_variant_misses_the_second_prediction():
    """The published code's zero-future-steering P_2 is off by a large margin (SPEC §3 defect)."""
    result = simulate(Scenario(predictor="published", T=3.0))
    e1, e2 = result.prediction_errors()
    assert e1.max() <= 1e-12
    assert e2.max() > 0.1


class NumpyUnicycle(Unicycle):
    """The unicycle without its numba kernel: exercises the generic numpy cascade."""

    @property
    def step_kernel(self):
        return None


def test_numpy_cascade_matches_compiled_cascade():
    scenario = Scenario(T=1.0, noise=0.2, seed=3)
    result = simulate(scenario)
    system, controller, delays, compiled = build(scenario)
    generic = make_predictor("exact", NumpyUnicycle(), controller, delays)
    assert compiled.compiled and not generic.compiled
    for k in (600, 700, 999):
        hist = CommandHistory(delays, result.u[k - delays.max_steps : k])
        hist.next_step = k
        p_fast = compiled.predict(result.x[k], k, hist, windows=True)
        p_slow = generic.predict(result.x[k], k, hist, windows=True)
        assert np.max(np.abs(p_fast.P - p_slow.P)) <= 1e-12
        for a, b in zip(p_fast.windows, p_slow.windows, strict=True):
            assert a.shape == b.shape
            assert np.max(np.abs(a - b)) <= 1e-12
        assert np.allclose(p_fast.windows[0][-1], p_fast.P[0])
        assert np.allclose(p_fast.windows[1][0], p_fast.P[0])


def test_batch_equals_single_runs_with_disturbance():
    scenario = Scenario(T=2.0, noise=0.2)
    system, controller, delays, _ = build(scenario)
    x0 = np.array([[1.0, 1.0, 1.0], [1.1, 0.9, 1.05]])
    batch = simulate_batch(
        system, controller, delays, x0, scenario.n_steps, noise=0.2, seeds=[5, 6]
    )
    for b, seed in enumerate((5, 6)):
        single = simulate(Scenario(T=2.0, noise=0.2, seed=seed, x0=tuple(x0[b])))
        assert np.max(np.abs(batch.x[b] - single.x)) <= 1e-12
        assert np.max(np.abs(batch.P[b] - single.P)) <= 1e-12
        assert np.array_equal(batch.applied[b], single.applied)


def test_fixed_point_tends_to_exact_as_dx_shrinks():
    scenario = Scenario(T=2.0)
    result = simulate(scenario)
    system, controller, delays, exact = build(scenario)
    k = 1200 if scenario.n_steps > 1200 else scenario.n_steps - 1
    hist = CommandHistory(delays, result.u[k - delays.max_steps : k])
    hist.next_step = k
    p_exact = exact.predict(result.x[k], k, hist).P
    errors = []
    for dx in (0.01, 0.005, 0.001, 0.0005):
        fp = make_predictor("fixed_point", system, controller, delays, dx=dx)
        prediction = fp.predict(result.x[k], k, hist)
        assert 2 <= prediction.iterations < 2 * fp.max_iter
        errors.append(np.max(np.abs(prediction.P - p_exact)))
    assert all(b < a for a, b in zip(errors, errors[1:], strict=False)), errors
    assert errors[-1] < 1e-6


def test_delay_mismatch_batch_equals_single_runs():
    """A plant whose true delays differ from the predictor's: batched and step-by-step agree."""
    from delay_comp_ros.core.delays import Delays

    scenario = Scenario(T=2.0)
    system, controller, delays, _ = build(scenario)
    for true in ((0.2, 0.7), (0.3, 0.5)):
        plant = Delays(true, 1e-3)
        batch = simulate_batch(
            system, controller, delays, [scenario.x0], scenario.n_steps, plant_delays=plant
        )
        single = simulate(scenario, plant_delays=plant)
        assert np.max(np.abs(batch.x[0] - single.x)) <= 1e-12
        assert max(e.max() for e in single.prediction_errors()) > 1e-3


def test_kernels_that_cannot_be_imported_by_name_still_compile():
    """A step kernel defined inside a function takes the in-memory (uncached) path."""
    import numba

    from delay_comp_ros.core import kernels
    from delay_comp_ros.core.systems import unicycle_step_kernel

    @numba.njit
    def local_step(x, u, dt, out):
        unicycle_step_kernel(x, u, dt, out)

    class LocalUnicycle(Unicycle):
        @property
        def step_kernel(self):
            return local_step

    assert kernels.importable_name(local_step) is None
    assert kernels.importable_name(unicycle_step_kernel) is not None
    scenario = Scenario(T=1.0)
    reference = simulate(scenario)
    _, controller, delays, _ = build(scenario)
    local = make_predictor("exact", LocalUnicycle(), controller, delays)
    assert local.compiled
    again = simulate(scenario, predictor=local)
    assert np.max(np.abs(again.x - reference.x)) <= 1e-15
