"""--device auto|cpu|cuda of dataset, train and reproduce: auto picks CUDA only when torch sees
a GPU, cuda without one is refused in one line (exit 2), and checkpoints hold CPU tensors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.neural.data_files import OperatorData
from delay_comp_ros.core.neural.device import resolve_device
from delay_comp_ros.core.neural.train import TrainConfig, train

NO_CUDA = not torch.cuda.is_available()


def test_resolve_device() -> None:
    assert resolve_device("cpu") == torch.device("cpu")
    assert resolve_device("auto") == torch.device("cuda" if torch.cuda.is_available() else "cpu")
    with pytest.raises(ConfigError, match="device: 'gpu' not accepted; give one of auto, cpu"):
        resolve_device("gpu")
    with pytest.raises(ConfigError, match="device: 'gpu' not accepted; give auto, cpu or cuda"):
        TrainConfig(device="gpu").validate()


@pytest.mark.skipif(not NO_CUDA, reason="torch sees a GPU here")
def test_cuda_without_a_gpu_is_one_line() -> None:
    with pytest.raises(ConfigError) as err:
        resolve_device("cuda")
    text = str(err.value)
    assert "\n" not in text and text.startswith("device: 'cuda' not accepted")
    if torch.version.cuda is None:
        assert "built for the CPU only" in text and "download.pytorch.org/whl/cu" in text


@pytest.mark.skipif(not NO_CUDA, reason="torch sees a GPU here")
@pytest.mark.parametrize(
    "argv",
    [
        ["dataset", "--out", "never", "--trajectories", "1", "--T", "0.1"],
        ["train", "--data", "never.npz", "--out", "never.pt"],
        ["reproduce", "--quick", "--out", "never"],
    ],
)
def test_commands_refuse_cuda_in_one_line(
    argv: list[str],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from delay_comp_ros.cli import main

    monkeypatch.chdir(tmp_path)
    assert main([*argv, "--device", "cuda", "--no-progress"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "device: 'cuda' not accepted" in lines[0], lines
    assert not (tmp_path / "never").exists() and not (tmp_path / "never.pt").exists()


def tiny_data(n: int = 48, nx: int = 9) -> OperatorData:
    rng = np.random.default_rng(0)
    q = rng.normal(size=(n, 3))
    fields = rng.normal(size=(n, nx, 2)).astype(np.float32)
    s = np.linspace(0.0, 1.0, nx)
    target = (q[:, None, :] + 0.1 * s[None, :, None] * fields[:, :, :1]).astype(np.float32)
    split = np.array([0, 0, 0, 0, 1, 2] * (n // 6), dtype=np.int8)
    return OperatorData(
        q, fields, np.full(n, 0.25), np.zeros(n), target, np.arange(n) // 6,
        np.arange(n) * 10, split, {"delays": [0.25, 0.6]},
    )  # fmt: skip


def test_training_on_the_cpu_gives_cpu_tensors_and_records_the_device(tmp_path: Path) -> None:
    from delay_comp_ros.core.neural.checkpoint import load_checkpoint, save_checkpoint

    cfg = TrainConfig(epochs=1, threads=1, device="auto", model={"width": 4, "layers": 1})
    model, record = train(tiny_data(), cfg, progress=False, log=lambda s: None)
    assert record["device"] == str(resolve_device("auto"))
    assert record["config"]["device"] == "auto"
    assert all(t.device.type == "cpu" for t in model.state_dict().values())
    meta = {
        "system": "unicycle", "controller": "pomet", "delays": [0.25, 0.6], "dt": 1e-3,
        "predictor_index": 1, "n_predictors": 2, "phi": 0.25, "ranges": {}, "training": record,
    }  # fmt: skip
    path = save_checkpoint(tmp_path / "m.pt", model, meta)
    raw = torch.load(path, weights_only=True)  # no map_location: CPU tensors
    assert all(t.device.type == "cpu" for t in raw["state_dict"].values())
    loaded, _ = load_checkpoint(path)
    q, f = torch.zeros(2, 3), torch.zeros(2, 9, 2)
    with torch.no_grad():
        assert torch.equal(
            loaded(q, f, torch.full((2,), 0.25)), model(q, f, torch.full((2,), 0.25))
        )
