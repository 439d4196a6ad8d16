"""Running the campaign's runs: one chunk on the batch simulator, chunks on a pool or Dask.

:func:`simulate_chunk` runs a fixed group of :class:`~rover_hil.campaign.RunSpec` on one
:class:`~emulator.sim.BatchRoverSim` (closed loop: guidance, PIDs, body, four motors with their
spread, heating, 1 kHz physics), samples it at the run's telemetry rate (100 Hz, or 50 Hz),
adds sensor noise (:func:`emulator.sensors.measure`), applies the link nuisances, encodes CAN
frames with the contract's codec and feeds them, from the monitor's start on, to a fresh
:class:`~ground_station.pipeline.MonitorPipeline` per rover (:mod:`rover_hil.wire`). The same
quantised streams, on the regular grid with lost samples held, go through the paper's filter
(:func:`ground_station.baseline.batch_residuals`). It returns typed
:class:`~rover_hil.results.RunResult` values.

:func:`run_campaign` sends the chunks to a local process pool or, with ``dask_address``, as
tasks to a Dask cluster (``"local"`` starts a ``LocalCluster`` on 127.0.0.1 with no
dashboard). A chunk's result depends only on its specs, so the three give identical results.
"""

from __future__ import annotations

import math
import multiprocessing
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import replace

import numpy as np
import numpy.typing as npt

from emulator.sensors import measure
from emulator.sim import BatchRoverSim
from ground_station.baseline import BaselineConfig, batch_residuals
from ground_station.pipeline import MonitorPipeline
from protocols.alerts import AlertRecord
from rover_hil.campaign import DT_S, CampaignConfig, RunSpec, campaign_specs, chunked
from rover_hil.results import (
    BaselineResult,
    FrameCounts,
    MonitorStart,
    RunKind,
    RunResult,
)
from rover_hil.scoring import first_in_bins, time_bins
from rover_hil.wire import (
    STATUS_PERIOD_S,
    encode_frames,
    feed_pipeline,
    held,
    link_frames,
    quantise_telemetry,
)

FloatArray = npt.NDArray[np.float64]

#: Telemetry samples per ``BatchRoverSim.run`` call inside a chunk (bounds the trace memory).
SEGMENT_SAMPLES = 5000
#: The paper's filter is scored from this time on (start-up from rest, filter initialisation).
BASELINE_WARMUP_S = 2.0
#: The baseline raises at most one alarm per wheel per bin of this length (s); for fault runs a
#: bin boundary falls on the (first) onset.
BASELINE_BIN_S = 1.0
#: Baseline alarms are ignored on a silent wheel until this long after the silence.
BASELINE_SILENCE_GUARD_S = 0.5
#: Thresholds of the baseline sweep (rad/s), log-spaced, plus the default 0.25.
BASELINE_SWEEP_RAD_S = tuple(sorted({round(float(x), 4) for x in np.geomspace(0.02, 8.0, 33)}
                                    | {BaselineConfig().threshold_rad_s}))
#: The rover "moves" once a wheel turns this fast (rad/s); "stands still" below the second.
MOVING_RAD_S = 0.5
STILL_RAD_S = 0.05
#: A "mid-turn" monitor start is drawn where the yaw rate is at least this (rad/s).
TURNING_RAD_S = 0.3


def _monitor_start(spec: RunSpec, t: FloatArray, speed: FloatArray, yaw: FloatArray,
                   rng: np.random.Generator) -> float:
    """When the monitor starts listening: a sample time drawn in the spec's window."""
    if spec.start is MonitorStart.AT_ZERO:
        return 0.0
    lo, hi = spec.start_window_s
    hi = min(hi, spec.duration_s - 1.0)
    inside = (t >= lo) & (t <= hi)
    fast = np.abs(speed).max(axis=1)
    if spec.start is MonitorStart.MID_TURN:
        want = inside & (np.abs(yaw) >= TURNING_RAD_S)
    elif spec.start is MonitorStart.STANDSTILL:
        want = inside & (fast < STILL_RAD_S)
    else:
        want = inside
    pick = np.flatnonzero(want) if want.any() else np.flatnonzero(inside)
    u = float(rng.random())  # drawn whatever the candidates, so the stream stays aligned
    if pick.size == 0:
        return float(lo)
    return float(t[pick[min(pick.size - 1, int(u * pick.size))]])


