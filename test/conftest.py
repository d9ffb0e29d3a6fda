"""Shared pytest fixtures for tests that start real ROS 2 processes.

Fixtures (all function scoped unless noted):

* ``repo_root`` (session): the repository root, a ``Path``.
* ``ros_env``: a ``dict`` environment for a child rclpy process: the current environment plus
  ``AMENT_PREFIX_PATH`` (the venv prefix, where ``make venv`` put the ament index marker, unless
  already set), ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, a ``ROS_DOMAIN_ID`` of its own
  (1..100, distinct for each test of this run and between pytest-xdist workers, random
  base per run so that concurrent runs rarely meet; see ``next_domain_id``), ``ROS_LOG_DIR``
  under the test's ``tmp_path``, ``PYTHONUNBUFFERED=1``.
  Use ``ros_env["ROS_DOMAIN_ID"]`` to join the same domain from another process.
* ``spawn``: a factory ``spawn(cmd, *, name=None, env=None, cwd=None) -> Child`` that starts
  a child process with stdout and stderr merged into ``tmp_path/<name>.log`` (no pipes to fill),
  in a new session. Every child still alive at teardown is stopped (SIGINT, then SIGTERM, then
  SIGKILL of its process group, each after a bounded wait), and the Fast DDS shared-memory files
  (``/dev/shm/fastrtps_*``, ``/dev/shm/sem.fastrtps_*``) that appeared during the test and are
  held open by no process are removed.
* ``ros_probe``: an in-process rclpy node on the test's domain (its own Context), for
  publishing into and listening to the nodes under test: ``probe.node`` (an rclpy Node),
  ``probe.spin(seconds)``, ``probe.spin_until(predicate, timeout)`` (True if the predicate held),
  ``probe.collect(msg_type, topic)`` (a list that fills with received messages). Shut down at
  teardown.
* ``node_cmd``: ``node_cmd("predictor_node", "--ros-args", ...)`` builds the command line that
  runs a node of this package with the test interpreter (``python -m
  delay_comp_ros.nodes.<exe>``), so the tests do not depend on where console scripts landed.

``Child`` offers ``wait_for(pattern, timeout)`` (regex on the log, raises ``TimeoutError`` with
the log tail), ``wait(timeout)`` (exit code or ``TimeoutError``), ``stop(timeout)`` (SIGINT, then
escalation; returns the exit code), ``output()`` and ``alive``.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import random
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import pytest

from delay_comp_ros.cli.processes import cleanup_shm, shm_files

REPO_ROOT = Path(__file__).resolve().parents[1]
#: domains some tests name themselves (test_robot_side, test_robots, test_netns) and the one the
#: caller set (make test's): never handed out by next_domain_id
_RESERVED_DOMAINS = {31, 32, 40, int(os.environ.get("ROS_DOMAIN_ID") or 0)}
#: under pytest-xdist each worker draws from its own share (every n-th id), so that two workers
#: never meet in one domain; the base is common to the run (its testrunuid) or random per run
_WORKER = int(os.environ.get("PYTEST_XDIST_WORKER", "gw0").removeprefix("gw") or 0)
_WORKERS = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
_DOMAINS = [d for d in range(1, 101) if d not in _RESERVED_DOMAINS][_WORKER::_WORKERS]
_DOMAIN_BASE = random.Random(
    os.environ.get("PYTEST_XDIST_TESTRUNUID") or os.getpid() ^ time.time_ns()
).randrange(len(_DOMAINS))
_DOMAIN_COUNTER = itertools.count()


def next_domain_id() -> int:
    """A ROS_DOMAIN_ID in 1..100, distinct from this worker's previous ones (at least 45 of
    them) and from every other worker's; never a reserved one."""
    return _DOMAINS[(_DOMAIN_BASE + next(_DOMAIN_COUNTER)) % len(_DOMAINS)]


def ros_environment(log_dir: Path, domain_id: int | None = None) -> dict[str, str]:
    """The environment a child rclpy process needs (see the module docstring)."""
    env = dict(os.environ)
    env.setdefault("AMENT_PREFIX_PATH", str(Path(sys.prefix)))
    if not env["AMENT_PREFIX_PATH"]:
        env["AMENT_PREFIX_PATH"] = str(Path(sys.prefix))
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_DOMAIN_ID"] = str(next_domain_id() if domain_id is None else domain_id)
    log_dir.mkdir(parents=True, exist_ok=True)
    env["ROS_LOG_DIR"] = str(log_dir)
    env["PYTHONUNBUFFERED"] = "1"
    env["RCUTILS_COLORIZED_OUTPUT"] = "0"
    return env


