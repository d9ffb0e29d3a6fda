"""The physics plant (PyBullet Husky) offline: drive, closed loop, determinism, bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from delay_comp_ros.cli import main
from delay_comp_ros.core.actuators import ActuatorModel
from delay_comp_ros.core.delays import Delays
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.registry import make_system
from delay_comp_ros.core.robot_model import RobotModel
from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import build, simulate
from delay_comp_ros.physics.drive import DiffDrive, integrate_odometry
from delay_comp_ros.physics.plant import PhysicsOptions, PhysicsPlant
from delay_comp_ros.physics.plants import make_plant, plant_factory
from delay_comp_ros.studies import physics, physics_report

DT = 0.01
FAST = PhysicsOptions(physics_dt=DT)  # the engine is stable at a 10 ms step on this scenario


def husky_loop(T: float, options: PhysicsOptions = FAST, **kw: object) -> object:
    return simulate(Scenario(dt=DT, T=T, **kw), plant_factory=plant_factory("husky", options))  # type: ignore[arg-type]


def test_drive_kinematics_round_trip() -> None:
    drive = DiffDrive(0.5, 0.2)
    left, right = drive.wheel_speeds(1.0, 0.5)
    assert (left, right) == pytest.approx((1.25, 3.75))
    assert drive.body_rates(left, right) == pytest.approx((1.0, 0.5))
    arc = integrate_odometry(np.zeros(3), 1.0, 1.0, np.pi)  # half a unit circle
    assert arc == pytest.approx([0.0, 2.0, np.pi], abs=1e-12)


def test_the_model_gives_track_width_and_wheel_radius() -> None:
    plant = PhysicsPlant(Delays((0.25, 0.6), DT), (0.0, 0.0, 0.0), options=FAST)
    assert plant.drive == DiffDrive(pytest.approx(0.5708), pytest.approx(0.17775))  # type: ignore[arg-type]
    assert len(plant.left) == len(plant.right) == 2
    plant.close()


def test_straight_drive_follows_the_command_and_torque_limits_it() -> None:
    plant = PhysicsPlant(Delays((0.25, 0.6), DT), (0.0, 0.0, 0.5), options=FAST)
    for _ in range(100):
        plant.advance(np.array([0.0, 0.5]))
    start = plant.x.copy()
    for _ in range(100):
        plant.advance(np.array([0.0, 0.5]))
    moved = plant.x[:2] - start[:2]
    assert np.linalg.norm(moved) == pytest.approx(0.5, rel=0.05)  # 1 s at 0.5 m/s
    assert np.arctan2(moved[1], moved[0]) == pytest.approx(0.5, abs=0.02)
    weak_motors = PhysicsOptions("husky", max_wheel_torque=0.2, physics_dt=DT)
    weak = PhysicsPlant(Delays((0.25, 0.6), DT), (0.0, 0.0, 0.5), options=weak_motors)
    for _ in range(100):
        weak.advance(np.array([0.0, 0.5]))
    assert np.linalg.norm(weak.x[:2]) < 0.1  # 4 x 0.2 N m: about 0.1 m/s^2 for 50 kg


def test_the_delays_are_the_queue_s() -> None:
    plant = PhysicsPlant(Delays((0.05, 0.1), DT), (0.0, 0.0, 0.0), options=FAST)
    applied = []
    for k in range(15):
        plant.step(np.array([float(k), -float(k)]))
        applied.append(plant.applied.copy())
    assert applied[4].tolist() == [0.0, 0.0] and applied[5].tolist() == [0.0, 0.0]
    assert applied[6][0] == 1.0 and applied[9][1] == 0.0 and applied[11][1] == -1.0


def test_closed_loop_on_the_physics_plant_converges() -> None:
    result = husky_loop(4.0)
    norms = np.linalg.norm(result.x, axis=1)  # type: ignore[attr-defined]
    assert norms[-1] < 0.25 * norms[0], norms[-1]
    assert norms[-100:].max() < 0.35 * norms[0]
    errors = result.prediction_errors()  # type: ignore[attr-defined]
    # the model error is visible: the exact predictor is no longer exact on this plant
    assert all(1e-3 < e.max() < 1.0 for e in errors)


def test_deterministic_for_a_seed() -> None:
    a = husky_loop(1.0, noise=0.2, seed=3)
    b = husky_loop(1.0, noise=0.2, seed=3)
    c = husky_loop(1.0, noise=0.2, seed=4)
    assert np.array_equal(a.x, b.x)  # type: ignore[attr-defined]
    assert np.abs(a.x - c.x).max() > 1e-6  # type: ignore[attr-defined]


def test_wheel_odometry_drifts_from_the_truth() -> None:
    delays = Delays((0.25, 0.6), DT)
    opts = PhysicsOptions(odometry="wheels", wheel_noise=0.5, physics_dt=DT)
    plant = PhysicsPlant(delays, (0.0, 0.0, 0.0), options=opts, seed=1)
    for _ in range(150):
        plant.advance(np.array([1.0, 0.4]))
    drift = np.abs(plant.x - plant.truth)
    assert drift[2] > 0.1  # skid steering: the wheels overstate the turn
    assert plant.x[2] > plant.truth[2]


def test_kinematic_factory_is_the_core_plant() -> None:
    system = make_system("unicycle")
    plant = make_plant("kinematic", system, Delays((0.25, 0.6), DT), (1.0, 1.0, 1.0))
    assert type(plant).__name__ == "DelayedPlant"
    with pytest.raises(ConfigError, match="plant"):
        make_plant("husky", make_system("chain3"), Delays((0.1, 0.2, 0.3), DT), (0, 0, 0))


def test_comparison_rows_and_files(tmp_path: Path) -> None:
    sc = Scenario(dt=DT, T=1.0)
    loops = physics.comparison(sc, ("exact", "none"), ("kinematic", "husky"), FAST)
    rows = {(lp.row.plant, lp.row.predictor): lp.row for lp in loops}
    assert set(rows) == {
        (p, n) for p in ("kinematic", "husky") for n in ("exact", "none", "delay_free")
    }
    assert max(rows["kinematic", "exact"].max_error) < 1e-12
    assert min(rows["husky", "exact"].max_error) > 1e-3
    assert rows["husky", "delay_free"].max_error == []
    files = physics_report.write_results(tmp_path, loops, None, [], {"command": "x"}, 0.5)
    assert all(f.stat().st_size > 0 for f in files) and len(files) == 4
    assert "| husky | exact |" in (tmp_path / "table.md").read_text()


def test_the_models_own_errors_on_the_run_a_robot_model_drove() -> None:
    """A model with the wrong dead times drives the kinematic plant: on that run its own error
    is large and the unit-gain unicycle's (the plant itself) is round-off; on a run that the
    plant's own model drove, its own error is its realised error, round-off too."""
    sc = Scenario(dt=DT, T=4.0, x0=(0.0, 0.0, 0.0), reference="figure8")
    model = RobotModel("unicycle", (0.2442, 0.5914), ActuatorModel.identity(2))
    loop = physics.closed_loop(sc, "kinematic", None, None, model)
    ours, unit = loop.row.same_run["robot model"], loop.row.same_run[physics.UNIT_GAIN]
    assert min(ours["max_error"]) > 1e-3 and max(unit["max_error"]) < 1e-12
    assert min(loop.row.max_error) > 1e-3  # the realised ones, with its own future commands
    lag = RobotModel("unicycle", (0.25, 0.6), ActuatorModel.from_entries([{"tau": 0.05}] * 2, 2))
    result, _ = physics.loop_result(sc, "kinematic")
    system, _, delays, _ = build(sc)
    for actuators, largest in ((None, 1e-12), (lag.actuators, 1e-3)):
        errors = physics.model_errors(result, system, delays, actuators)
        assert [t.size for t, _ in errors] == [result.u.shape[0] + 1 - d for d in delays.steps]
        assert (max(e.max() for _, e in errors) < largest) == (actuators is None)
    plain = physics.closed_loop(sc, "kinematic")  # no robot model: no comparison
    assert plain.row.same_run == {}
    table = physics_report.table_markdown([loop.row, plain.row])
    assert "model's max e_2 on the run: robot / unit-gain" in table and "(" in table


