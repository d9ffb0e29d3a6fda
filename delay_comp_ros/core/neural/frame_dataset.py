"""Training data in the measured state's frame, from goal and tracking loops (core/invariance.py).

The loops are closed by the exact predictor with the unicycle's guided controller on seeded
references: figure-eights and circles of random size, speed, centre and phase (the robot
starts near the reference's pose at t = 0, perturbed), and goals up to 3 m away with any
heading. The operator samples are the dataset's (``pairs.assemble``: the exact cascade
re-run from each sampled X_k); every state of a sample, its Q and its target on the grid, is
then moved into the frame of X_k (``System.to_frame``), so P_1 always starts at the identity.
With ``reference_channels`` the fields of P_i (i >= 2) end with the loop's reference at the
window's grid times in X_k's frame (``invariance.reference_channels``, the channels the runtime
``FramedController`` builds), and the config records ``reference_features``. Every file also
keeps X_k in the odometry frame (``x_k``), from which the channels can be rebuilt.
The files have the format of ``data_files`` (``p{i}.npz``) with ``frame: true`` in their config.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from delay_comp_ros.core import references as refs
from delay_comp_ros.core.controllers import GuidedController
from delay_comp_ros.core.defaults import DT
from delay_comp_ros.core.delays import Delays, require_grid
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.invariance import N_REFERENCE, reference_channels, reference_params
from delay_comp_ros.core.neural import dataset
from delay_comp_ros.core.neural.data_files import save
from delay_comp_ros.core.neural.pairs import assemble, split_trajectories
from delay_comp_ros.core.registry import make_system
from delay_comp_ros.core.simulate import simulate_batch
from delay_comp_ros.core.types import FloatArray

KINDS = ("figure8", "circle", "goal")


@dataclass
class FrameDatasetConfig:
    """What generates a frame dataset; stored as JSON inside every file."""

    delays: tuple[float, ...] = (0.25, 0.6)
    dt: float = DT
    T: float = 6.0
    #: loops per kind of reference (figure8, circle, goal)
    loops: tuple[int, int, int] = (16, 8, 16)
    noise: float = 0.1
    start_offset: float = 0.1  # m of start position (and 3x rad of heading) off the reference
    sample_fraction: float = 0.1
    nx: int = 101
    seed: int = 1
    split: tuple[float, float, float] = (0.7, 0.15, 0.15)
    input_resampling: str = "average"
    #: P_i (i >= 2) fields end with the reference channels (False: the data of old checkpoints)
    reference_channels: bool = True

    def validate(self) -> None:
        """Raise ConfigError naming the first bad field."""
        checks = [
            ("loops", len(self.loops) == 3 and min(self.loops) >= 0 and sum(self.loops) >= 3,
             "three counts >= 0 (figure8, circle, goal), at least 3 loops in all"),
            ("T", max(self.delays) < self.T, "seconds longer than the longest delay"),
            ("noise", self.noise >= 0, "a number >= 0 (0 = off)"),
            ("sample_fraction", 0 < self.sample_fraction <= 1, "a number in (0, 1]"),
            ("start_offset", self.start_offset >= 0, "a number >= 0"),
        ]  # fmt: skip
        for name, ok, accepted in checks:
            if not ok:
                raise ConfigError(f"{name}: {getattr(self, name)!r} not accepted; give {accepted}")


def references(cfg: FrameDatasetConfig, rng: np.random.Generator) -> list[refs.Reference]:
    """The seeded references of the loops: figure-eights, circles, then goals (goals relative
    to the origin; ``starts`` puts the robot)."""
    out: list[refs.Reference] = []
    for kind, count in zip(KINDS, cfg.loops, strict=True):
        for _ in range(count):
            centre = (float(rng.uniform(-1, 1)), float(rng.uniform(-1, 1)))
            if kind == "figure8":
                size, speed = float(rng.uniform(0.6, 1.6)), float(rng.uniform(0.25, 0.75))
                lap = refs.lap_time(refs.figure_eight(size, speed))
                out.append(refs.figure_eight(size, speed, centre, -float(rng.uniform(0, lap))))
            elif kind == "circle":
                radius, speed = float(rng.uniform(0.5, 2.0)), float(rng.uniform(0.2, 0.7))
                lap = refs.lap_time(refs.circle(radius, speed))
                out.append(refs.circle(radius, speed, centre, -float(rng.uniform(0, lap))))
            else:
                r, a = float(rng.uniform(0.2, 3.0)), float(rng.uniform(-math.pi, math.pi))
                th = float(rng.uniform(-math.pi, math.pi))
                out.append(refs.goal(r * math.cos(a), r * math.sin(a), th))
    return out


def start_pose(
    ref: refs.Reference, cfg: FrameDatasetConfig, rng: np.random.Generator
) -> FloatArray:
    """Near the reference's pose at t = 0 (a goal's loop starts at the origin, any heading)."""
    if ref.is_goal:
        return np.array([0.0, 0.0, rng.uniform(-math.pi, math.pi)])
    pose = ref.at(0.0)[:3]
    off = cfg.start_offset * rng.uniform(-1, 1, 3) * np.array([1.0, 1.0, 3.0])
    return np.asarray(pose + off, dtype=np.float64)


def to_frame_parts(system: Any, parts: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The dataset's samples with every state moved into the frame of its X_k (P_1's Q)."""
    x_ref = np.asarray(parts[0]["q"], dtype=np.float64)
    out = []
    for part in parts:
        moved = dict(part)
        moved["q"] = system.to_frame(x_ref, part["q"])
        target = np.asarray(part["target"], dtype=np.float64)
        moved["target"] = system.to_frame(x_ref[:, None, :], target).astype(np.float32)
        out.append(moved)
    return out