def _baseline(spec: RunSpec, t: FloatArray, resid: FloatArray,
              cfg: BaselineConfig) -> BaselineResult:
    """The paper's fixed-threshold decision on one rover's (n, 4) residuals."""
    n = t.shape[0]
    valid = np.broadcast_to((t >= BASELINE_WARMUP_S)[:, None], (n, 4)).copy()
    for s in spec.link.silences:
        valid[(t >= s.start_s) & (t < s.end_s + BASELINE_SILENCE_GUARD_S), s.wheel - 1] = False
    mag = np.where(valid, np.abs(resid), 0.0)
    faults = spec.faults
    origin = 0.0 if not faults else faults[0].schedule.onset_s
    bins = time_bins(t, BASELINE_BIN_S, origin)
    starts = first_in_bins(mag > cfg.threshold_rad_s, bins)
    ks, js = np.nonzero(starts)
    alarms = tuple((round(float(t[k]), 4), int(j) + 1) for k, j in zip(ks, js))
    # Healthy exposure: valid samples on wheels without a fault (faulted ones before onset).
    healthy = valid.copy()
    for f in faults:
        healthy[t >= f.schedule.onset_s - 1e-9, f.wheel - 1] = False
    exposure_h = float(healthy.sum()) * spec.telemetry_period_s / 3600.0
    thresholds = np.array(BASELINE_SWEEP_RAD_S)
    sweep = first_in_bins(mag[:, None, :] > thresholds[None, :, None], bins)  # (n, T, 4)
    false_by_thr = (sweep & healthy[:, None, :]).sum(axis=(0, 2))
    out = BaselineResult(
        threshold_rad_s=cfg.threshold_rad_s, alarms=alarms, exposure_wheel_h=exposure_h,
        sweep_false=tuple(int(x) for x in false_by_thr),
        max_abs_rad_s=tuple(round(float(x), 6) for x in mag.max(axis=0)))
    if not faults:
        return out
    # The sweep's detection is judged on the first fault of the run.
    f = faults[0]
    k_on = int(np.searchsorted(t, f.schedule.onset_s - 1e-9))
    j = f.wheel - 1
    post = sweep[k_on:]
    m = post.shape[0]
    first = np.where(post.any(axis=0), post.argmax(axis=0), m)  # (T, 4)
    hit = first[:, j] < m
    earliest = first.min(axis=1)
    return replace(
        out,
        sweep_detected=tuple(bool(x) for x in hit),
        sweep_delay_s=tuple(round(float(t[k_on + first[k, j]] - f.schedule.onset_s), 4)
                            if hit[k] else None for k in range(len(thresholds))),
        sweep_first_wheel=tuple(int(np.argmax(first[k] == earliest[k])) + 1
                                if earliest[k] < m else None for k in range(len(thresholds))))