def test_supervisor_bound_from_the_model_error_does_not_hand_over() -> None:
    sc = Scenario(dt=DT, T=1.5)
    exact = physics.closed_loop(sc, "husky", FAST)
    floor = physics.model_error_floor(exact, 100)
    strict = physics.supervised_run(sc, "husky", 0.05, FAST, primary="equalized")
    loose = physics.supervised_run(sc, "husky", 1.5 * floor, FAST, primary="equalized")
    assert strict["switches_to_fallback"] >= 1
    assert loose["switches_to_fallback"] == 0 and not loose["on_fallback_at_end"]


@pytest.mark.parametrize(
    ("args", "name"),
    [
        (["--model", "/nonexistent/robot.urdf"], "model"),
        (["--model", "BROKEN"], "model"),
        (["--model", "NOTROBOT"], "model"),
        (["--max-wheel-torque", "0"], "max_wheel_torque"),
        (["--wheel-radius", "-0.1"], "wheel_radius"),
        (["--track-width", "50"], "track_width"),
        (["--physics-dt", "0.003"], "physics_dt"),
        (["--odometry", "gps"], "odometry"),
        (["--contact", "ode"], "contact"),
        (["--contact", "isotropic", "--slip-velocity", "0"], "slip_velocity"),
        (["--plant", "gazebo"], "plant"),
    ],
)
def test_bad_input_is_one_line_and_exit_code_2(
    args: list[str], name: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    broken, other = tmp_path / "broken.urdf", tmp_path / "other.urdf"
    broken.write_text("<robot name='r'><link name='a'>")
    other.write_text("<sdf version='1.6'/>")
    args = [{"BROKEN": str(broken), "NOTROBOT": str(other)}.get(a, a) for a in args]
    plant = [] if "--plant" in args else ["--plant", "husky"]
    rc = main(["simulate", *plant, *args, "--T", "0.05", "--dt", "0.01", "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and f"error: {name}: " in err[0], err


def test_goal_regulation_rows_carry_the_goal_s_figures() -> None:
    sc = Scenario(dt=DT, T=0.5, goal=(0.5, 0.5, 0.0))
    loops = physics.comparison(sc, ("exact",), ("husky",), FAST)
    assert [lp.row.predictor for lp in loops] == ["exact", "delay_free"]
    assert all(lp.row.tracking["final_position_error"] > 0.0 for lp in loops)
    assert "final_position_error" in physics_report.table_markdown([lp.row for lp in loops])


def test_speed_figures() -> None:
    speed = physics.plant_speed(1e-3, 0.05)
    assert speed["simulated_s"] == 0.05
    assert speed["plant_sim_s_per_cpu_s"] > 0.0 and speed["closed_loop_sim_s_per_wall_s"] > 0.0
