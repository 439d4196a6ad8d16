"""``rover-hil replay LOG``: the monitor's detection, offline, on a recorded CAN log.

Reads any python-can log format (.log, .asc, .blf, .csv, .mf4, .trc) as fast as it can and
feeds every frame, in file order with its recorded timestamp, through the same
:class:`~ground_station.pipeline.MonitorPipeline` as the live monitor, so a recording made by
``monitor --log`` gives exactly the live alerts. Prints a summary (frames, checker counts per
wheel, alerts), writes the alert records as JSON lines (``--alerts FILE``, ``-`` for
stdout), and shows a progress bar on a terminal. A corrupt or truncated log keeps every frame
before the damage, says where it broke and exits 1. ``--to-bus`` re-publishes the frames onto
a bus in time (``--speed X``), so a live monitor can watch a recording.
"""

from __future__ import annotations

import argparse
import io
import math
import os
import re
import struct
import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from ground_station.errors import GroundStationError
from ground_station.pipeline import MonitorPipeline, Observer
from protocols.alerts import AlertRecord, to_json
from protocols.keys import DEFAULT_ROVER_ID, check_rover_id

SUFFIXES = (".log", ".asc", ".blf", ".csv", ".mf4", ".trc", ".txt")
#: show a progress bar for files at least this large (about a couple of seconds of work)
PROGRESS_MIN_BYTES = 4 * 1024 * 1024


class ReplayError(GroundStationError, ValueError):
    """A log that cannot be replayed at all."""


@dataclass(frozen=True)
class Damage:
    """One damaged place in a log: where, frames read before it, and what was wrong."""

    position: str
    frames_before: int
    error: str


@dataclass
class ReplayResult:
    pipeline: MonitorPipeline
    alerts: list[AlertRecord]
    damage: list[Damage]
    elapsed_s: float


def add_arguments(parser: argparse.ArgumentParser, verb: str) -> None:
    from protocols.bus import add_bus_arguments

    parser.add_argument("log", type=Path, help="recorded CAN log (python-can format)")
    parser.add_argument("--alerts", default=None, metavar="FILE",
                        help="write the alert records as JSON lines ('-' for stdout)")
    parser.add_argument("--rover", default=DEFAULT_ROVER_ID, help="rover id (default rover1)")
    parser.add_argument("--to-bus", action="store_true",
                        help="re-publish the frames onto a bus in time (see bus arguments)")
    parser.add_argument("--speed", type=float, default=1.0, metavar="X",
                        help="with --to-bus: times real time (default 1)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--mcap", type=Path, default=None, metavar="FILE",
                        help="write the decoded signals, detector internals and alerts as "
                             "Foxglove channels to an MCAP file")
    add_bus_arguments(parser)


# A candump-style line as python-can's .log writer makes it: "(ts) channel ID#DATA [R|T]",
# with "ID#R" remote frames and "ID##F..." CAN FD frames.
_LOG_LINE = re.compile(
    r"^\(\d+(\.\d+)?\)\s+\S+\s+[0-9A-Fa-f]{3,8}#(R\d*|#?[0-9A-Fa-f]*)(\s+[RTrt])?$")
#: .log lines handed to python-can's reader at once
_LOG_CHUNK_LINES = 20000


def _log_messages(path: Path, damage: list[Damage]) -> Iterator[Any]:
    """Frames of a ``.log`` file, skipping (and reporting) damaged lines.

    python-can's reader stops at the first undecodable byte or malformed line and loses the
    rest of the file (measured: 40 random bytes mid-file lost everything after them), so each
    line is checked first and only well-formed ones go to its reader, in chunks.
    """
    from can.io.canutils import CanutilsLogReader

    count = 0
    good: list[str] = []
    ends_with_newline = True

    def flush() -> Iterator[Any]:
        nonlocal count
        if not good:
            return
        reader = CanutilsLogReader(io.StringIO("\n".join(good) + "\n"))
        good.clear()
        for msg in reader:
            count += 1
            yield msg

    with path.open("rb") as fh:
        for number, raw in enumerate(fh, start=1):
            ends_with_newline = raw.endswith(b"\n")
            try:
                line = raw.decode("ascii").strip()
            except UnicodeDecodeError:
                line = None
            if line == "":
                continue
            if line is None or not _LOG_LINE.match(line):
                yield from flush()
                text = raw[:40].decode("ascii", errors="replace").strip()
                damage.append(Damage(f"line {number}", count, f"malformed line {text!r}"))
                continue
            good.append(line)
            if len(good) >= _LOG_CHUNK_LINES:
                yield from flush()
    yield from flush()
    if not ends_with_newline:
        damage.append(Damage("end of file", count, "truncated: the last line is incomplete"))


def _truncation(path: Path, frames: int) -> Damage | None:
    """What the readers of other formats do not say: a file cut short."""
    suffix = path.suffix.lower()
    try:
        if suffix == ".blf":
            with path.open("rb") as fh:
                header = fh.read(48)
            if len(header) >= 48:
                declared = struct.unpack_from("<Q", header, 16)[0]  # FILE_HEADER file_size
                actual = path.stat().st_size
                if 0 < declared and actual < declared:
                    return Damage(f"byte {actual}", frames,
                                  f"truncated: {actual} of {declared} bytes")
        elif suffix == ".asc":
            with path.open("rb") as fh:
                fh.seek(max(0, path.stat().st_size - 256))
                tail = fh.read().decode("latin-1").strip().splitlines()
            if not tail or tail[-1].strip().lower() != "end triggerblock":
                return Damage("end of file", frames, "truncated: no 'End TriggerBlock'")
        elif suffix in (".csv", ".trc", ".txt"):
            with path.open("rb") as fh:
                fh.seek(max(0, path.stat().st_size - 1))
                if fh.read(1) not in (b"\n", b""):
                    return Damage("end of file", frames, "truncated: the last line is incomplete")
    except OSError as exc:
        return Damage("end of file", frames, f"cannot check the end: {exc}")
    return None


