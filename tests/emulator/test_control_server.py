"""The emulator's control queryable and the inject/clear/status verbs, end to end on loopback.

A fake emulator (a handler holding faults in a dict) stands in for the real one; the server is
polled from a background thread, as the emulator's main loop would.
"""

from __future__ import annotations

import json
import socket
import threading
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest
import zenoh

import emulator.cli_control as cli_control
from emulator.cli_control import EmulatorUnreachable, send_request
from emulator.control_server import ControlServer, ControlServerError
from protocols.control import (
    ClearRequest,
    ControlReply,
    ControlRequest,
    FaultSummary,
    InjectRequest,
    ShortCircuitModel,
    StatusReport,
    StatusRequest,
    reply_from_json,
    request_to_json,
)
from protocols.keys import RoverKeys
from protocols.zenoh_config import (
    LOOPBACK_HOST,
    UserPassword,
    ZenohSetupError,
    loopback_config,
    open_session,
    wait_for_peer,
)
from rover_hil.cli import main
from tests.waits import liveliness_token_seen, until, wait_for_queryable


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((LOOPBACK_HOST, 0))
        return int(s.getsockname()[1])


@dataclass
class FakeEmulator:
    """Holds short circuits per wheel; refuses a second fault on the same wheel."""

    rover: str = "rover1"
    t_s: float = 12.5
    faults: dict[int, InjectRequest] = field(default_factory=dict)
    calls: int = 0
    threads: set[int] = field(default_factory=set)
    fail_with: Exception | None = None

    def __call__(self, request: ControlRequest) -> ControlReply:
        self.calls += 1
        self.threads.add(threading.get_ident())
        if self.fail_with is not None:
            raise self.fail_with
        if isinstance(request, InjectRequest):
            if request.wheel in self.faults:
                return ControlReply.failure(f"wheel {request.wheel} already has a fault")
            self.faults[request.wheel] = request
            return ControlReply.success(f"wheel {request.wheel} shorted")
        if isinstance(request, ClearRequest):
            wheels = list(self.faults) if request.wheel is None else [request.wheel]
            removed = sum(self.faults.pop(w, None) is not None for w in wheels)
            return ControlReply.success(f"cleared {removed} fault(s)")
        return ControlReply.success(status=StatusReport(
            rover=self.rover, t_s=self.t_s, frames_sent={w: 100 * w for w in (1, 2, 3, 4)},
            faults=tuple(FaultSummary(wheel=f.wheel, model=f.model, ratio=f.ratio,
                                      onset_s=self.t_s, ramp_s=f.ramp_s)
                         for f in self.faults.values()),
        ))


class Poller:
    """Polls a server from one background thread, like the emulator's main loop."""

    def __init__(self, server: ControlServer, handler: FakeEmulator) -> None:
        self.server, self.handler = server, handler
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    @property
    def ident(self) -> int | None:
        return self._thread.ident

    def _run(self) -> None:
        while not self._stop.is_set():
            if self.server.poll(self.handler) == 0:
                self._stop.wait(0.001)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)


@dataclass
class Running:
    port: int
    server: ControlServer
    handler: FakeEmulator
    poller: Poller


@pytest.fixture
def running() -> Iterator[Running]:
    port = free_port()
    handler = FakeEmulator()
    with ControlServer("rover1", loopback_config(listen_port=port)) as server:
        poller = Poller(server, handler)
        try:
            yield Running(port, server, handler, poller)
        finally:
            poller.stop()


@pytest.fixture
def client_of(running: Running) -> Iterator[zenoh.Session]:
    with open_session(loopback_config(connect_ports=[running.port])) as session:
        assert wait_for_peer(session, 5.0)
        # The link comes up before the server's queryable is known here: a query sent in
        # between matches nothing and ends with no reply (tests/waits.py).
        assert wait_for_queryable(session, RoverKeys().control)
        yield session


def ask(session: zenoh.Session, payload: bytes | str | None, selector: str | None = None
        ) -> ControlReply:
    replies = list(session.get(selector or RoverKeys().control, payload=payload, timeout=5.0))
    assert len(replies) == 1 and replies[0].ok is not None
    return reply_from_json(replies[0].ok.payload.to_bytes())


