"""Frames as arrays, and candump ``.log`` text parsed into them by array code (pure, no I/O).

:class:`FrameBatch` holds consecutive CAN frames column by column: what replay hands the
monitor pipeline in time chunks instead of one ``can.Message`` object per frame.

:func:`parse_canutils` reads a run of complete ``.log`` lines (``candump -L``, python-can's
``CanutilsLogReader``) into one batch, with numpy over the bytes instead of Python per line,
and gives exactly the frames python-can gives for those lines (timestamp, identifier, flags,
DLC, data, channel, direction; ``tests/ground_station/test_fastlog.py`` compares the two on
generated and recorded logs). It reads only lines whose shape it has checked column by column
against a template: ``(SECONDS[.FRACTION]) CHANNEL ID#HEXDATA`` with an optional `` R``/`` T``
direction, the identifier 1-8 hex digits, the data whole bytes. Where any line of the run is
not of such a shape (a remote or CAN FD frame, odd spacing, a tab, a non-ASCII byte, a line
cut short) it returns ``None`` and the caller reads that run with python-can itself, line by
line, with every damaged place reported. So a clean log is read at array speed and anything
else exactly as before.

Why our own reader: python-can builds a ``Message`` per line in Python (about 7 us here), which
is more than replay's whole budget per frame; numpy parses the same lines in well under 1 us.

The timestamp: for a decimal ``N / 10**k`` with ``N < 2**53`` the quotient of the two exact
doubles is correctly rounded, so it is the double ``float()`` gives; a longer decimal is given
to ``float()`` itself.
"""

from __future__ import annotations

import datetime
import re
import struct
import zlib
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
import numpy.typing as npt

from ground_station.lazy_jit import njit_at_first_use

# python-can's canutils constants (can/io/canutils.py)
CAN_ERR_FLAG = 0x20000000
CAN_ERR_BUSERROR = 0x00000080
#: a template is looked for this many times per line length before the run is given up
MAX_TEMPLATES = 8

_NL, _CR = 10, 13
#: hex digit value per byte, 255 for anything else
_HEX = np.full(256, 255, dtype=np.uint8)
for _i, _c in enumerate(b"0123456789"):
    _HEX[_c] = _i
for _i, _c in enumerate(b"abcdef"):
    _HEX[_c] = 10 + _i
    _HEX[_c - 32] = 10 + _i
_DIGIT = np.full(256, 255, dtype=np.uint8)
_DIGIT[48:58] = np.arange(10, dtype=np.uint8)
_TEMPLATE = re.compile(
    rb"\((\d+)(?:(\.)(\d+))?\) ([^\s#]+) ([0-9A-Fa-f]{1,8})#((?:[0-9A-Fa-f]{2})*)( [RrTt])?")
_EXACT_MAX = 2 ** 53


_PLAIN_COLUMNS: dict[tuple[int, int], tuple[Any, ...]] = {}


def plain_columns(n: int, width: int) -> tuple[Any, ...]:
    """Read-only ``(all False, all True, lengths, channels of None)`` of ``n`` frames of
    ``width`` bytes (kept for small batches)."""
    columns = _PLAIN_COLUMNS.get((n, width))
    if columns is None:
        columns = (np.zeros(n, dtype=bool), np.ones(n, dtype=bool),
                   np.full(n, width, dtype=np.int64), np.empty(n, dtype=object))
        for column in columns:
            column.flags.writeable = False
        if n <= 1024 and len(_PLAIN_COLUMNS) < 4096:
            _PLAIN_COLUMNS[(n, width)] = columns
    return columns


