"""CPU time of starting ``rover-hil`` against ``import can`` (best of 5, user + system).

The hot path (codec, checker, stream judge, pipeline) does not import cantools or python-can,
and the bus options do not import python-can either, so ``rover-hil replay --help`` should
cost well under ``python -c "import can"``. Run: ``python benchmarks/bench_startup.py``.
"""

from __future__ import annotations

import os
import subprocess
import sys

COMMANDS = {
    "python -c pass": [sys.executable, "-c", "pass"],
    "python -c 'import can'": [sys.executable, "-c", "import can"],
    "python -c 'import protocols.checker'": [sys.executable, "-c", "import protocols.checker"],
    "rover-hil replay --help": [sys.executable, "-m", "rover_hil", "replay", "--help"],
    "rover-hil monitor --help": [sys.executable, "-m", "rover_hil", "monitor", "--help"],
}


def cpu_s(argv: list[str]) -> float:
    """User + system CPU seconds of one run of ``argv``."""
    before = os.times()
    subprocess.run(argv, stdout=subprocess.DEVNULL, check=True)
    after = os.times()
    return (after.children_user - before.children_user) + (
        after.children_system - before.children_system)


def main() -> None:
    for name, argv in COMMANDS.items():
        best = min(cpu_s(argv) for _ in range(5))
        print(f"{name:40s} {best:6.3f} s CPU")


if __name__ == "__main__":
    main()