# --------------------------------------------------------------------------------------------
# The server


def test_status_round_trip_over_zenoh(running: Running, client_of: zenoh.Session) -> None:
    reply = ask(client_of, request_to_json(StatusRequest()))
    assert reply.ok and reply.status is not None
    assert reply.status.rover == "rover1" and reply.status.t_s == running.handler.t_s
    assert running.server.answered == 1


def test_handler_runs_in_the_polling_thread(running: Running, client_of: zenoh.Session) -> None:
    ask(client_of, request_to_json(StatusRequest()))
    ask(client_of, request_to_json(StatusRequest()))
    assert running.handler.threads == {running.poller.ident}


def test_malformed_request_never_reaches_the_handler(
    running: Running, client_of: zenoh.Session
) -> None:
    bad = ask(client_of, b'{"op": "inject", "wheel": 7, "model": "A", "ratio": 0.1}')
    assert not bad.ok and bad.error == "wheel must be 1-4, got 7"
    junk = ask(client_of, b"\xff not json")
    assert not junk.ok and junk.error is not None and "not JSON" in junk.error
    empty = ask(client_of, None)
    assert not empty.ok
    assert running.handler.calls == 0


def test_selector_parameters_work_for_stock_zenoh_tools(
    running: Running, client_of: zenoh.Session
) -> None:
    reply = ask(client_of, None, "rover/rover1/control?op=inject;wheel=3;model=A;ratio=0.2")
    assert reply.ok
    assert running.handler.faults[3] == InjectRequest(3, ShortCircuitModel.A, 0.2)


def test_a_failing_handler_is_answered_and_the_server_goes_on(
    running: Running, client_of: zenoh.Session
) -> None:
    running.handler.fail_with = RuntimeError("simulator exploded")
    reply = ask(client_of, request_to_json(StatusRequest()))
    assert not reply.ok and reply.error is not None and "simulator exploded" in reply.error
    assert running.server.handler_errors == 1
    running.handler.fail_with = None
    assert ask(client_of, request_to_json(StatusRequest())).ok


def test_poll_never_blocks_and_close_is_idempotent() -> None:
    server = ControlServer("rover1", loopback_config(listen_port=free_port()))
    handler = FakeEmulator()
    assert server.poll(handler) == 0
    server.close()
    server.close()
    assert server.closed
    with pytest.raises(ControlServerError):
        server.poll(handler)
    assert handler.calls == 0


def test_liveliness_token_visible_then_gone_after_close() -> None:
    port = free_port()
    server = ControlServer("rover1", loopback_config(listen_port=port))
    key = RoverKeys().alive_emulator
    with open_session(loopback_config(connect_ports=[port])) as client:
        assert wait_for_peer(client, 5.0)
        # The token's declaration may arrive after the link: poll, with a deadline.
        assert until(lambda: liveliness_token_seen(client, key))
        server.close()
        assert until(lambda: not liveliness_token_seen(client, key))


def test_a_borrowed_session_stays_open() -> None:
    with open_session(loopback_config(listen_port=free_port())) as session:
        with ControlServer("rover1", session=session) as server:
            assert server.session is session
        assert not session.is_closed()
        session.put("test/still/open", b"x")


def test_listen_port_in_use_is_a_clear_error() -> None:
    port = free_port()
    with ControlServer("rover1", loopback_config(listen_port=port)):
        with pytest.raises(ZenohSetupError, match="already in use"):
            ControlServer("rover1", loopback_config(listen_port=port))


# --------------------------------------------------------------------------------------------
# The verbs, through the real dispatcher


