"""Emulator + monitor + a MAVLink receiver + a zenoh subscriber, all real, all on loopback.

One scenario, in order: healthy driving; a short injected from the command line is alerted on
both channels naming the right wheel; the emulator is SIGKILLed and the monitor says
``telemetry_lost`` (never ``short_circuit``); a restarted emulator clears it; the monitor's
recording replayed offline gives the same short-circuit alerts.

Not collected on its own (the file name does not start with ``test_``):
``tests/integration/test_loopback.py`` runs it in a network namespace of its own, where every
packet the scenario sends off loopback is counted, and only those.
"""

from __future__ import annotations

import signal
import socket
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from protocols.alerts import AlertKind, AlertRecord, AlertState, from_json
from protocols.keys import RoverKeys
from protocols.zenoh_config import loopback_config, open_session, wait_for_peer
from tests.integration.conftest import Ports, Processes, run_cli, wait_for, wait_status

pytestmark = pytest.mark.integration


class MavlinkListener:
    """A ground-station stand-in: STATUSTEXT and HEARTBEAT from UDP on 127.0.0.1."""

    def __init__(self, port: int) -> None:
        from pymavlink.dialects.v20 import common as mavlink2

        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.1)
        self.mav = mavlink2.MAVLink(None)
        self.mav.robust_parsing = True
        self.texts: list[tuple[int, str]] = []
        self.heartbeats: list[Any] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.sock.recv(65535)
            except (TimeoutError, OSError):
                continue
            for msg in self.mav.parse_buffer(data) or []:
                if msg.get_type() == "STATUSTEXT":
                    self.texts.append((int(msg.severity), str(msg.text)))
                elif msg.get_type() == "HEARTBEAT":
                    self.heartbeats.append(msg)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self.sock.close()


def _records(path: Path) -> list[AlertRecord]:
    if not path.exists():
        return []
    return [from_json(line) for line in path.read_text().splitlines() if line.strip()]


def _short(records: list[AlertRecord]) -> list[AlertRecord]:
    return [r for r in records if r.kind is AlertKind.SHORT_CIRCUIT]


def test_end_to_end_scenario(tmp_path: Path, ports: Ports, procs: Processes) -> None:
    keys = RoverKeys("rover1")
    mav = MavlinkListener(ports.mavlink)
    zenoh_alerts: list[AlertRecord] = []
    session = open_session(loopback_config(connect_ports=[ports.monitor_zenoh]))
    alerts_file = tmp_path / "alerts.jsonl"
    recording = tmp_path / "monitor.log"
    try:
        emu = procs.start("emulate", *ports.bus_args(), "--zenoh-port",
                          str(ports.emulator_zenoh), "--quiet", "--seed", "3")
        mon = procs.start("monitor", *ports.bus_args(), "--zenoh-port", str(ports.monitor_zenoh),
                          "--mavlink", f"udpout:127.0.0.1:{ports.mavlink}",
                          "--alerts", str(alerts_file), "--log", str(recording), "--quiet")
        sub = session.declare_subscriber(
            keys.alert, lambda s: zenoh_alerts.append(from_json(bytes(s.payload.to_bytes()))))
        assert wait_for_peer(session, 20.0), "monitor's zenoh endpoint never came up"
        assert wait_status(ports), "emulator never answered"
        assert wait_for(lambda: len(mav.heartbeats) >= 2, 20.0), "no MAVLink heartbeat"
        hb = mav.heartbeats[-1]
        assert hb.type == 10 and hb.get_srcComponent() == 1  # ground rover, component 1

        # Healthy driving past the detector's calibration: no alert at all.
        time.sleep(6.0)
        assert _short(_records(alerts_file)) == []

        done = run_cli("inject", "--zenoh-port", str(ports.emulator_zenoh), "--wheel", "2",
                       "--model", "B", "--ratio", "0.3")
        assert done.returncode == 0, done.stderr

        def confirmed(records: list[AlertRecord]) -> list[AlertRecord]:
            return [r for r in _short(records) if r.state is AlertState.CONFIRMED]

        assert wait_for(lambda: confirmed(zenoh_alerts) != [], 10.0), "no zenoh alert"
        assert wait_for(lambda: any(sev == 2 and "W2" in t for sev, t in mav.texts), 5.0), \
            f"no CRITICAL STATUSTEXT naming W2: {mav.texts}"
        alert = confirmed(zenoh_alerts)[0]
        assert alert.wheel == 2 and alert.model == "B"
        assert alert.ratio is not None and abs(alert.ratio - 0.3) < 0.1
        assert {r.wheel for r in _short(zenoh_alerts)} == {2}

        # The emulator dies: telemetry_lost on every wheel, and no new short anywhere.
        shorts_before_kill = len(_short(_records(alerts_file)))
        emu.send_signal(signal.SIGKILL)
        emu.wait(10)

        def lost_confirmed() -> set[int | None]:
            return {r.wheel for r in _records(alerts_file)
                    if r.kind is AlertKind.TELEMETRY_LOST and r.state is AlertState.CONFIRMED}

        assert wait_for(lambda: lost_confirmed() == {1, 2, 3, 4}, 10.0), _records(alerts_file)
        assert len(_short(_records(alerts_file))) == shorts_before_kill

        # Restart: telemetry resumes and the loss clears, still no short on a healthy wheel.
        emu2 = procs.start("emulate", *ports.bus_args(), "--zenoh-port",
                           str(ports.emulator_zenoh), "--quiet", "--seed", "4")

        def lost_cleared() -> set[int | None]:
            return {r.wheel for r in _records(alerts_file)
                    if r.kind is AlertKind.TELEMETRY_LOST and r.state is AlertState.CLEARED}

        assert wait_for(lambda: lost_cleared() == {1, 2, 3, 4}, 20.0), _records(alerts_file)
        time.sleep(3.0)
        live = _records(alerts_file)
        assert all(r.wheel == 2 for r in _short(live)), live
        rc, _, err = procs.stop(emu2)
        assert rc == 0, err
        rc, _, err = procs.stop(mon)
        assert rc == 0, err
        del sub
    finally:
        session.close()
        mav.close()

    # Replay the monitor's own recording: the same short-circuit alerts, to the bit (``seq``
    # aside: it also numbers telemetry_lost records, which live silence ticks time apart).
    replayed = tmp_path / "replayed.jsonl"
    done = run_cli("replay", str(recording), "--alerts", str(replayed), timeout=120)
    assert done.returncode == 0, done.stderr
    live_short = [dict(r.to_dict(), seq=0) for r in _short(_records(alerts_file))]
    replay_short = [dict(r.to_dict(), seq=0) for r in _short(_records(replayed))]
    assert live_short == replay_short and live_short

