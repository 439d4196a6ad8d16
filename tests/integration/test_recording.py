"""Recordings that crash or fail: real processes, a real SIGKILL, a real full disk.

* SIGKILL during ``emulate --log`` in every format offered for live recording: every frame the
  emulator sent more than 1 s before the kill is in the file.
* A disk that fills (a 64 KiB tmpfs) under ``monitor --log`` and ``emulate --log``: both keep
  running, the monitor raises ``recording_failed`` naming the file and the error, and a short
  injected after the disk filled is still confirmed.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import can
import pytest

from protocols.alerts import AlertKind, AlertState, from_json
from protocols.bus import BusConfig, open_bus, recv_safe
from protocols.recording import LIVE_SUFFIXES
from tests.integration.conftest import Ports, Processes, wait_for

pytestmark = [pytest.mark.integration, pytest.mark.slow]

RUN_S = 3.0
def _read_tolerant(path: Path) -> list[tuple[int, bytes]]:
    """(arbitration_id, data) of every frame up to the first unreadable record."""
    frames: list[tuple[int, bytes]] = []
    try:
        for msg in can.LogReader(str(path)):
            frames.append((msg.arbitration_id, bytes(msg.data)))
    except Exception:  # a record cut by the kill: what came before it counts
        pass
    return frames


def test_sigkill_loses_at_most_the_last_second_in_every_live_format(
        tmp_path: Path, procs: Processes) -> None:
    runs = {}
    for suffix in LIVE_SUFFIXES:
        ports = Ports()
        log = tmp_path / f"emulator{suffix}"
        bus = open_bus(BusConfig(bus_kwargs=(("port", ports.bus), ("hop_limit", 0))))
        emu = procs.start("emulate", *ports.bus_args(), "--no-control", "--quiet",
                          "--log", str(log))
        runs[suffix] = (log, bus, emu, [])
    try:
        # Hear what each emulator sends, with our own receive clock.
        deadline = time.monotonic() + 30.0
        started: float | None = None
        while time.monotonic() < deadline:
            for _, bus, _, heard in runs.values():
                msg = recv_safe(bus, 0.0)
                while msg is not None:
                    heard.append((time.monotonic(), msg.arbitration_id, bytes(msg.data)))
                    msg = recv_safe(bus, 0.0)
            if started is None and all(heard for *_, heard in runs.values()):
                started = time.monotonic()
            if started is not None and time.monotonic() - started >= RUN_S:
                break
            time.sleep(0.005)
        assert started is not None, "not every emulator came up"
        t_kill = time.monotonic()
        for _, _, emu, _ in runs.values():
            os.kill(emu.pid, signal.SIGKILL)
        for _, _, emu, _ in runs.values():
            emu.wait(timeout=10)
    finally:
        for _, bus, _, _ in runs.values():
            bus.shutdown()
    for suffix, (log, _, _, heard) in runs.items():
        kept = set(_read_tolerant(log))
        old = [(ident, data) for t, ident, data in heard if t <= t_kill - 1.0]
        assert len(old) > 400, suffix
        missing = [f for f in old if f not in kept]
        assert not missing, f"{suffix}: {len(missing)} of {len(old)} older frames lost"
    # No orphan temporary files beside the logs.
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        f"emulator{s}" for s in LIVE_SUFFIXES)


@pytest.fixture
def tiny_disk(tmp_path: Path) -> object:
    mount_point = tmp_path / "tiny"
    mount_point.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mount_point)],
                          capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here: {done.stderr.strip() or done.returncode}")
    try:
        yield mount_point
    finally:
        subprocess.run(["umount", "-l", str(mount_point)], capture_output=True)


def test_a_full_disk_stops_the_recording_not_the_detection(
        tmp_path: Path, tiny_disk: Path, ports: Ports, procs: Processes) -> None:
    alerts = tmp_path / "alerts.jsonl"  # not on the small disk
    mon_log = tiny_disk / "monitor.log"
    mon = procs.start("monitor", *ports.bus_args(), "--zenoh-port", "0", "--mavlink", "none",
                      "--alerts", str(alerts), "--log", str(mon_log), "--quiet")
    time.sleep(1.0)  # the monitor's socket is up
    emu = procs.start("emulate", *ports.bus_args(), "--no-control", "--quiet",
                      "--log", str(tiny_disk / "emulator.log"),
                      "--fault", "wheel=2,model=B,ratio=0.3,at=4")

    def records() -> list:
        if not alerts.exists():
            return []
        return [from_json(line) for line in alerts.read_text().splitlines() if line.strip()]

    def confirmed_short() -> bool:
        return any(r.kind is AlertKind.SHORT_CIRCUIT and r.state is AlertState.CONFIRMED
                   for r in records())

    assert wait_for(confirmed_short, 30.0), records()
    assert emu.poll() is None and mon.poll() is None  # both still running
    rc_e, _, err_e = procs.stop(emu)
    rc_m, _, err_m = procs.stop(mon)
    assert rc_e == 0 and rc_m == 0, (err_e, err_m)
    assert "Traceback" not in err_e + err_m
    assert "emulator.log stopped" in err_e and "No space left on device" in err_e
    failed = [r for r in records() if r.kind is AlertKind.RECORDING_FAILED]
    assert len(failed) == 1 and failed[0].wheel is None
    assert str(mon_log) in failed[0].detail and "ENOSPC" in failed[0].detail
    short = next(r for r in records() if r.kind is AlertKind.SHORT_CIRCUIT
                 and r.state is AlertState.CONFIRMED)
    assert short.wheel == 2 and short.t > failed[0].t  # found after the disk filled
    # What was recorded before the disk filled is readable.
    assert len(_read_tolerant(mon_log)) > 100
