"""Across hosts: emulator + uplink, router and fleet monitor in three network namespaces.

The test makes three namespaces joined by two veth pairs with addresses from 198.18.0.0/15
(RFC 2544, never routed), runs ``emulate --rovers 3`` (clients of the router) in the first,
``router`` in the second and ``monitor --from zenoh`` in the third, injects a short on rover 3
and waits for the monitor to confirm it. Nothing can leave: each namespace holds only its
loopback and the veth ends the test made, with no default route; and every packet a veth end
sent over the test window arrived at its peer (counters of the interfaces it made, read
after the processes stopped). The namespaces are deleted afterwards. Skipped where
``ip netns`` is not permitted.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from protocols.alerts import AlertKind, AlertState, from_json
from tests.integration.conftest import free_tcp_port, wait_for

pytestmark = [pytest.mark.integration, pytest.mark.slow]

PORT = 7452
#: emulator <-> router and monitor <-> router links, /30 each
LINKS = (("e", "198.18.0.1", "r", "198.18.0.2"), ("m", "198.18.0.5", "r", "198.18.0.6"))


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=10,
                          check=check)


class Namespaces:
    """Three namespaces ``<tag>e``, ``<tag>r``, ``<tag>m`` and the veth pairs between them."""

    def __init__(self, tag: str) -> None:
        self.tag = tag
        self.names = {role: f"{tag}{role}" for role in ("e", "r", "m")}
        self.veths: dict[str, list[str]] = {role: [] for role in self.names}

    def create(self) -> None:
        for role, name in self.names.items():
            _ip("netns", "add", name)
            # no IPv6 on the links we make: the kernel would send router solicitations and
            # MLD reports of its own at random moments, which make two ends read one after
            # the other disagree by a packet
            self.exec(role, "sh", "-c", "echo 1 > /proc/sys/net/ipv6/conf/default/disable_ipv6"
                      " && echo 1 > /proc/sys/net/ipv6/conf/all/disable_ipv6")
        for k, (a, addr_a, b, addr_b) in enumerate(LINKS):
            if_a, if_b = f"{self.tag}{a}{k}", f"{self.tag}{b}{k}"
            _ip("link", "add", if_a, "netns", self.names[a], "type", "veth", "peer", "name",
                if_b, "netns", self.names[b])
            for role, ifname, addr in ((a, if_a, addr_a), (b, if_b, addr_b)):
                self.veths[role].append(ifname)
                self.exec(role, "ip", "addr", "add", f"{addr}/30", "dev", ifname)
                self.exec(role, "ip", "link", "set", ifname, "up")
        for role in self.names:
            self.exec(role, "ip", "link", "set", "lo", "up")

    def exec(self, role: str, *cmd: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(["ip", "netns", "exec", self.names[role], *cmd],
                              capture_output=True, text=True, timeout=10, check=True)

    def popen(self, role: str, *args: str) -> subprocess.Popen[str]:
        return subprocess.Popen(["ip", "netns", "exec", self.names[role], sys.executable, "-m",
                                 "rover_hil", *args], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True,
                                env=dict(os.environ, PYTHONUNBUFFERED="1"))

    def links(self, role: str) -> set[str]:
        out = self.exec(role, "ip", "-o", "link").stdout
        return {line.split(":")[1].strip().split("@")[0] for line in out.splitlines()}

    def counters(self, role: str) -> dict[str, tuple[int, int]]:
        """(rx packets, tx packets) of every interface in the namespace."""
        out = self.exec(role, "cat", "/proc/net/dev").stdout
        counts = {}
        for line in out.splitlines()[2:]:
            name, rest = line.split(":", 1)
            fields = rest.split()
            counts[name.strip()] = (int(fields[1]), int(fields[9]))
        return counts

    def settled_counters(self) -> dict[str, dict[str, tuple[int, int]]]:
        """Counters of all three namespaces, once two whole readings agree. The ends are
        read one after another, and the kernel may still send (a FIN, an ARP probe) between
        two reads."""
        def reading() -> dict[str, dict[str, tuple[int, int]]]:
            return {role: self.counters(role) for role in self.names}

        last = [reading()]

        def quiet() -> bool:
            again = reading()
            agreed = again == last[0]
            last[0] = again
            return agreed

        assert wait_for(quiet, 10.0), "the veth counters kept moving"
        return last[0]

    def delete(self) -> None:
        for name in self.names.values():
            _ip("netns", "delete", name, check=False)


def _netns_permitted() -> str | None:
    if shutil.which("ip") is None:
        return "no ip command"
    probe = f"rhp{os.getpid() % 100000}"
    result = _ip("netns", "add", probe, check=False)
    if result.returncode != 0:
        return f"ip netns not permitted: {result.stderr.strip()}"
    _ip("netns", "delete", probe, check=False)
    return None


@pytest.fixture
def netns() -> Iterator[Namespaces]:
    why = _netns_permitted()
    if why is not None:
        pytest.skip(why)
    ns = Namespaces(f"rh{os.getpid() % 100000}")
    try:
        ns.create()
        yield ns
    finally:
        ns.delete()
    leftover = _ip("netns", "list").stdout
    assert not any(name in leftover for name in ns.names.values())


CALIBRATED = """
import json, sys, time, zenoh
from protocols.fleet_net import FleetNet, open_fleet_session
s = open_fleet_session(FleetNet(mode="client", connect=(sys.argv[1],)), "probe")
deadline = time.monotonic() + 15
ok = False
while time.monotonic() < deadline and not ok:
    for r in s.get("rover/rover3/state", timeout=0.5):
        if r.ok is not None:
            w = json.loads(r.ok.payload.to_string())["wheels"]
            ok = len(w) == 4 and all(v["status"] not in (None, "calibrating") for v in w.values())
    time.sleep(0.1)
