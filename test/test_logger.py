"""logger_node in real processes: counts read back two ways, signals, SIGKILL + recover, errors."""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from delay_comp_ros.recording.messages import iter_messages
from delay_comp_ros.recording.recover import recover_bag

pytestmark = [pytest.mark.ros, pytest.mark.timing]

# Publishes n1 messages on odom and predictor/status at `rate` Hz (message k carries k), prints
# "phase1", pauses, publishes n2 more, waits until all are acknowledged, prints "published N".
PUBLISHER = r"""
import sys, time
import rclpy
from rclpy.duration import Duration
from rclpy.qos import QoSProfile, ReliabilityPolicy
from nav_msgs.msg import Odometry
from std_msgs.msg import Float64MultiArray

n1, n2, rate, pause = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4])
rclpy.init()
node = rclpy.create_node('test_publisher')
qos = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
pubs = (node.create_publisher(Odometry, 'odom', qos),
        node.create_publisher(Float64MultiArray, 'predictor/status', qos))
deadline = time.monotonic() + 20.0
while any(p.get_subscription_count() < 1 for p in pubs):
    if time.monotonic() > deadline:
        sys.exit(3)
    time.sleep(0.02)
time.sleep(0.2)

def burst(start, count):
    t0 = time.monotonic()
    for k in range(start, start + count):
        odom = Odometry()
        odom.header.stamp.sec = k
        odom.pose.pose.position.x = float(k)
        pubs[0].publish(odom)
        pubs[1].publish(Float64MultiArray(data=[float(k)]))
        time.sleep(max(0.0, t0 + (k - start + 1) / rate - time.monotonic()))

burst(0, n1)
print('phase1', n1, flush=True)
time.sleep(pause)
burst(n1, n2)
for p in pubs:
    p.wait_for_all_acked(Duration(seconds=5))
print('published', n1 + n2, flush=True)
time.sleep(30.0)
"""

TOPICS = ("/odom", "/predictor/status")


@pytest.fixture
def publisher(tmp_path: Path, spawn):
    script = tmp_path / "publisher.py"
    script.write_text(PUBLISHER)

    def start(n1: int, n2: int = 0, rate: float = 500.0, pause: float = 0.0):
        return spawn(
            [sys.executable, str(script), str(n1), str(n2), str(rate), str(pause)], name="publisher"
        )

    return start


def _logger(spawn, node_cmd, out: Path, *extra: str, flush: float = 0.2, prefix=()):
    cmd = node_cmd(
        "logger_node",
        "--ros-args",
        "-p",
        f"output_dir:={out}",
        "-p",
        "bag_name:=run",
        "-p",
        f"flush_period:={flush}",
        "--log-level",
        "logger_node:=debug",
        *extra,
    )
    child = spawn([*prefix, *cmd], name="logger")
    return child


def _read_back(bag: Path, backend: str) -> dict[str, list[float]]:
    values: dict[str, list[float]] = {t: [] for t in TOPICS}
    for topic, _, msg in iter_messages(bag, TOPICS, backend):
        values[topic].append(msg.pose.pose.position.x if topic == "/odom" else msg.data[0])
    return values


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_finalises_bag_with_every_message(tmp_path, spawn, node_cmd, publisher, sig):
    n = 600
    logger = _logger(spawn, node_cmd, tmp_path / "bags")
    logger.wait_for(r"recording \d+ topics", 20)
    pub = publisher(n, rate=1000.0)
    pub.wait_for(rf"published {n}", 30)
    logger.proc.send_signal(sig)  # at once: what is still queued must be taken before closing
    assert logger.wait(15) == 0, logger.tail()
    bag = tmp_path / "bags" / "run"
    assert (bag / "metadata.yaml").is_file()
    for backend in ("rosbags", "mcap"):
        values = _read_back(bag, backend)
        for topic in TOPICS:
            assert values[topic] == [float(k) for k in range(n)], (backend, topic)
    meta = (bag / "metadata.yaml").read_text()
    assert re.search(rf"message_count: {2 * n}\b", meta)


