"""The robot-side drive: SpeedLimiter semantics, the kinematic plant's limits, the physics drive."""

from __future__ import annotations

import numpy as np
import pytest

from delay_comp_ros.core.delays import Delays
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.limiter import DriveLimits, SpeedLimiter
from delay_comp_ros.core.loop import DelayedPlant
from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import simulate
from delay_comp_ros.core.systems import Chain3, Unicycle
from delay_comp_ros.physics.diff_drive import DRIVE_PRESETS, DriveSettings, drive_settings
from delay_comp_ros.physics.plant import PhysicsOptions, PhysicsPlant
from delay_comp_ros.physics.plants import plant_factory

DT = 0.01


# -- SpeedLimiter -----------------------------------------------------------------------------
def test_velocity_clamp() -> None:
    axis = SpeedLimiter(max_velocity=1.0)
    assert axis.has_velocity_limits and not axis.has_acceleration_limits
    assert axis.min_velocity == -1.0
    assert axis.limit(1.5, 0.0, DT) == 1.0
    assert axis.limit(-3.0, 0.0, DT) == -1.0
    assert axis.limit(0.25, 0.0, DT) == 0.25
    assert SpeedLimiter(max_velocity=1.0, min_velocity=0.0).limit(-0.5, 0.0, DT) == 0.0


def test_acceleration_clamp_against_the_previous_command() -> None:
    axis = SpeedLimiter(max_acceleration=2.0)  # 0.02 per 10 ms step
    assert axis.has_acceleration_limits and not axis.has_velocity_limits
    assert axis.limit(1.0, 0.5, DT) == pytest.approx(0.52, abs=1e-15)
    assert axis.limit(0.51, 0.5, DT) == 0.51
    assert axis.limit(0.0, 0.5, DT) == pytest.approx(0.48, abs=1e-15)  # min = -max by default


def test_deceleration_limit_and_the_order_acceleration_then_velocity() -> None:
    axis = SpeedLimiter(max_velocity=1.0, max_acceleration=1.0, min_acceleration=-4.0)
    assert axis.limit(0.0, 0.5, DT) == pytest.approx(0.46, abs=1e-15)  # braking at 4 m/s^2
    assert axis.limit(2.0, 0.5, DT) == pytest.approx(0.51, abs=1e-15)  # speeding up at 1
    assert axis.limit(2.0, 1.0, DT) == 1.0  # then held to the velocity bound


def test_no_limits_is_the_identity() -> None:
    u = np.array([-21.3, 0.7])
    out = DriveLimits().limit(u, np.zeros(2), DT)
    assert not DriveLimits().active
    assert np.array_equal(out, u)
    assert SpeedLimiter().limit(5.0, -5.0, DT) == 5.0


@pytest.mark.parametrize(
    "kwargs",
    [
        {"max_velocity": 0.0},
        {"max_velocity": -1.0},
        {"max_acceleration": 0.0},
        {"max_acceleration": 1.0, "min_acceleration": 0.5},
        {"max_velocity": 1.0, "min_velocity": 2.0},
        {"min_velocity": -1.0},
        {"max_velocity": float("nan")},
    ],
)
def test_bad_limits_give_one_line(kwargs: dict[str, float]) -> None:
    with pytest.raises(ConfigError, match=r"not accepted; give") as err:
        SpeedLimiter(**kwargs)
    assert "\n" not in str(err.value)


# -- the kinematic plant with limits ----------------------------------------------------------
LIMITS = DriveLimits(SpeedLimiter(1.0, 2.0), SpeedLimiter(0.5, 1.0, name="linear"))


def test_kinematic_plant_applies_limited_commands_on_every_step() -> None:
    delays = Delays((0.05, 0.1), DT)
    plant = DelayedPlant(Unicycle(), delays, (1.0, 1.0, 1.0), limits=LIMITS)
    rng = np.random.default_rng(3)
    previous = np.zeros(2)
    for _ in range(300):
        plant.step(rng.uniform(-5.0, 5.0, 2))
        w, v = plant.applied
        assert abs(w) <= 1.0 and abs(v) <= 0.5
        assert abs(w - previous[0]) <= 2.0 * DT + 1e-12
        assert abs(v - previous[1]) <= 1.0 * DT + 1e-12
        previous = plant.applied
    assert np.array_equal(plant.twist, plant.applied)


def test_kinematic_plant_without_limits_is_bit_identical() -> None:
    delays = Delays((0.25, 0.6), DT)
    plain = DelayedPlant(Unicycle(), delays, (1.0, 1.0, 1.0), noise=0.1, seed=4)
    off = DelayedPlant(Unicycle(), delays, (1.0, 1.0, 1.0), noise=0.1, seed=4, limits=DriveLimits())
    rng = np.random.default_rng(5)
    for _ in range(200):
        u = rng.uniform(-5.0, 5.0, 2)
        assert np.array_equal(plain.step(u), off.step(u))
    scenario = Scenario(dt=DT, T=2.0)
    base = simulate(scenario)
    none_drive = simulate(scenario, plant_factory=plant_factory("kinematic", PhysicsOptions()))
    assert np.array_equal(base.x, none_drive.x)
    husky = simulate(
        scenario, plant_factory=plant_factory("kinematic", PhysicsOptions(drive="husky"))
    )
    assert np.abs(husky.applied).max() <= 1.0 + 1e-12


