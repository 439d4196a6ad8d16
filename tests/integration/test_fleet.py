"""The fleet transport with real processes on loopback: uplink, fleet monitor, routers, partition.

Each test starts its own processes on ports private to it and counts only its own traffic.
"""

from __future__ import annotations

import json
import signal
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from ground_station.fleet_core import owner_of
from protocols.alerts import AlertKind, AlertRecord, AlertState, from_json
from protocols.downlink import decode_batch
from protocols.fleet_net import FleetNet, open_fleet_session
from protocols.telemetry import motor_telemetry_id
from tests.integration.conftest import Ports, Processes, free_tcp_port, run_cli, wait_for
from tests.integration.scenario_end_to_end import MavlinkListener

pytestmark = [pytest.mark.integration, pytest.mark.slow]


def _ep(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


def _records(path: Path) -> list[AlertRecord]:
    if not path.exists():
        return []
    return [from_json(line) for line in path.read_text().splitlines() if line.strip()]


def _confirmed_short(path: Path, rover: str) -> list[AlertRecord]:
    return [r for r in _records(path) if r.rover == rover and r.kind is AlertKind.SHORT_CIRCUIT
            and r.state is AlertState.CONFIRMED]


def _calibrated(session: Any, rover: str) -> bool:
    """Whether the ground station watching ``rover`` has learnt all four motors."""
    for reply in session.get(f"rover/{rover}/state", timeout=0.5):
        if reply.ok is not None:
            wheels = json.loads(reply.ok.payload.to_string())["wheels"]
            return len(wheels) == 4 and all(w["status"] not in (None, "calibrating")
                                            for w in wheels.values())
    return False


class SysidListener(MavlinkListener):
    """The MAVLink stand-in, also noting which system sent each STATUSTEXT."""

    def _run(self) -> None:
        self.texts_by_sysid: list[tuple[int, str]] = []
        while not self._stop.is_set():
            try:
                data = self.sock.recv(65535)
            except (TimeoutError, OSError):
                continue
            for msg in self.mav.parse_buffer(data) or []:
                if msg.get_type() == "STATUSTEXT":
                    self.texts_by_sysid.append((int(msg.get_srcSystem()), str(msg.text)))
                elif msg.get_type() == "HEARTBEAT":
                    self.heartbeats.append(msg)


class BatchSink:
    """Collects decoded batches of ``rover/<id>/can`` from a zenoh session (test side)."""

    def __init__(self, session: Any, key: str) -> None:
        self.batches: list[Any] = []
        self._lock = threading.Lock()
        self.sub = session.declare_subscriber(key, self._on)

    def _on(self, sample: Any) -> None:
        decoded = decode_batch(sample.payload.to_bytes())
        with self._lock:
            self.batches.append(decoded)

    def snapshot(self) -> list[Any]:
        with self._lock:
            return list(self.batches)


def test_uplink_batches_a_bus_with_the_sender_timestamps(ports: Ports, procs: Processes) -> None:
    listen = free_tcp_port()
    session = open_fleet_session(FleetNet(listen=(_ep(listen),)), "test")
    try:
        sink = BatchSink(session, "rover/rover1/can")
        procs.start("emulate", *ports.bus_args(), "--no-control", "--quiet", "--seed", "1")
        up = procs.start("uplink", *ports.bus_args(), "--zenoh-connect", _ep(listen),
                         "--quiet")
        assert wait_for(lambda: len(sink.snapshot()) >= 60, 20.0), up.stderr
        rc, _, err = procs.stop(up)
        assert rc == 0, err
    finally:
        session.close()
    batches = sink.snapshot()
    assert all(b.error is None for b in batches)
    seqs = [b.batch.seq for b in batches]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))
    frames = [f for b in batches for f in b.batch.frames]
    ids = {f.arbitration_id for f in frames}
    assert {motor_telemetry_id(w) for w in (1, 2, 3, 4)} <= ids
    stamps = [f.t_us for f in frames]
    assert stamps == sorted(stamps)
    # the batching rule: a batch closes at 20 ms of frame time or 256 frames (how many frames
    # that is depends on how the bus delivered them, which a loaded machine bunches)
    for b in batches:
        t_us = [f.t_us for f in b.batch.frames]
        assert len(t_us) <= 256 and t_us[-1] - t_us[0] <= 20_000
    assert len(frames) / len(batches) >= 2  # batches, not one frame each


