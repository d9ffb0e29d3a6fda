"""Training data for the predictor operators (SPEC §4).

Closed loops under the exact predictor (``simulate_batch``, compiled, all trajectories at once),
initial states uniform in x0 +/- halfwidth, a uniform disturbance on the state derivative, zero
initial history. A fraction of the steps of each trajectory is sampled; for each sampled step k
the exact cascade is re-run from the measured X_k and the history of commands (so the targets
are the predictor operator's outputs, not the disturbed future), and one sample per predictor
P_i is written: Q, the in-flight inputs U_i..U_m on the model grid (zero-order hold point
samples, or cell averages with ``input_resampling = "average"``, see ``grids``), the time
features along the window (i >= 2), phi, and P_i on the grid (linear between dt points).

With a delay box (``delay_box``: one [lo, hi] interval in seconds per input) every trajectory
draws its own delays on the dt grid, uniformly inside the box and strictly increasing
(D_1 < ... < D_m), so the pairs of one file have windows of many lengths phi: the data of a
delay-generic predictor. ``delays`` is then the box's centre on the dt grid.

File format (``numpy.savez``, one file per predictor, ``p{i}.npz`` with i from 1):
    q (S, n) float64, fields (S, NX, c) float32, phi (S,) float64, t0 (S,) float64 (time of the
    window start), target (S, NX, n) float32, traj (S,) int64, step (S,) int64, split (S,) int8
    (0 train, 1 val, 2 test, by trajectory), config: JSON string of the generating configuration;
    with a delay box also delays (S, m) float64, the delays of each pair's trajectory.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from delay_comp_ros.core import kernels
from delay_comp_ros.core.controllers import Controller
from delay_comp_ros.core.defaults import DT
from delay_comp_ros.core.delays import Delays
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.neural import grids
from delay_comp_ros.core.registry import make_controller, make_system
from delay_comp_ros.core.simulate import simulate_batch
from delay_comp_ros.core.systems import System


def command_line() -> str:
    """The running command as a user types it: the program's name without its folder."""
    prog = Path(sys.argv[0]).name if sys.argv and sys.argv[0] else "delay-comp"
    if prog.endswith(".py") or prog in ("-c", "-m"):
        prog = "delay-comp"
    return " ".join([prog, *sys.argv[1:]])


FloatArray = NDArray[np.float64]
SPLITS = {"train": 0, "val": 1, "test": 2}


@dataclass
class DatasetConfig:
    """What generates a dataset; stored as JSON inside every file."""

    system: str = "unicycle"
    controller: str = "pomet"
    delays: tuple[float, ...] = (0.25, 0.6)
    dt: float = DT
    T: float = 10.0
    trajectories: int = 100
    x0_center: tuple[float, ...] = (1.0, 1.0, 1.0)
    x0_halfwidth: float = 0.2
    noise: float = 0.2
    sample_fraction: float = 0.2
    nx: int = 101
    seed: int = 0
    split: tuple[float, float, float] = (0.7, 0.15, 0.15)
    input_resampling: str = "point"
    #: the predictor that closes the loops: "exact" (SPEC §4), or a neural kind whose
    #: checkpoints lie in ``rollout_models`` ("" = the shipped ones). Targets are always the
    #: exact operator's on the visited states and histories (on-policy data, DAgger-style).
    rollout: str = "exact"
    rollout_models: str = ""
    #: one (lo, hi) interval of seconds per input: each trajectory draws its own delays in it
    #: (empty: every trajectory at ``delays``)
    delay_box: tuple[tuple[float, float], ...] = ()
    #: a sub-box of ``delay_box`` the trajectories draw their delays from (empty: the whole box),
    #: to add pairs where a model is weak; the files keep ``delay_box`` (the model's)
    draw_box: tuple[tuple[float, float], ...] = ()
    #: the --device asked (auto, cpu, cuda), recorded; the loops run on the CPU (the exact ones
    #: are compiled CPU code, a neural rollout uses the CPU inference path)
    device: str = "cpu"
    extra: dict[str, Any] = field(default_factory=dict)

    def validate(self) -> None:
        """Raise ConfigError naming the first bad field."""
        checks = [
            ("trajectories", self.trajectories >= 1, "an integer >= 1"),
            ("T", self.T > 0, "a positive number of seconds"),
            ("noise", self.noise >= 0, "a number >= 0 (0 = off)"),
            ("sample_fraction", 0 < self.sample_fraction <= 1, "a number in (0, 1]"),
            ("nx", self.nx >= 8, "an integer >= 8"),
            ("x0_halfwidth", self.x0_halfwidth >= 0, "a number >= 0"),
            (
                "split",
                len(self.split) == 3 and abs(sum(self.split) - 1) < 1e-9 and min(self.split) >= 0,
                "three fractions summing to 1",
            ),
        ]
        for name, ok, accepted in checks:
            if not ok:
                raise ConfigError(f"{name}: {getattr(self, name)!r} not accepted; give {accepted}")
        grids.check_resampling(self.input_resampling)
        if self.delay_box:
            check_box(self.delay_box, len(self.delays), self.dt)
        if self.draw_box:
            check_sub_box(self.draw_box, self.delay_box, len(self.delays), self.dt)
        if self.rollout == "exact":
            return
        from delay_comp_ros.core.neural.predictor import NAMES  # torch: only for a neural rollout

        if self.rollout not in NAMES:
            raise ConfigError(
                f"rollout: {self.rollout!r} not accepted; give exact or one of {', '.join(NAMES)}"
            )


