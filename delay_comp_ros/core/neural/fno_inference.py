"""FNO1d folded for inference: normalisation in the first layer, real DFT matrices on any grid;
the compiled kernel of :mod:`.fno_fast` by default, the torch forward (one for a batch, matmul
then add; one for a sample's endpoint, fused addmm) as the reference and the fallback."""

from __future__ import annotations

from typing import cast

import torch
from torch import Tensor
from torch.nn import functional as F  # noqa: N812

from delay_comp_ros.core.neural.fno import FNO1d, FNOBlock, dft_matrices, fno_output, phi_factor
from delay_comp_ros.core.neural.fno_fast import FNOFast, sgemm_address
from delay_comp_ros.core.neural.operator_model import FastInference, grid


class BatchedOps:
    """Affine maps on batch-first tensors (B, NX, C): a matmul, then the bias added."""

    @staticmethod
    def affine(bias: Tensor, x: Tensor, w: Tensor) -> Tensor:
        """x @ w + bias."""
        return torch.matmul(x, w) + bias

    @staticmethod
    def mix(bias: Tensor, x: Tensor, skip: Tensor, inv: Tensor, ys: Tensor) -> Tensor:
        """inv @ ys + x @ skip + bias: the inverse DFT of the mixed modes plus the skip."""
        return torch.matmul(inv, ys) + torch.matmul(x, skip) + bias


class FusedOps:
    """Affine maps on one sample's 2-D tensors (NX, C), fused addmm (fewest kernel calls)."""

    @staticmethod
    def affine(bias: Tensor, x: Tensor, w: Tensor) -> Tensor:
        """bias + x @ w in one call."""
        return torch.addmm(bias, x, w)

    @staticmethod
    def mix(bias: Tensor, x: Tensor, skip: Tensor, inv: Tensor, ys: Tensor) -> Tensor:
        """(bias + x @ skip) + inv @ ys in two calls."""
        return torch.addmm(torch.addmm(bias, x, skip), inv, ys)


Ops = type[BatchedOps] | type[FusedOps]


class FNOInference(FastInference):
    """FNO1d with real DFT matrices on ``nx`` points (any nx: the weights are per mode); calls
    run the compiled kernel (``compiled``, where torch exports its sgemm), else ``reference``."""

    def __init__(self, model: FNO1d, nx: int, compiled: bool = True) -> None:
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
        address = sgemm_address() if compiled else None
        self.kernel = FNOFast(self, address) if address is not None else None

    def __call__(self, q: Tensor, fields: Tensor, phi: Tensor, endpoint: bool) -> Tensor:
        if self.kernel is not None:
            return self.kernel(q, fields, phi, endpoint)
        return self.reference(q, fields, phi, endpoint)

    def reference(self, q: Tensor, fields: Tensor, phi: Tensor, endpoint: bool) -> Tensor:
        """The torch forward of the folded weights (the path the kernel is checked against)."""
        if q.shape[0] == 1 and endpoint:
            return self.single(q, fields[0], phi)
        h = self.hidden(BatchedOps, q, fields, phi, endpoint and not self.integral)
        out = BatchedOps.affine(self.proj2[1], h, self.proj2[0])
        factor = phi_factor(phi, self.phi_mean, self.phi_scale) if self.integral else None
        return fno_output(q, out, self.out_scale, factor, endpoint)

    def single(self, q: Tensor, fields: Tensor, phi: Tensor) -> Tensor:
        """P(1) for one sample, (1, n), from its fields (NX, c): 2-D fused calls throughout."""
        h = self.hidden(FusedOps, q, fields, phi, not self.integral)
        if not self.integral:
            return q + self.out_scale * FusedOps.affine(self.proj2[1], h, self.proj2[0])
        # int_0^1 g = (trapezoid weights . h) proj2 + bias (the weights sum to 1)
        h = torch.mm(self.trapezoid_weights, h)
        factor = phi_factor(phi, self.phi_mean, self.phi_scale)
        out = FusedOps.affine(self.proj2[1], h, self.proj2[0])
        return q + (self.out_scale * factor)[:, 0] * out

    def hidden(self, ops: Ops, q: Tensor, fields: Tensor, phi: Tensor, last_only: bool) -> Tensor:
        """The FNO up to the projection's hidden layer, (..., NX, 2W) (NX = 1 with
        ``last_only``: the last block's inverse DFT and everything after it at s = 1 only)."""
        lead = fields.shape[:-2]
        const = q @ self.w_q + phi.reshape(-1, 1) * self.w_phi  # (B, 2W)
        x = F.gelu(ops.affine(self.base, fields, self.w_f) + const.reshape(*lead, 1, -1))
        x = ops.affine(self.lift2[1], x, self.lift2[0])  # (..., NX, W)
        last = len(self.blocks) - 1
        for i, (wb, bias, skip, m1, c1, m2, c2, gate) in enumerate(self.blocks):
            xs = torch.matmul(self.fwd, x).reshape(*lead, self.k, 1, 2 * self.width)
            ys = torch.matmul(xs, wb).reshape(*lead, 2 * self.k, self.width)
            inv = self.inv
            if i == last and last_only:
                x, inv = x[..., -1:, :], self.inv_end
            y = ops.mix(bias, x, skip, inv, ys)
            y = ops.affine(c2, F.gelu(ops.affine(c1, F.gelu(y), m1)), m2)
            y = torch.addcmul(y, gate, x)
            x = y if i == last else F.gelu(y)
        return F.gelu(ops.affine(self.proj1[1], x, self.proj1[0]))
