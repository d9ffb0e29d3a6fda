"""Compiled (numba) FNO1d forward in float32: the matrix products go to the BLAS sgemm that
torch links (its address passed in), the activations, biases and skips are compiled loops, and
a batch of B samples is one set of products over its NX x B grid-major rows."""

from __future__ import annotations

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic
from numpy.typing import NDArray

F32 = NDArray[np.float32]

_HALF, _ONE, _FOUR = np.float32(0.5), np.float32(1.0), np.float32(4.0)
_SQRT1_2 = np.float32(0.7071067811865476)
#: erf on [-4, 4] as x p(x^2) / q(x^2) (a float32 rational fit; beyond, erf is +/-1 in float32)
_A = tuple(
    np.float32(v)
    for v in (
        -1.60960333262415e-02,
        -2.95459980854025e-03,
        -7.34990630326855e-04,
        -5.69250639462346e-05,
        -2.10102402082508e-06,
        2.77068142495902e-08,
        -2.72614225801306e-10,
    )
)
_B = tuple(
    np.float32(v)
    for v in (
        -1.42647390514189e-02,
        -7.37332916720468e-03,
        -1.68282697438203e-03,
        -2.13374055278905e-04,
        -1.45660718464996e-05,
    )
)
A1, A3, A5, A7, A9, A11, A13 = _A
B0, B2, B4, B6, B8 = _B
#: fastmath lets the compiler contract and reorder float32 sums (the tolerance of two float32
#: paths); the numpy error model keeps the loops free of Python's division checks
JIT = numba.njit(cache=True, fastmath=True, error_model="numpy")
JIT_INLINE = numba.njit(cache=True, fastmath=True, error_model="numpy", inline="always")


@JIT_INLINE
def gelu(v: np.float32) -> np.float32:  # pragma: no cover - compiled
    """v Phi(v), erf by the rational fit (branch-free, so loops of it vectorise)."""
    x = v * _SQRT1_2
    x = _FOUR if x > _FOUR else x
    x = -_FOUR if x < -_FOUR else x
    x2 = x * x
    p = ((((((x2 * A13 + A11) * x2 + A9) * x2 + A7) * x2 + A5) * x2 + A3) * x2 + A1) * x
    q = (((x2 * B8 + B6) * x2 + B4) * x2 + B2) * x2 + B0
    return _HALF * v * (_ONE + p / q)


@intrinsic
def _call_sgemm(  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    typingctx, addr, ta, tb, m, n, k, alpha, a, lda, b, ldb, beta, c, ldc
):
    """Fortran sgemm_ at ``addr`` called with its 13 pointers (given as integers)."""
    sig = types.void(types.int64, *([types.uintp] * 13))

    def codegen(context, builder, signature, values):  # type: ignore[no-untyped-def]
        i8p = ir.IntType(8).as_pointer()
        fn = builder.inttoptr(values[0], ir.FunctionType(ir.VoidType(), [i8p] * 13).as_pointer())
        builder.call(fn, [builder.inttoptr(v, i8p) for v in values[1:]])
        return context.get_dummy_value()

    return sig, codegen


@JIT_INLINE
def gemm(
    addr: int, work: F32, a: F32, b: F32, c: F32, beta: np.float32
) -> None:  # pragma: no cover
    """c = a @ b + beta c for row-major contiguous a (M, K), b (K, N), c (M, N): column-major
    sgemm of the transposes (c^T = b^T a^T). ``work`` holds the scalars sgemm reads by pointer."""
    m, k, n = a.shape[0], a.shape[1], b.shape[1]
    iw = work.view(np.int32)
    iw[0] = n
    iw[1] = m
    iw[2] = k
    iw[3] = 78  # "N": no transpose (the low byte of the int32 read as a char)
    work[4] = _ONE
    work[5] = beta
    p = work.ctypes.data
    pb, pa, pc = b.ctypes.data, a.ctypes.data, c.ctypes.data
    _call_sgemm(addr, p + 12, p + 12, p, p + 4, p + 8, p + 16, pb, p, pa, p + 8, p + 20, pc, p)  # type: ignore[call-arg]


@JIT_INLINE
def fill_rows(out: F32, bias: F32) -> None:  # pragma: no cover - compiled
    """Every row of out (R, m) set to bias (m,)."""
    for r in range(out.shape[0]):
        o = out[r]
        for j in range(o.shape[0]):
            o[j] = bias[j]


@JIT_INLINE
def bias_gelu(out: F32, bias: F32) -> None:  # pragma: no cover - compiled
    """out = gelu(out + bias) row by row."""
    for r in range(out.shape[0]):
        o = out[r]
        for j in range(o.shape[0]):
            o[j] = gelu(o[j] + bias[j])


