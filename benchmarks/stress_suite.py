"""Flake hunt: the whole test suite N times in a row beside CPU hogs.

Each run is ``python -m pytest`` (the README's test command, plus any arguments given after
``--``) in a fresh process, from the project's root, while ``--hogs`` busy-loop processes
(default 1) compete for the CPU: the load under which a race between processes, threads or
zenoh declarations shows up. Prints PASS/FAIL per run with its wall time, the pytest summary
line and the failing tests, then ``k/N green``; each run's full output goes to
``--out``/run-<i>.log. Exit status 0 only if every run was green.

Usage: ``python benchmarks/stress_suite.py [--runs 10] [--hogs 1] [--out out/stress]
[-- PYTEST ARGS]``. Takes about as long as N suite runs (about 2.5 min each on 2 cores with
one hog).
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
HOG = "while True:\n    pass\n"
#: one suite run that takes longer than this is killed and counted as a failure (s)
RUN_TIMEOUT_S = 1800.0


@contextmanager
def cpu_hogs(count: int) -> Iterator[list[subprocess.Popen[bytes]]]:
    """``count`` busy-loop processes for the duration of the block (killed on exit)."""
    hogs = [subprocess.Popen([sys.executable, "-c", HOG]) for _ in range(count)]
    try:
        yield hogs
    finally:
        for hog in hogs:
            hog.kill()
        for hog in hogs:
            hog.wait(timeout=10)


def summary_line(output: str) -> str:
    """pytest's last ``N passed, ...`` line, without its ``=`` decoration."""
    for line in reversed(output.splitlines()):
        if re.search(r"\d+ (passed|failed|error)", line):
            return line.strip("= ")
    return "(no pytest summary)"


def failures(output: str) -> list[str]:
    """The ``FAILED``/``ERROR`` lines of pytest's short summary."""
    return [line for line in output.splitlines() if line.startswith(("FAILED ", "ERROR "))]


def run_suite(pytest_args: list[str], log: Path) -> tuple[bool, float, str]:
    """One full suite run; returns (green, wall time in s, its output).

    The run gets a process group of its own, so that on a timeout or an interrupt the
    processes its tests started go with it.
    """
    argv = [sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "-rfE", *pytest_args]
    start = time.monotonic()
    with subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                          text=True, start_new_session=True) as run:
        try:
            output, _ = run.communicate(timeout=RUN_TIMEOUT_S)
            green = run.returncode == 0
        except subprocess.TimeoutExpired:
            os.killpg(run.pid, signal.SIGKILL)
            output, _ = run.communicate()
            output, green = output + f"\nkilled after {RUN_TIMEOUT_S:g} s\n", False
        except BaseException:
            os.killpg(run.pid, signal.SIGKILL)
            raise
    wall_s = time.monotonic() - start
    log.write_text(output)
    return green, wall_s, output


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt(signal.Signals(signum).name)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=10, help="suite runs in a row (default 10)")
    parser.add_argument("--hogs", type=int, default=1,
                        help="busy-loop processes beside the suite (default 1; 0 for none)")
    parser.add_argument("--out", type=Path, default=ROOT / "out" / "stress",
                        help="directory for each run's output (default out/stress)")
    parser.add_argument("pytest_args", nargs="*", help="passed to pytest (after --)")
    args = parser.parse_args(argv)
    if args.runs < 1 or args.hogs < 0:
        parser.error("--runs must be >= 1 and --hogs >= 0")
    args.out.mkdir(parents=True, exist_ok=True)
    # Stop cleanly (hogs and the current run killed) on SIGINT or SIGTERM, even when started
    # in the background, where SIGINT would otherwise be ignored.
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, _interrupt)
    green_runs = 0
    print(f"{args.runs} runs of python -m pytest {' '.join(args.pytest_args)} beside "
          f"{args.hogs} CPU hog(s); logs in {args.out}", flush=True)
    done_runs = 0
    try:
        with cpu_hogs(args.hogs):
            for i in range(1, args.runs + 1):
                green, wall_s, output = run_suite(args.pytest_args, args.out / f"run-{i}.log")
                green_runs += green
                done_runs = i
                print(f"run {i}/{args.runs}: {'PASS' if green else 'FAIL'} ({wall_s:.0f} s) "
                      f"{summary_line(output)}", flush=True)
                for line in failures(output):
                    print(f"    {line}", flush=True)
    except KeyboardInterrupt as exc:
        print(f"interrupted ({exc}) after {done_runs} runs: {green_runs}/{done_runs} green")
        return 130
    print(f"{green_runs}/{args.runs} green")
    return 0 if green_runs == args.runs else 1


if __name__ == "__main__":
    sys.exit(main())