def check_box(box: Any, m: int, dt: float) -> tuple[tuple[float, float], ...]:
    """The delay box as m (lo, hi) pairs, or ConfigError naming it: 0 < lo <= hi, and room for
    D_1 < ... < D_m on the dt grid."""
    try:
        pairs = tuple((float(lo), float(hi)) for lo, hi in box)
    except (TypeError, ValueError):
        pairs = ()
    ok = len(pairs) == m and all(0 < lo <= hi for lo, hi in pairs)
    if ok:
        ok = all(
            pairs[i + 1][1] - pairs[i][0] >= dt - 1e-12 and pairs[i + 1][1] > pairs[i][0]
            for i in range(m - 1)
        ) and all(math.floor(hi / dt + 1e-9) >= math.ceil(lo / dt - 1e-9) for lo, hi in pairs)
    if not ok:
        raise ConfigError(
            f"delay_box: {list(box)!r} not accepted; give {m} intervals lo:hi of seconds with "
            "0 < lo <= hi, one per input, that leave room for D_1 < ... < D_m"
        )
    return pairs


def check_sub_box(sub: Any, box: Any, m: int, dt: float) -> tuple[tuple[float, float], ...]:
    """The draw box as m (lo, hi) pairs inside ``box``, or ConfigError naming it."""
    pairs = check_box(sub, m, dt)
    if not box or any(
        lo < a - 1e-12 or hi > b + 1e-12 for (lo, hi), (a, b) in zip(pairs, box, strict=True)
    ):
        given = "no delay box" if not box else f"the delay box {[list(b) for b in box]!r}"
        raise ConfigError(
            f"draw_box: {[list(p) for p in pairs]!r} not accepted with {given}; give intervals "
            "inside --delay-box"
        )
    return pairs


def box_centre(box: tuple[tuple[float, float], ...], dt: float) -> tuple[float, ...]:
    """The centre of the box on the dt grid (strictly increasing where the box allows)."""
    steps: list[int] = []
    for lo, hi in box:
        k = round(0.5 * (lo + hi) / dt)
        if steps and k <= steps[-1]:
            k = steps[-1] + 1
        steps.append(k)
    return tuple(k * dt for k in steps)


def draw_delays(
    box: tuple[tuple[float, float], ...], dt: float, n: int, rng: np.random.Generator
) -> NDArray[np.int64]:
    """(n, m) delay steps drawn uniformly on the dt grid inside the box with d_1 < ... < d_m
    (rejection sampling)."""
    lo = np.array([math.ceil(a / dt - 1e-9) for a, _ in box], dtype=np.int64)
    hi = np.array([math.floor(b / dt + 1e-9) for _, b in box], dtype=np.int64)
    out = np.empty((n, len(box)), dtype=np.int64)
    filled = 0
    while filled < n:
        cand = rng.integers(lo, hi + 1, size=(2 * (n - filled) + 8, len(box)))
        cand = cand[(np.diff(cand, axis=1) > 0).all(axis=1)][: n - filled]
        out[filled : filled + cand.shape[0]] = cand
        filled += cand.shape[0]
    return out


