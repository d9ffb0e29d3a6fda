"""A delay-generic neural predictor: datasets over a box of delays, checkpoints that store the
box, and every front end accepting any delays inside it and refusing the others in one line."""

from __future__ import annotations

import re
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from conftest import Child

from delay_comp_ros.core.delays import CommandHistory, Delays
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.neural import data_files
from delay_comp_ros.core.neural import dataset as ds
from delay_comp_ros.core.neural.delay_box import box_centre
from delay_comp_ros.core.neural.fit import fit
from delay_comp_ros.core.neural.models import build_model, fast_inference
from delay_comp_ros.core.neural.pairs import assemble
from delay_comp_ros.core.neural.train import TrainConfig
from delay_comp_ros.core.registry import make_controller, make_predictor, make_system
from delay_comp_ros.core.supervisor import SupervisedPredictor
from delay_comp_ros.core.training_region import TrainingRegion

BOX = ((0.1, 0.4), (0.3, 0.9))
DT = 0.01  # coarse steps keep the loops short; the point is the box, not dt
SYSTEM = make_system("unicycle")
CONTROLLER = make_controller("pomet", SYSTEM)


def box_config(**kw: object) -> ds.DatasetConfig:
    base: dict[str, object] = {
        "trajectories": 6,
        "T": 1.0,
        "dt": DT,
        "sample_fraction": 0.2,
        "nx": 17,
        "seed": 3,
        "split": (0.5, 0.25, 0.25),
        "input_resampling": "average",
        "delay_box": BOX,
        "delays": box_centre(BOX, DT),
    }
    base.update(kw)
    return ds.DatasetConfig(**base)  # type: ignore[arg-type]


_MODELS: list[Path] = []


