"""Input delays identified from a recording: the commands against the odometry (no rclpy).

Each input i is modelled as its command, delayed by a dead time D_i and optionally passed
through a first-order lag of time constant tau_i, as the plant applies it (SPEC §6: the command
stamped s acts from s + D_i, held). The measured input is the odometry's twist where it is
filled (the input applied on the command step before the stamp), else the pose: the yaw rate
and the forward speed from consecutive poses (the input averaged over the interval between
them). For every candidate dead time on the command grid the model's prediction of the measured
samples is computed exactly from the cumulative integral of the held commands, and the cost is
the residual sum of squares over the total (1 - R^2); the minimum is refined off the grid.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from delay_comp_ros.conventions import CMD_FIELDS, NS
from delay_comp_ros.recording.run import Run
from delay_comp_ros.recording.series import YAW
from delay_comp_ros.recording.storage import FloatArray

#: the twist fields the pose can measure: u_1 = angular.z (yaw rate), u_2 = linear.x (speed)
POSE_INPUTS = 2
#: longest dead time searched by default, s
MAX_DELAY = 2.0
#: longest lag time constant searched, s
MAX_LAG = 1.0
#: measured samples used at most (evenly decimated above it)
MAX_SAMPLES = 4000
#: a fit below this R^2 is reported as 'the odometry does not follow the commands'
MIN_FIT = 0.5
#: bootstrap: contiguous segments and draws
SEGMENTS, DRAWS = 20, 200
#: at most this many candidate dead times are evaluated directly, more by FFT
_FEW = 8
#: candidate dead times evaluated at once (memory)
_CHUNK = 256


@dataclass
class Signals:
    """Commands on a uniform grid and the measured inputs.

    u (N, m): command held on [t0 + k h, t0 + (k + 1) h); measurement j of input i, y[j, i],
    is the input applied on average over [end[j] - span[j], end[j]); source[i] says from what.
    """

    h: float
    t0: float
    u: FloatArray
    end: FloatArray
    span: FloatArray
    y: FloatArray
    source: list[str]
    cmd_times: str
    initial: FloatArray


@dataclass
class InputEstimate:
    """The identification of one input: dead time, lag, fit, uncertainty, cost curve."""

    index: int  # 0-based
    name: str
    source: str
    reason: str | None = None  # set when it cannot be identified
    delay: float = math.nan  # on the command grid, s
    steps: int = -1  # delay / h
    delay_fine: float = math.nan  # refined off the grid, s
    lag: float = 0.0  # first-order time constant, s (0: none fitted or none found)
    fit: float = math.nan  # R^2 of the best model
    std: float = math.nan  # bootstrap standard deviation of the dead time, s
    interval: tuple[float, float] = (math.nan, math.nan)  # bootstrap 95 % interval, s
    at_limit: bool = False  # the minimum lies at the longest delay searched
    delays: FloatArray = field(default_factory=lambda: np.zeros(0))
    cost: FloatArray = field(default_factory=lambda: np.zeros(0))

    @property
    def label(self) -> str:
        """'input 1 (omega)'."""
        return f"input {self.index + 1} ({self.name})"

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready figures (the cost curve left out)."""
        return {
            "input": self.index + 1,
            "name": self.name,
            "source": self.source,
            "reason": self.reason,
            "delay_s": self.delay,
            "steps": self.steps,
            "delay_fine_s": self.delay_fine,
            "lag_s": self.lag,
            "fit_r2": self.fit,
            "std_s": self.std,
            "interval_95_s": list(self.interval),
            "at_limit": self.at_limit,
        }


