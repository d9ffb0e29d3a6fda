"""Model arithmetic: parameter counts, the two spectral paths, the folded inference paths."""

from __future__ import annotations

import pytest
import torch

from delay_comp_ros.core.neural.models import (
    DeepONetCompact,
    DeepONetPaper,
    FNO1d,
    OperatorModel,
    build_model,
    fast_inference,
)


def _randomised(model: OperatorModel, seed: int) -> OperatorModel:
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in model.parameters():
            p.add_(0.05 * torch.randn(p.shape, generator=g))
        model.set_normalisation(
            {
                "q_mean": torch.tensor([1.0, 0.9, 1.1]),
                "q_std": torch.tensor([0.3, 0.2, 0.4]),
                "f_mean": torch.linspace(-0.2, 0.2, model.c),
                "f_std": torch.linspace(0.5, 1.5, model.c),
                "phi_mean": torch.tensor([0.3]),
                "phi_std": torch.tensor([1.0]),
                "out_scale": torch.tensor([0.2, 0.1, 0.3]),
            }
        )
    return model.eval()


def _inputs(b: int, nx: int, c: int, seed: int = 0) -> tuple[torch.Tensor, ...]:
    g = torch.Generator().manual_seed(seed)
    return (
        torch.randn(b, 3, generator=g),
        torch.randn(b, nx, c, generator=g),
        torch.full((b,), 0.35),
    )


def test_parameter_counts_match_the_paper() -> None:
    assert FNO1d(3, 2).parameter_count() == 42_211  # neuraloperator's count, complex weights once
    assert FNO1d(3, 3).parameter_count() == 42_275  # P_2: two time channels instead of U_1
    assert FNO1d(3, 2, head="integral").parameter_count() == 42_211  # the head adds none
    assert DeepONetPaper(3, 2).parameter_count() == 1_124_824
    assert DeepONetCompact(3, 2).parameter_count() < 60_000


def test_fft_and_matmul_spectral_paths_agree() -> None:
    model = _randomised(FNO1d(3, 3), 1)
    for nx in (64, 101, 257):
        q, f, phi = _inputs(2, nx, 3)
        with torch.no_grad():
            model.spectral = "fft"
            a = model(q, f, phi)
            model.spectral = "matmul"
            b = model(q, f, phi)
        assert torch.allclose(a, b, atol=2e-6), (nx, (a - b).abs().max())


@pytest.mark.parametrize(
    ("kind", "opts"),
    [
        ("fno", {}),
        ("fno", {"head": "integral"}),
        ("deeponet", {}),
        ("deeponet", {"layers": 2}),
        ("deeponet", {"layers": 4}),
        ("deeponet_compact", {}),
    ],
)
def test_fast_inference_is_the_same_function(kind: str, opts: dict) -> None:
    model = _randomised(build_model(kind, {"n": 3, "c": 3, "nx": 101, **opts}), 2)
    fast = fast_inference(model, 101)
    for b in (1, 3):
        q, f, phi = _inputs(b, 101, 3, seed=b)
        with torch.inference_mode():
            ref = model(q, f, phi)
            full = fast(q, f, phi, endpoint=False)
            end = fast(q, f, phi, endpoint=True)
        scale = ref.abs().max()
        assert torch.allclose(full, ref, atol=1e-5 * scale), (kind, b, (full - ref).abs().max())
        assert torch.allclose(end, ref[:, -1], atol=1e-5 * scale), (
            kind,
            b,
            (end - ref[:, -1]).abs().max(),
        )
        assert torch.equal(ref[:, 0], q)  # P(0) = Q by construction


def test_fno_serves_other_grids() -> None:
    model = _randomised(FNO1d(3, 2), 3)
    q, f, phi = _inputs(1, 101, 2)
    fine = f.repeat_interleave(2, dim=1)[:, :201]
    with torch.inference_mode():
        a = fast_inference(model, 101)(q, f, phi, True)
        b = fast_inference(model, 201)(q, fine, phi, True)
    assert torch.isfinite(b).all() and (a - b).abs().max() < 0.5 * a.abs().max()
    with pytest.raises(ValueError, match="grid has 201 points, model needs 101"):
        fast_inference(DeepONetPaper(3, 2), 201)