def test_link_cap_drops_whole_batches_oldest_first_and_marks_them(ports: Ports,
                                                                  procs: Processes) -> None:
    listen = free_tcp_port()
    session = open_fleet_session(FleetNet(listen=(_ep(listen),)), "test")
    try:
        sink = BatchSink(session, "rover/rover1/can")
        # ~170 bytes per 20 ms batch = ~68 kbit/s offered on a 24 kbit/s link
        emu = procs.start("emulate", *ports.bus_args(), "--uplink", "--no-control", "--quiet",
                          "--zenoh-connect", _ep(listen), "--link",
                          "latency=30ms,jitter=5ms,rate=24kbit,queue=100ms",
                          "--link-seed", "5")
        assert wait_for(lambda: len(sink.snapshot()) >= 40, 20.0), emu.stderr
        rc, _, err = procs.stop(emu)
        assert rc == 0, err
    finally:
        session.close()
    batches = [b.batch for b in sink.snapshot()]
    seqs = [b.seq for b in batches]
    assert seqs == sorted(seqs)                       # in order
    gaps = sum(b - a - 1 for a, b in zip(seqs, seqs[1:]))
    assert gaps > 0
    # every missing batch was dropped by the uplink and accounted for in the next one
    assert batches[-1].dropped_batches - batches[0].dropped_batches == gaps
    for a, b in zip(batches, batches[1:]):
        assert b.gap == (b.seq - a.seq > 1)


def test_fleet_monitor_watches_every_rover_with_its_own_sysid(
        tmp_path: Path, ports: Ports, procs: Processes) -> None:
    alerts = tmp_path / "alerts.jsonl"
    mav = SysidListener(ports.mavlink)
    try:
        mon = procs.start("monitor", "--from", "zenoh", "--zenoh-port", str(ports.monitor_zenoh),
                          "--mavlink", f"udpout:127.0.0.1:{ports.mavlink}", "--alerts",
                          str(alerts), "--quiet")
        emu = procs.start("emulate", "--rovers", "3", "--zenoh-port", str(ports.emulator_zenoh),
                          "--zenoh-connect", _ep(ports.monitor_zenoh), "--quiet", "--seed", "4")
        assert wait_for(lambda: {int(h.get_srcSystem()) for h in mav.heartbeats} >= {1, 2, 3},
                        20.0), mon.stderr
        # the motors learnt (2 s of telemetry), then a short on rover 3
        probe = open_fleet_session(FleetNet(connect=(_ep(ports.monitor_zenoh),)), "test")
        try:
            assert wait_for(lambda: _calibrated(probe, "rover3"), 10.0, poll_s=0.2)
        finally:
            probe.close()
        inj = run_cli("inject", "--rover", "rover3", "--wheel", "2", "--model", "B", "--ratio",
                      "0.3", "--zenoh-port", str(ports.emulator_zenoh))
        assert inj.returncode == 0, inj.stderr
        assert wait_for(lambda: bool(_confirmed_short(alerts, "rover3")), 10.0)
        rc, _, err = procs.stop(emu)
        assert rc == 0, err
        # a rover that stops publishing is not forgotten: every one is reported lost
        assert wait_for(lambda: {r.rover for r in _records(alerts)
                                 if r.kind is AlertKind.TELEMETRY_LOST} == {
                                     "rover1", "rover2", "rover3"}, 10.0)
        rc, _, err = procs.stop(mon)
        assert rc == 0, err
    finally:
        mav.close()
    shorts = [r for r in _records(alerts) if r.kind is AlertKind.SHORT_CIRCUIT]
    assert {(r.rover, r.wheel) for r in shorts} == {("rover3", 2)}
    assert {sysid for sysid, text in mav.texts_by_sysid if "short circuit" in text} == {3}
    assert {sysid for sysid, text in mav.texts_by_sysid if "telemetry lost" in text} == {1, 2, 3}


def test_chained_routers_and_a_late_joiner_gets_the_current_alerts(
        tmp_path: Path, procs: Processes) -> None:
    import zenoh
    import zenoh.ext

    pa, pb = free_tcp_port(), free_tcp_port()
    alerts = tmp_path / "alerts.jsonl"
    procs.start("router", "--zenoh-listen", _ep(pa), "--quiet")
    procs.start("router", "--zenoh-listen", _ep(pb), "--zenoh-connect", _ep(pa), "--quiet")
    mon = procs.start("monitor", "--from", "zenoh", "--zenoh-mode", "client", "--zenoh-connect",
                      _ep(pb), "--mavlink", "none", "--alerts", str(alerts), "--quiet")
    procs.start("emulate", "--rovers", "2", "--zenoh-mode", "client", "--zenoh-connect",
                _ep(pa), "--fault", "wheel=4,model=A,ratio=0.3,at=3", "--quiet")
    assert wait_for(lambda: bool(_confirmed_short(alerts, "rover1")), 25.0), mon.stderr
    late = open_fleet_session(FleetNet(mode="client", connect=(_ep(pa),)), "late joiner")
    got: list[AlertRecord] = []
    try:
        sub = zenoh.ext.declare_advanced_subscriber(
            late, "rover/*/alert", lambda s: got.append(from_json(s.payload.to_string())),
            history=zenoh.ext.HistoryConfig(detect_late_publishers=True, max_samples=32))
        assert wait_for(lambda: any(r.rover == "rover1" and r.state is AlertState.CONFIRMED
                                    for r in got), 10.0)
        replies = list(late.get("rover/rover1/state", timeout=5.0))
        state = json.loads(replies[0].ok.payload.to_string())
        assert state["rover"] == "rover1" and state["sysid"] == 1
        assert state["wheels"]["4"]["short_state"] == "confirmed"
        sub.undeclare()
    finally:
        late.close()


