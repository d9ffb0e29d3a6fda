"""FNO1d: neuraloperator's default 1-D layout (grid channel, MLP lifting, 4 Fourier blocks with
a linear skip, a channel MLP and soft gating, MLP projection), written channels-last."""

from __future__ import annotations

import math
from typing import Any, cast

import torch
from torch import Tensor, nn
from torch.nn import functional as F  # noqa: N812

from delay_comp_ros.core.neural.operator_model import (
    OperatorModel,
    check_head,
    cumulative_trapezoid,
    grid,
    trapezoid,
)


def dft_matrices(nx: int, modes: int, dtype: torch.dtype = torch.float32) -> tuple[Tensor, Tensor]:
    """Real matrices of the truncated rfft (norm='forward') and of its inverse.

    forward (2K, NX): rows cos then -sin, divided by NX, so ``forward @ x`` stacks (Re, Im) of
    rfft(x, norm='forward')[:K]; inverse (NX, 2K) rebuilds irfft(·, n=NX, norm='forward') of a
    spectrum that is zero above mode K-1.
    """
    k = torch.arange(modes, dtype=torch.float64).reshape(-1, 1)
    x = torch.arange(nx, dtype=torch.float64).reshape(1, -1)
    ang = 2.0 * math.pi * k * x / nx
    fwd = torch.cat([torch.cos(ang), -torch.sin(ang)], 0) / nx
    weight = torch.full((modes, 1), 2.0, dtype=torch.float64)
    weight[0] = 1.0
    if nx % 2 == 0 and modes - 1 == nx // 2:
        weight[-1] = 1.0
    inv = torch.cat([weight * torch.cos(ang), -weight * torch.sin(ang)], 0).T
    return fwd.to(dtype), inv.to(dtype)


class SpectralConv1d(nn.Module):
    """Fourier layer: keep the lowest ``modes`` rfft coefficients, mix channels per mode."""

    def __init__(self, width: int, modes: int) -> None:
        super().__init__()
        self.width, self.modes = width, modes
        scale = (2.0 / (2 * width)) ** 0.5
        self.w_re = nn.Parameter(scale * torch.randn(modes, width, width))
        self.w_im = nn.Parameter(scale * torch.randn(modes, width, width))
        self.bias = nn.Parameter(torch.zeros(width))
        self._cache: dict[tuple[int, torch.dtype, torch.device], tuple[Tensor, Tensor]] = {}

    def matrices(self, nx: int, like: Tensor) -> tuple[Tensor, Tensor]:
        """DFT matrices for nx points, cached per (nx, dtype, device)."""
        key = (nx, like.dtype, like.device)
        if key not in self._cache:
            fwd, inv = dft_matrices(nx, self.modes, like.dtype)
            self._cache[key] = (fwd.to(like.device), inv.to(like.device))
        return self._cache[key]

    def block_weight(self) -> Tensor:
        """(K, 2C, 2C) real form of the complex mixing: [re, im] @ W = [re', im']."""
        top = torch.cat([self.w_re, self.w_im], 2)
        bottom = torch.cat([-self.w_im, self.w_re], 2)
        return torch.cat([top, bottom], 1)

    def forward(self, x: Tensor, spectral: str = "matmul") -> Tensor:
        """x (B, NX, C) -> (B, NX, C); spectral='fft' (reference) or 'matmul' (fast, exact)."""
        nx = x.shape[1]
        if spectral == "fft":
            xf = torch.fft.rfft(x, dim=1, norm="forward")[:, : self.modes]
            w = torch.complex(self.w_re, self.w_im)
            yf = torch.einsum("bkc,kcd->bkd", xf, w)
            return torch.fft.irfft(yf, n=nx, dim=1, norm="forward") + self.bias
        fwd, inv = self.matrices(nx, x)
        xs = torch.matmul(fwd, x)  # (B, 2K, C)
        k = self.modes
        z = torch.cat([xs[:, :k], xs[:, k:]], 2).transpose(0, 1)  # (K, B, 2C)
        ys = torch.bmm(z, self.block_weight()).transpose(0, 1)  # (B, K, 2C)
        ys = torch.cat([ys[..., : self.width], ys[..., self.width :]], 1)  # (B, 2K, C)
        return torch.matmul(inv, ys) + self.bias


class FNOBlock(nn.Module):
    """Spectral conv + linear skip, GELU, channel MLP + soft-gated skip."""

    def __init__(self, width: int, modes: int, mlp_ratio: float = 0.5) -> None:
        super().__init__()
        hidden = int(round(width * mlp_ratio))
        self.spectral = SpectralConv1d(width, modes)
        self.skip = nn.Linear(width, width, bias=False)
        self.mlp1 = nn.Linear(width, hidden)
        self.mlp2 = nn.Linear(hidden, width)
        self.gate = nn.Parameter(torch.ones(width))

    def forward(self, x: Tensor, last: bool, spectral: str = "matmul") -> Tensor:
        y = F.gelu(self.spectral(x, spectral) + self.skip(x))
        y = self.mlp2(F.gelu(self.mlp1(y))) + self.gate * x
        return y if last else F.gelu(y)


def phi_factor(phi: Tensor, phi_mean: Tensor, on: bool) -> Tensor:
    """(B, 1, 1) window length over the training mean (``phi_scale``), or 1: with it the
    integral head's g is the rate of change per unit time, whatever the window's length."""
    if not on:
        return torch.ones(1, 1, 1, dtype=phi.dtype, device=phi.device)
    return (phi.reshape(-1, 1, 1) / phi_mean).to(phi.dtype)


