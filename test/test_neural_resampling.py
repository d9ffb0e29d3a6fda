"""Held inputs onto the model grid: point sampling (default) and cell averages."""

from __future__ import annotations

import numpy as np
import pytest

from delay_comp_ros.core.delays import Delays
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.neural import dataset as ds
from delay_comp_ros.core.neural import grids
from delay_comp_ros.core.neural.checkpoint import load_checkpoint
from delay_comp_ros.core.neural.pairs import assemble
from delay_comp_ros.core.neural.predictor import NeuralPredictor, default_model_paths
from delay_comp_ros.core.registry import make_controller, make_system

DELAYS = (0.25, 0.6)


@pytest.mark.parametrize("lo, hi, nx", [(0, 250, 101), (250, 600, 101), (0, 5, 8), (3, 4, 8)])
def test_average_matrix_rows_sum_to_one(lo: int, hi: int, nx: int) -> None:
    a = grids.average_matrix(lo, hi, nx)
    assert a.shape == (nx, hi - lo)
    assert np.all(a >= 0)
    np.testing.assert_allclose(a.sum(axis=1), 1.0, atol=1e-12)
    # every held command is seen (no column is skipped) and the weights cover the window
    assert np.all(a.sum(axis=0) > 0)
    h = (hi - lo) / (nx - 1)
    np.testing.assert_allclose(
        (a * np.r_[h / 2, np.full(nx - 2, h), h / 2][:, None]).sum(), hi - lo
    )


def _shipped(kind: str, resampling: str | None) -> NeuralPredictor:
    """The shipped checkpoints of kind, with input_resampling set (None: the field removed, as
    in checkpoints written before it existed)."""
    system, controller = make_system("unicycle"), make_controller("pomet")
    delays = Delays(DELAYS, 1e-3)
    models = []
    for i, path in enumerate(default_model_paths(kind, 2)):
        mdl, ck = load_checkpoint(path, kind=kind, predictor_index=i + 1)
        ck = {k: v for k, v in ck.items() if k != "input_resampling"}
        if resampling is not None:
            ck["input_resampling"] = resampling
        models.append((mdl, ck))
    return NeuralPredictor(system, controller, delays, kind=kind, models=models)


def test_constant_history_resamples_exactly() -> None:
    pred = _shipped("deeponet_compact", "average")
    hist = np.broadcast_to(np.array([0.7, -1.3]), (1, 600, 2)).copy()
    for i in range(2):
        f = pred.fields(i, 0.0, hist)[0, :, : 2 - i]
        np.testing.assert_allclose(f, np.broadcast_to([0.7, -1.3][i:], f.shape), rtol=1e-14)


def test_checkpoint_without_field_keeps_point_sampling() -> None:
    old = _shipped("deeponet_compact", None)
    assert all("input_resampling" not in ck for ck in old.checkpoints)
    assert old.resampling == ["point", "point"]
    avg = _shipped("deeponet_compact", "average")
    # alternating commands: point samples see +-1, cell averages see about 0
    hist = np.where(np.arange(600) % 2, 1.0, -1.0)[None, :, None].repeat(2, axis=2)
    for i in range(2):
        f_old = old.fields(i, 0.0, hist)
        np.testing.assert_array_equal(f_old[0, :, : 2 - i], hist[0][old.rows[i], old.cols[i]])
        assert np.abs(f_old[0, :, : 2 - i]).min() == 1.0
        assert np.abs(avg.fields(i, 0.0, hist)[0, 1:-1, : 2 - i]).max() < 0.5


def test_dataset_and_predictor_average_alike() -> None:
    system, controller = make_system("unicycle"), make_controller("pomet")
    delays = Delays(DELAYS, 1e-3)
    cfg = ds.DatasetConfig(trajectories=1, T=1.0, input_resampling="average")
    rng = np.random.default_rng(3)
    xs = 1.0 + 0.01 * rng.standard_normal((1, 1001, 3))
    us = rng.standard_normal((1, 1000, 2))
    step = np.array([650, 900])
    parts = assemble(
        cfg, system, controller, delays, xs, us, np.zeros(2, np.int64), step, np.zeros(1, np.int8)
    )
    pred = _shipped("deeponet_compact", "average")
    for r, k in enumerate(step):
        hist = us[:, k - 600 : k]
        for i in range(2):
            got = parts[i]["fields"][r]
            np.testing.assert_allclose(got, pred.fields(i, k * 1e-3, hist)[0], atol=1e-6)
    point = assemble(
        ds.DatasetConfig(trajectories=1, T=1.0),
        system,
        controller,
        delays,
        xs,
        us,
        np.zeros(2, np.int64),
        step,
        np.zeros(1, np.int8),
    )
    assert np.abs(point[0]["fields"] - parts[0]["fields"]).max() > 0.1


def test_bad_resampling_is_refused() -> None:
    with pytest.raises(ConfigError, match="input_resampling"):
        ds.DatasetConfig(input_resampling="linear").validate()
    with pytest.raises(ConfigError, match="input_resampling"):
        _shipped("deeponet_compact", "nearest")