def generate(cfg: DatasetConfig, progress: bool = True) -> list[dict[str, Any]]:
    """Simulate and sample; one dict of arrays per predictor (the file contents)."""
    cfg.validate()
    system = make_system(cfg.system)
    controller = make_controller(cfg.controller, system)
    delays = Delays(tuple(cfg.delays), cfg.dt)
    if system.step_kernel is None or controller.kappa_kernel is None:
        raise ConfigError(
            f"system: {cfg.system!r} has no numba kernels; dataset generation needs them"
        )
    if len(cfg.x0_center) != system.n:
        raise ConfigError(
            f"x0_center: {list(cfg.x0_center)} needs {system.n} values for {cfg.system!r}"
        )
    rng = np.random.default_rng(cfg.seed)
    n_traj, n_steps = cfg.trajectories, round(cfg.T / cfg.dt)
    x0 = np.asarray(cfg.x0_center) + rng.uniform(
        -cfg.x0_halfwidth, cfg.x0_halfwidth, (n_traj, system.n)
    )
    seeds = rng.integers(0, 2**31 - 1, n_traj)
    per = max(1, round(cfg.sample_fraction * n_steps))
    step = np.concatenate([np.sort(rng.choice(n_steps, per, replace=False)) for _ in range(n_traj)])
    traj = np.repeat(np.arange(n_traj), per)
    split_of_traj = _split_trajectories(n_traj, cfg.split, rng)
    if cfg.delay_box:
        each = draw_delays(tuple(cfg.draw_box or cfg.delay_box), cfg.dt, n_traj, rng)
        return _generate_box(
            cfg, system, controller, x0, seeds, traj, step, split_of_traj, each, progress
        )
    xs_all, us_all = _closed_loops(cfg, system, controller, delays, x0, seeds, progress)
    finite = np.isfinite(xs_all).all(axis=(1, 2))
    if cfg.rollout == "exact" and not finite.all():
        raise ConfigError(
            "dataset: a simulated trajectory is not finite; lower noise or check delays"
        )
    bad = ~finite | _diverged(xs_all)
    if cfg.rollout != "exact" and bad.any():
        print(
            f"dataset: {int(bad.sum())} of {n_traj} loops closed by {cfg.rollout} diverged; "
            "their pairs are left out",
            file=sys.stderr,
        )
        keep = ~bad[traj]
        traj, step = traj[keep], step[keep]
        xs_all[bad], us_all[bad] = 0.0, 0.0
    return _assemble(cfg, system, controller, delays, xs_all, us_all, traj, step, split_of_traj)


