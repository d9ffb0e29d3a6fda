"""Delay mismatch: the plant's true delays differ from the ones the predictor assumes.

Two studies on a grid of relative delay changes ``(s_1, ..., s_m)`` (``D_i -> (1 + s_i) D_i``,
rounded to a whole number of steps; the actual delays are reported):

* **mismatch**: the predictor assumes the nominal delays, the plant has the changed ones. Per
  cell: trajectory L2 (SPEC §5), its ratio to the matched cell, and the realised prediction
  error e_i,k = |P_i,k - X_{k+d_i}| at the horizon the predictor assumes (d_i nominal).
* **generalisation** (neural predictors): the predictor assumes the changed delays, which are
  not the ones it was trained at, and the plant has them too; compared with ``exact`` at the
  same delays. This asks whether a model that takes phi as an input serves other delays.

A run diverges when |X| exceeds ``DIVERGENCE_BOUND`` or is not finite; such cells are reported
as diverged, not as numbers. ``exact`` runs batched (compiled, all initial states at once); the
other predictors run step by step with ``simulate``.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from delay_comp_ros.core import defaults
from delay_comp_ros.core.controllers import Controller
from delay_comp_ros.core.delays import Delays
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.metrics import prediction_errors, trajectory_l2
from delay_comp_ros.core.predictors import Predictor
from delay_comp_ros.core.registry import (
    NEURAL_PREDICTORS,
    make_controller,
    make_predictor,
    make_system,
)
from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import simulate, simulate_batch
from delay_comp_ros.core.systems import System

FloatArray = NDArray[np.float64]
DIVERGENCE_BOUND = 10.0
DEFAULT_SCALES = (-0.4, -0.2, 0.0, 0.2, 0.4)
#: option of a neural predictor in a study: assume delays other than the training ones
ALLOW_OTHER_DELAYS = "allow_other_delays"


@dataclass(frozen=True)
class Cell:
    """One grid point: relative change per input and the delays actually used (whole steps)."""

    scales: tuple[float, ...]
    requested: tuple[float, ...]
    delays: tuple[float, ...] | None  # None: not a valid delay set (e.g. D_1 > D_2)
    note: str = ""

    @property
    def matched(self) -> bool:
        """True for the cell without any change."""
        return all(s == 0.0 for s in self.scales)


def round_to_dt(seconds: float, dt: float) -> float:
    """The nearest whole number of steps (at least one), in seconds."""
    return max(1, round(seconds / dt)) * dt


def make_cells(nominal: Delays, scales: Sequence[Sequence[float]]) -> list[Cell]:
    """The product grid of per-input relative changes; invalid delay sets are kept with a note."""
    if len(scales) != nominal.m:
        raise ConfigError(f"scales: {len(scales)} lists given, {nominal.m} inputs")
    cells = []
    for combo in itertools.product(*scales):
        s = tuple(float(v) for v in combo)
        if any(v <= -1.0 or not math.isfinite(v) for v in s):
            raise ConfigError(f"scales: {list(s)} not accepted; give changes > -1 (e.g. -0.4)")
        req = tuple((1.0 + v) * d for v, d in zip(s, nominal.seconds, strict=True))
        rounded = tuple(round_to_dt(r, nominal.dt) for r in req)
        try:
            actual: tuple[float, ...] | None = Delays(rounded, nominal.dt).seconds
            note = ""
        except ConfigError as exc:
            unsorted = any(b < a for a, b in zip(rounded, rounded[1:], strict=False))
            actual = None
            note = "not run: unsorted delays (D_i > D_i+1)" if unsorted else f"not run: {exc}"
        cells.append(Cell(s, req, actual, note))
    return cells


def parse_scales(text: str, name: str = "scales") -> tuple[float, ...]:
    """'-0.4,-0.2,0,0.2,0.4' (fractions) -> floats; ConfigError naming the option otherwise."""
    try:
        values = tuple(float(v) for v in text.replace(" ", "").split(",") if v)
    except ValueError:
        raise ConfigError(
            f"{name}: {text!r} not accepted; give fractions separated by commas, e.g. -0.4,0,0.4"
        ) from None
    if not values or any(v <= -1.0 or not math.isfinite(v) for v in values):
        raise ConfigError(f"{name}: {text!r} not accepted; give fractions > -1, e.g. -0.4,0,0.4")
    return values


@dataclass
class CellResult:
    """A predictor on a cell, over all initial states (means; errors per predictor P_i)."""

    predictor: str
    scales: tuple[float, ...]
    plant_delays: tuple[float, ...] | None
    assumed_delays: tuple[float, ...]
    l2: float = float("nan")
    l2_rel: float = float("nan")
    diverged: int = 0
    trajectories: int = 0
    pred_err_mean: list[float] = field(default_factory=list)
    pred_err_max: list[float] = field(default_factory=list)
    reference_l2: float = float("nan")  # generalisation: exact at the same delays
    wall_time_s: float = 0.0
    note: str = ""

    @property
    def status(self) -> str:
        """'ok', 'diverged k/B' or the note of a cell that did not run."""
        if self.plant_delays is None or self.trajectories == 0:
            return self.note or "not run"
        return f"diverged {self.diverged}/{self.trajectories}" if self.diverged else "ok"


def run_stats(
    xs: FloatArray, ps: FloatArray, steps: tuple[int, ...], dt: float
) -> tuple[list[float], list[bool], list[list[float]], list[list[float]]]:
    """Per trajectory: L2, diverged, mean and max e_i; xs (B, N+1, n), ps (B, N, m, n)."""
    l2s, div, means, maxes = [], [], [], []
    for x, p in zip(xs, ps, strict=True):
        finite = bool(np.all(np.isfinite(x)))
        div.append(not finite or float(np.max(np.abs(x))) > DIVERGENCE_BOUND)
        l2s.append(trajectory_l2(x, dt) if finite else float("inf"))
        errs = prediction_errors(x, p, steps)
        means.append([float(np.mean(e)) if e.size else 0.0 for e in errs])
        maxes.append([float(np.max(e)) if e.size else 0.0 for e in errs])
    return l2s, div, means, maxes


def _fill(
    res: CellResult, xs: FloatArray, ps: FloatArray, steps: tuple[int, ...], dt: float
) -> None:
    l2s, div, means, maxes = run_stats(xs, ps, steps, dt)
    with np.errstate(invalid="ignore"):
        res.l2 = float(np.mean(l2s))
        res.pred_err_mean = np.mean(means, axis=0).tolist()
        res.pred_err_max = np.max(maxes, axis=0).tolist()
    res.diverged, res.trajectories = int(sum(div)), len(l2s)


@dataclass
class StudyConfig:
    """What a study runs: the scenario, the initial states, and the grid per predictor."""

    system: str = "unicycle"
    delays: tuple[float, ...] | None = None
    dt: float = defaults.DT
    T: float = defaults.T
    x0: tuple[tuple[float, ...], ...] = ()
    noise: float = 0.0
    seed: int = 0
    dx: float = defaults.DX
    threads: int = 1  # torch threads of the neural predictors
    options: dict[str, dict[str, Any]] = field(default_factory=dict)  # per predictor

    def scenario(
        self, predictor: str, delays: tuple[float, ...], x0: tuple[float, ...], seed: int
    ) -> Scenario:
        """The closed loop of one initial state for one predictor."""
        return Scenario(
            system=self.system,
            predictor=predictor,
            delays=delays,
            dt=self.dt,
            T=self.T,
            x0=x0,
            noise=self.noise,
            seed=seed,
            dx=self.dx,
            options=dict(self.options.get(predictor, {})),
        )


class Study:
    """Runs predictors on cells; parts are built once."""

    def __init__(self, cfg: StudyConfig) -> None:
        self.cfg = cfg
        self.system: System = make_system(cfg.system)
        self.controller: Controller = make_controller(None, self.system)
        self.nominal = Delays(cfg.delays or self.system.default_delays, cfg.dt)
        self.x0 = np.asarray(cfg.x0 or (self.system.default_x0,), dtype=np.float64)
        self.seeds = cfg.seed + np.arange(self.x0.shape[0])
        self.n_steps = round(cfg.T / cfg.dt)

    def _exact(self, assumed: Delays, plant: Delays) -> tuple[FloatArray, FloatArray]:
        r = simulate_batch(
            self.system,
            self.controller,
            assumed,
            self.x0,
            self.n_steps,
            self.cfg.noise,
            self.seeds,
            plant_delays=plant,
        )
        return r.x, r.P

    def _stepwise(
        self, name: str, predictor: Predictor, assumed: Delays, plant: Delays
    ) -> tuple[FloatArray, FloatArray]:
        xs, ps = [], []
        for x0, seed in zip(self.x0, self.seeds, strict=True):
            # the scenario names exact: simulate builds its (cheap) default predictor too, and
            # a neural one at other delays would be refused there; ``predictor`` is what runs
            scen = self.cfg.scenario("exact", assumed.seconds, tuple(x0.tolist()), int(seed))
            r = simulate(scen, predictor=predictor, plant_delays=plant)
            xs.append(r.x)
            ps.append(r.P)
        return np.stack(xs), np.stack(ps)

    def predictor(self, name: str, assumed: Delays) -> Predictor:
        """A predictor assuming these delays (options from the config).

        A neural predictor refuses delays other than its training ones unless its options set
        ``allow_other_delays`` (see ``neural_at_other_delays``).
        """
        opts = {"dx": self.cfg.dx, **self.cfg.options.get(name, {})}
        if name in NEURAL_PREDICTORS:
            import torch

            torch.set_num_threads(self.cfg.threads)  # more threads than cores: much slower
        if opts.pop(ALLOW_OTHER_DELAYS, False) and name in NEURAL_PREDICTORS:
            return neural_at_other_delays(
                name, self.system, self.controller, assumed, opts.get("model_paths"), opts.get("nx")
            )
        return make_predictor(name, self.system, self.controller, assumed, **opts)

    def run(
        self, name: str, assumed: Delays, plant: Delays, predictor: Predictor | None = None
    ) -> tuple[FloatArray, FloatArray, float]:
        """States (B, N+1, n), predictions (B, N, m, n) and wall time of one cell."""
        start = time.perf_counter()
        if name == "exact":
            xs, ps = self._exact(assumed, plant)
        else:
            xs, ps = self._stepwise(
                name, predictor or self.predictor(name, assumed), assumed, plant
            )
        return xs, ps, time.perf_counter() - start

    def mismatch(
        self, name: str, cells: Sequence[Cell], progress: Callable[[], None] | None = None
    ) -> list[CellResult]:
        """Predictor ``name`` assumes the nominal delays; the plant has each cell's."""
        pred = None if name == "exact" else self.predictor(name, self.nominal)
        out = []
        for cell in cells:
            res = CellResult(name, cell.scales, cell.delays, self.nominal.seconds, note=cell.note)
            if cell.delays is not None:
                plant = Delays(cell.delays, self.cfg.dt)
                xs, ps, res.wall_time_s = self.run(name, self.nominal, plant, pred)
                _fill(res, xs, ps, self.nominal.steps, self.cfg.dt)
            out.append(res)
            if progress:
                progress()
        _relative(out)
        return out

    def generalisation(
        self, name: str, cells: Sequence[Cell], progress: Callable[[], None] | None = None
    ) -> list[CellResult]:
        """Predictor ``name`` assumes each cell's delays and the plant has them (vs exact)."""
        out = []
        for cell in cells:
            res = CellResult(name, cell.scales, cell.delays, cell.delays or (), note=cell.note)
            if cell.delays is not None:
                delays = Delays(cell.delays, self.cfg.dt)
                try:
                    pred = self.predictor(name, delays)
                except ConfigError as exc:
                    res.note = f"refused: {exc}"
                    out.append(res)
                    continue
                xs, ps, res.wall_time_s = self.run(name, delays, delays, pred)
                _fill(res, xs, ps, delays.steps, self.cfg.dt)
                ex, _, _ = self.run("exact", delays, delays)
                res.reference_l2 = float(np.mean([trajectory_l2(x, self.cfg.dt) for x in ex]))
                res.l2_rel = res.l2 / res.reference_l2
            out.append(res)
            if progress:
                progress()
        return out


