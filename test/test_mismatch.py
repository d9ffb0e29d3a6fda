"""``delay-comp mismatch`` on a tiny grid, and the divergence marking of the study."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from delay_comp_ros.core.delays import Delays
from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import simulate
from delay_comp_ros.core.types import DIVERGED_NORM
from delay_comp_ros.studies.mismatch_cells import make_cells, run_stats

CLI = [sys.executable, "-m", "delay_comp_ros.cli"]


def _png_ok(path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = path.read_bytes()
    assert data.startswith(b"\x89PNG\r\n\x1a\n") and len(data) > 10_000
    image = plt.imread(path)
    assert image.ndim == 3 and image.shape[0] > 200 and image.shape[1] > 400


def test_tiny_grid_matched_cell_equals_plain_run_and_mismatch_errs(tmp_path):
    out = subprocess.run(
        [
            *CLI,
            "mismatch",
            "--out",
            str(tmp_path),
            "--predictors",
            "exact,fixed_point",
            "--scales=-0.2,0",
            "--slow-scales=-0.2,0",
            "--fixed-point-cells",
            "diagonal",
            "--generalisation-scales",
            "none",
            "--T",
            "1",
            "--no-progress",
        ],
        capture_output=True,
        text=True,
        timeout=280,
        check=False,
    )
    assert out.returncode == 0, out.stderr
    data = json.loads((tmp_path / "mismatch.json").read_text())
    exact = {tuple(r["scales"]): r for r in data["mismatch"]["exact"]}
    assert len(exact) == 4
    plain = simulate(Scenario(T=1.0)).summary()["l2"]
    matched = exact[(0.0, 0.0)]
    assert matched["l2"] == pytest.approx(plain, rel=1e-12, abs=1e-12)
    assert matched["l2_rel"] == pytest.approx(1.0)
    assert max(matched["pred_err_max"]) < 1e-12
    for scales, row in exact.items():
        assert row["status"] == "ok"
        if scales != (0.0, 0.0):
            assert max(row["pred_err_mean"]) > 1e-4, scales
            assert row["l2"] != pytest.approx(plain, rel=1e-6)
    # actual plant delays are whole steps of the requested ones
    assert exact[(-0.2, -0.2)]["plant_delays"] == pytest.approx([0.2, 0.48])
    fp = {tuple(r["scales"]): r for r in data["mismatch"]["fixed_point"]}
    assert set(fp) == {(0.0, 0.0), (-0.2, -0.2)}
    assert fp[(0.0, 0.0)]["l2"] == pytest.approx(plain, rel=1e-4)
    assert max(fp[(-0.2, -0.2)]["pred_err_mean"]) > 1e-4
    readme = (tmp_path / "README.md").read_text()
    assert "| exact | -20 % | -20 % | 0.200 | 0.480 |" in readme
    assert "Wall time:" in readme and "Command:" in readme
    for name in ("exact", "fixed_point"):
        _png_ok(tmp_path / f"heatmap_{name}.png")


def test_cells_round_to_steps_and_flag_unsorted():
    cells = make_cells(Delays((0.25, 0.6), 1e-3), [(0.0, 0.1234, 3.0), (-0.9, 0.0)])
    by = {c.scales: c for c in cells}
    assert by[(0.1234, 0.0)].delays == pytest.approx((0.281, 0.6))
    assert by[(0.0, -0.9)].delays is None and "unsorted" in by[(0.0, -0.9)].note
    assert by[(0.0, 0.0)].matched


def test_run_stats_marks_divergence_and_non_finite():
    """Diverged: |X| (the norm) above DIVERGED_NORM somewhere, or not finite."""
    t = np.linspace(0.0, 1.0, 11)
    calm = np.stack([np.exp(-t)] * 3, axis=1)
    inside = calm * 0.99 * DIVERGED_NORM / np.sqrt(3.0)  # |X(0)| just under the bound
    wild = calm * DIVERGED_NORM  # |X(0)| = sqrt(3) DIVERGED_NORM
    broken = calm.copy()
    broken[5, 0] = np.nan
    xs = np.stack([calm, inside, wild, broken])
    ps = np.zeros((4, 10, 2, 3))
    l2s, div, _, maxes = run_stats(xs, ps, (1, 2), 0.1)
    assert div == [False, False, True, True]
    assert np.isfinite(l2s[0]) and np.isinf(l2s[3])
    assert l2s[2] == pytest.approx(DIVERGED_NORM * l2s[0])
    assert maxes[0][0] == pytest.approx(np.linalg.norm(calm[1]))


def test_bad_scales_exit_2(tmp_path):
    out = subprocess.run(
        [*CLI, "mismatch", "--out", str(tmp_path), "--scales", "a,b", "--T", "1"],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert out.returncode == 2
    assert "scales" in out.stderr and "Traceback" not in out.stderr


def test_neural_generalisation_needs_the_opt_in_and_retargets(tmp_path):
    """A tiny FNO trained at (0.25, 0.6) s is refused at other delays unless opted in."""
    from delay_comp_ros.core.errors import ConfigError
    from delay_comp_ros.studies.mismatch import ALLOW_OTHER_DELAYS, Study, StudyConfig

    data, models = tmp_path / "data", tmp_path / "models"
    steps = [
        ["dataset", "--out", str(data), "--trajectories", "4", "--T", "1", "--no-progress"],
        *[
            [
                "train",
                "--data",
                str(data / f"p{i}.npz"),
                "--kind",
                "fno",
                "--out",
                str(models / f"fno_p{i}.pt"),
                "--epochs",
                "1",
                "--batch",
                "128",
                "--threads",
                "1",
                "--model-opt",
                "width=8",
                "--model-opt",
                "modes=4",
                "--model-opt",
                "layers=1",
                "--no-progress",
            ]
            for i in (1, 2)
        ],
    ]
    for argv in steps:
        proc = subprocess.run(
            [*CLI, *argv], capture_output=True, text=True, timeout=120, check=False
        )
        assert proc.returncode == 0, proc.stderr[-2000:]
    paths = [str(models / f"fno_p{i}.pt") for i in (1, 2)]
    study = Study(StudyConfig(T=1.0, options={"fno": {"model_paths": paths}}))
    other = make_cells(study.nominal, [(-0.4,), (-0.4,)])
    with pytest.raises(ConfigError, match="trained for delays"):
        study.predictor("fno", Delays(other[0].delays, 1e-3))
    study.cfg.options["fno"][ALLOW_OTHER_DELAYS] = True
    pred = study.predictor("fno", Delays(other[0].delays, 1e-3))
    assert pred.delays.steps == (150, 360)
    assert pred.phi == pytest.approx([0.15, 0.21])  # the windows follow the assumed delays
    [row] = study.generalisation("fno", other)
    assert row.plant_delays == pytest.approx((0.15, 0.36)) and row.trajectories == 1
    assert np.isfinite(row.reference_l2) and row.reference_l2 > 0
    assert row.l2_rel == pytest.approx(row.l2 / row.reference_l2)
