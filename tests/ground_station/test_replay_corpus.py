"""`rover-hil replay` on foreign logs: exactly the frames python-can reads, damage reported.

The corpus: hand-written files in ``tests/data/foreign_logs`` following the documented layouts
(candump ``-L``; Vector ASC hex and dec; PEAK TRC 1.0, 1.1, 1.3, 2.0, 2.1; python-can CSV),
their gzip forms, BLF files built here object by object after Vector's layout, and files
written by python-can's own writers in every format. Each is replayed and compared, frame for
frame, with ``can.LogReader``.
"""

from __future__ import annotations

import gzip
import shutil
import sqlite3
import struct
import zlib
from collections.abc import Iterator
from pathlib import Path

import can
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ground_station.logread import (
    GZIP_SUFFIXES,
    MAX_KEPT,
    READ_SUFFIXES,
    FrameKind,
    LogReadError,
    RecordedLog,
    check_log_path,
)
from rover_hil.cli import main

DATA = Path(__file__).resolve().parents[1] / "data" / "foreign_logs"
T0 = 1.8e9

# --- BLF after Vector's layout (file header, LOG_CONTAINER objects, CAN objects inside) ---

FILE_HEADER = struct.Struct("<4sLBBBBBBBBQQLL8H8H")
OBJ_BASE = struct.Struct("<4sHHLL")
OBJ_V1 = struct.Struct("<LHHQ")
OBJ_V2 = struct.Struct("<LBxHQ8x")
CONTAINER = struct.Struct("<H6xL4x")
CAN_MSG = struct.Struct("<HBBL8s")
CAN_ERROR_EXT = struct.Struct("<HHLBBBxLLH2x8s")
CAN_FD_MSG = struct.Struct("<HBBLLBBB5x64s")
CAN_FD_MSG_64 = struct.Struct("<BBBBLLLLLLLHBBL")
START = (2024, 3, 5, 12, 10, 20, 30, 400)  # year, month, day of week, day, h, min, s, ms


