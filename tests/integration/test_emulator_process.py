"""The emulator as a real process: control over zenoh, logs that survive SIGTERM."""

from __future__ import annotations

import json
import signal
from pathlib import Path

import can
import pytest

from protocols.checker import FrameChecker, Verdict
from protocols.telemetry import MOTOR_TELEMETRY_IDS, decode_motor_telemetry
from tests.integration.conftest import Ports, Processes, run_cli, wait_for, wait_status

pytestmark = pytest.mark.integration


def test_inject_clear_status_against_a_running_emulator(ports: Ports, procs: Processes) -> None:
    emu = procs.start("emulate", *ports.bus_args(), "--zenoh-port", str(ports.emulator_zenoh),
                      "--quiet")
    assert wait_status(ports), "emulator did not answer status"
    z = ["--zenoh-port", str(ports.emulator_zenoh)]
    done = run_cli("inject", *z, "--wheel", "3", "--model", "B", "--ratio", "0.25")
    assert done.returncode == 0, done.stderr
    assert "wheel 3" in done.stdout
    status = run_cli("status", *z, "--json")
    report = json.loads(status.stdout)["status"]
    assert [f["wheel"] for f in report["faults"]] == [3]
    assert report["faults"][0]["model"] == "B" and report["faults"][0]["ratio"] == 0.25
    assert all(int(n) > 0 for n in report["frames_sent"].values())
    for bad, match in ((["--wheel", "7", "--model", "A", "--ratio", "0.1"], "wheel"),
                       (["--wheel", "1", "--model", "A", "--ratio", "1.2"], "ratio"),
                       (["--wheel", "1", "--model", "C", "--ratio", "0.1"], "model")):
        refused = run_cli("inject", *z, *bad)
        assert refused.returncode != 0
        assert refused.stderr.startswith("error: ") and match in refused.stderr
        assert "Traceback" not in refused.stderr
    cleared = run_cli("clear", *z)
    assert cleared.returncode == 0
    report = json.loads(run_cli("status", *z, "--json").stdout)["status"]
    assert report["faults"] == []
    rc, _, err = procs.stop(emu, signal.SIGINT)
    assert rc == 0, err


def test_inject_without_emulator_fails_fast(ports: Ports) -> None:
    done = run_cli("inject", "--zenoh-port", str(ports.emulator_zenoh), "--wheel", "1",
                   "--model", "A", "--ratio", "0.1", "--timeout", "1")
    assert done.returncode != 0
    assert "no emulator" in done.stderr and done.stderr.count("\n") == 1


def _frames_sent(ports: Ports) -> int:
    done = run_cli("status", "--zenoh-port", str(ports.emulator_zenoh), "--json", timeout=10)
    if done.returncode != 0:
        return 0
    return min(int(n) for n in json.loads(done.stdout)["status"]["frames_sent"].values())


@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf", ".csv", ".trc"])
def test_log_is_complete_and_readable_after_sigterm(tmp_path: Path, ports: Ports,
                                                    procs: Processes, suffix: str) -> None:
    log = tmp_path / f"emulator{suffix}"
    emu = procs.start("emulate", *ports.bus_args(), "--zenoh-port", str(ports.emulator_zenoh),
                      "--log", str(log), "--fault", "wheel=2,model=A,ratio=0.2,at=0.5")
    assert wait_status(ports), "emulator did not come up"
    assert wait_for(lambda: _frames_sent(ports) >= 100, 20.0)
    rc, _, err = procs.stop(emu, signal.SIGTERM)
    assert rc == 0, err
    assert "stopped on SIGTERM" in err
    sent = int(err.split(" frames sent")[0].rsplit(" ", 1)[-1])
    frames = list(can.LogReader(str(log)))
    assert len(frames) == sent >= 400
    checker = FrameChecker()
    verdicts = [checker.check(m.arbitration_id, m.data).verdict for m in frames]
    assert set(verdicts) <= {Verdict.OK, Verdict.INITIAL}
    wheel2 = [decode_motor_telemetry(m.arbitration_id, m.data) for m in frames
              if m.arbitration_id == MOTOR_TELEMETRY_IDS[1]]
    assert len(wheel2) >= 100


