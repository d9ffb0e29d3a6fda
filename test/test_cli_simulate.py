"""``delay-comp simulate`` end to end, in a subprocess, as a user runs it."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

CLI = [sys.executable, "-m", "delay_comp_ros.cli"]


def run_cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*CLI, *args], capture_output=True, text=True, timeout=timeout, check=False
    )


def test_simulate_writes_csv_json_and_plot(tmp_path):
    out = run_cli(
        "simulate",
        "--T",
        "1.0",
        "--csv",
        str(tmp_path / "run.csv"),
        "--json",
        str(tmp_path / "run.json"),
        "--plot",
        str(tmp_path / "run.png"),
    )
    assert out.returncode == 0, out.stderr
    assert "trajectory L2" in out.stdout
    summary = json.loads((tmp_path / "run.json").read_text())
    assert max(summary["max_prediction_error"]) <= 1e-12
    assert summary["l2_published_convention"] > summary["l2"] > 0
    table = np.genfromtxt(tmp_path / "run.csv", delimiter=",", names=True)
    assert table.shape == (1000,)
    assert table.dtype.names[:4] == ("t", "x", "y", "theta")
    assert "omega_applied" in table.dtype.names and "P2_theta" in table.dtype.names
    assert np.all(table["omega_applied"][:250] == 0.0) and table["omega_applied"][250] != 0.0
    png = (tmp_path / "run.png").read_bytes()
    assert png.startswith(b"\x89PNG") and len(png) > 10_000


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--delays", "0.6,0.25"], "delays"),
        (["--dt", "-1"], "dt"),
        (["--dt", "0"], "dt"),
        (["--system", "boat"], "system"),
        (["--predictor", "magic"], "predictor"),
        (["--x0", "1,1"], "x0"),
        (["--delays", "0.25"], "delays"),
    ],
)
def test_bad_configuration_is_one_line_exit_2(args, needle):
    out = run_cli("simulate", "--T", "0.1", *args)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in out.stderr


def test_every_subcommand_has_help():
    out = run_cli("--help")
    assert out.returncode == 0
    assert "simulate" in out.stdout
    assert run_cli("simulate", "--help").returncode == 0
