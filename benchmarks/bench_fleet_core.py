"""The fleet ground station's core in memory: CPU per frame of ``FleetCore.on_payloads``.

N rovers of the fleet emulator core (patrol mission) are rendered for ``--seconds`` seconds in
20 ms downlink batches (``--batch-ms``), then fed to one
:class:`~ground_station.fleet_core.FleetCore` in time order, K batches of each rover at a time
(``--waiting K``, default 1), as ``monitor --from zenoh`` does without zenoh. The kernels are
loaded first (``warm_up``). Reported: process CPU per frame over the first half (the wheels'
first frames and the detectors' learning) and the second (steady driving).

    python benchmarks/bench_fleet_core.py --rovers 40 --seconds 8
"""

from __future__ import annotations

import argparse
import sys
import time

T0_S = 1.8e9


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rovers", type=int, default=40)
    parser.add_argument("--seconds", type=float, default=8.0)
    parser.add_argument("--batch-ms", type=float, default=20.0,
                        help="downlink batch period (default 20 ms, the uplink's)")
    parser.add_argument("--waiting", type=int, default=1, metavar="K",
                        help="batches of a rover found waiting together, handed to the core in "
                             "one on_payloads call, as by a monitor K batches behind "
                             "(default 1)")
    args = parser.parse_args(argv)
    from emulator.fleet_runtime import FleetEmulatorCore, rover_ids
    from emulator.mission import resolve_mission
    from ground_station.fleet_core import FleetCore
    from ground_station.warmup import warm_up
    from protocols.downlink import Frame, Uplink, encode_batch

    fleet = FleetEmulatorCore(rover_ids(args.rovers), resolve_mission("patrol"), seed=4)
    uplinks = [Uplink() for _ in range(args.rovers)]
    payloads: list[tuple[str, bytes, float]] = []
    while fleet.t_s < args.seconds - 1e-9:
        per: dict[int, list[Frame]] = {}
        for k, f in fleet.advance_to(fleet.t_s + args.batch_ms / 1e3):
            per.setdefault(k, []).append(Frame(round((T0_S + f.t_s) * 1e6), f.arbitration_id,
                                               f.data))
        for k, frames in sorted(per.items()):
            payloads.append((fleet.ids[k], encode_batch(uplinks[k].seal(frames)),
                             T0_S + fleet.t_s))
    warm_up()
    core = FleetCore()
    half = len(payloads) // 2
    rows = []
    for name, part in (("first half", payloads[:half]), ("second half", payloads[half:])):
        before = core.frames()
        t = time.process_time()
        for at in range(0, len(part), args.rovers * args.waiting):
            waiting: dict[str, list[bytes]] = {}
            for rover_id, payload, _ in part[at:at + args.rovers * args.waiting]:
                waiting.setdefault(rover_id, []).append(payload)
            now_s = part[min(len(part), at + args.rovers * args.waiting) - 1][2]
            for rover_id, got in waiting.items():
                core.on_payloads(rover_id, got, now_s)
        cpu = time.process_time() - t
        frames = core.frames() - before
        rows.append((name, frames, cpu / frames * 1e6))
    print(f"{args.rovers} rovers x {args.seconds:g} s, {len(payloads)} batches of "
          f"{args.batch_ms:g} ms, {args.waiting} of a rover at a time")
    for name, frames, us in rows:
        print(f"{name:>12}: {frames:>8} frames, {us:6.2f} us of CPU per frame")
    return 0


if __name__ == "__main__":
    sys.exit(main())