def test_mavlink_inject_failure_when_enabled(ports: Ports, procs: Processes) -> None:
    import os

    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    from tests.integration.conftest import free_udp_port

    mav_port = free_udp_port()
    emu = procs.start("emulate", *ports.bus_args(), "--zenoh-port", str(ports.emulator_zenoh),
                      "--quiet", "--mavlink-inject", f"udpin:127.0.0.1:{mav_port}",
                      "--mavlink-insecure")
    assert wait_status(ports)
    link = mavutil.mavlink_connection(f"udpout:127.0.0.1:{mav_port}", source_system=255,
                                      source_component=190)
    try:
        # MAV_CMD_INJECT_FAILURE: unit 101 (motor), type 4 (WRONG), instance 3, ratio, model B.
        link.mav.command_long_send(1, 1, 420, 0, 101, 4, 3, 0.2, 2, 0, 0)
        ack = link.recv_match(type="COMMAND_ACK", blocking=True, timeout=10)
    finally:
        link.close()
    assert ack is not None and ack.command == 420 and ack.result == 0
    report = json.loads(run_cli("status", "--zenoh-port", str(ports.emulator_zenoh),
                                "--json").stdout)["status"]
    assert [(f["wheel"], f["model"]) for f in report["faults"]] == [(3, "B")]
    rc, _, err = procs.stop(emu)
    assert rc == 0, err


def test_monitor_counts_bad_frames_and_never_dies(tmp_path: Path, ports: Ports,
                                                  procs: Processes) -> None:
    import socket
    import time

    from protocols.bus import BusConfig, open_bus
    from protocols.telemetry import encode_motor_telemetry

    alerts = tmp_path / "alerts.jsonl"
    mon = procs.start("monitor", *ports.bus_args(), "--zenoh-port", "0", "--mavlink", "none",
                      "--alerts", str(alerts))
    bus = open_bus(BusConfig(bus_kwargs=(("port", ports.bus), ("hop_limit", 0))))
    try:
        time.sleep(2.0)  # the monitor's socket is up (nothing to poll for: it only listens)
        good = encode_motor_telemetry(1, 0.4, 10.0, 5.0, 0)
        bad_crc = good[:7] + bytes([good[7] ^ 0xFF])
        raw = socket.socket(socket.AF_INET6, socket.SOCK_DGRAM)
        raw.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_HOPS, 0)
        for k in range(300):
            counter = k % 16
            frame = encode_motor_telemetry(1, 0.4, 10.0, 5.0, counter)
            bus.send(can.Message(arbitration_id=0x201, data=frame, is_extended_id=False))
            bus.send(can.Message(arbitration_id=0x202, data=bad_crc, is_extended_id=False))
            if k % 10 == 0:
                bus.send(can.Message(arbitration_id=0x203, data=b"\x01\x02",
                                     is_extended_id=False))
                bus.send(can.Message(arbitration_id=0x555, data=b"", is_extended_id=False))
                raw.sendto(b"\xff\x00garbage", ("ff11::726f:7665:7268:696c", ports.bus))
            time.sleep(0.01)
        raw.close()
    finally:
        bus.shutdown()
    rc, _, err = procs.stop(mon)
    assert rc == 0, err
    assert "Traceback" not in err
    summary = err.strip().splitlines()[-1]
    assert "bad_crc=300" in summary and "wrong_length=30" in summary
    assert "malformed datagrams" in summary
    records = [json.loads(line) for line in alerts.read_text().splitlines()]
    corrupt = [r for r in records if r["kind"] == "telemetry_corrupt"]
    assert corrupt and corrupt[0]["wheel"] == 2
    assert not [r for r in records if r["kind"] == "short_circuit"]
