"""Dataset -> training -> checkpoint -> NeuralPredictor, end to end on a tiny problem."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from delay_comp_ros.core.delays import CommandHistory, Delays
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.neural import data_files
from delay_comp_ros.core.neural import dataset as ds
from delay_comp_ros.core.neural.checkpoint import load_checkpoint, save_checkpoint
from delay_comp_ros.core.neural.rollout import rollout_batch
from delay_comp_ros.core.neural.train import Tensors, TrainConfig, ranges, train
from delay_comp_ros.core.registry import make_controller, make_predictor, make_system
from delay_comp_ros.core.simulate import simulate_batch
from delay_comp_ros.studies.evaluate import serial

DELAYS = (0.25, 0.6)
EPS32 = float(np.finfo(np.float32).eps)


def float32_atol(paths: list[Path], scale: float) -> float:
    """How far two float32 evaluations of the same networks may differ (other kernels, thread
    counts or batch shapes: AVX2 and AVX-512 sum in other orders): eps32 sqrt(n) for n
    parameters (rounding errors adding up as a random walk), times the size of what is compared."""
    n = max(load_checkpoint(p)[1]["parameter_count"] for p in paths)
    return EPS32 * float(np.sqrt(n)) * scale


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    cfg = ds.DatasetConfig(
        trajectories=6, T=1.5, sample_fraction=0.2, nx=33, seed=3, split=(0.5, 0.25, 0.25)
    )
    return data_files.save(ds.generate(cfg, progress=False), tmp_path_factory.mktemp("data"))


def _meta(data: data_files.OperatorData, record: dict) -> dict:
    dc = data.config
    return {
        "system": dc["system"],
        "controller": dc["controller"],
        "delays": list(dc["delays"]),
        "dt": dc["dt"],
        "predictor_index": dc["predictor_index"],
        "n_predictors": 2,
        "phi": float(data.phi[0]),
        "time_features": 2 if dc["predictor_index"] == 2 else 0,
        "ranges": ranges(data),
        "training": record,
        "data": dc,
    }


@pytest.fixture(scope="module")
def tiny_models(tiny_data: list[Path], tmp_path_factory: pytest.TempPathFactory) -> dict:
    out = tmp_path_factory.mktemp("models")
    result: dict = {"paths": {}, "records": {}}
    for kind, opts in (("fno", {"width": 8, "layers": 2}), ("deeponet_compact", {"width": 32})):
        paths = []
        for path in tiny_data:
            data = data_files.load(path)
            model, record = train(
                data,
                TrainConfig(kind=kind, epochs=4, batch=32, lr=3e-3, threads=1, model=opts),
                progress=False,
                log=lambda s: None,
            )
            i = data.config["predictor_index"]
            paths.append(save_checkpoint(out / f"{kind}_p{i}.pt", model, _meta(data, record)))
            result["records"][(kind, i)] = record
        result["paths"][kind] = paths
    return result


def test_dataset_targets_are_the_exact_predictor(tiny_data: list[Path]) -> None:
    p1, p2 = data_files.load(tiny_data[0]), data_files.load(tiny_data[1])
    assert p1.fields.shape[1:] == (33, 2) and p2.fields.shape[1:] == (33, 3)  # U_2 + cos/sin 3t
    cfg = ds.DatasetConfig(trajectories=6, T=1.5, seed=3)
    rng = np.random.default_rng(cfg.seed)
    x0 = np.asarray(cfg.x0_center) + rng.uniform(-0.2, 0.2, (6, 3))
    seeds = rng.integers(0, 2**31 - 1, 6)
    system, controller = make_system("unicycle"), make_controller("pomet")
    delays = Delays(DELAYS, 1e-3)
    res = simulate_batch(system, controller, delays, x0, 1500, 0.2, seeds)
    exact = make_predictor("exact", system, controller, delays)
    for r in (0, 77, len(p1) - 1):
        b, k = int(p1.traj[r]), int(p1.step[r])
        hist = CommandHistory(delays, np.zeros(2), capacity=2000)
        for j in range(k):
            hist.record(j, res.u[b, j])
        pred = exact.predict(res.x[b, k], k, hist, windows=True)
        np.testing.assert_allclose(p1.target[r, -1], pred.P[0], atol=1e-6)
        np.testing.assert_allclose(p2.target[r, -1], pred.P[1], atol=1e-6)
        np.testing.assert_allclose(p2.q[r], pred.P[0], atol=1e-12)
        assert not np.allclose(pred.P[1], res.x[b, min(k + 600, 1500)], atol=1e-4) or k + 600 > 1500
    assert p1.config["noise"] == 0.2 and set(np.unique(p1.split)) == {0, 1, 2}


def test_loss_falls_and_reload_is_exact(tiny_models: dict, tiny_data: list[Path]) -> None:
    for (kind, i), record in tiny_models["records"].items():
        losses = [e["train_mse"] for e in record["epochs"]]
        assert losses[-1] < 0.5 * losses[0], (kind, i, losses)
    data = Tensors.of(data_files.load(tiny_data[1]))
    for kind in ("fno", "deeponet_compact"):
        path = tiny_models["paths"][kind][1]
        raw = torch.load(path, weights_only=True)
        assert raw["parameter_count"] > 0 and raw["training"]["best_epoch"] >= 1
        a, _ = load_checkpoint(path)
        b, _ = load_checkpoint(path)
        with torch.no_grad():
            ya, yb = (
                a(data.q[:16], data.fields[:16], data.phi[:16]),
                b(data.q[:16], data.fields[:16], data.phi[:16]),
            )
        assert torch.equal(ya, yb)
        assert torch.equal(ya[:, 0], data.q[:16])  # P(0) = Q by construction


def test_mismatched_checkpoints_are_refused(tiny_models: dict, tmp_path: Path) -> None:
    path = tiny_models["paths"]["fno"][0]
    system, controller = make_system("unicycle"), make_controller("pomet")
    with pytest.raises(ConfigError, match=r"delays \[0\.25, 0\.6\] s, not \[0\.2, 0\.6\]"):
        make_predictor(
            "fno",
            system,
            controller,
            Delays((0.2, 0.6), 1e-3),
            model_paths=tiny_models["paths"]["fno"],
        )
    with pytest.raises(ConfigError, match="system 'unicycle', not 'chain3'"):
        load_checkpoint(path, system="chain3")
    with pytest.raises(ConfigError, match="P_1 model .*|is the model of P_1, P_2 was asked"):
        load_checkpoint(path, predictor_index=2)
    raw = torch.load(path, weights_only=True)
    raw["kind"] = "deeponet"
    raw["nx"] = 33
    deeponet_like = tmp_path / "grid.pt"
    torch.save(raw, deeponet_like)
    with pytest.raises(ConfigError, match="grid of 33 points, 101 was asked"):
        load_checkpoint(deeponet_like, nx=101)
    broken = tmp_path / "corrupt.pt"
    broken.write_bytes(path.read_bytes()[:500])
    with pytest.raises(ConfigError, match="corrupt or not a checkpoint"):
        load_checkpoint(broken)
    with pytest.raises(ConfigError, match="does not exist"):
        load_checkpoint(tmp_path / "missing.pt")
    raw = torch.load(path, weights_only=True)
    raw["config"] = {**raw["config"], "width": 16}
    torch.save(raw, tmp_path / "shape.pt")
    with pytest.raises(ConfigError, match="does not match its own configuration"):
        load_checkpoint(tmp_path / "shape.pt")


def test_neural_predictor_cascade(tiny_models: dict) -> None:
    system, controller = make_system("unicycle"), make_controller("pomet")
    delays = Delays(DELAYS, 1e-3)
    for kind in ("fno", "deeponet_compact"):
        pred = make_predictor(
            kind, system, controller, delays, model_paths=tiny_models["paths"][kind], dx=0.01
        )
        hist = CommandHistory(delays, np.zeros(2))
        for j in range(40):
            hist.record(j, [0.3 * np.sin(j / 7), 0.5])
        x = np.array([1.0, 0.9, 1.1])
        a = pred.predict(x, 40, hist)
        b = pred.predict(x, 40, hist, windows=True)
        assert b.windows is not None and [w.shape for w in b.windows] == [(251, 3), (351, 3)]
        np.testing.assert_allclose(a.P, b.P, atol=1e-5)
        np.testing.assert_array_equal(b.windows[0][0], x)
        np.testing.assert_array_equal(b.windows[1][0], b.windows[0][-1])  # continuity
        np.testing.assert_allclose(b.windows[1][-1], b.P[1], atol=1e-6)
        # another dt: the same model serves it through the grid resampling
        d2 = Delays(DELAYS, 5e-3)
        p2 = make_predictor(kind, system, controller, d2, model_paths=tiny_models["paths"][kind])
        h2 = CommandHistory(d2, np.zeros(2))
        assert np.all(np.isfinite(p2.predict(x, 0, h2).P))


def test_batched_loop_matches_simulate_batch() -> None:
    system, controller = make_system("unicycle"), make_controller("pomet")
    delays = Delays(DELAYS, 1e-3)
    exact = make_predictor("exact", system, controller, delays)
    x0 = np.array([[1.1, 0.9, 1.0], [0.8, 1.2, 0.9]])

    predict = serial(exact)
    xs, ps, us = rollout_batch(system, controller, delays, x0, 700, predict, 0.2, np.array([5, 6]))
    ref = simulate_batch(system, controller, delays, x0, 700, 0.2, np.array([5, 6]))
    np.testing.assert_allclose(xs, ref.x, atol=1e-10)
    np.testing.assert_allclose(ps, ref.P, atol=1e-10)
    np.testing.assert_allclose(us, ref.u, atol=1e-10)


def test_cli_bad_input_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """One line and exit code 2: the first as a user runs it (a process of its own), the others
    through the same entry point in this process (each process start costs seconds of imports)."""
    from delay_comp_ros.cli import main

    proc = subprocess.run(
        [sys.executable, "-m", "delay_comp_ros.cli", "dataset", "--out", str(tmp_path)]
        + ["--noise", "-1"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2, proc.stderr
    assert "error:" in proc.stderr and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    threads = torch.get_num_threads()
    try:
        for argv in (
            ["train", "--data", str(tmp_path / "none.npz"), "--out", str(tmp_path / "m.pt")],
            ["evaluate-models", "--predictors", "exact,nope"],
        ):
            capsys.readouterr()
            assert main(argv) == 2, argv
            err = capsys.readouterr().err
            assert "error:" in err and len(err.strip().splitlines()) == 1, (argv, err)
    finally:
        torch.set_num_threads(threads)


def test_fine_tune_from_checkpoint_with_early_weighting(
    tiny_models: dict, tiny_data: list[Path]
) -> None:
    data = data_files.load(tiny_data[0])
    init = tiny_models["paths"]["deeponet_compact"][0]
    before, _ = load_checkpoint(init)
    cfg = TrainConfig(
        kind="deeponet_compact",
        epochs=2,
        batch=32,
        lr=1e-3,
        threads=1,
        init=str(init),
        early_weight=5.0,
        early_steps=300,
    )
    model, record = train(data, cfg, progress=False, log=lambda s: None)
    assert torch.equal(model.q_std, before.q_std)  # normalisation kept from the checkpoint
    assert record["config"]["init"] == str(init) and len(record["epochs"]) == 2
    with pytest.raises(ConfigError, match="early_weight"):
        train(data, TrainConfig(kind="fno", early_weight=0.0), progress=False)


def test_on_policy_dataset_pairs_the_networks_loop_with_exact_targets(
    tiny_models: dict, tiny_data: list[Path]
) -> None:
    from delay_comp_ros.core.neural.predictor import NeuralPredictor

    folder = tiny_models["paths"]["fno"][0].parent
    cfg = ds.DatasetConfig(
        trajectories=6,
        T=1.5,
        sample_fraction=0.2,
        nx=33,
        seed=3,
        split=(0.5, 0.25, 0.25),
        rollout="fno",
        rollout_models=str(folder),
    )
    p1, p2 = (
        data_files.OperatorData(**{k: v for k, v in part.items() if k != "config"}, config={})
        for part in ds.generate(cfg, progress=False)
    )
    base = data_files.load(tiny_data[0])
    assert len(p1) == len(base)  # same seeds: same loops, steps and split, other commands
    np.testing.assert_array_equal(p1.split, base.split)
    assert not np.allclose(p1.fields[base.step > 300], base.fields[base.step > 300], atol=1e-3)
    system, controller = make_system("unicycle"), make_controller("pomet")
    delays = Delays(DELAYS, 1e-3)
    rng = np.random.default_rng(cfg.seed)
    x0 = np.asarray(cfg.x0_center) + rng.uniform(-0.2, 0.2, (6, 3))
    seeds = rng.integers(0, 2**31 - 1, 6)
    net = NeuralPredictor(
        system, controller, delays, kind="fno", model_paths=tiny_models["paths"]["fno"]
    )
    xs, _, us = rollout_batch(
        system,
        controller,
        delays,
        x0,
        1500,
        lambda x, k, h: net.predict_batch(x, k, h)[0],
        0.2,
        seeds,
    )
    exact = make_predictor("exact", system, controller, delays)
    tol = float32_atol(tiny_models["paths"]["fno"], float(np.abs(xs).max()))
    base_xs = simulate_batch(system, controller, delays, x0, 1500, 0.2, seeds).x
    for r in (0, 123, len(p1) - 1):
        b, k = int(p1.traj[r]), int(p1.step[r])
        hist = CommandHistory(delays, np.zeros(2), capacity=2000)
        for j in range(k):
            hist.record(j, us[b, j])
        pred = exact.predict(xs[b, k], k, hist)
        # the dataset's loop and this one are two float32 paths through the same networks
        np.testing.assert_allclose(p1.q[r], xs[b, k], atol=tol)
        np.testing.assert_allclose(p1.target[r, -1], pred.P[0], atol=1e-6 + tol)
        np.testing.assert_allclose(p2.target[r, -1], pred.P[1], atol=1e-6 + tol)
    # the tolerance still tells the network's loop from the exact one
    assert tol < 1e-3 and not np.allclose(xs, base_xs, atol=100 * tol)


def test_training_on_several_files(tiny_data: list[Path], tmp_path: Path) -> None:
    out = tmp_path / "m.pt"
    argv = [
        "train",
        "--data",
        str(tiny_data[0]),
        "--data",
        str(tiny_data[0]),
        "--kind",
        "fno",
        "--out",
        str(out),
        "--epochs",
        "1",
        "--batch",
        "64",
        "--threads",
        "1",
        "--model-opt",
        "width=8",
        "--model-opt",
        "layers=1",
        "--model-opt",
        'head="integral"',
        "--no-progress",
    ]
    proc = subprocess.run(
        [sys.executable, "-m", "delay_comp_ros.cli", *argv],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    _, ck = load_checkpoint(out)
    base = len(data_files.load(tiny_data[0]))
    assert ck["data"]["size"] == 2 * base and len(ck["training"]["errors_by_data"]) == 2
    assert ck["config"]["head"] == "integral"
    with pytest.raises(ConfigError, match="predictor_index"):
        data_files.concatenate([data_files.load(p) for p in tiny_data], [str(p) for p in tiny_data])


def test_on_policy_loops_fall_back_to_one_process(tiny_models: dict, tmp_path: Path) -> None:
    """A caller the spawned workers cannot start from (a script read from stdin) still gets the
    same pairs, closed in its own process, with a message."""
    folder = tiny_models["paths"]["fno"][0].parent
    script = (
        "import numpy as np\n"
        "from delay_comp_ros.core.neural import dataset as ds\n"
        f"cfg = ds.DatasetConfig(trajectories=3, T=0.8, nx=33, seed=4, split=(0.34, 0.33, 0.33),"
        f" rollout='fno', rollout_models={str(folder)!r})\n"
        f"out = {str(tmp_path / 'target.npy')!r}\n"
        "np.save(out, ds.generate(cfg, progress=False)[1]['target'])\n"
    )
    proc = subprocess.run(
        [sys.executable, "-"], input=script, capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "closing the remaining loops in this process" in proc.stderr
    cfg = ds.DatasetConfig(
        trajectories=3,
        T=0.8,
        nx=33,
        seed=4,
        split=(0.34, 0.33, 0.33),
        rollout="fno",
        rollout_models=str(folder),
    )
    np.testing.assert_array_equal(
        np.load(tmp_path / "target.npy"), ds.generate(cfg, progress=False)[1]["target"]
    )
