"""Recorded CAN logs read exactly as python-can reads them, with every damaged place reported.

:class:`RecordedLog` yields the frames that python-can's own readers (``can.LogReader``) yield,
in the same order, for every format those readers know: ``.asc .blf .csv .db .log .mf4 .trc``
and the gzip-compressed ``.asc.gz .blf.gz .csv.gz .log.gz .mf4.gz .trc.gz``. What it adds is an
honest :class:`LogReport` of what was found on the way:

* **Text formats** (``.log .asc .csv .trc``, plain or ``.gz``) are opened as python-can opens
  them (locale encoding, universal newlines) and their lines handed, numbered, to python-can's
  reader. Where python-can would stop at the first line it cannot parse and lose the rest, the
  line is counted as damage with its number and the same reader goes on with the next line,
  keeping what it learnt from the header (base, start time, TRC columns). A line with bytes the
  encoding cannot decode, and a compressed stream cut short, are damage too.
* **.blf**: python-can's reader, plus what it does not check: a log container that runs past
  the end of the file (python-can silently reads half of it), and a file header that was never
  finalised (the writer was killed: the header still says 144 bytes, or counts fewer objects
  than there are frames).
* **.mf4**: python-can's reader over asammdf; a file asammdf cannot open is damage at
  ``header`` and gives no frames (asammdf's cleanup traceback is swallowed).
* **.db**: the ``messages`` table python-can reads, opened read-only, rows assembled by
  python-can's own function.

Nothing python-can or asammdf logs while reading reaches the user: their ``can.io`` and
``asammdf`` log records are captured; a record that means a frame was lost (TRC "Failed to
parse message") is damage at the current line, one that leaves the frame in place (ASC "DLC vs
Data Length mismatch") is a warning, and lines python-can skips on purpose (TRC types it does
not support, such as error frames ``ER``) are counted by reason. Missing trailers (no ``End
TriggerBlock``, no line end after the last frame) are warnings, not damage, unless a frame was
cut short. The damage and warning lists keep the first :data:`MAX_KEPT` entries and count the
rest, so a log of a million malformed lines costs kilobytes, not hundreds of MB.

Every frame is also counted by :class:`FrameKind` (data, CAN FD, remote, error) so the counts
add up to the total.
"""

from __future__ import annotations

import gc
import gzip
import io
import locale
import logging
import os
import re
import sqlite3
import struct
import sys
import warnings
import zlib
from collections import Counter
from collections.abc import Callable, Generator, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any, BinaryIO, Generic, TypeVar, cast

from ground_station.errors import GroundStationError
from ground_station.fastlog import FrameBatch, parse_blf, parse_canutils

if TYPE_CHECKING:
    import can

#: suffixes python-can's ``LogReader`` reads (python-can 4.x, ``can.io.player.MESSAGE_READERS``)
READ_SUFFIXES: tuple[str, ...] = (".asc", ".blf", ".csv", ".db", ".log", ".mf4", ".trc")
#: the same, gzip-compressed; python-can cannot read a ``.db`` through gzip
GZIP_SUFFIXES: tuple[str, ...] = tuple(f"{s}.gz" for s in READ_SUFFIXES if s != ".db")
TEXT_SUFFIXES: tuple[str, ...] = (".asc", ".csv", ".log", ".trc")
#: frames per batch of :meth:`RecordedLog.batches`
BATCH_ROWS = 8192
#: damaged places and warnings kept in full; past this only their number is kept
MAX_KEPT = 100
#: distinct reasons for skipped lines kept; the rest are counted under "other"
MAX_SKIP_REASONS = 20

#: a decoded line holds one of these where the file had bytes the encoding cannot decode
_UNDECODABLE = re.compile("[\udc80-\udcff]")
#: python-can log records that leave the frame in place
_WARNING_ONLY = ("DLC vs Data Length mismatch",)
#: python-can log records at INFO that are not about a skipped line
_INFO_IGNORED = ("No file version was found",)
_LOGGERS = ("can.io", "asammdf")
#: CAN FD data length per DLC code
_FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)

# BLF file header (python-can's FILE_HEADER_STRUCT) and object header base
_BLF_HEADER = struct.Struct("<4sLBBBBBBBBQQLL8H8H")
_BLF_OBJECT = struct.Struct("<4sHHLL")