s.close()
sys.exit(0 if ok else 1)
"""


def test_a_short_on_rover_3_is_confirmed_across_namespaces(netns: Namespaces,
                                                           tmp_path: Path) -> None:
    alerts = tmp_path / "alerts.jsonl"
    # the namespaces' loopbacks are their own, but the emulator's session credential is a file
    # named by its control port, and files are shared with the host: a port free on the host
    # keeps an emulator running there (the demo's, on 7450) from answering for ours
    control_port = free_tcp_port()
    router_eps = [f"tcp/{LINKS[0][3]}:{PORT}", f"tcp/{LINKS[1][3]}:{PORT}"]
    before = netns.settled_counters()
    procs = [
        netns.popen("r", "router", *[a for ep in router_eps for a in ("--zenoh-listen", ep)],
                    "--quiet"),
        netns.popen("m", "monitor", "--from", "zenoh", "--zenoh-mode", "client",
                    "--zenoh-connect", router_eps[1], "--mavlink", "none", "--alerts",
                    str(alerts), "--quiet"),
        netns.popen("e", "emulate", "--rovers", "3", "--zenoh-listen",
                    f"tcp/127.0.0.1:{control_port}", "--zenoh-connect", router_eps[0],
                    "--quiet", "--seed", "6"),
    ]
    try:
        probe = subprocess.run(["ip", "netns", "exec", netns.names["m"], sys.executable, "-c",
                                CALIBRATED, router_eps[1]], capture_output=True, text=True,
                               timeout=30, cwd=Path(__file__).resolve().parents[2])
        assert probe.returncode == 0, probe.stderr
        inject = subprocess.run(["ip", "netns", "exec", netns.names["e"], sys.executable, "-m",
                                 "rover_hil", "inject", "--rover", "rover3", "--wheel", "3",
                                 "--model", "B", "--ratio", "0.3", "--zenoh-port",
                                 str(control_port)], capture_output=True, text=True, timeout=20)
        assert inject.returncode == 0, inject.stderr

        def confirmed() -> bool:
            if not alerts.exists():
                return False
            return any(r.rover == "rover3" and r.kind is AlertKind.SHORT_CIRCUIT
                       and r.state is AlertState.CONFIRMED
                       for r in map(from_json, alerts.read_text().splitlines()))

        assert wait_for(confirmed, 10.0)
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in reversed(procs):
            try:
                p.communicate(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.communicate(timeout=5)
    assert all(p.returncode == 0 for p in procs), [p.returncode for p in procs]
    shorts = [r for r in map(from_json, alerts.read_text().splitlines())
              if r.kind is AlertKind.SHORT_CIRCUIT]
    assert {(r.rover, r.wheel) for r in shorts} == {("rover3", 3)}
    # nothing could leave: only loopback and our veth ends, no default route
    for role in netns.names:
        assert netns.links(role) == {"lo", *netns.veths[role]}
        assert "default" not in netns.exec(role, "ip", "route").stdout
    # every packet our veth ends sent over the test window reached the other end
    after = netns.settled_counters()

    def delta(role: str, ifname: str) -> tuple[int, int]:
        (rx0, tx0), (rx1, tx1) = before[role][ifname], after[role][ifname]
        return rx1 - rx0, tx1 - tx0

    for k, (a, _, b, _) in enumerate(LINKS):
        if_a, if_b = f"{netns.tag}{a}{k}", f"{netns.tag}{b}{k}"
        rx_a, tx_a = delta(a, if_a)
        rx_b, tx_b = delta(b, if_b)
        # the telemetry went this way (one direction carries it, the other mostly TCP
        # acknowledgements, which a loaded machine coalesces)
        assert tx_a > 0 and tx_b > 0 and tx_a + tx_b > 100
        assert (rx_b, rx_a) == (tx_a, tx_b)