def _generate_box(
    cfg: DatasetConfig,
    system: System,
    controller: Controller,
    x0: FloatArray,
    seeds: NDArray[np.int64],
    traj: NDArray[np.int64],
    step: NDArray[np.int64],
    split_of_traj: NDArray[np.int8],
    each: NDArray[np.int64],
    progress: bool = True,
) -> list[dict[str, Any]]:
    """One closed loop per trajectory at its own delays (exact predictor, or the delay-generic
    neural cascade of ``cfg.rollout`` for on-policy pairs), its pairs sampled as in the
    fixed-delay case; the files' arrays concatenated in trajectory order. Loops closed by the
    network that diverge are left out (one line on stderr)."""
    n_traj = x0.shape[0]
    parts: list[list[dict[str, Any]]] = []
    kept: list[int] = []
    bar = _bar(progress, n_traj)
    loops = _box_loops(cfg, system, controller)
    chunk = 1 if cfg.rollout == "exact" else BOX_ROLLOUT_BATCH
    for a in range(0, n_traj, chunk):
        group = range(a, min(a + chunk, n_traj))
        delays = [Delays(tuple(float(d) * cfg.dt for d in each[b]), cfg.dt) for b in group]
        xs, us = loops(delays, x0[a : group.stop], seeds[a : group.stop])
        bad = np.asarray(~np.isfinite(xs).all(axis=(1, 2)), dtype=bool)
        if cfg.rollout == "exact" and bad.any():
            raise ConfigError(
                "dataset: a simulated trajectory is not finite; lower noise or check delays"
            )
        if cfg.rollout != "exact":
            bad |= _diverged(xs)
        for j, b in enumerate(group):
            if bad[j]:
                continue
            mine = traj == b
            parts.append(
                _assemble(
                    cfg,
                    system,
                    controller,
                    delays[j],
                    xs[j : j + 1],
                    us[j : j + 1],
                    np.zeros(int(mine.sum()), dtype=np.int64),
                    step[mine],
                    split_of_traj[b : b + 1],
                )
            )
            kept.append(b)
        bar.update(len(group))
    bar.close()
    if len(kept) < n_traj:
        print(
            f"dataset: {n_traj - len(kept)} of {n_traj} loops closed by {cfg.rollout} diverged; "
            "their pairs are left out",
            file=sys.stderr,
        )
    if not kept:
        raise ConfigError(f"rollout: every loop closed by {cfg.rollout} diverged; no pairs left")
    out = []
    for i in range(system.m):
        pieces = [p[i] for p in parts]
        sizes = [len(p["q"]) for p in pieces]
        merged = {k: np.concatenate([p[k] for p in pieces]) for k in pieces[0] if k != "config"}
        merged["traj"] = np.repeat(np.array(kept, dtype=np.int64), sizes)
        merged["delays"] = np.repeat(each[kept] * cfg.dt, sizes, axis=0)
        config = json.loads(pieces[0]["config"])
        config.update(window_steps=None, delay_box=[list(p) for p in cfg.delay_box])
        merged["config"] = json.dumps(config)
        out.append(merged)
    return out


#: loops of a neural box rollout closed together (one network call per step for all of them,
#: each at its own delays)
BOX_ROLLOUT_BATCH = 16

BoxLoops = Callable[[list[Delays], FloatArray, NDArray[np.int64]], tuple[FloatArray, FloatArray]]


def _box_loops(cfg: DatasetConfig, system: System, controller: Controller) -> BoxLoops:
    """(xs (B, N+1, n), us (B, N, m)) of loops from x0 (B, n), loop b at delays[b], closed by
    ``cfg.rollout``: exact (compiled), or a delay-generic neural cascade whose box holds
    ``cfg.delay_box`` (in this process, one torch thread)."""
    n_steps = round(cfg.T / cfg.dt)
    if cfg.rollout == "exact":

        def exact(
            delays: list[Delays], x0: FloatArray, seeds: NDArray[np.int64]
        ) -> tuple[FloatArray, FloatArray]:
            (one,) = delays
            res = simulate_batch(system, controller, one, x0, n_steps, cfg.noise, seeds)
            return res.x, res.u

        return exact
    from delay_comp_ros.core.neural.predictor import NeuralPredictor
    from delay_comp_ros.core.neural.rollout import mixed_delay_predict, rollout_batch

    models = _rollout_models(cfg, system, controller)

    def neural(
        delays: list[Delays], x0: FloatArray, seeds: NDArray[np.int64]
    ) -> tuple[FloatArray, FloatArray]:
        preds = [
            NeuralPredictor(system, controller, d, kind=cfg.rollout, models=models, threads=1)
            for d in delays
        ]
        predict = mixed_delay_predict(preds)
        xs, _, us = rollout_batch(
            system, controller, delays, x0, n_steps, predict, cfg.noise, seeds
        )
        return xs, us

    return neural


def _rollout_models(
    cfg: DatasetConfig, system: System, controller: Controller
) -> list[tuple[Any, dict[str, Any]]]:
    """The rollout's checkpoints (``cfg.rollout_models`` or the shipped ones), loaded once;
    ConfigError unless they are delay-generic and their box holds the data's box."""
    from delay_comp_ros.core.neural.checkpoint import box_text, load_checkpoint
    from delay_comp_ros.core.neural.predictor import default_model_paths, model_kind

    paths = default_model_paths(cfg.rollout, system.m)
    if cfg.rollout_models:
        paths = [Path(cfg.rollout_models) / p.name for p in paths]
    models = [
        load_checkpoint(
            path,
            kind=model_kind(cfg.rollout),
            system=system.name,
            controller=getattr(controller, "learned_with", controller.name),
            predictor_index=i + 1,
        )
        for i, path in enumerate(paths)
    ]
    want = [list(b) for b in cfg.delay_box]
    for path, (_, ck) in zip(paths, models, strict=True):
        box = ck.get("delay_box") or []
        covers = len(box) == len(want) and all(
            lo - 1e-9 <= a and b <= hi + 1e-9 for (lo, hi), (a, b) in zip(box, want, strict=True)
        )
        if not covers:
            held = f"covers {box_text(box)}" if box else "serves fixed delays only"
            raise ConfigError(
                f"rollout: {cfg.rollout!r} not accepted with delay box {box_text(want)}: "
                f"{str(path)!r} {held}; give a delay-generic model (fno_generic) whose box "
                "holds the data's"
            )
    return models