T = TypeVar("T")


class LogReadError(GroundStationError, ValueError):
    """A path that cannot be read as a log at all: missing, a directory, an unknown suffix."""


class FrameKind(Enum):
    """What one frame is; every frame is exactly one (error before remote before FD)."""

    DATA = "data"
    FD = "fd"
    REMOTE = "remote"
    ERROR = "error"


@dataclass(frozen=True)
class Damage:
    """One place in a log: where (``line 12``, ``byte 4096``, ``header``, ``end of file``),
    how many frames were read before it, and what was found there."""

    position: str
    frames_before: int
    error: str


@dataclass
class Capped(Generic[T]):
    """The first ``keep`` items added, and how many were added in all."""

    keep: int = MAX_KEPT
    items: list[T] = field(default_factory=list)
    total: int = 0

    def add(self, item: T) -> None:
        self.total += 1
        if len(self.items) < self.keep:
            self.items.append(item)

    @property
    def more(self) -> int:
        """Items counted but not kept."""
        return self.total - len(self.items)


@dataclass
class LogReport:
    """What reading one log found; filled in while its frames are read.

    ``frames`` read, ``kinds`` per :class:`FrameKind` (summing to ``frames``), ``damage``
    (frames lost or the file unfinished: replaying it is not the whole recording),
    ``warnings`` (odd but nothing lost), ``skipped`` lines python-can ignores on purpose, by
    reason.
    """

    frames: int = 0
    error_frames: int = 0
    remote_frames: int = 0
    fd_frames: int = 0
    damage: Capped[Damage] = field(default_factory=Capped)
    warnings: Capped[Damage] = field(default_factory=Capped)
    skipped: Counter[str] = field(default_factory=Counter)
    empty_file: bool = False

    @property
    def kinds(self) -> Counter[FrameKind]:
        """Frames per :class:`FrameKind`; they add up to ``frames``."""
        data = self.frames - self.error_frames - self.remote_frames - self.fd_frames
        return Counter({FrameKind.DATA: data, FrameKind.FD: self.fd_frames,
                        FrameKind.REMOTE: self.remote_frames, FrameKind.ERROR: self.error_frames})

    def damaged(self, position: str, error: str) -> None:
        self.damage.add(Damage(position, self.frames, error))

    def warn(self, position: str, message: str) -> None:
        self.warnings.add(Damage(position, self.frames, message))

    def skip(self, reason: str) -> None:
        if reason not in self.skipped and len(self.skipped) >= MAX_SKIP_REASONS:
            reason = "other"
        self.skipped[reason] += 1


def log_format(path: Path) -> tuple[str, bool]:
    """``(suffix, compressed)`` of ``path``: ``run.ASC.gz`` -> ``(".asc", True)``.

    Raises :class:`LogReadError` for a suffix python-can cannot read.
    """
    suffixes = [s.lower() for s in path.suffixes]
    compressed = bool(suffixes) and suffixes[-1] == ".gz"
    suffix = suffixes[-2] if compressed and len(suffixes) >= 2 else (
        suffixes[-1] if suffixes and not compressed else "")
    readable = GZIP_SUFFIXES if compressed else READ_SUFFIXES
    if (suffix + ".gz" if compressed else suffix) not in readable:
        shown = "".join(path.suffixes[-2:] if compressed else path.suffixes[-1:]) or "(none)"
        raise LogReadError(
            f"unknown log format {shown!r} of {path.name}; use one of "
            f"{' '.join(READ_SUFFIXES)}, or the same with .gz (all but .db)")
    return suffix, compressed


def check_log_path(path: Path) -> tuple[str, bool]:
    """Say in one line why ``path`` cannot be read, or return :func:`log_format`."""
    if path.is_dir():
        raise LogReadError(f"{path} is a directory, not a log file")
    if not path.exists():
        raise LogReadError(f"no such log file: {path}")
    if not path.is_file():
        raise LogReadError(f"{path} is not a regular file")
    fmt = log_format(path)
    if not os.access(path, os.R_OK):
        raise LogReadError(f"cannot read {path}: permission denied")
    return fmt