def run_cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_inject_status_clear_end_to_end(
    running: Running, capsys: pytest.CaptureFixture[str]
) -> None:
    port = str(running.port)
    code, out, err = run_cli(capsys, "inject", "--wheel", "2", "--model", "B", "--ratio",
                             "0.3", "--ramp", "4", "--zenoh-port", port)
    assert (code, err) == (0, "")
    assert "wheel 2 shorted" in out
    assert running.handler.faults[2] == InjectRequest(2, ShortCircuitModel.B, 0.3, 4.0)

    code, out, err = run_cli(capsys, "status", "--zenoh-port", port)
    assert (code, err) == (0, "")
    assert "simulated time 12.500 s" in out
    assert "wheel 2 short circuit model B ratio 0.300" in out
    assert "wheel 4 400" in out

    code, out, _ = run_cli(capsys, "status", "--json", "--zenoh-port", port)
    reply = json.loads(out)
    assert code == 0 and reply["ok"] is True
    assert reply["status"]["frames_sent"] == {"1": 100, "2": 200, "3": 300, "4": 400}
    assert [f["wheel"] for f in reply["status"]["faults"]] == [2]

    code, out, _ = run_cli(capsys, "clear", "--wheel", "2", "--zenoh-port", port)
    assert code == 0 and "cleared 1 fault(s)" in out
    assert running.handler.faults == {}


def test_clear_without_wheel_clears_all(
    running: Running, capsys: pytest.CaptureFixture[str]
) -> None:
    running.handler.faults = {1: InjectRequest(1, ShortCircuitModel.A, 0.1),
                              4: InjectRequest(4, ShortCircuitModel.B, 0.2)}
    code, out, _ = run_cli(capsys, "clear", "--zenoh-port", str(running.port))
    assert code == 0 and "cleared 2 fault(s)" in out and running.handler.faults == {}


def test_refused_request_prints_the_emulators_message(
    running: Running, capsys: pytest.CaptureFixture[str]
) -> None:
    running.handler.faults = {2: InjectRequest(2, ShortCircuitModel.A, 0.1)}
    code, _, err = run_cli(capsys, "inject", "--wheel", "2", "--model", "A", "--ratio", "0.2",
                           "--zenoh-port", str(running.port))
    assert code == 1
    assert err == "error: wheel 2 already has a fault\n"


