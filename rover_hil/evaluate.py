"""``rover-hil evaluate``: detection quality of the ground station over a simulated campaign.

The pieces: :mod:`rover_hil.campaign` draws the runs, :mod:`rover_hil.runner` simulates them
and feeds their CAN frames to the monitor's pipeline (locally or on Dask),
:mod:`rover_hil.scoring` scores each run, :mod:`rover_hil.summary` makes the cells and the
targets, :mod:`rover_hil.eval_report` writes the report and the plots. This module is the command:
options, progress, and the files.

Writes ``evaluation.md`` (tables, targets, how it was measured), ``evaluation.json`` (``meta``,
``summary`` and every run's conditions, alert records, baseline alarms and scores: the typed
results of :mod:`rover_hil.results` as JSON), ``delay_vs_ratio.png`` and
``detection_vs_false_alarms.png``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ground_station.baseline import BaselineConfig
from ground_station.fdi import FdiConfig
from rover_hil.campaign import CampaignConfig, campaign_specs
from rover_hil.eval_report import CampaignMeta, markdown, write_plots
from rover_hil.results import RunKind, RunResult, ScoredRun, from_jsonable, to_jsonable
from rover_hil.runner import BASELINE_SWEEP_RAD_S, LOCAL_DASK, run_campaign
from rover_hil.scoring import score_run
from rover_hil.summary import Summary, summarise


@dataclass(frozen=True)
class Evaluation:
    """A whole campaign: how it ran, its numbers and every scored run."""

    meta: CampaignMeta
    summary: Summary
    runs: tuple[ScoredRun, ...]


def score_all(results: Sequence[RunResult]) -> tuple[ScoredRun, ...]:
    return tuple(ScoredRun(r, score_run(r)) for r in results)


def write_json(evaluation: Evaluation, path: Path) -> None:
    """``evaluation.json``: the typed evaluation as compact JSON."""
    path.write_text(json.dumps(to_jsonable(evaluation), separators=(",", ":")) + "\n")


def read_json(path: Path) -> Evaluation:
    """Inverse of :func:`write_json`."""
    return from_jsonable(Evaluation, json.loads(path.read_text()))


def evaluate(cfg: CampaignConfig, out_dir: Path, mode: str = "custom", workers: int = 1,
             plots: bool = True,
             progress: Callable[[int, int, float, str, float], None] | None = None,
             dask_address: str | None = None) -> Evaluation:
    """Run the campaign and write ``evaluation.md``, ``evaluation.json`` and the plots."""
    out_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    results = run_campaign(cfg, workers, progress, dask_address)
    runs = score_all(results)
    runtime = time.perf_counter() - t0
    summary = summarise(runs)
    healthy = [r for r in results if r.conditions.kind is RunKind.HEALTHY]
    executor = ("a local process pool" if dask_address is None
                else "a loopback Dask LocalCluster" if dask_address == LOCAL_DASK
                else f"the Dask cluster at {dask_address}")
    meta = CampaignMeta(
        mode=mode, seed=cfg.seed, workers=workers, executor=executor, runtime_s=runtime,
        fault_runs=len(results) - len(healthy), healthy_runs=len(healthy),
        healthy_hours=sum(r.conditions.duration_s - r.monitor_start_s for r in healthy) / 3600,
        config=cfg, baseline_threshold_rad_s=BaselineConfig().threshold_rad_s,
        baseline_sweep_rad_s=BASELINE_SWEEP_RAD_S, monitor=to_jsonable(FdiConfig()))
    evaluation = Evaluation(meta, summary, runs)
    write_json(evaluation, out_dir / "evaluation.json")
    (out_dir / "evaluation.md").write_text(markdown(summary, meta))
    if plots:
        write_plots(summary, out_dir)
    return evaluation


# --------------------------------------------------------------------------------- CLI

def add_arguments(parser: argparse.ArgumentParser, verb: str) -> None:
    parser.add_argument("--out", type=Path, default=Path("out/eval"), help="output folder")
    parser.add_argument("--quick", action="store_true",
                        help="1-2 runs per cell and short healthy runs (CI)")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                        help="worker processes (default: all cores); results do not depend "
                             "on it")
    parser.add_argument("--seed", type=int, default=0, help="campaign seed (default 0)")
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    parser.add_argument("--dask", nargs="?", const=LOCAL_DASK, default=None, metavar="ADDRESS",
                        help="run the chunks as tasks on the Dask scheduler at ADDRESS (e.g. "
                             "tcp://127.0.0.1:8786); without ADDRESS on a new LocalCluster of "
                             "--workers processes bound to 127.0.0.1 (needs rover-hil[dask]); "
                             "results are the same as without it")


class _Progress:
    """A rich progress bar on a terminal, one line per chunk otherwise."""

    def __init__(self, total_rover_s: float) -> None:
        self.total = total_rover_s
        self.t0 = time.perf_counter()
        self.bar: Any = None
        self.task: Any = None
        if sys.stderr.isatty():
            from rich.progress import (
                BarColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            self.bar = Progress(TextColumn("{task.description}"), BarColumn(),
                                TextColumn("{task.percentage:>3.0f} %"), TimeElapsedColumn(),
                                TimeRemainingColumn(), transient=False)
            self.task = self.bar.add_task("simulating rover-hours", total=total_rover_s)

    def __enter__(self) -> _Progress:
        if self.bar is not None:
            self.bar.start()
        return self

    def __exit__(self, *exc: object) -> None:
        if self.bar is not None:
            self.bar.stop()

    def __call__(self, done: int, total: int, done_s: float, what: str, seconds: float) -> None:
        if self.bar is not None:
            self.bar.update(self.task, completed=done_s,
                            description=f"chunk {done}/{total}: {what}"[:60])
        else:
            print(f"[{done}/{total}] {what}: {seconds:.1f} s "
                  f"(elapsed {time.perf_counter() - self.t0:.0f} s, "
                  f"{100 * done_s / self.total:.0f} % of simulated time)",
                  file=sys.stderr, flush=True)


def run(args: argparse.Namespace) -> int:
    if args.workers < 1:
        raise ValueError("--workers must be >= 1")
    cfg = CampaignConfig.quick(args.seed) if args.quick else CampaignConfig.full(args.seed)
    faults, healthy = campaign_specs(cfg)
    total_s = sum(s.duration_s for s in faults + healthy)
    mode = "quick" if args.quick else "full"
    where = "" if args.dask is None else (
        " on a loopback Dask LocalCluster" if args.dask == LOCAL_DASK else f" on {args.dask}")
    print(f"{mode} campaign: {len(faults)} fault runs, {len(healthy)} healthy runs "
          f"({sum(s.duration_s for s in healthy) / 3600:.2f} h), {args.workers} worker(s)"
          + where, file=sys.stderr)
    with _Progress(total_s) as bar:
        evaluation = evaluate(cfg, args.out, mode=mode, workers=args.workers,
                              plots=not args.no_plots, progress=bar, dask_address=args.dask)
    for t in evaluation.summary.targets:
        verdict = "reported" if t.met is None else "met" if t.met else "MISSED"
        print(f"{verdict:8s} {t.name}: {t.measured} (wanted {t.wanted})")
    print(f"wrote {args.out / 'evaluation.md'}, {args.out / 'evaluation.json'}"
          + ("" if args.no_plots else " and 2 plots"))
    return 0
