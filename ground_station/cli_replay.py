"""``rover-hil replay LOG``: the monitor's detection, offline, on a recorded CAN log.

Reads every log python-can reads (``.asc .blf .csv .db .log .mf4 .trc`` and their ``.gz``
forms but ``.db.gz``), frame for frame as ``can.LogReader`` does (see
:mod:`ground_station.logread`), and feeds every frame, in file order with its recorded
timestamp, through the same :class:`~ground_station.pipeline.MonitorPipeline` as the live
monitor, so a recording made by ``monitor --log`` gives exactly the live alerts. Prints a
summary (frames by kind: data, FD, remote, error; checker counts per wheel; alerts; warnings),
writes the alert records as JSON lines (``--alerts FILE``, ``-`` for stdout), and shows a
progress bar on a terminal.

Exit 0 when the whole recording was replayed, even with warnings (a missing ``End
TriggerBlock``, no line end after the last frame). Exit 1 with one ``error:`` line when the log
is damaged (frames lost, or a ``.blf`` whose writer never finalised it): every good frame
around the damage is still replayed and the first damaged places are listed with their
positions. Exit 1 too for a log with no frames. ``--to-bus`` re-publishes the frames onto a bus
in time (``--speed X``), so a live monitor can watch a recording.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from ground_station.errors import GroundStationError
from ground_station.fdi import FdiConfig
from ground_station.logread import (
    GZIP_SUFFIXES,
    READ_SUFFIXES,
    Damage,
    FrameKind,
    LogReadError,
    LogReport,
    RecordedLog,
    check_log_path,
)
from ground_station.motor_file import add_motor_argument, fdi_config
from ground_station.pipeline import MonitorPipeline, Observer, plain_counts
from protocols.alerts import AlertRecord, to_json
from protocols.keys import DEFAULT_ROVER_ID, check_rover_id

__all__ = ["GZIP_SUFFIXES", "READ_SUFFIXES", "Damage", "LogReadError", "ReplayError",
           "ReplayResult", "replay", "run"]

#: show a progress bar for files at least this large (about a couple of seconds of work)
PROGRESS_MIN_BYTES = 4 * 1024 * 1024
#: damaged places and warnings printed in the summary
SHOWN = 10


class ReplayError(GroundStationError, ValueError):
    """A command line that cannot be replayed as written."""


@dataclass
class ReplayResult:
    """The pipeline after the whole log, its alert records, and what reading found.

    ``damage`` is the list of damaged places kept (``report.damage.total`` counts them all).
    """

    pipeline: MonitorPipeline
    alerts: list[AlertRecord]
    report: LogReport
    elapsed_s: float

    @property
    def damage(self) -> list[Damage]:
        return self.report.damage.items

    @property
    def frames(self) -> int:
        return self.report.frames


def add_arguments(parser: argparse.ArgumentParser, verb: str) -> None:
    from protocols.bus import add_bus_arguments

    parser.add_argument("log", type=Path, help="recorded CAN log (any format python-can reads)")
    parser.add_argument("--alerts", default=None, metavar="FILE",
                        help="write the alert records as JSON lines ('-' for stdout)")
    parser.add_argument("--rover", default=DEFAULT_ROVER_ID, help="rover id (default rover1)")
    add_motor_argument(parser)
    parser.add_argument("--to-bus", action="store_true",
                        help="re-publish the frames onto a bus in time (see bus arguments)")
    parser.add_argument("--speed", type=float, default=None, metavar="X",
                        help="with --to-bus: times real time (default 1)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--mcap", type=Path, default=None, metavar="FILE",
                        help="write the decoded signals, detector internals and alerts as "
                             "Foxglove channels to an MCAP file")
    add_bus_arguments(parser)


def replay(path: Path, rover_id: str = DEFAULT_ROVER_ID, progress: bool = False,
           on_frame: Any = None, observers: Sequence[Observer] = (),
           config: FdiConfig | None = None) -> ReplayResult:
    """Run the monitor pipeline over every frame of ``path``; see the module docstring.

    ``observers`` are passed to the pipeline (see :class:`MonitorPipeline`). Raises
    :class:`~ground_station.logread.LogReadError` for a path that is no readable log; damage
    inside the log is reported in the result, never raised.
    """
    log = RecordedLog(path)
    pipeline = MonitorPipeline(rover_id, config, observers=observers)
    alerts: list[AlertRecord] = []
    started = time.perf_counter()
    bar = _Progress(path) if progress else None
    frames: Any = None
    try:
        if on_frame is None:
            # Frames as arrays, a chunk at a time (a clean .log is read by array code).
            frames = log.batches()
            for batch in frames:
                alerts += pipeline.on_batch(batch)
                if bar is not None:
                    bar.advance(pipeline.frames)
        else:
            frames = iter(log)
            for msg in frames:
                alerts += pipeline.on_message(msg)
                on_frame(msg)
                if bar is not None and pipeline.counts.frames % 5000 == 0:
                    bar.advance(pipeline.counts.frames)
    finally:
        close = getattr(frames, "close", None)
        if close is not None:
            close()
        if bar is not None:
            bar.close()
    return ReplayResult(pipeline, alerts, log.report, time.perf_counter() - started)


class _Progress:
    def __init__(self, path: Path) -> None:
        from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

        self.progress = Progress(SpinnerColumn(), TextColumn("replaying {task.description}"),
                                 TextColumn("{task.fields[frames]} frames"),
                                 TimeElapsedColumn(), transient=True)
        self.progress.start()
        self.task = self.progress.add_task(path.name, total=None, frames=0)

    def advance(self, frames: int) -> None:
        self.progress.update(self.task, frames=frames)

    def close(self) -> None:
        self.progress.stop()


class _BusSender:
    """``--to-bus``: send each frame when its (scaled) timestamp comes."""

    def __init__(self, args: argparse.Namespace) -> None:
        from protocols.bus import open_bus

        speed = 1.0 if args.speed is None else float(args.speed)
        if not (math.isfinite(speed) and speed > 0):
            raise ReplayError(f"--speed must be > 0, got {args.speed}")
        self.bus = open_bus(args)
        self.speed = speed
        self.t0_log: float | None = None
        self.t0_wall = 0.0
        self.sent = 0

    def __call__(self, msg: Any) -> None:
        if self.t0_log is None:
            self.t0_log = msg.timestamp
            self.t0_wall = time.monotonic()
        due = self.t0_wall + (msg.timestamp - self.t0_log) / self.speed
        delay = due - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        try:
            self.bus.send(msg)
            self.sent += 1
        except Exception:
            pass

    def close(self) -> None:
        self.bus.shutdown()


def run(args: argparse.Namespace) -> int:
    check_rover_id(args.rover)
    if args.speed is not None and not args.to_bus:
        raise ReplayError("--speed needs --to-bus")
    check_log_path(args.log)
    config = fdi_config(args.motor)
    show = not args.no_progress and sys.stderr.isatty() and \
        args.log.stat().st_size >= PROGRESS_MIN_BYTES
    observers: list[Any] = []
    sender = None
    try:
        if args.mcap is not None:
            from ground_station.foxglove_out import FoxgloveSink

            observers.append(FoxgloveSink(args.rover, mcap_path=args.mcap))
        sender = _BusSender(args) if args.to_bus else None
        result = replay(args.log, args.rover, progress=show, on_frame=sender,
                        observers=observers, config=config)
    finally:
        if sender is not None:
            sender.close()
        for observer in observers:
            observer.close()
    report = result.report
    if report.frames == 0:
        print(f"error: {_no_frames(args.log, report)}", file=sys.stderr)
        return 1
    _write_alerts(args.alerts, result.alerts)
    summary = sys.stderr if args.alerts == "-" else sys.stdout
    _print_summary(args.log, result, summary)
    if sender is not None:
        print(f"  re-published {sender.sent} frames at {sender.speed:g}x", file=summary)
    if report.damage.total:
        first = report.damage.items[0]
        print(f"error: {args.log} is damaged in {report.damage.total} place(s), first at "
              f"{first.position} ({first.error}); the {report.frames} good frames were "
              "replayed", file=sys.stderr)
        return 1
    return 0


def _no_frames(path: Path, report: LogReport) -> str:
    if report.empty_file:
        return f"{path}: no frames (the file is empty)"
    if report.damage.total:
        first = report.damage.items[0]
        return (f"{path}: no frames could be read; damaged in {report.damage.total} place(s), "
                f"first at {first.position} ({first.error})")
    return f"{path}: no frames in the log"


def _write_alerts(target: str | None, alerts: list[AlertRecord]) -> None:
    out: IO[str] | None = None
    if target == "-":
        out = sys.stdout
    elif target:
        out = open(target, "w", encoding="utf-8")  # noqa: SIM115
    try:
        if out is not None:
            for record in alerts:
                out.write(to_json(record) + "\n")
    finally:
        if out is not None and out is not sys.stdout:
            out.close()


def _print_summary(path: Path, result: ReplayResult, out: IO[str]) -> None:
    p, report = result.pipeline, result.report
    rate = report.frames / result.elapsed_s if result.elapsed_s > 0 else float("inf")
    print(f"{path}: {report.frames} frames in {result.elapsed_s:.2f} s "
          f"({rate:,.0f} frames/s), {len(result.alerts)} alert transitions", file=out)
    print("  frames: " + ", ".join(f"{report.kinds[kind]} {kind.value}" for kind in FrameKind),
          file=out)
    for name, counts in p.summary_rows():
        print(f"  {name}: " + plain_counts(counts),
              file=out)
    for record in result.alerts:
        t0 = result.pipeline.first_frame_t_s
        rel = record.t - (t0 if t0 is not None else record.t)
        print(f"  +{rel:.3f} s  {record.headline()}", file=out)
    if report.skipped:
        print("  lines python-can skips: " + ", ".join(
            f"{n} x {reason}" for reason, n in report.skipped.most_common()), file=out)
    _print_places("warning at", report.warnings.items[:SHOWN], report.warnings.total, out)
    _print_places("damaged at", report.damage.items[:SHOWN], report.damage.total, out)


def _print_places(label: str, shown: list[Damage], total: int, out: IO[str]) -> None:
    for d in shown:
        print(f"  {label} {d.position} (after {d.frames_before} good frames): {d.error}",
              file=out)
    if total > len(shown):
        print(f"  ... {total - len(shown)} more", file=out)