def _diverged(xs: FloatArray) -> NDArray[np.bool_]:
    """Loops (B, N+1, n) that left |X| <= DIVERGED_NORM, as Table I counts them."""
    from delay_comp_ros.core.neural.rollout import DIVERGED_NORM

    norms = np.linalg.norm(np.nan_to_num(xs, nan=np.inf), axis=-1)
    return np.asarray(norms.max(axis=1) > DIVERGED_NORM)


def _closed_loops(
    cfg: DatasetConfig,
    system: System,
    controller: Controller,
    delays: Delays,
    x0: FloatArray,
    seeds: NDArray[np.int64],
    progress: bool,
) -> tuple[FloatArray, FloatArray]:
    """States (B, N+1, n) and commands (B, N, m) of the loops closed by ``cfg.rollout``."""
    n_traj, n_steps = x0.shape[0], round(cfg.T / cfg.dt)
    if cfg.rollout != "exact":
        return _neural_loops(cfg, x0, seeds, progress)
    xs_all = np.empty((n_traj, n_steps + 1, system.n))
    us_all = np.empty((n_traj, n_steps, system.m))
    chunk = max(1, min(n_traj, 20))
    bar = _bar(progress, n_traj)
    for a in range(0, n_traj, chunk):  # chunks only to show progress
        part = slice(a, a + chunk)
        res = simulate_batch(system, controller, delays, x0[part], n_steps, cfg.noise, seeds[part])
        xs_all[part], us_all[part] = res.x, res.u
        bar.update(min(chunk, n_traj - a))
    bar.close()
    return xs_all, us_all