@dataclass
class Identification:
    """Every input's estimate and how the recording was read."""

    path: Path
    h: float
    cmd_times: str
    samples: int
    inputs: list[InputEstimate]

    @property
    def reasons(self) -> list[str]:
        """'input i (name): why' for each input that could not be identified."""
        return [f"{e.label}: {e.reason}" for e in self.inputs if e.reason]

    @property
    def delays(self) -> tuple[float, ...]:
        """The refined dead times D_1..D_m, s."""
        return tuple(e.delay_fine for e in self.inputs)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready figures."""
        return {
            "bag": str(self.path),
            "command_period_s": self.h,
            "command_times": self.cmd_times,
            "samples": self.samples,
            "inputs": [e.to_dict() for e in self.inputs],
        }


def input_names(run: Run) -> list[str]:
    """The names of the recorded system's inputs (omega, v for the unicycle), else u1..um."""
    from delay_comp_ros.core.errors import ConfigError
    from delay_comp_ros.core.registry import make_system

    try:
        system = make_system(run.system or "unicycle")
    except (ConfigError, ImportError, ValueError):
        system = None
    if system is not None and system.m == run.m:
        return list(system.input_names)
    return [f"u{i + 1}" for i in range(run.m)]


def command_times(run: Run) -> tuple[FloatArray, str]:
    """Times of the commands on the odometry's clock, and where they came from.

    Their stamps (TwistStamped) or the predictor's status rows where the bag has them (one row
    per command, both topics in order, so the k-th row times the k-th command); else the
    bag's receive times moved onto the odometry's clock by the median of stamp - receive time
    of the odometry (a robot's bag: the estimate then includes the odometry's latency).
    """
    t = run.cmd.t
    rows = run.status.t
    extra = t.size - rows.size
    if run.cmd_alignment == "status rows" and 0 <= extra <= 2 and np.all(np.isfinite(rows)):
        # one status row per command, each topic in order (a watchdog's zero may follow)
        return np.concatenate([rows, np.full(extra, np.nan)]), "status rows"
    if run.cmd_alignment in ("stamp", "status rows") and np.isfinite(t).mean() > 0.5:
        return t, "stamps" if run.cmd_alignment == "stamp" else "status rows"
    if not run.odom.t.size or not run.cmd.log_ns.size:
        return t, run.cmd_alignment
    offset = float(np.median(run.odom.t - run.odom.log_ns / NS))
    return run.cmd.log_ns / NS + offset, "receive times"


def _grid(t: FloatArray, u: FloatArray, t_last: float) -> tuple[float, float, FloatArray]:
    """Commands (sorted times t, values u) held on a uniform grid of their median period."""
    diffs = np.diff(t)
    diffs = diffs[diffs > 0]
    h = round(float(np.median(diffs)) * NS) / NS if diffs.size else 1.0
    t0 = float(t[0])
    n = max(int(math.ceil((t_last - t0) / h - 1e-9)) + 1, 1)
    knots = t0 + h * np.arange(n)
    idx = np.searchsorted(t, knots + 1e-6 * h, side="right") - 1
    return h, t0, u[np.clip(idx, 0, None)]


def signals_from_run(run: Run, source: str = "auto", initial: Sequence[float] = ()) -> Signals:
    """Commands and measured inputs of a recording; ``source`` auto, twist or pose."""
    m = run.m
    t_cmd, how = command_times(run)
    ok = np.isfinite(t_cmd)
    order = np.argsort(t_cmd[ok], kind="stable")
    tc, uc = t_cmd[ok][order], run.cmd.values[ok][order][:, :m]
    t_od, x = run.odom.t, run.odom.values
    init = np.zeros(m) if not len(initial) else np.asarray(initial, dtype=np.float64)
    if tc.size < 2 or t_od.size < 3:
        empty = np.zeros((0, m))
        return Signals(1.0, 0.0, uc, t_od[:0], empty, empty, [source] * m, how, init)
    h, t0, u = _grid(tc, uc, float(t_od[-1]))
    twist = run.odom_twist.values[:, :m]
    filled = np.any(twist != 0.0, axis=0) if twist.size else np.zeros(m, dtype=bool)
    use_twist = [source == "twist" or (source == "auto" and bool(filled[i])) for i in range(m)]
    end = t_od[1:]
    span = np.diff(t_od)
    y = np.full((end.size, m), np.nan)
    pose = _pose_inputs(x)
    names = []
    for i in range(m):
        if use_twist[i]:
            y[:, i] = twist[1:, i]
            names.append("twist")
        else:
            if i < POSE_INPUTS:
                y[:, i] = pose[:, i] / span
            names.append("pose")
    # A twist sample is the input of the command step before its stamp, a pose difference the
    # input over the interval: two spans, one per source.
    spans = np.where(np.array(use_twist)[None, :], h, span[:, None])
    keep = span > 0
    return Signals(h, t0, u, end[keep], spans[keep], y[keep], names, how, init)


