"""Write delay_comp_ros/models/MODEL_CARD.md from the shipped checkpoints (their training
records), an `evaluate-models --json` file and optionally a latency table (bench/neural.py).

    .venv/bin/python bench/neural_card.py --evaluation /tmp/eval.json [--latency /tmp/lat.md]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from delay_comp_ros.core.neural.checkpoint import read_checkpoint
from delay_comp_ros.core.neural.predictor import MODELS_DIR
from delay_comp_ros.studies.evaluate import format_table

KINDS = ("fno", "deeponet", "deeponet_compact")


def model_rows() -> list[str]:
    lines = [
        "| model | params | data (train/val/test pairs) | recipe | epochs (best) | wall s "
        "| train MSE e-6 | val MSE e-6 | test MSE e-6 | val rel L2 | test rel L2 | size MB |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for kind in KINDS:
        for i in (1, 2):
            path = MODELS_DIR / f"{kind}_p{i}.pt"
            if not path.exists():
                lines.append(f"| {kind} P_{i} | (missing) |" + " |" * 10)
                continue
            ck = read_checkpoint(path)
            tr, e, s = ck["training"], ck["training"]["errors"], ck["training"]["samples"]
            c = tr["config"]
            recipe = (
                f"AdamW lr {c['lr']:g} wd {c['weight_decay']:g}, gamma {c['gamma']:g}, "
                f"batch {c['batch']}, epoch fraction {c.get('epoch_fraction', 1.0):g}, "
                f"seed {c['seed']}, {c['threads']} thread{'s' if c['threads'] != 1 else ''}"
            )
            if ck["config"].get("head", "direct") != "direct":
                recipe += f"; {ck['config']['head']} head"
            if ck.get("input_resampling", "point") != "point":
                recipe += f"; inputs by {ck['input_resampling']}"
            if c.get("init"):
                recipe += "; continued from the previous stage"
            sources = ck["data"].get("sources") or []
            if len(sources) > 1:
                recipe += "; data: " + " + ".join(f"{x['rollout']} loops" for x in sources)
            lines.append(
                f"| {kind} P_{i} | {ck['parameter_count']:,} "
                f"| {s['train']:,}/{s['val']:,}/{s['test']:,} "
                f"| {recipe} | {c['epochs']} ({tr['best_epoch']}) | {tr['wall_time_s']:.0f} "
                f"| {e['train_mse'] * 1e6:.3f} | {e['val_mse'] * 1e6:.3f} "
                f"| {e['test_mse'] * 1e6:.3f} | {e['val_rel_l2']:.2e} | {e['test_rel_l2']:.2e} "
                f"| {path.stat().st_size / 1e6:.2f} |"
            )
    return lines


def by_data_rows() -> list[str]:
    """Errors of the models trained on several files, per file (exact and on-policy loops)."""
    lines = [
        "| model | data file | loops closed by | val MSE e-6 | test MSE e-6 | val rel L2 |",
        "|---|---|---|---|---|---|",
    ]
    for kind in KINDS:
        for i in (1, 2):
            path = MODELS_DIR / f"{kind}_p{i}.pt"
            if not path.exists():
                continue
            for e in read_checkpoint(path)["training"].get("errors_by_data", []):
                lines.append(
                    f"| {kind} P_{i} | `{e['path']}` | {e['rollout']} "
                    f"| {e['val_mse'] * 1e6:.3f} | {e['test_mse'] * 1e6:.3f} "
                    f"| {e['val_rel_l2']:.2e} |"
                )
    return lines if len(lines) > 2 else []


def reproduce_commands(results: Path) -> list[str]:
    """Every training command of a ``delay-comp reproduce`` run, stage by stage."""
    res = json.loads(results.read_text())
    out = [
        f"Made by `{res['command']}` (total {res['wall_time_s']:.0f} s; stages: "
        + ", ".join(f"{st['name']} {st['wall_s']:.0f} s" for st in res["stages"])
        + "):",
        "",
    ]
    out += [f"    {t['command']}" for t in res.get("trained_models", [])]
    return out + [
        "",
        *[
            f"* {line}"
            for line in res.get("sizes", [])
            if line.startswith(("dataset", "training", "fno stage"))
        ],
    ]


def commands() -> list[str]:
    out = []
    for kind in KINDS:
        for i in (1, 2):
            path = MODELS_DIR / f"{kind}_p{i}.pt"
            if path.exists():
                ck = read_checkpoint(path)
                out.append(
                    "    "
                    + ck["training"]["command"].replace("/work/main/", "").replace(".venv/bin/", "")
                )
                data_cmd = ck["data"].get("command", "")
    return out + ["", f"Data: `{data_cmd}` (wall time {ck['data'].get('wall_time_s', '?')} s)."]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--evaluation", required=True)
    ap.add_argument("--latency", default=None)
    ap.add_argument("--notes", default=None, help="markdown file appended as is")
    ap.add_argument(
        "--reproduce",
        default=None,
        help="results.json of the `delay-comp reproduce` run that trained the models",
    )
    args = ap.parse_args(argv)
    rows = json.loads(Path(args.evaluation).read_text())
    text = [
        "# Model card: shipped neural predictor operators",
        "",
        "Unicycle, Pomet controller, delays D = (0.25, 0.6) s, dt = 1 ms, grid NX = 101 points per "
        "window. One checkpoint per predictor: `{kind}_p1.pt` (P_1: Q, U_1, U_2 on [t - D_1, t) "
        "and [t - D_2, t - D_2 + D_1), phi = 0.25) and `{kind}_p2.pt` (P_2: Q = P_1, U_2 on "
        "[t - D_2 + D_1, t), cos 3t and sin 3t along the window, phi = 0.35).",
        "",
        "Errors: MSE over samples, grid points and state components in state units squared "
        "(the paper's Table I unit), and relative L2 = sqrt(sum err^2 / sum (P - Q)^2). The split "
        "is by trajectory (70/15/15 of 100 closed loops, dataset seed 0).",
        "",
        *model_rows(),
        "",
        *(
            ["Models trained on several files, errors per file:", "", *by_data_rows(), ""]
            if by_data_rows()
            else []
        ),
        "## Commands",
        "",
        *(reproduce_commands(Path(args.reproduce)) if args.reproduce else commands()),
        "",
        "## Closed loop (`delay-comp evaluate-models`)",
        "",
        format_table(rows),
        "",
    ]
    if args.latency:
        text += [
            "## Latency (`bench/neural.py`), ms per control step, batch 1",
            "",
            Path(args.latency).read_text().strip(),
            "",
        ]
    if args.notes:
        text += [Path(args.notes).read_text().strip(), ""]
    (MODELS_DIR / "MODEL_CARD.md").write_text("\n".join(text))
    print(f"wrote {MODELS_DIR / 'MODEL_CARD.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
