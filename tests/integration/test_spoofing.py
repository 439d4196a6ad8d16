"""Spoofed telemetry on a real bus: the monitor raises an integrity alert, never a short.

A real ``rover-hil emulate`` and ``rover-hil monitor`` on a private loopback port. A spoofer
process listens to the genuine frames and answers each with a valid-CRC forgery: wheel 3 with
its counter stuck at 5 and 20 % more current, wheel 1 with random counters and 13 % more
current, wheel 4 with 30 A and the counter one past the genuine one (so the genuine frames look
"repeated"). Then a second emulator joins the same bus. Each attack must raise
``telemetry_conflict`` on the attacked wheels within 1 s of its first frame (for the second
emulator: on wheel 2, the one the spoofer left alone, so no re-arm time is waited for), and the
monitor must write no ``short_circuit`` record at all.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import can
import pytest

from protocols.alerts import AlertKind, AlertRecord, AlertState, from_json
from tests.integration.conftest import Ports, Processes, rover_hil, wait_for, wait_status

pytestmark = [pytest.mark.integration, pytest.mark.slow]

SPOOF_S = 1.5

SPOOFER = textwrap.dedent("""
    import json, sys, time
    import numpy as np
    from protocols.bus import BusConfig, frame_message, open_bus, recv_safe
    from protocols.telemetry import decode_motor_telemetry_fast, encode_motor_telemetry

    port, duration = int(sys.argv[1]), float(sys.argv[2])
    rng = np.random.default_rng(3)
    mine = set()
    first = None
    sent = 0
    deadline = time.monotonic() + 30.0
    end = None
    with open_bus(BusConfig(bus_kwargs=(("port", port), ("hop_limit", 0)))) as bus:
        while time.monotonic() < deadline and (end is None or time.monotonic() < end):
            msg = recv_safe(bus, 0.1)
            if msg is None or msg.arbitration_id not in (0x201, 0x203, 0x204):
                continue
            data = bytes(msg.data)
            if (msg.arbitration_id, data) in mine:
                continue  # our own forgery, back from the group
            s = decode_motor_telemetry_fast(msg.arbitration_id, data)
            if s.wheel == 3:    # stuck alive counter
                forged = encode_motor_telemetry(3, s.current_a * 1.2, s.speed_rad_s,
                                                s.voltage_v, 5)
            elif s.wheel == 1:  # random counters
                forged = encode_motor_telemetry(1, s.current_a * 1.13, s.speed_rad_s,
                                                s.voltage_v, int(rng.integers(16)))
            else:               # 30 A, the counter advanced past the genuine one
                forged = encode_motor_telemetry(4, 30.0, s.speed_rad_s, s.voltage_v,
                                                (s.counter + 1) % 16)
            bus.send(frame_message(msg.arbitration_id, forged))
            mine.add((msg.arbitration_id, forged))
            sent += 1
            if first is None:
                first = time.time()
                end = time.monotonic() + duration
    print(json.dumps({"first": first, "sent": sent}), flush=True)
""")


def _records(path: Path) -> list[AlertRecord]:
    if not path.exists():
        return []
    return [from_json(line) for line in path.read_text().splitlines() if line.strip()]


def _conflicts(records: list[AlertRecord], t_from: float) -> dict[int, float]:
    """wheel -> time of its first telemetry_conflict suspicion at or after ``t_from``."""
    out: dict[int, float] = {}
    for r in records:
        if (r.kind is AlertKind.TELEMETRY_CONFLICT and r.state is AlertState.SUSPECTED
                and r.wheel is not None and r.t >= t_from - 0.05):
            out.setdefault(r.wheel, r.t)
    return out


def test_spoofed_frames_raise_integrity_alerts_and_no_short(tmp_path: Path, ports: Ports,
                                                             procs: Processes) -> None:
    alerts = tmp_path / "alerts.jsonl"
    mon = procs.start("monitor", *ports.bus_args(), "--zenoh-port", "0", "--mavlink", "none",
                      "--alerts", str(alerts), "--quiet")
    emu = procs.start("emulate", *ports.bus_args(), "--zenoh-port", str(ports.emulator_zenoh),
                      "--quiet", "--seed", "1")
    assert wait_status(ports), "emulator did not come up"
    time.sleep(1.0)  # the detector learns the healthy rover first

    # Phase 1: forgeries on wheels 3, 1 and 4 at once; wheel 2 stays genuine.
    spoofer = subprocess.run([sys.executable, "-c", SPOOFER, str(ports.bus), str(SPOOF_S)],
                             capture_output=True, text=True, timeout=60, check=True)
    report = json.loads(spoofer.stdout.strip().splitlines()[-1])
    assert report["sent"] > 100
    t_spoof = float(report["first"])
    assert wait_for(lambda: set(_conflicts(_records(alerts), t_spoof)) >= {1, 3, 4}, 5.0)
    phase1 = _conflicts(_records(alerts), t_spoof)
    assert all(phase1[w] - t_spoof <= 1.0 for w in (1, 3, 4)), (phase1, t_spoof)
    assert 2 not in phase1

    # Phase 2: a second emulator on the same bus.
    second_log = tmp_path / "second.log"
    second = subprocess.run(
        rover_hil("emulate", *ports.bus_args(), "--no-control", "--quiet", "--seed", "7",
                  "--duration", str(SPOOF_S), "--log", str(second_log)),
        capture_output=True, text=True, timeout=60)
    assert second.returncode == 0, second.stderr
    t_second = next(iter(can.LogReader(str(second_log)))).timestamp
    assert wait_for(lambda: 2 in _conflicts(_records(alerts), t_second), 5.0)
    assert _conflicts(_records(alerts), t_second)[2] - t_second <= 1.0

    procs.stop(emu)
    rc, _, err = procs.stop(mon)
    assert rc == 0, err
    records = _records(alerts)
    assert not [r for r in records if r.kind is AlertKind.SHORT_CIRCUIT], records