def with_reference(
    system: Any, controller: GuidedController, parts: list[dict[str, Any]]
) -> list[dict[str, Any]]:
    """The samples of P_i (i >= 2) with the reference channels appended to their fields: r at
    the window's grid times, t0 + s phi, in the frame of X_k (P_1's Q, before ``to_frame``)."""
    x_ref = np.asarray(parts[0]["q"], dtype=np.float64)
    params = reference_params(controller)
    out = [parts[0]]
    for part in parts[1:]:
        nx = part["fields"].shape[1]
        times = part["t0"][:, None] + np.linspace(0.0, 1.0, nx)[None, :] * part["phi"][:, None]
        ch = reference_channels(system, params, x_ref, times).astype(np.float32)
        out.append(
            {**part, "fields": np.ascontiguousarray(np.concatenate([part["fields"], ch], 2))}
        )
    return out


def generate(cfg: FrameDatasetConfig, log: Any = None) -> list[dict[str, Any]]:
    """Simulate every loop, sample, move into the frames; one dict of arrays per predictor."""
    cfg.validate()
    system = make_system("unicycle")
    delays = Delays(tuple(cfg.delays), cfg.dt)
    require_grid(delays, "dataset generation")
    rng = np.random.default_rng(cfg.seed)
    loops = references(cfg, rng)
    n_steps = round(cfg.T / cfg.dt)
    per = max(1, round(cfg.sample_fraction * n_steps))
    split_of = split_trajectories(len(loops), cfg.split, rng)
    base = dataset.DatasetConfig(
        controller="guided",
        delays=tuple(cfg.delays),
        dt=cfg.dt,
        T=cfg.T,
        trajectories=len(loops),
        noise=cfg.noise,
        sample_fraction=cfg.sample_fraction,
        nx=cfg.nx,
        seed=cfg.seed,
        split=cfg.split,
        input_resampling=cfg.input_resampling,
    )
    pieces: list[list[dict[str, Any]]] = []
    for b, ref in enumerate(loops):
        controller = GuidedController()
        controller.set_reference(ref)
        x0 = start_pose(ref, cfg, rng)
        seed = int(rng.integers(0, 2**31 - 1))
        res = simulate_batch(system, controller, delays, x0[None], n_steps, cfg.noise, [seed])
        if not np.isfinite(res.x).all():
            raise ConfigError(f"frame dataset: loop {b} ({ref.label}) is not finite")
        step = np.sort(rng.choice(n_steps, per, replace=False))
        parts = assemble(
            base,
            system,
            controller,
            delays,
            res.x,
            res.u,
            np.zeros(per, dtype=np.int64),
            step,
            split_of[b : b + 1],
        )
        x_k = np.array(parts[0]["q"], dtype=np.float64)  # the measured states, odometry frame
        for part in parts:
            part["traj"] = np.full(per, b, dtype=np.int64)
            part["x_k"] = x_k
        if cfg.reference_channels:
            parts = with_reference(system, controller, parts)
        pieces.append(to_frame_parts(system, parts))
        if log:
            log(f"loop {b + 1}/{len(loops)}: {ref.label}")
    out = []
    for i in range(system.m):
        merged = {
            k: np.concatenate([p[i][k] for p in pieces]) for k in pieces[0][i] if k != "config"
        }
        config = json.loads(pieces[0][i]["config"])
        config.update(frame=True, frame_dataset=asdict(cfg), trajectories=len(loops))
        config["reference_features"] = N_REFERENCE if cfg.reference_channels and i > 0 else 0
        merged["config"] = json.dumps(config)
        out.append(merged)
    return out


def generate_and_save(
    cfg: FrameDatasetConfig, out_dir: str | Path, command: str, log: Any = None
) -> tuple[list[Path], float]:
    """Generate, save (``data_files.save``, ``command`` recorded in every file's config); the
    files and the wall time in seconds."""
    start = time.perf_counter()
    parts = generate(cfg, log)
    wall = time.perf_counter() - start
    extra = {"wall_time_s": round(wall, 2), "command": command}
    return save(parts, out_dir, extra), wall