def _brief(exc: BaseException) -> str:
    text = str(exc).splitlines()[0] if str(exc) else ""
    return f"{type(exc).__name__}: {text[:120]}" if text else type(exc).__name__


def _cut_short(msg: can.Message) -> bool:
    """A data frame with fewer (or, from an odd hex digit, more) data bytes than its DLC."""
    if msg.is_error_frame or msg.is_remote_frame:
        return False
    if not msg.is_fd:
        return len(msg.data) != min(msg.dlc, 8)
    # python-can's FD frames carry either the length or (TRC 2.x) the DLC code in ``dlc``
    return len(msg.data) not in (msg.dlc, _FD_LENGTHS[msg.dlc] if msg.dlc < 16 else -1)


class RecordedLog:
    """The frames of one recorded log, as python-can reads them; see the module docstring.

    Iterate once; :attr:`report` is complete when the iteration ends (or is closed).
    Constructing it raises :class:`LogReadError` for a path that is no readable log.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self.suffix, self.compressed = check_log_path(path)
        self.report = LogReport()
        self._position: Callable[[], str] = lambda: "header"
        self._line_number: Callable[[], int] = lambda: 0
        self._line_text: Callable[[], str] = lambda: ""
        self._skipped_line = -1

    def __iter__(self) -> Iterator[can.Message]:
        return self._messages()

    def _messages(self, text_from: tuple[int, int] = (0, 0)) -> Iterator[can.Message]:
        """The frames as python-can's readers give them; a text log from byte and line
        ``text_from`` on (the lines before were read already)."""
        if self.path.stat().st_size == 0:
            self.report.empty_file = True
            return
        source: Generator[can.Message, None, None]
        if self.suffix in TEXT_SUFFIXES:
            source = self._text(*text_from)
        elif self.suffix == ".blf":
            source = self._blf()
        elif self.suffix == ".mf4":
            source = self._mf4()
        else:
            source = self._db()
        report = self.report
        with self._captured():
            try:
                for msg in source:
                    report.frames += 1  # before the next frame is read: damage counts it
                    if msg.is_error_frame:
                        report.error_frames += 1
                    elif msg.is_remote_frame:
                        report.remote_frames += 1
                    elif msg.is_fd:
                        report.fd_frames += 1
                    yield msg
            finally:
                source.close()

    # -- what the libraries log ----------------------------------------------------------

    @contextmanager
    def _captured(self) -> Iterator[None]:
        """Route python-can's and asammdf's log records into the report while reading."""
        handler = _Handler(self._on_record)
        saved = []
        for name in _LOGGERS:
            logger = logging.getLogger(name)
            saved.append((logger, logger.propagate, logger.level))
            logger.addHandler(handler)
            logger.propagate = False
            if name == "can.io":
                logger.setLevel(logging.INFO)  # TRC reports skipped lines at INFO
        try:
            yield
        finally:
            for logger, propagate, level in saved:
                logger.removeHandler(handler)
                logger.propagate = propagate
                logger.setLevel(level)

    def _on_record(self, record: logging.LogRecord) -> None:
        try:
            message = record.getMessage()
        except Exception:  # a library's own bad format string
            message = str(record.msg)
        message = message.replace("TRCReader: ", "")[:160]
        if record.levelno < logging.WARNING:
            if record.name.startswith("can.io") and not message.startswith(_INFO_IGNORED):
                self.report.skip(message)
                self._skipped_line = self._line_number()
            return
        line = self._line_text().strip()
        if message.startswith("Failed to parse message"):
            if not line or line[0] == ";":
                return  # TRC: python-can parses the last header line (or nothing) as a frame
            message = f"cannot read {line[:40]!r} (too few columns)"
        if message.startswith(_WARNING_ONLY):
            self.report.warn(self._position(), message)
        else:
            self.report.damaged(self._position(), message)

    # -- text formats ----------------------------------------------------------------------

    def batches(self, rows: int = BATCH_ROWS) -> Iterator[FrameBatch]:
        """The same frames as iterating, in :class:`~ground_station.fastlog.FrameBatch` es of
        up to about ``rows`` frames (a ``.log`` chunk read by array code may hold more).

        A ``.log`` (plain or gzip) is read in chunks of whole lines by
        :func:`~ground_station.fastlog.parse_canutils`; from the first chunk it does not take
        on, the rest is read by python-can exactly as :meth:`__iter__` reads it, with the
        same damage report. Every other format is python-can's frames, batched.
        """
        start = (0, 0)
        if self.suffix == ".blf" and self.path.stat().st_size > 0:
            fast_blf = self._fast_blf()
            if fast_blf is not None:
                for k in range(0, len(fast_blf), rows):
                    yield fast_blf.rows(k, k + rows)
                return
        if self.suffix == ".log" and self.path.stat().st_size > 0:
            fast = self._fast_log(rows)
            try:
                for item in fast:
                    if isinstance(item, tuple):
                        start = item
                        break
                    yield item
                else:
                    return
            finally:
                fast.close()
        pending: list[can.Message] = []
        for msg in self._messages(start):
            pending.append(msg)
            if len(pending) >= rows:
                yield FrameBatch.from_messages(pending)
                pending = []
        if pending:
            yield FrameBatch.from_messages(pending)

    def _fast_blf(self) -> FrameBatch | None:
        """A ``.blf`` of the plain kind read by array code, with the report :meth:`_blf`
        gives; ``None`` (nothing reported) where python-can must read it."""
        try:
            with self._open_binary() as fh:
                raw = fh.read()
        except (OSError, EOFError, zlib.error):
            return None
        # (The structure of the bytes in hand: the file is read, and a .gz inflated, once.)
        structure = _blf_structure(io.BytesIO(raw), len(raw))
        if structure.error is not None or structure.header is None:
            return None
        batch = parse_blf(raw)
        if batch is None:
            return None
        report = self.report
        report.frames += len(batch)
        report.remote_frames += int(batch.is_remote_frame.sum())
        self._blf_checks(structure)
        return batch

    def _fast_log(self, rows: int) -> Generator[FrameBatch | tuple[int, int], None, None]:
        """``.log`` chunks parsed by array code; ends with ``(byte, line)`` where the rest must
        be read by python-can (nothing when the whole file was read)."""
        chunk_bytes = max(4096, rows * 64)
        offset = line = 0
        carry = b""
        report = self.report
        try:
            with self._open_binary() as fh:
                while True:
                    raw = fh.read(chunk_bytes)
                    buf = carry + raw
                    cut = buf.rfind(b"\n") + 1 if raw else len(buf)
                    if not buf:
                        return
                    head, carry = buf[:cut], buf[cut:]
                    batch = parse_canutils(head) if head else None
                    if batch is None:
                        yield (offset, line)
                        return
                    report.frames += len(batch)
                    errors = batch.is_error_frame
                    report.error_frames += int(errors.sum())
                    report.remote_frames += int((batch.is_remote_frame & ~errors).sum())
                    report.fd_frames += int(
                        (batch.is_fd & ~batch.is_remote_frame & ~errors).sum())
                    offset += len(head)
                    line += head.count(b"\n")
                    if len(batch):
                        yield batch
                    if not raw and not carry:
                        return
        except (OSError, EOFError, zlib.error):
            yield (offset, line)  # python-can's reading reports it where it is

    def _open_text(self, offset: int = 0) -> IO[str]:
        encoding = locale.getpreferredencoding(False)  # as python-can opens text logs
        if offset:
            binary = self._open_binary()
            binary.seek(offset)
            return io.TextIOWrapper(binary, encoding=encoding, errors="surrogateescape")
        if self.compressed:
            return gzip.open(self.path, "rt", encoding=encoding, errors="surrogateescape")
        return self.path.open("r", encoding=encoding, errors="surrogateescape")

    def _text(self, offset: int = 0, first_line: int = 0) -> Generator[can.Message, None, None]:
        from can.io.asc import ASCReader
        from can.io.canutils import CanutilsLogReader
        from can.io.csv import CSVReader
        from can.io.trc import TRCReader

        readers: dict[str, type[Any]] = {
            ".asc": ASCReader, ".csv": CSVReader, ".log": CanutilsLogReader, ".trc": TRCReader}
        with self._open_text(offset) as fh:
            lines = _Lines(fh, self, first_line)
            self._position = lambda: f"line {lines.number}"
            self._line_number = lambda: lines.number
            self._line_text = lambda: lines.current
            reader = readers[self.suffix](lines.iterate())
            if self.suffix == ".asc":
                self._watch_asc_header(reader, lines)
            last: can.Message | None = None
            while True:
                try:
                    for last in reader:
                        yield last
                    break
                except Exception as exc:  # python-can gave up on this line; go on after it
                    text = lines.current.strip()
                    if text:  # CSV does not skip blank lines: no loss
                        self.report.damaged(f"line {lines.number}",
                                            f"cannot read {text[:40]!r} ({_brief(exc)})")
                    if not _resume(reader, self.suffix):
                        break
            lines.iterate().close()  # a reader that stopped early: the end is known
            self._check_end(lines, last)

    def _watch_asc_header(self, reader: Any, lines: _Lines) -> None:
        """python-can's ASC reader ends its header at the first other line and drops that
        line; say so when it was a frame (a file without ``internal events logged``)."""
        from can.io.asc import ASC_MESSAGE_REGEX

        original = getattr(reader, "_extract_header", None)
        if original is None:
            return

        def extract_header() -> None:
            original()
            if ASC_MESSAGE_REGEX.match(lines.current.strip()):
                self.report.warn(f"line {lines.number}", "python-can takes this frame for the "
                                 "end of the header and does not read it")

        reader._extract_header = extract_header

    def _check_end(self, lines: _Lines, last: can.Message | None) -> None:
        # frames were read after the last line was handed out: they came from it
        last_frame_line = lines.number if self.report.frames > lines.frames_before_tail else 0
        tail = lines.tail.strip()
        damaged_there = bool(self.report.damage.items) and \
            self.report.damage.items[-1].position == f"line {lines.number}"
        if tail and lines.tail[-1] not in "\r\n" and damaged_there:
            d = self.report.damage.items[-1]
            self.report.damage.items[-1] = Damage(d.position, d.frames_before,
                                                  f"the last line is cut short: {d.error}")
        elif tail and lines.tail[-1] not in "\r\n":
            if last_frame_line == lines.number and last is not None and _cut_short(last):
                self.report.damaged(
                    f"line {lines.number}", f"the last line is cut short: "
                    f"{len(last.data)} data bytes for DLC {last.dlc}")
            elif last_frame_line == lines.number or self._skipped_line == lines.number:
                self.report.warn(f"line {lines.number}", "no line end after the last line "
                                 "(the file may have been cut short)")
            elif not tail.startswith((";", "//")) and tail.lower() != "end triggerblock":
                self.report.warn(f"line {lines.number}", "the last line has no line end and "
                                 f"holds no frame python-can reads: {tail[:40]!r}")
        if self.suffix == ".asc" and lines.last_content.strip().lower() != "end triggerblock":
            self.report.warn("end of file", "no 'End TriggerBlock' at the end: the recording "
                             "may not have been closed")

    # -- BLF -------------------------------------------------------------------------------

    def _open_binary(self) -> BinaryIO:
        if self.compressed:
            return cast(BinaryIO, gzip.open(self.path, "rb"))
        return self.path.open("rb")

    def _blf(self) -> Generator[can.Message, None, None]:
        from can.io.blf import BLFReader

        with self._open_binary() as fh:
            structure = _blf_structure(fh, None if self.compressed else
                                       os.fstat(fh.fileno()).st_size)
        if structure.header is None and structure.error is not None:
            self.report.damaged(*structure.error)
            return
        with self._open_binary() as fh:
            self._position = lambda: f"byte {fh.tell()}"
            try:
                reader = BLFReader(fh)
                yield from reader
            except Exception as exc:  # BLFParseError, zlib.error, struct.error ...
                self.report.damaged(self._position(), _brief(exc))
                return
        self._blf_checks(structure)

    def _blf_checks(self, structure: _BlfStructure) -> None:
        """What the file's structure says once its frames are read (the header's counts)."""
        header = structure.header
        if header is None:
            return
        declared, objects, header_size = header
        actual = structure.size
        unfinished = declared <= header_size < actual
        if unfinished:
            self.report.damaged(
                "header", f"the file header was never finalised (it says {declared} bytes, "
                f"the file has {actual}): the writer did not close it and lost what it still "
                "held")
        if structure.error is not None:  # a cut object says it better than the header
            self.report.damaged(*structure.error)
        elif unfinished:
            pass
        elif declared < actual:
            self.report.damaged("header", f"the file header says {declared} bytes, the file "
                                f"has {actual}: it was not finalised")
        elif declared > actual:
            self.report.damaged(f"byte {actual}", f"truncated: {actual} of {declared} bytes")
        elif objects < self.report.frames:
            self.report.damaged("header", f"the file header counts {objects} objects but "
                                f"{self.report.frames} frames were read: it was not finalised")

    # -- MF4 -------------------------------------------------------------------------------

    def _mf4(self) -> Generator[can.Message, None, None]:
        from can.io.mf4 import MF4Reader

        self._position = lambda: f"after frame {self.report.frames}"
        with _quiet_library():
            try:
                if self.compressed:
                    with self._open_binary() as fh:
                        reader = MF4Reader(fh)  # python-can reads it all into memory
                else:
                    reader = MF4Reader(str(self.path))
            except Exception as exc:
                self.report.damaged("header", f"not a readable MDF file ({_brief(exc)})")
                return
            try:
                yield from reader
            except Exception as exc:
                self.report.damaged(self._position(), _brief(exc))
            finally:
                try:
                    reader.stop()
                except Exception:
                    pass

    # -- SQLite ----------------------------------------------------------------------------

    def _db(self) -> Generator[can.Message, None, None]:
        from can.io.sqlite import SqliteReader

        rows = 0
        self._position = lambda: f"row {rows + 1}"
        uri = self.path.resolve().as_uri() + "?mode=ro"
        try:
            conn = sqlite3.connect(uri, uri=True)
        except sqlite3.Error as exc:
            self.report.damaged("header", _brief(exc))
            return
        try:
            try:
                cursor = conn.execute("SELECT * FROM messages")  # as python-can's reader
            except sqlite3.Error as exc:
                self.report.damaged("header", f"not a python-can log database ({_brief(exc)})")
                return
            try:
                for row in cursor:
                    rows += 1
                    yield SqliteReader._assemble_message(row)
            except Exception as exc:
                self.report.damaged(self._position(), _brief(exc))
        finally:
            conn.close()


class _Handler(logging.Handler):
    def __init__(self, on_record: Callable[[logging.LogRecord], None]) -> None:
        super().__init__(logging.DEBUG)
        self.on_record = on_record

    def emit(self, record: logging.LogRecord) -> None:
        self.on_record(record)


class _Lines:
    """The lines of a text log as python-can sees them, numbered from 1.

    A line holding bytes the encoding cannot decode (python-can would stop there) is damage
    and not handed on; so is a compressed stream that ends early or is corrupt. The per-line
    state lives in the generator's locals (this sits on the hot path of every text format);
    :attr:`number` and :attr:`current` read them only when a damaged place needs them.
    """

    def __init__(self, fh: IO[str], log: RecordedLog, first_line: int = 0) -> None:
        self.fh = fh
        self.log = log
        self.first_line = first_line
        self.tail = ""
        self.last_content = ""
        self.frames_before_tail = 0
        self._final: tuple[int, str] | None = None
        self._gen = self._iterate()

    def iterate(self) -> Generator[str, None, None]:
        return self._gen

    @property
    def number(self) -> int:
        """The number of the line handed out last."""
        return self._state()[0]

    @property
    def current(self) -> str:
        """The line handed out last."""
        return self._state()[1]

    def _state(self) -> tuple[int, str]:
        frame = getattr(self._gen, "gi_frame", None)
        if self._final is not None or frame is None:
            return self._final or (0, "")
        f_locals = frame.f_locals
        return f_locals.get("number", 0), f_locals.get("line", "")

    def _iterate(self) -> Generator[str, None, None]:
        report = self.log.report
        track = self.log.suffix == ".asc"  # for its trailer
        number, line, given, content = self.first_line, "", 0, ""
        try:
            for line in self.fh:
                number += 1
                if not line.isascii() and _UNDECODABLE.search(line):
                    report.damaged(f"line {number}", "bytes that are not text")
                    continue
                if track and line.strip():
                    content = line
                given = report.frames
                yield line
        except (OSError, EOFError, zlib.error) as exc:  # gzip cut short or corrupt
            number += 1
            line = ""
            report.damaged(f"line {number}", f"compressed data: {_brief(exc)}")
        finally:
            self._final = (number, line)
            self.tail, self.last_content, self.frames_before_tail = line, content, given


class _Prepend:
    """``first``, then the rest of ``lines``: CSV's reader skips a header line when resumed."""

    def __init__(self, first: str, lines: Iterator[str]) -> None:
        self.first: str | None = first
        self.lines = lines

    def __iter__(self) -> _Prepend:
        return self

    def __next__(self) -> str:
        if self.first is not None:
            first, self.first = self.first, None
            return first
        return next(self.lines)

    def close(self) -> None:
        """python-can closes its file at the end; the lines are closed with the file."""


