"""The cost of a dead time: the residuals of the delayed (and lagged) held commands against the
measured inputs, computed exactly from the cumulative integral of the commands."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from delay_comp_ros.core.types import FloatArray
from delay_comp_ros.recording.identify_signals import Signals

#: at most this many candidate dead times are evaluated directly, more by FFT
_FEW = 8
#: candidate dead times evaluated at once (memory)
_CHUNK = 256


def lagged(u: FloatArray, h: float, tau: float, initial: float = 0.0) -> FloatArray:
    """z_k = a z_{k-1} + (1 - a) u_k, a = exp(-h / tau), z_{-1} = initial (tau 0: u itself)."""
    if tau <= 0.0:
        return u
    a = math.exp(-h / tau)
    out = np.empty_like(u)
    z, b = float(initial), 1.0 - a
    for k, value in enumerate(u.tolist()):
        z = a * z + b * value
        out[k] = z
    return out


class DelayCost:
    """Predicted measurements of one input for any dead times, from the cumulative integral.

    Where the samples lie on the command grid (a simulator's or a logger's bag) the residuals
    at all grid delays are cross-correlations, computed by FFT; elsewhere by interpolation.
    """

    def __init__(self, sig: Signals, i: int, keep: NDArray[np.bool_], tau: float = 0.0) -> None:
        self.sig, self.i = sig, i
        self.end, self.span = sig.end[keep], sig.span[keep, i]
        self.y = sig.y[keep, i]
        self.sst = float(np.sum((self.y - self.y.mean()) ** 2))
        self.initial = float(sig.initial[i]) if sig.initial.size > i else 0.0
        h = sig.h
        e, w = (self.end - sig.t0) / h, self.span / h
        widths = np.unique(np.rint(w).astype(np.int64))
        self.on_grid = bool(
            np.all(np.abs(e - np.rint(e)) < 1e-6)
            and np.all(np.abs(w - np.rint(w)) < 1e-6)
            and widths.size <= 4
        )
        self.pad = int(math.ceil(float(np.max(e, initial=0.0)))) + 2
        self.e_idx = np.rint(e).astype(np.int64) + self.pad
        self.w_idx = np.rint(w).astype(np.int64)
        self.widths = [int(v) for v in widths]
        self.z: FloatArray = np.zeros(0)  # the (lagged) held commands
        self.t: FloatArray = np.zeros(0)  # knots of their integral ...
        self.c: FloatArray = np.zeros(0)  # ... and its values there
        self.spectra: dict[int, tuple[Any, Any]] = {}  # per window width, filled on demand
        self.nfft = 0  # FFT length of the spectra
        self.size = 0  # grid points the spectra cover
        self.prepare(tau)

    def prepare(self, tau: float) -> None:
        """The knots of the integral of the (lagged) held commands."""
        self.use(lagged(self.sig.u[:, self.i], self.sig.h, tau, self.initial))

    def use(self, z: FloatArray) -> None:
        """The knots of the integral of the held values z (the commands after a model)."""
        sig = self.sig
        n = z.size
        far = 1e6
        t = sig.t0 + sig.h * np.arange(n + 1)
        c = np.concatenate([[0.0], np.cumsum(z) * sig.h])
        self.t = np.concatenate([[sig.t0 - far], t, [t[-1] + far]])
        self.c = np.concatenate([[-far * self.initial], c, [c[-1] + far * z[-1]]])
        self.spectra = {}
        self.z = z

    def _spectra(self) -> None:
        """FFTs of the windowed means of the held commands (their squares too), per width."""
        sig, n = self.sig, self.z.size
        q = np.arange(-self.pad, max(n, int(self.e_idx.max()) - self.pad) + 2)
        c_grid = np.interp(sig.t0 + sig.h * q, self.t, self.c)
        size = c_grid.size
        self.nfft = 1 << int(math.ceil(math.log2(2 * size)))
        for w in self.widths:
            mean = np.full(size, self.initial)
            mean[w:] = (c_grid[w:] - c_grid[:-w]) / (w * sig.h)
            self.spectra[w] = (
                np.conj(np.fft.rfft(mean, self.nfft)),
                np.conj(np.fft.rfft(mean**2, self.nfft)),
            )
        self.size = size

    def predict(self, delays: FloatArray) -> FloatArray:
        """(J, K) measurements predicted at the dead times ``delays`` (K,)."""
        hi = self.end[:, None] - delays[None, :]
        lo = hi - self.span[:, None]
        shape = hi.shape
        c_hi = np.interp(hi.ravel(), self.t, self.c).reshape(shape)
        c_lo = np.interp(lo.ravel(), self.t, self.c).reshape(shape)
        out: FloatArray = (c_hi - c_lo) / self.span[:, None]
        return out

    def sse(self, delays: FloatArray, parts: Sequence[NDArray[np.int64]] = ()) -> FloatArray:
        """(S, K) residual sums of squares per part of the samples (one part: all of them)."""
        parts = list(parts) or [np.arange(self.y.size)]
        d = delays / self.sig.h
        if self.on_grid and delays.size > _FEW and np.all(np.abs(d - np.rint(d)) < 1e-6):
            if not self.spectra:
                self._spectra()
            return np.stack([self._sse_fft(np.rint(d).astype(np.int64), p) for p in parts])
        out = np.zeros((len(parts), delays.size))
        for s in range(0, delays.size, _CHUNK):
            part = delays[s : s + _CHUNK]
            res = (self.y[:, None] - self.predict(part)) ** 2
            for j, p in enumerate(parts):
                out[j, s : s + part.size] = res[p].sum(axis=0)
        return out

    def _sse_fft(self, ks: NDArray[np.int64], rows: NDArray[np.int64]) -> FloatArray:
        """sum y^2 - 2 sum y m(d) + sum m(d)^2 with m(d)_j = mean[e_j - d] (cross-correlations)."""
        total = np.full(ks.size, float(np.sum(self.y[rows] ** 2)))
        for w in self.widths:
            sel = rows[self.w_idx[rows] == w]
            if not sel.size:
                continue
            ys, counts = np.zeros(self.size), np.zeros(self.size)
            np.add.at(ys, self.e_idx[sel], self.y[sel])
            np.add.at(counts, self.e_idx[sel], 1.0)
            mean_f, square_f = self.spectra[w]
            cross = np.fft.irfft(np.fft.rfft(ys, self.nfft) * mean_f, self.nfft)
            sq = np.fft.irfft(np.fft.rfft(counts, self.nfft) * square_f, self.nfft)
            total += sq[ks] - 2.0 * cross[ks]
        out: FloatArray = np.maximum(total, 0.0)
        return out

    def cost(self, delays: FloatArray) -> FloatArray:
        """1 - R^2 at each dead time."""
        total: FloatArray = self.sse(delays)[0] / max(self.sst, 1e-300)
        return total
