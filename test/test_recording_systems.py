"""Recordings follow the recorded system: m prediction topics, its state and input names."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from delay_comp_ros.core.registry import make_system
from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import SimResult, simulate
from delay_comp_ros.recording.messages import bag_topics
from delay_comp_ros.recording.report import write_report
from delay_comp_ros.recording.run import read_run
from delay_comp_ros.recording.run_figures import signal_names
from delay_comp_ros.recording.synthetic import write_simulation_bag


@pytest.fixture(scope="module")
def chain3() -> SimResult:
    return simulate(Scenario(system="chain3", T=0.5))


@pytest.fixture(scope="module")
def chain3_bag(chain3: SimResult, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_simulation_bag(tmp_path_factory.mktemp("bags") / "chain3", chain3, system="chain3")


def test_a_three_input_bag_has_prediction_3_and_reads_back(
    chain3: SimResult, chain3_bag: Path
) -> None:
    topics = bag_topics(chain3_bag)
    assert {"/prediction_1", "/prediction_2", "/prediction_3"} <= set(topics)
    assert "/prediction_4" not in topics
    run = read_run(chain3_bag)
    assert (run.n, run.m, run.system) == (3, 3, "chain3")
    assert len(run.predictions) == 3
    np.testing.assert_allclose(run.odom.values, chain3.x, atol=1e-15)
    np.testing.assert_array_equal(run.cmd.values, chain3.u)
    np.testing.assert_array_equal(run.applied.values, chain3.applied)
    assert run.status_labels == ["t", "compute_ms", "e_1", "e_2", "e_3", "fault_flags"]
    table = run.per_step()
    n = chain3.u.shape[0]
    assert table["P"].shape == (n + 1, 3, 3)
    np.testing.assert_allclose(table["P"][:n], chain3.P, atol=1e-12)
    other = read_run(chain3_bag, backend="mcap")
    np.testing.assert_array_equal(other.predictions[2].values, run.predictions[2].values)


def test_the_report_names_the_systems_states_and_inputs(
    chain3: SimResult, chain3_bag: Path, tmp_path: Path
) -> None:
    system = make_system("chain3")
    fig, files = write_report(read_run(chain3_bag), tmp_path / "report")
    saved = json.loads((tmp_path / "report" / "report.json").read_text())
    assert saved["system"] == "chain3"
    assert saved["state_names"] == list(system.state_names)
    assert saved["input_names"] == list(system.input_names)
    assert saved["delays_s"] == pytest.approx(list(chain3.delays.seconds))
    assert saved["l2"] == pytest.approx(chain3.summary()["l2"], abs=1e-12)
    assert len(saved["max_prediction_error"]) == 3
    assert "| state_names | [x1, x2, x3] |" in (tmp_path / "report" / "report.md").read_text()
    assert all(p.exists() for p in files)


def test_names_come_from_the_argument_then_the_bag_then_fall_back(tmp_path: Path) -> None:
    sim = simulate(Scenario(T=0.05))
    recorded = read_run(write_simulation_bag(tmp_path / "uni", sim, system="unicycle"))
    assert signal_names(recorded) == (("x", "y", "theta"), ("omega", "v"))
    unnamed = read_run(write_simulation_bag(tmp_path / "plain", sim))
    assert unnamed.system is None
    # a bag without a recorded system is read as the unicycle's, as bags recorded before were
    assert signal_names(unnamed) == (("x", "y", "theta"), ("omega", "v"))
    assert signal_names(unnamed, "unicycle") == (("x", "y", "theta"), ("omega", "v"))
    # a system whose shape is not the recording's is not taken
    assert signal_names(unnamed, "chain3") == (("x1", "x2", "x3"), ("u1", "u2"))