@dataclass
class FrameBatch:
    """Consecutive frames, one array element per frame (python-can's ``Message`` fields).

    ``data`` is ``(n, width)`` bytes, the frame's own ``length`` of them valid and the rest 0;
    ``channel`` an object array (python-can gives an int for a numeric channel, else the
    string, ``None`` for an error frame).
    """

    t_s: npt.NDArray[np.float64]
    arbitration_id: npt.NDArray[np.int64]
    is_extended_id: npt.NDArray[np.bool_]
    is_remote_frame: npt.NDArray[np.bool_]
    is_error_frame: npt.NDArray[np.bool_]
    is_fd: npt.NDArray[np.bool_]
    is_rx: npt.NDArray[np.bool_]
    bitrate_switch: npt.NDArray[np.bool_]
    error_state_indicator: npt.NDArray[np.bool_]
    dlc: npt.NDArray[np.int64]
    length: npt.NDArray[np.int64]
    data: npt.NDArray[np.uint8]
    channel: npt.NDArray[np.object_]

    def __len__(self) -> int:
        return int(self.t_s.shape[0])

    def rows(self, start: int, stop: int) -> FrameBatch:
        """Frames ``start`` to ``stop - 1`` as a batch of their own."""
        return FrameBatch(*(getattr(self, f.name)[start:stop] for f in fields(self)))

    def payloads(self) -> list[bytes]:
        """Each frame's data as ``bytes``, in order."""
        n, width = self.data.shape
        if not width:
            return [b""] * n
        raw = self.data.tobytes()
        if n and bool((self.length == width).all()):
            return [raw[i:i + width] for i in range(0, n * width, width)]
        return [raw[i * width:i * width + int(k)] for i, k in enumerate(self.length.tolist())]

    @classmethod
    def from_frames(cls, t_s: list[float], arbitration_id: list[int],
                    payloads: list[bytes]) -> FrameBatch:
        """Received data frames (standard identifiers, no flags) as a batch."""
        n = len(t_s)
        lengths = np.fromiter((len(d) for d in payloads), dtype=np.int64, count=n)
        width = int(lengths.max()) if n else 0
        if n and bool((lengths == width).all()):
            data = np.frombuffer(b"".join(payloads), dtype=np.uint8).reshape(n, width).copy()
        else:
            data = np.zeros((n, width), dtype=np.uint8)
            for i, d in enumerate(payloads):
                data[i, :len(d)] = np.frombuffer(d, dtype=np.uint8)
        false = np.zeros(n, dtype=bool)
        channel = np.empty(n, dtype=object)
        return cls(
            t_s=np.array(t_s, dtype=np.float64),
            arbitration_id=np.array(arbitration_id, dtype=np.int64),
            is_extended_id=false, is_remote_frame=false.copy(), is_error_frame=false.copy(),
            is_fd=false.copy(), is_rx=np.ones(n, dtype=bool), bitrate_switch=false.copy(),
            error_state_indicator=false.copy(), dlc=lengths.copy(), length=lengths,
            data=data, channel=channel)

    @classmethod
    def from_arrays(cls, t_s: npt.NDArray[np.float64], arbitration_id: npt.NDArray[np.int64],
                    data: npt.NDArray[np.uint8]) -> FrameBatch:
        """Data frames of ``data.shape[1]`` bytes each (standard identifiers, no flags).

        The flag, length and channel columns are shared and read-only (a fleet's small
        batches: one allocation each instead of nine)."""
        n, width = data.shape
        false, true, lengths, channel = plain_columns(n, width)
        return cls(
            t_s=t_s, arbitration_id=arbitration_id, is_extended_id=false,
            is_remote_frame=false, is_error_frame=false, is_fd=false, is_rx=true,
            bitrate_switch=false, error_state_indicator=false, dlc=lengths, length=lengths,
            data=data, channel=channel)

    @classmethod
    def from_messages(cls, messages: list[Any]) -> FrameBatch:
        """A batch of python-can ``Message`` objects (or anything with their attributes)."""
        n = len(messages)
        width = max([len(m.data) for m in messages], default=0)
        data = np.zeros((n, width), dtype=np.uint8)
        for i, m in enumerate(messages):
            if len(m.data):
                data[i, :len(m.data)] = np.frombuffer(bytes(m.data), dtype=np.uint8)
        channel = np.empty(n, dtype=object)
        channel[:] = [m.channel for m in messages]

        def flags(name: str) -> npt.NDArray[np.bool_]:
            return np.array([bool(getattr(m, name)) for m in messages], dtype=bool)

        return cls(
            t_s=np.array([m.timestamp for m in messages], dtype=np.float64),
            arbitration_id=np.array([m.arbitration_id for m in messages], dtype=np.int64),
            is_extended_id=flags("is_extended_id"), is_remote_frame=flags("is_remote_frame"),
            is_error_frame=flags("is_error_frame"), is_fd=flags("is_fd"),
            is_rx=flags("is_rx"), bitrate_switch=flags("bitrate_switch"),
            error_state_indicator=flags("error_state_indicator"),
            dlc=np.array([m.dlc for m in messages], dtype=np.int64),
            length=np.array([len(m.data) for m in messages], dtype=np.int64),
            data=data, channel=channel)


