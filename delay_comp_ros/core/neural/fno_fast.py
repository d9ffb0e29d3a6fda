"""The FNO's compiled inference path: the folded weights of ``FNOInference`` as float32 arrays,
run by the numba kernel of :mod:`.fno_kernel` with its products through torch's own sgemm."""

from __future__ import annotations

import ctypes
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch
from torch import Tensor

from delay_comp_ros.core.neural.fno_kernel import F32, fno_batch

if TYPE_CHECKING:
    from delay_comp_ros.core.neural.fno_inference import FNOInference


@cache
def sgemm_address() -> int | None:
    """Address of the Fortran ``sgemm_`` in the library torch computes with, or None where
    torch's build does not export it (then the torch path serves)."""
    for lib in sorted((Path(torch.__file__).parent / "lib").glob("libtorch_cpu.*")):
        try:
            fn = ctypes.CDLL(str(lib)).sgemm_
        except (OSError, AttributeError):
            continue
        return ctypes.cast(fn, ctypes.c_void_p).value
    return None


def arr(t: Tensor) -> F32:
    """A float32 C-contiguous copy of a tensor."""
    return np.array(t.detach().cpu().numpy(), dtype=np.float32, order="C")


class FNOFast:
    """One compiled call per batch: q (B, n), fields (B, NX, c), phi (B,) -> P(1) (B, n) or
    P on the grid (B, NX, n); a batch gives each sample what a call with it alone gives (to
    float32 rounding: the products see other sizes)."""

    def __init__(self, ref: FNOInference, address: int) -> None:
        self.address, self.n = address, ref.n
        self.lift = (
            arr(ref.w_q),
            arr(ref.w_f),
            arr(ref.w_phi),
            arr(ref.base),
            arr(ref.lift2[0]),
            arr(ref.lift2[1]),
        )
        self.dft = (arr(ref.fwd), arr(ref.inv))
        self.blocks = tuple(
            np.ascontiguousarray(np.stack([arr(blk[i]) for blk in ref.blocks])) for i in range(8)
        )
        self.proj = tuple(arr(t) for t in (*ref.proj1, *ref.proj2))
        self.head = (
            arr(ref.out_scale),
            arr(ref.trapezoid_weights[0]),
            np.float32(ref.phi_mean.item()),
            bool(ref.integral),
            bool(ref.phi_scale),
        )
        nx, c = ref.base.shape[0], ref.w_f.shape[0]
        self.run(
            np.zeros((1, self.n), np.float32),
            np.zeros((1, nx, c), np.float32),
            np.ones(1, np.float32),
            True,
        )  # compiles (or loads) the kernel now

    def run(self, q: F32, fields: F32, phi: F32, endpoint: bool) -> F32:
        """The kernel on float32 arrays: (B, n) if endpoint else (B, NX, n)."""
        b, nx = fields.shape[0], fields.shape[1]
        out = np.empty((b, 1 if endpoint else nx, self.n), np.float32)
        fno_batch(
            self.address,
            q,
            fields,
            phi,
            self.lift,
            self.dft,
            self.blocks,
            self.proj,
            self.head,
            endpoint,
            out,
        )
        return out[:, 0] if endpoint else out

    def __call__(self, q: Tensor, fields: Tensor, phi: Tensor, endpoint: bool) -> Tensor:
        b = fields.shape[0]
        qa = np.ascontiguousarray(q.detach().numpy().reshape(b, -1), dtype=np.float32)
        fa = np.ascontiguousarray(fields.detach().numpy(), dtype=np.float32)
        pa = np.ascontiguousarray(phi.detach().numpy().reshape(-1), dtype=np.float32)
        if pa.shape[0] != b:  # one window length for the batch
            pa = np.repeat(pa, b)
        return torch.from_numpy(self.run(qa, fa, pa, endpoint))
