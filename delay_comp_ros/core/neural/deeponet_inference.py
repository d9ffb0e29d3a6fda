"""The DeepONets folded for inference: trunks evaluated once, normalisation folded into the
first branch layer, and only the endpoint rows of the last layer kept when P(1) is asked."""

from __future__ import annotations

import torch
from torch import Tensor, nn
from torch.nn import functional as F  # noqa: N812

from delay_comp_ros.core.neural.deeponet import DeepONetCompact, DeepONetPaper
from delay_comp_ros.core.neural.operator_model import (
    FastInference,
    cumulative_trapezoid,
    grid,
    resample_points,
)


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