def simulate_chunk(specs: Sequence[RunSpec],
                   baseline: BaselineConfig | None = None) -> list[RunResult]:
    """Simulate ``specs`` (one telemetry period) together; one :class:`RunResult` each.

    The batch runs to the longest spec; each run is fed and scored up to its own
    ``duration_s``.
    """
    if not specs:
        return []
    period = specs[0].telemetry_period_s
    if any(s.telemetry_period_s != period for s in specs):
        raise ValueError("a chunk's runs must share one telemetry period")
    every = specs[0].record_every
    bcfg = replace(baseline or BaselineConfig(), dt_s=period)
    n = len(specs)
    gens = [s.generators() for s in specs]
    sim = BatchRoverSim(
        missions=[s.mission for s in specs], faults=[list(s.faults) for s in specs],
        environment=[s.environment for s in specs], rng=[g[0] for g in gens], n_rovers=n,
        dt_s=DT_S, spread=[s.spread for s in specs])
    n_samples = max(int(math.ceil(s.duration_s / period - 1e-9)) for s in specs) + 1
    t_grid: FloatArray = np.arange(n_samples, dtype=np.float64) * period
    meas = np.zeros((3, n_samples, n, 4))
    true_speed = np.zeros((n_samples, n, 4))
    body = np.zeros((4, n_samples, n))  # x, y, heading, yaw rate
    durations = np.array([s.duration_s for s in specs])
    t_min = np.full(n, np.inf)
    t_max = np.full(n, -np.inf)
    k = 0
    while k < n_samples:
        m = min(SEGMENT_SAMPLES, n_samples - k if k else n_samples - 1)
        tr = sim.run(m * period, record_every=every)
        skip = 1 if k else 0
        cur, spd, vol = (tr.current_a[skip:], tr.speed_rad_s[skip:], tr.voltage_v[skip:])
        rows = cur.shape[0]
        for r, spec in enumerate(specs):
            got = measure(cur[:, r], spd[:, r], vol[:, r], spec.noise, gens[r][1],
                          [()] * rows)
            q = quantise_telemetry(got.current_a, got.speed_rad_s, got.voltage_v)
            for c in range(3):
                meas[c, k:k + rows, r] = q[c]
        true_speed[k:k + rows] = spd
        body[0, k:k + rows] = tr.x_m[skip:]
        body[1, k:k + rows] = tr.y_m[skip:]
        body[2, k:k + rows] = tr.heading_rad[skip:]
        body[3, k:k + rows] = tr.yaw_rate_rad_s[skip:]
        temp = tr.temperature_c[skip:]  # (rows, n, 4)
        mine = (tr.t_s[skip:, None] <= durations[None, :] + 1e-9)[:, :, None]
        t_min = np.minimum(t_min, np.where(mine, temp, np.inf).min(axis=(0, 2)))
        t_max = np.maximum(t_max, np.where(mine, temp, -np.inf).max(axis=(0, 2)))
        k += rows
    held_cur = np.zeros((n_samples, n, 4))
    held_spd = np.zeros((n_samples, n, 4))
    fed: list[tuple[float, float, FrameCounts, tuple[AlertRecord, ...]]] = []
    status_every = max(1, int(round(STATUS_PERIOD_S / period)))
    for r, spec in enumerate(specs):
        n_r = int(round(spec.duration_s / period)) + 1
        start = _monitor_start(spec, t_grid[:n_r], true_speed[:n_r, r], body[3, :n_r, r],
                               gens[r][3])
        # The first motion the monitor can see: at or after its start.
        moving = np.flatnonzero((np.abs(true_speed[:n_r, r]).max(axis=1) >= MOVING_RAD_S)
                                & (t_grid[:n_r] >= start - 1e-9))
        first_motion = float(t_grid[moving[0]]) if moving.size else start
        stream = link_frames(t_grid[:n_r], meas[0, :n_r, r], meas[1, :n_r, r],
                             meas[2, :n_r, r], spec.link, gens[r][2], period)
        ks = np.arange(0, n_r, status_every)
        pose = list(zip(body[0, ks, r].tolist(), body[1, ks, r].tolist(),
                        body[2, ks, r].tolist()))
        frames = encode_frames(stream, t_grid[ks].tolist(), pose, 1.0 / period)
        pipeline = MonitorPipeline(spec.run_id)
        alerts = tuple(feed_pipeline(pipeline, frames, start, spec.duration_s))
        verdicts: dict[str, int] = {}
        for counter in pipeline.counts.verdicts.values():
            for name, count in counter.items():
                verdicts[name] = verdicts.get(name, 0) + count
        counts = FrameCounts(
            grid_samples=4 * n_r, lost=stream.lost, duplicated=stream.duplicated,
            late=stream.late, stale=stream.stale, fed=pipeline.counts.frames,
            verdicts=tuple(sorted(verdicts.items())))
        fed.append((first_motion, start, counts, alerts))
        sent = np.ones((n_samples, 4), dtype=bool)
        sent[:n_r] = stream.sent
        held_cur[:, r] = held(meas[0, :, r], sent)
        held_spd[:, r] = held(meas[1, :, r], sent)
    resid = batch_residuals(held_cur.reshape(n_samples, n * 4),
                            held_spd.reshape(n_samples, n * 4), bcfg).reshape(n_samples, n, 4)
    results = []
    for r, spec in enumerate(specs):
        n_r = int(round(spec.duration_s / period)) + 1
        first_motion, start, counts, alerts = fed[r]
        results.append(RunResult(
            conditions=spec.conditions(first_motion, start), monitor_start_s=start,
            first_motion_s=first_motion,
            temperature_c=(round(float(t_min[r]), 2), round(float(t_max[r]), 2)),
            frames=counts, alerts=alerts,
            baseline=_baseline(spec, t_grid[:n_r], resid[:n_r, r], bcfg)))
    return results


