"""`monitor --foxglove`: a Foxglove websocket client gets live data on every channel.

Foxglove WebSocket protocol: the server sends ``serverInfo`` and ``advertise`` (JSON text), the
client sends ``subscribe``, messages arrive as binary frames: opcode 1, subscription id (u32 LE),
log time (u64 LE, ns), payload.
"""

from __future__ import annotations

import json
import signal
import struct
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from tests.integration.conftest import Ports, Processes, free_tcp_port

pytest.importorskip("foxglove")
ws_client = pytest.importorskip("websockets.sync.client")

pytestmark = [pytest.mark.integration, pytest.mark.slow]
#: the Foxglove WebSocket protocol; foxglove-sdk 0.30 speaks it under its newer name
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
ALERTS = "/rover/rover1/alerts"


def _connect(url: str, deadline_s: float) -> Any:
    deadline = time.monotonic() + deadline_s
    while True:
        try:
            return ws_client.connect(url, subprotocols=SUBPROTOCOLS, open_timeout=2)
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)


def _advertised(ws: Any, count: int) -> tuple[dict[str, Any] | None, dict[int, dict[str, Any]]]:
    info = None
    channels: dict[int, dict[str, Any]] = {}
    deadline = time.monotonic() + 10
    while (info is None or len(channels) < count) and time.monotonic() < deadline:
        msg = json.loads(ws.recv(timeout=5))
        if msg["op"] == "serverInfo":
            info = msg
        elif msg["op"] == "advertise":
            channels.update({c["id"]: c for c in msg["channels"]})
    return info, channels


def _receive_until(ws: Any, topic_of: dict[int, str], got: dict[str, dict[str, Any]],
                   done: Callable[[], bool], deadline_s: float) -> None:
    deadline = time.monotonic() + deadline_s
    while not done() and time.monotonic() < deadline:
        try:
            frame = ws.recv(timeout=1)
        except TimeoutError:
            continue
        if isinstance(frame, bytes) and frame[0] == 1:  # opcode 1: message data
            sub_id, _log_time_ns = struct.unpack_from("<IQ", frame, 1)
            got.setdefault(topic_of[sub_id], json.loads(frame[13:]))


def test_every_advertised_channel_gets_live_data(tmp_path: Path, ports: Ports,
                                                 procs: Processes) -> None:
    port = free_tcp_port()
    recording = tmp_path / "live.mcap"
    mon = procs.start("monitor", *ports.bus_args(), "--zenoh-port", "0", "--mavlink", "none",
                      "--quiet", "--foxglove", str(port), "--mcap", str(recording))
    with _connect(f"ws://127.0.0.1:{port}", 20.0) as ws:
        assert ws.subprotocol in SUBPROTOCOLS
        info, channels = _advertised(ws, 10)
        assert info is not None and "rover1" in info["name"]
        topics = {c["topic"] for c in channels.values()}
        assert topics == {f"/rover/rover1/wheel/{w}/{k}" for w in (1, 2, 3, 4)
                          for k in ("telemetry", "diagnosis")} | {"/rover/rover1/pose", ALERTS}
        assert all(c["encoding"] == "json" and c["schemaEncoding"] == "jsonschema"
                   for c in channels.values())
        topic_of = {k: c["topic"] for k, c in enumerate(channels.values())}
        ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": k, "channelId": c["id"]} for k, c in enumerate(channels.values())]}))

        emu = procs.start("emulate", *ports.bus_args(), "--no-control", "--quiet", "--seed", "3")
        got: dict[str, dict[str, Any]] = {}
        live = topics - {ALERTS}
        _receive_until(ws, topic_of, got, lambda: live <= set(got), 30.0)
        assert live <= set(got), f"no data on {sorted(live - set(got))}"
        assert got["/rover/rover1/wheel/2/telemetry"]["wheel"] == 2
        assert got["/rover/rover1/wheel/3/diagnosis"]["wheel"] == 3
        assert isinstance(got["/rover/rover1/pose"]["x_m"], float)

        # The emulator dies: telemetry_lost arrives on the alert log.
        emu.send_signal(signal.SIGKILL)
        emu.wait(10)
        _receive_until(ws, topic_of, got, lambda: ALERTS in got, 20.0)
        assert ALERTS in got, "no alert on the Foxglove log channel"
        assert "telemetry lost" in got[ALERTS]["message"] and got[ALERTS]["level"] in (3, 4)
    code, _out, err = procs.stop(mon)
    assert code == 0, err

    # --mcap recorded the same channels, the alert included.
    from mcap.reader import make_reader

    with recording.open("rb") as fh:
        recorded = {ch.topic for _s, ch, _m in make_reader(fh).iter_messages()}
    assert recorded == topics