def blf_object(obj_type: int, body: bytes, t_ns: int, version: int = 1) -> bytes:
    """One object: base header, v1 (ns timestamps) or v2 (10 us units) header, body, padding."""
    if version == 1:
        header = OBJ_V1.pack(2, 0, 0, t_ns)
    else:
        header = OBJ_V2.pack(1, 0, 0, t_ns // 10_000)
    size = OBJ_BASE.size + len(header) + len(body)
    base = OBJ_BASE.pack(b"LOBJ", OBJ_BASE.size + len(header), version, size, obj_type)
    return base + header + body + b"\x00" * (len(body) % 4)


def blf_objects() -> list[bytes]:
    """Every CAN object type python-can reads, two it ignores, both header versions."""
    ms = 1_000_000
    objs = [
        blf_object(1, CAN_MSG.pack(1, 0, 8, 0x123, bytes(range(8))), 1 * ms),
        blf_object(1, CAN_MSG.pack(2, 0x01, 3, 0x80000000 | 0x1ABCDEF, b"abc" + bytes(5)),
                   2 * ms),
        blf_object(1, CAN_MSG.pack(1, 0x80, 4, 0x200, bytes(8)), 3 * ms),  # remote
        blf_object(86, CAN_MSG.pack(1, 0, 2, 0x124, b"\x01\x02" + bytes(6)) + bytes(8),
                   4 * ms, version=2),  # CAN_MESSAGE2 with frame length and bit count
        blf_object(73, CAN_ERROR_EXT.pack(1, 0, 0, 0, 0, 0, 0, 0, 0, bytes(8)), 5 * ms),
        blf_object(100, CAN_FD_MSG.pack(1, 0, 9, 0x300, 0, 0, 0x3, 12,
                                        bytes(range(12)).ljust(64, b"\x00")), 6 * ms),
        blf_object(101, CAN_FD_MSG_64.pack(1, 13, 32, 0, 0x301, 0, 0x1000 | 0x4000, 0, 0, 0,
                                           0, 0, 0, 0, 0) + bytes(range(32)), 7 * ms),
        blf_object(65, struct.pack("<LLL4x", 0, 0, 5) + b"hello", 8 * ms),  # APP_TEXT
        blf_object(96, bytes(40), 9 * ms),  # GLOBAL_MARKER
    ]
    objs += [blf_object(1, CAN_MSG.pack(1, 0, 8, 0x400 + i, bytes([i]) * 8), (10 + i) * ms)
             for i in range(40)]
    return objs


def build_blf(objects: list[bytes], *, compress: bool = True, container_bytes: int = 700,
              finalised: bool = True) -> bytes:
    """A BLF file; ``container_bytes`` small so objects span containers."""
    inner = b"".join(objects)
    body = b""
    for start in range(0, len(inner), container_bytes):
        chunk = inner[start:start + container_bytes]
        data = zlib.compress(chunk) if compress else chunk
        size = OBJ_BASE.size + CONTAINER.size + len(data)
        body += (OBJ_BASE.pack(b"LOBJ", OBJ_BASE.size, 1, size, 10)
                 + CONTAINER.pack(2 if compress else 0, len(chunk)) + data
                 + b"\x00" * (size % 4))
    file_size = 144 + len(body) if finalised else 144
    count = len(objects) if finalised else 0
    header = FILE_HEADER.pack(b"LOGG", 144, 5, 0, 0, 0, 2, 6, 8, 1, file_size,
                              144 + len(inner), count, 0, *START, *START)
    return header.ljust(144, b"\x00") + body


# --- what python-can's writers write -----------------------------------------------------

def sample_messages(fd: bool = True) -> list[can.Message]:
    msgs = [can.Message(timestamp=T0 + 0.01 * i, arbitration_id=0x100 + i % 5,
                        data=bytes([i % 256]) * (i % 9), is_extended_id=i % 7 == 0)
            for i in range(60)]
    msgs.append(can.Message(timestamp=T0 + 1.0, is_error_frame=True))
    msgs.append(can.Message(timestamp=T0 + 1.1, arbitration_id=0x321, is_remote_frame=True,
                            dlc=4, is_extended_id=False))
    if fd:
        msgs.append(can.Message(timestamp=T0 + 1.2, arbitration_id=0x322, is_fd=True,
                                bitrate_switch=True, data=bytes(range(24)),
                                is_extended_id=False))
    return msgs


def write_with_python_can(path: Path, msgs: list[can.Message]) -> Path:
    writer = can.Logger(str(path))
    for m in msgs:
        writer.on_message_received(m)
    writer.stop()
    if path.suffix == ".db":  # the SQLite writer commits from its own thread
        with sqlite3.connect(path) as conn:
            assert conn.execute("SELECT COUNT(*) FROM messages").fetchone()[0] == len(msgs)
    return path


def gzipped(path: Path) -> Path:
    out = path.with_name(path.name + ".gz")
    with path.open("rb") as src, gzip.GzipFile(out, "wb", mtime=0) as dst:
        shutil.copyfileobj(src, dst)
    return out


@pytest.fixture(scope="module")
def corpus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Every file python-can reads completely, by name."""
    root = tmp_path_factory.mktemp("corpus")
    files: list[Path] = []
    for src in sorted(DATA.iterdir()):
        files.append(Path(shutil.copy(src, root / src.name)))
    for suffix in READ_SUFFIXES:
        files.append(write_with_python_can(root / f"pycan{suffix}",
                                           sample_messages(fd=suffix not in (".csv", ".db"))))
    for suffix in (".asc.gz", ".log.gz", ".csv.gz", ".trc.gz"):  # python-can writes these too
        files.append(write_with_python_can(root / f"pycan_w{suffix}",
                                           sample_messages(fd=suffix != ".csv.gz")))
    for name, data in (("vector_like.blf", build_blf(blf_objects())),
                       ("vector_like_stored.blf", build_blf(blf_objects(), compress=False)),
                       ("vector_like_one_container.blf",
                        build_blf(blf_objects(), container_bytes=1 << 17))):
        (root / name).write_bytes(data)
        files.append(root / name)
    for path in list(files):
        if path.suffix in (".asc", ".blf", ".csv", ".log", ".mf4", ".trc"):
            files.append(gzipped(path))
    return {p.name: p for p in files}


CORPUS_NAMES = sorted(
    [p.name for p in DATA.iterdir()] + [p.name + ".gz" for p in DATA.iterdir()]
    + [f"pycan{s}" for s in READ_SUFFIXES] + [f"pycan{s}.gz" for s in READ_SUFFIXES if s != ".db"]
    + [f"pycan_w{s}" for s in (".asc.gz", ".log.gz", ".csv.gz", ".trc.gz")]
    + [f"vector_like{v}.blf{z}" for v in ("", "_stored", "_one_container") for z in ("", ".gz")])


def key(m: can.Message) -> tuple[object, ...]:
    return (m.timestamp, m.arbitration_id, m.is_extended_id, m.is_remote_frame,
            m.is_error_frame, m.is_fd, m.bitrate_switch, m.error_state_indicator, m.dlc,
            bytes(m.data), m.channel, m.is_rx)


def python_can_reads(path: Path) -> list[can.Message]:
    reader = can.LogReader(str(path))
    try:
        return list(reader)
    finally:
        reader.stop()


# --- every corpus file --------------------------------------------------------------------

def test_the_corpus_covers_every_readable_suffix_and_stays_small(corpus: dict[str, Path]) -> None:
    assert sorted(corpus) == CORPUS_NAMES
    suffixes = {"".join(Path(n).suffixes[-2:]) if n.endswith(".gz") else Path(n).suffix
                for n in corpus}
    assert suffixes == set(READ_SUFFIXES) | set(GZIP_SUFFIXES)
    assert sum(p.stat().st_size for p in DATA.iterdir()) < 64 * 1024


@pytest.mark.parametrize("name", CORPUS_NAMES)
def test_every_corpus_file_gives_exactly_python_cans_frames(
        corpus: dict[str, Path], name: str, capfd: pytest.CaptureFixture[str]) -> None:
    path = corpus[name]
    expected = python_can_reads(path)
    capfd.readouterr()
    log = RecordedLog(path)
    got = list(log)
    assert [key(m) for m in got] == [key(m) for m in expected]
    assert log.report.frames == len(expected) > 0
    assert log.report.damage.total == 0, log.report.damage.items
    assert sum(log.report.kinds.values()) == len(got)
    assert main(["replay", str(path)]) == 0
    out, err = capfd.readouterr()
    assert err == ""
    counts = {kind: sum(1 for m in got if _kind(m) is kind) for kind in FrameKind}
    assert "  frames: " + ", ".join(f"{counts[k]} {k.value}" for k in FrameKind) in out


def _kind(m: can.Message) -> FrameKind:
    if m.is_error_frame:
        return FrameKind.ERROR
    if m.is_remote_frame:
        return FrameKind.REMOTE
    return FrameKind.FD if m.is_fd else FrameKind.DATA


def test_frame_kinds_are_counted_from_a_log_with_every_kind(corpus: dict[str, Path]) -> None:
    log = RecordedLog(corpus["candump.log"])
    list(log)
    kinds = log.report.kinds
    assert (kinds[FrameKind.DATA], kinds[FrameKind.FD], kinds[FrameKind.REMOTE],
            kinds[FrameKind.ERROR]) == (9, 2, 2, 1)
    blf = RecordedLog(corpus["vector_like.blf"])
    list(blf)
    assert blf.report.kinds == {FrameKind.DATA: 43, FrameKind.FD: 2, FrameKind.REMOTE: 1,
                                FrameKind.ERROR: 1}


@pytest.mark.parametrize("name,warning", [
    ("vector_dec_no_trailer.asc", "End TriggerBlock"),
    ("vector_dec_no_trailer.asc.gz", "End TriggerBlock"),
    ("candump_no_newline.log", "no line end"),
    ("peak_v1_3.trc", "no line end"),
])
def test_a_missing_trailer_is_a_warning_not_damage(corpus: dict[str, Path], name: str,
                                                    warning: str,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", str(corpus[name])]) == 0
    out = capsys.readouterr().out
    assert "warning at" in out and warning in out


def test_a_frame_python_cans_asc_reader_drops_is_a_warning(tmp_path: Path) -> None:
    path = _damaged(tmp_path, "bare.asc", b"date Mon Jan 1 00:00:00.000 2024\n"
                    b"base hex  timestamps absolute\n"
                    b"   0.010000 1  123             Rx   d 1 01\n"
                    b"   0.020000 1  124             Rx   d 1 02\n")
    log = _read(path)
    assert log.report.frames == len(python_can_reads(path)) == 1
    assert [(w.position, w.frames_before) for w in log.report.warnings.items][0] == ("line 3", 0)
    assert "end of the header" in log.report.warnings.items[0].error


def test_lines_python_can_skips_on_purpose_are_counted(corpus: dict[str, Path]) -> None:
    log = RecordedLog(corpus["peak_v2_1.trc"])
    list(log)
    assert log.report.skipped == {"Unsupported type 'ER'": 1, "Unsupported type 'ST'": 1,
                                  "Unsupported type 'EV'": 1}
    assert log.report.damage.total == 0


# --- damaged logs ---------------------------------------------------------------------------

def _damaged(tmp_path: Path, name: str, data: bytes) -> Path:
    path = tmp_path / name
    path.write_bytes(data)
    return path


def _read(path: Path) -> RecordedLog:
    log = RecordedLog(path)
    for _ in log:
        pass
    return log


def test_a_bad_line_is_damage_with_its_line_and_the_rest_is_read(tmp_path: Path) -> None:
    lines = (DATA / "candump.log").read_bytes().splitlines(keepends=True)
    lines[2] = b"(1436509052.650004) vcan0 236#C3406B09F4C88036 extra words\n"
    lines[4] = b"\xff\xfe not text at all\n"
    log = _read(_damaged(tmp_path, "bad.log", b"".join(lines)))
    assert [d.position for d in log.report.damage.items] == ["line 3", "line 5"]
    assert log.report.frames == 12
    assert "cannot read" in log.report.damage.items[0].error
    assert log.report.damage.items[1].error == "bytes that are not text"


def test_asc_and_trc_keep_their_header_after_a_bad_line(tmp_path: Path) -> None:
    text = (DATA / "vector_dec_no_trailer.asc").read_text()
    text = text.replace("1.500000 1  2047            Tx   d 2 16 32",
                        "1.500000 1  2047            Tx   d 2 1F 32")
    log = _read(_damaged(tmp_path, "bad.asc", text.encode()))
    assert [d.position for d in log.report.damage.items] == ["line 7"]
    msgs = list(RecordedLog(tmp_path / "bad.asc"))
    assert [m.arbitration_id for m in msgs] == [291, 100000]  # still decimal after the damage
    text = (DATA / "peak_v2_1.trc").read_text().replace(" Tx -  15   00 01", " Tx -  F    00 01")
    log = _read(_damaged(tmp_path, "bad.trc", text.encode()))
    assert [d.position for d in log.report.damage.items] == ["line 22"]
    assert log.report.frames == 6


def test_trc_parse_failures_are_counted_damage_and_never_printed(
        tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:
    text = (DATA / "peak_v1_1.trc").read_text()
    text = text.replace("     3)      1298.9  Tx         0400  2  00 00",
                        "     3)      1298.9  Tx         0400  2  00")
    path = _damaged(tmp_path, "short.trc", text.encode())
    assert main(["replay", str(path)]) == 1
    out, err = capfd.readouterr()
    assert "TRCReader" not in out + err and "Traceback" not in out + err
    assert err.startswith("error: ") and err.count("\n") == 1 and "line 21" in err
    assert "damaged at line 21 (after 2 good frames): cannot read '3)      1298.9  Tx" in out


@pytest.mark.parametrize("suffix", READ_SUFFIXES + (".log.gz", ".asc.gz"))
def test_an_empty_file_is_no_frames(tmp_path: Path, suffix: str,
                                    capfd: pytest.CaptureFixture[str]) -> None:
    path = _damaged(tmp_path, f"empty{suffix}", b"")
    assert main(["replay", str(path)]) == 1
    out, err = capfd.readouterr()
    assert err == f"error: {path}: no frames (the file is empty)\n" and out == ""


@pytest.mark.parametrize("name,lines", [
    ("header.trc", (DATA / "peak_v2_1.trc").read_text().splitlines()[:18]),
    ("header.csv", ["timestamp,arbitration_id,extended,remote,error,dlc,data"]),
    ("header.asc", (DATA / "vector.asc").read_text().splitlines()[:7] + ["End TriggerBlock"]),
    ("blank.log", ["", "   "]),
])
def test_a_log_with_zero_frames_is_no_frames(tmp_path: Path, name: str, lines: list[str],
                                             capfd: pytest.CaptureFixture[str]) -> None:
    path = _damaged(tmp_path, name, ("\n".join(lines) + "\n").encode())
    assert python_can_reads(path) == []
    assert main(["replay", str(path)]) == 1
    out, err = capfd.readouterr()
    assert err == f"error: {path}: no frames in the log\n" and "TRCReader" not in out


def test_an_unfinished_blf_is_damaged_with_the_frames_it_holds(tmp_path: Path,
                                                                capsys: pytest.CaptureFixture[str]
                                                                ) -> None:
    path = _damaged(tmp_path, "killed.blf", build_blf(blf_objects(), finalised=False))
    frames = len(python_can_reads(path))
    log = _read(path)
    assert log.report.frames == frames == 47
    assert [d.position for d in log.report.damage.items] == ["header"]
    assert "never finalised" in log.report.damage.items[0].error
    assert main(["replay", str(path)]) == 1
    assert "error:" in capsys.readouterr().err


def test_a_blf_killed_while_python_can_wrote_it_is_damaged(tmp_path: Path) -> None:
    path = tmp_path / "killed_pycan.blf"
    writer = can.BLFWriter(str(path))
    for i in range(4000):  # more than one 128 KiB container
        writer.on_message_received(can.Message(timestamp=T0 + i * 1e-3, arbitration_id=0x100,
                                               data=bytes(8), is_extended_id=False))
    writer.file.flush()  # what is on disk when the process is killed: no final header
    data = path.read_bytes()
    writer.file.close()
    path.write_bytes(data)
    log = _read(path)
    assert 0 < log.report.frames == len(python_can_reads(path)) < 4000
    assert "never finalised" in log.report.damage.items[0].error


@pytest.mark.parametrize("header_change,expect", [
    ({"objects": 3}, "counts 3 objects"),
    ({"size_delta": -100}, "it was not finalised"),
])
def test_a_blf_header_that_says_less_than_there_is_is_damage(tmp_path: Path,
                                                             header_change: dict[str, int],
                                                             expect: str) -> None:
    data = bytearray(build_blf(blf_objects()))
    size, _, objects, _ = struct.unpack_from("<QQLL", data, 16)
    struct.pack_into("<Q", data, 16, size + header_change.get("size_delta", 0))
    struct.pack_into("<L", data, 32, header_change.get("objects", objects))
    log = _read(_damaged(tmp_path, "odd.blf", bytes(data)))
    assert log.report.frames == 47
    assert expect in log.report.damage.items[0].error


@pytest.mark.parametrize("fraction", [0.3, 0.5, 0.8, 0.99])
def test_a_truncated_blf_keeps_what_came_before(tmp_path: Path, fraction: float) -> None:
    data = build_blf(blf_objects())
    path = _damaged(tmp_path, "cut.blf", data[:int(len(data) * fraction)])
    log = _read(path)
    assert log.report.frames == len(python_can_reads(path)) < 47
    assert "truncated" in log.report.damage.items[0].error


@pytest.mark.parametrize("fraction", [0.0, 0.3, 0.6, 0.9])
def test_a_truncated_mf4_is_damaged_without_a_library_traceback(
        tmp_path: Path, fraction: float, capfd: pytest.CaptureFixture[str]) -> None:
    full = write_with_python_can(tmp_path / "full.mf4", sample_messages())
    data = full.read_bytes()
    path = _damaged(tmp_path, "cut.mf4", data[:max(1, int(len(data) * fraction))])
    assert main(["replay", str(path)]) == 1
    out, err = capfd.readouterr()
    assert err.startswith("error: ") and err.count("\n") == 1
    assert "no frames could be read" in err and "header" in err
    assert "Traceback" not in out + err and "asammdf" not in out + err


def test_a_cut_gzip_stream_is_damage_at_its_line(tmp_path: Path, corpus: dict[str, Path]) -> None:
    data = corpus["pycan.log.gz"].read_bytes()
    log = _read(_damaged(tmp_path, "cut.log.gz", data[:len(data) // 2]))
    assert 0 < log.report.frames < 63
    assert log.report.damage.total == 1
    assert "compressed data" in log.report.damage.items[0].error


def test_a_million_bad_lines_keep_only_the_first_places(tmp_path: Path) -> None:
    good = b"(0.000000) can0 100#11\n"
    path = _damaged(tmp_path, "bad.log", good + b"garbage\n" * 1000 + good)
    log = _read(path)
    assert log.report.frames == 2
    assert log.report.damage.total == 1000
    assert len(log.report.damage.items) == MAX_KEPT
    assert log.report.damage.items[-1].position == f"line {MAX_KEPT + 1}"


def test_a_csv_blank_line_is_not_damage(tmp_path: Path) -> None:
    text = (DATA / "pythoncan.csv").read_text().replace("\n1483389946.397", "\n\n1483389946.397")
    log = _read(_damaged(tmp_path, "blank.csv", text.encode() + b"\n"))
    assert log.report.frames == 5 and log.report.damage.total == 0


def test_a_bad_database_is_damage(tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:
    path = _damaged(tmp_path, "bad.db", b"SQLite format 3\x00" + b"\x01" * 200)
    assert main(["replay", str(path)]) == 1
    err = capfd.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1


# --- the command line -----------------------------------------------------------------------

def test_a_directory_is_named_a_directory(tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "logs.log").mkdir()
    assert main(["replay", str(tmp_path / "logs.log")]) == 1
    assert capsys.readouterr().err == f"error: {tmp_path / 'logs.log'} is a directory, " \
        "not a log file\n"


def test_speed_without_to_bus_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", str(DATA / "candump.log"), "--speed", "5"]) == 1
    assert capsys.readouterr().err == "error: --speed needs --to-bus\n"


@pytest.mark.parametrize("name", ["run.txt", "run.xyz", "run", "run.db.gz", "run.gz"])
def test_unknown_formats_offer_only_what_can_be_read(tmp_path: Path, name: str,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    path = _damaged(tmp_path, name, b"(0.0) can0 100#11\n")
    with pytest.raises(LogReadError):
        check_log_path(path)
    assert main(["replay", str(path)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: unknown log format") and err.count("\n") == 1
    offered = set(err.split("use one of ")[1].split(",")[0].split())
    assert offered == set(READ_SUFFIXES)


def test_the_suffixes_are_python_cans_readers() -> None:
    from can.io.generic import BinaryIOMessageReader, TextIOMessageReader
    from can.io.player import MESSAGE_READERS

    assert set(READ_SUFFIXES) == set(MESSAGE_READERS)
    gz = {f"{s}.gz" for s, r in MESSAGE_READERS.items()
          if issubclass(r, (TextIOMessageReader, BinaryIOMessageReader))}
    assert set(GZIP_SUFFIXES) == gz


def _iter_suffix_cases() -> Iterator[str]:
    yield from (f"x{s.upper()}" for s in READ_SUFFIXES)
    yield from (f"x{s}" for s in GZIP_SUFFIXES)


@pytest.mark.parametrize("name", list(_iter_suffix_cases()))
def test_every_readable_suffix_is_accepted_in_any_case(tmp_path: Path, name: str) -> None:
    path = _damaged(tmp_path, name, b"")
    check_log_path(path)


# --- any bytes at all -------------------------------------------------------------------------

@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(junk=st.lists(st.binary(max_size=40), max_size=6), where=st.integers(0, 14),
       suffix=st.sampled_from([".log", ".asc", ".csv", ".trc"]))
def test_junk_anywhere_never_raises_and_good_lines_are_kept(tmp_path: Path, junk: list[bytes],
                                                             where: int, suffix: str) -> None:
    source = {".log": "candump.log", ".asc": "vector.asc", ".csv": "pythoncan.csv",
              ".trc": "peak_v2_1.trc"}[suffix]
    lines = (DATA / source).read_bytes().splitlines(keepends=True)
    lines[where:where] = [j.replace(b"\n", b"").replace(b"\r", b"") + b"\n" for j in junk]
    path = tmp_path / f"junk{suffix}"
    path.write_bytes(b"".join(lines))
    log = _read(path)
    report = log.report
    assert sum(report.kinds.values()) == report.frames
    assert len(report.damage.items) == min(report.damage.total, MAX_KEPT)
    try:
        expected = python_can_reads(path)
    except Exception:
        return  # python-can gives up on this file; replay still read it (above) without raising
    if report.damage.total == 0:
        assert [key(m) for m in list(RecordedLog(path))] == [key(m) for m in expected]
