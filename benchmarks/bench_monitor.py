"""Monitor pipeline and replay speed, beside filterpy on the same machine in the same run.

Builds a recording with the emulator core (as fast as it can, ``--seconds`` of simulated
driving at ``--rate`` Hz per wheel, a Model B short on wheel 2 halfway), writes it as .log
and .blf, then measures:

* replay frames/s end to end (``rover-hil replay``'s function: read + check + detect), per
  format, beside a bare ``can.LogReader`` loop over the same file in the same run (in-process
  timing; the ratio is replay's speed as a fraction of the bare reading);
* the same as whole processes (``rover-hil replay FILE`` against ``python -c`` with the bare
  loop), start-up included, as the replay goal is set;
* the per-frame cost of the pipeline alone (decode, check, detect) on frames in memory, frame
  by frame (``on_frame``) and in batches (``on_batch``, what replay uses);
* filterpy ``KalmanFilter.predict() + update()`` per call on a 1-state filter, the unit the
  paper's baseline spends per sample.

Usage: ``python benchmarks/bench_monitor.py [--seconds 120] [--rate 100] [--repeats 3]``.
Prints a table; makes no assertions.
"""

from __future__ import annotations

import argparse
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import can
import numpy as np

from emulator.faults import FaultModel, Schedule, ShortCircuitFault
from emulator.mission import builtin_mission
from emulator.runtime import EmulatorCore
from emulator.sim import RoverSim
from ground_station.cli_replay import replay
from ground_station.fastlog import FrameBatch
from ground_station.pipeline import MonitorPipeline


def make_recording(path: Path, seconds: float, rate_hz: float) -> int:
    fault = ShortCircuitFault(2, FaultModel.B, 0.3, Schedule(onset_s=seconds / 2))
    sim = RoverSim(mission=builtin_mission("patrol"), faults=[fault],
                   rng=np.random.default_rng(1))
    core = EmulatorCore(sim, "rover1", rate_hz=rate_hz, rng=np.random.default_rng(2))
    writer = can.Logger(str(path))
    t0 = 1.8e9
    n = 0
    t = 0.0
    while t < seconds:
        t = min(seconds, t + 1.0)
        for f in core.advance_to(t):
            writer.on_message_received(can.Message(
                timestamp=t0 + f.t_s, arbitration_id=f.arbitration_id, data=f.data,
                is_extended_id=False, is_rx=False))
            n += 1
    writer.stop()
    return n


def whole_process(cmd: list[str]) -> None:
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def best_of(repeats: int, fn):  # type: ignore[no-untyped-def]
    best = float("inf")
    result = None
    for _ in range(repeats):
        start = time.perf_counter()
        result = fn()
        best = min(best, time.perf_counter() - start)
    return best, result


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=120.0)
    ap.add_argument("--rate", type=float, default=100.0)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    print(f"python {platform.python_version()} on {platform.machine()}, "
          f"{args.seconds:g} s of driving at {args.rate:g} Hz per wheel, best of {args.repeats}")
    with tempfile.TemporaryDirectory() as tmp:
        rows = []
        ratios: list[tuple[str, float]] = []
        msgs: list[can.Message] = []
        for suffix in (".log", ".blf"):
            path = Path(tmp) / f"run{suffix}"
            n = make_recording(path, args.seconds, args.rate)
            dt, result = best_of(args.repeats, lambda p=path: replay(p))
            rows.append((f"replay {suffix} (read+check+detect)", n / dt, 1e6 * dt / n))

            def bare_read(p: Path = path) -> int:
                return sum(1 for _ in can.LogReader(str(p)))

            dt_read, _ = best_of(args.repeats, bare_read)
            rows.append((f"bare can.LogReader loop {suffix}", n / dt_read, 1e6 * dt_read / n))
            ratios.append((suffix + " in-process", dt_read / dt))
            # Whole processes, start-up included: `rover-hil replay` against a bare loop.
            dt_proc, _ = best_of(args.repeats, lambda p=path: whole_process(
                [sys.executable, "-m", "rover_hil", "replay", str(p), "--no-progress"]))
            rows.append((f"process: rover-hil replay {suffix}", n / dt_proc, 1e6 * dt_proc / n))
            dt_proc_read, _ = best_of(args.repeats, lambda p=path: whole_process(
                [sys.executable, "-c", "import can, sys; "
                 "print(sum(1 for _ in can.LogReader(sys.argv[1])))", str(p)]))
            rows.append((f"process: bare can.LogReader loop {suffix}", n / dt_proc_read,
                         1e6 * dt_proc_read / n))
            ratios.append((suffix + " whole processes", dt_proc_read / dt_proc))
            if suffix == ".log":
                msgs = list(can.LogReader(str(path)))
                alerts = [r.headline() for r in result.alerts]
        def pipeline_only() -> None:
            p = MonitorPipeline("rover1")
            for m in msgs:
                p.on_frame(m.timestamp, m.arbitration_id, m.data)

        dt, _ = best_of(args.repeats, pipeline_only)
        rows.append(("pipeline in memory, frame by frame", len(msgs) / dt,
                     1e6 * dt / len(msgs)))
        batches = [FrameBatch.from_messages(msgs[k:k + 8192]) for k in range(0, len(msgs), 8192)]
        MonitorPipeline("rover1").on_batch(batches[0])  # the kernels loaded

        def pipeline_batches() -> None:
            p = MonitorPipeline("rover1")
            for b in batches:
                p.on_batch(b)

        dt, _ = best_of(args.repeats, pipeline_batches)
        rows.append(("pipeline in memory, batches of 8192", len(msgs) / dt,
                     1e6 * dt / len(msgs)))

        from filterpy.kalman import KalmanFilter

        kf = KalmanFilter(dim_x=1, dim_z=1)
        kf.F = np.array([[0.99]])
        kf.B = np.array([[0.01]])
        kf.H = np.array([[1.0]])
        kf.Q *= 1e-4
        kf.R *= 2.5e-3
        zs = np.random.default_rng(0).normal(15.0, 0.05, size=20000)

        def filterpy_run() -> None:
            for z in zs:
                kf.predict(u=np.array([[1.0]]))
                kf.update(z)

        dt, _ = best_of(args.repeats, filterpy_run)
        rows.append(("filterpy KalmanFilter predict+update", len(zs) / dt, 1e6 * dt / len(zs)))
    print(f"{'what':42s} {'per second':>12s} {'us each':>9s}")
    for name, per_s, us in rows:
        print(f"{name:42s} {per_s:12,.0f} {us:9.2f}")
    for suffix, ratio in ratios:
        print(f"replay speed / bare can.LogReader speed, {suffix}: {ratio:.2f}x")
    print("goals: live >= 8,900 frames/s (saturated 1 Mbit/s CAN), replay >= 50,000 frames/s")
    print("alerts in the recording:", "; ".join(alerts) or "none")


if __name__ == "__main__":
    main()
