"""Test-session setup shared by every test in the repository.

DDS isolation: each test process (the session, or each pytest-xdist worker) leases
:data:`DOMAINS_PER_WORKER` consecutive ``ROS_DOMAIN_ID`` values that no other test
process on the machine holds, and keeps discovery on localhost, before anything
imports rclpy, so two test runs on one machine never see each other's topics.
Child processes inherit both. A lease is an ``flock`` on one file per domain,
which the kernel drops when the process ends, so a killed run leaves nothing held.
"""

from __future__ import annotations

import fcntl
import os
import random
import signal
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Callable, Iterator

import pytest

from eye_bringup.graph import resolve_executable

#: Domains each test process may use: its own and the next (eye-demo runs Nori's graph there).
DOMAINS_PER_WORKER = 2
#: The domains tests lease from; manual graph runs stay above them.
TEST_DOMAINS = range(1, 101)
#: Where the per-domain lock files live (shared by every checkout on the machine).
DOMAIN_LOCK_DIR = Path(tempfile.gettempdir()) / "eye-ros-test-domains"

_domain_leases: list[int] = []  # the open lock files' descriptors, held until the process exits


def _lease(domain: int) -> int | None:
    """An open descriptor holding ``domain``'s lock, or None if another process holds it."""
    fd = os.open(DOMAIN_LOCK_DIR / f"{domain}.lock", os.O_CREAT | os.O_RDWR, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        return None
    return fd


def _lease_domains() -> int:
    """Lease :data:`DOMAINS_PER_WORKER` consecutive free domains, tried in random order; the first."""
    DOMAIN_LOCK_DIR.mkdir(exist_ok=True)
    firsts = list(TEST_DOMAINS)[: len(TEST_DOMAINS) - DOMAINS_PER_WORKER + 1]
    random.SystemRandom().shuffle(firsts)
    for first in firsts:
        fds = [_lease(first + k) for k in range(DOMAINS_PER_WORKER)]
        if None not in fds:
            _domain_leases.extend(fds)
            return first
        for fd in fds:
            if fd is not None:
                os.close(fd)
    raise RuntimeError(f"every ROS domain in {TEST_DOMAINS} is held by another test process ({DOMAIN_LOCK_DIR})")


os.environ["ROS_DOMAIN_ID"] = str(_lease_domains())
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("RCUTILS_LOGGING_BUFFERED_STREAM", "0")
os.environ["PYTHONUNBUFFERED"] = "1"


class RunningNode:
    """A node executable running as a subprocess, with its combined output in a log file."""

    def __init__(self, command: list[str], log_path: Path, env: dict[str, str]):
        self.log_path = log_path
        self._log = open(log_path, "w+b")
        self.process = subprocess.Popen(command, stdout=self._log, stderr=subprocess.STDOUT, env=env)

    def output(self) -> str:
        """Everything the process has written so far (also after :meth:`stop`)."""
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_bytes().decode(errors="replace")

    def stop(self, sig: int = signal.SIGINT, timeout: float = 10.0) -> int:
        """Send ``sig`` (SIGINT by default, like Ctrl-C), wait, kill if need be; return the exit code."""
        if self.process.poll() is None:
            self.process.send_signal(sig)
        try:
            self.process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        self._log.close()
        return self.process.returncode


@pytest.fixture
def ros_run(tmp_path: Path) -> Iterator[Callable[..., "RunningNode"]]:
    """Start node executables as subprocesses, like ``ros2 run package executable args...``.

    The executable is resolved as ``ros2 run`` does (:func:`eye_bringup.graph.resolve_executable`).

    Each process writes stdout and stderr to a log file under ``tmp_path``; at
    teardown the fixture interrupts (SIGINT) every process still running and
    kills any that has not exited within 10 s.
    """
    nodes: list[RunningNode] = []

    def start(package: str, executable: str, *args: str, env: dict[str, str] | None = None) -> RunningNode:
        node = RunningNode([str(resolve_executable(package, executable)), *args],
                           tmp_path / f"{executable}-{len(nodes)}.log", {**os.environ, **(env or {})})
        nodes.append(node)
        return node

    yield start
    for node in nodes:
        if node.process.poll() is None:
            node.process.send_signal(signal.SIGINT)
    for node in nodes:
        node.stop()


def wait_until(condition: Callable[[], object], timeout: float, what: str, period: float = 0.05) -> None:
    """Poll until ``condition()`` is true (generous timeouts for a loaded machine); fail naming ``what``."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            pytest.fail(f"timed out after {timeout} s waiting for {what}")
        time.sleep(period)


class RosProbe:
    """An in-process rclpy node in a context of its own, spun by an executor in a background thread.

    Tests talk through it to the nodes under test over DDS: ``subscribe(type, topic)`` returns the
    list that the messages are appended to, ``publisher(type, topic)`` makes a publisher, and
    ``wait(condition, timeout, what)`` polls until ``condition()`` holds.
    """

    def __init__(self, name: str = "test_probe"):
        import threading

        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self.executor.spin, daemon=True)
        self._thread.start()

    def subscribe(self, msg_type, topic: str, qos=50) -> list:
        received: list = []
        self.node.create_subscription(msg_type, topic, received.append, qos)
        return received

    def publisher(self, msg_type, topic: str, qos=10):
        return self.node.create_publisher(msg_type, topic, qos)

    def wait(self, condition: Callable[[], object], timeout: float = 60.0, what: str = "condition") -> None:
        wait_until(condition, timeout, what)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()
        self._thread.join(timeout=10)


@pytest.fixture
def ros_probe() -> Iterator[RosProbe]:
    """A :class:`RosProbe`, shut down after the test."""
    probe = RosProbe()
    yield probe
    probe.close()


@pytest.fixture
def ros_node(ros_probe: RosProbe):
    """The probe's rclpy node (spun in the background), for tests that make their own publishers."""
    return ros_probe.node


@pytest.fixture
def wait_for() -> Callable[..., None]:
    """``wait_for(condition, timeout, what)``: :func:`wait_until` as a fixture."""
    return wait_until
