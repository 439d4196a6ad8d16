"""``rover-hil demo``: the whole product in one command, end to end, on loopback.

It starts ``rover-hil emulate`` and ``rover-hil monitor`` as separate OS processes on the
default loopback CAN bus, waits until both are alive (their zenoh liveliness tokens), injects
a short through ``rover-hil inject`` about five seconds in, shows each wheel's telemetry and
detection state live, and reports the alert with its end-to-end latency from the injection's
acknowledgement to the alert arriving over MAVLink (the monitor sends to UDP 14550 for any
ground-station program and to a private port the demo listens on) and over zenoh. Everything
is stopped cleanly at the end. Exit 0 only if the confirmed alert named the injected wheel.

The emulator's control channel is closed by default; the demo reads the session credential
the emulator writes for its user (:func:`protocols.zenoh_config.find_session_credentials`),
as ``rover-hil inject`` does. Latencies are measured on one clock: the demo's own monotonic
receive times of the injection's acknowledgement and of each alert.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from protocols.alerts import AlertKind, AlertState, from_json
from protocols.bus import DEFAULT_CHANNEL
from protocols.keys import RoverKeys
from protocols.zenoh_config import (
    EMULATOR_PORT,
    MONITOR_PORT,
    UserPassword,
    loopback_config,
    open_session,
    read_credentials_file,
    session_credentials_path,
)

DEMO_GROUP = DEFAULT_CHANNEL  # the bus group of protocols.bus


class DemoError(Exception):
    """Something the demo needs is missing or went wrong; the message says what."""


@dataclass
class Arrivals:
    """What the demo has seen, written by the receiver threads (guarded by ``lock``)."""

    lock: threading.Lock = field(default_factory=threading.Lock)
    health: dict[int, dict[str, Any]] = field(default_factory=dict)
    zenoh_alerts: list[tuple[float, Any]] = field(default_factory=list)
    mavlink_texts: list[tuple[float, int, str]] = field(default_factory=list)
    #: STATUSTEXT chunks of long texts, by their MAVLink 2 ``id``
    mavlink_chunks: dict[int, dict[int, str]] = field(default_factory=dict)
    emulator_alive: bool = False
    monitor_alive: bool = False


def _udp_port_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def _tcp_port_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _command() -> list[str]:
    return [sys.executable, "-m", "rover_hil"]


def _mavlink_listener(sock: socket.socket, arrivals: Arrivals, stop: threading.Event) -> None:
    from pymavlink.dialects.v20 import common as mavlink2

    mav = mavlink2.MAVLink(None)
    mav.robust_parsing = True
    sock.settimeout(0.1)
    while not stop.is_set():
        try:
            data = sock.recv(65535)
        except TimeoutError:
            continue
        except OSError:
            return
        now = time.monotonic()
        try:
            messages = mav.parse_buffer(data) or []
        except Exception:  # a malformed datagram is ignored, never fatal
            continue
        for msg in messages:
            if msg.get_type() == "STATUSTEXT":
                with arrivals.lock:
                    text_id = int(getattr(msg, "id", 0) or 0)
                    if text_id:
                        chunks = arrivals.mavlink_chunks.setdefault(text_id, {})
                        chunks[int(msg.chunk_seq)] = str(msg.text)
                        if int(msg.chunk_seq) == 0:
                            arrivals.mavlink_texts.append((now, int(msg.severity), f"#{text_id}"))
                    else:
                        arrivals.mavlink_texts.append((now, int(msg.severity), str(msg.text)))


def add_arguments(parser: argparse.ArgumentParser, verb: str) -> None:
    parser.add_argument("--wheel", type=int, default=2, choices=(1, 2, 3, 4),
                        help="wheel to short (default 2)")
    parser.add_argument("--model", default="B", type=str.upper, choices=("A", "B"),
                        help="short-circuit model (default B)")
    parser.add_argument("--ratio", type=float, default=0.3,
                        help="shorted fraction of the winding, 0..1 (default 0.3)")
    parser.add_argument("--inject-at", type=float, default=5.0, metavar="S",
                        help="seconds after both processes are up (default 5)")
    parser.add_argument("--timeout", type=float, default=10.0, metavar="S",
                        help="seconds to wait for the alert after injection (default 10)")
    parser.add_argument("--rover", default="demo", help="rover id (default demo)")
    parser.add_argument("--mavlink-port", type=int, default=14550,
                        help="UDP port a ground-station program listens on (default 14550)")
    parser.add_argument("--zenoh-port", type=int, default=EMULATOR_PORT,
                        help=f"emulator's zenoh port (default {EMULATOR_PORT})")
    parser.add_argument("--monitor-zenoh-port", type=int, default=MONITOR_PORT,
                        help=f"monitor's zenoh port (default {MONITOR_PORT})")
    parser.add_argument("-c", "--channel", default=DEMO_GROUP,
                        help="udp_multicast group of the loopback CAN bus")
    parser.add_argument("--bus-port", type=int, default=43113,
                        help="udp_multicast port of the loopback CAN bus (default 43113)")
    parser.add_argument("--out", type=Path, default=None,
                        help="keep the emulator's CAN log and the alerts in this folder")
    parser.add_argument("--no-view", action="store_true", help="plain lines, no live table")


def _check_ratio(ratio: float) -> None:
    if not (0.0 <= ratio < 1.0):
        raise DemoError(f"--ratio must be in [0, 1), got {ratio}")


def _preflight(args: argparse.Namespace) -> None:
    _check_ratio(args.ratio)
    if not (math.isfinite(args.timeout) and args.timeout > 0):
        raise DemoError(f"--timeout must be a number of seconds > 0, got {args.timeout:g}")
    if not (math.isfinite(args.inject_at) and args.inject_at >= 0):
        raise DemoError(f"--inject-at must be a number of seconds >= 0, got {args.inject_at:g}")
    if not _tcp_port_free(args.zenoh_port):
        raise DemoError(f"port {args.zenoh_port} is taken (another emulator running? "
                        "stop it or pass --zenoh-port)")
    if not _tcp_port_free(args.monitor_zenoh_port):
        raise DemoError(f"port {args.monitor_zenoh_port} is taken (another monitor running? "
                        "stop it or pass --monitor-zenoh-port)")


def _render(arrivals: Arrivals, phase: str) -> Any:
    from rich.table import Table

    table = Table(title=f"rover-hil demo: {phase}", expand=False)
    for col in ("wheel", "current A", "speed rad/s", "voltage V", "residual V", "state",
                "model", "ratio"):
        table.add_column(col, justify="right")
    with arrivals.lock:
        health = dict(arrivals.health)
    for wheel in (1, 2, 3, 4):
        h = health.get(wheel, {})

        def f(key: str, fmt: str, h: dict[str, Any] = h) -> str:
            v = h.get(key)
            return format(v, fmt) if isinstance(v, (int, float)) else "-"

        table.add_row(str(wheel), f("current_a", ".3f"), f("speed_rad_s", ".2f"),
                      f("voltage_v", ".2f"), f("residual_v", "+.3f"),
                      str(h.get("state", "-")), str(h.get("model") or "-"), f("ratio", ".2f"))
    return table


def _stop(proc: subprocess.Popen[bytes] | None, name: str, timeout_s: float = 5.0) -> int | None:
    if proc is None:
        return None
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(2.0)
            print(f"warning: {name} did not stop on SIGINT and was killed", file=sys.stderr)
    return proc.returncode


def run(args: argparse.Namespace) -> int:
    _preflight(args)
    if args.mavlink_port != 0 and not _udp_port_free(args.mavlink_port):
        listening = True  # a ground-station program already listens there: good
    else:
        listening = False
    keys = RoverKeys(args.rover)
    demo_port = _free_udp_port()
    out_dir: Path | None = args.out
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
    bus = ["-i", "udp_multicast", "-c", args.channel, "--bus-kwargs", f"port={args.bus_port}",
           "--bus-kwargs", "hop_limit=0"]
    emulate_cmd = _command() + ["emulate", *bus, "--rover", args.rover,
                                "--zenoh-port", str(args.zenoh_port), "--quiet"]
    monitor_cmd = _command() + ["monitor", *bus, "--rover", args.rover,
                                "--zenoh-port", str(args.monitor_zenoh_port),
                                "--mavlink", f"udpout:127.0.0.1:{demo_port}", "--quiet"]
    if args.mavlink_port:
        monitor_cmd += ["--mavlink", f"udpout:127.0.0.1:{args.mavlink_port}"]
    if out_dir is not None:
        emulate_cmd += ["--log", str(out_dir / "emulator.log")]
        monitor_cmd += ["--alerts", str(out_dir / "alerts.jsonl"),
                        "--log", str(out_dir / "monitor.log")]

    arrivals = Arrivals()
    stop = threading.Event()
    mav_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    mav_sock.bind(("127.0.0.1", demo_port))
    mav_thread = threading.Thread(target=_mavlink_listener, args=(mav_sock, arrivals, stop),
                                  daemon=True)
    mav_thread.start()

    emulator: subprocess.Popen[bytes] | None = None
    monitor: subprocess.Popen[bytes] | None = None
    sessions: list[Any] = []
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    try:
        def on_alert(sample: Any) -> None:
            now = time.monotonic()
            try:
                record = from_json(bytes(sample.payload.to_bytes()))
            except Exception:
                return
            with arrivals.lock:
                arrivals.zenoh_alerts.append((now, record))

        def on_health(sample: Any) -> None:
            try:
                payload = json.loads(bytes(sample.payload.to_bytes()))
                wheel = int(str(sample.key_expr).split("/")[3])
            except Exception:
                return
            with arrivals.lock:
                arrivals.health[wheel] = payload

        def on_alive(sample: Any) -> None:
            key = str(sample.key_expr)
            alive = str(sample.kind).endswith("PUT")
            with arrivals.lock:
                if key == keys.alive_emulator:
                    arrivals.emulator_alive = alive
                elif key == keys.alive_monitor:
                    arrivals.monitor_alive = alive

        emulator = subprocess.Popen(emulate_cmd, env=env, stdout=subprocess.DEVNULL,
                                    stderr=subprocess.PIPE)
        deadline = time.monotonic() + 15.0
        auth = _wait_for_credential(emulator, args.zenoh_port, deadline)
        emu_session = open_session(
            loopback_config(connect_ports=(args.zenoh_port,), auth=auth),
            "demo zenoh session to the emulator")
        sessions.append(emu_session)
        mon_session = open_session(loopback_config(connect_ports=(args.monitor_zenoh_port,)),
                                   "demo zenoh session to the monitor")
        sessions.append(mon_session)
        subs = [
            mon_session.declare_subscriber(keys.alert, on_alert),
            mon_session.declare_subscriber(keys.all_wheel_health, on_health),
            mon_session.liveliness().declare_subscriber(keys.alive_all, on_alive, history=True),
            emu_session.liveliness().declare_subscriber(keys.alive_all, on_alive, history=True),
        ]
        monitor = subprocess.Popen(monitor_cmd, env=env, stdout=subprocess.DEVNULL,
                                   stderr=subprocess.PIPE)
        while time.monotonic() < deadline:
            for proc, name in ((emulator, "emulator"), (monitor, "monitor")):
                if proc.poll() is not None:
                    raise DemoError(f"{name} stopped at start: {_last_error(proc)}")
            with arrivals.lock:
                up = (arrivals.emulator_alive and arrivals.monitor_alive
                      and len(arrivals.health) == 4)
            if up:
                break
            time.sleep(0.05)
        else:
            raise DemoError("emulator and monitor did not both come up within 15 s")

        result = _drive(args, arrivals, auth, keys)
        del subs
    finally:
        stop.set()
        rc_m = _stop(monitor, "monitor")
        rc_e = _stop(emulator, "emulator")
        for session in sessions:
            session.close()
        mav_sock.close()
    ok, lines = result
    for line in lines:
        print(line)
    if rc_e not in (0, None) or rc_m not in (0, None):
        print(f"warning: emulator exited {rc_e}, monitor exited {rc_m}", file=sys.stderr)
    if args.mavlink_port and not listening:
        print(f"note: nothing was listening on UDP {args.mavlink_port}; start QGroundControl or "
              f"`mavproxy.py --master udpin:127.0.0.1:{args.mavlink_port}` to see the alerts")
    return 0 if ok else 1


def first_after(events: list[tuple[float, Any]], t_ack: float,
                keep: Any) -> tuple[float, Any] | None:
    """The first ``(t, event)`` received at or after ``t_ack`` (same monotonic clock, s) that
    ``keep`` accepts; so a latency ``t - t_ack`` is never negative, and an alert raised before
    the injection is never taken for its detection."""
    return next(((at, e) for at, e in events if at >= t_ack and keep(e)), None)


def _short_in(record: Any, state: AlertState) -> bool:
    return bool(record.kind is AlertKind.SHORT_CIRCUIT and record.state is state)


def _last_error(proc: subprocess.Popen[bytes]) -> str:
    err = (proc.stderr.read() if proc.stderr else b"").decode(errors="replace")
    lines = err.strip().splitlines()
    return lines[-1] if lines else f"exit {proc.returncode}"


def _wait_for_credential(emulator: subprocess.Popen[bytes], port: int,
                         deadline: float) -> UserPassword:
    """The session credential the emulator process writes for its control port."""
    path = session_credentials_path(port)
    expected_user = f"emulator-{emulator.pid}"
    while time.monotonic() < deadline:
        if emulator.poll() is not None:
            raise DemoError(f"emulator stopped at start: {_last_error(emulator)}")
        if path.is_file():
            try:
                auth = read_credentials_file(path)
            except Exception:  # being written: try again
                auth = None
            if auth is not None and auth.user == expected_user:
                return auth
        time.sleep(0.02)
    raise DemoError(f"the emulator wrote no session credential to {path} within 15 s")


def _drive(args: argparse.Namespace, arrivals: Arrivals, auth: UserPassword,
           keys: RoverKeys) -> tuple[bool, list[str]]:
    """Wait, inject, watch; return (alert named the right wheel, report lines)."""
    from rich.console import Console
    from rich.live import Live

    console = Console(stderr=True)
    live_view = not args.no_view and console.is_terminal
    t_up = time.monotonic()
    from emulator.cli_control import send_request
    from protocols.control import InjectRequest, ShortCircuitModel

    request = InjectRequest(args.wheel, ShortCircuitModel(args.model), args.ratio)
    t_ack: float | None = None
    inject_s = 0.0
    confirmed_z: tuple[float, Any] | None = None
    confirmed_m: tuple[float, int, str] | None = None
    suspected_z: tuple[float, Any] | None = None
    last_print = 0.0

    def poll() -> None:
        nonlocal confirmed_z, confirmed_m, suspected_z
        with arrivals.lock:
            zs = list(arrivals.zenoh_alerts)
            ms = list(arrivals.mavlink_texts)
        if t_ack is None:
            return
        if suspected_z is None:
            suspected_z = first_after(zs, t_ack, lambda r: _short_in(r, AlertState.SUSPECTED))
        if confirmed_z is None:
            confirmed_z = first_after(zs, t_ack, lambda r: _short_in(r, AlertState.CONFIRMED))
        for at, sev, text in ms:
            if text.startswith("#"):  # a chunked text: join what has arrived of it
                with arrivals.lock:
                    chunks = dict(arrivals.mavlink_chunks.get(int(text[1:]), {}))
                text = "".join(chunks[k] for k in sorted(chunks))
            if (confirmed_m is None and sev <= 2 and "short" in text.lower()
                    and t_ack is not None and at >= t_ack):
                confirmed_m = (at, sev, text)

    def phase() -> str:
        now = time.monotonic()
        if t_ack is None:
            return f"healthy, injecting wheel {args.wheel} model {args.model} " \
                   f"{args.ratio:.0%} in {max(0.0, t_up + args.inject_at - now):.1f} s"
        return f"injected wheel {args.wheel} model {args.model} {args.ratio:.0%} " \
               f"{now - t_ack:.1f} s ago"

    def loop(update: Any) -> None:
        nonlocal t_ack, inject_s, last_print
        while True:
            now = time.monotonic()
            if t_ack is None and now >= t_up + args.inject_at:
                t0 = time.monotonic()
                reply = send_request(request, rover_id=args.rover, port=args.zenoh_port,
                                     auth=auth, timeout_s=10.0)
                if not reply.ok:
                    raise DemoError(f"inject failed: {reply.error}")
                t_ack = time.monotonic()
                inject_s = t_ack - t0
            poll()
            update(phase())
            if t_ack is not None and confirmed_z is not None and confirmed_m is not None:
                return
            if t_ack is not None and now - t_ack > args.timeout:
                return
            time.sleep(0.05)

    if live_view:
        with Live(_render(arrivals, "starting"), console=console, refresh_per_second=10) as lv:
            loop(lambda p: lv.update(_render(arrivals, p)))
    else:
        def plain(p: str) -> None:
            nonlocal last_print
            now = time.monotonic()
            if now - last_print >= 1.0:
                last_print = now
                with arrivals.lock:
                    h = dict(arrivals.health)
                cells = "  ".join(
                    f"W{w} {h.get(w, {}).get('current_a', float('nan')):.3f}A "
                    f"{h.get(w, {}).get('state', '-')}" for w in (1, 2, 3, 4))
                console.print(f"{p} | {cells}", highlight=False)
        loop(plain)

    lines: list[str] = []
    ok = False
    if t_ack is None:
        return False, ["error: the fault was never injected"]
    lines.append(f"injected: wheel {args.wheel}, model {args.model}, ratio {args.ratio:.2f} "
                 f"(acknowledged {inject_s:.3f} s after the request)")
    if suspected_z is not None:
        lines.append(f"suspected over zenoh   {suspected_z[0] - t_ack:7.3f} s after the ack: "
                     f"{suspected_z[1].headline()}")
    if confirmed_z is not None:
        rec = confirmed_z[1]
        lines.append(f"confirmed over zenoh   {confirmed_z[0] - t_ack:7.3f} s after the ack: "
                     f"{rec.headline()}")
        ok = rec.wheel == args.wheel
        if not ok:
            lines.append(f"WRONG WHEEL: the alert names wheel {rec.wheel}, "
                         f"the fault is on wheel {args.wheel}")
    else:
        lines.append(f"no confirmed short-circuit alert over zenoh within {args.timeout:g} s")
    if confirmed_m is not None:
        lines.append(f"confirmed over MAVLink {confirmed_m[0] - t_ack:7.3f} s after the ack: "
                     f"STATUSTEXT severity {confirmed_m[1]} \"{confirmed_m[2]}\"")
        ok = ok and (f"W{args.wheel}" in confirmed_m[2] or f"wheel {args.wheel}" in confirmed_m[2])
    else:
        lines.append(f"no CRITICAL STATUSTEXT over MAVLink within {args.timeout:g} s")
        ok = False
    lines.append("result: PASS, the alert named the right wheel" if ok else "result: FAIL")
    return ok, lines