def parse_canutils(buf: bytes) -> FrameBatch | None:
    """The frames of ``buf`` (whole ``.log`` lines, each ending in ``\\n``), as python-can reads
    them; ``None`` where any line is not of a shape checked here (see the module docstring)."""
    a = np.frombuffer(buf, dtype=np.uint8)
    if not a.size:
        return _empty()
    # (Control characters, CR among them, go to python-can: str.split() takes \x1c-\x1f for
    # whitespace, a bytes pattern does not.)
    if a[-1] != _NL or bool((a >= 128).any()) or bool(((a < 32) & (a != _NL)).any()):
        return None
    ends = np.flatnonzero(a == _NL)
    starts = np.empty_like(ends)
    starts[0] = 0
    starts[1:] = ends[:-1] + 1
    lengths = ends - starts
    # python-can skips lines that are empty once stripped; only truly empty ones are taken here
    keep = lengths > 0
    starts, lengths = starts[keep], lengths[keep]
    n = int(starts.shape[0])
    if not n:
        return _empty()
    t_s = np.empty(n, dtype=np.float64)
    ident = np.empty(n, dtype=np.int64)
    width_id = np.empty(n, dtype=np.int64)
    is_rx = np.empty(n, dtype=bool)
    length = np.empty(n, dtype=np.int64)
    channel = np.empty(n, dtype=object)
    rows_data: list[tuple[npt.NDArray[np.intp], npt.NDArray[np.uint8]]] = []
    for size in np.unique(lengths).tolist():
        rows_all = np.flatnonzero(lengths == size)
        block_all = a[starts[rows_all][:, None] + np.arange(size)]
        # Lines of one length group further by where their delimiters are; each such group is
        # checked against the template of its first line (a few, where channels differ).
        keys = (np.argmax(block_all == ord(")"), axis=1).astype(np.int64)
                + (np.argmax(block_all == ord("#"), axis=1).astype(np.int64) << 16)
                + (np.argmax(block_all == ord("."), axis=1).astype(np.int64) << 32))
        if bool((keys == keys[0]).all()):
            shapes, which = keys[:1], np.zeros(keys.shape[0], dtype=np.intp)
        else:
            shapes, which = np.unique(keys, return_inverse=True)
        for shape in range(shapes.shape[0]):
            if shapes.shape[0] == 1:
                rows, block = rows_all, block_all
            else:
                chosen = which == shape
                rows, block = rows_all[chosen], block_all[chosen]
            for _ in range(MAX_TEMPLATES):
                done = _parse_template(block, rows, t_s, ident, width_id, is_rx, length,
                                       channel, rows_data)
                if done is None:
                    return None
                if done.all():
                    break
                rows, block = rows[~done], block[~done]
            else:
                return None
    width = max((d.shape[1] for _, d in rows_data), default=0)
    data = np.zeros((n, width), dtype=np.uint8)
    for rows, d in rows_data:
        data[rows, :d.shape[1]] = d
    error = ((ident & CAN_ERR_FLAG) != 0) & ((ident & CAN_ERR_BUSERROR) != 0)
    false = np.zeros(n, dtype=bool)
    batch = FrameBatch(
        t_s=t_s, arbitration_id=ident & 0x1FFFFFFF, is_extended_id=width_id > 3,
        is_remote_frame=false, is_error_frame=error, is_fd=false.copy(), is_rx=is_rx,
        bitrate_switch=false.copy(), error_state_indicator=false.copy(), dlc=length.copy(),
        length=length, data=data, channel=channel)
    if error.any():
        # python-can's Message(timestamp=..., is_error_frame=True): every other field default
        batch.arbitration_id[error] = 0
        batch.is_extended_id[error] = True
        batch.is_rx[error] = True
        batch.dlc[error] = 0
        batch.length[error] = 0
        batch.data[error] = 0
        batch.channel[error] = None
    return batch


