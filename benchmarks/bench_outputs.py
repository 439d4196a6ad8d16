"""Cost of the monitor's outputs per frame: Foxglove channels and DroneCAN decoding.

Over frames of a simulated patrol (8 s, a short on wheel 2 at 6 s), best of ``--repeats``
runs, process time (``time.process_time``, so other load on the machine counts less):

* pipeline        ``MonitorPipeline.on_frame`` alone
* + adapter       with a :class:`FoxgloveAdapter` observer building every message (pure)
* + mcap          with a :class:`FoxgloveSink` writing an MCAP file
* dronecan        ``DronecanSource.on_frame`` over the same samples as esc.Status frames
                  (3 frames per sample; reported per esc.Status)

Run: ``python benchmarks/bench_outputs.py [--repeats R]``.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from emulator.faults import FaultModel, Schedule, ShortCircuitFault
from emulator.mission import builtin_mission
from emulator.runtime import EmulatorCore
from emulator.sim import RoverSim
from ground_station.pipeline import MonitorPipeline

T0 = 1.8e9


def _frames() -> list:
    fault = ShortCircuitFault(2, FaultModel.B, 0.3, Schedule(onset_s=6.0))
    sim = RoverSim(mission=builtin_mission("patrol"), faults=[fault],
                   rng=np.random.default_rng(11))
    return EmulatorCore(sim, "rover1", rng=np.random.default_rng(12)).advance_to(8.0)


def _best(run: Callable[[], int], repeats: int) -> tuple[float, int]:
    best = float("inf")
    n = 0
    for _ in range(repeats):
        t = time.process_time()
        n = run()
        best = min(best, time.process_time() - t)
    return best, n


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    frames = _frames()

    def pipeline(observers: list) -> int:
        p = MonitorPipeline("rover1", observers=observers)
        for f in frames:
            p.on_frame(T0 + f.t_s, f.arbitration_id, f.data)
        return len(frames)

    rows = [("pipeline", _best(lambda: pipeline([]), args.repeats))]
    from ground_station.foxglove_out import FoxgloveAdapter, FoxgloveSink

    def adapter() -> int:
        a = FoxgloveAdapter("rover1")
        return pipeline([a.messages])

    rows.append(("+ adapter", _best(adapter, args.repeats)))
    with tempfile.TemporaryDirectory() as tmp:
        def mcap() -> int:
            with FoxgloveSink("rover1", mcap_path=Path(tmp) / "run.mcap") as sink:
                return pipeline([sink])

        rows.append(("+ mcap", _best(mcap, args.repeats)))

    import dronecan

    from ground_station.dronecan_in import DronecanSource
    from protocols.dronecan import RoverDronecan, encode
    from protocols.telemetry import MOTOR_TELEMETRY_IDS, decode_motor_telemetry_fast

    esc_frames = []
    for k, f in enumerate(fr for fr in frames if fr.arbitration_id in MOTOR_TELEMETRY_IDS):
        s = decode_motor_telemetry_fast(f.arbitration_id, f.data, verify=False)
        status = dronecan.uavcan.equipment.esc.Status(
            error_count=0, voltage=12.0, current=s.voltage_v * s.current_a / 12.0,
            temperature=298.0, rpm=round(s.speed_rad_s * 9.549), esc_index=int(s.wheel) - 1,
            power_rating_pct=round(abs(s.voltage_v) / 12.0 * 100))
        esc_frames += [(T0 + f.t_s, cid, data) for cid, data in
                       encode(dronecan, status, source_node_id=42, transfer_id=k)]

    def source() -> int:
        src = DronecanSource(MonitorPipeline("rover1"), RoverDronecan(), dronecan)
        for t, cid, data in esc_frames:
            src.on_frame(t, cid, data)
        return len(esc_frames) // 3

    rows.append(("dronecan", _best(source, args.repeats)))
    print(f"{len(frames)} frames; best of {args.repeats}, process time")
    for name, (seconds, n) in rows:
        print(f"  {name:10s} {n / seconds:10,.0f} /s   {seconds / n * 1e6:7.1f} us each")


if __name__ == "__main__":
    main()
