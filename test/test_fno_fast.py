"""The FNO's compiled inference path against the torch forward: shipped and random weights."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from delay_comp_ros.core.delays import Delays
from delay_comp_ros.core.neural.checkpoint import load_checkpoint
from delay_comp_ros.core.neural.fno import FNO1d
from delay_comp_ros.core.neural.fno_fast import sgemm_address
from delay_comp_ros.core.neural.fno_inference import FNOInference
from delay_comp_ros.core.neural.predictor import MODELS_DIR, NeuralPredictor
from delay_comp_ros.core.registry import make_controller, make_system

EPS32 = float(np.finfo(np.float32).eps)
SHIPPED = sorted(MODELS_DIR.glob("fno*.pt"))

pytestmark = pytest.mark.skipif(sgemm_address() is None, reason="torch exports no sgemm_")


def inputs(
    model: FNO1d, nx: int, b: int, ranges: dict[str, list[float]], seed: int
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Seeded q, fields, phi inside the training ranges (phi around the training mean)."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(ranges["state_min"], ranges["state_max"], (b, model.n))
    f = rng.uniform(ranges["field_min"], ranges["field_max"], (b, nx, model.c))
    phi = float(model.phi_mean) * rng.uniform(0.8, 1.2, b)
    return (torch.tensor(a, dtype=torch.float32) for a in (q, f, phi))  # type: ignore[return-value]


def forward(model: FNO1d, q: torch.Tensor, f: torch.Tensor, phi: torch.Tensor) -> np.ndarray:
    with torch.inference_mode():
        return model(q, f, phi).numpy()


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: Path(p).stem)
def test_shipped_equal_forward(path: Path) -> None:
    model, ckpt = load_checkpoint(path)
    assert isinstance(model, FNO1d)
    model.eval()
    fast = FNOInference(model, model.nx)
    assert fast.kernel is not None
    for b, seed in ((1, 0), (1, 1), (16, 2)):
        q, f, phi = inputs(model, model.nx, b, ckpt["ranges"], seed)
        want = forward(model, q, f, phi)
        end = fast(q, f, phi, endpoint=True).numpy()
        grid = fast(q, f, phi, endpoint=False).numpy()
        assert end.shape == (b, model.n) and grid.shape == (b, model.nx, model.n)
        # a few float32 roundings of the largest output (|P| up to 5.5: 1e-6 is 2 of them)
        ulps = 8 * EPS32 * max(1.0, float(np.abs(want).max()))
        assert np.abs(end - want[:, -1]).max() <= max(1e-6, ulps)
        assert np.abs(grid - want).max() <= max(1e-6, ulps)
        # today's torch path is another float32 evaluation: eps32 sqrt(parameters) x size
        tol = EPS32 * np.sqrt(ckpt["parameter_count"]) * float(np.abs(want).max())
        assert np.abs(end - fast.reference(q, f, phi, endpoint=True).numpy()).max() <= tol


CASES = [
    # nx, modes, width, layers, head, phi_scale, batch
    (101, 12, 32, 4, "direct", False, 1),
    (33, 6, 8, 2, "integral", False, 5),
    (64, 16, 16, 3, "integral", True, 3),
    (257, 12, 24, 1, "direct", False, 7),
]


@pytest.mark.parametrize(("nx", "modes", "width", "layers", "head", "phi_scale", "b"), CASES)
def test_random_fno_equal_forward_and_batch_equals_singles(
    nx: int, modes: int, width: int, layers: int, head: str, phi_scale: bool, b: int
) -> None:
    torch.manual_seed(nx + modes)
    model = FNO1d(3, 2, nx, modes, width, layers, head=head, phi_scale=phi_scale)
    model.set_normalisation(
        {"q_mean": torch.tensor([0.5, 0.4, 0.1]), "q_std": torch.tensor([0.4, 0.3, 0.5]),
         "f_mean": torch.tensor([-0.2, 0.1]), "f_std": torch.tensor([1.5, 0.7]),
         "phi_mean": torch.tensor([0.3]), "phi_std": torch.tensor([0.1]),
         "out_scale": torch.tensor([0.2, 0.1, 0.15])}
    )  # fmt: skip
    model.eval()
    fast, ref = FNOInference(model, nx), FNOInference(model, nx, compiled=False)
    assert fast.kernel is not None and ref.kernel is None
    ranges = {"state_min": [-1.0] * 3, "state_max": [1.5] * 3}
    ranges |= {"field_min": [-2.0, -1.0], "field_max": [2.0, 1.0]}
    q, f, phi = inputs(model, nx, b, ranges, seed=nx)
    want = forward(model, q, f, phi)
    tol = EPS32 * np.sqrt(model.parameter_count()) * max(1.0, float(np.abs(want).max()))
    for endpoint in (True, False):
        got = fast(q, f, phi, endpoint).numpy()
        old = ref(q, f, phi, endpoint).numpy()
        expect = want[:, -1] if endpoint else want
        assert got.shape == expect.shape
        assert np.abs(got - expect).max() <= tol
        assert np.abs(got - old).max() <= tol
        singles = np.concatenate(
            [fast(q[i : i + 1], f[i : i + 1], phi[i : i + 1], endpoint).numpy() for i in range(b)]
        )
        assert np.abs(got - singles).max() <= tol
    # the tolerance tells apart a model with one weight changed
    with torch.no_grad():
        model.proj2.bias.add_(1e-3)
    assert np.abs(FNOInference(model, nx)(q, f, phi, True).numpy() - want[:, -1]).max() > tol


def test_predictor_runs_the_kernel_and_matches_the_torch_path() -> None:
    system, controller = make_system("unicycle"), make_controller("pomet")
    pred = NeuralPredictor(system, controller, Delays((0.25, 0.6), 1e-3), "fno")
    assert all(isinstance(f, FNOInference) and f.kernel is not None for f in pred.fast)
    rng = np.random.default_rng(4)
    b, k = 10, 700
    x = rng.uniform(0.5, 1.2, (b, 3))
    hist = rng.uniform(-1.0, 1.0, (b, pred.delays.max_steps, 2))
    p_new, w_new = pred.predict_batch(x, k, hist, windows=True)
    singles = np.stack(
        [pred.predict_batch(x[i : i + 1], k, hist[i : i + 1])[0][0] for i in range(b)]
    )
    for fast in pred.fast:
        assert isinstance(fast, FNOInference)
        fast.kernel = None
    p_old, w_old = pred.predict_batch(x, k, hist, windows=True)
    assert p_new.shape == (b, 2, 3) and w_new is not None and w_old is not None
    assert np.abs(p_new - p_old).max() <= 1e-6
    assert np.abs(singles - p_new).max() <= 1e-6
    assert max(np.abs(a - c).max() for a, c in zip(w_new, w_old, strict=True)) <= 1e-6
