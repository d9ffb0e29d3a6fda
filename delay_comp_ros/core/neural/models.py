"""Neural predictor operators in plain torch: FNO1d, the paper's DeepONet, a compact DeepONet.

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

import math
from typing import Any, cast

import torch
from torch import Tensor, nn
from torch.nn import functional as F  # noqa: N812

KINDS = ("fno", "deeponet", "deeponet_compact")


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


# ---------------------------------------------------------------------------------------------
# FNO1d: neuraloperator's default 1-D layout (grid channel, MLP lifting, 4 Fourier blocks with a
# linear skip, a channel MLP and soft gating, MLP projection), written channels-last.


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


#: output heads: "direct" P = Q + s g(s); "integral" P = Q + int_0^s g (no extra parameters)
HEADS = ("direct", "integral")


def phi_factor(phi: Tensor, phi_mean: Tensor, on: bool) -> Tensor:
    """(B, 1, 1) window length over the training mean (``phi_scale``), or 1: with it the
    integral head's g is the rate of change per unit time, whatever the window's length."""
    if not on:
        return torch.ones(1, 1, 1, dtype=phi.dtype, device=phi.device)
    return (phi.reshape(-1, 1, 1) / phi_mean).to(phi.dtype)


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
        if head not in HEADS:
            raise ValueError(f"head {head!r} is not one of {', '.join(HEADS)}")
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
        if self.head == "direct":
            return super().forward(q, fields, phi)
        scale = self.out_scale * phi_factor(phi, self.phi_mean, self.phi_scale)
        return q.unsqueeze(1) + scale * cumulative_trapezoid(self.raw(q, fields, phi))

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


# ---------------------------------------------------------------------------------------------
# DeepONet of the paper: branch and trunk MLPs of width 32 (Cartesian product over the points of
# every input channel), then a dense head from all (c_in * NX) DeepONet outputs to the n * NX
# output values; its size grows as NX^2 (1,124,824 parameters at NX = 101 with 6 channels).


class DeepONetPaper(OperatorModel):
    """The paper's projected DeepONet; inputs are the same channels as the FNO's."""

    kind = "deeponet"
    points: Tensor

    def __init__(
        self, n: int, c: int, nx: int = 101, width: int = 32, layers: int = 3, head: str = "direct"
    ) -> None:
        super().__init__(n, c, nx)
        if head not in HEADS:
            raise ValueError(f"head {head!r} is not one of {', '.join(HEADS)}")
        self.width, self.layers, self.head = width, layers, head
        self.cin = n + c + 1
        size = self.cin * nx
        self.branch = _mlp([size] + [width] * (layers - 1), nn.ReLU, last_act=False)
        self.trunk = _mlp([1] + [width] * (layers - 1), nn.ReLU, last_act=True)
        self.b0 = nn.Parameter(torch.zeros(1))
        self.head1 = nn.Linear(size, 4 * n * nx)
        self.head2 = nn.Linear(4 * n * nx, n * nx)
        self.register_buffer("points", grid(nx).repeat(self.cin).reshape(-1, 1), persistent=False)

    def config(self) -> dict[str, Any]:
        return {
            "n": self.n,
            "c": self.c,
            "nx": self.nx,
            "width": self.width,
            "layers": self.layers,
            **({"head": self.head} if self.head != "direct" else {}),
        }

    def forward(self, q: Tensor, fields: Tensor, phi: Tensor) -> Tensor:
        """P_i on the grid with P_i(0) = q (direct head Q + s g(s), integral head Q + int g)."""
        if self.head == "direct":
            return super().forward(q, fields, phi)
        return q.unsqueeze(1) + self.out_scale * cumulative_trapezoid(self.raw(q, fields, phi))

    def flat_input(self, q: Tensor, fields: Tensor, phi: Tensor) -> Tensor:
        """(B, cin * NX): channel-major flattening of [Q broadcast, fields, phi]."""
        if fields.shape[1] != self.nx:
            raise ValueError(f"deeponet: grid has {fields.shape[1]} points, model needs {self.nx}")
        qn, fn, pn = self.normalise(q, fields, phi)
        b = fields.shape[0]
        x = torch.cat(
            [qn.unsqueeze(1).expand(b, self.nx, self.n), fn, pn.unsqueeze(1).expand(b, self.nx, 1)],
            2,
        )
        return x.transpose(1, 2).reshape(b, -1)

    def hidden(self, q: Tensor, fields: Tensor, phi: Tensor) -> Tensor:
        """ReLU activations of the head's first layer, (B, 4 n NX). The DeepONet product
        branch @ trunk^T + b0 feeds head1 linearly, so head1 is applied to the trunk once per
        call (a (W, 4 n NX) matrix) instead of to every sample's cin NX outputs: the same
        function and gradients, a fraction of the work at any batch above a few samples."""
        w = self.trunk(self.points).T @ self.head1.weight.T  # (W, 4 n NX)
        bias = self.b0 * self.head1.weight.sum(1) + self.head1.bias
        return F.relu(torch.addmm(bias, self.branch(self.flat_input(q, fields, phi)), w))

    def raw(self, q: Tensor, fields: Tensor, phi: Tensor) -> Tensor:
        out = self.head2(self.hidden(q, fields, phi))
        return out.reshape(-1, self.n, self.nx).transpose(1, 2)


# ---------------------------------------------------------------------------------------------
# Compact DeepONet: a branch MLP reads Q, phi and the fields on a fixed sensor grid and gives p
# coefficients per state; a trunk MLP of s gives p basis functions; P(s) = Q + s (b . t(s)).
# Any output grid works (the trunk is evaluated where asked), inputs are resampled to the sensors.


class DeepONetCompact(OperatorModel):
    """Small DeepONet (about 60 k parameters) with GELU MLPs and a per-state basis."""

    kind = "deeponet_compact"

    def __init__(
        self,
        n: int,
        c: int,
        nx: int = 101,
        width: int = 128,
        depth: int = 3,
        basis: int = 24,
        trunk_width: int = 32,
    ) -> None:
        super().__init__(n, c, nx)
        self.width, self.depth, self.basis, self.trunk_width = width, depth, basis, trunk_width
        size = c * nx + n + 1
        self.branch = _mlp([size] + [width] * (depth - 1) + [n * basis], nn.GELU, last_act=False)
        self.trunk = _mlp([1, trunk_width, trunk_width, basis], nn.GELU, last_act=False)
        self.bias_out = nn.Parameter(torch.zeros(n))

    def config(self) -> dict[str, Any]:
        return {
            "n": self.n,
            "c": self.c,
            "nx": self.nx,
            "width": self.width,
            "depth": self.depth,
            "basis": self.basis,
            "trunk_width": self.trunk_width,
        }

    def coefficients(self, q: Tensor, fields: Tensor, phi: Tensor) -> Tensor:
        """Branch output (B, n, p) from inputs on the sensor grid (resampled if needed)."""
        if fields.shape[1] != self.nx:
            fields = resample_points(fields, self.nx)
        qn, fn, pn = self.normalise(q, fields, phi)
        x = torch.cat([fn.reshape(fn.shape[0], -1), qn, pn], 1)
        return self.branch(x).reshape(-1, self.n, self.basis)

    def raw(self, q: Tensor, fields: Tensor, phi: Tensor) -> Tensor:
        s = grid(fields.shape[1], fields.dtype).to(fields.device).reshape(-1, 1)
        t = self.trunk(s)  # (NX, p)
        return torch.einsum("bjp,xp->bxj", self.coefficients(q, fields, phi), t) + self.bias_out


def _mlp(sizes: list[int], act: type[nn.Module], last_act: bool) -> nn.Sequential:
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


def build_model(kind: str, config: dict[str, Any]) -> OperatorModel:
    """A model of ``kind`` from its config dict (as stored in a checkpoint)."""
    classes: dict[str, type[OperatorModel]] = {
        "fno": FNO1d,
        "deeponet": DeepONetPaper,
        "deeponet_compact": DeepONetCompact,
    }
    if kind not in classes:
        raise ValueError(f"model kind: {kind!r} is not one of {', '.join(KINDS)}")
    return classes[kind](**config)


# ---------------------------------------------------------------------------------------------
# Fast inference: weights folded once (normalisation into the first layer, trunks evaluated,
# DFT matrices precomputed), batch-first 2-D matmuls, and an ``endpoint`` mode that computes only
# P(1) (what the control law needs) instead of the whole trajectory. Same arithmetic as forward.


class FastInference:
    """Base of the folded inference paths; call(q (B,n), fields (B,NX,c), phi (B,))."""

    def __init__(self, model: OperatorModel, nx: int) -> None:
        self.model, self.nx, self.n = model, nx, model.n
        self.out_scale = model.out_scale.detach().clone()

    def __call__(self, q: Tensor, fields: Tensor, phi: Tensor, endpoint: bool) -> Tensor:
        """(B, n) = P(1) if endpoint else (B, NX, n) = P on the grid."""
        raise NotImplementedError


class FNOInference(FastInference):
    """FNO1d with real DFT matrices on ``nx`` points (any nx: the weights are per mode)."""

    def __init__(self, model: FNO1d, nx: int) -> None:
        super().__init__(model, nx)
        with torch.no_grad():
            n, c = model.n, model.c
            w1, b1 = model.lift1.weight.T.clone(), model.lift1.bias.clone()  # (n+c+2, 2W)
            self.w_q = w1[:n] / model.q_std.reshape(-1, 1)
            self.w_f = (w1[n : n + c] / model.f_std.reshape(-1, 1)).contiguous()
            self.w_phi = w1[n + c] / model.phi_std
            s = grid(nx).reshape(-1, 1)
            self.base = (
                s * w1[n + c + 1]
                + b1
                - (model.q_mean / model.q_std) @ w1[:n]
                - (model.f_mean / model.f_std) @ w1[n : n + c]
                - (model.phi_mean / model.phi_std) * w1[n + c]
            ).contiguous()  # (nx, 2W)
            self.lift2 = (model.lift2.weight.T.contiguous(), model.lift2.bias.clone())
            blocks = [cast(FNOBlock, blk) for blk in model.blocks]
            k = blocks[0].spectral.modes
            fwd, inv = dft_matrices(nx, k)
            order = torch.stack([torch.arange(k), torch.arange(k) + k], 1).reshape(-1)
            self.fwd = fwd[order].contiguous()  # interleaved (re_0, im_0, re_1, ...)
            self.inv = inv[:, order].contiguous()
            self.inv_end = self.inv[-1:].contiguous()
            self.blocks: list[tuple[Tensor, ...]] = []
            for blk in blocks:
                sp = blk.spectral
                self.blocks.append(
                    (
                        sp.block_weight().detach().clone(),
                        sp.bias.clone(),
                        blk.skip.weight.T.contiguous(),
                        blk.mlp1.weight.T.contiguous(),
                        blk.mlp1.bias.clone(),
                        blk.mlp2.weight.T.contiguous(),
                        blk.mlp2.bias.clone(),
                        blk.gate.clone(),
                    )
                )
            self.proj1 = (model.proj1.weight.T.contiguous(), model.proj1.bias.clone())
            self.proj2 = (model.proj2.weight.T.contiguous(), model.proj2.bias.clone())
            self.width, self.k = model.width, k
            self.integral = model.head == "integral"
            self.phi_scale, self.phi_mean = model.phi_scale, model.phi_mean.detach().clone()
            w = torch.full((1, nx), 1.0 / (nx - 1))
            w[0, 0] = w[0, -1] = 0.5 / (nx - 1)
            self.trapezoid_weights = w

    def __call__(self, q: Tensor, fields: Tensor, phi: Tensor, endpoint: bool) -> Tensor:
        if q.shape[0] == 1 and endpoint:
            return self.single(q, fields[0], phi)
        b = q.shape[0]
        last_only = endpoint and not self.integral
        const = q @ self.w_q + phi.reshape(-1, 1) * self.w_phi  # (B, 2W)
        x = torch.matmul(fields, self.w_f) + self.base
        x = F.gelu(x + const.unsqueeze(1))
        x = torch.matmul(x, self.lift2[0]) + self.lift2[1]  # (B, NX, W)
        last = len(self.blocks) - 1
        for i, (wb, bias, skip, m1, c1, m2, c2, gate) in enumerate(self.blocks):
            xs = torch.matmul(self.fwd, x).reshape(b, self.k, 1, 2 * self.width)
            ys = torch.matmul(xs, wb).reshape(b, 2 * self.k, self.width)
            if i == last and last_only:
                x = x[:, -1:]
                y = torch.matmul(self.inv_end, ys) + torch.matmul(x, skip) + bias
            else:
                y = torch.matmul(self.inv, ys) + torch.matmul(x, skip) + bias
            y = torch.matmul(F.gelu(torch.matmul(F.gelu(y), m1) + c1), m2) + c2
            y = torch.addcmul(y, gate, x)
            x = y if i == last else F.gelu(y)
        out = torch.matmul(F.gelu(torch.matmul(x, self.proj1[0]) + self.proj1[1]), self.proj2[0])
        out = out + self.proj2[1]
        if self.integral:
            scale = self.out_scale * phi_factor(phi, self.phi_mean, self.phi_scale)
            if endpoint:
                return q + scale[:, 0] * trapezoid(out)
            return q.unsqueeze(1) + scale * cumulative_trapezoid(out)
        if endpoint:
            return q + self.out_scale * out[:, 0]
        s = grid(x.shape[1]).reshape(1, -1, 1)
        return q.unsqueeze(1) + s * self.out_scale * out

    def single(self, q: Tensor, fields: Tensor, phi: Tensor) -> Tensor:
        """P(1) for one sample, (1, n): 2-D matmuls with fused bias adds (fewest kernel calls)."""
        const = torch.addmm(self.base, fields, self.w_f)
        x = F.gelu(const + (q @ self.w_q + phi.reshape(1, 1) * self.w_phi))
        x = torch.addmm(self.lift2[1], x, self.lift2[0])  # (NX, W)
        last = len(self.blocks) - 1
        for i, (wb, bias, skip, m1, c1, m2, c2, gate) in enumerate(self.blocks):
            xs = torch.mm(self.fwd, x).reshape(self.k, 1, 2 * self.width)
            ys = torch.bmm(xs, wb).reshape(2 * self.k, self.width)
            if i == last and not self.integral:
                x = x[-1:]
                y = torch.addmm(torch.addmm(bias, x, skip), self.inv_end, ys)
            else:
                y = torch.addmm(torch.addmm(bias, x, skip), self.inv, ys)
            y = torch.addmm(c2, F.gelu(torch.addmm(c1, F.gelu(y), m1)), m2)
            y = torch.addcmul(y, gate, x)
            x = y if i == last else F.gelu(y)
        h = F.gelu(torch.addmm(self.proj1[1], x, self.proj1[0]))
        if self.integral:  # int_0^1 g = (trapezoid weights . h) proj2 + bias (weights sum to 1)
            h = torch.mm(self.trapezoid_weights, h)
        out = torch.addmm(self.proj2[1], h, self.proj2[0])
        if self.phi_scale:
            return q + self.out_scale * (phi.reshape(1, 1) / self.phi_mean) * out
        return q + self.out_scale * out


class DeepONetPaperInference(FastInference):
    """The paper's DeepONet, folded: the trunk, the branch's last (linear) layer and the
    DeepONet product are one 32 x (4 n NX) matrix before the head's ReLU (the head's first layer
    sees only a rank-32 signal), normalisation and the broadcast channels fold into the first
    branch layer, and only the endpoint rows of the last layer are kept when asked."""

    def __init__(self, model: DeepONetPaper, nx: int) -> None:
        super().__init__(model, nx)
        if nx != model.nx:
            raise ValueError(f"deeponet: grid has {nx} points, model needs {model.nx}")
        d = torch.float64
        with torch.no_grad():
            n, c = model.n, model.c
            lins = [lin for lin in model.branch if isinstance(lin, nn.Linear)]
            w1 = lins[0].weight.T.to(d).reshape(model.cin, nx, -1)  # (channel, point, W)
            qs, fs = model.q_std.to(d), model.f_std.to(d)
            ps = model.phi_std.to(d)
            a_q = w1[:n].sum(1) / qs.reshape(-1, 1)
            w_f = w1[n : n + c] / fs.reshape(-1, 1, 1)  # (c, NX, W)
            a_phi = w1[n + c].sum(0) / ps
            b1 = (
                lins[0].bias.to(d)
                - (model.q_mean.to(d) / qs) @ w1[:n].sum(1)
                - torch.einsum("j,jlw->w", model.f_mean.to(d) / fs, w1[n : n + c])
                - (model.phi_mean.to(d) / ps) * w1[n + c].sum(0)
            )
            self.first = (
                w_f.permute(1, 0, 2).reshape(nx * c, -1).float().contiguous(),
                a_q.float().contiguous(),
                a_phi.float(),
                b1.float(),
            )
            self.middle = [(lin.weight.T.contiguous(), lin.bias.clone()) for lin in lins[1:-1]]
            trunk = model.trunk(model.points).to(d).T  # (W, cin NX)
            h1 = model.head1.weight.T.to(d)  # (cin NX, 4 n NX)
            g = trunk @ h1
            hb = model.b0.to(d) * h1.sum(0) + model.head1.bias.to(d)
            self.single_layer = len(lins) == 1  # then the first layer is the (linear) last one
            if self.single_layer:
                w_last = torch.eye(g.shape[0], dtype=d)
            else:
                w_last = lins[-1].weight.T.to(d)
                hb = hb + lins[-1].bias.to(d) @ g
            self.head1 = ((w_last @ g).float().contiguous(), hb.float())
            self.head2 = (model.head2.weight.T.contiguous(), model.head2.bias.clone())
            self.integral = model.head == "integral"
            rows = torch.arange(n) * nx + nx - 1
            self.head2_end = (
                model.head2.weight[rows].T.contiguous(),
                model.head2.bias[rows].clone(),
            )
            if self.integral:  # int_0^1 g by the trapezoid rule, folded into the last layer
                w = torch.full((nx,), 1.0 / (nx - 1), dtype=d)
                w[0] = w[-1] = 0.5 / (nx - 1)
                w2 = model.head2.weight.to(d).reshape(n, nx, -1)
                b2 = model.head2.bias.to(d).reshape(n, nx)
                self.head2_end = (
                    torch.einsum("l,jlh->hj", w, w2).float().contiguous(),
                    (b2 @ w).float(),
                )

    def __call__(self, q: Tensor, fields: Tensor, phi: Tensor, endpoint: bool) -> Tensor:
        w_f, a_q, a_phi, b1 = self.first
        x = torch.addmm(torch.addmm(b1, q, a_q), fields.reshape(fields.shape[0], -1), w_f)
        x = torch.addcmul(x, phi.reshape(-1, 1), a_phi)
        if not self.single_layer:
            x = F.relu(x)
        for w, c in self.middle:
            x = F.relu(torch.addmm(c, x, w))
        h = F.relu(torch.addmm(self.head1[1], x, self.head1[0]))
        if endpoint:
            return q + self.out_scale * torch.addmm(self.head2_end[1], h, self.head2_end[0])
        out = torch.addmm(self.head2[1], h, self.head2[0]).reshape(-1, self.n, self.nx)
        if self.integral:
            return q.unsqueeze(1) + self.out_scale * cumulative_trapezoid(out.transpose(1, 2))
        s = grid(self.nx).reshape(1, -1, 1)
        return q.unsqueeze(1) + s * self.out_scale * out.transpose(1, 2)


class DeepONetCompactInference(FastInference):
    """Compact DeepONet with the trunk at s = 1 folded into the branch's last layer."""

    def __init__(self, model: DeepONetCompact, nx: int) -> None:
        super().__init__(model, nx)
        with torch.no_grad():
            lins = [lin for lin in model.branch if isinstance(lin, nn.Linear)]
            self.layers = [(lin.weight.T.contiguous(), lin.bias.clone()) for lin in lins]
            t1 = model.trunk(torch.ones(1, 1))[0]  # (p,)
            w, c = lins[-1].weight, lins[-1].bias  # (n p, width), (n p,)
            p = model.basis
            w_end = (w.reshape(model.n, p, -1) * t1.reshape(1, p, 1)).sum(1)  # (n, width)
            c_end = (c.reshape(model.n, p) * t1).sum(1) + model.bias_out
            self.end = (w_end.T.contiguous(), c_end)

    def __call__(self, q: Tensor, fields: Tensor, phi: Tensor, endpoint: bool) -> Tensor:
        model = self.model
        assert isinstance(model, DeepONetCompact)
        if not endpoint:
            with torch.inference_mode():
                return model(q, fields, phi)
        if fields.shape[1] != model.nx:
            fields = resample_points(fields, model.nx)
        qn, fn, pn = model.normalise(q, fields, phi)
        x = torch.cat([fn.reshape(fn.shape[0], -1), qn, pn], 1)
        for w, c in self.layers[:-1]:
            x = F.gelu(torch.addmm(c, x, w))
        return q + self.out_scale * torch.addmm(self.end[1], x, self.end[0])


def fast_inference(model: OperatorModel, nx: int) -> FastInference:
    """The folded inference path of ``model`` on an nx-point grid."""
    model.eval()
    if isinstance(model, FNO1d):
        return FNOInference(model, nx)
    if isinstance(model, DeepONetPaper):
        return DeepONetPaperInference(model, nx)
    if isinstance(model, DeepONetCompact):
        return DeepONetCompactInference(model, nx)
    raise TypeError(f"no fast inference path for {type(model).__name__}")
