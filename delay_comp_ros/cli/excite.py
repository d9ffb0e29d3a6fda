"""``delay-comp excite``: an excitation experiment for ``identify``.

Drives the simulated robot open loop with steps and chirps per input, within the given bounds
(seeded), through its delays and an optional actuator model as the truth (``--robot-model`` or
``--actuators``), and writes the bag ``delay-comp identify`` reads: stamped commands on cmd_vel
and the odometry on odom. With ``--ros`` the same commands go to a robot's cmd_vel over ROS and
its odom is recorded (nodes/exciter.py). Bad input: one line, exit code 2, nothing written.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from delay_comp_ros.cli.plant import add_plant_arguments, options_from_args
from delay_comp_ros.cli.report import float_list
from delay_comp_ros.core.errors import ConfigError


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``excite``."""
    p = sub.add_parser(
        "excite",
        help="an open-loop excitation experiment (steps and chirps) recorded for identify",
        description="Drive the kinematic plant open loop with seeded steps and chirps per input "
        "within the given bounds, and write the bag that 'delay-comp identify' reads. The "
        "plant stands in for the robot: its delays and an actuator model (--robot-model or "
        "--actuators) are the truth to identify; or --plant husky: the physics robot behind "
        "the delays, whose drive is what identify finds. With --ros the same commands go to a "
        "robot's cmd_vel over ROS (a real robot, or simulator_node) and its odom is recorded.",
    )
    p.add_argument("--out", type=Path, required=True, help="bag folder to write (must not exist)")
    p.add_argument("--system", default="unicycle", help="plant (default unicycle)")
    p.add_argument("--T", type=float, default=30.0, help="duration, s (default 30)")
    p.add_argument("--dt", type=float, default=0.01, help="command and plant step, s (0.01)")
    p.add_argument("--seed", type=int, default=0, help="seed of the levels and holds (0)")
    p.add_argument(
        "--max-omega", type=float, default=1.0, help="unicycle: |omega| bound, rad/s (1)"
    )
    p.add_argument("--max-v", type=float, default=0.5, help="unicycle: |v| bound, m/s (0.5)")
    p.add_argument(
        "--max-alpha", type=float, default=None, help="unicycle: |d omega/dt| bound, rad/s^2 (off)"
    )
    p.add_argument(
        "--max-accel", type=float, default=None, help="unicycle: |dv/dt| bound, m/s^2 (off)"
    )
    p.add_argument("--max-input", type=float_list, default=None, help="|u_i| bounds, one per input")
    p.add_argument(
        "--max-input-rate", type=float_list, default=None, help="|du_i/dt| bounds, per input"
    )
    p.add_argument("--delays", type=float_list, default=None, help="plant dead times D_i, s")
    p.add_argument("--robot-model", type=Path, default=None, help="truth: a robot-model YAML")
    p.add_argument("--actuators", type=Path, default=None, help="truth: an actuator-model YAML")
    p.add_argument(
        "--offset",
        type=float_list,
        default=None,
        help="per input, the level the steps and chirps go around (default 0: both signs), "
        "e.g. '0,0.4' drives forward while omega is excited",
    )
    p.add_argument("--noise", type=float, default=0.0, help="plant disturbance amplitude (0)")
    p.add_argument("--odom-every", type=int, default=1, help="odometry every N steps (1)")
    p.add_argument(
        "--pose-only", action="store_true", help="leave the odometry's twist zero (pose only)"
    )
    p.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap", help="bag storage")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    ros = p.add_argument_group("over ROS (--ros)")
    ros.add_argument(
        "--ros",
        action="store_true",
        help="send the commands to a robot's cmd_vel over ROS every dt and record its odom "
        "(the robot is the truth: no --plant, --delays, --robot-model, --actuators, --noise)",
    )
    ros.add_argument(
        "--unstamped", action="store_true", help="cmd_vel as Twist (default TwistStamped)"
    )
    ros.add_argument(
        "--wait-s", type=float, default=10.0, help="s to wait for the robot (cmd_vel, odom)"
    )
    ros.add_argument(
        "--odom-timeout",
        type=float,
        default=0.5,
        help="s of silent odometry that stop the run with a zero command (0.5)",
    )
    ros.add_argument(
        "--tail-s", type=float, default=2.0, help="s of zero commands recorded at the end (2)"
    )
    ros.add_argument(
        "--use-sim-time", action="store_true", help="stamp and log on /clock (a simulator)"
    )
    add_plant_arguments(p)
    p.set_defaults(func=run_excite)


