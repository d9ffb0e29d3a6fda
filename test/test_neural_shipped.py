"""The shipped models (delay_comp_ros/models) against their card, on a fixed held-out sample."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
import torch

from delay_comp_ros.core.neural import data_files
from delay_comp_ros.core.neural import dataset as ds
from delay_comp_ros.core.neural.checkpoint import load_checkpoint
from delay_comp_ros.core.neural.models import DeepONetPaper, FNO1d
from delay_comp_ros.core.neural.predictor import MODELS_DIR
from delay_comp_ros.core.neural.train import Tensors, evaluate

KINDS = ("fno", "deeponet", "deeponet_compact")
#: re-measured MSE on the check sample may exceed the card's validation MSE by this factor at most
TOLERANCE = 2.0


@cache
def check_sample(resampling: str) -> tuple[Tensors, ...]:
    """600 pairs per predictor from 3 closed loops with seeds unseen in training (seed 0), the
    inputs resampled as the model reads them."""
    check = ds.DatasetConfig(
        trajectories=3, T=10.0, sample_fraction=0.02, seed=2024, input_resampling=resampling
    )
    return tuple(
        Tensors.of(
            data_files.OperatorData(**{k: v for k, v in part.items() if k != "config"}, config={})
        )
        for part in ds.generate(check, progress=False)
    )


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("index", (1, 2))
def test_shipped_model_meets_its_card(kind: str, index: int) -> None:
    path = MODELS_DIR / f"{kind}_p{index}.pt"
    if not path.exists():
        pytest.fail(f"shipped model {path} is missing")
    assert path.stat().st_size < 5 * 2**20  # 5 MiB
    torch.set_num_threads(1)
    model, ckpt = load_checkpoint(
        path, system="unicycle", delays=(0.25, 0.6), predictor_index=index, kind=kind
    )
    card_val = ckpt["training"]["errors"]["val_mse"]
    sample = check_sample(ckpt.get("input_resampling", "point"))[index - 1]
    measured = evaluate(model, sample)["mse"]
    assert np.isfinite(measured) and measured <= TOLERANCE * card_val, (
        kind,
        index,
        measured,
        card_val,
    )


def test_paper_parameter_counts() -> None:
    assert FNO1d(3, 2).parameter_count() == 42_211
    assert DeepONetPaper(3, 2).parameter_count() == 1_124_824