class Child:
    """A child process whose merged output goes to a log file."""

    def __init__(self, name: str, proc: subprocess.Popen[bytes], log_path: Path) -> None:
        self.name = name
        self.proc = proc
        self.log_path = log_path

    @property
    def alive(self) -> bool:
        return self.proc.poll() is None

    def output(self) -> str:
        try:
            return self.log_path.read_text(errors="replace")
        except FileNotFoundError:
            return ""

    def tail(self, n: int = 40) -> str:
        return "\n".join(self.output().splitlines()[-n:])

    def wait_for(self, pattern: str, timeout: float) -> re.Match[str]:
        """Wait until the log matches ``pattern``; TimeoutError (with the log tail) otherwise."""
        regex = re.compile(pattern)
        deadline = time.monotonic() + timeout
        while True:
            match = regex.search(self.output())
            if match:
                return match
            if not self.alive:
                raise RuntimeError(
                    f"{self.name} exited (rc={self.proc.returncode}) before /{pattern}/:\n"
                    f"{self.tail()}"
                )
            if time.monotonic() > deadline:
                raise TimeoutError(f"{self.name}: no /{pattern}/ in {timeout} s:\n{self.tail()}")
            time.sleep(0.05)

    def wait(self, timeout: float) -> int:
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired as exc:
            raise TimeoutError(
                f"{self.name} still running after {timeout} s:\n{self.tail()}"
            ) from exc

    def stop(self, timeout: float = 10.0) -> int:
        """SIGINT, then SIGTERM, then SIGKILL of the process group; returns the exit code."""
        for sig in (signal.SIGINT, signal.SIGTERM):
            if not self.alive:
                break
            self.proc.send_signal(sig)
            try:
                return self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                continue
        if self.alive:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(5)
        return int(self.proc.returncode)


#: the longest test files (minutes on 2 cores), run first: under pytest-xdist --dist loadfile a
#: long file that starts last keeps one worker busy while the other has nothing left to do
SLOW_FIRST = (
    "test_reproduce.py",
    "test_walkthrough.py",
    "test_neural_pipeline.py",
    "test_mismatch.py",
    "test_replay_ros.py",
    "test_nodes_ros.py",
    "test_core_exactness.py",
    "test_report.py",
    "test_faults.py",
)


