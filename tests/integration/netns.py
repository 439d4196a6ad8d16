"""A private network namespace for one test, so that its interface counters count only the
test's own traffic (never another program's on the same machine).

Layout (both namespaces are created here and deleted on exit)::

    rhil-test-<pid>-<n>                          rhil-test-<pid>-<n>-sink
      lo      127.0.0.1, ::1 (up)
      leak0   198.18.0.1/30, 2001:2::1/64  <-veth->  sink0  198.18.0.2/30, 2001:2::2/64
      default routes (IPv4, IPv6) via sink0

Only the processes a test starts in the namespace live there. Whatever they send anywhere but
loopback (unicast to any address, IPv4 or IPv6 multicast with a TTL or hop limit above 0, zenoh
scouting, an IGMP/MLD join of a real interface) leaves through ``leak0`` and is counted; it
ends in the sink namespace and never reaches the machine's own interfaces. Addresses come from
the benchmarking ranges (198.18.0.0/15, 2001:2::/48).

The kernel's own housekeeping on ``leak0`` is kept out of the count: IPv6 duplicate address
detection and router solicitation are switched off in the namespace before the veth exists,
and the remaining MLD reports (ICMPv6, counted per interface in ``/proc/net/dev_snmp6``) are
subtracted. :meth:`PrivateNetns.off_loopback_packets` is thus exactly the number of packets
the test's processes put on a non-loopback interface.

Needs root and ``ip`` (iproute2); :func:`netns_unavailable_reason` says why not otherwise.
"""

from __future__ import annotations

import itertools
import os
import re
import shutil
import subprocess
import sys
from types import TracebackType

PREFIX = "rhil-test-"
LEAK_IF = "leak0"
SINK_IF = "sink0"
_counter = itertools.count()
_COMMAND_TIMEOUT_S = 20.0
#: tries to read the counters twice in a row unchanged (:meth:`PrivateNetns.counters`)
_CONSISTENT_READS = 50


class NetnsUnavailable(RuntimeError):
    """A private network namespace cannot be made here (the message says why)."""


def netns_unavailable_reason() -> str | None:
    """Why :class:`PrivateNetns` cannot work here, or ``None`` if it should."""
    if not sys.platform.startswith("linux"):
        return "network namespaces are Linux only"
    if os.geteuid() != 0:
        return "creating a network namespace needs root"
    if shutil.which("ip") is None:
        return "no ip (iproute2) command"
    return None


def _run(*argv: str) -> str:
    done = subprocess.run(list(argv), capture_output=True, text=True,
                          timeout=_COMMAND_TIMEOUT_S)
    if done.returncode != 0:
        raise NetnsUnavailable(f"{' '.join(argv)}: {done.stderr.strip() or done.returncode}")
    return done.stdout


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale_namespaces() -> None:
    """Delete namespaces of this kind left by test processes that no longer exist."""
    try:
        listing = _run("ip", "netns", "list")
    except NetnsUnavailable:
        return
    for line in listing.splitlines():
        name = line.split()[0] if line.split() else ""
        match = re.fullmatch(rf"{PREFIX}(\d+)-\d+(-sink)?", name)
        if match and not _pid_alive(int(match.group(1))):
            subprocess.run(["ip", "netns", "delete", name], capture_output=True,
                           timeout=_COMMAND_TIMEOUT_S)


def parse_counters(proc_net_dev: str, snmp6: dict[str, str]) -> dict[str, tuple[int, int]]:
    """``{interface: (tx packets, ICMPv6 messages sent)}`` from ``/proc/net/dev`` and the
    ``/proc/net/dev_snmp6/<interface>`` texts (an interface without IPv6 has 0 ICMPv6)."""
    counts: dict[str, tuple[int, int]] = {}
    for line in proc_net_dev.splitlines()[2:]:
        if ":" not in line:
            continue
        name, rest = line.split(":", 1)
        name = name.strip()
        tx_packets = int(rest.split()[9])
        icmp6 = 0
        for stat in snmp6.get(name, "").splitlines():
            fields = stat.split()
            if len(fields) == 2 and fields[0] == "Icmp6OutMsgs":
                icmp6 = int(fields[1])
        counts[name] = (tx_packets, icmp6)
    return counts