def _pose_inputs(x: FloatArray) -> FloatArray:
    """Yaw change and distance along the chord's heading (arc corrected) between poses."""
    d = np.diff(x, axis=0)
    dyaw = d[:, YAW]
    heading = x[:-1, YAW] + 0.5 * dyaw
    chord = d[:, 0] * np.cos(heading) + d[:, 1] * np.sin(heading)
    arc = chord / np.sinc(dyaw / (2.0 * math.pi))  # chord = arc * sin(a/2) / (a/2)
    return np.stack([dyaw, arc], axis=1)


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


class _Model:
    """Predicted measurements of one input for any dead times, from the cumulative integral.

    Where the samples lie on the command grid (a simulator's or a logger's bag) the residuals
    at all grid delays are cross-correlations, computed by FFT; elsewhere by interpolation.
    """

    def __init__(self, sig: Signals, i: int, keep: NDArray[np.bool_]) -> None:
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

    def prepare(self, tau: float) -> None:
        """The knots of the integral of the (lagged) held commands."""
        sig = self.sig
        z = lagged(sig.u[:, self.i], sig.h, tau, self.initial)
        n = z.size
        far = 1e6
        t = sig.t0 + sig.h * np.arange(n + 1)
        c = np.concatenate([[0.0], np.cumsum(z) * sig.h])
        self.t = np.concatenate([[sig.t0 - far], t, [t[-1] + far]])
        self.c = np.concatenate([[-far * self.initial], c, [c[-1] + far * z[-1]]])
        self.spectra: dict[int, tuple[Any, Any]] = {}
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


def _golden(f: Callable[[float], float], lo: float, hi: float, tol: float) -> float:
    """The minimiser of a unimodal f on [lo, hi] to within tol (golden-section search)."""
    g = (math.sqrt(5.0) - 1.0) / 2.0
    a, b = lo, hi
    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = f(c), f(d)
    while b - a > tol:
        if fc <= fd:
            b, d, fd = d, c, fc
            c = b - g * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, d, fd
            d = a + g * (b - a)
            fd = f(d)
    return c if fc <= fd else d


def _constant(v: FloatArray) -> bool:
    v = v[np.isfinite(v)]
    return v.size < 2 or float(np.ptp(v)) <= 1e-9 * max(1.0, float(np.max(np.abs(v))))


def _excitation(sig: Signals, i: int, name: str) -> str | None:
    """Why input i cannot be identified from this recording, or None."""
    if sig.u.shape[0] < 2 or sig.end.size < 3:
        return "too few commands or odometry samples to identify a delay"
    if sig.source[i] == "pose" and i >= POSE_INPUTS:
        return (
            f"{CMD_FIELDS[i][0]}.{CMD_FIELDS[i][1]} cannot be measured from the pose; record "
            "an odometry whose twist is filled"
        )
    u = sig.u[:, i]
    if _constant(u):
        return f"the commands are constant ({float(u[0]):.6g} throughout); nothing to time"
    y = sig.y[:, i]
    y = y[np.isfinite(y)]
    if y.size < 3 or float(np.std(y)) <= 1e-6:
        return f"the robot never moved in {name} (its odometry {sig.source[i]} stays constant)"
    return None