def neural_at_other_delays(
    name: str,
    system: System,
    controller: Controller,
    delays: Delays,
    model_paths: Sequence[str | Path] | None = None,
    nx: int | None = None,
) -> Predictor:
    """Opt-in: a neural cascade asked to predict at delays other than its training ones.

    The checkpoints are loaded and checked at the delays they were trained at (system,
    controller, predictor index, grid); the predictor is then re-targeted to ``delays``: its
    windows, their lengths phi (a model input), the history rows and the time channels follow
    the new delays. Whether the models still predict well there is what the study measures.
    A delay-generic cascade (checkpoints with a ``delay_box``) is built at ``delays`` directly,
    and refuses delays outside its box (ConfigError).
    """
    from delay_comp_ros.core.neural.checkpoint import read_checkpoint
    from delay_comp_ros.core.neural.predictor import NeuralPredictor, default_model_paths

    paths = [Path(p) for p in model_paths] if model_paths else default_model_paths(name, delays.m)
    first = read_checkpoint(paths[0])
    if first.get("delay_box"):  # a delay-generic model: at these delays if inside its box
        return NeuralPredictor(
            system, controller, delays, kind=name, model_paths=list(paths), nx=nx
        )
    trained = Delays(tuple(float(d) for d in first["delays"]), delays.dt)
    pred = NeuralPredictor(system, controller, trained, kind=name, model_paths=list(paths), nx=nx)
    if trained.steps != delays.steps:
        pred.delays = delays
        pred._delays_s = delays.seconds_array()
        pred._setup()
    return pred


