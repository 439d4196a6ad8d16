"""The emulator as a real process: control over zenoh, logs that survive SIGTERM."""

from __future__ import annotations

import json
import signal
from pathlib import Path

import can
import pytest

from protocols.alerts import AlertKind, AlertState, from_json
from protocols.checker import FrameChecker, Verdict
from protocols.telemetry import MOTOR_TELEMETRY_IDS, decode_motor_telemetry
from tests.integration.conftest import Ports, Processes, run_cli, wait_for, wait_status

pytestmark = pytest.mark.integration


@pytest.mark.slow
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


@pytest.mark.slow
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


def test_mavlink_inject_failure_when_enabled(ports: Ports, procs: Processes,
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("MAVLINK20", "1")  # for this test only, not for the ones after it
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


def _udp_port_bound(port: int) -> bool:
    """Whether some UDP socket on this machine is bound to ``port`` (Linux /proc)."""
    needle = f":{port:04X}"
    for table in ("/proc/net/udp6", "/proc/net/udp"):
        try:
            with open(table) as f:
                next(f)
                if any(line.split()[1].endswith(needle) for line in f):
                    return True
        except OSError:
            continue
    return False


@pytest.mark.slow
def test_monitor_counts_bad_frames_and_never_dies(tmp_path: Path, ports: Ports,
                                                  procs: Processes) -> None:
    import socket
    import time

    from protocols.bus import BusConfig, open_bus
    from protocols.telemetry import encode_motor_telemetry

    alerts = tmp_path / "alerts.jsonl"
    mon = procs.start("monitor", *ports.bus_args(), "--zenoh-port", "0", "--mavlink", "none",
                      "--alerts", str(alerts))
    # Once the monitor's bus socket exists, the kernel queues every frame for it (4 MiB), so
    # nothing sent from then on is lost however slowly the monitor starts.
    assert wait_for(lambda: _udp_port_bound(ports.bus), 30.0), "monitor never opened its bus"
    bus = open_bus(BusConfig(bus_kwargs=(("port", ports.bus), ("hop_limit", 0))))
    try:
        # Its first status line comes once its bus is open: frames sent from now are heard.
        assert procs.wait_for_stderr(mon, "monitor: ", 60.0), "the monitor never started"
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
    assert "300 bad CRC" in summary and "30 wrong length" in summary
    assert "malformed datagrams" in summary
    records = [json.loads(line) for line in alerts.read_text().splitlines()]
    corrupt = [r for r in records if r["kind"] == "telemetry_corrupt"]
    assert corrupt and corrupt[0]["wheel"] == 2
    assert not [r for r in records if r["kind"] == "short_circuit"]


# -- closed by default: the session credential ---------------------------------------------------

#: a raw zenoh client: connects to the port given, asks for an inject, prints what came back
RAW_CLIENT = r"""
import json, sys, time, zenoh
port, user, password = int(sys.argv[1]), sys.argv[2], sys.argv[3]
conf = zenoh.Config()
for key, value in {"mode": "peer", "scouting/multicast/enabled": False,
                   "scouting/gossip/enabled": False, "scouting/delay": 0,
                   "listen/endpoints": [], "connect/endpoints": [f"tcp/127.0.0.1:{port}"]}.items():
    conf.insert_json5(key, json.dumps(value))
if user:
    conf.insert_json5("transport/auth/usrpwd/user", json.dumps(user))
    conf.insert_json5("transport/auth/usrpwd/password", json.dumps(password))
s = zenoh.open(conf)
deadline = time.monotonic() + 1.0  # a local peer that accepts us is there within ms
while not s.info.peers_zid() and time.monotonic() < deadline:
    time.sleep(0.01)
request = json.dumps({"op": "inject", "wheel": 1, "model": "B", "ratio": 0.5})
replies = [r for r in s.get("rover/rover1/control", payload=request, timeout=1.0)
           if r.ok is not None]
print(json.dumps({"peer": bool(s.info.peers_zid()), "replies": len(replies)}))
s.close()
"""


def _python_for(user: str) -> list[str] | None:
    """A Python interpreter ``user`` may run, with this environment's packages, or None."""
    import shutil
    import subprocess
    import sys

    runuser = shutil.which("runuser")
    if runuser is None:
        return None
    site = [p for p in sys.path if p.endswith("site-packages")]
    for exe in (sys.executable, f"/usr/bin/python{sys.version_info[0]}.{sys.version_info[1]}"):
        cmd = [runuser, "-u", user, "--", "env", f"PYTHONPATH={':'.join(site)}", exe]
        try:
            done = subprocess.run([*cmd, "-c", "import zenoh"], capture_output=True,
                                  timeout=30)
        except (OSError, subprocess.TimeoutExpired):
            continue
        if done.returncode == 0:
            return cmd
    return None


def _raw_inject(python: list[str], port: int, user: str = "", password: str = "") -> dict:
    import subprocess

    done = subprocess.run([*python, "-c", RAW_CLIENT, str(port), user, password],
                          capture_output=True, text=True, timeout=30)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


def _status_faults(port: int) -> list:
    """The emulator's faults, asked in-process as ``rover-hil status`` would."""
    from emulator.cli_control import send_request
    from protocols.control import StatusRequest
    from protocols.zenoh_config import find_session_credentials

    reply = send_request(StatusRequest(), port=port, auth=find_session_credentials(port))
    assert reply.ok and reply.status is not None
    return [f.to_dict() for f in reply.status.faults]


def _wait_emulator(port: int, timeout_s: float = 20.0) -> bool:
    """True once the emulator on ``port`` answers a status request (asked in-process)."""
    from emulator.cli_control import EmulatorUnreachable, send_request
    from protocols.control import StatusRequest
    from protocols.zenoh_config import find_session_credentials

    def answers() -> bool:
        try:
            return send_request(StatusRequest(), port=port, timeout_s=0.5,
                                auth=find_session_credentials(port)).ok
        except EmulatorUnreachable:
            return False

    return wait_for(answers, timeout_s, poll_s=0.05)


@pytest.mark.slow
def test_control_is_closed_by_default_to_other_accounts_and_to_clients_without_the_credential(
        ports: Ports, procs: Processes) -> None:
    import os
    import stat
    import sys

    from protocols.zenoh_config import read_credentials_file, session_credentials_path

    path = session_credentials_path(ports.emulator_zenoh)
    emu = procs.start("emulate", "-i", "virtual", "--zenoh-port", str(ports.emulator_zenoh))
    assert wait_status(ports), "the command line did not find the session credential"
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
    auth = read_credentials_file(path)
    assert auth.user == f"emulator-{emu.pid}"
    # the same account without the credential: refused; with it: served
    me = [sys.executable]
    assert _raw_inject(me, ports.emulator_zenoh) == {"peer": False, "replies": 0}
    assert _status_faults(ports.emulator_zenoh) == []
    nobody = _python_for("nobody") if os.geteuid() == 0 else None
    if nobody is not None:
        # another account cannot read the file, and without it is refused ...
        assert _raw_inject(nobody, ports.emulator_zenoh) == {"peer": False, "replies": 0}
        assert _status_faults(ports.emulator_zenoh) == []
        # ... while the same client as nobody, handed the credential, gets through
        assert _raw_inject(nobody, ports.emulator_zenoh, auth.user, auth.password) == {
            "peer": True, "replies": 1}
    else:
        assert _raw_inject(me, ports.emulator_zenoh, auth.user, auth.password)["replies"] == 1
    assert [f["wheel"] for f in _status_faults(ports.emulator_zenoh)] == [1]
    rc, _, err = procs.stop(emu)
    assert rc == 0, err
    assert f"session credential {path}" in err
    assert not path.exists()
    if nobody is None:
        pytest.skip("the other-account half needs root and a Python the account nobody can "
                    "run (runuser)")


# -- MAVSDK's Failure plugin -----------------------------------------------------------------


@pytest.mark.slow
def test_mavsdk_failure_plugin_injects_over_loopback(tmp_path: Path, ports: Ports,
                                                     procs: Processes) -> None:
    mavsdk = pytest.importorskip("mavsdk", reason="the mavsdk package is not installed")
    from mavsdk.plugins.failure.failure import (
        Failure,
        FailureError,
        FailureResult,
        FailureType,
        FailureUnit,
    )

    from tests.integration.conftest import free_udp_port

    mav_port = free_udp_port()
    alerts = tmp_path / "alerts.jsonl"
    mon = procs.start("monitor", *ports.bus_args(), "--zenoh-port", "0", "--mavlink", "none",
                      "--alerts", str(alerts))
    assert wait_for(lambda: _udp_port_bound(ports.bus), 30.0), "monitor never opened its bus"
    emu = procs.start("emulate", *ports.bus_args(), "--zenoh-port", str(ports.emulator_zenoh),
                      "--quiet", "--mavlink-inject", f"udpin:127.0.0.1:{mav_port}",
                      "--mavlink-insecure")
    assert _wait_emulator(ports.emulator_zenoh)
    sdk = mavsdk.Mavsdk(mavsdk.Configuration.create_with_component_type(
        mavsdk.ComponentType.GROUND_STATION))
    try:
        assert sdk.add_any_connection(f"udpout://127.0.0.1:{mav_port}") == \
            mavsdk.ConnectionResult.SUCCESS
        system = sdk.first_autopilot(10.0)  # needs our HEARTBEAT
        assert system is not None and system.get_system_id() == 1
        failure = Failure(system)
        assert failure.inject(FailureUnit.SYSTEM_MOTOR, FailureType.WRONG, 3) is \
            FailureResult.SUCCESS
        with pytest.raises(FailureError, match="UNSUPPORTED"):
            failure.inject(FailureUnit.SYSTEM_MOTOR, FailureType.STUCK, 3)
        faults = _status_faults(ports.emulator_zenoh)
        assert [(f["wheel"], f["model"], f["ratio"]) for f in faults] == [(3, "B", 0.3)]

        def confirmed() -> bool:  # ... and the monitor confirms it from the bus
            # The short may begin while the monitor still learns its baseline (the first 2 s
            # of telemetry); its model can then come with an `updated` record, which is the
            # confirmed alert re-reported (protocols/alerts.py).
            text = alerts.read_text() if alerts.exists() else ""
            return any(r.kind is AlertKind.SHORT_CIRCUIT and r.wheel == 3 and r.model == "B"
                       and r.state in (AlertState.CONFIRMED, AlertState.UPDATED)
                       for r in map(from_json, text.splitlines()))

        assert wait_for(confirmed, 30.0), "the monitor never confirmed the injected short"
        assert failure.inject(FailureUnit.SYSTEM_MOTOR, FailureType.OK, 3) is \
            FailureResult.SUCCESS
        assert _status_faults(ports.emulator_zenoh) == []
    finally:
        sdk.destroy()
    rc, _, err = procs.stop(emu)
    assert rc == 0, err
    rc, _, err = procs.stop(mon)
    assert rc == 0, err
