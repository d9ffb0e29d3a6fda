"""One predictor operator from data files to a checkpoint: load, train, describe, save."""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.neural.checkpoint import save_checkpoint
from delay_comp_ros.core.neural.data_files import OperatorData, concatenate, load
from delay_comp_ros.core.neural.models import OperatorModel
from delay_comp_ros.core.neural.train import Tensors, TrainConfig, evaluate, ranges, train


@dataclass
class Fitted:
    """A trained operator: where its checkpoint went, the model, the training record, the meta."""

    path: Path
    model: OperatorModel
    record: dict[str, Any]
    meta: dict[str, Any]

    def summary(self) -> str:
        """One line: the checkpoint, its size, parameters, wall time and errors."""
        e = self.record["errors"]
        return (
            f"wrote {self.path} ({self.path.stat().st_size / 1e6:.2f} MB): {self.model.kind} "
            f"P_{self.meta['predictor_index']}, {self.model.parameter_count()} parameters, "
            f"{self.record['wall_time_s']:.0f} s; "
            f"mse train {e['train_mse']:.3e} val {e['val_mse']:.3e} "
            f"test {e.get('test_mse', float('nan')):.3e}; "
            f"rel L2 val {e['val_rel_l2']:.3e}"
        )


def errors_by_data(
    model: OperatorModel, files: Sequence[OperatorData], paths: Sequence[str]
) -> list[dict[str, Any]]:
    """Validation and test errors of the model on each data file on its own."""
    return [
        {
            "path": path,
            "rollout": part.config.get("rollout", "exact"),
            **{
                f"{s}_{k}": v
                for s in ("val", "test")
                if len(part.subset(s))
                for k, v in evaluate(model, Tensors.of(part.subset(s))).items()
            },
        }
        for path, part in zip(paths, files, strict=True)
    ]


def checkpoint_meta(
    data: OperatorData, paths: Sequence[str], record: dict[str, Any]
) -> dict[str, Any]:
    """What a checkpoint stores beside the weights: the data's system and grid, ranges, record."""
    dc = data.config
    return {
        "system": dc["system"],
        "controller": dc["controller"],
        "delays": list(dc["delays"]),
        "dt": dc["dt"],
        "predictor_index": dc["predictor_index"],
        "n_predictors": len(dc["delays"]),
        "phi": float(data.phi[0]),
        "phi_range": [float(data.phi.min()), float(data.phi.max())],
        **({"delay_box": [list(b) for b in dc["delay_box"]]} if dc.get("delay_box") else {}),
        "time_features": int(
            data.fields.shape[2]
            - (len(dc["delays"]) - dc["predictor_index"] + 1)
            - int(dc.get("reference_features", 0))
        ),
        **(
            {"reference_features": int(dc["reference_features"])}
            if dc.get("reference_features")
            else {}
        ),
        "ranges": ranges(data.subset("train")),
        "input_resampling": dc.get("input_resampling", "point"),
        "training": record,
        "data": {**dc, "path": ", ".join(paths), "size": len(data)},
    }


def fit(
    data_paths: Sequence[str | Path],
    cfg: TrainConfig,
    out: str | Path,
    progress: bool = True,
    command: str = "",
    log: Callable[[str], None] | None = None,
) -> Fitted:
    """Train on the files (one predictor's, each keeping its split) and save the checkpoint to
    out; ``command`` is the command line recorded in the training record."""
    cfg.validate()
    paths = [str(p) for p in data_paths]
    files = [load(path) for path in paths]
    data = concatenate(files, paths)
    model, record = train(data, cfg, progress=progress, log=log, command=command)
    if len(files) > 1:
        record["errors_by_data"] = errors_by_data(model, files, paths)
    meta = checkpoint_meta(data, paths, record)
    return Fitted(save_checkpoint(out, model, meta), model, record, meta)


@dataclass
class FitJob:
    """One training for :func:`fit_all`: data files, recipe, checkpoint path, recorded command."""

    data: list[str]
    cfg: TrainConfig
    out: str
    command: str
    progress: bool = False

    def run(self) -> str:
        """Train and save; the summary line."""
        return fit(self.data, self.cfg, self.out, self.progress, self.command).summary()


def _worker(job: FitJob, conn: Any) -> None:
    """Body of one worker process: report that it started, then the summary line or the error."""
    conn.send(("started", ""))
    try:
        conn.send(("done", job.run()))
    except ConfigError as exc:
        conn.send(("config", str(exc)))
    except Exception as exc:  # noqa: BLE001 - any failure is reported to the parent as text
        conn.send(("failed", f"{type(exc).__name__}: {exc}"))
    finally:
        conn.close()


def fit_all(jobs: Sequence[FitJob], parallel: bool) -> list[str]:
    """Run the trainings, each in its own spawned worker process: all side by side when parallel,
    else one after the other; their summary lines in job order. A failure stops the others and
    raises ConfigError naming the job's command; when workers cannot start (a calling script
    without a main guard, or one read from stdin) the remaining jobs run in this process."""
    groups = [list(jobs)] if parallel else [[job] for job in jobs]
    lines: list[str] = []
    for n, group in enumerate(groups):
        try:
            lines += _run_group(group)
        except _NotStartedError as exc:
            print(
                f"training: worker processes could not run ({exc}); training the remaining "
                "operators in this process",
                file=sys.stderr,
            )
            for job in [j for g in groups[n:] for j in g]:
                lines.append(_in_process(job))
            break
    return lines


class _NotStartedError(Exception):
    """A worker process exited before it could report."""


def _run_group(group: Sequence[FitJob]) -> list[str]:
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    workers = []
    try:
        for job in group:
            recv, send = ctx.Pipe(duplex=False)
            proc = ctx.Process(target=_worker, args=(job, send), daemon=True)
            proc.start()
            send.close()
            workers.append((proc, recv, job))
        lines = []
        for proc, recv, job in workers:
            lines.append(_result(proc, recv, job))
        return lines
    finally:
        for proc, recv, _ in workers:
            if proc.is_alive():
                proc.terminate()
            proc.join()
            recv.close()


def _result(proc: Any, recv: Any, job: FitJob) -> str:
    """The summary line of one worker, or the error it reports."""
    started = False
    try:
        while True:
            state, text = recv.recv()
            if state == "started":
                started = True
                continue
            break
    except EOFError:
        proc.join()
        if not started:
            raise _NotStartedError(f"exit {proc.exitcode}") from None
        state, text = "failed", f"the worker process died (exit {proc.exitcode})"
    if state == "done":
        return str(text)
    raise ConfigError(f"training: `{job.command}` failed: {text}")


def _in_process(job: FitJob) -> str:
    """One training in this process, its torch thread count restored afterwards."""
    import torch

    threads = torch.get_num_threads()
    try:
        return job.run()
    finally:
        torch.set_num_threads(threads)