def _messages(path: Path, damage: list[Damage]) -> Iterator[Any]:
    """Frames of ``path`` in order; damage is recorded in ``damage``, never raised."""
    import can

    if path.suffix.lower() == ".log":
        yield from _log_messages(path, damage)
        return
    count = 0
    try:
        reader = can.LogReader(str(path))
    except Exception as exc:  # the readers raise assorted errors on bad headers
        damage.append(Damage("header", 0, f"{type(exc).__name__}: {exc}"))
        return
    try:
        iterator = iter(reader)
        while True:
            try:
                msg = next(iterator)
            except StopIteration:
                break
            except Exception as exc:  # zlib.error, ValueError, binascii.Error, struct.error...
                damage.append(Damage(f"after frame {count}", count,
                                     f"{type(exc).__name__}: {exc}"))
                break
            count += 1
            yield msg
    finally:
        try:
            reader.stop()
        except Exception:
            pass
    cut = _truncation(path, count)
    if cut is not None:
        damage.append(cut)


def replay(path: Path, rover_id: str = DEFAULT_ROVER_ID, progress: bool = False,
           on_frame: Any = None, observers: Sequence[Observer] = ()) -> ReplayResult:
    """Run the monitor pipeline over ``path``; return the pipeline, alerts and any damage.

    ``observers`` are passed to the pipeline (see :class:`MonitorPipeline`)."""
    if not path.is_file():
        raise ReplayError(f"no such log file: {path}")
    if path.suffix.lower() not in SUFFIXES:
        raise ReplayError(f"unknown log format {path.suffix!r}; use one of {' '.join(SUFFIXES)}")
    pipeline = MonitorPipeline(rover_id, observers=observers)
    alerts: list[AlertRecord] = []
    damage: list[Damage] = []
    started = time.perf_counter()
    bar = _Progress(path) if progress else None
    try:
        for msg in _messages(path, damage):
            if msg.is_error_frame and not msg.data:
                pipeline.counts.frames += 1
                continue
            alerts += pipeline.on_frame(
                msg.timestamp, msg.arbitration_id, msg.data, is_extended_id=msg.is_extended_id,
                is_remote_frame=msg.is_remote_frame, is_error_frame=msg.is_error_frame,
                is_fd=msg.is_fd)
            if on_frame is not None:
                on_frame(msg)
            if bar is not None and pipeline.counts.frames % 5000 == 0:
                bar.advance(pipeline.counts.frames)
    finally:
        if bar is not None:
            bar.close()
    return ReplayResult(pipeline, alerts, damage, time.perf_counter() - started)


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

        if not (math.isfinite(args.speed) and args.speed > 0):
            raise ReplayError(f"--speed must be > 0, got {args.speed}")
        self.bus = open_bus(args)
        self.speed = float(args.speed)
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
    show = not args.no_progress and sys.stderr.isatty() and \
        args.log.is_file() and os.path.getsize(args.log) >= PROGRESS_MIN_BYTES
    observers: list[Any] = []
    sender = None
    try:
        if args.mcap is not None:
            from ground_station.foxglove_out import FoxgloveSink

            observers.append(FoxgloveSink(args.rover, mcap_path=args.mcap))
        sender = _BusSender(args) if args.to_bus else None
        result = replay(args.log, args.rover, progress=show, on_frame=sender,
                        observers=observers)
    finally:
        if sender is not None:
            sender.close()
        for observer in observers:
            observer.close()
    out: IO[str] | None = None
    if args.alerts == "-":
        out = sys.stdout
    elif args.alerts:
        out = open(args.alerts, "w", encoding="utf-8")  # noqa: SIM115
    try:
        if out is not None:
            for record in result.alerts:
                out.write(to_json(record) + "\n")
    finally:
        if out is not None and out is not sys.stdout:
            out.close()
    summary = sys.stderr if args.alerts == "-" else sys.stdout
    p = result.pipeline
    rate = p.counts.frames / result.elapsed_s if result.elapsed_s > 0 else float("inf")
    print(f"{args.log}: {p.counts.frames} frames in {result.elapsed_s:.2f} s "
          f"({rate:,.0f} frames/s), {len(result.alerts)} alert transitions", file=summary)
    for name, counts in p.summary_rows():
        print(f"  {name}: " + " ".join(f"{k}={v}" for k, v in sorted(counts.items())),
              file=summary)
    for record in result.alerts:
        print(f"  t={record.t:.3f}  {record.headline()}", file=summary)
    if sender is not None:
        print(f"  re-published {sender.sent} frames at {args.speed:g}x", file=summary)
    if result.damage:
        for d in result.damage[:10]:
            print(f"  damaged at {d.position} (after {d.frames_before} good frames): {d.error}",
                  file=summary)
        if len(result.damage) > 10:
            print(f"  ... {len(result.damage) - 10} more damaged places", file=summary)
        first = result.damage[0]
        print(f"error: {args.log} is damaged in {len(result.damage)} place(s), first at "
              f"{first.position} ({first.error}); the {p.counts.frames} good frames were "
              "replayed", file=sys.stderr)
        return 1
    return 0
