"""One ``delay-comp reproduce`` run: its folders, stage timings and collected results."""

from __future__ import annotations

import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from delay_comp_ros.studies.reproduce import ReproduceConfig


class Run:
    """One pipeline run: its folders, stage timings and collected results."""

    def __init__(
        self,
        cfg: ReproduceConfig,
        command: str,
        out: str | None = None,
        work_dir: str | None = None,
        models_dir: str | None = None,
        progress: bool = True,
    ) -> None:
        self.cfg = cfg
        #: the command line of the run, recorded in its datasets and results
        self.command = command
        out = out or (tempfile.mkdtemp(prefix="delay_comp_reproduce_") if cfg.quick else "results")
        self.out = Path(out)
        self.out.mkdir(parents=True, exist_ok=True)
        default_work = self.out / "work" if cfg.quick else Path("data/reproduce")
        self.work = Path(work_dir) if work_dir else default_work
        self.data_dir = self.work / "data"
        if cfg.use_shipped_models:
            self.models_dir: Path | None = Path(models_dir) if models_dir else None
        else:
            self.models_dir = Path(models_dir) if models_dir else self.work / "models"
        self.stages: list[dict[str, Any]] = []
        self.sizes: list[str] = []
        self.notes: list[str] = []
        self.results: dict[str, Any] = {}
        self.progress = progress

    def model_paths(self, kind: str, m: int = 2) -> list[Path]:
        """Checkpoints of one kind: the run's models folder or the shipped ones."""
        from delay_comp_ros.core.neural.predictor import default_model_paths

        paths = default_model_paths(kind, m)
        return [self.models_dir / p.name for p in paths] if self.models_dir else paths

    def stage(self, name: str, what: str, fn: Callable[[], None]) -> None:
        """Run one stage and record its wall time."""
        start = time.perf_counter()
        fn()
        wall = time.perf_counter() - start
        self.stages.append({"name": name, "wall_s": wall, "what": what})
        print(f"reproduce: {name} done in {wall:.1f} s", file=sys.stderr, flush=True)


def shown(path: Path) -> str:
    """A path relative to the working folder or the repository when it lies inside one."""
    resolved = Path(path).resolve()
    for base in (Path.cwd(), Path(__file__).resolve().parents[2]):
        if resolved.is_relative_to(base):
            return str(resolved.relative_to(base))
    return str(resolved)