def _resume(reader: Any, suffix: str) -> bool:
    """Make ``reader`` go on after a line it failed on, without re-reading its header."""
    if suffix in (".asc", ".trc"):
        if not hasattr(reader, "_extract_header"):
            return False  # a python-can that reads differently: stop at the damage
        reader._extract_header = lambda: None
    elif suffix == ".csv":
        rest = reader.file.lines if isinstance(reader.file, _Prepend) else reader.file
        reader.file = _Prepend("", rest)
    return True


@dataclass(frozen=True)
class _BlfStructure:
    """``header`` (declared file size, object count, header size), the bytes there are, and
    the first structural error python-can does not report (position, message)."""

    header: tuple[int, int, int] | None
    size: int
    error: tuple[str, str] | None


def _blf_structure(fh: IO[bytes], size: int | None) -> _BlfStructure:
    """Walk the file header and the chain of top-level objects without decompressing.

    ``size`` is the file's size where it can be seeked (a plain file), else ``None`` and the
    objects are read to find their ends (a ``.gz``).
    """
    raw = fh.read(_BLF_HEADER.size)
    if len(raw) < _BLF_HEADER.size or raw[:4] != b"LOGG":
        return _BlfStructure(None, len(raw), ("header", "not a BLF file (no 'LOGG' header)"))
    fields = _BLF_HEADER.unpack(raw)
    header_size, declared, objects = fields[1], fields[10], fields[12]
    header = (declared, objects, header_size)
    pos = len(raw) + _skip(fh, max(0, header_size - _BLF_HEADER.size), size, len(raw))
    if pos < header_size:
        return _BlfStructure(header, pos, ("header", f"truncated: {pos} of the header's "
                                           f"{header_size} bytes"))
    while True:
        base = fh.read(_BLF_OBJECT.size)
        if not base:
            return _BlfStructure(header, pos, None)
        if len(base) < _BLF_OBJECT.size:
            return _BlfStructure(header, pos + len(base),
                                 (f"byte {pos}", "truncated: an object header is cut short"))
        signature, _, _, obj_size, _ = _BLF_OBJECT.unpack(base)
        if signature != b"LOBJ" or obj_size < _BLF_OBJECT.size:
            return _BlfStructure(header, size if size is not None else pos, None)
        want = obj_size - _BLF_OBJECT.size + obj_size % 4  # python-can skips obj_size % 4
        start = pos
        pos += _BLF_OBJECT.size
        got = _skip(fh, want, size, pos)
        pos += got
        if got < want:
            return _BlfStructure(header, pos, (
                f"byte {start}", f"truncated: the object at byte {start} needs {obj_size} "
                f"bytes, the file ends {pos - start} bytes into it"))


def _skip(fh: IO[bytes], count: int, size: int | None, pos: int) -> int:
    """Move ``count`` bytes on from ``pos``; return how many there were."""
    if size is not None:
        got = max(0, min(count, size - pos))
        fh.seek(pos + got)
        return got
    got = 0
    while got < count:
        chunk = len(fh.read(min(count - got, 1 << 20)))
        if not chunk:
            break
        got += chunk
    return got


@contextmanager
def _quiet_library() -> Iterator[None]:
    """No warnings or cleanup tracebacks from asammdf (it prints one from ``__del__`` when a
    truncated file fails to open)."""
    saved = sys.unraisablehook
    sys.unraisablehook = lambda _unraisable: None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            yield
    finally:
        gc.collect()
        sys.unraisablehook = saved