def fno_output(
    q: Tensor, g: Tensor, out_scale: Tensor, factor: Tensor | None, endpoint: bool
) -> Tensor:
    """P from the network output g (B, NX, n): direct head (``factor`` None) Q + s scale g(s),
    integral head Q + scale factor int_0^s g; (B, n) = P(1) if endpoint (the direct head's g
    then needs only its last point)."""
    if factor is not None:
        scale = out_scale * factor
        if endpoint:
            return q + scale[:, 0] * trapezoid(g)
        return q.unsqueeze(1) + scale * cumulative_trapezoid(g)
    if endpoint:
        return q + out_scale * g[:, 0]
    s = grid(g.shape[1], g.dtype).to(g.device).reshape(1, -1, 1)
    return q.unsqueeze(1) + s * out_scale * g


class FNO1d(OperatorModel):
    """Fourier neural operator on the window grid (paper: 12 modes, width 32, 4 layers)."""

    kind = "fno"

    def __init__(
        self,
        n: int,
        c: int,
        nx: int = 101,
        modes: int = 12,
        width: int = 32,
        layers: int = 4,
        head: str = "direct",
        phi_scale: bool = False,
    ) -> None:
        super().__init__(n, c, nx)
        check_head(head)
        if phi_scale and head != "integral":
            raise ValueError("phi_scale needs the integral head")
        self.modes, self.width, self.layers, self.head = modes, width, layers, head
        self.phi_scale = bool(phi_scale)
        kept = modes // 2 + 1  # neuraloperator's n_modes counts +/- frequencies of the rfft
        in_ch = n + c + 1 + 1  # Q, fields, phi, grid coordinate
        self.lift1 = nn.Linear(in_ch, 2 * width)
        self.lift2 = nn.Linear(2 * width, width)
        self.blocks = nn.ModuleList(FNOBlock(width, kept) for _ in range(layers))
        self.proj1 = nn.Linear(width, 2 * width)
        self.proj2 = nn.Linear(2 * width, n)
        self.spectral = "matmul"

    def config(self) -> dict[str, Any]:
        return {
            "n": self.n,
            "c": self.c,
            "nx": self.nx,
            "modes": self.modes,
            "width": self.width,
            "layers": self.layers,
            **({"head": self.head} if self.head != "direct" else {}),
            **({"phi_scale": True} if self.phi_scale else {}),
        }

    def forward(self, q: Tensor, fields: Tensor, phi: Tensor) -> Tensor:
        """P_i on the grid with P_i(0) = q: direct head Q + s g(s), integral head
        Q + int_0^s g (the network gives the derivative field, so kinks of P cost no modes),
        times phi / mean phi with ``phi_scale`` (windows of any length)."""
        return fno_output(q, self.raw(q, fields, phi), self.out_scale, self.factor(phi), False)

    def factor(self, phi: Tensor) -> Tensor | None:
        """The integral head's factor (:func:`phi_factor`), None for the direct head."""
        if self.head == "direct":
            return None
        return phi_factor(phi, self.phi_mean, self.phi_scale)

    def features(self, q: Tensor, fields: Tensor, phi: Tensor) -> Tensor:
        """Channels-last input (B, NX, n + c + 2): Q, fields, phi broadcast, grid."""
        qn, fn, pn = self.normalise(q, fields, phi)
        b, nx = fields.shape[0], fields.shape[1]
        s = grid(nx, fields.dtype).to(fields.device).reshape(1, nx, 1).expand(b, nx, 1)
        return torch.cat(
            [qn.unsqueeze(1).expand(b, nx, self.n), fn, pn.unsqueeze(1).expand(b, nx, 1), s], 2
        )

    def raw(self, q: Tensor, fields: Tensor, phi: Tensor) -> Tensor:
        x = self.lift2(F.gelu(self.lift1(self.features(q, fields, phi))))
        for i, block in enumerate(self.blocks):
            x = block(x, i == self.layers - 1, self.spectral)
        return self.proj2(F.gelu(self.proj1(x)))

    def parameter_count(self) -> int:
        spectral = sum(cast(FNOBlock, b).spectral.w_im.numel() for b in self.blocks)
        return super().parameter_count() - spectral


def widen_fields(model: FNO1d, c: int, f_mean: Tensor, f_std: Tensor) -> FNO1d:
    """The FNO with input channels appended up to c: the lifting layer's weights of the new
    channels are zero, so it computes what ``model`` does; their normalisation is
    (f_mean, f_std) (c - model.c values each). Every other weight and buffer is copied."""
    extra = c - model.c
    if extra < 0 or tuple(f_mean.shape) != (extra,) or tuple(f_std.shape) != (extra,):
        raise ValueError(f"widen: {model.c} -> {c} channels with {tuple(f_mean.shape)} stats")
    wide = FNO1d(**{**model.config(), "c": c})
    state = {k: v.clone() for k, v in model.state_dict().items()}
    w = state["lift1.weight"]  # (2W, n + c + 2): Q, fields, phi, grid
    at = model.n + model.c
    state["lift1.weight"] = torch.cat([w[:, :at], w.new_zeros(w.shape[0], extra), w[:, at:]], 1)
    state["f_mean"] = torch.cat([state["f_mean"], f_mean.to(w.dtype)])
    state["f_std"] = torch.cat([state["f_std"], f_std.to(w.dtype)])
    wide.load_state_dict(state, strict=True)
    wide.spectral = model.spectral
    return wide