def _neural_loops(
    cfg: DatasetConfig, x0: FloatArray, seeds: NDArray[np.int64], progress: bool
) -> tuple[FloatArray, FloatArray]:
    """The loops closed by the neural predictor, in chunks over one process per core (one torch
    thread each: a second intra-op thread made a batched step several times slower here)."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    n_traj = x0.shape[0]
    workers = max(1, min(n_traj, os.cpu_count() or 1))
    chunk = max(1, -(-n_traj // (2 * workers)))
    parts = [slice(a, a + chunk) for a in range(0, n_traj, chunk)]
    bar = _bar(progress, n_traj)
    saved = {k: os.environ.get(k) for k in _BLAS_THREADS}
    os.environ.update(dict.fromkeys(_BLAS_THREADS, "1"))  # read by the workers' BLAS at start
    results: list[tuple[FloatArray, FloatArray]] = []
    try:
        with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as pool:
            futures = [pool.submit(_rollout_chunk, asdict(cfg), x0[p], seeds[p]) for p in parts]
            for future in futures:
                results.append(future.result())
                bar.update(results[-1][0].shape[0])
    except BrokenProcessPool as exc:
        # e.g. a calling script without an `if __name__ == "__main__":` guard, or one read from
        # stdin: spawned workers cannot start from it
        print(
            f"dataset: worker processes could not run ({exc}); closing the remaining loops "
            "in this process (slower)",
            file=sys.stderr,
        )
        for p in parts[len(results) :]:
            results.append(_rollout_chunk(asdict(cfg), x0[p], seeds[p]))
            bar.update(results[-1][0].shape[0])
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
    bar.close()
    return np.concatenate([r[0] for r in results]), np.concatenate([r[1] for r in results])


_BLAS_THREADS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def _rollout_chunk(
    cfg_dict: dict[str, Any], x0: FloatArray, seeds: NDArray[np.int64]
) -> tuple[FloatArray, FloatArray]:
    """(xs, us) of the loops from x0 closed by the configuration's neural predictor (one
    worker process, one torch thread)."""
    from delay_comp_ros.core.neural.predictor import NeuralPredictor, default_model_paths
    from delay_comp_ros.core.neural.rollout import rollout_batch

    cfg = DatasetConfig(**cfg_dict)
    system = make_system(cfg.system)
    controller = make_controller(cfg.controller, system)
    delays = Delays(tuple(cfg.delays), cfg.dt)
    paths = default_model_paths(cfg.rollout, delays.m)
    if cfg.rollout_models:
        paths = [Path(cfg.rollout_models) / p.name for p in paths]
    pred = NeuralPredictor(
        system, controller, delays, kind=cfg.rollout, model_paths=list(paths), threads=1
    )

    def predict(x: FloatArray, k: int, h: FloatArray) -> FloatArray:
        return pred.predict_batch(x, k, h)[0]

    n_steps = round(cfg.T / cfg.dt)
    xs, _, us = rollout_batch(system, controller, delays, x0, n_steps, predict, cfg.noise, seeds)
    return xs, us


def _assemble(
    cfg: DatasetConfig,
    system: System,
    controller: Controller,
    delays: Delays,
    xs: FloatArray,
    us: FloatArray,
    traj: NDArray[np.int64],
    step: NDArray[np.int64],
    split_of_traj: NDArray[np.int8],
) -> list[dict[str, Any]]:
    m, n, nx, n_s = system.m, system.n, cfg.nx, traj.size
    q = np.empty((m, n_s, n))
    f = np.zeros((m, n_s, nx, m), dtype=np.float32)
    p = np.empty((m, n_s, nx, n), dtype=np.float32)
    kern = kernels.build(system.step_kernel, controller.kappa_kernel)
    hist0 = np.zeros((delays.max_steps, m))
    avg_w, avg_span = _average_tables(delays.steps, nx)
    kern.pairs(  # compiled once per system/controller pair and cached on disk (kernels.py)
        xs,
        us,
        hist0,
        traj,
        step,
        delays.steps_array(),
        delays.dt,
        kernels.FUTURE_KAPPA,
        nx,
        q,
        f,
        p,
        cfg.input_resampling == "average",
        avg_w,
        avg_span,
        kernels.params_of(controller),
    )
    s = np.linspace(0.0, 1.0, nx)
    out = []
    for i in range(m):
        lo = delays.steps[i - 1] if i > 0 else 0
        phi = (delays.steps[i] - lo) * delays.dt
        t0 = (step + lo) * delays.dt
        fields = f[i, :, :, i:]
        if i > 0 and controller.n_time_features:
            tf = controller.time_features(t0[:, None] + s[None, :] * phi).astype(np.float32)
            fields = np.concatenate([fields, tf], axis=2)
        out.append(
            {
                "q": q[i],
                "fields": np.ascontiguousarray(fields),
                "phi": np.full(n_s, phi),
                "t0": t0,
                "target": p[i],
                "traj": traj,
                "step": step,
                "split": split_of_traj[traj],
                "config": json.dumps(
                    {**asdict(cfg), "predictor_index": i + 1, "window_steps": [lo, delays.steps[i]]}
                ),
            }
        )
    return out


def _average_tables(steps: tuple[int, ...], nx: int) -> tuple[FloatArray, NDArray[np.int64]]:
    """Cell-average weights of every window, padded to (m, nx, W), and each row's nonzero
    span (m, nx, 2) as [first, last + 1) step relative to the window start."""
    m = len(steps)
    mats = [grids.average_matrix(*grids.window_bounds(steps, i), nx) for i in range(m)]
    w = np.zeros((m, nx, max(a.shape[1] for a in mats)))
    span = np.zeros((m, nx, 2), dtype=np.int64)
    for i, a in enumerate(mats):
        w[i, :, : a.shape[1]] = a
        nz = a > 0
        span[i, :, 0] = nz.argmax(axis=1)
        span[i, :, 1] = a.shape[1] - nz[:, ::-1].argmax(axis=1)
    return w, span


def _split_trajectories(
    n_traj: int, split: tuple[float, float, float], rng: np.random.Generator
) -> NDArray[np.int8]:
    """Split label per trajectory (train/val/test by whole trajectories, shuffled)."""
    n_val = int(round(split[1] * n_traj))
    n_test = int(round(split[2] * n_traj))
    labels = np.zeros(n_traj, dtype=np.int8)
    order = rng.permutation(n_traj)
    labels[order[n_traj - n_val - n_test : n_traj - n_test]] = 1
    labels[order[n_traj - n_test :]] = 2
    return labels


def _bar(progress: bool, total: int) -> Any:
    from tqdm import tqdm

    return tqdm(
        total=total,
        desc="closed loops",
        unit="traj",
        disable=not progress,
        file=sys.stderr,
        mininterval=0.5,
    )


def save(
    parts: list[dict[str, Any]], out_dir: str | Path, extra: dict[str, Any] | None = None
) -> list[Path]:
    """Write p{i}.npz files under out_dir; extra goes into each file's config JSON."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for i, part in enumerate(parts, start=1):
        arrays = dict(part)
        if extra:
            arrays["config"] = json.dumps({**json.loads(part["config"]), **extra})
        path = out / f"p{i}.npz"
        np.savez(path, **arrays)
        paths.append(path)
    return paths