@pytest.mark.parametrize(
    "argv,message",
    [
        (["inject", "--wheel", "7", "--model", "A", "--ratio", "0.1"],
         "--wheel must be 1-4, got 7"),
        (["inject", "--wheel", "1", "--model", "A", "--ratio", "1.2"],
         "--ratio must be in [0, 1), got 1.2"),
        (["inject", "--wheel", "1", "--model", "C", "--ratio", "0.1"],
         "--model must be A or B, got 'C'"),
        (["inject", "--wheel", "x", "--model", "A", "--ratio", "0.1"],
         "--wheel must be 1-4, got 'x'"),
        (["inject", "--wheel", "1", "--model", "A", "--ratio", "0.1", "--ramp", "-2"],
         "--ramp must be a number of seconds in [0, 1e+06], got -2.0"),
        (["inject", "--wheel", "1", "--model", "A", "--ratio", "0.1", "--ramp", "1e308"],
         "--ramp must be a number of seconds in [0, 1e+06], got 1e+308"),
        (["clear", "--wheel", "0"], "--wheel must be 1-4, got 0"),
        (["status", "--rover", "a/b"], "rover id must not contain '/'"),
        (["status", "--zenoh-user", "op"], "give both --zenoh-user and --zenoh-password"),
        (["status", "--timeout", "0"], "timeout must be a number > 0"),
        (["status", "--zenoh-port", "70000"], "port must be an integer 1-65535"),
    ],
)
def test_bad_command_lines_fail_locally_with_one_line(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    def no_network(*_args: object, **_kwargs: object) -> None:
        raise AssertionError("a bad command line must not open a session")

    monkeypatch.setattr(cli_control, "open_session", no_network)
    code, out, err = run_cli(capsys, *argv)
    assert code == 2 and out == ""
    assert err.startswith(f"error: {message}") and err.count("\n") == 1
    assert "Traceback" not in err


def test_lowercase_model_is_accepted(running: Running, capsys: pytest.CaptureFixture[str]
                                     ) -> None:
    code, _, _ = run_cli(capsys, "inject", "--wheel", "1", "--model", "b", "--ratio", "0.1",
                         "--zenoh-port", str(running.port))
    assert code == 0 and running.handler.faults[1].model is ShortCircuitModel.B


def test_default_timeout_is_two_and_a_half_seconds() -> None:
    import argparse

    parser = argparse.ArgumentParser()
    cli_control.add_arguments(parser, "status")
    args = parser.parse_args([])
    assert args.timeout_s == cli_control.DEFAULT_TIMEOUT_S == 2.5
    assert args.zenoh_port == 7450 and args.rover == "rover1"


def test_no_emulator_is_said_in_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    port = free_port()
    code, out, err = run_cli(capsys, "status", "--zenoh-port", str(port), "--timeout", "0.3")
    assert code == 3 and out == ""
    assert err == f"error: no emulator answering on tcp/127.0.0.1:{port} (rover rover1)\n"


def test_send_request_honours_its_timeout_parameter() -> None:
    with pytest.raises(EmulatorUnreachable, match="no emulator answering"):
        send_request(StatusRequest(), port=free_port(), timeout_s=0.05)
    with pytest.raises(ValueError):
        send_request(StatusRequest(), port=free_port(), timeout_s=float("inf"))


def test_an_emulator_that_does_not_poll_is_reported_alive_but_silent(
    capsys: pytest.CaptureFixture[str],
) -> None:
    port = free_port()
    with ControlServer("rover1", loopback_config(listen_port=port)):
        code, _, err = run_cli(capsys, "status", "--zenoh-port", str(port), "--timeout", "0.3")
    assert code == 3, err
    assert "is alive but did not answer within 0.3 s" in err


def test_wrong_rover_id_says_who_is_there(
    running: Running, capsys: pytest.CaptureFixture[str]
) -> None:
    code, _, err = run_cli(capsys, "status", "--rover", "rover2", "--zenoh-port",
                           str(running.port), "--timeout", "0.3")
    assert code == 3
    assert f"no emulator answering on tcp/127.0.0.1:{running.port} (rover rover2)" in err
    assert "rover/rover1/alive/emulator" in err


def test_user_password_auth(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    dictionary = tmp_path / "users.txt"
    dictionary.write_text("operator:s3cret\n")
    creds = tmp_path / "creds.txt"
    creds.write_text("operator:s3cret\n")
    creds.chmod(0o600)
    port = free_port()
    handler = FakeEmulator()
    config = loopback_config(listen_port=port, usrpwd_dictionary_file=dictionary)
    with ControlServer("rover1", config) as server:
        poller = Poller(server, handler)
        try:
            code, _, err = run_cli(capsys, "status", "--zenoh-port", str(port),
                                   "--zenoh-user", "operator", "--zenoh-password", "s3cret")
            assert (code, err) == (0, "")
            code, _, err = run_cli(capsys, "status", "--zenoh-port", str(port),
                                   "--zenoh-credentials", str(creds))
            assert (code, err) == (0, "")
            code, _, err = run_cli(capsys, "status", "--zenoh-port", str(port), "--timeout",
                                   "0.3", "--zenoh-user", "operator", "--zenoh-password", "no")
            assert code == 3
            assert err.startswith("error: authentication failed or no emulator on "
                                  f"tcp/127.0.0.1:{port}")
            code, _, err = run_cli(capsys, "status", "--zenoh-port", str(port),
                                   "--timeout", "0.3")
            assert code == 3 and "authentication failed" in err
        finally:
            poller.stop()
    # Only the status requests with the right credentials reached the emulator.
    assert handler.calls == 2


def test_send_request_with_credentials_object(tmp_path: Path) -> None:
    dictionary = tmp_path / "users.txt"
    dictionary.write_text("op:pw\n")
    port = free_port()
    handler = FakeEmulator()
    with ControlServer("rover1", loopback_config(listen_port=port,
                                                 usrpwd_dictionary_file=dictionary)) as server:
        poller = Poller(server, handler)
        try:
            reply = send_request(InjectRequest(4, ShortCircuitModel.A, 0.05), port=port,
                                 auth=UserPassword("op", "pw"))
        finally:
            poller.stop()
    assert reply.ok and 4 in handler.faults


def test_status_from_a_separate_process(running: Running) -> None:
    import subprocess
    import sys

    done = subprocess.run(
        [sys.executable, "-m", "rover_hil", "status", "--json", "--zenoh-port",
         str(running.port)],
        capture_output=True, text=True, timeout=30,
    )
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["status"]["rover"] == "rover1"
