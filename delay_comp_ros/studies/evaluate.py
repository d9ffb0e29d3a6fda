"""SPEC §5 Table I: closed-loop test of the predictors on held-out initial states.

All trajectories of one predictor run at once: ``exact`` through the compiled ``simulate_batch``,
the baselines ``none`` and ``equalized`` one after the other through ``simulate``,
the neural predictors through a batched loop that makes the same calls as PredictorFeedback and
DelayedPlant (checked against simulate_batch in the tests), ``fixed_point`` (dx = 0.01, the
core's, one trajectory after the other: slow) through the same loop, optionally on fewer
trajectories.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from delay_comp_ros.core import defaults
from delay_comp_ros.core.delays import CommandHistory, Delays
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.metrics import prediction_errors, trajectory_l2, trajectory_l2_published
from delay_comp_ros.core.neural.rollout import BatchPredict, rollout_batch
from delay_comp_ros.core.predictors import Predictor
from delay_comp_ros.core.registry import PREDICTORS, make_controller, make_predictor, make_system
from delay_comp_ros.core.simulate import simulate_batch
from delay_comp_ros.core.types import DIVERGED_NORM, FloatArray
from delay_comp_ros.studies.paper import PAPER_TABLE_I


def test_initial_states(
    n_traj: int, seed: int, center: tuple[float, ...] = (1.0, 1.0, 1.0), halfwidth: float = 0.2
) -> tuple[FloatArray, NDArray[np.int64]]:
    """x0 uniform in center +/- halfwidth and the disturbance seeds, from a held-out seed."""
    rng = np.random.default_rng(seed)
    x0 = np.asarray(center) + rng.uniform(-halfwidth, halfwidth, (n_traj, len(center)))
    return x0, rng.integers(0, 2**31 - 1, n_traj)


def command_chatter(us: FloatArray, dt: float, seconds: float = 1.0) -> list[float]:
    """Per input, the mean |u_{k+1} - 2 u_k + u_{k-1}| over the first ``seconds`` of the loops
    (B, N, m), averaged over the finite loops: how much the commands jitter step to step (the
    exact predictor's are smooth: about 1e-4 for the unicycle after a zero history)."""
    k = max(3, min(us.shape[1], round(seconds / dt) + 1))
    d2 = np.abs(np.diff(us[:, :k], n=2, axis=1))
    ok = np.isfinite(d2).all(axis=(1, 2))
    if not ok.any():
        return [float("nan")] * us.shape[2]
    return [float(v) for v in d2[ok].mean(axis=(0, 1))]


def _row(
    name: str,
    xs: FloatArray,
    ps: FloatArray,
    delays: Delays,
    wall: float,
    extra: dict[str, Any],
    us: FloatArray | None = None,
) -> dict[str, Any]:
    l2 = [trajectory_l2(x, delays.dt) for x in xs]
    l2p = [trajectory_l2_published(x) for x in xs]
    errs = [prediction_errors(x, p, delays.steps) for x, p in zip(xs, ps, strict=True)]
    finite = np.isfinite(xs).all(axis=(1, 2))
    big = np.nanmax(np.linalg.norm(np.nan_to_num(xs, nan=np.inf), axis=-1), axis=1) > DIVERGED_NORM
    row = {
        "predictor": name,
        "l2_mean": float(np.mean(l2)),
        "l2_published_mean": float(np.mean(l2p)),
        "l2_each": [float(v) for v in l2],
        "ok_each": [bool(v) for v in (finite & ~big)],
        "final_norm_max": float(np.max(np.linalg.norm(xs[:, -1], axis=-1))),
        "diverged": int(np.sum(~finite | big)),
        "trajectories": int(xs.shape[0]),
        "wall_s": wall,
    }
    if us is not None:
        row["chatter"] = command_chatter(us, delays.dt)
    for i in range(delays.m):
        kept = [er[i] for er, ok in zip(errs, finite & ~big, strict=True) if ok]
        e = np.concatenate(kept) if kept else np.zeros(0)
        row[f"e{i + 1}_mean"] = float(e.mean()) if e.size else float("nan")
        row[f"e{i + 1}_max"] = float(e.max()) if e.size else float("nan")
    row.update(extra)
    return row


def evaluate_models(
    names: list[str],
    n_traj: int = 25,
    seed: int = 1000,
    T: float = 10.0,  # noqa: N803
    noise: float = 0.0,
    models_dir: str | None = None,
    threads: int = 1,
    system_name: str = "unicycle",
    fixed_point_trajectories: int = 25,
    delays_s: tuple[float, ...] | None = None,
) -> list[dict[str, Any]]:
    """One row of figures per predictor (see format_table); ``delays_s``: the delays of the
    loops (default the system's; a delay-generic model, e.g. fno_generic, serves any in its box)."""
    import torch

    torch.set_num_threads(threads)
    for name in names:
        if name not in PREDICTORS:
            raise ConfigError(f"predictors: unknown {name!r}; accepted: {', '.join(PREDICTORS)}")
    if n_traj < 1 or T <= 0:
        raise ConfigError("trajectories/T: give at least one trajectory and a positive T")
    system = make_system(system_name)
    controller = make_controller(None, system)
    delays = Delays(delays_s or system.default_delays, defaults.DT)
    x0, seeds = test_initial_states(n_traj, seed, system.default_x0)
    n_steps = round(T / delays.dt)
    rows = []
    for name in names:
        start = time.perf_counter()
        extra: dict[str, Any] = {}
        if name in ("exact", "published"):
            res = simulate_batch(
                system, controller, delays, x0, n_steps, noise, seeds, published=name == "published"
            )
            xs, ps, us = res.x, res.P, res.u
        elif name in ("none", "equalized"):
            xs, ps, us = step_by_step(name, system_name, delays, x0, T, noise, seeds)
        elif name == "fixed_point":
            fp = serial(make_predictor("fixed_point", system, controller, delays, dx=0.01))
            nf = min(fixed_point_trajectories, n_traj)
            xs, ps, us = rollout_batch(
                system, controller, delays, x0[:nf], n_steps, fp, noise, seeds[:nf]
            )
        else:
            from delay_comp_ros.core.neural.predictor import NeuralPredictor, default_model_paths

            paths = default_model_paths(name, delays.m)
            if models_dir:
                paths = [Path(models_dir) / p.name for p in paths]
            pred = NeuralPredictor(
                system, controller, delays, kind=name, model_paths=list(paths), threads=threads
            )

            def batch_predict(x: FloatArray, k: int, h: FloatArray, pr: Any = pred) -> FloatArray:
                out: FloatArray = pr.predict_batch(x, k, h)[0]
                return out

            xs, ps, us = rollout_batch(
                system, controller, delays, x0, n_steps, batch_predict, noise, seeds
            )
            errors = [c["training"]["errors"] for c in pred.checkpoints]
            extra = {
                "params": [int(c["parameter_count"]) for c in pred.checkpoints],
                "train_mse": [e["train_mse"] for e in errors],
                "val_mse": [e["val_mse"] for e in errors],
                "test_mse": [e.get("test_mse") for e in errors],
            }
        rows.append(_row(name, xs, ps, delays, time.perf_counter() - start, extra, us))
    exact = next((r for r in rows if r["predictor"] == "exact"), None)
    for r in rows:
        if exact is not None:
            r["l2_vs_exact_pct"] = l2_vs_exact_pct(r, exact)
    return rows


def l2_vs_exact_pct(row: dict[str, Any], exact: dict[str, Any]) -> float:
    """Mean trajectory L2 against exact's on the same (first len(row)) trajectories, in %."""
    ok = np.asarray(row.get("ok_each", [True] * len(row["l2_each"])), dtype=bool)
    ours = np.asarray(row["l2_each"])[ok]
    ref = np.asarray(exact["l2_each"][: ok.size])[ok]
    return 100.0 * (float(np.mean(ours)) / float(np.mean(ref)) - 1.0) if ok.any() else float("nan")


def _l2_cell(r: dict[str, Any], key: str, digits: int) -> str:
    """Mean over all trajectories; if some diverged, the mean over the others beside it."""
    ok = np.asarray(r.get("ok_each", []), dtype=bool)
    if ok.size and not ok.all():
        each = r["l2_each"] if key == "l2" else None
        if each is not None and ok.any():
            return f"diverged; {np.mean(np.asarray(each)[ok]):.{digits}f} over {int(ok.sum())}"
        return "diverged"
    return f"{r[key + '_mean' if key == 'l2' else key]:.{digits}f}"


def step_by_step(
    name: str,
    system_name: str,
    delays: Delays,
    x0: FloatArray,
    T: float,  # noqa: N803
    noise: float,
    seeds: NDArray[np.int64],
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """States (B, N+1, n), predictions and commands of loops closed one after the other by
    ``simulate`` (PredictorFeedback and DelayedPlant): for predictors whose commands are not
    kappa_i(P_i, t + D_i) of a stateless prediction (the baselines none and equalized)."""
    from delay_comp_ros.core.scenario import Scenario
    from delay_comp_ros.core.simulate import simulate

    runs = []
    with np.errstate(all="ignore"):  # the uncompensated loop diverges to inf
        for b in range(x0.shape[0]):
            scenario = Scenario(
                system=system_name,
                predictor=name,
                delays=delays.seconds,
                dt=delays.dt,
                T=T,
                x0=tuple(float(v) for v in x0[b]),
                noise=noise,
                seed=int(seeds[b]),
            )
            runs.append(simulate(scenario))
    return (
        np.stack([r.x for r in runs]),
        np.stack([r.P for r in runs]),
        np.stack([r.u for r in runs]),
    )


def serial(predictor: Predictor) -> BatchPredict:
    """A core predictor as a batched one: each trajectory in turn, with its own history."""

    def predict(x: FloatArray, k: int, hist: FloatArray) -> FloatArray:
        out = np.empty((x.shape[0], predictor.delays.m, predictor.system.n))
        for b in range(x.shape[0]):
            h = CommandHistory(predictor.delays, hist[b])
            h.next_step = k  # its window (steps k - d_m .. k - 1) is hist[b]
            out[b] = predictor.predict(x[b], k, h).P
        return out

    return predict


def _fmt(v: Any, scale: float = 1.0, digits: int = 3) -> str:
    if v is None:
        return "—"
    if isinstance(v, list):
        return "/".join(_fmt(x, scale, digits) for x in v)
    if isinstance(v, int):
        return f"{v:,}"
    return f"{v * scale:.{digits}f}"


def format_table(rows: list[dict[str, Any]]) -> str:
    """Markdown table: ours beside the paper's Table I (MSE in 1e-6, per predictor P_1/P_2)."""
    head = (
        "| predictor | params (P1/P2) | paper params | train MSE e-6 | paper | val MSE e-6 | paper "
        "| test MSE e-6 | L2 | vs exact % (non-diverged) | L2 published conv. | paper "
        "| e1 mean/max (non-diverged) | e2 mean/max | chatter (first s) "
        "| diverged | wall s |"
    )
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        paper = PAPER_TABLE_I.get(r["predictor"], {})
        lines.append(
            f"| {r['predictor']} | {_fmt(r.get('params'))} | {_fmt(paper.get('params'))} "
            f"| {_fmt(r.get('train_mse'), 1e6, 3)} | {_fmt(paper.get('train'), 1.0, 2)} "
            f"| {_fmt(r.get('val_mse'), 1e6, 3)} | {_fmt(paper.get('val'), 1.0, 2)} "
            f"| {_fmt(r.get('test_mse'), 1e6, 3)} | {_l2_cell(r, 'l2', 4)} "
            f"| {r.get('l2_vs_exact_pct', 0.0):+.2f} "
            f"| {_l2_cell(r, 'l2_published_mean', 3)} | {_fmt(paper.get('l2_pub'))} "
            f"| {r['e1_mean']:.2e}/{r['e1_max']:.2e} "
            f"| {r.get('e2_mean', 0):.2e}/{r.get('e2_max', 0):.2e} "
            f"| {'/'.join(f'{v:.1e}' for v in r.get('chatter', []))} "
            f"| {r['diverged']}/{r['trajectories']} | {r['wall_s']:.1f} |"
        )
    return "\n".join(lines)