@pytest.fixture(scope="module")
def generic(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """A tiny delay-generic FNO (P_1, P_2) trained for two epochs on a box dataset."""
    if not _MODELS:
        out = tmp_path_factory.mktemp("generic")
        files = data_files.save(ds.generate(box_config(), progress=False), out / "data")
        cfg = TrainConfig(
            epochs=2,
            lr=3e-3,
            threads=1,
            model={"width": 8, "layers": 2, "modes": 4, "head": "integral", "phi_scale": True},
        )
        for i, f in enumerate(files, start=1):
            _MODELS.append(fit([f], cfg, out / f"fno_generic_p{i}.pt", progress=False).path)
    return list(_MODELS)


def test_degenerate_box_is_the_fixed_delay_dataset() -> None:
    fixed = ds.generate(box_config(delay_box=(), delays=(0.25, 0.6), trajectories=3), False)
    boxed = ds.generate(
        box_config(delay_box=((0.25, 0.25), (0.6, 0.6)), delays=(0.25, 0.6), trajectories=3),
        False,
    )
    for a, b in zip(fixed, boxed, strict=True):
        for key in ("q", "fields", "phi", "t0", "target", "traj", "step", "split"):
            assert np.array_equal(a[key], b[key]), key
        assert np.allclose(b["delays"], [0.25, 0.6])


def test_box_dataset_draws_a_pair_per_trajectory() -> None:
    parts = ds.generate(box_config(), progress=False)
    p1, p2 = parts
    pairs = {tuple(d) for d in np.round(p1["delays"], 9)}
    assert len(pairs) == 6  # each trajectory its own pair
    for d1, d2 in pairs:
        assert 0.1 - 1e-9 <= d1 <= 0.4 + 1e-9 and 0.3 - 1e-9 <= d2 <= 0.9 + 1e-9 and d2 > d1
    assert np.allclose(p1["phi"], p1["delays"][:, 0])
    assert np.allclose(p2["phi"], p2["delays"][:, 1] - p2["delays"][:, 0])
    assert p1["fields"].shape[1:] == (17, 2) and p2["fields"].shape[1:] == (17, 3)
    assert np.isfinite(p1["target"]).all() and np.isfinite(p2["target"]).all()
    assert "delay_box" in data_files.COMPATIBLE_KEYS
    with pytest.raises(ConfigError, match="delay_box: .* not accepted; give 2 intervals"):
        box_config(delay_box=((0.4, 0.1), (0.3, 0.9))).validate()


def test_draw_box_puts_the_pairs_in_a_sub_box_and_keeps_the_models_box(tmp_path: Path) -> None:
    sub = ((0.1, 0.2), (0.45, 0.55))
    p1, p2 = ds.generate(box_config(draw_box=sub, trajectories=4), progress=False)
    for d1, d2 in np.round(p1["delays"], 9):
        assert 0.1 - 1e-9 <= d1 <= 0.2 + 1e-9 and 0.45 - 1e-9 <= d2 <= 0.55 + 1e-9
    files = data_files.save([p1, p2], tmp_path / "focus")
    whole = data_files.save(
        ds.generate(box_config(trajectories=2), progress=False), tmp_path / "whole"
    )
    focus, base = data_files.load(files[1]), data_files.load(whole[1])
    assert [list(b) for b in focus.config["delay_box"]] == [list(b) for b in BOX]
    # the same box: they train together
    both = data_files.concatenate([base, focus], ["whole", "focus"])
    assert len(both) == len(base) + len(focus)
    with pytest.raises(ConfigError, match=r"draw_box: .* not accepted with the delay box"):
        box_config(draw_box=((0.1, 0.5), (0.45, 0.55))).validate()
    with pytest.raises(ConfigError, match=r"draw_box: .* not accepted with no delay box"):
        box_config(draw_box=sub, delay_box=(), delays=(0.25, 0.6)).validate()


def test_phi_scaled_head_and_its_fast_path_agree() -> None:
    torch.manual_seed(0)
    model = build_model(
        "fno", {"n": 3, "c": 3, "nx": 17, "width": 8, "modes": 4, "head": "integral",
                "phi_scale": True},
    )  # fmt: skip
    model.set_normalisation({"phi_mean": torch.tensor([0.3]), "phi_std": torch.tensor([0.2])})
    model.eval()
    q, f = torch.randn(4, 3), torch.randn(4, 17, 3)
    phi = torch.tensor([0.05, 0.3, 0.6, 0.8])
    with torch.no_grad():
        full = model(q, f, phi)
    fast = fast_inference(model, 17)
    assert torch.allclose(fast(q, f, phi, endpoint=True), full[:, -1], atol=1e-5)
    assert torch.allclose(fast(q[2:3], f[2:3], phi[2:3], endpoint=True), full[2:3, -1], atol=1e-5)
    # the increment scales with phi: the same g over twice the window moves twice as far
    with torch.no_grad():
        double = model(q, f, 2 * phi) - q.unsqueeze(1)
    assert not torch.allclose(double, full - q.unsqueeze(1))


def test_generic_model_serves_any_pair_in_its_box(generic: list[Path]) -> None:
    paths = [str(p) for p in generic]
    ckpt = torch.load(generic[0], weights_only=True)
    assert ckpt["delay_box"] == [list(b) for b in BOX] and ckpt["phi_range"][0] < 0.4
    for pair in ((0.1, 0.3), (0.25, 0.6), (0.4, 0.9), (0.2, 0.75)):
        delays = Delays(pair, DT)
        pred = make_predictor("fno", SYSTEM, CONTROLLER, delays, model_paths=paths)
        hist = CommandHistory(delays, np.zeros(2))
        p = pred.predict(np.array([1.0, 1.0, 1.0]), 0, hist).P
        assert p.shape == (2, 3) and np.isfinite(p).all()
        assert pred.delay_box == [list(b) for b in BOX]  # type: ignore[attr-defined]
    for pair, why in (((0.05, 0.6), "0.05"), ((0.3, 0.95), "0.95"), ((0.35, 0.35), "0.35")):
        with pytest.raises(ConfigError) as err:
            make_predictor("fno", SYSTEM, CONTROLLER, Delays(pair, DT), model_paths=paths)
        text = str(err.value)
        assert "\n" not in text and why in text
        assert "covers delays D_1 in [0.1, 0.4] s, D_2 in [0.3, 0.9] s with D_1 < D_2" in text


def test_supervisor_region_holds_the_delay_box(generic: list[Path]) -> None:
    paths = [str(p) for p in generic]
    delays = Delays((0.2, 0.5), DT)
    primary = make_predictor("fno", SYSTEM, CONTROLLER, delays, model_paths=paths)
    fallback = make_predictor("exact", SYSTEM, CONTROLLER, delays)
    sp = SupervisedPredictor(primary, fallback)
    assert sp.region is not None and sp.region.delays == BOX
    assert sp.region.delays_outside((0.2, 0.5)) is None
    assert "outside the model's D_1 in [0.1, 0.4] s" in str(sp.region.delays_outside((0.5, 0.6)))
    other = Delays((0.5, 0.6), DT)  # a primary at delays outside the box is refused
    region = TrainingRegion(sp.region.states, sp.region.inputs, BOX)
    with pytest.raises(ConfigError, match=r"supervisor: exact: delays \[0.5, 0.6\] s outside"):
        SupervisedPredictor(
            make_predictor("exact", SYSTEM, CONTROLLER, other),
            make_predictor("exact", SYSTEM, CONTROLLER, other),
            region=region,
        )


def test_evaluation_at_a_pair_inside_the_box(generic: list[Path]) -> None:
    from delay_comp_ros.studies.evaluate import evaluate_models
    from delay_comp_ros.studies.mismatch import neural_at_other_delays

    rows = evaluate_models(
        ["exact", "fno"], 2, 1000, 0.3, models_dir=str(generic[0].parent), delays_s=(0.2, 0.5)
    )  # models_dir names fno_p{i}.pt: the generic files are linked under that name
    assert rows[0]["predictor"] == "exact" and np.isfinite(rows[1]["l2_mean"])
    pred = neural_at_other_delays(
        "fno", SYSTEM, CONTROLLER, Delays((0.3, 0.45), 1e-3), model_paths=generic
    )
    assert pred.delays.steps == (300, 450)  # built at the asked delays, not re-targeted
    with pytest.raises(ConfigError, match="covers delays"):
        neural_at_other_delays("fno", SYSTEM, CONTROLLER, Delays((0.5, 0.6), 1e-3), generic)


@pytest.fixture(scope="module", autouse=True)
def _fno_names(generic: list[Path]) -> None:
    """The generic checkpoints also under the names evaluate-models looks for."""
    for i, path in enumerate(generic, start=1):
        link = path.parent / f"fno_p{i}.pt"
        if not link.exists():
            link.symlink_to(path.name)


def test_grid_command_writes_table_and_heat_map(generic: list[Path], tmp_path: Path) -> None:
    out = tmp_path / "grid"
    proc = subprocess.run(
        [
            sys.executable, "-m", "delay_comp_ros.cli", "evaluate-grid", "--predictors", "fno",
            "--d1", "0.1,0.2", "--d2", "0.5", "--trajectories", "2", "--T", "0.2",
            "--models-dir", str(generic[0].parent), "--workers", "1", "--compare", "",
            "--out", str(out),
        ],
        capture_output=True, text=True, timeout=240,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "(0.1, 0.5) s: fno" in proc.stdout
    table = (out / "grid.md").read_text()
    assert "| 0.5 |" in table and (out / "fno_grid.png").stat().st_size > 1000


def test_predictor_node_refuses_a_pair_outside_the_box_at_start(
    generic: list[Path], spawn: Callable[..., Child]
) -> None:
    paths = ",".join(str(p) for p in generic)
    child = spawn(
        [
            sys.executable, "-m", "delay_comp_ros.nodes.predictor_node", "--ros-args",
            "-p", "predictor:=fno", "-p", f"model_paths:=[{paths}]", "-p", "dt:=0.01",
            "-p", "delays:=[0.5,0.6]",
        ]
    )  # fmt: skip
    assert child.proc.wait(120) == 2
    text = child.output()
    errors = [line for line in text.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "Traceback" not in text, text[-1500:]
    assert re.search(r"covers delays D_1 in \[0.1, 0.4\] s, D_2 in \[0.3, 0.9\] s", errors[0])


def test_runtime_feeds_the_model_what_the_box_dataset_stored(generic: list[Path]) -> None:
    """At a pair inside the box, the predictor's Q, fields (resampled history and time channels,
    zero history at t < D included), phi and exact targets are the box dataset's for the same
    loop and steps."""
    from delay_comp_ros.core.simulate import simulate_batch

    delays = Delays((0.17, 0.62), DT)
    res = simulate_batch(SYSTEM, CONTROLLER, delays, np.array([[1.1, 0.9, 1.05]]), 90, 0.2, [3])
    steps = np.array([0, 5, 17, 40, 62, 89])
    cfg = box_config(delays=delays.seconds)
    parts = assemble(
        cfg, SYSTEM, CONTROLLER, delays, res.x, res.u, np.zeros(steps.size, dtype=np.int64),
        steps, np.zeros(1, dtype=np.int8),
    )  # fmt: skip
    paths = [str(p) for p in generic]
    pred = make_predictor("fno", SYSTEM, CONTROLLER, delays, model_paths=paths)
    exact = make_predictor("exact", SYSTEM, CONTROLLER, delays)
    hist, done = CommandHistory(delays), 0
    for r, k in enumerate(steps):
        for j in range(done, int(k)):
            hist.record(j, res.u[0, j])
        done = int(k)
        window = hist.window(int(k))[None].copy()
        p = exact.predict(res.x[0, k], int(k), hist).P
        for i in range(2):
            stored = parts[i]
            q = res.x[0, k] if i == 0 else p[0]
            assert np.allclose(stored["q"][r], q, atol=1e-12), (k, i)
            fields = pred.fields(i, k * DT, window)[0]  # type: ignore[attr-defined]
            assert fields.shape == stored["fields"][r].shape
            assert np.allclose(fields, stored["fields"][r], atol=1e-5), (k, i)
            assert pred.phi[i] == pytest.approx(stored["phi"][r])  # type: ignore[attr-defined]
            assert np.allclose(stored["target"][r][-1], p[i], atol=1e-5), (k, i)


def _batch(net: Any) -> Callable[[np.ndarray, int, np.ndarray], np.ndarray]:
    return lambda x, k, h: net.predict_batch(x, k, h)[0]


def test_on_policy_box_dataset_labels_the_generic_models_own_loops_with_exact_targets() -> None:
    """`dataset --rollout fno_generic --delay-box`: each loop at its own pair in the box, closed
    by the shipped generic cascade (loops batched, one network call per step), its pairs the
    exact operator's outputs on the visited states and commands; a fixed-delay model is
    refused."""
    from delay_comp_ros.core.neural.predictor import NeuralPredictor
    from delay_comp_ros.core.neural.rollout import rollout_batch
    from delay_comp_ros.core.simulate import simulate_batch

    cfg = box_config(
        trajectories=2, T=0.3, sample_fraction=1.0, noise=0.0, split=(0.5, 0.5, 0.0),
        rollout="fno_generic",
    )  # fmt: skip
    p1, p2 = ds.generate(cfg, progress=False)
    assert sorted(set(p1["traj"].tolist())) == [0, 1] and len(p1["q"]) == 2 * 30
    on_policy = 0.0
    for b in (0, 1):
        rows = np.flatnonzero(p1["traj"] == b)
        (pair,) = {tuple(d) for d in np.round(p1["delays"][rows], 9)}
        assert 0.1 - 1e-9 <= pair[0] <= 0.4 + 1e-9 and 0.3 - 1e-9 <= pair[1] <= 0.9 + 1e-9
        assert pair[1] > pair[0]
        delays = Delays(pair, DT)
        x0 = p1["q"][rows[p1["step"][rows] == 0]]
        net = NeuralPredictor(SYSTEM, CONTROLLER, delays, kind="fno_generic")
        xs, _, us = rollout_batch(SYSTEM, CONTROLLER, delays, x0, 30, _batch(net))  # alone
        ref = simulate_batch(SYSTEM, CONTROLLER, delays, x0, 30, 0.0, [0]).x
        on_policy = max(on_policy, float(np.abs(xs - ref).max()))
        exact = make_predictor("exact", SYSTEM, CONTROLLER, delays)
        hist = CommandHistory(delays)
        for r in rows:
            k = int(p1["step"][r])
            for j in range(hist.next_step, k):
                hist.record(j, us[0, j])
            p = exact.predict(xs[0, k], k, hist).P
            np.testing.assert_allclose(p1["q"][r], xs[0, k], atol=1e-6)
            np.testing.assert_allclose(p1["target"][r, -1], p[0], atol=1e-5)
            np.testing.assert_allclose(p2["target"][r, -1], p[1], atol=1e-5)
    assert on_policy > 1e-4  # the network's loops, not the exact predictor's
    with pytest.raises(ConfigError, match="rollout: 'fno' not accepted with delay box"):
        ds.generate(box_config(trajectories=1, T=0.05, rollout="fno"), progress=False)