@dataclass
class OperatorData:
    """One predictor's samples, loaded."""

    q: FloatArray
    fields: NDArray[np.float32]
    phi: FloatArray
    t0: FloatArray
    target: NDArray[np.float32]
    traj: NDArray[np.int64]
    step: NDArray[np.int64]
    split: NDArray[np.int8]
    config: dict[str, Any]

    def subset(self, name: str) -> OperatorData:
        """The train, val or test part."""
        mask = self.split == SPLITS[name]
        return OperatorData(
            self.q[mask],
            self.fields[mask],
            self.phi[mask],
            self.t0[mask],
            self.target[mask],
            self.traj[mask],
            self.step[mask],
            self.split[mask],
            self.config,
        )

    def __len__(self) -> int:
        return int(self.q.shape[0])


def load(path: str | Path) -> OperatorData:
    """Read a p{i}.npz file (ConfigError naming the file if it is not one)."""
    keys = ("q", "fields", "phi", "t0", "target", "traj", "step", "split")
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in keys}
            config = json.loads(str(z["config"]))
    except (OSError, KeyError, ValueError) as exc:
        raise ConfigError(
            f"data: {str(path)!r} is not a dataset file written by `delay-comp dataset` "
            f"({type(exc).__name__}: {exc})"
        ) from None
    return OperatorData(**arrays, config=config)


#: configuration keys that must agree for datasets to be trained on together
COMPATIBLE_KEYS = (
    "system",
    "controller",
    "delays",
    "dt",
    "nx",
    "predictor_index",
    "window_steps",
    "input_resampling",
    "delay_box",
)


def concatenate(parts: list[OperatorData], names: list[str]) -> OperatorData:
    """Several files of one predictor as one dataset (each keeps its own split); ConfigError
    naming the file and key when their generating configurations disagree."""
    first = parts[0].config
    for part, name in zip(parts[1:], names[1:], strict=True):
        for key in COMPATIBLE_KEYS:
            if part.config.get(key) != first.get(key):
                raise ConfigError(
                    f"data: {name!r} has {key} = {part.config.get(key)!r}, {names[0]!r} has "
                    f"{first.get(key)!r}; train together only files of the same predictor, "
                    "grid and delays"
                )
    if len(parts) == 1:
        return parts[0]
    arrays = {
        key: np.concatenate([getattr(p, key) for p in parts])
        for key in ("q", "fields", "phi", "t0", "target", "traj", "step", "split")
    }
    config = {
        **first,
        "sources": [
            {"path": n, "rollout": p.config.get("rollout", "exact"), "size": len(p)}
            for p, n in zip(parts, names, strict=True)
        ],
    }
    return OperatorData(**arrays, config=config)


def generate_and_save(
    cfg: DatasetConfig, out_dir: str | Path, progress: bool = True
) -> tuple[list[Path], float]:
    """Generate, save; returns the files and the wall time in seconds."""
    start = time.perf_counter()
    parts = generate(cfg, progress)
    wall = time.perf_counter() - start
    paths = save(parts, out_dir, {"wall_time_s": round(wall, 2), "command": command_line()})
    return paths, wall
