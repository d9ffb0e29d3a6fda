"""DeepONets: the paper's projected one and a compact one with a per-state basis.

The paper's: branch and trunk MLPs of width 32 (Cartesian product over the points of every
input channel), then a dense head from all (c_in * NX) DeepONet outputs to the n * NX output
values; its size grows as NX^2 (1,124,824 parameters at NX = 101 with 6 channels). The compact
one: a branch MLP reads Q, phi and the fields on a fixed sensor grid and gives p coefficients
per state; a trunk MLP of s gives p basis functions; P(s) = Q + s (b . t(s)). Any output grid
works (the trunk is evaluated where asked), inputs are resampled to the sensors.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor, nn
from torch.nn import functional as F  # noqa: N812

from delay_comp_ros.core.neural.operator_model import (
    OperatorModel,
    check_head,
    cumulative_trapezoid,
    grid,
    mlp,
    resample_points,
)


class DeepONetPaper(OperatorModel):
    """The paper's projected DeepONet; inputs are the same channels as the FNO's."""

    kind = "deeponet"
    points: Tensor

    def __init__(
        self, n: int, c: int, nx: int = 101, width: int = 32, layers: int = 3, head: str = "direct"
    ) -> None:
        super().__init__(n, c, nx)
        check_head(head)
        self.width, self.layers, self.head = width, layers, head
        self.cin = n + c + 1
        size = self.cin * nx
        self.branch = mlp([size] + [width] * (layers - 1), nn.ReLU, last_act=False)
        self.trunk = mlp([1] + [width] * (layers - 1), nn.ReLU, last_act=True)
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
        self.branch = mlp([size] + [width] * (depth - 1) + [n * basis], nn.GELU, last_act=False)
        self.trunk = mlp([1, trunk_width, trunk_width, basis], nn.GELU, last_act=False)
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