def _relative(results: list[CellResult]) -> None:
    """l2_rel = l2 / l2 of the matched cell (nan when the matched cell is not in the list)."""
    ref = next((r.l2 for r in results if all(s == 0.0 for s in r.scales)), float("nan"))
    for r in results:
        r.l2_rel = r.l2 / ref if r.trajectories and math.isfinite(ref) and ref > 0 else float("nan")


# ----------------------------------------------------------------------------------- reporting


def _pct(s: float) -> str:
    return f"{100 * s:+.0f} %"


def _num(v: float, fmt: str = ".4f") -> str:
    return format(v, fmt) if math.isfinite(v) else "—"


def mismatch_table(results: Sequence[CellResult]) -> str:
    """Markdown: one row per predictor and cell."""
    m = len(results[0].assumed_delays) if results else 0
    head = ["predictor"] + [f"D_{i + 1} change" for i in range(m)]
    head += [f"true D_{i + 1} [s]" for i in range(m)] + ["L2", "L2 / matched"]
    head += [f"mean e_{i + 1}" for i in range(m)] + [f"max e_{i + 1}" for i in range(m)]
    head += ["status", "wall [s]"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in results:
        delays = r.plant_delays or (float("nan"),) * m
        div = bool(r.diverged)
        cells = [r.predictor] + [_pct(s) for s in r.scales] + [_num(d, ".3f") for d in delays]
        cells += ["diverged" if div else _num(r.l2), "diverged" if div else _num(r.l2_rel)]
        cells += [_num(e, ".2e") for e in r.pred_err_mean or [float("nan")] * m]
        cells += [_num(e, ".2e") for e in r.pred_err_max or [float("nan")] * m]
        cells += [r.status, _num(r.wall_time_s, ".1f")]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def generalisation_table(results: Sequence[CellResult]) -> str:
    """Markdown: neural predictor at delays other than its training ones vs exact there."""
    m = len(results[0].scales) if results else 0
    head = ["predictor"] + [f"D_{i + 1} change" for i in range(m)]
    head += [f"D_{i + 1} [s]" for i in range(m)]
    head += ["L2", "exact L2", "L2 / exact"] + [f"max e_{i + 1}" for i in range(m)] + ["status"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in results:
        delays = r.plant_delays or (float("nan"),) * m
        div = bool(r.diverged)
        cells = [r.predictor] + [_pct(s) for s in r.scales] + [_num(d, ".3f") for d in delays]
        cells += [
            "diverged" if div else _num(r.l2),
            _num(r.reference_l2),
            "diverged" if div else _num(r.l2_rel),
        ]
        cells += [_num(e, ".2e") for e in r.pred_err_max or [float("nan")] * m]
        cells.append(r.status)
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def results_json(results: Sequence[CellResult]) -> list[dict[str, Any]]:
    """Plain-type rows (non-finite numbers as None, for strict JSON)."""

    def clean(v: Any) -> Any:
        if isinstance(v, float):
            return v if math.isfinite(v) else None
        if isinstance(v, list | tuple):
            return [clean(x) for x in v]
        return v

    return [{**{k: clean(v) for k, v in asdict(r).items()}, "status": r.status} for r in results]


def plot_heatmap(
    results: Sequence[CellResult],
    path: Path,
    title: str = "",
    value: str = "l2_rel",
    label: str = "L2 / L2 matched",
    who: str = "plant",
) -> None:
    """Two panels over the (D_1, D_2) grid: ``value`` and the max realised error e_m.

    Diverged cells are black with 'div', cells not run are hatched grey. Only for m = 2.
    """
    from delay_comp_ros.recording.figures import pyplot

    rows = sorted({r.scales[0] for r in results})
    cols = sorted({r.scales[1] for r in results})
    grids = {v: np.full((len(rows), len(cols)), np.nan) for v in (value, "err")}
    state = np.zeros((len(rows), len(cols)), dtype=int)  # 0 not run, 1 ok, 2 diverged
    actual: dict[tuple[int, int], tuple[float, ...]] = {}
    for r in results:
        a, b = rows.index(r.scales[0]), cols.index(r.scales[1])
        if r.plant_delays is not None and r.trajectories:
            actual[a, b] = r.plant_delays
            state[a, b] = 2 if r.diverged else 1
            grids[value][a, b] = getattr(r, value)
            grids["err"][a, b] = r.pred_err_max[-1] if r.pred_err_max else np.nan
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(12, 5))
    titles = (label, f"max realised prediction error e_{len(results[0].scales)}")
    for ax, key, ttl in zip(axes, (value, "err"), titles, strict=True):
        _panel(plt, fig, ax, grids[key], state, rows, cols, actual, ttl, key == "err", who)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_diagonal(
    results: Sequence[CellResult],
    path: Path,
    title: str = "",
    label: str = "L2 / L2 of exact at these delays",
) -> None:
    """Cells where every delay changes alike: ``l2_rel`` and the max e_i against the change."""
    from delay_comp_ros.recording.figures import pyplot

    rows = sorted((r for r in results if r.trajectories), key=lambda r: r.scales[0])
    s = [100 * r.scales[0] for r in rows]
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    ok = [not r.diverged for r in rows]
    axes[0].plot(
        [v for v, g in zip(s, ok, strict=True) if g],
        [r.l2_rel for r, g in zip(rows, ok, strict=True) if g],
        "o-",
    )
    for v, r in zip(s, rows, strict=True):
        if r.diverged:
            for ax in axes:
                ax.axvline(v, color="red", ls=":")
                ax.text(
                    v,
                    0.5,
                    f"diverged {r.diverged}/{r.trajectories}",
                    color="red",
                    rotation=90,
                    ha="right",
                    va="center",
                    fontsize=8,
                    transform=ax.get_xaxis_transform(),
                )
    axes[0].axhline(1.0, color="0.5", lw=0.8)
    axes[0].set_ylabel(label)
    for i in range(len(rows[0].pred_err_max) if rows else 0):
        axes[1].semilogy(
            s, [max(r.pred_err_max[i], 1e-17) for r in rows], "o-", label=f"max e_{i + 1}"
        )
    axes[1].set_ylabel("max realised prediction error")
    axes[1].legend(fontsize=8)
    ticks = [
        f"{v:+.0f} %\n" + ", ".join(f"{d:.3f}" for d in (r.plant_delays or ()))
        for v, r in zip(s, rows, strict=True)
    ]
    for ax in axes:
        ax.set_xticks(s, ticks, fontsize=7)
        ax.set_xlabel("change of every delay; delays [s]")
        ax.grid(alpha=0.3)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _panel(
    plt: Any,
    fig: Any,
    ax: Any,
    grid: FloatArray,
    state: NDArray[np.int64],
    rows: list[float],
    cols: list[float],
    actual: dict[tuple[int, int], tuple[float, ...]],
    title: str,
    log: bool,
    who: str,
) -> None:
    from matplotlib.colors import LogNorm, Normalize

    ok = grid[state == 1]
    ok = ok[np.isfinite(ok) & (ok > 0)] if log else ok[np.isfinite(ok)]
    lo, hi = (float(ok.min()), float(ok.max())) if ok.size else (1.0, 1.0)
    if log:
        norm: Any = LogNorm(vmin=lo, vmax=hi if hi > lo else lo * 10)
        cmap = "viridis"
    else:  # a ratio: centred on 1
        half = max(abs(lo - 1.0), abs(hi - 1.0), 1e-3)
        norm, cmap = Normalize(vmin=1.0 - half, vmax=1.0 + half), "RdBu_r"
    shown = np.where(state == 1, grid, np.nan)
    if log:
        shown = np.where(shown > 0, shown, np.nan)
    im = ax.imshow(shown, origin="lower", cmap=cmap, norm=norm, aspect="auto")
    fig.colorbar(im, ax=ax)
    for (a, b), st in np.ndenumerate(state):
        if st == 0:
            ax.add_patch(
                plt.Rectangle(
                    (b - 0.5, a - 0.5), 1, 1, facecolor="0.85", hatch="//", edgecolor="0.6"
                )
            )
            ax.text(b, a, "not run", ha="center", va="center", fontsize=7, color="0.3")
        elif st == 2:
            ax.add_patch(plt.Rectangle((b - 0.5, a - 0.5), 1, 1, facecolor="black"))
            ax.text(b, a, "div", ha="center", va="center", fontsize=9, color="red", weight="bold")
        else:
            v = grid[a, b]
            txt = f"{v:.3g}" if math.isfinite(v) else "nan"
            level = float(norm(v)) if math.isfinite(v) and v > 0 else 0.0
            dark = level < 0.6 if log else abs(level - 0.5) > 0.3
            ax.text(
                b, a, txt, ha="center", va="center", fontsize=7, color="white" if dark else "black"
            )

    def ticks(axis: int, values: list[float]) -> list[str]:
        secs = [
            next((v[axis] for key, v in actual.items() if key[axis] == j), np.nan)
            for j in range(len(values))
        ]
        return [f"{_pct(s)}\n{_num(d, '.3f')}" for s, d in zip(values, secs, strict=True)]

    ax.set_yticks(range(len(rows)), ticks(0, rows))
    ax.set_xticks(range(len(cols)), ticks(1, cols))
    ax.set_ylabel(f"{who} D_1: change, seconds")
    ax.set_xlabel(f"{who} D_2: change, seconds")
    ax.set_title(title, fontsize=10)
