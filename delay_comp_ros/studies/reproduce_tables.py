"""The Markdown of Table I and Table II, ours beside the paper's figures, and their pages."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from delay_comp_ros.studies.paper import PAPER_DX, PAPER_SPEEDUP, PAPER_TABLE_I, PAPER_TABLE_II
from delay_comp_ros.studies.reproduce import grid_points


def _f(v: Any, digits: int = 3, scale: float = 1.0) -> str:
    if v is None:
        return "—"
    if isinstance(v, list | tuple):
        return " / ".join(_f(x, digits, scale) for x in v)
    if isinstance(v, int) and not isinstance(v, bool):
        return f"{v:,}"
    v = float(v) * scale
    return f"{v:.{digits}f}" if math.isfinite(v) else "—"


def _pct(v: Any) -> str:
    return f"{v:+.2f} %" if v is not None and math.isfinite(v) else "—"


def _e(v: Any) -> str:
    return f"{v:.2e}" if v is not None and math.isfinite(v) else "—"


def finite_l2(row: dict[str, Any], exact: dict[str, Any] | None) -> tuple[str, str]:
    """Mean L2 over the trajectories whose L2 is finite, and its change against exact's on the
    same trajectories, when some trajectory of the row is not finite (else the row's own)."""
    each = row.get("l2_each") or []
    ok = row.get("ok_each") or [True] * len(each)  # False: diverged (|X| > DIVERGED_NORM)
    keep = [i for i, v in enumerate(each) if v is not None and math.isfinite(v) and ok[i]]
    if not each or len(keep) == len(each):
        return _f(row["l2_mean"], 4), _pct(row.get("l2_vs_exact_pct"))
    if not keep:
        return "— (none finite, all diverged)", "—"
    mean = float(np.mean([each[i] for i in keep]))
    vs = "—"
    if exact is not None and exact.get("l2_each"):
        ref = float(np.mean([exact["l2_each"][i] for i in keep]))
        vs = _pct(100.0 * (mean / ref - 1.0)) + f" (on those {len(keep)})"
    return f"{mean:.4f} (mean of the {len(keep)} finite of {len(each)})", vs


def table1_markdown(rows: list[dict[str, Any]]) -> str:
    """Table I with the paper's figures beside ours (rows from ``evaluate_models``).

    Errors are the training code's MSE over grid points and states, in 1e-6 (per P_1 / P_2);
    the trajectory L2 is the mean over the test trajectories, correct and published convention.
    """
    head = [
        "predictor",
        "parameters (P1 / P2)",
        "paper parameters",
        "train MSE e-6 (P1 / P2)",
        "paper train",
        "val MSE e-6 (P1 / P2)",
        "paper val",
        "avg traj. L2",
        "avg traj. L2, published conv.",
        "paper (published conv.)",
        "L2 vs exact",
        "max e_1 / e_2",
        "command chatter (first s)",
        "diverged",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    exact = next((r for r in rows if r["predictor"] == "exact"), None)
    for r in rows:
        p: Any = PAPER_TABLE_I.get(r["predictor"], {})
        l2, vs = finite_l2(r, exact)
        params = r.get("params")
        total = f" (total {sum(params):,})" if isinstance(params, list) else ""
        cells = [
            r["predictor"],
            _f(params) + total,
            _f(p.get("params")),
            _f(r.get("train_mse"), 3, 1e6),
            _f(p.get("train"), 2),
            _f(r.get("val_mse"), 3, 1e6),
            _f(p.get("val"), 2),
            l2,
            "— (all diverged)"
            if r.get("diverged") == len(r.get("l2_each") or [0])
            else _f(r["l2_published_mean"], 3),
            _f(p.get("l2_pub"), 3),
            vs,
            f"{_e(r['e1_max'])} / {_e(r.get('e2_max'))}",
            " / ".join(_e(v) for v in r.get("chatter", [])) or "—",
            f"{r['diverged']}/{r['trajectories']}",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def table2_markdown(rows: list[dict[str, Any]]) -> str:
    """Table II: ms per control step here beside the paper's ms per prediction.

    ``rows``: {"method", "dx" (None for exact), "ms", "note"}; one row of the table per method.
    """
    methods: list[str] = []
    for r in rows:
        if r["method"] not in methods:
            methods.append(r["method"])
    head = ["method"]
    for dx in PAPER_DX:
        head += [f"dx {dx} (NX {grid_points(dx)}): here", "paper"]
    head += ["speed-up over fixed point at dx 0.0005: here", "paper"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    finest_fp = next(
        (
            r["ms"]
            for r in rows
            if r["method"] == "fixed_point" and r["dx"] == PAPER_DX[-1] and r["ms"] is not None
        ),
        None,
    )
    for name in methods:
        mine = {r["dx"]: r for r in rows if r["method"] == name}
        paper = PAPER_TABLE_II.get(name, (None,) * len(PAPER_DX))
        if None in mine:  # exact: no spatial grid; its cost is the same for every column
            cells = [f"{name} (dt grid, any dx)"]
            for j in range(len(PAPER_DX)):
                cells += [_f(mine[None]["ms"], 4), _f(paper[j])]
            finest = mine[None]["ms"]
        else:
            cells = [name]
            for j, dx in enumerate(PAPER_DX):
                got = mine.get(dx)
                cells += [
                    _f(got["ms"], 3)
                    if got and got["ms"] is not None
                    else (got["note"] if got and got.get("note") else "—"),
                    _f(paper[j]),
                ]
            finest = mine[PAPER_DX[-1]]["ms"] if PAPER_DX[-1] in mine else None
        speed = (
            f"{finest_fp / finest:.1f}x" if finest_fp and finest and name != "fixed_point" else "—"
        )
        cells += [speed, f"{PAPER_SPEEDUP[name]:.2f}x" if name in PAPER_SPEEDUP else "—"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


TABLE1_NOTE = (
    "Ours: mean over the test trajectories (held-out initial states x0 = (1, 1, 1) + U(-0.2, "
    "0.2)^3, no disturbance in the test loops), trajectory L2 = sqrt(int |X|^2 dt) and, beside "
    "it, the published code's convention sqrt(sum |X_k|^2 * 0.01) (about sqrt(10) larger), which "
    "is the one the paper's last column uses. Train / val errors: the training code's mean "
    "squared error over grid points and state components (the paper's unit), per predictor "
    "P_1 / P_2, in 1e-6. Command chatter: mean |u_(k+1) - 2 u_k + u_(k-1)| per input (v / omega) "
    "over the first second of the test loops, where the zero initial history makes the commands "
    "largest; the exact predictor's commands are smooth. Our fixed point is evaluated at "
    "dx = 0.01. The paper's figures come from its published code, whose P_2 drops kappa_1 on "
    "[D_1, D_2) (SPEC §3)."
)
TABLE2_NOTE = (
    "Ours: median ms per whole control step (both predictors of the cascade and the commands), "
    "batch 1, on one CPU thread (torch.set_num_threads(1)), all methods measured side by side "
    "in this run on states taken along a closed loop. The paper's figures are the mean over "
    "1,000 predictions, the fixed point on a laptop CPU and the networks on a GPU (RTX 4060). "
    "The neural predictors run at their grids: the FNO evaluates its kernel at any NX (one model, "
    "trained at NX 101); the paper's DeepONet has a dense head tied to the NX it was trained at "
    "(NX 101), so the other grids are not applicable to it. exact works on the dt grid (its cost "
    "does not depend on dx)."
)


def table_file(title: str, table: str, note: str, command: str) -> str:
    """A table page: the table, what its numbers are, and the command that made it."""
    return f"# {title}\n\n{table}\n\n{note}\n\nMade by: `{command}`\n"
