"""Log reading speed: ``replay``'s reader beside python-can's ``can.LogReader``, per format.

Writes ``--frames`` 8-byte frames with python-can's own writer in each format, then reads each
file with both and prints frames per second of CPU time (best of ``--repeats``, the two
interleaved so machine load hits both alike). Both must read the same number of frames.

Usage: ``python benchmarks/bench_logread.py [--frames 200000] [--repeats 5]``.
Prints a table; makes no assertions.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import can

from ground_station.logread import RecordedLog

FORMATS = (".log", ".blf", ".asc", ".csv", ".trc", ".log.gz")


def write(path: Path, frames: int) -> None:
    writer = can.Logger(str(path))
    for i in range(frames):
        writer.on_message_received(can.Message(
            timestamp=1.8e9 + i * 1e-3, arbitration_id=0x100 + i % 16,
            data=bytes([i % 256]) * 8, is_extended_id=False))
    writer.stop()


def cpu_s(fn: Callable[[], int]) -> tuple[int, float]:
    """``fn()``'s result and the CPU seconds it took."""
    start = time.process_time()
    n = fn()
    return n, time.process_time() - start


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=200_000)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    print(f"{args.frames:,} frames per file, best of {args.repeats}, CPU time")
    print(f"{'format':10s} {'python-can /s':>14s} {'replay /s':>12s} {'ratio':>7s}")
    with tempfile.TemporaryDirectory() as tmp:
        for suffix in FORMATS:
            path = Path(tmp) / f"run{suffix}"
            write(path, args.frames)
            readers: dict[str, Callable[[], int]] = {
                "python-can": lambda p=path: sum(1 for _ in can.LogReader(str(p))),
                "replay": lambda p=path: sum(1 for _ in RecordedLog(p))}
            best = dict.fromkeys(readers, float("inf"))
            counts = {}
            for _ in range(args.repeats):
                for name, fn in readers.items():
                    counts[name], dt = cpu_s(fn)
                    best[name] = min(best[name], dt)
            pc, ours = args.frames / best["python-can"], args.frames / best["replay"]
            same = "" if counts["python-can"] == counts["replay"] else "  FRAME COUNTS DIFFER"
            print(f"{suffix:10s} {pc:14,.0f} {ours:12,.0f} {ours / pc:7.2f}{same}")


if __name__ == "__main__":
    main()
