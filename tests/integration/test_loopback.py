"""Nothing leaves the machine: the end-to-end scenario in a network namespace of its own.

``scenario_end_to_end.py`` (emulator, monitor, MAVLink receiver, zenoh subscriber, replay) runs
as a pytest run of its own inside :class:`~tests.integration.netns.PrivateNetns`, where the
only processes are the scenario's and every packet they send anywhere but loopback goes out
of one counted veth. So the count is the scenario's own traffic, whatever else the machine
does meanwhile, and it must be 0. The two canary tests show that the count is real: loopback
sends count 0, and one datagram of each kind this project must never send (unicast off the
machine, multicast with TTL/hop limit 1 as python-can's and zenoh's defaults would) counts.

Without root (or without ``ip``) the scenario still runs, outside a namespace, and the count
is skipped with the reason.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.integration.netns import NetnsUnavailable, PrivateNetns

pytestmark = [pytest.mark.integration]

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = Path(__file__).with_name("scenario_end_to_end.py")
SCENARIO_TIMEOUT_S = 300.0


def _run_scenario(prefix: list[str], tmp_path: Path) -> subprocess.CompletedProcess[str]:
    argv = [*prefix, sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
            "-o", "addopts=", "--basetemp", str(tmp_path / "scenario"), str(SCENARIO)]
    return subprocess.run(argv, capture_output=True, text=True, cwd=ROOT,
                          timeout=SCENARIO_TIMEOUT_S)


@pytest.mark.slow
def test_end_to_end_on_loopback(tmp_path: Path) -> None:
    try:
        with PrivateNetns() as ns:
            before = ns.off_loopback_packets()
            done = _run_scenario(ns.prefix(), tmp_path)
            sent_off_loopback = ns.off_loopback_packets() - before
    except NetnsUnavailable as exc:
        reason = str(exc)
    else:
        assert done.returncode == 0, done.stdout + done.stderr
        assert sent_off_loopback == 0, f"{sent_off_loopback} packets left loopback"
        return
    done = _run_scenario([], tmp_path)
    assert done.returncode == 0, done.stdout + done.stderr
    pytest.skip(f"the scenario passed; its off-loopback traffic was not counted: {reason}")


# --------------------------------------------------------------------------------------------
# The count is real

_SEND = textwrap.dedent("""
    import socket, sys
    kind = sys.argv[1]
    if kind == "udp4-loopback":
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.sendto(b"probe", ("127.0.0.1", 9))
    elif kind == "udp6-loopback":
        s = socket.socket(socket.AF_INET6, socket.SOCK_DGRAM)
        s.sendto(b"probe", ("::1", 9))
    elif kind == "mcast6-interface-local-hop0":  # the project's CAN bus settings
        s = socket.socket(socket.AF_INET6, socket.SOCK_DGRAM)
        s.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_HOPS, 0)
        s.sendto(b"probe", ("ff11::726f:7665:7268:696c", 9))
    elif kind == "udp4-off-machine":
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.sendto(b"probe", ("198.51.100.7", 9))
    elif kind == "mcast6-hop1":  # python-can udp_multicast's default hop limit
        s = socket.socket(socket.AF_INET6, socket.SOCK_DGRAM)
        s.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_HOPS, 1)
        s.sendto(b"probe", ("ff15:7079:7468:6f6e:6465:6d6f:6d63:6173", 9))
    elif kind == "mcast4-ttl1":  # zenoh's default multicast scouting
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 1)
        s.sendto(b"probe", ("224.0.0.224", 7446))
    else:
        raise SystemExit("unknown probe " + kind)
""")


def _counted(ns: PrivateNetns, kind: str) -> int:
    before = ns.off_loopback_packets()
    done = subprocess.run([*ns.prefix(), sys.executable, "-c", _SEND, kind],
                          capture_output=True, text=True, timeout=30)
    assert done.returncode == 0, done.stderr
    return ns.off_loopback_packets() - before


@pytest.fixture
def netns() -> Iterator[PrivateNetns]:
    """A fresh namespace per probe, so that no probe's late packet lands in another's count."""
    ns = PrivateNetns()
    try:
        ns.__enter__()
    except NetnsUnavailable as exc:
        pytest.skip(str(exc))
    try:
        yield ns
    finally:
        ns.delete()


@pytest.mark.parametrize("kind", ["udp4-loopback", "udp6-loopback",
                                  "mcast6-interface-local-hop0"])
def test_loopback_sends_are_not_counted(netns: PrivateNetns, kind: str) -> None:
    assert _counted(netns, kind) == 0


@pytest.mark.parametrize("kind", ["udp4-off-machine", "mcast6-hop1", "mcast4-ttl1"])
def test_a_send_off_loopback_is_counted(netns: PrivateNetns, kind: str) -> None:
    assert _counted(netns, kind) >= 1
