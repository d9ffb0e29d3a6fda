"""``delay-comp reproduce``: the paper's Table I, Table II and Figure 1, regenerated (SPEC §4, §5).

Pure parts of the pipeline: the sizes of a full and a quick run, the Markdown of both tables with
the paper's figures beside ours, Figure 1 (one closed loop, one colour per predictor, the paper's
layout: x, y, theta and the two inputs against time), and the ``results/`` README and JSON. The
stages themselves (dataset, training, evaluation, timing) are the repository's own functions and
commands, run in order by ``delay_comp_ros.cli.reproduce``.
"""

from __future__ import annotations

import math
import os
import platform
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from delay_comp_ros.core.simulate import SimResult
from delay_comp_ros.studies.paper import PAPER_DX as PAPER_DX
from delay_comp_ros.studies.paper import PAPER_SPEEDUP as PAPER_SPEEDUP
from delay_comp_ros.studies.paper import PAPER_TABLE_I as PAPER_TABLE_I
from delay_comp_ros.studies.paper import PAPER_TABLE_II as PAPER_TABLE_II

FIGURE_COLOURS = {
    "exact": "black",
    "fixed_point": "tab:green",
    "fno": "tab:blue",
    "deeponet": "tab:orange",
    "deeponet_compact": "tab:purple",
    "published": "tab:red",
}


#: One training recipe = the stages of ``delay-comp train`` per kind, in order. Keys are train
#: options (epochs, batch, lr, gamma, epoch_fraction, early_weight, early_steps, model), plus
#: "init": start from the previous stage's checkpoint, "on_policy": add pairs from loops closed
#: by the previous stage's models (``delay-comp dataset --rollout KIND``), and per kind
#: "input_resampling" of its dataset. "shipped" is the recipe of the shipped models (model card).
RECIPES: dict[str, dict[str, list[dict[str, Any]]]] = {
    "paper": {
        kind: [{"epochs": 30, "batch": 32, "lr": 1e-3, "gamma": 0.93}]
        for kind in ("fno", "deeponet", "deeponet_compact")
    },
    "shipped": {
        "fno": [
            {
                "epochs": 20,
                "batch": 32,
                "lr": 4e-3,
                "gamma": 0.78,
                "epoch_fraction": 0.25,
                "model": {"head": "integral"},
                "input_resampling": "average",
            },
            {
                "init": True,
                "epochs": 30,
                "batch": 64,
                "lr": 2e-3,
                "gamma": 0.85,
                "epoch_fraction": 0.25,
            },
        ],
        "deeponet": [
            {"epochs": 12, "batch": 128, "lr": 1e-3, "gamma": 0.75, "epoch_fraction": 0.25},
            {
                "init": True,
                "epochs": 12,
                "batch": 128,
                "lr": 5e-4,
                "gamma": 0.8,
                "epoch_fraction": 0.25,
                "early_weight": 10,
                "early_steps": 1500,
            },
        ],
        "deeponet_compact": [
            {
                "epochs": 60,
                "batch": 128,
                "lr": 2e-3,
                "gamma": 0.93,
                "epoch_fraction": 0.5,
                "early_weight": 10,
                "early_steps": 1500,
            },
        ],
    },
}
#: the shipped FNO's first stage, then an on-policy round (DAgger-style: loops closed by the
#: stage-1 models, labelled by the exact operator) in place of the plain continuation
RECIPES["on_policy"] = {
    **RECIPES["shipped"],
    "fno": [
        RECIPES["shipped"]["fno"][0],
        # the same pairs per epoch: half of them now come from the on-policy file
        {**RECIPES["shipped"]["fno"][1], "on_policy": True, "epoch_fraction": 0.125},
    ],
}
#: options of every stage of a quick run (tiny models, 2 epochs)
QUICK_STAGE = {"epochs": 2, "batch": 64, "epoch_fraction": 1.0}
QUICK_MODELS = {
    "fno": {"width": 8, "modes": 4, "layers": 2},
    "deeponet": {"width": 8},
    "deeponet_compact": {"width": 8},
}


def recipe_stages(recipe: str, kind: str, quick: bool, epochs: int | None) -> list[dict[str, Any]]:
    """The training stages of one kind: the recipe's, shrunk for a quick run, epochs overridden."""
    stages = [dict(st, model=dict(st.get("model", {}))) for st in RECIPES[recipe][kind]]
    for st in stages:
        if quick:
            st.update(QUICK_STAGE)
            if not st.get("init"):  # a stage from a checkpoint keeps its architecture
                st["model"].update(QUICK_MODELS[kind])
            if "early_steps" in st:
                st["early_steps"] = 200
        if epochs is not None:
            st["epochs"] = epochs
    return stages


def resampling_of(recipe: str, kind: str) -> str:
    """Input resampling of the dataset a kind trains on."""
    return str(RECIPES[recipe][kind][0].get("input_resampling", "point"))