def _bounds(args: argparse.Namespace, m: int, unicycle: bool) -> tuple[Any, Any]:
    """Per input: the command bound and the rate bound (None: steps)."""
    if args.max_input is not None:
        amplitude = tuple(args.max_input)
    elif unicycle:
        amplitude = (args.max_omega, args.max_v)
    else:
        raise ConfigError(f"--max-input: missing; give {m} bounds for a system with {m} inputs")
    if args.max_input_rate is not None:
        rate: tuple[float | None, ...] = tuple(args.max_input_rate)
    else:
        rate = (args.max_alpha, args.max_accel) if unicycle else ()
    if len(amplitude) != m:
        raise ConfigError(f"--max-input: {len(amplitude)} bounds not accepted; give {m}")
    return amplitude, rate


def _offsets(args: argparse.Namespace, m: int) -> Any:
    """The per-input levels the excitation goes around (zeros by default)."""
    import numpy as np

    if args.offset is None:
        return np.zeros(m)
    if len(args.offset) != m or not all(math.isfinite(o) for o in args.offset):
        raise ConfigError(f"--offset: {args.offset!r} not accepted; give {m} finite levels")
    return np.asarray(args.offset, dtype=np.float64)


def _robot(args: argparse.Namespace, system: Any, delays: Any, actuators: Any) -> Any:
    """The physics plant of --plant (None: the kinematic plant)."""
    if args.plant == "kinematic":
        return None
    if actuators is not None:
        raise ConfigError(
            f"--plant: {args.plant!r} not accepted with an actuator model as the truth (the "
            "physics robot is the truth); give --delays only, or --plant kinematic"
        )
    from delay_comp_ros.physics.plants import make_plant

    options = options_from_args(args)
    return make_plant(
        args.plant, system, delays, (0.0, 0.0, 0.0), None, args.noise, args.seed, options
    )


def _truth(args: argparse.Namespace, m: int, dt: float) -> tuple[Any, Any, str]:
    """The plant's Delays and ActuatorModel (simulate's --robot-model or --delays and
    --actuators), and a description."""
    from delay_comp_ros.cli.simulate import robot_model_parts
    from delay_comp_ros.core.actuators import ActuatorModel
    from delay_comp_ros.core.delays import Delays
    from delay_comp_ros.core.registry import make_system

    delays, mapping, offset = robot_model_parts(args)
    if offset:
        raise ConfigError(
            f"--robot-model: icr_offset {offset!r} not accepted by excite; give a model "
            "without it (the kinematic plant here is a unicycle)"
        )
    actuators = ActuatorModel.from_dict(mapping, m) if mapping is not None else None
    if args.robot_model is not None:
        what = f"robot model {args.robot_model}"
    else:
        what = f"actuators {args.actuators}" if actuators is not None else "no actuator model"
    seconds = delays if delays is not None else make_system(args.system).default_delays
    return Delays(seconds, dt), actuators, what


