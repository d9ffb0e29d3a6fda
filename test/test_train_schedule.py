"""Learning-rate schedules of `delay-comp train`: exponential per epoch, cosine per batch."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch

from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.neural import data_files
from delay_comp_ros.core.neural.train import TrainConfig, _scheduler, train


def _lrs(cfg: TrainConfig, batches: int) -> list[float]:
    w = torch.nn.Parameter(torch.zeros(1))
    opt = torch.optim.AdamW([w], lr=cfg.lr)
    sched, per_batch = _scheduler(opt, cfg, batches)
    assert per_batch
    seen = []
    for _ in range(batches):
        seen.append(opt.param_groups[0]["lr"])
        opt.step()
        sched.step()
    return seen


def test_cosine_warms_up_then_falls_to_the_floor() -> None:
    cfg = TrainConfig(lr=2e-3, schedule="cosine", warmup=0.1, lr_floor=0.05)
    lrs = _lrs(cfg, 100)
    assert lrs[0] == pytest.approx(2e-3 / 10)
    assert max(lrs) == pytest.approx(2e-3) and lrs.index(max(lrs)) == 9
    falling = lrs[10:]
    assert all(a >= b for a, b in zip(falling, falling[1:], strict=False))
    assert lrs[55] == pytest.approx(2e-3 * (0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * 0.5))))
    assert lrs[-1] == pytest.approx(2e-3 * (0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * 89 / 90))))
    assert _lrs(TrainConfig(lr=1e-3, schedule="cosine"), 4)[0] == pytest.approx(1e-3)


def test_schedule_options_are_checked() -> None:
    for bad in ({"schedule": "step"}, {"warmup": 1.0}, {"lr_floor": -0.1}):
        with pytest.raises(ConfigError, match=next(iter(bad))):
            TrainConfig(**bad).validate()


def test_cosine_training_records_a_falling_lr() -> None:
    rng = np.random.default_rng(5)
    b, nx = 96, 17
    q = rng.normal(size=(b, 3))
    fields = rng.normal(size=(b, nx, 2)).astype(np.float32)
    s = np.linspace(0.0, 1.0, nx).reshape(1, nx, 1)
    target = (q[:, None, :] + s * fields[:, :, :1].mean(1, keepdims=True)).astype(np.float32)
    data = data_files.OperatorData(
        q=q,
        fields=fields,
        phi=np.full(b, 0.25),
        t0=np.zeros(b),
        target=target,
        traj=np.arange(b) % 4,
        step=np.arange(b),
        split=np.array([0, 0, 1, 2] * (b // 4), np.int8),  # train, train, val, test
        config={},
    )
    run = TrainConfig(
        kind="deeponet",
        epochs=3,
        batch=64,
        lr=1e-3,
        threads=1,
        schedule="cosine",
        lr_floor=0.1,
        model={"width": 8},
    )
    model, record = train(data, run, progress=False, log=lambda s: None)
    lrs = [e["lr"] for e in record["epochs"]]
    assert lrs[0] > lrs[1] > lrs[2] == pytest.approx(1e-4, rel=1e-6)
    assert record["config"]["schedule"] == "cosine"
    assert all(math.isfinite(e["val_mse"]) for e in record["epochs"])


def test_a_reproduce_stage_passes_the_schedule_to_train() -> None:
    from delay_comp_ros.studies.reproduce_training import train_argv, train_config

    st = {"epochs": 3, "lr": 6e-4, "schedule": "cosine", "warmup": 0.03, "lr_floor": 0.1}
    cfg = train_config("deeponet", st, 0, None, 1)
    assert (cfg.schedule, cfg.warmup, cfg.lr_floor) == ("cosine", 0.03, 0.1)
    argv = train_argv("deeponet", [Path("p1.npz")], Path("m.pt"), st, 0, None)
    assert argv[argv.index("--schedule") + 1] == "cosine" and "--lr-floor" in argv
