"""Training data for the predictor operators (SPEC §4): closed loops, sampled into pairs.

Closed loops under the exact predictor (``simulate_batch``, compiled, all trajectories at once),
initial states uniform in x0 +/- halfwidth, a uniform disturbance on the state derivative, zero
initial history. A fraction of the steps of each trajectory is sampled, and one sample per
predictor P_i is made at each sampled step (``pairs``: the exact cascade re-run from X_k). With
``rollout`` a neural kind the loops are closed by the network instead (``on_policy``).

With a delay box (``delay_box``: one [lo, hi] interval in seconds per input) every trajectory
draws its own delays on the dt grid, uniformly inside the box and strictly increasing
(D_1 < ... < D_m), so the pairs of one file have windows of many lengths phi: the data of a
delay-generic predictor. ``delays`` is then the box's centre on the dt grid.

The files are ``data_files``' (``p{i}.npz``, one per predictor).
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from delay_comp_ros.core.controllers import Controller
from delay_comp_ros.core.defaults import DT
from delay_comp_ros.core.delays import Delays, require_grid
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.neural import grids, on_policy
from delay_comp_ros.core.neural.data_files import save
from delay_comp_ros.core.neural.delay_box import check_box, check_sub_box, draw_delays
from delay_comp_ros.core.neural.pairs import assemble, split_trajectories
from delay_comp_ros.core.registry import make_controller, make_system
from delay_comp_ros.core.simulate import simulate_batch
from delay_comp_ros.core.systems import System
from delay_comp_ros.core.types import FloatArray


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


def generate(cfg: DatasetConfig, progress: bool = True) -> list[dict[str, Any]]:
    """Simulate and sample; one dict of arrays per predictor (the file contents)."""
    cfg.validate()
    system = make_system(cfg.system)
    controller = make_controller(cfg.controller, system)
    delays = Delays(tuple(cfg.delays), cfg.dt)
    require_grid(delays, "dataset generation")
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
    split_of_traj = split_trajectories(n_traj, cfg.split, rng)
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
    bad = ~finite | on_policy.diverged(xs_all)
    if cfg.rollout != "exact" and bad.any():
        on_policy.say_left_out(int(bad.sum()), n_traj, cfg.rollout)
        keep = ~bad[traj]
        traj, step = traj[keep], step[keep]
        xs_all[bad], us_all[bad] = 0.0, 0.0
    return assemble(cfg, system, controller, delays, xs_all, us_all, traj, step, split_of_traj)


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
    chunk = 1 if cfg.rollout == "exact" else on_policy.BOX_ROLLOUT_BATCH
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
            bad |= on_policy.diverged(xs)
        for j, b in enumerate(group):
            if bad[j]:
                continue
            mine = traj == b
            parts.append(
                assemble(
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
        on_policy.say_left_out(n_traj - len(kept), n_traj, cfg.rollout)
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


def _box_loops(cfg: DatasetConfig, system: System, controller: Controller) -> on_policy.BoxLoops:
    """(xs (B, N+1, n), us (B, N, m)) of loops from x0 (B, n), loop b at delays[b], closed by
    ``cfg.rollout``: exact (compiled), or a delay-generic neural cascade whose box holds
    ``cfg.delay_box`` (``on_policy.box_loops``)."""
    if cfg.rollout != "exact":
        return on_policy.box_loops(cfg, system, controller)
    n_steps = round(cfg.T / cfg.dt)

    def exact(
        delays: list[Delays], x0: FloatArray, seeds: NDArray[np.int64]
    ) -> tuple[FloatArray, FloatArray]:
        (one,) = delays
        res = simulate_batch(system, controller, one, x0, n_steps, cfg.noise, seeds)
        return res.x, res.u

    return exact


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
        bar = _bar(progress, n_traj)
        xs, us = on_policy.neural_loops(cfg, x0, seeds, bar)
        bar.close()
        return xs, us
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


def _bar(progress: bool, total: int) -> Any:
    """The progress bar of the closed loops (on stderr; off without ``progress``)."""
    from tqdm import tqdm

    return tqdm(
        total=total,
        desc="closed loops",
        unit="traj",
        disable=not progress,
        file=sys.stderr,
        mininterval=0.5,
    )


def generate_and_save(
    cfg: DatasetConfig, out_dir: str | Path, command: str, progress: bool = True
) -> tuple[list[Path], float]:
    """Generate, save; returns the files and the wall time in seconds. ``command`` (the command
    line that asked for the data) is recorded in every file's config."""
    start = time.perf_counter()
    parts = generate(cfg, progress)
    wall = time.perf_counter() - start
    paths = save(parts, out_dir, {"wall_time_s": round(wall, 2), "command": command})
    return paths, wall
