"""``delay-comp reproduce --quick``: the whole pipeline at CI size, as a user runs it."""

from __future__ import annotations

import json
import re
import subprocess
import sys

import pytest

from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import simulate

CLI = [sys.executable, "-m", "delay_comp_ros.cli"]


def _numbers(line: str) -> list[float]:
    return [float(v) for v in re.findall(r"(?<![\w.])-?\d+\.\d+(?![\w.])", line)]


def _row(text: str, name: str) -> str:
    rows = [ln for ln in text.splitlines() if ln.startswith(f"| {name} ")]
    assert rows, f"no row {name!r} in\n{text}"
    return rows[0]


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    proc = subprocess.run(
        [*CLI, "reproduce", "--quick", "--out", str(out), "--no-progress"],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out


def test_tables_have_ours_beside_the_papers(quick):
    t1 = (quick / "table1.md").read_text()
    for name in ("exact", "fixed_point", "fno", "deeponet"):
        _row(t1, name)
    fp = _numbers(_row(t1, "fixed_point"))
    assert 5.131 in fp and any(v > 0 and v != 5.131 for v in fp)  # ours and the paper's
    assert "42,211" in _row(t1, "fno") and "1,124,824" in _row(t1, "deeponet")
    t2 = (quick / "table2.md").read_text()
    fp2 = _numbers(_row(t2, "fixed_point"))
    paper = [8.762, 17.735, 97.676, 218.740]
    assert all(p in fp2 for p in paper)
    ours = [v for v in fp2 if v not in paper]
    assert len(ours) == 4 and all(v > 0 for v in ours)
    assert _numbers(_row(t2, "fno"))  # the FNO runs at every grid
    assert "n/a" in _row(t2, "deeponet")  # the paper's DeepONet is tied to its grid
    assert "GPU" in t2 and "one CPU thread" in t2


def test_figure_is_a_readable_png(quick):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = quick / "figure1.png"
    data = path.read_bytes()
    assert data.startswith(b"\x89PNG\r\n\x1a\n") and len(data) > 20_000
    image = plt.imread(path)
    assert image.ndim == 3 and image.shape[0] > 600 and image.shape[1] > 600
    assert image[..., :3].std() > 0.05  # not a blank canvas


def test_results_json_and_readme(quick):
    res = json.loads((quick / "results.json").read_text())
    for key in (
        "command",
        "wall_time_s",
        "config",
        "machine",
        "stages",
        "sizes",
        "seeds",
        "dataset",
        "models",
        "table1",
        "table2",
        "figure1",
        "paper",
    ):
        assert key in res, key
    assert [s["name"] for s in res["stages"]] == [
        "dataset",
        "training",
        "table1",
        "table2",
        "figure1",
    ]
    assert res["machine"]["cores"] >= 1 and res["config"]["quick"] is True
    # one dataset per input resampling of the recipe (fno: cell averages, deeponet: points)
    assert sorted(res["dataset"]) == ["average", "point"]
    for part in res["dataset"].values():
        assert part["files"][0]["samples"] == 4 * 400  # 4 trajectories x 20 % of 2000
    t_test = res["config"]["T_test"]
    exact = simulate(Scenario(x0=tuple(res["figure1"]["x0"]), T=t_test)).summary()["l2"]
    assert res["figure1"]["l2"]["exact"] == pytest.approx(exact, rel=1e-12)
    rows = {r["predictor"]: r for r in res["table1"]}
    # fixed_point runs the first test loop only (quick); its L2 against exact's on that loop
    assert rows["fixed_point"]["trajectories"] == 1 and rows["exact"]["trajectories"] == 2
    assert rows["fixed_point"]["l2_mean"] == pytest.approx(rows["exact"]["l2_each"][0], rel=1e-3)
    assert abs(rows["fixed_point"]["l2_vs_exact_pct"]) < 0.1
    readme = (quick / "README.md").read_text()
    assert "reproduce --quick" in readme and "cores" in readme and "seed" in readme


def test_on_policy_recipe_trains_on_the_loops_of_its_first_stage(tmp_path):
    """``--recipe on_policy``: stage 2 of the FNO reads an on-policy dataset closed by the
    stage-1 checkpoints, beside the exact-loop file."""
    from delay_comp_ros.cli import build_parser
    from delay_comp_ros.cli import reproduce as cli_rp
    from delay_comp_ros.core.neural.checkpoint import read_checkpoint
    from delay_comp_ros.studies.reproduce_training import stage_dataset, stage_training

    args = build_parser().parse_args(
        [
            "reproduce",
            "--quick",
            "--recipe",
            "on_policy",
            "--kinds",
            "fno",
            "--out",
            str(tmp_path),
            "--no-progress",
        ]
    )
    run = cli_rp.run_of(args)
    stage_dataset(run)
    stage_training(run)
    on_policy = tmp_path / "work" / "on_policy" / "fno_stage2"
    assert sorted(p.name for p in on_policy.glob("p*.npz")) == ["p1.npz", "p2.npz"]
    for i in (1, 2):
        ck = read_checkpoint(tmp_path / "work" / "models" / f"fno_p{i}.pt")
        sources = ck["data"]["sources"]
        assert [s["rollout"] for s in sources] == ["exact", "fno"]
        assert ck["training"]["config"]["init"].endswith(f"stage1/fno_p{i}.pt")
    stage2 = [t for t in run.results["trained_models"] if t["stage"] == 2]
    assert len(stage2) == 2 and all("on_policy/fno_stage2" in t["command"] for t in stage2)