def test_two_monitors_share_the_fleet_and_take_over_a_dead_one(
        tmp_path: Path, procs: Processes) -> None:
    import zenoh

    router = free_tcp_port()
    control = free_tcp_port()
    rovers = [f"rover{k}" for k in range(1, 5)]
    owners = {r: owner_of(r, ["north", "south"]) for r in rovers}
    assert set(owners.values()) == {"north", "south"}
    victim = next(r for r in rovers if owners[r] == "south")
    files = {m: tmp_path / f"{m}.jsonl" for m in ("north", "south")}
    procs.start("router", "--zenoh-listen", _ep(router), "--quiet")
    mons = {m: procs.start("monitor", "--from", "zenoh", "--zenoh-mode", "client",
                           "--zenoh-connect", _ep(router), "--fleet-member", m, "--mavlink",
                           "none", "--alerts", str(files[m]), "--quiet")
            for m in ("north", "south")}
    procs.start("emulate", "--rovers", "4", "--zenoh-listen", _ep(control), "--zenoh-connect",
                _ep(router), "--quiet", "--seed", "2")
    session = open_fleet_session(FleetNet(mode="client", connect=(_ep(router),)), "test")

    since: dict[str, float] = {}

    def watched() -> dict[str, str]:
        out = {}
        for reply in session.get("rover/*/state", timeout=0.5, target=zenoh.QueryTarget.ALL):
            if reply.ok is not None:
                body = json.loads(reply.ok.payload.to_string())
                out[body["rover"]] = body["member"]
                since[body["rover"]] = body["watched_since_t"]
        return out

    try:
        assert wait_for(lambda: watched() == owners, 20.0, poll_s=0.2)
        t_kill = time.time()
        mons["south"].send_signal(signal.SIGKILL)
        mons["south"].communicate(timeout=10)
        # every rover watched again by the survivor, from telemetry sent within 2 s of the
        # kill (the rovers' own timestamps, same host clock)
        assert wait_for(lambda: watched() == {r: "north" for r in rovers}, 15.0, poll_s=0.1)
        taken = [r for r in rovers if owners[r] == "south"]
        assert all(since[r] - t_kill <= 2.0 for r in taken), (since, t_kill)
        # the survivor re-learns the motors, then a short on a rover of the dead one
        assert wait_for(lambda: _calibrated(session, victim), 10.0, poll_s=0.2)
        inj = run_cli("inject", "--rover", victim, "--wheel", "1", "--model", "B", "--ratio",
                      "0.3", "--zenoh-port", str(control))
        assert inj.returncode == 0, inj.stderr
        assert wait_for(lambda: bool(_confirmed_short(files["north"], victim)), 10.0)
    finally:
        session.close()
    rc, _, err = procs.stop(mons["north"])
    assert rc == 0, err
    assert not _records(files["south"]) or all(r.rover != victim or r.kind is not
                                               AlertKind.SHORT_CIRCUIT
                                               for r in _records(files["south"]))


def test_router_admits_only_clients_with_a_listed_password(tmp_path: Path,
                                                           procs: Processes) -> None:
    from protocols.zenoh_config import UserPassword

    port = free_tcp_port()
    users = tmp_path / "users.txt"
    users.write_text("rover:s3cret\nground:0ther\n")
    router = procs.start("router", "--zenoh-listen", _ep(port), "--zenoh-users", str(users),
                         "--quiet")

    def client(user: str, password: str) -> Any:
        net = FleetNet(mode="client", connect=(_ep(port),), auth=UserPassword(user, password))
        return open_fleet_session(net, user)

    ground = client("ground", "0ther")
    got: list[bytes] = []
    intruder_got: list[bytes] = []
    try:
        ground.declare_subscriber("rover/*/can", lambda s: got.append(s.payload.to_bytes()))
        rover = client("rover", "s3cret")
        try:
            assert wait_for(lambda: (rover.put("rover/r1/can", b"ok") or bool(got)), 10.0)
        finally:
            rover.close()
        # a wrong password opens a session that never gets data, nor delivers any
        try:
            intruder = client("rover", "guess")
        except Exception:  # zenoh may also refuse to open it outright
            intruder = None
        if intruder is not None:
            try:
                intruder.declare_subscriber("rover/*/can",
                                            lambda s: intruder_got.append(s.payload.to_bytes()))
                for _ in range(20):
                    intruder.put("rover/r1/can", b"forged")
                late = client("rover", "s3cret")
                try:
                    assert wait_for(lambda: (late.put("rover/r1/can", b"again") or
                                             b"again" in got), 10.0)
                finally:
                    late.close()
            finally:
                intruder.close()
    finally:
        ground.close()
    assert b"forged" not in got and intruder_got == []
    rc, _, err = procs.stop(router)
    assert rc == 0, err
