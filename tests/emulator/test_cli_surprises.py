"""Command-line behaviour that used to surprise: stacked shorts, stale status digits, broken
pipes, unknown missions, the schema's names in errors, options that make no sense together,
oversized scenarios, and the emulator's own bus frames piling up unread."""

from __future__ import annotations

import argparse
import io
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from emulator import cli_emulate
from emulator.errors import ParameterError
from emulator.faults import MAX_SCENARIO_BYTES
from emulator.mission import builtin_mission, builtin_missions
from emulator.runtime import EmulatorCore
from emulator.sim import RoverSim
from protocols.control import (
    InjectRequest,
    ShortCircuitModel,
    request_from_json,
    request_to_json,
)
from rover_hil.cli import main


def _core() -> EmulatorCore:
    sim = RoverSim(mission=builtin_mission("patrol"), rng=np.random.default_rng(1))
    return EmulatorCore(sim, "rover1", rng=np.random.default_rng(2))


def _shorts(core: EmulatorCore) -> list[tuple[int, str, float]]:
    status = core.status()
    return [(f.wheel, f.model.value if f.model else "", f.ratio or 0.0) for f in status.faults]


# -- inject replaces; --add stacks ----------------------------------------------------------------


def test_inject_replaces_the_wheels_short_and_add_stacks_one() -> None:
    core = _core()
    for ratio in (0.1, 0.2, 0.3):
        assert core.handle(InjectRequest(2, ShortCircuitModel.B, ratio)).ok
    assert _shorts(core) == [(2, "B", pytest.approx(0.3))]
    reply = core.handle(InjectRequest(2, ShortCircuitModel.A, 0.05, add=True))
    assert reply.ok and "added" in reply.message
    assert _shorts(core) == [(2, "B", pytest.approx(0.3)), (2, "A", pytest.approx(0.05))]
    assert core.handle(InjectRequest(1, ShortCircuitModel.A, 0.1)).ok  # other wheels stay
    assert core.handle(InjectRequest(2, ShortCircuitModel.B, 0.4)).ok
    assert sorted(_shorts(core)) == [(1, "A", pytest.approx(0.1)), (2, "B", pytest.approx(0.4))]


def test_add_and_intermittent_fields_round_trip_on_the_wire() -> None:
    request = InjectRequest(3, ShortCircuitModel.A, 0.2, add=True, period_s=2.0, duty=0.25)
    assert request_from_json(request_to_json(request)) == request
    plain = InjectRequest(3, ShortCircuitModel.A, 0.2)
    assert "add" not in request_to_json(plain)
    assert request_from_json(request_to_json(plain)) == plain


def test_inject_cli_has_add() -> None:
    from emulator.cli_control import add_arguments, request_from_args

    parser = argparse.ArgumentParser()
    add_arguments(parser, "inject")
    args = parser.parse_args(["--wheel", "2", "--model", "b", "--ratio", "0.3", "--add"])
    args.verb = "inject"
    assert request_from_args(args) == InjectRequest(2, ShortCircuitModel.B, 0.3, add=True)


# -- status line ----------------------------------------------------------------------------------


@pytest.mark.parametrize("tty", [True, False])
def test_status_line_leaves_no_stale_characters(tty: bool) -> None:
    out = io.StringIO()
    printer = cli_emulate.StatusPrinter(out, is_tty=tty)
    printer("t=  100.00 s  sent 123456")
    printer("t=  100.50 s  sent 7")
    second = out.getvalue().split("\r")[-1]
    if tty:
        assert second == "t=  100.50 s  sent 7\x1b[K"
    else:
        assert second.rstrip(" ") == "t=  100.50 s  sent 7"
        assert len(second) == len("t=  100.00 s  sent 123456")


def test_status_line_text_names_faults() -> None:
    core = _core()
    core.handle(InjectRequest(4, ShortCircuitModel.A, 0.25))
    core.advance_to(0.1)
    line = cli_emulate.status_line(core, 42)
    assert "W4 A 0.25" in line and line.endswith("sent 42") and "\r" not in line


# -- broken pipe ----------------------------------------------------------------------------------


def test_broken_pipe_exits_quietly() -> None:
    """``rover-hil ... | head -1``: the reader closes the pipe; no ``error:`` line, no traceback."""
    read_end, write_end = os.pipe()
    os.close(read_end)  # the reader is gone before anything is written
    try:
        done = subprocess.run([sys.executable, "-m", "rover_hil", "emulate", "--help"],
                              stdout=write_end, stderr=subprocess.PIPE, text=True, timeout=60)
    finally:
        os.close(write_end)
    assert done.stderr == ""
    assert done.returncode in (0, 141)


