"""How large a fleet one ``monitor --from zenoh`` process keeps up with.

For each fleet size N, a publisher process sends N rovers' downlink batches (20 ms each, 100 Hz
per wheel, each wheel's MotorThermal at 10 Hz, status and pose: 460 frames/s per rover) in real
time to a real ``rover-hil monitor --from zenoh --mavlink none`` process on loopback, for
``--seconds`` seconds. The telemetry is
rendered beforehand by the fleet emulator core (8 distinct rovers, replicated to N with their
own ids and sequence numbers: the detector's cost does not depend on the values), so the
publisher's own cost is only copying and putting batches. The monitor keeps up when it
processed every frame sent and lost no batch; its CPU use (user + system over wall time)
shows how close it is to its limit (about 15 us of CPU per frame at 250-350 rovers, all the
monitor's threads and zenoh included).

    python benchmarks/bench_fleet.py --sizes 10,40,80,100,120 --seconds 10
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import re
import signal
import socket
import struct
import subprocess
import sys
import time
from typing import Any

TEMPLATES = 8
PERIOD_S = 0.02  # the uplink's default batch (--batch-ms)


#: --latency: template rover 1 (so every 8th rover) gets a Model B 30 % short on wheel 1 here
SHORT_AT_S = 4.0


def render(seconds: float, short_template: int | None = None,
           short_at_s: float = SHORT_AT_S) -> list[list[bytes]]:
    """Per template rover, the payload of every batch (base time 0, seq 0); template rover
    ``short_template`` (if any) gets a Model B 30 % short on wheel 1 at ``short_at_s``."""
    from emulator.fleet_runtime import FleetEmulatorCore, rover_ids
    from emulator.mission import resolve_mission
    from protocols.downlink import Batch, Frame, encode_batch

    core = FleetEmulatorCore(rover_ids(TEMPLATES), resolve_mission("patrol"), seed=0)
    slots: list[list[bytes]] = [[] for _ in range(TEMPLATES)]
    n_slots = int(round(seconds / PERIOD_S))
    for k in range(n_slots):
        if short_template is not None and abs(k * PERIOD_S - short_at_s) < PERIOD_S / 2:
            core.core(core.ids[short_template]).inject(1, "B", 0.3)
        pairs = core.advance_to((k + 1) * PERIOD_S)
        per: dict[int, list[Frame]] = {i: [] for i in range(TEMPLATES)}
        for i, f in pairs:
            per[i].append(Frame(round(f.t_s * 1e6), f.arbitration_id, f.data))
        for i in range(TEMPLATES):
            slots[i].append(encode_batch(Batch(0, tuple(per[i]))))
    return slots


def publish(port: int, n: int, slots: list[list[bytes]], start_wall: float,
            sent: mp.Value, ramp_s: float = 0.0) -> None:  # type: ignore[valid-type]
    import zenoh

    from protocols.fleet_net import FleetNet, open_fleet_session

    session = open_fleet_session(FleetNet(connect=(f"tcp/127.0.0.1:{port}",)), "publisher")
    pubs = [session.declare_publisher(f"rover/bench{r + 1}/can",
                                      congestion_control=zenoh.CongestionControl.BLOCK,
                                      reliability=zenoh.Reliability.RELIABLE)
            for r in range(n)]
    while time.time() < start_wall:
        time.sleep(0.001)
    t0_us = int(start_wall * 1e6)
    frames = 0
    for k in range(len(slots[0])):
        due = start_wall + (k + 1) * PERIOD_S
        delay = due - time.time()
        if delay > 0:
            time.sleep(delay)
        for r, pub in enumerate(pubs):
            if k * PERIOD_S < ramp_s * r / n:
                continue  # (--ramp: rover r joins the fleet r/n of the ramp after the start)
            payload = bytearray(slots[r % TEMPLATES][k])
            base_us = struct.unpack_from("<Q", payload, 16)[0]
            struct.pack_into("<I", payload, 4, k)
            struct.pack_into("<Q", payload, 16, t0_us + base_us)
            frames += struct.unpack_from("<H", payload, 2)[0]
            pub.put(bytes(payload))
    sent.value = frames
    time.sleep(0.5)
    for pub in pubs:
        pub.undeclare()
    session.close()


def listen_alerts(port: int, conn: Any, stop: Any) -> None:
    """Every ``rover/*/alert`` sample with its receive time (wall clock), sent on ``conn``
    once ``stop`` is set."""
    from protocols.fleet_net import FleetNet, open_fleet_session

    alerts: list[tuple[float, bytes]] = []
    session = open_fleet_session(FleetNet(connect=(f"tcp/127.0.0.1:{port}",)), "alerts")
    session.declare_subscriber("rover/*/alert", lambda sample: alerts.append(
        (time.time(), sample.payload.to_bytes())))
    stop.wait()
    time.sleep(0.2)
    conn.send(list(alerts))
    session.close()


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_listening(port: int, mon: subprocess.Popen[str], timeout_s: float = 60.0) -> None:
    """Until the monitor's zenoh session accepts connections on ``port``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if mon.poll() is not None:
            raise SystemExit(f"the monitor exited: {mon.stderr.read() if mon.stderr else ''}")
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.05)
    raise SystemExit(f"the monitor did not listen on port {port} within {timeout_s:g} s")


def cpu_s(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` so far (Linux /proc)."""
    with open(f"/proc/{pid}/stat") as fh:
        fields = fh.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def run_size(n: int, seconds: float, slots: list[list[bytes]],
             latency: bool = False, alerts_path: str | None = None,
             mavlink: bool = False, ramp_s: float = 0.0) -> dict[str, float]:
    port = free_port()
    extra = [] if alerts_path is None else ["--alerts", f"{alerts_path}.{n}"]
    # (MAVLink to a loopback UDP port nobody reads: what the monitor does for a ground station
    # that is not running)
    extra += ["--mavlink", f"udpout:127.0.0.1:{free_udp_port()}" if mavlink else "none"]
    mon = subprocess.Popen([sys.executable, "-m", "rover_hil", "monitor", "--from", "zenoh",
                            "--zenoh-port", str(port), *extra],
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                           env=dict(os.environ, PYTHONUNBUFFERED="1"))
    wait_listening(port, mon)  # the monitor imports, loads its kernels, opens its session
    time.sleep(0.5)  # and declares its subscriber
    sent = mp.Value("q", 0)
    start_wall = time.time() + 1.0
    pub = mp.get_context("fork").Process(target=publish,
                                         args=(port, n, slots, start_wall, sent, ramp_s))
    pub.start()
    listener = None
    if latency:
        # (in a process of its own: a zenoh session in this one would hang the next fork)
        parent_end, child_end = mp.get_context("fork").Pipe()
        stop = mp.get_context("fork").Event()
        listener = mp.get_context("fork").Process(target=listen_alerts,
                                                  args=(port, child_end, stop))
        listener.start()
    while time.time() < start_wall:
        time.sleep(0.001)
    cpu0, t0 = cpu_s(mon.pid), time.monotonic()
    pub.join(seconds + 60)
    time.sleep(2.0)  # let the monitor drain what is in flight
    cpu1, t1 = cpu_s(mon.pid), time.monotonic()
    delays = []
    if listener is not None:
        from protocols.alerts import AlertKind, from_json

        stop.set()
        alerts = parent_end.recv()
        listener.join(30)
        for rx_s, payload in alerts:
            record = from_json(payload)
            if record.kind is AlertKind.SHORT_CIRCUIT:
                # the record's time is its frame's (the sender's clock: this host's wall clock)
                delays.append(rx_s - record.t)
    mon.send_signal(signal.SIGINT)
    _, err = mon.communicate(timeout=60)
    found = list(re.finditer(r"fleet: (\d+) rovers .*?; (\d+) frames, (\d+) batches, "
                             r"(\d+) lost", err))
    m = found[-1] if found else None  # the final summary
    if m is None:
        raise SystemExit(f"no summary from the monitor:\n{err}")
    out: dict[str, float] = {
        "rovers": n, "seen": int(m.group(1)), "sent": int(sent.value),
        "processed": int(m.group(2)), "lost_batches": int(m.group(4)),
        "cpu": (cpu1 - cpu0) / (t1 - t0), "cpu_s": cpu1 - cpu0}
    if latency:
        delays.sort()
        out["alerts"] = len(delays)
        if delays:
            out["p50_ms"] = delays[len(delays) // 2] * 1e3
            out["p99_ms"] = delays[min(len(delays) - 1, int(0.99 * len(delays)))] * 1e3
            out["max_ms"] = delays[-1] * 1e3
    return out


def main(argv: list[str] | None = None) -> int:
    global PERIOD_S  # (render and publish read it; the publisher is forked after it is set)
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="10,40,80,100,120")
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--batch-ms", type=float, default=PERIOD_S * 1000,
                        help="sender time per downlink batch (the uplink's --batch-ms)")
    parser.add_argument("--latency", action="store_true",
                        help=f"every 8th rover gets a short at {SHORT_AT_S:g} s; report how "
                             "long its alerts took from their frame to a zenoh subscriber")
    parser.add_argument("--mavlink", action="store_true",
                        help="the monitor's MAVLink outputs on (to a loopback UDP port nobody "
                             "reads), as by default; without it --mavlink none")
    parser.add_argument("--ramp", type=float, default=0.0, metavar="S",
                        help="rovers join one after another over the first S seconds (default "
                             "0: all at once, the worst case)")
    parser.add_argument("--alerts", metavar="PREFIX",
                        help="the monitor's alert records to PREFIX.<rovers> (what it raised)")
    args = parser.parse_args(argv)
    PERIOD_S = args.batch_ms / 1000.0
    sizes = [int(s) for s in args.sizes.split(",")]
    t = time.perf_counter()
    slots = render(args.seconds, 0 if args.latency else None)
    print(f"rendered {TEMPLATES} rovers x {args.seconds:g} s in {time.perf_counter() - t:.1f} s"
          f" ({args.batch_ms:g} ms batches)", flush=True)
    print(f"{'rovers':>6} {'frames/s':>9} {'sent':>8} {'processed':>9} {'lost':>5} "
          f"{'monitor CPU':>11} {'us/frame':>8} {'keeps up':>8}")
    for n in sizes:
        r = run_size(n, args.seconds, slots, latency=args.latency, alerts_path=args.alerts,
                     mavlink=args.mavlink, ramp_s=args.ramp)
        ok = r["processed"] == r["sent"] and r["lost_batches"] == 0 and r["seen"] == n
        print(f"{n:>6} {r['sent'] / args.seconds:>9.0f} {r['sent']:>8} {r['processed']:>9} "
              f"{r['lost_batches']:>5} {r['cpu'] * 100:>10.0f}% "
              f"{r['cpu_s'] / max(r['processed'], 1) * 1e6:>8.1f} {'yes' if ok else 'no':>8}",
              flush=True)
        if args.latency:
            print(f"       short-circuit alerts: {r['alerts']:.0f}"
                  + (f", frame to subscriber p50 {r['p50_ms']:.0f} ms, p99 {r['p99_ms']:.0f} "
                     f"ms, max {r['max_ms']:.0f} ms" if r["alerts"] else ""), flush=True)
    print("us/frame: monitor CPU seconds (all its threads, zenoh included) per frame "
          "processed; one core keeps up with about 1e6 / (us/frame x 460) rovers. 'monitor "
          "CPU' is its share of one core over the run: below 100 % while falling behind means "
          "other load took the rest.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