def identify_input(
    sig: Signals,
    i: int,
    name: str,
    *,
    max_delay: float = MAX_DELAY,
    lag: bool = False,
    max_samples: int = MAX_SAMPLES,
    min_fit: float = MIN_FIT,
    seed: int = 0,
) -> InputEstimate:
    """Dead time (and lag) of input i: grid search, refinement, bootstrap over segments."""
    est = InputEstimate(i, name, sig.source[i])
    est.reason = _excitation(sig, i, name)
    if est.reason:
        return est
    finite = np.isfinite(sig.y[:, i])
    idx = np.nonzero(finite)[0]
    stride = max(1, math.ceil(idx.size / max_samples))
    keep = np.zeros(finite.size, dtype=bool)
    keep[idx[::stride]] = True
    model = _Model(sig, i, keep)
    h = sig.h
    length = float(sig.end[-1] - sig.t0)
    k_max = max(1, int(min(max_delay, 0.5 * length) / h + 1e-9))
    grid: FloatArray = h * np.arange(k_max + 1, dtype=np.float64)
    model.prepare(0.0)
    cost = model.cost(grid)
    tau = 0.0
    if lag:
        tau, cost = _fit_lag(model, grid, cost, h)
    k = int(np.argmin(cost))
    est.delays, est.cost = grid, cost
    est.steps, est.delay, est.lag = k, float(grid[k]), tau
    est.at_limit = k == k_max
    one = np.zeros(1)

    def at(d: float) -> float:
        one[0] = d
        return float(model.cost(one)[0])

    lo, hi = max(0.0, grid[k] - h), min(grid[-1], grid[k] + h)
    fine = _golden(at, lo, hi, 1e-4 * h)
    est.delay_fine = float(fine) if at(fine) < cost[k] else est.delay
    est.fit = 1.0 - min(float(cost[k]), at(est.delay_fine))
    est.std, est.interval = _bootstrap(model, grid, seed)
    if est.fit < min_fit:
        est.reason = (
            f"the odometry does not follow the commands at any delay up to {grid[-1]:g} s "
            f"(best fit R^2 {est.fit:.2f}): too little excitation"
        )
    return est


def _fit_lag(
    model: _Model, grid: FloatArray, cost0: FloatArray, h: float
) -> tuple[float, FloatArray]:
    """Best lag time constant (and the cost curve at it): a log grid, then golden section.

    With a lag the dead time is shorter than the pure delay fitted without one, so only dead
    times up to that one (plus a step) are searched while the lag is fitted.
    """
    k0 = int(np.argmin(cost0))
    near = grid[: k0 + 2]

    def best(tau: float) -> float:
        model.prepare(tau)
        return float(model.cost(near).min())

    taus = np.concatenate([[0.0], np.geomspace(h, MAX_LAG, 24)])
    scores = np.array([best(float(t)) for t in taus])
    j = int(np.argmin(scores))
    tau = float(taus[j])
    if j > 0:
        lo, hi = math.log(float(taus[j - 1]) or h / 2), math.log(float(taus[min(j + 1, 24)]))
        tau = math.exp(_golden(lambda s: best(math.exp(s)), lo, hi, 1e-3))
        if best(tau) > scores[j]:
            tau = float(taus[j])
    if tau <= h / 2 or best(tau) >= best(0.0):
        model.prepare(0.0)
        return 0.0, cost0
    tau = _refine_lag(model, grid, near, tau)
    model.prepare(tau)
    return tau, model.cost(grid)


def _refine_lag(model: _Model, grid: FloatArray, near: FloatArray, tau: float) -> float:
    """The lag at each dead time near the best (fixed, so the cost is smooth in the lag)."""
    model.prepare(tau)
    k = int(np.argmin(model.cost(near)))
    one = np.zeros(1)

    def at(log_tau: float, d: float) -> float:
        model.prepare(math.exp(log_tau))
        one[0] = d
        return float(model.cost(one)[0])

    found = []
    for j in range(max(0, k - 2), min(grid.size, k + 3)):
        d = float(grid[j])

        def at_d(v: float, d: float = d) -> float:
            return at(v, d)

        s = _golden(at_d, math.log(tau / 2), math.log(tau * 2), 1e-4)
        found.append((at(s, d), math.exp(s)))
    return min(found)[1]


def _bootstrap(model: _Model, grid: FloatArray, seed: int) -> tuple[float, tuple[float, float]]:
    """Std and 95 % interval of the dead time over resampled contiguous segments."""
    parts = np.array_split(np.arange(model.y.size), min(SEGMENTS, model.y.size))
    per_segment = model.sse(grid, parts)  # (S, K)
    rng = np.random.default_rng(seed)
    counts = rng.multinomial(len(parts), np.full(len(parts), 1.0 / len(parts)), size=DRAWS)
    best = grid[np.argmin(counts @ per_segment, axis=1)]
    lo, hi = np.percentile(best, [2.5, 97.5])
    return float(np.std(best)), (float(lo), float(hi))