def test_kinematic_plant_limits_need_a_unicycle() -> None:
    delays = Delays((0.05, 0.1, 0.1), DT)
    DelayedPlant(Chain3(), delays, (1.0, 1.0, 1.0), limits=DriveLimits())  # no limit: any system
    with pytest.raises(ConfigError, match=r"^limits: .* not accepted for .*; give no limits$"):
        DelayedPlant(Chain3(), delays, (1.0, 1.0, 1.0), limits=LIMITS)


# -- the physics Husky's drive ----------------------------------------------------------------
def husky(drive: str = "husky", **kw: float) -> PhysicsPlant:
    options = PhysicsOptions(physics_dt=DT, drive=drive, **kw)  # type: ignore[arg-type]
    return PhysicsPlant(Delays((0.05, 0.05), DT), (0.0, 0.0, 0.0), options=options)


def steady_turn(plant: PhysicsPlant, steps: int = 300) -> float:
    """Measured over commanded yaw rate in the last second of a steady turn."""
    u = np.array([0.5, 0.3])
    yaw = []
    for _ in range(steps):
        plant.step(u)
        yaw.append(plant.truth[2])
    return float((yaw[-1] - yaw[-101]) / 1.0 / u[0])


def test_odometry_twist_is_the_forward_kinematics_of_the_wheel_rates() -> None:
    plant = husky()
    assert plant.drive.track_width == pytest.approx(1.875 * 0.5708, abs=1e-3)
    for k in range(150):
        plant.step(np.array([0.4 * np.sin(0.05 * k), 0.3]))
        left, right = plant.wheel_rates()
        assert np.array_equal(plant.twist, np.array(plant.drive.body_rates(left, right)))
    assert not np.array_equal(plant.twist, plant.applied)  # measured, not the command


def test_the_multiplier_makes_the_yaw_rate_follow_the_command() -> None:
    plain = steady_turn(husky("none"))
    calibrated = steady_turn(husky("husky"))
    assert plain < 0.4  # the skid-steer base turns at about a quarter of what its track says
    assert calibrated > 0.8
    assert abs(1.0 - calibrated) < 0.3 * abs(1.0 - plain)


def test_cmd_vel_timeout_stops_the_robot_when_commands_stop() -> None:
    plant = husky()
    u = np.array([0.3, 0.5])
    for _ in range(100):
        plant.step(u)
    assert plant.twist[1] > 0.4
    stopped_at = None
    for k in range(150):  # the last command held, none new: 0.05 s queue + 0.25 s timeout
        plant.step(u, fresh=False)
        if stopped_at is None and plant.applied[1] == 0.0:
            stopped_at = k
    assert stopped_at is not None and 30 <= stopped_at <= 90  # then braked at 1 m/s^2
    assert abs(plant.twist[1]) < 0.02 and abs(plant.twist[0]) < 0.02
    plant.step(u)  # a new command drives again once it is through the queue
    for _ in range(10):
        plant.step(u)
    assert plant.applied[1] > 0.0


def test_drive_none_keeps_the_plant_as_it_was() -> None:
    assert not DRIVE_PRESETS["none"].active and DRIVE_PRESETS["husky"].active
    plant = husky("none")
    for _ in range(20):
        plant.step(np.array([0.5, 0.3]))
    assert np.array_equal(plant.twist, plant.applied)
    assert plant.drive.track_width == pytest.approx(0.5708, abs=1e-3)


def test_overrides_replace_the_presets_values() -> None:
    s = drive_settings("husky", max_angular_velocity=2.0, cmd_vel_timeout=0.0)
    assert s.max_angular_velocity == 2.0 and s.cmd_vel_timeout == 0.25
    assert s.limits.angular is not None and s.limits.angular.min_velocity == -2.0
    custom = PhysicsOptions(drive="none", wheel_separation_multiplier=1.5).drive_settings()
    assert custom.wheel_separation_multiplier == 1.5 and not custom.limits.active


@pytest.mark.parametrize(
    ("make", "name"),
    [
        (lambda: DriveSettings(wheel_separation_multiplier=0.0), "wheel_separation_multiplier"),
        (lambda: DriveSettings(wheel_radius_multiplier=-1.0), "wheel_radius_multiplier"),
        (lambda: DriveSettings(max_linear_velocity=0.0), "max_linear_velocity"),
        (lambda: DriveSettings(cmd_vel_timeout=-0.1), "cmd_vel_timeout"),
        (lambda: PhysicsOptions(wheel_separation_multiplier=-1.0), "wheel_separation_multiplier"),
        (lambda: PhysicsOptions(max_angular_acceleration=-2.0), "max_angular_acceleration"),
        (lambda: PhysicsOptions(drive="tank"), "drive"),
        (lambda: drive_settings("tank"), "drive"),
    ],
)
def test_bad_drive_input_gives_one_line(make: object, name: str) -> None:
    with pytest.raises(ConfigError, match=rf"^{name}: .* not accepted; give") as err:
        make()  # type: ignore[operator]
    assert "\n" not in str(err.value)
