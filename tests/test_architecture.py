"""The shape of the code, kept by one test: a pure core, a light hot path, two separate sides.

Each core module (physics, faults, codecs, checker, stream judge, detectors, pipelines) is
imported in a fresh interpreter (``python -c``), and what that import brought into
``sys.modules`` is checked: no bus (``can``), no network (``zenoh``, ``socket``,
``pymavlink.mavutil``), no threads or processes, and, for the wire hot path (codec, checker,
stream judge, pipeline), no ``cantools`` either (it imports python-can: ~0.6 s of CPU at every
start). ``time`` is loaded by the interpreter itself before any import, so for it the module's
namespace is checked instead: no core module holds the ``time`` module or one of its functions.
``emulator`` and ``ground_station`` never import each other, and ``protocols`` (the contract)
imports neither.

Named exceptions, with their reason: ``ground_station.baseline`` uses filterpy, whose imports
(scipy, matplotlib helpers) load ``threading``, ``socket`` and ``subprocess``; the baseline
itself calls none of them. ``ground_station.detector_bank`` compiles the detector with numba,
whose import loads ``threading``, ``socket``, ``subprocess``, ``select`` and ``signal``; the
kernel calls none of them, and the FDI imports it only when a ``RoverFdi`` is made, so the
pipeline's import stays light. ``ground_station.mavlink_out`` uses pymavlink's generated dialect,
which loads ``threading``; it never imports ``mavutil`` (the transport).
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

IO_MODULES = frozenset({"can", "zenoh", "socket", "threading", "asyncio", "select",
                        "subprocess", "signal", "multiprocessing", "pymavlink.mavutil"})
HOT_PATH_EXTRA = frozenset({"cantools"})

HOT_PATH = ["protocols.crc", "protocols.telemetry", "protocols.checker", "protocols.stream",
            "ground_station.pipeline"]
CORE = [
    "protocols.domain", "protocols.motor", "protocols.alerts", "protocols.keys",
    "protocols.control", "protocols.mavlink_signing", "protocols.loopback",
    "emulator.motor", "emulator.faults", "emulator.thermal", "emulator.rover",
    "emulator.control", "emulator.mission", "emulator.sim", "emulator.sensors",
    "emulator.runtime",
    "ground_station.detector", "ground_station.detector_bank", "ground_station.lifecycle",
    "ground_station.fdi",
    "ground_station.baseline", "ground_station.mavlink_out", "ground_station.errors",
    "protocols.errors", "emulator.errors",
]
#: module -> modules it may load anyway, and why (see the module docstring)
EXCEPTIONS: dict[str, frozenset[str]] = {
    "ground_station.baseline": frozenset({"threading", "socket", "subprocess", "select",
                                          "signal"}),  # via filterpy
    "ground_station.mavlink_out": frozenset({"threading"}),  # via pymavlink's dialect
    "ground_station.detector_bank": frozenset({"threading", "socket", "subprocess", "select",
                                               "signal"}),  # via numba
}

_PROBE = """
import json, sys, time, types
before = set(sys.modules)
module = __import__(sys.argv[1], fromlist=["_"])
new = sorted(set(sys.modules) - before)
uses_time = sorted(
    name for name, value in vars(module).items()
    if value is time or (callable(value) and getattr(value, "__module__", None) == "time"))
print(json.dumps({"new": new, "uses_time": uses_time}))
"""


@pytest.fixture(scope="module")
def imports() -> dict[str, dict[str, list[str]]]:
    """What importing each module in a fresh interpreter loads (probes run side by side)."""
    procs = {name: subprocess.Popen([sys.executable, "-c", _PROBE, name], cwd=ROOT,
                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for name in HOT_PATH + CORE}
    out = {}
    for name, proc in procs.items():
        stdout, stderr = proc.communicate(timeout=120)
        assert proc.returncode == 0, f"{name}: {stderr}"
        out[name] = json.loads(stdout.strip().splitlines()[-1])
    return out


def _forbidden_loaded(new: list[str], forbidden: frozenset[str]) -> list[str]:
    return sorted(n for n in new
                  if n.split(".")[0] in forbidden or any(n == f or n.startswith(f + ".")
                                                         for f in forbidden))


@pytest.mark.parametrize("module", HOT_PATH + CORE)
def test_core_modules_load_no_io(module: str, imports: dict[str, dict[str, list[str]]]) -> None:
    forbidden = IO_MODULES - EXCEPTIONS.get(module, frozenset())
    if module in HOT_PATH:
        forbidden |= HOT_PATH_EXTRA
    loaded = _forbidden_loaded(imports[module]["new"], forbidden)
    assert not loaded, f"importing {module} loads {loaded}"
    assert not imports[module]["uses_time"], f"{module} uses {imports[module]['uses_time']}"


def test_the_probe_sees_what_it_looks_for(imports: dict[str, dict[str, list[str]]]) -> None:
    # The same probe on an adapter that does I/O finds it: the test above can fail. (The bus
    # adapter imports python-can only when a bus is opened, so that --help stays cheap.)
    done = subprocess.run([sys.executable, "-c", _PROBE, "protocols.bus"], cwd=ROOT,
                          capture_output=True, text=True, timeout=120, check=True)
    probe = json.loads(done.stdout.strip().splitlines()[-1])
    assert {"socket", "select"} <= set(probe["new"]) and "can" not in probe["new"]
    assert probe["uses_time"] == ["time"]
    # ... and the reference codec does load cantools, lazily, when it is used.
    code = ("import sys, protocols.telemetry as t; assert 'cantools' not in sys.modules; "
            "t.decode_motor_telemetry(0x201, t.encode_motor_telemetry(1, 0.1, 1.0, 2.0, 0)); "
            "print('cantools' in sys.modules)")
    lazy = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                          text=True, timeout=120, check=True)
    assert lazy.stdout.strip() == "True"


def _static_imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


@pytest.mark.parametrize("package,forbidden", [("emulator", "ground_station"),
                                               ("ground_station", "emulator"),
                                               ("protocols", "emulator"),
                                               ("protocols", "ground_station")])
def test_the_two_sides_never_import_each_other(package: str, forbidden: str) -> None:
    # Static, not sys.modules: a lazy import inside a function counts too.
    for path in sorted((ROOT / package).glob("*.py")):
        roots = {name.split(".")[0] for name in _static_imports(path)}
        assert forbidden not in roots, f"{path.name} imports {forbidden}"