@dataclass
class ReproduceConfig:
    """Sizes and seeds of a run; defaults are the paper's (SPEC §4, §5)."""

    trajectories: int = 100
    T_data: float = 10.0
    noise: float = 0.2
    nx: int = 101
    seed: int = 0
    kinds: tuple[str, ...] = ("fno", "deeponet")
    recipe: str = "shipped"
    #: overrides the epochs of every training stage when set
    epochs: int | None = None
    train_threads: int = 2
    #: torch device of the trainings (auto, cpu, cuda); checkpoints are saved from the CPU
    device: str = "cpu"
    test_trajectories: int = 25
    #: Table I's fixed_point loops: the first of the test trajectories (its L2 against exact's is
    #: taken on the same ones)
    table1_fixed_point_trajectories: int = 25
    test_seed: int = 1000
    T_test: float = 10.0
    table2_samples: int = 1000
    table2_fixed_point_samples: int = 100
    T_table2: float = 10.0
    figure_predictors: tuple[str, ...] = ("exact", "fno", "deeponet")
    quick: bool = False
    use_shipped_models: bool = False

    @classmethod
    def quick_run(cls) -> ReproduceConfig:
        """The same pipeline at a size CI affords (Table I and Figure 1 over 1 s: fixed_point
        costs about 10 ms a step on one thread)."""
        return cls(
            trajectories=4,
            T_data=2.0,
            test_trajectories=2,
            table1_fixed_point_trajectories=1,
            T_test=1.0,
            table2_samples=50,
            table2_fixed_point_samples=5,
            T_table2=2.0,
            quick=True,
        )

    def to_dict(self) -> dict[str, Any]:
        """Plain types."""
        return asdict(self)


def grid_points(dx: float) -> int:
    """Grid points of a window at spacing dx (1/dx + 1)."""
    return round(1.0 / dx) + 1


# ------------------------------------------------------------------------------------ tables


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


# ------------------------------------------------------------------------------------ figure


def plot_figure1(
    runs: dict[str, SimResult],
    state_names: tuple[str, ...],
    input_names: tuple[str, ...],
    path: Path,
    title: str = "",
) -> None:
    """States and inputs against time, one colour per predictor (the paper's Figure 1)."""
    from delay_comp_ros.recording.figures import pyplot as _pyplot

    plt = _pyplot()
    rows = len(state_names) + len(input_names)
    fig, axes = plt.subplots(rows, 1, figsize=(9, 2.0 * rows + 1), sharex=True)
    for k, (name, res) in enumerate(runs.items()):
        style = {
            "color": FIGURE_COLOURS.get(name, f"C{k}"),
            "lw": 1.6 if k == 0 else 1.2,
            "ls": "-" if k == 0 else ("--", ":", "-.")[(k - 1) % 3],
            "label": name,
        }
        for j in range(len(state_names)):
            axes[j].plot(res.t, res.x[:, j], **style)
        for j in range(len(input_names)):
            axes[len(state_names) + j].plot(res.t[:-1], res.u[:, j], **style)
    for ax, name in zip(axes, (*state_names, *input_names), strict=True):
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8, ncol=len(runs))
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ------------------------------------------------------------------------------------ results


def machine() -> dict[str, Any]:
    """Cores, CPU model and software of this machine."""
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        affinity = len(os.sched_getaffinity(0))
    except AttributeError:
        affinity = os.cpu_count() or 0
    import numba
    import torch

    return {
        "cores": affinity,
        "cpu": cpu,
        "platform": platform.platform(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "torch": torch.__version__,
    }


def clean_json(v: Any) -> Any:
    """Non-finite floats to None, numpy scalars and tuples to plain types (strict JSON)."""
    if isinstance(v, dict):
        return {str(k): clean_json(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [clean_json(x) for x in v]
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, Path):
        return str(v)
    return v


def readme_markdown(res: dict[str, Any]) -> str:
    """results/README.md: command, stages and wall times, machine, seeds, sizes, the tables."""
    cfg, m = res["config"], res["machine"]
    lines = [
        "# Reproducing the paper: Table I, Table II, Figure 1",
        "",
        f"Command: `{res['command']}`  ",
        f"Total wall time: {res['wall_time_s']:.1f} s  ",
        f"Machine: {m['cores']} cores ({m['cpu']}), {m['platform']}; Python {m['python']}, "
        f"numpy {m['numpy']}, numba {m['numba']}, torch {m['torch']} (CPU)",
        "",
        "| stage | wall time [s] | what |",
        "|---|---|---|",
    ]
    for st in res["stages"]:
        lines.append(f"| {st['name']} | {st['wall_s']:.1f} | {st['what']} |")
    lines += ["", "## Sizes and seeds", ""]
    lines += [f"* {item}" for item in res["sizes"]]
    lines += [
        "",
        "## Table I",
        "",
        res["table1_md"],
        "",
        "## Table II",
        "",
        res["table2_md"],
        "",
        "## Figure 1",
        "",
        "![figure1](figure1.png)",
        "",
        res["figure1_caption"],
        "",
    ]
    if res.get("notes"):
        lines += ["## Notes", ""] + [f"* {n}" for n in res["notes"]] + [""]
    lines += [f"Configuration: `{cfg}`", ""]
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
