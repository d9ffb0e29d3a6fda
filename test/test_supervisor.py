"""SupervisedPredictor (issue 6 item 3) with real predictors in a real closed loop.

The primary that goes wrong is the core's ``published`` predictor: its P_2 misses X(t + D_2) by
about 0.5 on the paper's scenario (SPEC §3), so its realised error is large. The training region
is taken from real closed loops of the training distribution ((1, 1, 1) +/- 0.2, SPEC §4).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from delay_comp_ros.core.delays import Delays
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.loop import DelayedPlant, PredictorFeedback
from delay_comp_ros.core.predictors import Predictor
from delay_comp_ros.core.registry import make_controller, make_predictor, make_system
from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import simulate
from delay_comp_ros.core.supervisor import (
    FALLBACK,
    PRIMARY,
    SupervisedPredictor,
    SupervisorConfig,
    SupervisorEvent,
)
from delay_comp_ros.core.training_region import TrainingRegion

SYSTEM = make_system("unicycle")
CONTROLLER = make_controller("pomet", SYSTEM)
DELAYS = Delays((0.25, 0.6), 1e-3)
D2 = DELAYS.steps[1]
INF = math.inf


def predictor(name: str) -> Predictor:
    return make_predictor(name, SYSTEM, CONTROLLER, DELAYS)


@pytest.fixture(scope="module")
def region() -> TrainingRegion:
    """States, predictions and commands of 3 closed loops from (1, 1, 1) +/- 0.2 (exact)."""
    rng = np.random.default_rng(0)
    states, commands = [], []
    for x0 in 1.0 + rng.uniform(-0.2, 0.2, (3, 3)):
        run = simulate(Scenario(T=6.0, x0=tuple(x0)))
        states += [run.x, run.P.reshape(-1, 3)]
        commands.append(run.u)
    x, u = np.concatenate(states), np.concatenate(commands)
    ranges = [
        {
            "state_min": x.min(0).tolist(),
            "state_max": x.max(0).tolist(),
            "field_min": u[:, i:].min(0).tolist() + [-1.0, -1.0],  # + time features
            "field_max": u[:, i:].max(0).tolist() + [1.0, 1.0],
        }
        for i in range(2)
    ]
    return TrainingRegion.from_ranges(ranges, 2)


@dataclass
class Run:
    """What a supervised closed loop did at every step."""

    u: list[np.ndarray] = field(default_factory=list)
    u_fallback: list[np.ndarray] = field(default_factory=list)
    u_primary: list[np.ndarray] = field(default_factory=list)
    active: list[str] = field(default_factory=list)
    events: list[SupervisorEvent] = field(default_factory=list)
    x: list[np.ndarray] = field(default_factory=list)


def run_loop(
    sp: SupervisedPredictor, x0: tuple[float, ...], n_steps: int, reset_at: tuple[int, ...] = ()
) -> Run:
    """Closed loop through PredictorFeedback; records both predictors' commands on the same
    history at every step, beside what the supervised predictor returned."""
    fb = PredictorFeedback(SYSTEM, CONTROLLER, DELAYS, sp)
    plant = DelayedPlant(SYSTEM, DELAYS, x0)
    run = Run()
    for k in range(n_steps):
        if k in reset_at:
            sp.reset()
        x = plant.x.copy()
        run.u_fallback.append(sp.fallback.control(x, k, fb.history)[0])
        run.u_primary.append(sp.primary.control(x, k, fb.history)[0])
        u, _ = fb.step(x, k)
        run.u.append(u.copy())
        run.active.append(sp.active)
        run.events += sp.pop_events()
        run.x.append(x)
        plant.step(u)
    run.x.append(plant.x.copy())
    return run


def test_error_bound_switch_within_the_step_and_exact_commands_after() -> None:
    sp = SupervisedPredictor(
        predictor("published"), predictor("exact"), SupervisorConfig(0.05, 50, quiet_period=0)
    )
    run = run_loop(sp, (1.0, 1.0, 1.0), 3000)
    assert [(e.step, e.to, e.reason) for e in run.events] == [(D2, FALLBACK, "error_bound")]
    assert run.events[0].values["e_2_mean"] > 0.3  # the published P_2 defect (SPEC §3)
    # before the switch the published commands drive; from step d_2 on (the first step at which
    # e_2 can be measured) the exact predictor's do, including on that very step
    assert all(np.array_equal(u, p) for u, p in zip(run.u[:D2], run.u_primary[:D2], strict=True))
    assert not np.array_equal(run.u_primary[D2], run.u_fallback[D2])
    assert all(np.array_equal(u, f) for u, f in zip(run.u[D2:], run.u_fallback[D2:], strict=True))
    assert run.active[D2 - 1] == PRIMARY and set(run.active[D2:]) == {FALLBACK}
    norms = np.linalg.norm(np.array(run.x), axis=1)
    assert np.isfinite(norms).all() and norms[-1] < 0.35 * norms[0]
    # e_1 of the published predictor is exact (window 1 has no undecided input)
    assert sp.error_means(2999)[0] < 1e-9


def test_out_of_range_switch_at_first_step_and_back_after_quiet_period(
    region: TrainingRegion,
) -> None:
    cfg = SupervisorConfig(error_bound=INF, quiet_period=0.2, range_margin=0.1)
    sp = SupervisedPredictor(predictor("published"), predictor("exact"), cfg, region)
    run = run_loop(sp, (0.5, 1.5, -1.0), 4000)
    first, back = run.events[0], run.events[1]
    assert (first.step, first.to, first.reason) == (0, FALLBACK, "out_of_range")
    assert "y = 1.5" in first.detail and first.values == {"y": 1.5}
    assert np.array_equal(run.u[0], run.u_fallback[0])
    assert (back.to, back.reason) == (PRIMARY, "quiet_period")
    # commands equal the exact predictor's for the whole fallback stretch
    stretch = range(0, back.step)
    assert all(np.array_equal(run.u[k], run.u_fallback[k]) for k in stretch)
    assert all(
        np.array_equal(run.u[k], run.u_primary[k])
        for k in range(back.step, 4000)
        if run.active[k] == PRIMARY
    )
    # the quiet period is counted from the last violation: the primary was in range for 200 steps
    last_violation = max(k for k in stretch if _outside(sp, run, k))
    assert back.step - last_violation == 200
    norms = np.linalg.norm(np.array(run.x), axis=1)
    assert np.isfinite(norms).all() and norms[-1] < 0.2 * norms[0]


def _outside(sp: SupervisedPredictor, run: Run, k: int) -> bool:
    assert sp.region is not None
    return sp.region.states[0].first_outside(run.x[k]) is not None


def test_reset_switches_back_and_quiet_period_zero_never_does(region: TrainingRegion) -> None:
    cfg = SupervisorConfig(error_bound=INF, quiet_period=0.0)
    sp = SupervisedPredictor(predictor("published"), predictor("exact"), cfg, region)
    run = run_loop(sp, (0.5, 1.5, -1.0), 4000, reset_at=(1, 3500))
    summary = [(e.step, e.to, e.reason) for e in run.events]
    # a reset while the primary is still out of range hands control straight back (same step)
    assert summary == [
        (0, FALLBACK, "out_of_range"),
        (1, PRIMARY, "reset"),
        (1, FALLBACK, "out_of_range"),
        (3500, PRIMARY, "reset"),
    ]
    assert run.active[1] == FALLBACK and np.array_equal(run.u[1], run.u_fallback[1])
    assert set(run.active[1:3500]) == {FALLBACK}  # in range long before, but no quiet period
    assert set(run.active[3500:]) == {PRIMARY}
    assert all(np.array_equal(run.u[k], run.u_primary[k]) for k in range(3500, 4000))


def test_no_shadow_counts_quiet_period_from_the_switch() -> None:
    cfg = SupervisorConfig(0.05, 10, quiet_period=0.1, shadow=False)
    sp = SupervisedPredictor(predictor("published"), predictor("exact"), cfg)
    run = run_loop(sp, (1.0, 1.0, 1.0), 800)
    summary = [(e.step, e.to, e.reason) for e in run.events]
    assert summary[:2] == [(D2, FALLBACK, "error_bound"), (D2 + 100, PRIMARY, "quiet_period")]


def test_events_text_and_config_validation() -> None:
    event = SupervisorEvent(5, 0.005, FALLBACK, "nonfinite", "P_2 = [nan, 0, 0]", {"e_2": 1.0})
    assert event.text() == (
        "supervisor: step 5 (t=0.0050 s): switched to fallback (nonfinite: P_2 = [nan, 0, 0])"
        " [e_2=1]"
    )
    for kwargs, name in (
        ({"error_bound": -1.0}, "error_bound"),
        ({"error_bound": math.nan}, "error_bound"),
        ({"window": 0}, "window"),
        ({"quiet_period": math.inf}, "quiet_period"),
        ({"range_margin": -0.1}, "range_margin"),
    ):
        with pytest.raises(ConfigError, match=rf"^supervisor\.{name}: "):
            SupervisorConfig(**kwargs).validate()  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="training ranges of P_1"):
        TrainingRegion.from_ranges([{"state_min": [0.0]}, {}], 2)


# ---------------------------------------------------------------------------------------------
# a real (tiny) neural predictor, trained here with the package's dataset and training code


def train_tiny_fno(out: Path) -> list[Path]:
    """FNO checkpoints for P_1, P_2 trained on 4 closed loops of 1.5 s from (1, 1, 1) +/- 0.2."""
    from delay_comp_ros.core.neural import data_files
    from delay_comp_ros.core.neural import dataset as ds
    from delay_comp_ros.core.neural.checkpoint import save_checkpoint
    from delay_comp_ros.core.neural.train import TrainConfig, ranges, train

    cfg = ds.DatasetConfig(
        trajectories=4, T=1.5, sample_fraction=0.1, nx=17, seed=5, split=(0.5, 0.25, 0.25)
    )
    paths = []
    for path in data_files.save(ds.generate(cfg, progress=False), out / "data"):
        data = data_files.load(path)
        model, record = train(
            data,
            TrainConfig(kind="fno", epochs=2, lr=3e-3, threads=1, model={"width": 8, "layers": 2}),
            progress=False,
            log=lambda s: None,
        )
        dc, i = data.config, data.config["predictor_index"]
        meta = {
            "system": dc["system"], "controller": dc["controller"], "delays": list(dc["delays"]),
            "dt": dc["dt"], "predictor_index": i, "n_predictors": 2, "phi": float(data.phi[0]),
            "time_features": 2 if i == 2 else 0, "ranges": ranges(data), "training": record,
            "data": dc,
        }  # fmt: skip
        paths.append(save_checkpoint(out / f"fno_p{i}.pt", model, meta))
    return paths


_TINY: list[Path] = []


def tiny_fno(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """The tiny FNO of this test session (trained once, about 15 s with numba compiles)."""
    if not _TINY:
        _TINY.extend(train_tiny_fno(tmp_path_factory.mktemp("tiny_fno")))
    return list(_TINY)


@pytest.fixture(scope="module")
def fno_paths(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    return tiny_fno(tmp_path_factory)


def assert_commands_follow(run: Run) -> None:
    """At every step the command is the one of whoever is in charge after that step."""
    for k, active in enumerate(run.active):
        expected = run.u_fallback[k] if active == FALLBACK else run.u_primary[k]
        assert np.array_equal(run.u[k], expected), (k, active)


def neural(paths: list[Path]) -> Predictor:
    return make_predictor("fno", SYSTEM, CONTROLLER, DELAYS, model_paths=[str(p) for p in paths])


def test_neural_outside_training_range_switches_within_the_step(fno_paths: list[Path]) -> None:
    cfg = SupervisorConfig(error_bound=INF, quiet_period=0.0, range_margin=0.1)
    inside = SupervisedPredictor(neural(fno_paths), predictor("exact"), cfg)
    assert inside.region is not None  # from the checkpoints' training ranges
    run = run_loop(inside, (1.0, 1.0, 1.0), 30)
    assert run.events == [] and set(run.active) == {PRIMARY}  # in range: the model drives
    sp = SupervisedPredictor(neural(fno_paths), predictor("exact"), cfg)
    run = run_loop(sp, (3.0, -2.0, 0.5), 1500)  # far outside what it was trained on
    assert [(e.step, e.to, e.reason) for e in run.events] == [(0, FALLBACK, "out_of_range")]
    assert "P_1 input Q x = 3" in run.events[0].detail
    assert not np.allclose(run.u_primary[0], run.u_fallback[0])
    assert all(np.array_equal(u, f) for u, f in zip(run.u, run.u_fallback, strict=True))
    # from step 0 on this is the exact predictor's closed loop, which is stable
    exact = simulate(Scenario(T=1.5, x0=(3.0, -2.0, 0.5)))
    assert np.abs(np.array(run.x) - exact.x).max() <= 1e-12
    assert np.linalg.norm(run.x[-1]) < 0.95 * np.linalg.norm(run.x[0])


def test_neural_nonfinite_output_switches(fno_paths: list[Path], tmp_path: Path) -> None:
    import torch

    ckpt = torch.load(fno_paths[1], weights_only=True)
    key = next(k for k, v in ckpt["state_dict"].items() if v.is_floating_point() and v.numel() > 4)
    ckpt["state_dict"][key].view(-1)[0] = float("nan")  # a damaged weight the loader accepts
    damaged = tmp_path / "fno_p2.pt"
    torch.save(ckpt, damaged)
    cfg = SupervisorConfig(error_bound=INF, quiet_period=0.0)
    sp = SupervisedPredictor(neural([fno_paths[0], damaged]), predictor("exact"), cfg)
    run = run_loop(sp, (1.0, 1.0, 1.0), 50)
    assert [(e.step, e.to, e.reason) for e in run.events] == [(0, FALLBACK, "nonfinite")]
    assert run.events[0].detail.startswith("P_2 = [nan")
    assert all(np.array_equal(u, f) for u, f in zip(run.u, run.u_fallback, strict=True))


def test_neural_back_after_quiet_period(fno_paths: list[Path]) -> None:
    cfg = SupervisorConfig(error_bound=INF, quiet_period=0.1, range_margin=0.1)
    sp = SupervisedPredictor(neural(fno_paths), predictor("exact"), cfg)
    run = run_loop(sp, (1.0, 1.0, 1.15), 800)  # theta just above the training range
    first = run.events[0]
    assert (first.step, first.to, first.reason) == (0, FALLBACK, "out_of_range")
    assert "theta = 1.15" in first.detail
    backs = [e for e in run.events if e.to == PRIMARY]
    assert backs and all(e.reason == "quiet_period" for e in backs)
    # every return to the primary follows 100 steps (0.1 s) without a violation
    for back in backs:
        before = [e.step for e in run.events if e.to == FALLBACK and e.step < back.step]
        assert back.step - max(before) >= 100
    assert_commands_follow(run)
    assert np.isfinite(np.array(run.x)).all()


def test_off_the_grid_it_measures_as_the_loop_and_switches_on_a_wrong_model() -> None:
    """Dead times 0.137 / 0.514 s at dt 10 ms, a plant with lags and gains: the supervisor's
    realised errors of the exact predictor that knows the model are the loop's own (<= 1e-12);
    a primary without the model is caught by its error bound and the fallback drives."""
    from delay_comp_ros.core.actuators import ActuatorModel

    delays = Delays((0.137, 0.514), 0.01)
    model = ActuatorModel.from_dict({"inputs": [{"tau": 0.05, "gain": 0.8}, {"tau": 0.1}]}, 2)
    controller = make_controller("pomet", SYSTEM)

    def exact(actuators: ActuatorModel | None) -> Predictor:
        return make_predictor("exact", SYSTEM, controller, delays, actuators)

    config = SupervisorConfig(0.05, 20, quiet_period=0)
    for primary, switched in ((exact(model), False), (exact(None), True)):
        sp = SupervisedPredictor(primary, exact(model), config)
        fb = PredictorFeedback(SYSTEM, controller, delays, sp, actuators=model)
        plant = DelayedPlant(SYSTEM, delays, (1.0, 1.0, 1.0), actuators=model)
        measured = 0
        events = []
        for k in range(300):
            step = fb.step(plant.x.copy(), k)
            events += sp.pop_events()
            if not switched:  # the same predictions, measured by both: the same errors
                assert np.array_equal(np.isnan(sp.errors), np.isnan(step.errors)), k
                ok = np.isfinite(sp.errors)
                assert np.all(sp.errors[ok] <= 1e-12), (k, sp.errors)
                measured += int(ok.all())
            plant.step(step.u)
        if switched:
            assert [(e.to, e.reason) for e in events] == [(FALLBACK, "error_bound")], events
        else:
            assert events == [] and measured >= 300 - 52  # every step from d_2 on