def run_excite(args: argparse.Namespace) -> int:
    """Validate, drive, write the bag."""
    from delay_comp_ros.conventions import STATUS_TOPIC, prediction_topic
    from delay_comp_ros.core.excitation import Excitation, drive_open_loop
    from delay_comp_ros.core.registry import make_system
    from delay_comp_ros.recording.synthetic import write_simulation_bag
    from delay_comp_ros.recording.topics import bag_topic

    system = make_system(args.system)
    unicycle = tuple(system.input_names) == ("omega", "v")
    if args.out.exists():
        raise ConfigError(f"--out: {str(args.out)!r} exists, not accepted; give a new folder")
    if args.odom_every < 1:
        raise ConfigError(f"--odom-every: {args.odom_every!r} not accepted; give an integer >= 1")
    if not math.isfinite(args.noise) or args.noise < 0:
        raise ConfigError(f"--noise: {args.noise!r} not accepted; give an amplitude >= 0")
    amplitude, rate = _bounds(args, system.m, unicycle)
    plan = Excitation(amplitude, rate, T=args.T, dt=args.dt, seed=args.seed)
    if args.ros:
        return _over_ros(args, plan.commands() + _offsets(args, system.m), plan.dt)
    delays, actuators, truth = _truth(args, system.m, plan.dt)
    commands = plan.commands() + _offsets(args, system.m)
    robot = _robot(args, system, delays, actuators)
    if robot is not None:
        truth = f"plant {args.plant} ({args.model})"
    try:
        result = drive_open_loop(
            system, delays, commands, actuators, noise=args.noise, seed=args.seed, plant=robot
        )
    finally:
        if robot is not None:
            robot.close()
    skip = [bag_topic(STATUS_TOPIC)] + [bag_topic(prediction_topic(i)) for i in range(system.m)]
    write_simulation_bag(
        args.out,
        result,
        stamped_cmd=True,
        skip=skip,
        system=args.system,
        odom_every=args.odom_every,
        twist=not args.pose_only,
        storage=args.storage,
    )
    if not args.quiet:
        bounds = ", ".join(
            f"|{name}| <= {a:g}" + (f", rate <= {r:g}" if r is not None else "")
            for name, a, r in zip(system.input_names, plan.amplitude, plan.rate, strict=True)
        )
        print(
            f"excite: {args.out}: {plan.n_steps} steps of {plan.dt:g} s, steps and chirps "
            f"({bounds}), delays {list(delays.seconds)} s, {truth}"
        )
    return 0


#: options that set the simulated truth, refused with --ros: (attribute, flag, default)
_TRUTH_OPTIONS = (
    ("plant", "--plant", "kinematic"),
    ("delays", "--delays", None),
    ("robot_model", "--robot-model", None),
    ("actuators", "--actuators", None),
    ("noise", "--noise", 0.0),
    ("pose_only", "--pose-only", False),
    ("odom_every", "--odom-every", 1),
)


def _over_ros(args: argparse.Namespace, commands: Any, dt: float) -> int:
    """--ros: the commands to the robot's cmd_vel, its odom recorded (nodes/exciter.py)."""
    for attr, flag, default in _TRUTH_OPTIONS:
        if getattr(args, attr) != default:
            raise ConfigError(
                f"{flag}: not accepted with --ros (the robot over ROS is the truth); leave it out"
            )
    for name in ("wait_s", "odom_timeout", "tail_s"):
        value = getattr(args, name)
        if not math.isfinite(value) or value < 0 or (name != "tail_s" and value == 0):
            flag = "--" + name.replace("_", "-")
            raise ConfigError(f"{flag}: {value!r} not accepted; give seconds > 0")
    from delay_comp_ros.nodes.exciter import excite_over_ros

    outcome = excite_over_ros(
        commands,
        dt,
        args.out,
        stamped=not args.unstamped,
        wait_s=args.wait_s,
        odom_timeout=args.odom_timeout,
        tail_s=args.tail_s,
        storage=args.storage,
        args=["-p", "use_sim_time:=true"] if args.use_sim_time else [],
    )
    notes = "; ".join(outcome.notes)
    if outcome.state == "no_robot":
        print(f"excite: {notes}; nothing sent, nothing written (start the robot's driver)")
        return 1
    line = (
        f"excite: {args.out}: {outcome.steps_sent} of {len(commands)} steps sent over ROS "
        f"every {dt:g} s ({outcome.late} sent over dt/2 late), {outcome.commands} commands and "
        f"{outcome.odometry} odometry messages recorded"
    )
    if outcome.state != "done":
        print(f"{line}; {outcome.state}: {notes}; the bag keeps what was recorded")
        return 1
    if not args.quiet:
        print(line)
    return 0
