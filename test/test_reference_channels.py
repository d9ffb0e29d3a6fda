"""The reference as input channels of a learned P_2 in the measured state's frame.

The frame dataset and the runtime FramePredictor build the same channels; a checkpoint widened
with zero weights for them computes what it did before; old checkpoints (none) still run.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from delay_comp_ros.core.controllers import GuidedController
from delay_comp_ros.core.delays import Delays
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.invariance import N_REFERENCE, FramedController, FramePredictor
from delay_comp_ros.core.neural import frame_dataset as fd
from delay_comp_ros.core.neural.checkpoint import read_checkpoint, save_checkpoint
from delay_comp_ros.core.neural.models import FNO1d, widen_fields
from delay_comp_ros.core.neural.predictor import MODELS_DIR, NeuralPredictor
from delay_comp_ros.core.registry import make_system
from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import simulate

DT = 0.01
DELAYS = (0.25, 0.6)


def _widened_p2(tmp: Path) -> Path:
    """The shipped paper FNO's P_2 with 6 reference channels of zero weight, as a checkpoint."""
    ckpt = read_checkpoint(MODELS_DIR / "fno_p2.pt")
    model = FNO1d(**ckpt["config"])
    model.load_state_dict(ckpt["state_dict"])
    wide = widen_fields(model, model.c + N_REFERENCE, torch.zeros(6), torch.ones(6))
    meta = {k: v for k, v in ckpt.items() if k not in ("format", "kind", "config", "state_dict")}
    meta["reference_features"] = N_REFERENCE
    return save_checkpoint(tmp / "p2_ref.pt", wide, meta)


def test_dataset_and_runtime_build_the_same_reference_channels(tmp_path: Path) -> None:
    """One sample per loop kind: the channels stored in the frame dataset equal those the
    runtime FramePredictor's P_2 builds from the controller's reference at X_k (float32)."""
    cfg = fd.FrameDatasetConfig(dt=DT, T=0.8, loops=(1, 1, 1), sample_fraction=0.1, nx=33)
    parts = fd.generate(cfg)
    p2 = parts[1]
    assert p2["fields"].shape[2] == 1 + 2 + N_REFERENCE and parts[0]["fields"].shape[2] == 2
    loops = fd.references(cfg, np.random.default_rng(cfg.seed))
    system, delays = make_system("unicycle"), Delays(DELAYS, DT)
    p2_path = _widened_p2(tmp_path)
    for j in (0, len(p2["step"]) // 2, len(p2["step"]) - 1):
        controller = GuidedController()
        controller.set_reference(loops[int(p2["traj"][j])])
        pred = FramePredictor(
            system,
            controller,
            delays,
            lambda framed: NeuralPredictor(
                system, framed, delays, model_paths=[MODELS_DIR / "fno_p1.pt", p2_path], nx=33
            ),
        )
        pred.enter(p2["x_k"][j])
        k = int(p2["step"][j])
        inner = pred.inner
        assert isinstance(inner, NeuralPredictor)
        runtime = inner.fields(1, k * DT, np.zeros((1, delays.max_steps, 2)))[0, :, 3:]
        np.testing.assert_allclose(runtime, p2["fields"][j, :, 3:], rtol=0, atol=2e-6)
    # the goal loop's channels are constant along the window (the goal in X_k's frame)
    goal = p2["traj"] == 2
    assert np.ptp(p2["fields"][goal, :, 3:], axis=1).max() < 1e-6
    # and they move with X_k: the goal 0 m away in its own frame is the origin at rest
    framed = FramedController(system, GuidedController())
    framed.inner.set_reference(loops[2])  # type: ignore[attr-defined]
    framed.x_ref = np.asarray(loops[2].at(0.0)[:3])
    np.testing.assert_allclose(framed.reference_features(np.zeros(2)), [[0, 0, 1, 0, 0, 0]] * 2)


def test_widened_checkpoint_equals_the_old_one_and_old_checkpoints_still_run(
    tmp_path: Path,
) -> None:
    """Zero weights on the new channels: the widened P_2 predicts what the old one does, whatever
    the reference; old checkpoints (no reference channels) run as before, in either frame; a
    model with reference channels outside the frame is refused with one line."""
    p2_path = _widened_p2(tmp_path)
    common = {"reference": "figure8,1,0.5", "x0": (0.0, 0.0, np.pi / 4), "T": 1.0, "dt": DT}
    paths = [str(MODELS_DIR / "fno_p1.pt"), str(MODELS_DIR / "fno_p2.pt")]
    widened_paths = [paths[0], str(p2_path)]
    old_style = simulate(Scenario(predictor="fno_frame", options={"model_paths": paths}, **common))
    widened = simulate(
        Scenario(predictor="fno_frame", options={"model_paths": widened_paths}, **common)
    )
    shipped = simulate(Scenario(predictor="fno_frame", **common))
    odometry = simulate(Scenario(predictor="fno", options={"model_paths": paths}, **common))
    np.testing.assert_allclose(widened.x, old_style.x, atol=1e-5)
    assert np.isfinite(shipped.x).all() and np.isfinite(odometry.x).all()
    assert float(np.abs(widened.x - odometry.x).max()) > 1e-3  # the frame matters: not vacuous
    with pytest.raises(ConfigError, match="_frame"):
        simulate(Scenario(predictor="fno", options={"model_paths": widened_paths}, **common))
