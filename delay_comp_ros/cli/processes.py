"""The node processes of ``delay-comp run``: start, watch, stop, and clean up after them."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from delay_comp_ros.conventions import CMD_TOPIC, STATUS_TOPIC

#: what a summary file must satisfy to end a wait
Condition = Callable[[dict[str, Any]], bool]


class NodeProcess:
    """One node as a child process, its output in a file, its state in its summary file."""

    def __init__(
        self,
        exe: str,
        cmd: list[str],
        log_path: Path,
        env: dict[str, str],
        summary_path: Path | None = None,
    ) -> None:
        self.exe, self.log_path = exe, log_path
        self.summary_path = summary_path
        with log_path.open("wb") as log:
            self.proc = subprocess.Popen(
                cmd,
                stdout=log,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                env=env,
                start_new_session=True,
            )

    def output(self) -> str:
        return self.log_path.read_text(errors="replace") if self.log_path.exists() else ""

    def tail(self, n: int = 15) -> str:
        return "\n".join(f"  {self.exe}| {line}" for line in self.output().splitlines()[-n:])

    def summary(self) -> dict[str, Any] | None:
        """The node's summary file as a dict; None while it is missing or not a whole object."""
        return read_summary(self.summary_path) if self.summary_path is not None else None

    def wait_summary(self, done: Condition, timeout: float) -> dict[str, Any] | None:
        """Poll the summary file until ``done`` holds for it (that summary), the process exits
        (one last look) or the timeout passes (None)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            exited = self.proc.poll() is not None
            summary = self.summary()
            if summary is not None and done(summary):
                return summary
            if exited:
                return None
            time.sleep(0.01)
        return None

    def stop(self, timeout: float = 10.0) -> int:
        """SIGINT, then SIGTERM, then SIGKILL; the exit code."""
        for sig in (signal.SIGINT, signal.SIGTERM):
            if self.proc.poll() is not None:
                break
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                continue
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(5)
        return int(self.proc.returncode)


def read_summary(path: Path) -> dict[str, Any] | None:
    """A summary file's JSON object; None while it is missing, half written or not an object."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def in_state(*states: str) -> Condition:
    """The condition 'the summary's state is one of states'."""
    return lambda summary: summary.get("state") in states


def ros_env() -> dict[str, str]:
    """The environment for the nodes: defaults for what the caller has not set."""
    env = dict(os.environ)
    if not env.get("AMENT_PREFIX_PATH"):
        env["AMENT_PREFIX_PATH"] = sys.prefix
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("ROS_DOMAIN_ID", str(random.Random().randint(1, 100)))
    if not env.get("ROS_LOG_DIR"):
        env["ROS_LOG_DIR"] = tempfile.mkdtemp(prefix="delay_comp_ros_log_")
    env["PYTHONUNBUFFERED"] = "1"
    env.setdefault("RCUTILS_COLORIZED_OUTPUT", "0")
    return env


SHM_DIR = Path("/dev/shm")


def shm_files() -> set[str]:
    """Names of the Fast DDS shared-memory files in /dev/shm."""
    if not SHM_DIR.is_dir():
        return set()
    return {p.name for p in SHM_DIR.iterdir() if "fastrtps" in p.name}


def _open_shm_paths() -> set[str]:
    """Basenames of /dev/shm files any process here has open or mapped."""
    held: set[str] = set()
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            for fd in (proc / "fd").iterdir():
                target = os.readlink(fd)
                if target.startswith("/dev/shm/"):
                    held.add(target.rsplit("/", 1)[1])
            for line in (proc / "maps").read_text().splitlines():
                if "/dev/shm/" in line:
                    held.add(line.rsplit("/", 1)[1].removesuffix(" (deleted)"))
        except (OSError, PermissionError):
            continue
    return held


def cleanup_shm(before: set[str]) -> list[str]:
    """Remove Fast DDS shared-memory files created since ``before`` that nobody holds."""
    new = shm_files() - before
    if not new:
        return []
    held = _open_shm_paths()
    removed = []
    for name in sorted(new - held):
        try:
            (SHM_DIR / name).unlink()
            removed.append(name)
        except OSError:
            pass
    return removed


#: the predictor's topics the logger must have matched before step 0, or it misses the first steps
PREDICTOR_TOPICS = (CMD_TOPIC, STATUS_TOPIC)
#: s the run waits for the logger to match the predictor's topics (returns as soon as it has)
LOGGER_MATCH_TIMEOUT = 30.0


def _names(topic: str, names: Any) -> list[str]:
    """The names among ``names`` that are ``topic`` itself or it under a namespace."""
    return [str(n) for n in names if str(n).lstrip("/") == topic or str(n).endswith("/" + topic)]


def _publishers(summary: dict[str, Any], topic: str) -> int:
    """Publishers the logger's summary counts on a topic (any namespace); 0 if none or unknown."""
    matched = summary.get("matched")
    if not isinstance(matched, dict):
        return 0
    counts = [matched[n] for n in _names(topic, matched)]
    return max((int(c) for c in counts if isinstance(c, int | float)), default=0)


def wait_logger_matched(logger: NodeProcess, topics: tuple[str, ...], timeout: float) -> None:
    """Wait until the logger's summary counts a publisher on each of the topics it records."""
    recorded = (logger.summary() or {}).get("topics") or []
    wanted = [t for t in topics if not recorded or _names(t, recorded)]

    def all_matched(summary: dict[str, Any]) -> bool:
        return all(_publishers(summary, t) > 0 for t in wanted)

    last = logger.wait_summary(all_matched, timeout) or logger.summary() or {}
    for topic in wanted:
        if _publishers(last, topic) <= 0:
            print(
                f"delay-comp run: warning: the logger has not matched {topic} after "
                f"{timeout:g} s; the first steps may be missing from the bag",
                file=sys.stderr,
            )
