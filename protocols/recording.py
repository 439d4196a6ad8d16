"""Recording frames to a python-can log that can neither stop detection nor die with the process.

The adapter both processes record with (``emulate --log``, ``monitor --log``). Two promises:

* **A failing recording never stops the process.** Any error while writing, flushing or
  closing (ENOSPC, EIO, a removed directory, a python-can writer bug) stops *that recording*
  only: :meth:`Recorder.write` returns a :class:`RecordingFailure` once, naming the file and
  the error, and every later call is a no-op. The monitor turns it into a ``recording_failed``
  alert; the emulator prints it. :meth:`Recorder.close` always runs and never raises.
* **Crash-safe: after SIGKILL at most the last ``flush_period_s`` (0.5 s) is lost.**
  python-can's writers never flush on their own (measured after SIGKILL: ASC/CSV/LOG/TRC lose
  the last ~8 KiB, BLF up to its 128 KiB container buffer). Every ``flush_period_s`` of the
  caller's clock the writer's buffered data is written to its file and the file flushed to the
  kernel (``fsync=True`` also forces it to the disk, for power loss; a killed process loses
  nothing the kernel has). For BLF the pending objects are written as a container of their own
  first (python-can's ``BLFWriter._flush``); the header's size fields are only right after a
  clean close, and python-can's reader does not need them.

Formats offered for live recording (:data:`LIVE_SUFFIXES`): ``.log .asc .blf .csv .trc`` (every
one ``rover-hil replay`` reads; python-can's ``.txt`` printout has no reader).
**MF4 is not offered**: python-can's MF4 writer (asammdf) keeps everything in temporary files
and writes the ``.mf4`` only on close, so a killed process leaves a 0-byte file and orphan
temporary files, and no flush can change that. Record ``.blf`` (the most compact) and convert
afterwards with ``python -m can.logconvert run.blf run.mf4``.
"""

from __future__ import annotations

import errno
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

from protocols.errors import ProtocolError

#: Formats that can be recorded live with the crash-safety promise (file suffix, lower case).
LIVE_SUFFIXES: Final = (".log", ".asc", ".blf", ".csv", ".trc")
#: Formats python-can writes that are refused for live recording, and why.
REFUSED_SUFFIXES: Final = {
    ".mf4": "MF4 is written only when the recording closes (a killed process leaves 0 bytes); "
            "record .blf and convert with python -m can.logconvert",
}
FLUSH_PERIOD_S: Final = 0.5


class RecordingError(ProtocolError, ValueError):
    """A recording that cannot even start (unknown or refused format, unwritable path)."""


@dataclass(frozen=True)
class RecordingFailure:
    """Why a running recording stopped: ``path`` the file, ``error`` one line of text, and
    ``frames`` how many frames had been handed to it before."""

    path: Path
    error: str
    frames: int

    def message(self) -> str:
        """One line for an operator."""
        return f"recording to {self.path} stopped after {self.frames} frames: {self.error}"


def check_live_suffix(path: Path) -> None:
    """Raise RecordingError unless ``path``'s format can be recorded live (module docstring)."""
    suffix = path.suffix.lower()
    if suffix in REFUSED_SUFFIXES:
        raise RecordingError(f"--log {path}: {REFUSED_SUFFIXES[suffix]}")
    if suffix not in LIVE_SUFFIXES:
        raise RecordingError(
            f"--log: unknown format {path.suffix!r}; use one of {' '.join(LIVE_SUFFIXES)}")


def _describe(error: BaseException) -> str:
    """One line for an error: ``ENOSPC No space left on device``, or the exception's text."""
    if isinstance(error, OSError) and error.strerror:
        name = errno.errorcode.get(error.errno, "") if error.errno is not None else ""
        return f"{name} {error.strerror}".strip()
    return f"{type(error).__name__}: {error}"


class Recorder:
    """One ``--log`` recording; see the module docstring.

    ``path`` the file (its suffix chooses the python-can format); ``flush_period_s`` how much
    may be lost on a crash; ``fsync`` also force the data to disk at every flush; ``clock``
    monotonic seconds (passed in for tests); ``writer_factory`` makes the python-can writer
    (default ``can.Logger``). Raises RecordingError if the recording cannot start.
    Use as a context manager or call :meth:`close`; closing twice is harmless.
    """

    def __init__(self, path: Path, *, flush_period_s: float = FLUSH_PERIOD_S,
                 fsync: bool = False, clock: Callable[[], float] = time.monotonic,
                 writer_factory: Callable[[str], Any] | None = None) -> None:
        check_live_suffix(path)
        self.path = path
        self.flush_period_s = flush_period_s
        self.fsync = fsync
        self._clock = clock
        self.frames = 0
        self.failure: RecordingFailure | None = None
        self._closed = False
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            if writer_factory is None:
                import can

                writer_factory = can.Logger
            self._writer: Any = writer_factory(str(path))
        except Exception as error:
            raise RecordingError(f"cannot record to {path}: {_describe(error)}") from None
        self._next_flush = clock() + flush_period_s

    @property
    def active(self) -> bool:
        """True while frames are still being recorded."""
        return self.failure is None and not self._closed

    def write(self, message: Any) -> RecordingFailure | None:
        """Record one ``can.Message``; the failure, once, if the recording just stopped."""
        if not self.active:
            return None
        try:
            self._writer.on_message_received(message)
            self.frames += 1
            now = self._clock()
            if now >= self._next_flush:
                self._next_flush = now + self.flush_period_s
                self._flush()
        except Exception as error:
            return self._fail(error)
        return None

    def poll(self) -> RecordingFailure | None:
        """Flush if the period has passed without frames; the failure, once, if it stopped."""
        if not self.active:
            return None
        now = self._clock()
        if now < self._next_flush:
            return None
        self._next_flush = now + self.flush_period_s
        try:
            self._flush()
        except Exception as error:
            return self._fail(error)
        return None

    def _flush(self) -> None:
        writer = self._writer
        pending = getattr(writer, "_flush", None)  # BLF: write the buffered objects first
        if callable(pending) and int(getattr(writer, "_buffer_size", 0) or 0) > 0:
            pending()
        handle = getattr(writer, "file", None)
        if handle is not None and not handle.closed:
            handle.flush()
            if self.fsync:
                os.fsync(handle.fileno())

    def _fail(self, error: BaseException) -> RecordingFailure:
        self.failure = RecordingFailure(self.path, _describe(error), self.frames)
        self._stop_writer()
        return self.failure

    def _stop_writer(self) -> None:
        try:
            self._writer.stop()
        except Exception as error:
            if self.failure is None:
                self.failure = RecordingFailure(self.path, _describe(error), self.frames)
            # The file handle may still be open after a failed stop; let it go.
            handle = getattr(self._writer, "file", None)
            try:
                if handle is not None:
                    handle.close()
            except Exception:
                pass

    def close(self) -> RecordingFailure | None:
        """Stop the recording (flushes and closes the file); the failure, if closing failed."""
        if self._closed:
            return None
        self._closed = True
        if self.failure is not None:
            return None
        self._stop_writer()
        return self.failure

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