def _parse_template(
    block: npt.NDArray[np.uint8], rows: npt.NDArray[np.intp], t_s: npt.NDArray[np.float64],
    ident: npt.NDArray[np.int64], width_id: npt.NDArray[np.int64],
    is_rx: npt.NDArray[np.bool_], length: npt.NDArray[np.int64],
    channel: npt.NDArray[np.object_],
    rows_data: list[tuple[npt.NDArray[np.intp], npt.NDArray[np.uint8]]],
) -> npt.NDArray[np.bool_] | None:
    """Parse the lines of ``block`` (equal length) that share the first line's shape; return
    which did (``None``: the first line is of no shape read here)."""
    m = _TEMPLATE.fullmatch(block[0].tobytes())
    if m is None:
        return None
    p_int0, p_int1 = m.span(1)
    p_dot = m.start(2) if m.group(2) is not None else -1
    p_frac0, p_frac1 = m.span(3) if m.group(3) is not None else (p_int1, p_int1)
    p_ch0, p_ch1 = m.span(4)
    p_id0, p_id1 = m.span(5)
    p_d0, p_d1 = m.span(6)
    p_flag = m.start(7) + 1 if m.group(7) is not None else -1
    size = block.shape[1]
    ok = (block[:, 0] == ord("(")) & (block[:, p_frac1] == ord(")"))
    ok &= block[:, p_frac1 + 1] == ord(" ")
    ok &= (block[:, p_ch0:p_ch1] == block[0, p_ch0:p_ch1]).all(axis=1)
    ok &= (block[:, p_ch1] == ord(" ")) & (block[:, p_id1] == ord("#"))
    if p_dot >= 0:
        ok &= block[:, p_dot] == ord(".")
    digits_int = _DIGIT[block[:, p_int0:p_int1]]
    digits_frac = _DIGIT[block[:, p_frac0:p_frac1]]
    ok &= (digits_int != 255).all(axis=1) & (digits_frac != 255).all(axis=1)
    nib_id = _HEX[block[:, p_id0:p_id1]]
    nib_data = _HEX[block[:, p_d0:p_d1]]
    ok &= (nib_id != 255).all(axis=1) & (nib_data != 255).all(axis=1)
    if p_flag >= 0:
        flag = block[:, p_flag]
        ok &= block[:, p_flag - 1] == ord(" ")
        ok &= (flag == ord("R")) | (flag == ord("r")) | (flag == ord("T")) | (flag == ord("t"))
        rx = (flag == ord("R")) | (flag == ord("r"))
        assert p_flag == size - 1
    else:
        rx = np.ones(block.shape[0], dtype=bool)
        assert p_d1 == size
    if not ok[0]:  # pragma: no cover - the template's own line fits it by construction
        return None
    sel = np.flatnonzero(ok)
    out_rows = rows[sel]
    # timestamp: all its digits as one integer over a power of ten
    digits = np.concatenate([digits_int[sel], digits_frac[sel]], axis=1).astype(np.int64)
    n_digits = digits.shape[1]
    if n_digits <= 18:
        powers = 10 ** np.arange(n_digits - 1, -1, -1, dtype=np.int64)
        whole = digits @ powers
        stamps = whole.astype(np.float64) / (10.0 ** (p_frac1 - p_frac0))
        inexact = np.flatnonzero(whole >= _EXACT_MAX)
    else:
        stamps = np.empty(sel.shape[0], dtype=np.float64)
        inexact = np.arange(sel.shape[0])
    for j in inexact.tolist():
        stamps[j] = float(block[sel[j], 1:p_frac1].tobytes())
    t_s[out_rows] = stamps
    shifts = 4 * np.arange(p_id1 - p_id0 - 1, -1, -1, dtype=np.int64)
    ident[out_rows] = (nib_id[sel].astype(np.int64) << shifts).sum(axis=1)
    width_id[out_rows] = p_id1 - p_id0
    is_rx[out_rows] = rx[sel]
    nd = nib_data[sel]
    length[out_rows] = nd.shape[1] // 2
    rows_data.append((out_rows, ((nd[:, 0::2] << 4) | nd[:, 1::2]).astype(np.uint8)))
    name = block[0, p_ch0:p_ch1].tobytes().decode("ascii")
    channel[out_rows] = int(name) if name.isdigit() else name
    return ok


