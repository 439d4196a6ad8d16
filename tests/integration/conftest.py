"""Real processes on loopback: free ports, a private udp_multicast port per test, cleanup."""

from __future__ import annotations

import os
import select
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import pytest

from protocols.bus import DEFAULT_CHANNEL

GROUP = DEFAULT_CHANNEL


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def free_udp_port(family: int = socket.AF_INET) -> int:
    with socket.socket(family, socket.SOCK_DGRAM) as s:
        s.bind(("::1" if family == socket.AF_INET6 else "127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class Ports:
    """Ports private to one test."""

    bus: int = field(default_factory=lambda: free_udp_port(socket.AF_INET6))
    emulator_zenoh: int = field(default_factory=free_tcp_port)
    monitor_zenoh: int = field(default_factory=free_tcp_port)
    mavlink: int = field(default_factory=free_udp_port)

    def bus_args(self) -> list[str]:
        return ["-i", "udp_multicast", "-c", GROUP, "--bus-kwargs", f"port={self.bus}",
                "hop_limit=0"]


def rover_hil(*args: str) -> list[str]:
    return [sys.executable, "-m", "rover_hil", *args]


def run_cli(*args: str, timeout: float = 30.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(rover_hil(*args), capture_output=True, text=True, timeout=timeout,
                          env=dict(os.environ, PYTHONUNBUFFERED="1"))


class Processes:
    """Starts processes and makes sure none outlives the test."""

    def __init__(self) -> None:
        self.procs: list[subprocess.Popen[str]] = []
        self._stderr_read: dict[int, bytes] = {}

    def start(self, *args: str) -> subprocess.Popen[str]:
        p = subprocess.Popen(rover_hil(*args), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True, env=dict(os.environ, PYTHONUNBUFFERED="1"))
        self.procs.append(p)
        return p

    def wait_for_stderr(self, p: subprocess.Popen[str], text: str, timeout_s: float) -> bool:
        """Read ``p``'s stderr until ``text`` appears (True), it ends or ``timeout_s`` passes.

        What was read is kept: :meth:`stop` returns the whole stderr all the same.
        """
        assert p.stderr is not None
        fd = p.stderr.fileno()
        seen = self._stderr_read.get(p.pid, b"")
        deadline = time.monotonic() + timeout_s
        while text.encode() not in seen:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return False
            readable, _, _ = select.select([fd], [], [], remaining)
            if not readable:
                continue
            chunk = os.read(fd, 65536)  # the raw pipe, as communicate() reads it
            if not chunk:
                return False
            seen += chunk
            self._stderr_read[p.pid] = seen
        return True

    def stop(self, p: subprocess.Popen[str], sig: int = signal.SIGINT,
             timeout: float = 15.0) -> tuple[int, str, str]:
        if p.poll() is None:
            p.send_signal(sig)
        out, err = p.communicate(timeout=timeout)
        early = self._stderr_read.pop(p.pid, b"").decode(errors="replace")
        return p.returncode, out or "", early + (err or "")

    def close(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.kill()
                p.communicate(timeout=10)


@pytest.fixture
def ports() -> Ports:
    return Ports()


@pytest.fixture
def procs() -> Iterator[Processes]:
    ps = Processes()
    try:
        yield ps
    finally:
        ps.close()


def wait_for(predicate: Callable[[], bool], timeout_s: float, poll_s: float = 0.05) -> bool:
    """Poll ``predicate`` until true or ``timeout_s`` passes (behaviour, not a timing claim)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(poll_s)
    return predicate()


def wait_status(ports: Ports, timeout_s: float = 20.0) -> bool:
    """True once an emulator answers ``rover-hil status`` on this test's zenoh port."""
    return wait_for(lambda: run_cli("status", "--zenoh-port", str(ports.emulator_zenoh),
                                    timeout=10).returncode == 0, timeout_s, poll_s=0.2)