@JIT
def fno_batch(
    addr: int,
    q: F32,
    f: F32,
    phi: F32,
    lift: tuple[F32, F32, F32, F32, F32, F32],
    dft: tuple[F32, F32],
    blocks: tuple[F32, ...],
    proj: tuple[F32, ...],
    head: tuple[F32, F32, np.float32, bool, bool],
    endpoint: bool,
    out: F32,
) -> None:  # pragma: no cover - compiled
    """q (B, n), fields f (B, NX, c), window lengths phi (B,) -> out: P(1) (B, 1, n) if
    endpoint else P on the grid (B, NX, n). Rows of the hidden layers are grid-major (i B + b),
    so each DFT is one product over all the batch's channels."""
    w_q, w_f, w_phi, base, l2w, l2b = lift
    fwd, inv = dft  # (2K, NX), (NX, 2K); modes interleaved re_0, im_0, re_1, ...
    wb, sb, skip, m1, c1, m2, c2, gate = blocks
    p1w, p1b, p2w, p2b = proj
    out_scale, trap, phi_mean, integral, phi_scale = head
    nb, nx, c, n = f.shape[0], f.shape[1], f.shape[2], q.shape[1]
    hid, width, k2, layers = base.shape[1], l2w.shape[1], fwd.shape[0], wb.shape[0]
    rows, zero = nx * nb, np.float32(0.0)
    work = np.empty(8, np.float32)
    h = np.empty((rows, hid), np.float32)
    x = np.empty((rows, width), np.float32)
    t = np.empty((rows, width), np.float32)
    z = np.empty((rows, m1.shape[2]), np.float32)
    xs = np.empty((k2, nb * width), np.float32)
    ys = np.empty((k2, nb * width), np.float32)
    mix_in = np.empty((nb, 2 * width), np.float32)
    mix_out = np.empty((nb, 2 * width), np.float32)
    const = np.empty((nb, hid), np.float32)
    for b in range(nb):
        cb = const[b]
        for j in range(hid):
            cb[j] = phi[b] * w_phi[j]
        for k in range(n):
            a = q[b, k]
            for j in range(hid):
                cb[j] += a * w_q[k, j]
    for i in range(nx):
        for b in range(nb):
            hr, cb, bi = h[i * nb + b], const[b], base[i]
            for j in range(hid):
                hr[j] = bi[j] + cb[j]
            for k in range(c):
                a = f[b, i, k]
                for j in range(hid):
                    hr[j] += a * w_f[k, j]
            for j in range(hid):
                hr[j] = gelu(hr[j])
    fill_rows(x, l2b)
    gemm(addr, work, h, l2w, x, _ONE)
    for layer in range(layers):
        gemm(addr, work, fwd, x.reshape(nx, nb * width), xs, zero)
        for m in range(k2 // 2):
            for b in range(nb):
                for j in range(width):
                    mix_in[b, j] = xs[2 * m, b * width + j]
                    mix_in[b, width + j] = xs[2 * m + 1, b * width + j]
            gemm(addr, work, mix_in, wb[layer, m], mix_out, zero)
            for b in range(nb):
                for j in range(width):
                    ys[2 * m, b * width + j] = mix_out[b, j]
                    ys[2 * m + 1, b * width + j] = mix_out[b, width + j]
        fill_rows(t, sb[layer])
        gemm(addr, work, inv, ys, t.reshape(nx, nb * width), _ONE)
        gemm(addr, work, x, skip[layer], t, _ONE)
        bias_gelu(t, np.zeros(width, np.float32))
        gemm(addr, work, t, m1[layer], z, zero)
        bias_gelu(z, c1[layer])
        fill_rows(t, c2[layer])
        gemm(addr, work, z, m2[layer], t, _ONE)
        gl = gate[layer]
        for r in range(rows):
            tr, xr = t[r], x[r]
            for j in range(width):
                tr[j] += gl[j] * xr[j]
            if layer < layers - 1:
                for j in range(width):
                    tr[j] = gelu(tr[j])
        x, t = t, x
    gemm(addr, work, x, p1w, h, zero)
    bias_gelu(h, p1b)
    finish(q, phi, h, p2w, p2b, head, endpoint, out)


@JIT
def finish(
    q: F32,
    phi: F32,
    h: F32,
    p2w: F32,
    p2b: F32,
    head: tuple[F32, F32, np.float32, bool, bool],
    endpoint: bool,
    out: F32,
) -> None:  # pragma: no cover - compiled
    """The output map from the projection's hidden rows h (NX B, H): P = Q + s scale g(s)
    (direct head) or Q + scale factor int_0^s g (integral head), at s = 1 or on the grid."""
    out_scale, trap, phi_mean, integral, phi_scale = head
    nb, n, hid = q.shape[0], q.shape[1], h.shape[1]
    nx = h.shape[0] // nb
    for b in range(nb):
        factor = phi[b] / phi_mean if phi_scale else _ONE
        if endpoint and integral:  # int_0^1 g = (trapezoid weights . h) @ p2w + p2b
            acc = np.zeros(hid, np.float32)
            for i in range(nx):
                hr, wi = h[i * nb + b], trap[i]
                for j in range(hid):
                    acc[j] += wi * hr[j]
            for k in range(n):
                s = p2b[k]
                for j in range(hid):
                    s += acc[j] * p2w[j, k]
                out[b, 0, k] = q[b, k] + (out_scale[k] * factor) * s
            continue
        first = nx - 1 if endpoint else 0
        g = np.empty((nx, n), np.float32)
        for i in range(first, nx):
            hr = h[i * nb + b]
            for k in range(n):
                s = p2b[k]
                for j in range(hid):
                    s += hr[j] * p2w[j, k]
                g[i, k] = s
        if endpoint:
            for k in range(n):
                out[b, 0, k] = q[b, k] + out_scale[k] * g[nx - 1, k]
            continue
        step = _HALF / np.float32(nx - 1)
        for k in range(n):
            out[b, 0, k] = q[b, k]
            s = np.float32(0.0)
            for i in range(1, nx):
                if integral:
                    s += step * (g[i, k] + g[i - 1, k])
                    out[b, i, k] = q[b, k] + (out_scale[k] * factor) * s
                else:
                    si = np.float32(i) / np.float32(nx - 1)
                    out[b, i, k] = q[b, k] + si * out_scale[k] * g[i, k]
