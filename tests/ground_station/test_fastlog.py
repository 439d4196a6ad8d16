"""The array reader of ``.log`` files reads exactly what python-can reads.

``RecordedLog.batches`` parses clean ``.log`` chunks with numpy (``ground_station.fastlog``)
and hands the rest to python-can. Compared here, field by field, with ``can.LogReader`` on
generated logs of many line shapes (timestamps of any width, beyond 2**53 too; numeric and
named channels; 1-8 digit identifiers, error-flagged ones among them; 0-8 and 64 data bytes;
with and without a direction) and with lines mixed in that the array reader does not take
(remote and FD frames, tabs, double spaces, junk, a missing last line end, CRLF), in small
chunks so the hand-over falls mid-file; the damage report is the one iteration gives.
"""

from __future__ import annotations

import random
import struct
from pathlib import Path
from typing import Any

import can
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ground_station.fastlog import FrameBatch, parse_blf, parse_canutils
from ground_station.logread import RecordedLog

DATA = Path(__file__).resolve().parents[1] / "data" / "foreign_logs"


def key(m: can.Message) -> tuple[object, ...]:
    return (m.timestamp, m.arbitration_id, m.is_extended_id, m.is_remote_frame,
            m.is_error_frame, m.is_fd, m.bitrate_switch, m.error_state_indicator, m.dlc,
            bytes(m.data), m.channel, m.is_rx)


def batch_keys(batches: list[FrameBatch]) -> list[tuple[object, ...]]:
    out = []
    for b in batches:
        for i, data in enumerate(b.payloads()):
            out.append((float(b.t_s[i]), int(b.arbitration_id[i]), bool(b.is_extended_id[i]),
                        bool(b.is_remote_frame[i]), bool(b.is_error_frame[i]),
                        bool(b.is_fd[i]), bool(b.bitrate_switch[i]),
                        bool(b.error_state_indicator[i]), int(b.dlc[i]), data,
                        b.channel[i], bool(b.is_rx[i])))
    return out


def python_can_reads(path: Path) -> list[tuple[object, ...]]:
    reader = can.LogReader(str(path))
    try:
        return [key(m) for m in reader]
    finally:
        reader.stop()


def clean_line(rng: random.Random) -> str:
    whole = rng.choice([0, 1, 7, 1436509052, 1800000000, 10 ** 17 + 3])
    frac_digits = rng.choice([0, 1, 3, 6, 6, 6, 9])
    stamp = str(whole + rng.randrange(100000))
    if frac_digits:
        stamp += "." + "".join(rng.choice("0123456789") for _ in range(frac_digits))
    channel = rng.choice(["vcan0", "can1", "0", "12", "slcan0"])
    id_digits = rng.choice([3, 3, 3, 8, 1, 2, 5])
    ident = rng.randrange(16 ** id_digits)
    if id_digits == 8 and rng.random() < 0.3:
        ident |= 0x20000000 | rng.choice([0x80, 0x40])  # error-flagged, bus error or not
    hex_id = f"{ident:0{id_digits}x}"
    hex_id = hex_id.upper() if rng.random() < 0.5 else hex_id
    n = rng.choice([0, 1, 4, 8, 8, 8, 64])
    data = "".join(f"{rng.randrange(256):02X}" for _ in range(n))
    data = data.lower() if rng.random() < 0.2 else data
    end = rng.choice(["", " R", " T", " r", " t"])
    return f"({stamp}) {channel} {hex_id}#{data}{end}\n"


def odd_line(rng: random.Random) -> str:
    return rng.choice([
        "(1.000000) vcan0 123#R\n",                      # remote
        "(1.000000) vcan0 123#R8 T\n",
        "(1.000000) vcan0 123##3112233 R\n",             # CAN FD with flags
        "(1.000000)  vcan0  123#1122\n",                 # double spaces
        "(1.000000)\tvcan0\t123#1122 T\n",               # tabs
        "   \n",                                         # blank after stripping
        "\n",
        "(1.000000) vcan0 123#112 T\n",                  # half a byte
        "garbage that python-can cannot read\n",
        "(1.000000) vcan0 123#1122 T   \n",              # trailing spaces
        "(-1.5) vcan0 123#1122\n",                       # a sign
        "(1e3) vcan0 123#1122\n",                        # an exponent
        "(1.000000) vcan0 123456789#11\n",               # 9 id digits
    ])


