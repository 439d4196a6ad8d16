"""The README's main job, and the emulator's bus as other tools see it."""

from __future__ import annotations

import os
import signal
import struct
import subprocess
import sys
from pathlib import Path

import pytest

from protocols.crc import crc8_sae_j1850_bitwise
from tests.integration.conftest import Ports, Processes, free_tcp_port, run_cli, wait_for

pytestmark = pytest.mark.integration

DBC = Path(__file__).resolve().parents[2] / "protocols" / "rover_hil.dbc"


@pytest.mark.slow
def test_demo_exits_0_and_names_the_wheel(ports: Ports) -> None:
    done = run_cli("demo", "--no-view", "--wheel", "3", "--model", "A", "--ratio", "0.2",
                   "--inject-at", "4", "--mavlink-port", str(ports.mavlink),
                   "--zenoh-port", str(ports.emulator_zenoh),
                   "--monitor-zenoh-port", str(ports.monitor_zenoh),
                   "--bus-port", str(ports.bus), timeout=90)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "confirmed over zenoh" in done.stdout and "confirmed over MAVLink" in done.stdout
    assert "wheel 3 short circuit CONFIRMED" in done.stdout
    assert "PASS" in done.stdout


def test_demo_refuses_a_taken_port(ports: Ports) -> None:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", ports.emulator_zenoh))
        s.listen()
        done = run_cli("demo", "--no-view", "--zenoh-port", str(ports.emulator_zenoh),
                       "--monitor-zenoh-port", str(free_tcp_port()), timeout=30)
    assert done.returncode != 0
    assert done.stderr.startswith("error: ") and "taken" in done.stderr


def _independent_decode(line: str) -> tuple[float, int, int, float, float, float, int]:
    """Decode one candump-format line with nothing but the written contract."""
    stamp, _channel, frame = line.split()[:3]
    ident_text, data_text = frame.split("#")
    ident = int(ident_text, 16)
    data = bytes.fromhex(data_text)
    assert len(data) == 8
    current, speed, voltage, nibbles, crc = struct.unpack("<hhhBB", data)
    assert nibbles >> 4 == 0, "bits 52-55 must be zero"
    assert crc8_sae_j1850_bitwise(bytes([ident & 0xFF, ident >> 8]) + data[:7]) == crc
    return (float(stamp.strip("()")), ident, nibbles & 0x0F, current * 0.001, speed * 0.01,
            voltage * 0.001, crc)


@pytest.mark.slow
def test_can_logger_and_cantools_read_the_emulator(tmp_path: Path, ports: Ports,
                                                   procs: Processes) -> None:
    log = tmp_path / "bus.log"
    logger = subprocess.Popen(
        [sys.executable, "-m", "can.logger", "-i", "udp_multicast", "-c",
         "ff11::726f:7665:7268:696c", "--bus-kwargs", "hop_limit=0", f"port={ports.bus}",
         "-f", str(log)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    procs.procs.append(logger)  # type: ignore[arg-type]
    assert wait_for(lambda: log.exists(), 20.0)
    emu = procs.start("emulate", *ports.bus_args(), "--zenoh-port", str(ports.emulator_zenoh),
                      "--duration", "6")
    _, err = emu.communicate(timeout=90)  # it ends by itself after 6 simulated seconds
    assert emu.returncode == 0, err
    # 100 Hz per wheel, in simulated time (the receive times depend on the machine's load).
    assert "2400 telemetry frames" in err, err[-300:]
    logger.send_signal(signal.SIGINT)
    logger.wait(20)
    lines = [ln for ln in log.read_text().splitlines() if ln.strip()]
    motor = [ln for ln in lines if ln.split()[2][:3] in ("201", "202", "203", "204")]

    # Independent decoder: every frame valid, each wheel's counters continuous. The logger
    # was on the bus before the first frame; SIGINT may cut the last frames it had queued.
    by_id: dict[int, list[int]] = {}
    for ln in motor:
        _, ident, counter, *_ = _independent_decode(ln)
        by_id.setdefault(ident, []).append(counter)
    assert sorted(by_id) == [0x201, 0x202, 0x203, 0x204]
    for ident, counters in by_id.items():
        assert 500 <= len(counters) <= 600, (hex(ident), len(counters))
        assert counters[0] == 0, hex(ident)  # from the very first frame
        assert all((b - a) % 16 == 1 for a, b in zip(counters, counters[1:])), hex(ident)

    # cantools on our DBC decodes the same values.
    decoded = subprocess.run([sys.executable, "-m", "cantools", "decode", "--single-line",
                              str(DBC)], input="\n".join(motor[:40]) + "\n",
                             capture_output=True, text=True, timeout=60,
                             env=dict(os.environ))
    assert decoded.returncode == 0, decoded.stderr
    out_lines = [ln for ln in decoded.stdout.splitlines() if "MotorTelemetry" in ln]
    assert len(out_lines) == 40
    import re

    for ln, out in zip(motor[:40], out_lines):
        _, ident, counter, current, speed, voltage, crc = _independent_decode(ln)
        fields = dict(re.findall(r"(\w+): (-?[\d.e+-]+)", out.split("::", 1)[1]))
        assert out.split("::")[1].strip().startswith(f"MotorTelemetry{ident - 0x200}(")
        assert float(fields["ArmatureCurrent"]) == pytest.approx(current, abs=1e-9)
        assert float(fields["WheelSpeed"]) == pytest.approx(speed, abs=1e-9)
        assert float(fields["ArmatureVoltage"]) == pytest.approx(voltage, abs=1e-9)
        assert int(fields["AliveCounter"]) == counter and int(fields["Crc"]) == crc
