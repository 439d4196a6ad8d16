"""Recorder: a failing write stops the recording, never the caller; periodic flush; formats."""

from __future__ import annotations

import errno
import io
from pathlib import Path
from typing import Any

import can
import pytest

from protocols.recording import (
    LIVE_SUFFIXES,
    Recorder,
    RecordingError,
    check_live_suffix,
)
from rover_hil.cli import main


class Clock:
    def __init__(self) -> None:
        self.t_s = 0.0

    def __call__(self) -> float:
        return self.t_s


class FakeWriter:
    """A python-can writer stand-in: a file object, a message list, scripted failures."""

    def __init__(self, fail_after: int | None = None, fail_stop: bool = False) -> None:
        self.file = io.StringIO()
        self.messages: list[Any] = []
        self.flushes = 0
        self.stopped = 0
        self.fail_after = fail_after
        self.fail_stop = fail_stop
        original = self.file.flush

        def flush() -> None:
            self.flushes += 1
            original()

        self.file.flush = flush  # type: ignore[method-assign]

    def on_message_received(self, msg: Any) -> None:
        if self.fail_after is not None and len(self.messages) >= self.fail_after:
            raise OSError(errno.ENOSPC, "No space left on device")
        self.messages.append(msg)

    def stop(self) -> None:
        self.stopped += 1
        if self.fail_stop:
            raise OSError(errno.EIO, "Input/output error")


def _message(k: int) -> can.Message:
    return can.Message(arbitration_id=0x201, data=bytes([k % 256] * 8), is_extended_id=False)


def test_a_write_error_stops_the_recording_once_and_never_raises(tmp_path: Path) -> None:
    writer = FakeWriter(fail_after=3)
    rec = Recorder(tmp_path / "run.log", writer_factory=lambda _: writer, clock=Clock())
    results = [rec.write(_message(k)) for k in range(10)]
    failures = [r for r in results if r is not None]
    assert len(failures) == 1 and results[3] is failures[0]
    assert failures[0].frames == 3 and failures[0].path == tmp_path / "run.log"
    assert "ENOSPC" in failures[0].error and "No space left" in failures[0].message()
    assert not rec.active and len(writer.messages) == 3 and writer.stopped == 1
    assert rec.close() is None and rec.close() is None and writer.stopped == 1


def test_a_failing_close_is_reported_not_raised(tmp_path: Path) -> None:
    writer = FakeWriter(fail_stop=True)
    rec = Recorder(tmp_path / "run.log", writer_factory=lambda _: writer, clock=Clock())
    assert rec.write(_message(0)) is None
    failure = rec.close()
    assert failure is not None and "EIO" in failure.error


def test_the_file_is_flushed_every_period_with_or_without_frames(tmp_path: Path) -> None:
    clock = Clock()
    writer = FakeWriter()
    rec = Recorder(tmp_path / "run.log", writer_factory=lambda _: writer, clock=clock,
                   flush_period_s=0.5)
    for k in range(10):
        clock.t_s = k * 0.1
        rec.write(_message(k))
    assert writer.flushes == 1  # at 0.5 s; the next one is due at 1.0 s
    clock.t_s = 1.0
    rec.poll()  # due, though no frame came
    assert writer.flushes == 2
    rec.poll()
    assert writer.flushes == 2


def test_a_blf_recording_is_readable_while_it_is_still_open(tmp_path: Path) -> None:
    clock = Clock()
    path = tmp_path / "run.blf"
    rec = Recorder(path, clock=clock)
    for k in range(50):
        rec.write(_message(k))
    clock.t_s = 1.0
    assert rec.poll() is None
    # Not closed (as after a SIGKILL): every frame up to the last flush is in the file.
    assert [bytes(m.data)[0] for m in can.LogReader(str(path))] == list(range(50))
    rec.close()


@pytest.mark.parametrize("suffix", LIVE_SUFFIXES)
def test_live_formats_are_accepted(suffix: str) -> None:
    check_live_suffix(Path(f"run{suffix.upper()}"))


def test_mf4_and_unknown_formats_are_refused(tmp_path: Path) -> None:
    with pytest.raises(RecordingError, match="logconvert"):
        Recorder(tmp_path / "run.mf4")
    with pytest.raises(RecordingError, match="unknown format"):
        check_live_suffix(Path("run.xyz"))
    assert not (tmp_path / "run.mf4").exists()


def test_a_recording_that_cannot_start_is_one_error(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(RecordingError, match="cannot record"):
        Recorder(blocker / "sub" / "run.log")


def test_the_cli_refuses_mf4_with_one_line(tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    for verb in ("emulate", "monitor"):
        assert main([verb, "--log", str(tmp_path / "run.mf4")]) == 1
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error: ") and "logconvert" in err[0]


needs_dev_full = pytest.mark.skipif(not Path("/dev/full").exists(), reason="no /dev/full")


@needs_dev_full
@pytest.mark.parametrize("suffix", [".log", ".blf", ".csv"])
def test_a_real_writer_on_a_full_device_fails_once_and_closes(tmp_path: Path,
                                                              suffix: str) -> None:
    path = tmp_path / f"run{suffix}"
    path.symlink_to("/dev/full")  # every write that reaches the device: ENOSPC
    clock = Clock()
    rec = Recorder(path, clock=clock)
    failures = []
    for k in range(2000):
        clock.t_s = k * 0.01
        failure = rec.write(_message(k))
        if failure is not None:
            failures.append(failure)
    assert len(failures) == 1 and "ENOSPC" in failures[0].error
    assert str(path) in failures[0].message()
    assert rec.close() is None


@needs_dev_full
def test_the_monitor_survives_a_full_alerts_file(capsys: pytest.CaptureFixture[str]) -> None:
    import argparse

    from ground_station.cli_monitor import AlertSinks
    from protocols.alerts import AlertKind, AlertRecord, AlertState

    args = argparse.Namespace(alerts="/dev/full", zenoh_port=0, mavlink=["none"],
                              rover="rover1")
    sinks = AlertSinks(args, lambda: {})
    record = AlertRecord("rover1", 2, AlertKind.SHORT_CIRCUIT, AlertState.SUSPECTED, None,
                         None, 1.0)
    sinks.alert(record)
    sinks.alert(record)
    sinks.close()
    assert "--alerts file stopped" in capsys.readouterr().err