def _empty() -> FrameBatch:
    b = np.zeros(0, dtype=bool)
    i = np.zeros(0, dtype=np.int64)
    return FrameBatch(np.zeros(0), i, b, b, b, b, b, b, b, i, i,
                      np.zeros((0, 0), dtype=np.uint8), np.empty(0, dtype=object))


# -- BLF ----------------------------------------------------------------------------------------
# python-can's BLFReader (can/io/blf.py, 4.x), read by array code where the file is of the
# plain kind python-can's own writer makes: LOG_CONTAINER objects (stored or zlib) holding
# CAN_MESSAGE / CAN_MESSAGE2 objects. Anything else python-can yields (error and FD frames),
# warns about or fails on makes :func:`parse_blf` return None, and the caller reads the file
# with python-can.

_BLF_FILE_HEADER = struct.Struct("<4sLBBBBBBBBQQLL8H8H")
_BLF_OBJ_BASE = struct.Struct("<4sHHLL")
_BLF_CONTAINER = struct.Struct("<H6xL4x")
_LOG_CONTAINER = 10
#: object types python-can turns into frames; of these only CAN_MESSAGE(2) are read here
_BLF_FRAME_TYPES = (1, 86, 73, 100, 101)


def blf_start_timestamp(systemtime: tuple[int, ...]) -> float:
    """python-can's ``systemtime_to_timestamp`` (the file header's start, UTC)."""
    try:
        return datetime.datetime(systemtime[0], systemtime[1], systemtime[3], systemtime[4],
                                 systemtime[5], systemtime[6], systemtime[7] * 1000,
                                 tzinfo=datetime.timezone.utc).timestamp()
    except ValueError:
        return 0


def parse_blf(raw: bytes) -> FrameBatch | None:
    """The frames of a whole ``.blf`` file's bytes as python-can reads them, or ``None`` where
    the file holds anything but what is read here (see above)."""
    if len(raw) < _BLF_FILE_HEADER.size:
        return None
    header = _BLF_FILE_HEADER.unpack_from(raw)
    if header[0] != b"LOGG":
        return None
    start = blf_start_timestamp(header[14:22])
    pos = header[1]
    if pos < _BLF_FILE_HEADER.size:
        return None  # python-can reads a negative rest of the header: to the end of the file
    parts: list[bytes] = []
    size = len(raw)
    while pos < size:
        if pos + _BLF_OBJ_BASE.size > size:
            return None
        signature, _, _, obj_size, obj_type = _BLF_OBJ_BASE.unpack_from(raw, pos)
        if signature != b"LOBJ" or obj_size < _BLF_OBJ_BASE.size:
            return None
        body = raw[pos + _BLF_OBJ_BASE.size:pos + obj_size]
        if len(body) < obj_size - _BLF_OBJ_BASE.size:
            return None
        pos += obj_size + obj_size % 4
        if obj_type != _LOG_CONTAINER:
            continue
        if len(body) < _BLF_CONTAINER.size:
            return None
        method, _ = _BLF_CONTAINER.unpack_from(body)
        if method == 0:
            parts.append(body[_BLF_CONTAINER.size:])
        elif method == 2:
            try:
                parts.append(zlib.decompressobj().decompress(body[_BLF_CONTAINER.size:]))
            except zlib.error:
                return None
        else:
            return None
    data = np.frombuffer(b"".join(parts), dtype=np.uint8)
    n_max = data.shape[0] // 48 + 1
    stamp = np.zeros(n_max, dtype=np.uint64)
    tens = np.zeros(n_max, dtype=np.bool_)
    cols = np.zeros((n_max, 4), dtype=np.int64)  # channel, flags, dlc, can id
    payload = np.zeros((n_max, 8), dtype=np.uint8)
    n = int(_walk_blf(data, stamp, tens, cols, payload))
    if n < 0:
        return None
    stamp, tens, cols, payload = stamp[:n], tens[:n], cols[:n], payload[:n]
    if n and int(stamp.max()) >= _EXACT_MAX:
        return None  # (float(Decimal(ts) * factor) is ts / 10**k only below 2**53)
    t_s = stamp.astype(np.float64) / np.where(tens, 1e5, 1e9) + start
    can_id = cols[:, 3]
    flags = cols[:, 1]
    dlc = cols[:, 2]
    remote = (flags & 0x80) != 0
    # data[:dlc]; a remote frame's Message has none
    length = np.where(remote, 0, np.minimum(dlc, 8))
    payload = payload * (np.arange(8) < length[:, None])
    channel = np.empty(n, dtype=object)
    channel[:] = (cols[:, 0] - 1).tolist()
    false = np.zeros(n, dtype=bool)
    return FrameBatch(
        t_s=t_s, arbitration_id=can_id & 0x1FFFFFFF, is_extended_id=(can_id & 0x80000000) != 0,
        is_remote_frame=remote, is_error_frame=false, is_fd=false.copy(),
        is_rx=(flags & 0x1) == 0, bitrate_switch=false.copy(),
        error_state_indicator=false.copy(), dlc=dlc, length=length,
        data=payload.astype(np.uint8), channel=channel)


