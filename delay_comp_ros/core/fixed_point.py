"""``fixed_point``: the paper's numerical baseline, successive approximation on a grid."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from delay_comp_ros.core.controllers import Controller
from delay_comp_ros.core.delays import CommandHistory, Delays
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.predictors import Prediction, Predictor
from delay_comp_ros.core.systems import System
from delay_comp_ros.core.types import FloatArray


@dataclass
class _Window:
    """Quadrature of one window: the grid cells cut at control-step boundaries into pieces."""

    lo: int  # first control step of the window (relative to k)
    hi: int  # one past the last
    phi: float  # window length in seconds
    cell: NDArray[np.int64]  # grid cell of each piece
    step: NDArray[np.int64]  # control step (relative to k) whose held input acts on each piece
    weight: FloatArray  # piece length / cell length, (pieces, 1)
    cell_start: NDArray[np.int64]  # first piece of each cell (for np.add.reduceat)
    interp_left: NDArray[np.int64]  # grid point left of each control step's start
    interp_w: FloatArray  # linear interpolation weight, (steps, 1)


class FixedPointPredictor(Predictor):
    """Successive approximation of P_i(s) = Q + phi int_0^s f(P_i, kappa_<i(P_i), U_>=i) on a grid.

    Each window [D_{i-1}, D_i] is mapped to s in [0, 1] with spacing dx (``1/dx + 1`` points).
    The integral is the cumulative trapezoid over grid cells; a cell that a control-step boundary
    cuts is split so that each piece uses the input held on it (zero-order hold). The undecided
    inputs 1..i-1 follow the discrete-time semantics: kappa_l is evaluated at the start of each
    control step (state interpolated linearly on the grid) and held over the step. The iteration
    stops when the update is below ``tol`` (or after ``max_iter``); it converges to the exact
    discrete predictor as dx shrinks.
    """

    name = "fixed_point"

    def __init__(
        self,
        system: System,
        controller: Controller,
        delays: Delays,
        dx: float = 0.01,
        tol: float = 1e-10,
        max_iter: int = 200,
    ) -> None:
        super().__init__(system, controller, delays)
        if not (0 < dx <= 0.5) or abs(round(1 / dx) * dx - 1) > 1e-9:
            raise ConfigError(f"dx: {dx!r} not accepted; give 1/N for an integer N >= 2, e.g. 0.01")
        self.dx, self.tol, self.max_iter = dx, tol, max_iter
        self.s = np.linspace(0.0, 1.0, round(1 / dx) + 1)
        self._windows = [self._window(i) for i in range(system.m)]

    def retarget(self, delays: Delays) -> None:
        """The quadrature of every window rebuilt for the new delays (same grid spacing dx)."""
        super().retarget(delays)
        self._windows = [self._window(i) for i in range(self.system.m)]

    def _window(self, i: int) -> _Window:
        steps, dt = self.delays.steps, self.delays.dt
        lo = steps[i - 1] if i > 0 else 0
        hi = steps[i]
        phi = (hi - lo) * dt
        grid = lo + self.s * (hi - lo)  # grid points in units of control steps
        cuts = np.union1d(grid, np.arange(lo, hi + 1, dtype=np.float64))
        a, b = cuts[:-1], cuts[1:]
        keep = b - a > 1e-12 * max(hi - lo, 1)
        a, b = a[keep], b[keep]
        mid = 0.5 * (a + b)
        cell = np.clip(np.searchsorted(grid, mid) - 1, 0, self.s.size - 2)
        step = np.clip(np.floor(mid).astype(np.int64), lo, max(hi - 1, lo))
        weight = ((b - a) / np.maximum(grid[cell + 1] - grid[cell], 1e-300))[:, None]
        cell_start = np.searchsorted(cell, np.arange(self.s.size - 1))
        pos = (np.arange(lo, max(hi, lo + 1)) - lo) / max(hi - lo, 1) / self.dx
        left = np.clip(np.floor(pos).astype(np.int64), 0, self.s.size - 2)
        return _Window(lo, hi, phi, cell, step, weight, cell_start, left, (pos - left)[:, None])

    def predict(
        self, x: FloatArray, k: int, history: CommandHistory, windows: bool = False
    ) -> Prediction:
        hist = history.window(k)
        length, m = hist.shape[0], self.system.m
        t0 = k * self.delays.dt
        q = np.asarray(x, dtype=np.float64)
        p = np.empty((m, self.system.n))
        wins: list[FloatArray] = []
        total_iter = 0
        for i, win in enumerate(self._windows):
            u = np.zeros((win.step.size, m))
            for ll in range(i, m):
                u[:, ll] = hist[length + win.step - self.delays.steps[ll], ll]
            traj, iters = self._solve(q, u, i, win, t0)
            total_iter += iters
            p[i] = q = traj[-1]
            wins.append(traj)
        return Prediction(p, wins if windows else None, total_iter)

    def _solve(
        self, q: FloatArray, u: FloatArray, i: int, win: _Window, t0: float
    ) -> tuple[FloatArray, int]:
        traj = np.tile(q, (self.s.size, 1))
        if win.hi == win.lo:
            return traj, 0
        scale = 0.5 * self.dx * win.phi * win.weight
        step_times = t0 + np.arange(win.lo, win.hi, dtype=np.float64) * self.delays.dt
        piece_step = win.step - win.lo
        for it in range(1, self.max_iter + 1):
            if i > 0:
                state = (
                    traj[win.interp_left] * (1.0 - win.interp_w)
                    + traj[win.interp_left + 1] * win.interp_w
                )
                u[:, :i] = self.controller(state, step_times)[piece_step, :i]
            rate = self.system.f(traj[win.cell], u) + self.system.f(traj[win.cell + 1], u)
            new = np.empty_like(traj)
            new[0] = q
            np.cumsum(np.add.reduceat(rate * scale, win.cell_start, axis=0), axis=0, out=new[1:])
            new[1:] += q
            delta = float(np.max(np.abs(new - traj)))
            traj = new
            if delta < self.tol:
                return traj, it
        return traj, self.max_iter
