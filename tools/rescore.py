"""Re-score the detection campaign's runs on the current detector in seconds, from a cache.

``rover-hil evaluate`` simulates every run (about 20 min on 2 cores). Changing the detector does
not change the telemetry, so the frames each run fed to its ``MonitorPipeline`` can be kept and
fed again. Two steps:

* ``python tools/rescore.py record CACHE.pkl "B 5% abrupt" "growing" ...`` simulates the
  campaign's runs whose cell name contains any of the given strings (``--quick`` for the CI
  campaign), exactly as the campaign does, and pickles each run's spec, result and frames;
* ``python tools/rescore.py score CACHE.pkl [CACHE2.pkl ...]`` feeds every cached run's frames
  to a fresh ``MonitorPipeline`` of the code on disk now and prints one line per cell: runs,
  detected, A/B right at confirmation and within 1 s, passing (the family's definition), false
  alarms and the median confirmation delay. ``--runs`` lists the runs with the wrong model.

The numbers are the campaign's own scores (``rover_hil.scoring.score_run``) of the same runs;
the campaign stays the measurement of record. A cache is only valid for the simulator and
wire code it was recorded with. Development tool, not part of the product.
"""

from __future__ import annotations

import argparse
import multiprocessing
import pickle
import statistics
import sys
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import rover_hil.runner as runner
from ground_station.pipeline import MonitorPipeline
from rover_hil.campaign import CampaignConfig, RunSpec, campaign_specs, chunked
from rover_hil.results import RunResult
from rover_hil.scoring import score_run
from rover_hil.wire import feed_pipeline

Cached = tuple[RunSpec, RunResult, tuple[list[Any], float, float]]

_captured: list[tuple[list[Any], float, float]] = []


def _capture(pipeline: MonitorPipeline, frames: Sequence[Any], start_s: float,
             end_s: float) -> list[Any]:
    _captured.append((list(frames), start_s, end_s))
    return feed_pipeline(pipeline, frames, start_s, end_s)


def record_chunk(specs: list[RunSpec]) -> list[Cached]:
    """Simulate one chunk as the campaign does; each run with the frames its monitor got."""
    _captured.clear()
    original = runner.feed_pipeline
    runner.feed_pipeline = _capture  # type: ignore[assignment]
    try:
        results = runner.simulate_chunk(specs)
    finally:
        runner.feed_pipeline = original
    return list(zip(specs, results, list(_captured)))


def select(cfg: CampaignConfig, patterns: Sequence[str]) -> list[list[RunSpec]]:
    """The campaign's chunks of the runs whose cell contains one of ``patterns``."""
    faults, healthy = campaign_specs(cfg)
    specs = [s for s in faults + healthy if any(p in s.cell for p in patterns)]
    return chunked(specs, cfg.fault_chunk)


def rescore(item: Cached) -> tuple[str, str, Any]:
    """Feed one cached run's frames to the detector on disk; its cell, id and RunScore."""
    spec, result, (frames, start_s, end_s) = item
    alerts = tuple(feed_pipeline(MonitorPipeline(spec.run_id), frames, start_s, end_s))
    return spec.cell, spec.run_id, score_run(replace(result, alerts=alerts))


def _record(args: argparse.Namespace) -> int:
    cfg = CampaignConfig.quick() if args.quick else CampaignConfig.full()
    chunks = select(cfg, args.cells)
    if not chunks:
        print("error: no campaign cell matches", file=sys.stderr)
        return 1
    out: list[Cached] = []
    with multiprocessing.Pool(args.workers) as pool:
        for got in pool.imap_unordered(record_chunk, chunks):
            out += got
    out.sort(key=lambda c: (c[0].cell, c[0].seed_key))
    with open(args.cache, "wb") as f:
        pickle.dump(out, f)
    print(f"recorded {len(out)} runs in {len(chunks)} chunks to {args.cache}")
    return 0


def _score(args: argparse.Namespace) -> int:
    items: list[Cached] = []
    for path in args.caches:
        try:
            with open(path, "rb") as f:
                items += pickle.load(f)
        except (OSError, pickle.UnpicklingError, EOFError) as exc:
            print(f"error: cannot read {path}: {exc}", file=sys.stderr)
            return 1
    with multiprocessing.Pool(args.workers) as pool:
        scored = pool.map(rescore, items, chunksize=4)
    cells: dict[str, list[Any]] = defaultdict(list)
    for cell, run_id, score in scored:
        cells[cell].append((run_id, score))
    for cell in sorted(cells):
        runs = cells[cell]
        shorts = [s.detector[0] for _, s in runs if s.detector]
        alarms = sum(s.false_alarms for _, s in runs)
        if not shorts:
            print(f"{cell:28s} runs {len(runs):3d}  false alarms {alarms}")
            continue
        delays = [d.delay_s for d in shorts if d.delay_s is not None]
        med = f"{1000 * statistics.median(delays):.0f} ms" if delays else "-"
        print(f"{cell:28s} runs {len(runs):3d}  detected {sum(d.detected for d in shorts):3d}  "
              f"right {sum(bool(d.model_right) for d in shorts):3d}  "
              f"within 1 s {sum(d.model_right_within_1s for d in shorts):3d}  "
              f"passing {sum(bool(s.passed) for _, s in runs):3d}  false alarms {alarms}  "
              f"confirmed median {med}")
        if args.runs:
            for run_id, s in runs:
                d = s.detector[0]
                if d.detected and not d.model_right:
                    print(f"    {run_id}: confirmed {d.model} {d.ratio:.3f}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)
    rec = sub.add_parser("record", help="simulate campaign cells and cache their frames")
    rec.add_argument("cache", type=Path)
    rec.add_argument("cells", nargs="+", help="substrings of cell names, e.g. 'B 5%% abrupt'")
    rec.add_argument("--quick", action="store_true", help="the CI campaign's runs")
    rec.add_argument("--workers", type=int, default=2)
    sc = sub.add_parser("score", help="re-score cached runs on the detector on disk")
    sc.add_argument("caches", type=Path, nargs="+")
    sc.add_argument("--workers", type=int, default=2)
    sc.add_argument("--runs", action="store_true", help="list the runs with the wrong model")
    args = ap.parse_args(argv)
    return _record(args) if args.command == "record" else _score(args)


if __name__ == "__main__":
    sys.exit(main())
