"""The fleet downlink: CAN frames of one rover packed into compact binary batches (pure codec).

A rover's uplink publishes one batch per zenoh sample on ``rover/<id>/can``. A batch keeps
each frame's **sender** timestamp (the rover's clock, in microseconds), so the ground station
times telemetry by when it was measured, not by when it arrived.

Layout (little-endian), version 1::

    header  24 bytes
      u8   version          1
      u8   flags            bit 0: GAP, frames were dropped on the rover side since the
                            previous batch that was sent (see ``dropped_frames``)
      u16  count            frames in this batch, 0-65535
      u32  seq              batch sequence number, +1 per batch produced (wraps at 2**32);
                            a batch dropped by the uplink also uses up its number
      u32  dropped_frames   frames dropped by the uplink so far (cumulative, wraps)
      u32  dropped_batches  batches dropped by the uplink so far (cumulative, wraps)
      u64  base_us          timestamp of the first frame, microseconds since the Unix epoch
    frame   9 + len(data) bytes, ``count`` times
      u32  dt_us            timestamp - base_us, microseconds (a batch spans < 71 min)
      u32  can_id           bits 0-28 identifier, bit 31 extended, bit 30 remote,
                            bit 29 error frame (SocketCAN's layout)
      u8   dlc_flags        bits 0-6 data length in bytes (0-64), bit 7 CAN FD
      ...  data             that many bytes

An 8-byte classical frame costs 17 bytes; a 20 ms batch of one rover at the default 100 Hz
per wheel (about 8 frames) is about 160 bytes. The cumulative drop counters make a lost
marker harmless: the next batch that arrives carries the totals. Sequence gaps that the
counters do not explain were lost on the way (radio, link emulation).

:class:`Batcher` groups frames by time or count; :func:`encode_batch` and
:func:`decode_batch` convert. A batch that is cut short or malformed part-way decodes to the
frames before the damage plus an error naming the byte offset. No I/O here.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

from protocols.errors import ProtocolError

#: the batch layout this module writes and reads
VERSION = 1
#: header flag: frames were dropped on the rover side since the previous batch sent
FLAG_GAP = 0x01
#: default batch period, seconds of sender time from the first frame of a batch
DEFAULT_PERIOD_S = 0.02
#: default frame limit of one batch
DEFAULT_MAX_FRAMES = 256
#: largest data field (CAN FD)
MAX_DATA_BYTES = 64

_HEADER = struct.Struct("<BBHIIIQ")
_FRAME = struct.Struct("<IIB")
HEADER_BYTES = _HEADER.size
FRAME_OVERHEAD_BYTES = _FRAME.size
_ID_MASK = 0x1FFFFFFF
_EXTENDED = 1 << 31
_REMOTE = 1 << 30
_ERROR = 1 << 29
_FD = 0x80
_U32 = 1 << 32


class DownlinkError(ProtocolError, ValueError):
    """A batch or frame that cannot be encoded, or a header that cannot be decoded."""


@dataclass(frozen=True)
class Frame:
    """One CAN frame with its sender timestamp ``t_us`` (microseconds since the Unix epoch)."""

    t_us: int
    arbitration_id: int
    data: bytes
    is_extended_id: bool = False
    is_remote_frame: bool = False
    is_error_frame: bool = False
    is_fd: bool = False

    @property
    def t_s(self) -> float:
        """Timestamp in seconds since the Unix epoch."""
        return self.t_us / 1e6


@dataclass(frozen=True)
class Batch:
    """A batch as sent: header fields (see the module docstring) and its frames."""

    seq: int
    frames: tuple[Frame, ...]
    dropped_frames: int = 0
    dropped_batches: int = 0
    gap: bool = False


@dataclass(frozen=True)
class DecodedBatch:
    """What :func:`decode_batch` recovered: the batch (frames up to any damage) and the error.

    ``error`` is ``None`` for a whole batch, else one line naming the byte offset where
    decoding stopped; ``frames_expected`` is the header's count.
    """

    batch: Batch
    frames_expected: int
    error: str | None = None


def time_us(t_s: float) -> int:
    """Seconds to whole microseconds, rounded half to even like ``round``."""
    if not math.isfinite(t_s) or t_s < 0:
        raise DownlinkError(f"timestamp must be finite and >= 0, got {t_s!r}")
    return int(round(t_s * 1e6))


def _can_id(frame: Frame) -> int:
    ident = frame.arbitration_id
    limit = _ID_MASK if frame.is_extended_id else 0x7FF
    if not isinstance(ident, int) or not 0 <= ident <= limit:
        raise DownlinkError(f"CAN id {ident!r} out of range for "
                            f"{'an extended' if frame.is_extended_id else 'a standard'} frame")
    return (ident | (_EXTENDED if frame.is_extended_id else 0)
            | (_REMOTE if frame.is_remote_frame else 0) | (_ERROR if frame.is_error_frame else 0))


def encoded_size(frames: Iterable[Frame]) -> int:
    """Bytes :func:`encode_batch` writes for these frames (header included)."""
    return HEADER_BYTES + sum(FRAME_OVERHEAD_BYTES + len(f.data) for f in frames)


def encode_batch(batch: Batch) -> bytes:
    """The bytes of ``batch``; raises :class:`DownlinkError` on a frame that cannot be sent.

    Frames need not be in time order but none may be older than the first.
    """
    frames = batch.frames
    if len(frames) > 0xFFFF:
        raise DownlinkError(f"a batch holds at most 65535 frames, got {len(frames)}")
    base_us = frames[0].t_us if frames else 0
    flags = FLAG_GAP if batch.gap else 0
    parts = [_HEADER.pack(VERSION, flags, len(frames), batch.seq % _U32,
                          batch.dropped_frames % _U32, batch.dropped_batches % _U32, base_us)]
    for f in frames:
        dt_us = f.t_us - base_us
        if not 0 <= dt_us < _U32:
            raise DownlinkError(f"frame at {f.t_us} us is outside its batch (base {base_us} us)")
        n = len(f.data)
        if n > MAX_DATA_BYTES or (n > 8 and not f.is_fd):
            raise DownlinkError(f"{n} data bytes do not fit a "
                                f"{'CAN FD' if f.is_fd else 'classical CAN'} frame")
        parts.append(_FRAME.pack(dt_us, _can_id(f), n | (_FD if f.is_fd else 0)))
        parts.append(bytes(f.data))
    return b"".join(parts)


def decode_header(buf: bytes) -> tuple[int, int, int, int, int, int]:
    """A batch's header: ``(flags, count, seq, dropped_frames, dropped_batches, base_us)``;
    raises :class:`DownlinkError` if it is short or of another version."""
    if len(buf) < HEADER_BYTES:
        raise DownlinkError(f"batch of {len(buf)} bytes is shorter than its "
                            f"{HEADER_BYTES}-byte header")
    version, flags, count, seq, dropped_f, dropped_b, base_us = _HEADER.unpack_from(buf, 0)
    if version != VERSION:
        raise DownlinkError(f"batch version {version} is not supported (expected {VERSION})")
    return flags, count, seq, dropped_f, dropped_b, base_us


def decode_batch(payload: bytes | bytearray | memoryview) -> DecodedBatch:
    """Decode one batch. A bad header raises :class:`DownlinkError`; damage after it does not.

    Frames before the damage are kept; ``error`` says where decoding stopped (byte offset).
    Trailing bytes after the last frame count as damage too.
    """
    buf = bytes(payload)
    flags, count, seq, dropped_f, dropped_b, base_us = decode_header(buf)
    frames: list[Frame] = []
    offset = HEADER_BYTES
    error: str | None = None
    for k in range(count):
        if offset + FRAME_OVERHEAD_BYTES > len(buf):
            error = f"frame {k} of {count}: truncated at byte {offset}"
            break
        dt_us, can_id, dlc_flags = _FRAME.unpack_from(buf, offset)
        n = dlc_flags & 0x7F
        is_fd = bool(dlc_flags & _FD)
        if n > MAX_DATA_BYTES or (n > 8 and not is_fd):
            error = f"frame {k} of {count}: bad length {n} at byte {offset + 8}"
            break
        start = offset + FRAME_OVERHEAD_BYTES
        if start + n > len(buf):
            error = f"frame {k} of {count}: data truncated at byte {start}"
            break
        extended = bool(can_id & _EXTENDED)
        ident = can_id & _ID_MASK
        if not extended and ident > 0x7FF:
            error = f"frame {k} of {count}: standard id {ident:#x} out of range at byte {offset}"
            break
        frames.append(Frame(base_us + dt_us, ident, buf[start:start + n], extended,
                            bool(can_id & _REMOTE), bool(can_id & _ERROR), is_fd))
        offset = start + n
    if error is None and offset != len(buf):
        error = f"{len(buf) - offset} trailing bytes at byte {offset}"
    batch = Batch(seq, tuple(frames), dropped_f, dropped_b, bool(flags & FLAG_GAP))
    return DecodedBatch(batch, count, error)


@dataclass
class Batcher:
    """Groups frames into batches: a batch closes when it holds ``max_frames`` frames or when
    a frame arrives ``period_s`` (sender time) or more after the batch's first frame, or when
    :meth:`flush_due` is called with a clock that far past it (a quiet bus still flushes).

    Pure: the caller passes every time. The returned lists hold frames in arrival order;
    :class:`Uplink` numbers and encodes them.
    """

    period_s: float = DEFAULT_PERIOD_S
    max_frames: int = DEFAULT_MAX_FRAMES
    _frames: list[Frame] = field(default_factory=list)
    _opened_s: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.period_s) and self.period_s > 0):
            raise DownlinkError(f"batch period must be > 0 s, got {self.period_s!r}")
        if not 1 <= self.max_frames <= 0xFFFF:
            raise DownlinkError(f"batch size must be 1-65535 frames, got {self.max_frames!r}")

    def add(self, frame: Frame, now_s: float) -> list[list[Frame]]:
        """Add ``frame`` (received at ``now_s``); return the batches it closed (0, 1 or 2)."""
        out: list[list[Frame]] = []
        if self._frames and (frame.t_us - self._frames[0].t_us >= self.period_s * 1e6
                             or frame.t_us < self._frames[0].t_us):
            out.append(self._take())
        if not self._frames:
            self._opened_s = now_s
        self._frames.append(frame)
        if len(self._frames) >= self.max_frames:
            out.append(self._take())
        return out

    def flush_due(self, now_s: float) -> list[Frame] | None:
        """The open batch if it has waited ``period_s`` since its first frame arrived."""
        if self._frames and now_s - self._opened_s >= self.period_s:
            return self._take()
        return None

    def flush(self) -> list[Frame] | None:
        """The open batch now, if any (at shutdown)."""
        return self._take() if self._frames else None

    def _take(self) -> list[Frame]:
        frames, self._frames = self._frames, []
        return frames


@dataclass
class Uplink:
    """Numbers batches and keeps the cumulative drop counters (pure).

    :meth:`seal` turns a frame list into a :class:`Batch` with the next sequence number and
    the current drop totals; :meth:`dropped` records that a sealed batch was thrown away by
    the rover side; :meth:`restamp`, called when a batch is actually sent, gives it the
    totals of that moment and the GAP flag if anything was dropped since the last one sent.
    """

    seq: int = 0
    dropped_frames: int = 0
    dropped_batches: int = 0
    _gap: bool = False

    def seal(self, frames: Sequence[Frame]) -> Batch:
        """The next batch of ``frames``, with the drop totals as they are now (no GAP flag:
        that is set by :meth:`restamp` when a batch is sent after a drop)."""
        batch = Batch(self.seq % _U32, tuple(frames), self.dropped_frames % _U32,
                      self.dropped_batches % _U32, False)
        self.seq += 1
        return batch

    def dropped(self, batch: Batch) -> None:
        self.dropped_frames += len(batch.frames)
        self.dropped_batches += 1
        self._gap = True

    def restamp(self, batch: Batch) -> Batch:
        """``batch`` with the drop totals and GAP flag as they are now (just before sending)."""
        gap = self._gap or batch.gap
        self._gap = False
        return Batch(batch.seq, batch.frames, self.dropped_frames % _U32,
                     self.dropped_batches % _U32, gap)


@dataclass
class DownlinkReceiver:
    """Ground-side accounting for one rover's batches (pure).

    Counts batches, frames, damaged batches, frames the rover dropped (from its cumulative
    counters) and batches lost on the way (sequence gaps the rover did not account for).
    """

    batches: int = 0
    frames: int = 0
    damaged: int = 0
    uplink_dropped_frames: int = 0
    uplink_dropped_batches: int = 0
    lost_batches: int = 0
    last_error: str | None = None
    _last_seq: int | None = None
    _last_dropped_b: int = 0

    def on_batch(self, decoded: DecodedBatch) -> None:
        batch = decoded.batch
        self.on_header(batch.seq, len(batch.frames), batch.dropped_frames,
                       batch.dropped_batches, decoded.error)

    def on_header(self, seq: int, frames: int, dropped_frames: int, dropped_batches: int,
                  error: str | None = None) -> None:
        """:meth:`on_batch` from the header's fields and the frames decoded."""
        self.batches += 1
        self.frames += frames
        if error is not None:
            self.damaged += 1
            self.last_error = error
        self.uplink_dropped_frames = dropped_frames
        self.uplink_dropped_batches = dropped_batches
        if self._last_seq is not None:
            step = (seq - self._last_seq) % _U32
            if 0 < step < _U32 // 2:
                dropped_between = (dropped_batches - self._last_dropped_b) % _U32
                self.lost_batches += max(0, step - 1 - dropped_between)
        self._last_seq = seq
        self._last_dropped_b = dropped_batches