def identify(
    run: Run,
    *,
    source: str = "auto",
    max_delay: float = MAX_DELAY,
    lag: bool = False,
    initial: Sequence[float] = (),
    max_samples: int = MAX_SAMPLES,
    min_fit: float = MIN_FIT,
    seed: int = 0,
) -> Identification:
    """Every input's dead time (and lag) from a recorded run's commands and odometry."""
    if source not in ("auto", "twist", "pose"):
        msg = f"source: {source!r} not accepted; give auto, twist or pose"
        raise ValueError(msg)
    sig = signals_from_run(run, source, initial)
    names = input_names(run)
    inputs = [
        identify_input(
            sig,
            i,
            names[i],
            max_delay=max_delay,
            lag=lag,
            max_samples=max_samples,
            min_fit=min_fit,
            seed=seed,
        )
        for i in range(run.m)
    ]
    return Identification(run.path, sig.h, sig.cmd_times, int(sig.end.size), inputs)


def parameter_file(
    result: Identification, base: dict[str, Any], dt: float | None = None
) -> tuple[str, tuple[float, ...]]:
    """A parameter file (YAML text) for the simulator and predictor nodes with the delays.

    ``base`` is a parameter file's mapping (e.g. config/paper_scenario.yaml); its sections are
    kept and their ``delays`` replaced by the identified dead times rounded to its ``dt``.
    Returns the text and the delays written. Raises ConfigError when the stack cannot take them.
    """
    import copy

    import yaml

    from delay_comp_ros.core.delays import Delays

    data = copy.deepcopy(base) or {}
    sections = [data.setdefault(n, {}) for n in ("simulator_node", "predictor_node")]
    params = [s.setdefault("ros__parameters", {}) for s in sections]
    step = float(dt if dt is not None else params[1].get("dt", params[0].get("dt", result.h)))
    delays = tuple(round(round(d / step) * step, 9) for d in result.delays)
    Delays(delays, step)  # the stack's checks: positive, multiples of dt, non-decreasing
    for p in params:
        p["delays"] = list(delays)
        p.setdefault("dt", step)
    lines = [
        f"# Delays identified by `delay-comp identify` from {result.path}",
        f"# (commands every {result.h:g} s, times from {result.cmd_times}):",
    ]
    for e in result.inputs:
        lag = f", lag {e.lag:.4g} s (not modelled by the stack)" if e.lag > 0 else ""
        lines.append(
            f"#   D_{e.index + 1} ({e.name}) = {e.delay_fine:.6g} s, +/- {e.std:.2g} s, "
            f"fit R^2 {e.fit:.4f}, from the odometry {e.source}{lag}"
        )
    text = "\n".join(lines) + "\n" + yaml.safe_dump(data, sort_keys=False, default_flow_style=None)
    return text, delays


def plot_costs(result: Identification, path: Path | str) -> Path:
    """PNG of the cost 1 - R^2 against the dead time, one panel per input."""
    from delay_comp_ros.recording.figures import pyplot

    plt = pyplot()
    shown = [e for e in result.inputs if e.cost.size]
    fig, axes = plt.subplots(
        len(shown) or 1, 1, figsize=(7, 2.6 * max(len(shown), 1)), squeeze=False
    )
    for ax, e in zip(axes[:, 0], shown, strict=False):
        ax.plot(e.delays, e.cost, lw=1.2)
        ax.axvline(e.delay_fine, color="C3", lw=0.8, ls="--")
        if np.all(np.isfinite(e.interval)):
            ax.axvspan(*e.interval, color="C3", alpha=0.15)
        ax.set_yscale("log" if np.all(e.cost > 0) else "linear")
        lag = f", lag {e.lag:.3g} s" if e.lag > 0 else ""
        ax.set_title(f"{e.label}: D = {e.delay_fine:.4g} s{lag}, R^2 {e.fit:.4f}", fontsize=9)
        ax.set_ylabel("1 - R^2")
    axes[-1, 0].set_xlabel("dead time (s)")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