@pytest.mark.parametrize("seed", range(6))
def test_clean_logs_are_read_by_array_code_as_python_can_reads_them(tmp_path: Path,
                                                                     seed: int) -> None:
    rng = random.Random(seed)
    text = "".join(clean_line(rng) for _ in range(3000))
    assert parse_canutils(text.encode()) is not None  # all of it by array code
    path = tmp_path / "clean.log"
    path.write_text(text)
    for rows in (64, 8192):
        log = RecordedLog(path)
        got = batch_keys(list(log.batches(rows)))
        assert got == python_can_reads(path)
        assert log.report.frames == len(got) and log.report.damage.total == 0
        assert log.report.error_frames == sum(1 for k in got if k[4])


@pytest.mark.parametrize("seed", range(6))
def test_lines_the_array_reader_does_not_take_are_read_by_python_can_mid_file(
        tmp_path: Path, seed: int) -> None:
    rng = random.Random(100 + seed)
    lines = [clean_line(rng) for _ in range(2000)]
    for _ in range(rng.randrange(1, 4)):
        lines.insert(rng.randrange(len(lines)), odd_line(rng))
    if seed % 3 == 0:
        lines[-1] = lines[-1].rstrip("\n")  # the last line end is missing
    if seed % 3 == 1:
        lines[len(lines) // 2] = lines[len(lines) // 2].replace("\n", "\r\n")
    path = tmp_path / "mixed.log"
    path.write_text("".join(lines), newline="")
    iterated = RecordedLog(path)
    expected = [key(m) for m in iterated]
    log = RecordedLog(path)
    got = batch_keys(list(log.batches(64)))
    assert got == expected
    assert log.report == iterated.report  # the same damage and warnings, at the same lines
    if iterated.report.damage.total == 0:
        assert got == python_can_reads(path)


def test_the_corpus_logs_read_the_same_in_batches() -> None:
    for name in ("candump.log", "candump_no_newline.log"):
        path = DATA / name
        iterated = RecordedLog(path)
        expected = [key(m) for m in iterated]
        log = RecordedLog(path)
        assert batch_keys(list(log.batches())) == expected
        assert log.report == iterated.report


def test_a_gzip_log_cut_short_is_read_then_reported(tmp_path: Path) -> None:
    import gzip

    rng = random.Random(7)
    raw = gzip.compress("".join(clean_line(rng) for _ in range(4000)).encode())
    path = tmp_path / "cut.log.gz"
    path.write_bytes(raw[: len(raw) * 2 // 3])
    iterated = RecordedLog(path)
    expected = [key(m) for m in iterated]
    log = RecordedLog(path)
    assert batch_keys(list(log.batches(64))) == expected
    assert log.report == iterated.report and log.report.damage.total == 1


def test_long_timestamps_are_the_doubles_float_gives() -> None:
    # N / 10**k is exact-rounded only for N < 2**53; longer decimals go to float() itself
    stamps = ["9007199254.740993", "9007199254.740992", "123456789012345678.25",
              "0.000000000000000001", "1800000000.000001", "4503599627370497.5"]
    text = "".join(f"({s}) can0 1#00\n" for s in stamps).encode()
    batch = parse_canutils(text)
    assert batch is not None
    assert batch.t_s.tolist() == [float(s) for s in stamps]


@settings(max_examples=80, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(stamps=st.lists(st.decimals(min_value=0, max_value=10 ** 10, places=6,
                                   allow_nan=False), min_size=1, max_size=40))
def test_any_six_decimal_timestamp_is_read_as_float_reads_it(stamps: list[object]) -> None:
    text = "".join(f"({s:f}) vcan0 201#0011223344556677 T\n" for s in stamps).encode()
    batch = parse_canutils(text)
    assert batch is not None
    assert batch.t_s.tolist() == [float(f"{s:f}") for s in stamps]
    assert np.all(batch.arbitration_id == 0x201)


# --- .blf ------------------------------------------------------------------------------------

def _blf_helpers() -> Any:
    import importlib

    return importlib.import_module("tests.ground_station.test_replay_corpus")


def same_as_iterating(path: Path) -> tuple[bool, RecordedLog]:
    iterated = RecordedLog(path)
    expected = [key(m) for m in iterated]
    log = RecordedLog(path)
    got = batch_keys(list(log.batches(97)))
    assert got == expected
    assert log.report == iterated.report
    return bool(expected), log


def frame_objects(rng: random.Random, n: int) -> list[bytes]:
    h = _blf_helpers()
    out = []
    t_ns = rng.randrange(10 ** 9)
    for _ in range(n):
        t_ns += rng.randrange(1, 10 ** 7)
        dlc = rng.choice([0, 3, 8, 8, 8, 12])  # a DLC past 8 keeps 8 bytes
        ident = rng.randrange(0x800) if rng.random() < 0.8 else 0x80000000 | rng.randrange(
            1 << 29)
        body = h.CAN_MSG.pack(rng.randrange(1, 4), rng.choice([0, 0, 0x01, 0x80]), dlc, ident,
                              bytes(rng.randrange(256) for _ in range(8)))
        kind = rng.random()
        if kind < 0.1:
            out.append(h.blf_object(65, struct.pack("<LLL4x", 0, 0, 5) + b"hello", t_ns))
        obj_type = 86 if kind > 0.8 else 1
        out.append(h.blf_object(obj_type, body + (bytes(8) if obj_type == 86 else b""), t_ns,
                                version=rng.choice([1, 2])))
    return out


@pytest.mark.parametrize("seed", range(4))
def test_plain_blf_files_are_read_by_array_code_as_python_can_reads_them(
        tmp_path: Path, seed: int) -> None:
    h = _blf_helpers()
    rng = random.Random(seed)
    raw = h.build_blf(frame_objects(rng, 1500), compress=seed % 2 == 0,
                      container_bytes=rng.choice([300, 700, 1 << 17]))
    assert parse_blf(raw) is not None  # all of it by array code
    path = tmp_path / "plain.blf"
    path.write_bytes(raw)
    some, log = same_as_iterating(path)
    assert some and log.report.damage.total == 0
    assert batch_keys(list(RecordedLog(path).batches())) == python_can_reads(path)


def test_a_blf_written_by_python_can_is_read_by_array_code(tmp_path: Path) -> None:
    path = tmp_path / "pycan.blf"
    writer = can.Logger(str(path))
    for i in range(5000):
        writer.on_message_received(can.Message(
            timestamp=1.8e9 + 0.00137 * i, arbitration_id=0x200 + i % 7, data=bytes([i % 256]) * 8,
            is_extended_id=False, is_rx=i % 3 != 0))
    writer.stop()
    assert parse_blf(path.read_bytes()) is not None
    assert same_as_iterating(path)[0]
    assert batch_keys(list(RecordedLog(path).batches())) == python_can_reads(path)


def test_blf_files_with_other_frames_or_damage_are_read_by_python_can(tmp_path: Path) -> None:
    h = _blf_helpers()
    raw = h.build_blf(h.blf_objects())  # error and FD frames among them
    assert parse_blf(raw) is None
    for name, data in (("other.blf", raw),
                       ("cut.blf", h.build_blf(frame_objects(random.Random(1), 300))[:-700]),
                       ("unfinished.blf", h.build_blf(frame_objects(random.Random(2), 300),
                                                      finalised=False))):
        path = tmp_path / name
        path.write_bytes(data)
        same_as_iterating(path)


def test_control_characters_python_can_splits_on_go_to_python_can(tmp_path: Path) -> None:
    # str.split() takes \x1c-\x1f for whitespace; a bytes pattern's \s does not
    good = "(1.000000) can0 201#0011223344556677 T\n"
    for odd in ("(1.000010) ca\x1fn0 201#0011223344556677 T\n",
                "(1.000010) \x1ecan0 201#0011223344556677 T\n",
                "(1.000010) can0 201#0011223344556677 T\x0c\n"):
        assert parse_canutils((good + odd).encode()) is None
        path = tmp_path / "odd.log"
        path.write_bytes((good + odd + good).encode())
        same_as_iterating(path)


def test_a_batch_of_frames_without_data_gives_its_empty_payloads() -> None:
    batch = parse_canutils(b"(1.0) can0 201#\n(1.5) can0 7FF# T\n")
    assert batch is not None and batch.data.shape == (2, 0)
    assert batch.payloads() == [b"", b""]
    assert batch.rows(1, 2).payloads() == [b""]


def test_a_blf_header_shorter_than_its_fields_goes_to_python_can(tmp_path: Path) -> None:
    h = _blf_helpers()
    raw = bytearray(h.build_blf(frame_objects(random.Random(3), 50)))
    struct.pack_into("<L", raw, 4, 40)  # header size 40: python-can reads the rest as header
    assert parse_blf(bytes(raw)) is None
    path = tmp_path / "short_header.blf"
    path.write_bytes(bytes(raw))
    same_as_iterating(path)
