"""Training as a library function: ``fit`` in this process and ``fit_all`` in spawned workers."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.neural import data_files
from delay_comp_ros.core.neural import dataset as ds
from delay_comp_ros.core.neural.checkpoint import read_checkpoint
from delay_comp_ros.core.neural.fit import FitJob, fit, fit_all
from delay_comp_ros.core.neural.train import TrainConfig


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    cfg = ds.DatasetConfig(
        trajectories=4, T=1.0, sample_fraction=0.2, nx=17, seed=5, split=(0.5, 0.25, 0.25)
    )
    return data_files.save(ds.generate(cfg, progress=False), tmp_path_factory.mktemp("data"))


def _cfg() -> TrainConfig:
    return TrainConfig(kind="fno", epochs=2, batch=64, threads=1, model={"width": 8, "layers": 1})


def test_workers_side_by_side_train_what_this_process_trains(
    tiny_data: list[Path], tmp_path: Path
) -> None:
    here = [
        fit([p], _cfg(), tmp_path / f"here_{p.stem}.pt", progress=False, log=lambda s: None)
        for p in tiny_data
    ]
    jobs = [
        FitJob([str(p)], _cfg(), str(tmp_path / f"worker_{p.stem}.pt"), f"train {p.stem}")
        for p in tiny_data
    ]
    lines = fit_all(jobs, parallel=True)
    assert [line.split()[1] for line in lines] == [job.out for job in jobs]
    for fitted, job in zip(here, jobs, strict=True):
        ck = read_checkpoint(job.out)
        ref = read_checkpoint(fitted.path)
        assert ck["training"]["command"] == job.command
        assert ck["training"]["errors"] == ref["training"]["errors"]
        for key, value in ref["state_dict"].items():
            assert torch.equal(ck["state_dict"][key], value), key
        assert ck["predictor_index"] == fitted.meta["predictor_index"]
        assert ck["data"]["path"] == str(tiny_data[fitted.meta["predictor_index"] - 1])


def test_a_failing_worker_is_reported_naming_its_command(tmp_path: Path) -> None:
    job = FitJob([str(tmp_path / "none.npz")], _cfg(), str(tmp_path / "m.pt"), "train --bad")
    with pytest.raises(ConfigError, match=r"training: `train --bad` failed: .*none\.npz"):
        fit_all([job], parallel=False)
    assert not (tmp_path / "m.pt").exists()