def test_broken_pipe_inside_a_verb_is_quiet(monkeypatch: pytest.MonkeyPatch,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    import rover_hil.cli as cli

    class Verb:
        @staticmethod
        def add_arguments(parser: argparse.ArgumentParser, verb: str) -> None:
            pass

        @staticmethod
        def run(args: argparse.Namespace) -> int:
            raise BrokenPipeError(32, "Broken pipe")

    real_import = cli.importlib.import_module
    monkeypatch.setattr(cli.importlib, "import_module",
                        lambda name: Verb if name == "emulator.cli_control" else real_import(name))
    assert main(["status"]) == 141
    assert capsys.readouterr().err == ""


# -- missions, names, combinations ---------------------------------------------------------------


def test_unknown_mission_lists_the_built_in_ones(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["emulate", "--mission", "nosuch", "--no-control", "--duration", "1"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: no mission 'nosuch'")
    for name in builtin_missions():
        assert name in err


def _emulate_args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    cli_emulate.add_arguments(parser, "emulate")
    return parser.parse_args(list(argv))


@pytest.mark.parametrize("argv,message", [
    (["--mavlink-key", "k.key"], "--mavlink-key needs --mavlink-inject"),
    (["--mavlink-insecure"], "--mavlink-insecure needs --mavlink-inject"),
    (["--zenoh-insecure", "--zenoh-users", "u.txt"], "not both"),
    (["--no-control", "--zenoh-insecure"], "--no-control opens no zenoh channel"),
    (["--mavlink-inject", "udpin:127.0.0.1:14560"], "needs --mavlink-key"),
    (["--fault", "wheel=2.9,model=B,ratio=0.3"],
     "--fault wheel=2.9,model=B,ratio=0.3: wheel must be an integer 1-4"),
    (["--fault", "wheel=2,model=B,ratio=0.3,at=1e308"], "at must be a number in [0, 1e+06]"),
    (["--fault", "wheel=2,kind=wear"], "kind must be one of short_circuit, friction"),
    (["--rate", "5000"], "--rate must be 10-1000 Hz, got 5000.0"),
])
def test_option_combinations_and_values_are_refused(argv: list[str], message: str) -> None:
    args = _emulate_args(*argv)
    with pytest.raises(ParameterError) as info:
        cli_emulate._check(args)
        cli_emulate._faults(args)
    assert message in str(info.value)


def test_users_file_readable_by_others_is_refused(tmp_path: Path) -> None:
    users = tmp_path / "users.txt"
    users.write_text("op:pw\n")
    users.chmod(0o644)
    with pytest.raises(PermissionError, match=f"chmod 600 {users}"):
        cli_emulate._check(_emulate_args("--zenoh-users", str(users)))
    users.chmod(0o600)
    cli_emulate._check(_emulate_args("--zenoh-users", str(users)))


def test_scenario_file_size_is_capped(tmp_path: Path) -> None:
    big = tmp_path / "big.json"
    entry = json.dumps({"wheel": 1, "model": "A", "ratio": 0.1})
    with open(big, "w") as f:
        f.write('{"faults": [' + entry)
        while f.tell() <= MAX_SCENARIO_BYTES:
            f.write(", " + entry)
        f.write("]}")
    with pytest.raises(ParameterError, match="larger than 1024 KiB"):
        cli_emulate.read_scenario(big)
    small = tmp_path / "s.json"
    small.write_text('{"faults": [{"wheel": 2, "model": "B", "ratio": 0.3, "at": 5}]}')
    (fault,) = cli_emulate.read_scenario(small)
    assert fault.wheel == 2 and fault.schedule.onset_s == 5.0


# -- the emulator's own frames do not pile up in its receive buffer ------------------------------


def test_emulator_drains_its_own_bus_frames() -> None:
    from emulator.runtime import OutFrame
    from tests.integration.conftest import GROUP, free_udp_port

    args = _emulate_args("-i", "udp_multicast", "-c", GROUP, "--bus-kwargs",
                         f"port={free_udp_port(__import__('socket').AF_INET6)}",
                         "--bus-kwargs", "hop_limit=0")
    args.log = None
    outputs = cli_emulate._Outputs(args)
    try:
        frames = [OutFrame(k * 0.01, 0x201, bytes(8)) for k in range(50)]
        outputs.send(frames, time.time(), 1.0)
        assert outputs.sent == 50
        deadline = time.monotonic() + 5.0
        while outputs.drained < 50 and time.monotonic() < deadline:
            outputs.drain()
        assert outputs.drained == 50  # exactly our own frames came back, and were read
        assert outputs.drain() == 0
        assert outputs.bus.recv(timeout=0) is None
    finally:
        outputs.close()
        outputs.close()  # harmless twice


# -- zenoh channel: closed by default, opened only on request ------------------------------------


def test_zenoh_insecure_says_so_and_makes_no_credential(capsys: pytest.CaptureFixture[str],
                                                        tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    from protocols.zenoh_config import session_credentials_path
    from tests.integration.conftest import free_tcp_port

    runtime = tmp_path / "run"
    runtime.mkdir(mode=0o700)
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(runtime))
    port = free_tcp_port()
    control, credential = cli_emulate._open_control(
        _emulate_args("--zenoh-insecure", "--zenoh-port", str(port)))
    control.close()
    assert credential is None and not session_credentials_path(port).exists()
    assert "warning: --zenoh-insecure: any local account can inject faults" in \
        capsys.readouterr().err
    control, credential = cli_emulate._open_control(_emulate_args("--zenoh-port", str(port)))
    control.close()
    assert credential is not None and credential[0] == session_credentials_path(port)
    assert credential[0].parent == runtime


def test_intermittent_short_reaches_the_simulation() -> None:
    from emulator.faults import ShortCircuitFault

    core = _core()
    assert core.handle(InjectRequest(1, ShortCircuitModel.B, 0.3, period_s=2.0, duty=0.25)).ok
    (fault,) = core.sim.faults
    assert isinstance(fault, ShortCircuitFault)
    assert (fault.schedule.period_s, fault.schedule.duty) == (2.0, 0.25)
    t0 = fault.schedule.onset_s
    assert fault.ratio_at(t0 + 0.1) == pytest.approx(0.3)
    assert fault.ratio_at(t0 + 1.0) == 0.0  # off for the rest of each period


def test_mavlink_summary_counts_instead_of_printing_each_drop() -> None:
    from emulator.mavlink_inject import InjectCounters, SignatureVerdict

    counters = InjectCounters(datagrams=10_003, commands=3, garbage_datagrams=10_000,
                              warnings_suppressed=9_999)
    counters.drop(SignatureVerdict.UNSIGNED)
    assert cli_emulate.mavlink_summary(counters) == (
        "MAVLink injection: 10003 datagrams, 3 commands, 10000 with garbage, dropped 1 "
        "unsigned (9999 warnings not shown)")