# ---------------------------------------------------------------------------- executors

Task = tuple[int, list[RunSpec]]
Done = tuple[int, list[RunResult], float]


def work(task: Task) -> Done:
    """One chunk: (index, specs) -> (index, results, seconds it took)."""
    index, specs = task
    t0 = time.perf_counter()
    out = simulate_chunk(specs)
    return index, out, time.perf_counter() - t0


def tasks(cfg: CampaignConfig) -> list[Task]:
    """The campaign's chunks, longest first (keeps the workers busy to the end); a chunk's
    contents never depend on how it is run."""
    faults, healthy = campaign_specs(cfg)
    chunks = chunked(healthy, cfg.healthy_chunk) + chunked(faults, cfg.fault_chunk)
    order = sorted(range(len(chunks)),
                   key=lambda k: -max(s.duration_s for s in chunks[k]) * len(chunks[k]))
    return [(k, chunks[k]) for k in order]


def _local(todo: Sequence[Task], workers: int) -> Iterator[Done]:
    if workers <= 1 or len(todo) <= 1:
        yield from (work(t) for t in todo)
        return
    methods = multiprocessing.get_all_start_methods()
    ctx = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
    with ctx.Pool(min(workers, len(todo))) as pool:
        yield from pool.imap_unordered(work, todo)


#: ``dask_address`` that asks for a LocalCluster on loopback.
LOCAL_DASK = "local"


@contextmanager
def dask_client(address: str, workers: int) -> Iterator[object]:
    """A ``distributed.Client`` to ``address``, or to a new ``LocalCluster`` bound to
    127.0.0.1 (no dashboard) when ``address`` is :data:`LOCAL_DASK`."""
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise RuntimeError("--dask needs the dask extra: pip install 'rover-hil[dask]'") from None
    if address == LOCAL_DASK:
        with LocalCluster(host="127.0.0.1", n_workers=max(1, workers), threads_per_worker=1,
                          processes=True, dashboard_address=None) as cluster, \
                Client(cluster) as client:
            yield client
    else:
        with Client(address, timeout="20s") as client:
            yield client


def _dask(todo: Sequence[Task], address: str, workers: int) -> Iterator[Done]:
    from distributed import as_completed

    with dask_client(address, workers) as client:
        futures = [client.submit(work, t, pure=False)  # type: ignore[attr-defined]
                   for t in todo]
        for fut in as_completed(futures):
            yield fut.result()


def run_campaign(cfg: CampaignConfig, workers: int = 1,
                 progress: Callable[[int, int, float, str, float], None] | None = None,
                 dask_address: str | None = None) -> list[RunResult]:
    """Simulate every run of ``cfg``; results in spec order (fault runs first).

    ``progress(done_chunks, total_chunks, done_rover_s, what, chunk_seconds)`` is called as
    chunks finish. ``dask_address``: run the chunks on that Dask scheduler
    (:data:`LOCAL_DASK` for a new loopback LocalCluster of ``workers`` processes).
    """
    todo = tasks(cfg)
    total = len(todo)
    label = {k: describe_chunk(specs) for k, specs in todo}
    weight = {k: sum(s.duration_s for s in specs) for k, specs in todo}
    by_index: dict[int, list[RunResult]] = {}
    done_s = 0.0
    source: Iterable[Done] = (_local(todo, workers) if dask_address is None
                              else _dask(todo, dask_address, workers))
    for n, (k, out, seconds) in enumerate(source, start=1):
        by_index[k] = out
        done_s += weight[k]
        if progress is not None:
            progress(n, total, done_s, label[k], seconds)
    ordered = [r for k in sorted(by_index) for r in by_index[k]]
    faults = [r for r in ordered if r.conditions.kind is RunKind.FAULT]
    healthy = [r for r in ordered if r.conditions.kind is RunKind.HEALTHY]
    return faults + healthy


def describe_chunk(specs: Sequence[RunSpec]) -> str:
    return f"{len(specs)} {specs[0].kind.value} runs ({specs[0].cell})"