def _walk_blf_py(data, stamp, tens, fields, payload):  # type: ignore[no-untyped-def]
    """Walk the containers' objects as python-can's ``_parse_data`` does, over all of them at
    once (python-can carries an object cut by a container's end over into the next, and
    drops what is left at the end of the file); return the frames read, or -1 where python-can
    would yield, warn or fail on something not read here."""
    n = data.shape[0]
    pos = 0
    k = 0
    while True:
        # find the next object within 8 bytes (python-can's data.index(b"LOBJ", pos, pos + 8))
        found = -1
        end = min(pos + 8, n)
        for q in range(pos, end - 3):
            if data[q] == 76 and data[q + 1] == 79 and data[q + 2] == 66 and data[q + 3] == 74:
                found = q
                break
        if found < 0:
            if pos + 8 > n:
                return k  # the rest is a tail no container completes
            return -1  # python-can raises BLFParseError
        pos = found
        if pos + 16 > n:
            return k
        header_version = np.int64(data[pos + 6]) | (np.int64(data[pos + 7]) << 8)
        obj_size = (np.int64(data[pos + 8]) | (np.int64(data[pos + 9]) << 8)
                    | (np.int64(data[pos + 10]) << 16) | (np.int64(data[pos + 11]) << 24))
        obj_type = (np.int64(data[pos + 12]) | (np.int64(data[pos + 13]) << 8)
                    | (np.int64(data[pos + 14]) << 16) | (np.int64(data[pos + 15]) << 24))
        next_pos = pos + obj_size
        if next_pos > n:
            return k
        if header_version == 1:
            head = 16
        elif header_version == 2:
            head = 24
        else:
            return -1  # python-can warns and skips it
        frame = obj_type == 1 or obj_type == 86
        if not frame:
            for other in (73, 100, 101):
                if obj_type == other:
                    return -1
            pos = next_pos
            if obj_size < 16:
                return -1
            continue
        body = pos + 16 + head
        if body + 16 > next_pos:
            return -1  # a frame object too short for its fields
        h = pos + 16
        flags = (np.int64(data[h]) | (np.int64(data[h + 1]) << 8)
                 | (np.int64(data[h + 2]) << 16) | (np.int64(data[h + 3]) << 24))
        ts_at = h + 8
        ts = np.uint64(0)
        for b in range(8):
            ts |= np.uint64(data[ts_at + b]) << np.uint64(8 * b)
        stamp[k] = ts
        tens[k] = flags == 1
        fields[k, 0] = np.int64(data[body]) | (np.int64(data[body + 1]) << 8)
        fields[k, 1] = data[body + 2]
        fields[k, 2] = data[body + 3]
        fields[k, 3] = (np.int64(data[body + 4]) | (np.int64(data[body + 5]) << 8)
                        | (np.int64(data[body + 6]) << 16) | (np.int64(data[body + 7]) << 24))
        for b in range(8):
            payload[k, b] = data[body + 8 + b]
        k += 1
        pos = next_pos


#: (numba is imported only when a .blf is first read this way)
_walk_blf = njit_at_first_use(_walk_blf_py)
