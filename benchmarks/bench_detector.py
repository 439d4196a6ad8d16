"""Detector cost and detection quality, measured on this machine in one run.

Timing (always): microseconds per update of the default :class:`WheelDetector` (one sample
through the compiled kernel of :class:`DetectorBank`), of the pure-Python detector it was
transliterated from (the tests' oracle), of :meth:`DetectorBank.run` over a batch of 1,000
channels (a fleet's wheels, one compiled call), of :meth:`RoverFdi.on_sample` (detector +
lifecycle), of filterpy's ``KalmanFilter.predict()`` +
``update()`` (the paper's filter, :class:`PaperSpeedFilter`) and of the vectorised paper
filter per sample, all on the same synthetic telemetry.

Quality (``--quality``): a seeded Monte Carlo over synthetic wheels (``tests/ground_station/
synth.py``: exact ZOH motor, PI speed loop or open loop, load roughness, +-26 % load steps,
sensor noise 0.5-2x nominal drawn per run): Model A and B shorts at several ratios (detection
rate, delay after onset, model right 1 s after onset, ratio error) and healthy runs with load
steps, slopes, heating and noise (false alarms per wheel-hour, counted as short-circuit alert
episodes of the default lifecycle, and as raw entries into FAULT).

    python benchmarks/bench_detector.py                # timing only
    python benchmarks/bench_detector.py --quality --runs 200 --healthy-hours 2
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "ground_station"))

import synth  # noqa: E402
from reference_detector import ReferenceDetector  # noqa: E402

from emulator.faults import FaultModel  # noqa: E402
from emulator.thermal import ThermalParams  # noqa: E402
from ground_station.baseline import PaperSpeedFilter, batch_residuals  # noqa: E402
from ground_station.detector import ShortModel, WheelDetector, WheelStatus  # noqa: E402
from ground_station.detector_bank import OP_SAMPLE, DetectorBank  # noqa: E402
from ground_station.fdi import RoverFdi  # noqa: E402
from ground_station.lifecycle import AlertLifecycle  # noqa: E402
from protocols.alerts import AlertKind, AlertState  # noqa: E402


def _per_call_us(fn: Any, frames: list[synth.Frame], repeat: int = 3) -> float:
    best = float("inf")
    for _ in range(repeat):
        obj = fn()
        t0 = time.perf_counter()
        for f in frames:
            obj(*f)
        best = min(best, (time.perf_counter() - t0) / len(frames))
    return best * 1e6


def timing(seconds: float) -> None:
    sc = synth.WheelScenario(roughness_rel=0.2, fault_model=FaultModel.A, fault_ratio=0.1,
                             fault_onset_s=seconds / 2)
    tel = synth.simulate([sc], seconds, np.random.default_rng(1))
    frames = synth.frames(tel, 0)

    def fdi_call() -> Any:
        fdi = RoverFdi("bench")
        return lambda t, i, w, v: fdi.on_sample(t, 1, i, w, v)

    det_us = _per_call_us(lambda: WheelDetector().update, frames)
    ref_us = _per_call_us(lambda: ReferenceDetector().update, frames)
    # The same stream on 1,000 channels at once, interleaved as a fleet's frames arrive.
    channels = 1000
    arr = np.array(frames, dtype=np.float64)  # (n, 4): t_s, I, w, V
    n_s = arr.shape[0]
    chan = np.tile(np.arange(channels, dtype=np.int64), n_s)
    rows = np.repeat(np.arange(n_s), channels)
    op = np.full(chan.size, OP_SAMPLE, dtype=np.int8)
    best_run = float("inf")
    for _ in range(3):
        bank = DetectorBank(n_channels=channels)
        t0 = time.perf_counter()
        bank.run(op, chan, arr[rows, 0], arr[rows, 1], arr[rows, 2], arr[rows, 3])
        best_run = min(best_run, (time.perf_counter() - t0) / chan.size)
    run_us = best_run * 1e6
    fdi_us = _per_call_us(fdi_call, frames)
    paper_us = _per_call_us(lambda: PaperSpeedFilter().update, frames)
    streams = 1000
    cur = np.repeat(tel.current_a, streams // 1, axis=1)
    spd = np.repeat(tel.speed_rad_s, streams // 1, axis=1)
    t0 = time.perf_counter()
    batch_residuals(cur, spd)
    batch_us = (time.perf_counter() - t0) / cur.size * 1e6
    n = len(frames)
    print(f"timing over {n} samples (best of 3), per update:")
    print(f"  WheelDetector.update                       {det_us:7.2f} us "
          f"({1e6 / det_us:,.0f} samples/s)")
    print(f"  pure-Python reference detector             {ref_us:7.2f} us "
          f"({1e6 / ref_us:,.0f} samples/s)")
    print(f"  DetectorBank.run, {channels} channels x {n_s} samples "
          f"{run_us:7.3f} us ({1e6 / run_us:,.0f} samples/s)")
    print(f"  RoverFdi.on_sample (detector + lifecycle)  {fdi_us:7.2f} us "
          f"({1e6 / fdi_us:,.0f} frames/s)")
    print(f"  filterpy KalmanFilter predict()+update()   {paper_us:7.2f} us (paper's filter)")
    print(f"  paper's filter, numpy over {streams} streams  {batch_us:7.3f} us per sample")


def _delay_and_class(
    verdicts: list[Any], onset_s: float
) -> tuple[float | None, object, float | None]:
    t_fault = synth.first_fault_s(verdicts)
    if t_fault is None or t_fault < onset_s:
        return None, None, None
    v = synth.verdict_at(verdicts, onset_s + 1.0)
    return t_fault - onset_s, v.model, v.ratio


def quality(runs: int, healthy_hours: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    onset = 4.0
    cases = [(FaultModel.A, 0.10), (FaultModel.A, 0.05), (FaultModel.B, 0.10),
             (FaultModel.B, 0.05), (FaultModel.B, 0.03), (FaultModel.A, 0.30)]
    print(f"\nfault runs: {runs} per case, onset at {onset} s after start-up, 1.2 s after onset")
    print("  case      detected  median ms  p95 ms  max ms  model right  |ratio err|<0.05  "
          "early alarms")
    for model, ratio in cases:
        scs = []
        for _ in range(runs):
            scale = float(rng.uniform(0.5, 2.0))
            scs.append(synth.WheelScenario(
                closed_loop=bool(rng.random() < 0.7),
                speed_ref_rad_s=float(rng.uniform(8.0, 16.0)),
                voltage_v=float(rng.uniform(5.0, 9.0)),
                load_nm=float(0.05 * rng.uniform(0.8, 1.26)),
                roughness_rel=float(rng.uniform(0.0, 0.3)),
                fault_model=model, fault_ratio=ratio,
                fault_onset_s=onset + float(rng.uniform(0.0, 0.01)),
                noise_current_a=0.005 * scale, noise_speed_rad_s=0.05 * scale,
                noise_voltage_v=0.01 * scale,
            ))
        tel = synth.simulate(scs, onset + 1.2, rng)
        delays, right, ratio_ok, early = [], 0, 0, 0
        for j, sc in enumerate(scs):
            verdicts = synth.run_detector(synth.frames(tel, j))
            t_fault = synth.first_fault_s(verdicts)
            if t_fault is not None and t_fault < sc.fault_onset_s:
                early += 1
                continue
            d, m, r = _delay_and_class(verdicts, sc.fault_onset_s)
            if d is None:
                continue
            delays.append(d * 1e3)
            right += m is ShortModel(model.value)
            ratio_ok += r is not None and abs(r - ratio) < 0.05
        n = len(delays)
        q = sorted(delays)
        p95 = q[min(n - 1, int(0.95 * n))] if n else float("nan")
        med = statistics.median(q) if q else float("nan")
        print(f"  {model.value} {ratio:4.0%}   {n / runs:7.1%}  {med:9.0f}"
              f"  {p95:6.0f}  {max(q) if q else 0:6.0f}  {right / max(n, 1):11.1%}"
              f"  {ratio_ok / max(n, 1):16.1%}  {early:12d}")
    if healthy_hours <= 0:
        return
    # Healthy: one long run per wheel with steps, slopes, roughness, heating and noise.
    n_w = 20
    dur = healthy_hours * 3600.0 / n_w
    scs = []
    for _ in range(n_w):
        scale = float(rng.uniform(0.5, 2.0))
        steps = tuple((float(t), float(rng.choice([-0.26, 0.26])))
                      for t in np.arange(30.0, dur, 60.0))
        scs.append(synth.WheelScenario(
            closed_loop=bool(rng.random() < 0.7),
            speed_ref_rad_s=float(rng.uniform(8.0, 16.0)),
            speed_ref_steps=tuple((float(t), float(rng.uniform(4.0, 16.0)))
                                  for t in np.arange(45.0, dur, 120.0)),
            roughness_rel=float(rng.uniform(0.0, 0.3)),
            load_steps=tuple((t, c * 0.5) for t, c in steps),
            thermal=ThermalParams() if rng.random() < 0.5 else None,
            initial_temp_offset_k=float(rng.uniform(-15.0, 15.0)),
            noise_current_a=0.005 * scale, noise_speed_rad_s=0.05 * scale,
            noise_voltage_v=0.01 * scale,
        ))
    t0 = time.perf_counter()
    tel = synth.simulate(scs, dur, rng)
    entries = 0
    episodes = 0
    max_stat = 0.0
    for j in range(n_w):
        det = WheelDetector()
        life = AlertLifecycle("bench", 1, AlertKind.SHORT_CIRCUIT)
        in_fault = False
        for f in synth.frames(tel, j):
            v = det.update(*f)
            if v.status is WheelStatus.FAULT and not in_fault:
                entries += 1
            in_fault = v.status is WheelStatus.FAULT
            rec = life.update(v.t_s, in_fault)
            episodes += rec is not None and rec.state is AlertState.SUSPECTED
            if v.status is not WheelStatus.CALIBRATING and v.statistic > max_stat:
                max_stat = v.statistic
    hours = n_w * dur / 3600.0
    print(f"\nhealthy: {hours:.2f} wheel-hours ({n_w} wheels x {dur:.0f} s, "
          f"{time.perf_counter() - t0:.0f} s to run): {episodes} false alert episodes "
          f"({episodes / hours:.2f} per wheel-hour; {entries} entries into FAULT), "
          f"largest statistic {max_stat:.2f}")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=60.0, help="telemetry seconds for timing")
    p.add_argument("--quality", action="store_true", help="also run the detection campaign")
    p.add_argument("--runs", type=int, default=100, help="fault runs per case")
    p.add_argument("--healthy-hours", type=float, default=1.0, help="healthy wheel-hours")
    p.add_argument("--seed", type=int, default=2026)
    args = p.parse_args(argv)
    timing(args.seconds)
    if args.quality:
        quality(args.runs, args.healthy_hours, args.seed)
    return 0


if __name__ == "__main__":
    sys.exit(main())