def test_sigkill_keeps_what_was_flushed_and_recover_rebuilds_metadata(
    tmp_path, spawn, node_cmd, publisher, repo_root
):
    n1 = 300
    logger = _logger(spawn, node_cmd, tmp_path / "bags", flush=0.2)
    logger.wait_for(r"recording \d+ topics", 20)
    pub = publisher(n1, 3000, rate=500.0, pause=1.0)
    pub.wait_for("phase1", 30)
    # phase 1 is on disk: a flush of at least its 600 messages (beside load it may take longer
    # and include phase 2's first ones)
    logger.wait_for(r"flushed ([6-9]\d\d|\d{4,}) messages", 30)
    time.sleep(1.5)  # half a second into phase 2
    flushed = [int(v) for v in re.findall(r"flushed (\d+) messages", logger.output())]
    logger.proc.send_signal(signal.SIGKILL)
    logger.wait(5)
    bag = tmp_path / "bags" / "run"
    assert not (bag / "metadata.yaml").exists()
    res = subprocess.run(
        [sys.executable, "-m", "delay_comp_ros.cli", "bag", "recover", str(bag)],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=repo_root,
    )
    assert res.returncode == 0, res.stderr
    assert "metadata.yaml rebuilt" in res.stdout
    last_flush = max(flushed)
    print(f"last flush before SIGKILL: {last_flush} messages; recovered: {res.stdout.strip()}")
    for backend in ("rosbags", "mcap"):
        values = _read_back(bag, backend)
        total = sum(len(v) for v in values.values())
        assert total >= last_flush >= 2 * n1
        for topic in TOPICS:  # a gap-free prefix of what was published
            assert values[topic] == [float(k) for k in range(len(values[topic]))]
    assert recover_bag(bag).metadata_written is False  # a second run finds nothing to repair


def test_output_dir_that_cannot_be_created_is_a_clear_error(tmp_path, spawn, node_cmd):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    logger = _logger(spawn, node_cmd, blocker / "bags")
    assert logger.wait(20) == 2
    out = logger.output()
    assert "parameter 'output_dir'" in out and "Not a directory" in out, out


def test_failing_write_is_reported_and_ends_the_node(tmp_path, spawn, node_cmd, publisher):
    # RLIMIT_FSIZE makes the bag file hit a size limit: writes fail with EFBIG (Python ignores
    # SIGXFSZ), as they would on a full disk.
    limit = (
        "import os, resource, sys; resource.setrlimit(resource.RLIMIT_FSIZE, "
        "(200000, 200000)); os.execv(sys.argv[1], sys.argv[1:])"
    )
    logger = _logger(spawn, node_cmd, tmp_path / "bags", prefix=(sys.executable, "-c", limit))
    logger.wait_for(r"recording \d+ topics", 20)
    publisher(3000, rate=1000.0)
    assert logger.wait(30) == 1, logger.tail()
    out = logger.output()
    assert "write to bag" in out and "File too large" in out, out
    flushed = [int(v) for v in re.findall(r"flushed (\d+) messages", out)]
    res = recover_bag(tmp_path / "bags" / "run")  # what was flushed before the failure is kept
    assert res.rewritten and res.messages >= max(flushed, default=0)
    print(
        f"failing write reported; last flush {max(flushed, default=0)} messages, "
        f"recovered {res.messages}"
    )


@pytest.mark.parametrize(
    ("param", "named"),
    [
        ("flush_period:=100.0", "flush_period"),
        ("topics:=['odom:nav_msgs/msg/NoSuchType']", "parameter 'topics'"),
        ("reliability:=sometimes", "parameter 'reliability'"),
        ("min_free_mb:=1e7", "MB free, less than min_free_mb"),  # a full output_dir
    ],
)
def test_bad_parameter_is_refused_with_its_name(tmp_path, spawn, node_cmd, param, named):
    child = spawn(
        node_cmd("logger_node", "--ros-args", "-p", f"output_dir:={tmp_path / 'b'}", "-p", param),
        name="logger",
    )
    assert child.wait(20) == 2
    assert named in child.output() and "Traceback" not in child.output(), child.output()
    assert not (tmp_path / "b").exists() or not any((tmp_path / "b").iterdir())
