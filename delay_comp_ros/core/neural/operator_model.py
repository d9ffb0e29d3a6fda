"""The operator interface every predictor network shares: grid, integrals, normalisation, output.

Every model maps the operator inputs of SPEC §3 to the predicted trajectory on its grid:

    q      (B, n)        the initial state Q of the window (X_k for P_1, P_{i-1}(1) for P_i)
    fields (B, NX, c)    the in-flight inputs U_i..U_m on the window, then the time-feature
                         channels along the window (i >= 2), sampled on the grid s_l = l / (NX - 1)
    phi    (B,)          the window length D_i - D_{i-1} in seconds
    ->     (B, NX, n)    P_i(s_l)

Inputs are normalised inside the model (buffers set from the training data) and the output is
``P(s) = Q + s * scale * g(s)``, so P_i(0) = Q holds by construction whatever the weights.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor, nn

#: output heads: "direct" P = Q + s g(s); "integral" P = Q + int_0^s g (no extra parameters)
HEADS = ("direct", "integral")


def grid(nx: int, dtype: torch.dtype = torch.float32) -> Tensor:
    """The model grid s_l = l / (nx - 1), l = 0..nx-1."""
    return torch.linspace(0.0, 1.0, nx, dtype=dtype)


def cumulative_trapezoid(g: Tensor) -> Tensor:
    """Integral from s = 0 of g (B, NX, n) on the unit grid, by the trapezoid rule (0 at s = 0)."""
    h = 1.0 / (g.shape[1] - 1)
    inc = 0.5 * h * (g[:, 1:] + g[:, :-1])
    return torch.cat([torch.zeros_like(g[:, :1]), torch.cumsum(inc, dim=1)], dim=1)


def trapezoid(g: Tensor) -> Tensor:
    """Integral over the unit grid of g (B, NX, n), (B, n)."""
    h = 1.0 / (g.shape[1] - 1)
    return h * (g.sum(dim=1) - 0.5 * (g[:, 0] + g[:, -1]))


def check_head(head: str) -> None:
    """ValueError unless ``head`` is one of HEADS."""
    if head not in HEADS:
        raise ValueError(f"head {head!r} is not one of {', '.join(HEADS)}")


class OperatorModel(nn.Module):
    """Shared input normalisation and the structural P(0) = Q output map."""

    kind = "operator"
    q_mean: Tensor
    q_std: Tensor
    f_mean: Tensor
    f_std: Tensor
    phi_mean: Tensor
    phi_std: Tensor
    out_scale: Tensor

    def __init__(self, n: int, c: int, nx: int) -> None:
        super().__init__()
        self.n, self.c, self.nx = n, c, nx
        self.register_buffer("q_mean", torch.zeros(n))
        self.register_buffer("q_std", torch.ones(n))
        self.register_buffer("f_mean", torch.zeros(c))
        self.register_buffer("f_std", torch.ones(c))
        self.register_buffer("phi_mean", torch.zeros(1))
        self.register_buffer("phi_std", torch.ones(1))
        self.register_buffer("out_scale", torch.ones(n))

    def config(self) -> dict[str, Any]:
        """Constructor arguments (plain types), enough to rebuild the model."""
        raise NotImplementedError

    def set_normalisation(self, stats: dict[str, Tensor]) -> None:
        """Copy normalisation statistics (keys as the buffers) into the model."""
        for key, value in stats.items():
            getattr(self, key).copy_(torch.as_tensor(value, dtype=torch.float32))

    def normalise(self, q: Tensor, fields: Tensor, phi: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """Standardised (q, fields, phi)."""
        qn = (q - self.q_mean) / self.q_std
        fn = (fields - self.f_mean) / self.f_std
        pn = (phi.reshape(-1, 1) - self.phi_mean) / self.phi_std
        return qn, fn, pn

    def raw(self, q: Tensor, fields: Tensor, phi: Tensor) -> Tensor:
        """Network output g on the grid, (B, NX, n), before the output map."""
        raise NotImplementedError

    def forward(self, q: Tensor, fields: Tensor, phi: Tensor) -> Tensor:
        """P_i on the grid, (B, NX, n), with P_i(0) = q exactly."""
        nx = fields.shape[1]
        s = grid(nx, fields.dtype).to(fields.device).reshape(1, nx, 1)
        return q.unsqueeze(1) + s * self.out_scale * self.raw(q, fields, phi)

    def parameter_count(self) -> int:
        """Trainable parameters, each complex weight counted once."""
        return sum(p.numel() for p in self.parameters())


class FastInference:
    """Base of the folded inference paths; call(q (B,n), fields (B,NX,c), phi (B,))."""

    def __init__(self, model: OperatorModel, nx: int) -> None:
        self.model, self.nx, self.n = model, nx, model.n
        self.out_scale = model.out_scale.detach().clone()

    def __call__(self, q: Tensor, fields: Tensor, phi: Tensor, endpoint: bool) -> Tensor:
        """(B, n) = P(1) if endpoint else (B, NX, n) = P on the grid."""
        raise NotImplementedError


def mlp(sizes: list[int], act: type[nn.Module], last_act: bool) -> nn.Sequential:
    """Linear layers of the given sizes with ``act`` between them (and after the last one)."""
    mods: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        mods.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2 or last_act:
            mods.append(act())
    return nn.Sequential(*mods)


def resample_points(fields: Tensor, nx: int) -> Tensor:
    """Resample grid values (B, NX', c) to nx grid points by zero-order hold (same convention
    as :func:`delay_comp_ros.core.neural.grids.zoh_indices`)."""
    src = fields.shape[1]
    idx = torch.clamp(torch.floor(grid(nx, torch.float64) * (src - 1) + 1e-9).long(), 0, src - 1)
    return fields[:, idx]