class PrivateNetns:
    """The namespace pair above; a context manager (deleting twice is harmless)."""

    def __init__(self) -> None:
        self.name = f"{PREFIX}{os.getpid()}-{next(_counter)}"
        self.sink = f"{self.name}-sink"
        self._made: list[str] = []

    def __enter__(self) -> PrivateNetns:
        reason = netns_unavailable_reason()
        if reason is not None:
            raise NetnsUnavailable(reason)
        remove_stale_namespaces()
        try:
            self._create()
        except BaseException:
            self.delete()
            raise
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.delete()

    def _create(self) -> None:
        a, b = self.name, self.sink
        for name in (a, b):
            _run("ip", "netns", "add", name)
            self._made.append(name)
        # Before the veth exists, so that it inherits them: no DAD, no router solicitation.
        _run("ip", "netns", "exec", a, "sh", "-c",
             "for k in accept_ra dad_transmits router_solicitations; do "
             "echo 0 > /proc/sys/net/ipv6/conf/default/$k || exit 1; done")
        _run("ip", "-n", a, "link", "set", "lo", "up")
        _run("ip", "-n", a, "link", "add", LEAK_IF, "type", "veth", "peer", "name", SINK_IF,
             "netns", b)
        _run("ip", "-n", a, "addr", "add", "198.18.0.1/30", "dev", LEAK_IF)
        _run("ip", "-n", a, "addr", "add", "2001:2::1/64", "dev", LEAK_IF, "nodad")
        _run("ip", "-n", b, "addr", "add", "198.18.0.2/30", "dev", SINK_IF)
        _run("ip", "-n", b, "addr", "add", "2001:2::2/64", "dev", SINK_IF, "nodad")
        _run("ip", "-n", a, "link", "set", LEAK_IF, "up")
        _run("ip", "-n", b, "link", "set", SINK_IF, "up")
        _run("ip", "-n", a, "route", "add", "default", "via", "198.18.0.2")
        _run("ip", "-n", a, "-6", "route", "add", "default", "via", "2001:2::2")

    def delete(self) -> None:
        """Delete both namespaces (the veth pair goes with them)."""
        while self._made:
            subprocess.run(["ip", "netns", "delete", self._made.pop()], capture_output=True,
                           timeout=_COMMAND_TIMEOUT_S)

    def prefix(self) -> list[str]:
        """Put this before a command line to run it inside the namespace."""
        return ["ip", "netns", "exec", self.name]

    def _read_counters(self) -> dict[str, tuple[int, int]]:
        script = ('cat /proc/net/dev; for f in /proc/net/dev_snmp6/*; do '
                  'echo "@@ ${f##*/}"; cat "$f"; done')
        text = _run(*self.prefix(), "sh", "-c", script)
        dev, _, rest = text.partition("@@ ")
        snmp6: dict[str, str] = {}
        for block in ("@@ " + rest).split("@@ ")[1:] if rest else []:
            name, _, body = block.partition("\n")
            snmp6[name.strip()] = body
        return parse_counters(dev, snmp6)

    def counters(self) -> dict[str, tuple[int, int]]:
        """:func:`parse_counters` of the namespace, read from inside it, consistently.

        The packet and the ICMPv6 counters are two files read one after the other: a kernel
        MLD report sent between the two reads would be in one and not in the other, and the
        difference would be off by one. So read until two reads in a row agree (the reports
        come about a second apart, a read takes milliseconds).
        """
        previous = self._read_counters()
        for _ in range(_CONSISTENT_READS):
            current = self._read_counters()
            if current == previous:
                return current
            previous = current
        raise AssertionError(f"the counters of {self.name} never held still")

    def off_loopback_packets(self) -> int:
        """Packets sent so far on every interface but ``lo``, the kernel's ICMPv6 aside."""
        return sum(tx - icmp6 for name, (tx, icmp6) in self.counters().items() if name != "lo")