#: the files that make test-fast leaves out (marked slow here, in one place): each takes more
#: than a few seconds on 2 cores (make test --durations shows them)
SLOW_FILES = frozenset(
    {
        "test_cli_simulate.py", "test_device.py", "test_faults.py", "test_fit.py",
        "test_fuzz.py", "test_generic.py", "test_invariance.py", "test_logger.py",
        "test_mismatch.py", "test_netns.py", "test_neural_pipeline.py", "test_neural_shipped.py",
        "test_node_rate.py", "test_nodes_ros.py", "test_odom_backlog.py", "test_packaging.py",
        "test_physics_ros.py", "test_recording_systems.py", "test_reference_channels.py",
        "test_references_ros.py", "test_replay_ros.py", "test_report.py", "test_reproduce.py",
        "test_retarget.py", "test_robot_side.py", "test_robots.py", "test_run_summaries.py",
        "test_summary_files.py", "test_off_grid_ros.py", "test_robot_model_physics.py",
        "test_delay_estimate_ros.py", "test_drain_ros.py", "test_varying_sent.py",
        "test_identify_model.py", "test_nodes_faults.py", "test_varying_delays.py",
        "test_varying_first_effect.py", "test_learned.py", "test_learned_ros.py",
        "test_varying_delays_ros.py", "test_executors_ros.py", "test_fleet_ros.py",
        "test_supervisor.py", "test_timing_ros.py", "test_user_system.py", "test_walkthrough.py",
    }
)  # fmt: skip
#: the slow tests of the other files
SLOW_TESTS = frozenset(
    {
        "test_kernels_that_cannot_be_imported_by_name_still_compile",
        "test_cdr_parse_equals_deserialised",
        "test_comparison_rows_and_files",
        "test_ten_goals_reached_within_15_s_exact_paper_delays",
        "test_the_paper_scenario_is_not_disturbed",
    }
)
#: the files whose tests run networks in float32 (marked neural: make test-cpu runs them on
#: each CPU kernel set and thread count)
NEURAL_FILES = frozenset(
    {
        "test_device.py", "test_fit.py", "test_fno_fast.py", "test_generic.py",
        "test_invariance.py",
        "test_mismatch.py", "test_neural_models.py", "test_neural_pipeline.py",
        "test_neural_resampling.py", "test_neural_shipped.py", "test_reference_channels.py",
        "test_reproduce.py", "test_retarget.py", "test_supervisor.py", "test_train_schedule.py",
        "test_walkthrough.py", "test_learned.py",
    }
)  # fmt: skip


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Marks slow and neural (above); then the files of SLOW_FIRST first (in that order), then
    the others as collected."""
    for item in items:
        name = getattr(item, "originalname", None) or item.name
        if item.path.name in SLOW_FILES or name in SLOW_TESTS:
            item.add_marker(pytest.mark.slow)
        if item.path.name in NEURAL_FILES:
            item.add_marker(pytest.mark.neural)
    rank = {name: i for i, name in enumerate(SLOW_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return REPO_ROOT


@pytest.fixture
def ros_env(tmp_path: Path) -> dict[str, str]:
    return ros_environment(tmp_path / "ros_log")


@pytest.fixture
def node_cmd() -> Callable[..., list[str]]:
    def build(exe: str, *args: str) -> list[str]:
        return [sys.executable, "-m", f"delay_comp_ros.nodes.{exe}", *args]

    return build


class RosProbe:
    """An rclpy node in the test process (see ``ros_probe``)."""

    def __init__(self, env: dict[str, str]) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=int(env["ROS_DOMAIN_ID"]))
        self.node = rclpy.create_node(f"probe_{os.getpid()}", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.01, max(end - time.monotonic(), 0.0)))

    def spin_until(self, predicate: Callable[[], bool], timeout: float) -> bool:
        end = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > end:
                return False
            self.executor.spin_once(timeout_sec=0.01)
        return True

    def collect(self, msg_type: type, topic: str, depth: int = 1000) -> list:
        received: list = []
        self.node.create_subscription(msg_type, topic, received.append, depth)
        return received

    def close(self) -> None:
        import rclpy

        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.fixture
def ros_probe(ros_env: dict[str, str], monkeypatch: pytest.MonkeyPatch) -> Iterator[RosProbe]:
    for key in (
        "ROS_DOMAIN_ID",
        "ROS_AUTOMATIC_DISCOVERY_RANGE",
        "AMENT_PREFIX_PATH",
        "ROS_LOG_DIR",
    ):
        monkeypatch.setenv(key, ros_env[key])
    probe = RosProbe(ros_env)
    try:
        yield probe
    finally:
        probe.close()


@pytest.fixture
def spawn(tmp_path: Path, ros_env: dict[str, str]) -> Iterator[Callable[..., Child]]:
    shm_before = shm_files()
    children: list[Child] = []
    names = itertools.count()

    def start(
        cmd: Sequence[str],
        *,
        name: str | None = None,
        env: dict[str, str] | None = None,
        cwd: Path | str | None = None,
    ) -> Child:
        label = name or f"{Path(cmd[0]).name}-{next(names)}"
        log_path = tmp_path / f"{label}.log"
        with log_path.open("wb") as log:
            proc = subprocess.Popen(
                list(cmd),
                stdout=log,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                env=ros_env if env is None else env,
                cwd=str(cwd or REPO_ROOT),
                start_new_session=True,
            )
        child = Child(label, proc, log_path)
        children.append(child)
        return child

    yield start
    for child in reversed(children):
        child.stop(timeout=5.0)
    cleanup_shm(shm_before)


def assert_bag_commands_equal(summary: dict, commands: object, tol: float = 1e-9) -> None:
    """The cmd_vel a `delay-comp run --json` summary's bag holds equal ``commands`` (N, 2), the
    offline loop's, within tol; the last step's command may miss the bag."""
    import numpy as np

    from delay_comp_ros.recording.messages import read_bag_topics

    u_ref = np.asarray(commands)
    n = u_ref.shape[0]
    data = read_bag_topics(Path(summary["bag"]), ["cmd_vel"])
    u = np.array([[m.angular.z, m.linear.x] for m in data["cmd_vel"]])[: n - 1]
    assert len(u) >= n - 2
    assert np.abs(u - u_ref[: len(u)]).max() <= tol


@contextlib.contextmanager
def rclpy_in_process(log_dir: Path, args: list[str]) -> Iterator[None]:
    """rclpy initialised in this process with ``args`` (a node's --ros-args), logging into
    log_dir and discovering on localhost only, on a domain of its own; the environment restored
    after it is shut down."""
    import rclpy

    saved = {k: os.environ.get(k) for k in ("ROS_LOG_DIR", "ROS_AUTOMATIC_DISCOVERY_RANGE")}
    os.environ["ROS_LOG_DIR"] = str(log_dir)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ.setdefault("AMENT_PREFIX_PATH", str(Path(sys.prefix)))
    rclpy.init(args=args, domain_id=next_domain_id())
    try:
        yield
    finally:
        rclpy.try_shutdown()
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
