"""`emulate --dronecan` and `monitor --source dronecan` as real processes on a DroneCAN bus of
their own (udp_multicast ff11:: group, hop limit 0): esc.Status of every ESC and NodeStatus
decoded by dronecan, GetNodeInfo answered, the monitor diagnosing from it, nothing sent off
the machine."""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import time
from pathlib import Path

import can
import pytest

from protocols.bus import BusConfig, open_bus
from protocols.dronecan import DRONECAN_CHANNEL, TransferAssembler, encode
from tests.integration.conftest import Ports, Processes, free_udp_port, rover_hil, wait_for

dronecan = pytest.importorskip("dronecan")
pytestmark = [pytest.mark.integration, pytest.mark.slow]
TEST_NODE_ID = 100


def _tx_packets() -> dict[str, int]:
    counts: dict[str, int] = {}
    with open("/proc/net/dev") as fh:
        for line in fh.readlines()[2:]:
            name, rest = line.split(":", 1)
            counts[name.strip()] = int(rest.split()[9])
    return counts


def test_emulator_and_monitor_speak_dronecan_on_loopback(tmp_path: Path, ports: Ports,
                                                         procs: Processes) -> None:
    tx_before = _tx_packets()
    alerts = tmp_path / "alerts.jsonl"
    port = free_udp_port(socket.AF_INET6)
    bus = open_bus(BusConfig(channel=DRONECAN_CHANNEL,
                             bus_kwargs=(("port", port), ("hop_limit", 0))))
    try:
        emu = procs.start("emulate", *ports.bus_args(), "--no-control", "--quiet",
                          "--dronecan", "--dronecan-bus-kwargs", f"port={port}")
        # stderr to a file: the monitor's periodic status line says which wheels it hears
        log = (tmp_path / "monitor.err").open("w")
        mon = subprocess.Popen(rover_hil("monitor", "--source", "dronecan", "--bus-kwargs",
                                         f"port={port}", "hop_limit=0", "--zenoh-port", "0",
                                         "--mavlink", "none", "--alerts", str(alerts)),
                               stdout=subprocess.DEVNULL, stderr=log, text=True,
                               env=dict(os.environ, PYTHONUNBUFFERED="1"))
        procs.procs.append(mon)
        asm = TransferAssembler(dronecan)
        escs: set[int] = set()
        health = None
        info = None
        request_sent = False
        deadline = time.monotonic() + 40.0
        while time.monotonic() < deadline and (len(escs) < 4 or health is None or info is None):
            msg = bus.recv(0.5)
            if msg is None:
                continue
            r = asm.feed(msg.timestamp, msg.arbitration_id, bytes(msg.data),
                         is_extended_id=msg.is_extended_id)
            if r is None:
                continue
            if r.type_name == "uavcan.equipment.esc.Status":
                escs.add(int(r.payload.esc_index))
            elif r.type_name == "uavcan.protocol.NodeStatus":
                health = int(r.payload.health)
                if not request_sent:
                    request_sent = True
                    for cid, data in encode(
                            dronecan, dronecan.uavcan.protocol.GetNodeInfo.Request(),
                            source_node_id=TEST_NODE_ID, dest_node_id=r.source_node_id,
                            transfer_id=7, service=True, request=True):
                        bus.send(can.Message(arbitration_id=cid, data=data,
                                             is_extended_id=True))
            elif r.type_name == "uavcan.protocol.GetNodeInfo" and not r.request:
                if r.dest_node_id == TEST_NODE_ID:
                    info = r.payload
        assert escs == {0, 1, 2, 3}
        assert health == 0  # OK: no fault injected
        assert info is not None and info.name.decode() == "org.roverhil.emulator"
    finally:
        bus.shutdown()

    def hears_every_wheel() -> bool:
        lines = (tmp_path / "monitor.err").read_text().splitlines()
        return any(all(re.search(rf"W{w} -?\d", line) for w in (1, 2, 3, 4)) for line in lines)

    assert wait_for(hears_every_wheel, 40.0), (tmp_path / "monitor.err").read_text()
    # The emulator dies: the monitor, fed only by esc.Status, says every wheel went silent.
    def lost_wheels() -> set[int]:
        if not alerts.exists():
            return set()
        records = [json.loads(line) for line in alerts.read_text().splitlines() if line]
        return {r["wheel"] for r in records if r["kind"] == "telemetry_lost"}

    emu.send_signal(signal.SIGKILL)
    emu.wait(10)
    assert wait_for(lambda: lost_wheels() == {1, 2, 3, 4}, 40.0), lost_wheels()
    code, _out, _err = procs.stop(mon)
    log.close()
    err = (tmp_path / "monitor.err").read_text()
    assert code == 0, err
    assert "Traceback" not in err
    dc = next(line for line in err.splitlines() if line.strip().startswith("dronecan:"))
    used = int(dc.split("esc_status=")[1].split()[0])
    assert used >= 4 and " bad=0" in dc
    records = [json.loads(line) for line in alerts.read_text().splitlines() if line]
    assert not [r for r in records if r["kind"] == "short_circuit"]
    tx_after = _tx_packets()
    leaked = {n: tx_after[n] - tx_before.get(n, 0) for n in tx_after
              if n != "lo" and tx_after[n] > tx_before.get(n, 0)}
    assert not leaked, f"packets left the machine: {leaked}"
