"""The fleet ground station's sans-I/O core: downlink batches of many rovers in, alerts out.

:class:`FleetCore` keeps one :class:`FleetRover` per rover it watches, created the first time
the rover's batch arrives; each has its own :class:`~ground_station.pipeline.MonitorPipeline`,
so rovers never share detector state. Frames are fed with the **sender's** timestamps carried
in the batch (:mod:`protocols.downlink`).

Silence: a rover that stops publishing is never dropped. While it is silent, :meth:`tick`
advances its loss watch on the rover's own clock, extrapolated from its last frame by the
ground's receive clock (``last frame t + (now - last receive)``), so ``telemetry_lost`` is
raised after the FDI's ``lost_after_s`` even when the rover's clock and the ground's differ.

Partition: several ground stations can share a fleet. Each is a *member* (its name); the
owner of a rover is the member with the highest rendezvous score
``blake2b(member / rover)`` among the live members (:func:`owner_of`). A member processes only
the rovers it owns. When the member set changes, rovers that move to this member get a fresh
pipeline (they re-learn the motors: 2 s of telemetry before shorts can be reported) and the
ones that move away are handed off. Rendezvous hashing moves only the rovers of the member
that joined or left.

MAVLink system ids (:func:`assign_sysid`): a rover id ending in a number 1-250 (``rover3``)
gets that number, so every ground station and every restart give it the same id; other ids,
or a number already taken, get the lowest free id from ``base`` up. MAVLink has 250 of them:
further rovers are watched all the same (zenoh alerts and health), without a MAVLink vehicle
(``sysid`` None, counted in ``FleetCounts.without_sysid``).
"""

from __future__ import annotations

import hashlib
import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from enum import Enum

import numpy as np
import numpy.typing as npt

from ground_station.fastlog import FrameBatch
from ground_station.fdi import FdiConfig, RoverSnapshot
from ground_station.lazy_jit import njit_at_first_use
from ground_station.pipeline import MonitorPipeline
from protocols.alerts import AlertRecord, AlertState
from protocols.downlink import (
    FRAME_OVERHEAD_BYTES,
    HEADER_BYTES,
    DecodedBatch,
    DownlinkError,
    DownlinkReceiver,
    decode_batch,
    decode_header,
)

#: tick the loss watch of a rover silent for longer than this (receive clock, s)
SILENCE_TICK_S = 0.05
#: MAVLink system ids given to rovers (255 and up are ground stations by convention)
SYSID_RANGE = range(1, 251)

_TRAILING_NUMBER = re.compile(r"(\d+)$")

#: bytes of one classical 8-byte data frame in a downlink batch (protocols.downlink's layout:
#: u32 dt_us, u32 can_id, u8 dlc_flags, 8 data bytes)
PLAIN_FRAME_BYTES = FRAME_OVERHEAD_BYTES + 8
#: microseconds below this convert to a float exactly
MAX_EXACT_US = 2 ** 53
#: below this many seconds a whole microsecond's float is canonical_time_s of itself: its
#: nearest float is within half a spacing (at most 2**-21 s) of it, so it formats back to
#: those microseconds, and reads back as itself
_CANONICAL_BELOW_S = 2.0 ** 33


@dataclass(frozen=True)
class PlainBatch:
    """A whole downlink batch of classical 8-byte data frames with standard identifiers (what
    an uplink of rover-hil frames sends), its frames as arrays: see :func:`decode_plain`."""

    seq: int
    dropped_frames: int
    dropped_batches: int
    t_s: npt.NDArray[np.float64]
    arbitration_id: npt.NDArray[np.int64]
    data: npt.NDArray[np.uint8]


def _plain_header(payload: bytes) -> tuple[int, int, int, int, int] | None:
    """``(count, seq, dropped_frames, dropped_batches, base_us)`` of a batch whose size and
    header allow it to be plain, else None."""
    if len(payload) < HEADER_BYTES:
        return None
    try:
        _, count, seq, dropped_f, dropped_b, base_us = decode_header(payload)
    except DownlinkError:
        return None
    if not count or len(payload) != HEADER_BYTES + count * PLAIN_FRAME_BYTES:
        return None
    if base_us >= MAX_EXACT_US:
        return None
    return count, seq, dropped_f, dropped_b, base_us


def decode_plain(payload: bytes) -> PlainBatch | None:
    """``payload`` as a :class:`PlainBatch`, or ``None`` if any of it is not plain (then
    :func:`~protocols.downlink.decode_batch` decodes it, damage and all). The frames and their
    times are those ``decode_batch`` gives (``t_us / 1e6``, exact below 2**53 us)."""
    head = _plain_header(payload)
    if head is None:
        return None
    count, seq, dropped_f, dropped_b, base_us = head
    t_s = np.empty(count)
    ident = np.empty(count, dtype=np.int64)
    data = np.empty((count, 8), dtype=np.uint8)
    # (The layout's sizes passed, not read as globals: numba's disk cache would keep another
    # module's old values.)
    if not _plain_kernel(np.frombuffer(payload, dtype=np.uint8), HEADER_BYTES,
                         PLAIN_FRAME_BYTES, np.array([[count, base_us]]), t_s, ident, data):
        return None  # FD, flagged, extended, another length, or past 2**53 us
    return PlainBatch(seq, dropped_f, dropped_b, t_s, ident, data)


@dataclass(frozen=True)
class PlainGroup:
    """Consecutive plain batches of one rover, their frames as one set of arrays (what
    :func:`decode_plain` gives for each, concatenated): see :func:`decode_plains`."""

    #: per batch: ``(seq, frames, dropped_frames, dropped_batches)``
    headers: tuple[tuple[int, int, int, int], ...]
    t_s: npt.NDArray[np.float64]
    arbitration_id: npt.NDArray[np.int64]
    data: npt.NDArray[np.uint8]


def decode_plains(payloads: Sequence[bytes]) -> PlainGroup | None:
    """Every one of ``payloads`` decoded as by :func:`decode_plain`, in one compiled call, or
    None if any of them is not plain (then each goes its own way). A monitor that has fallen
    behind finds several batches of a rover waiting: one call instead of one per batch (the
    call and its arrays cost more than a batch's frames)."""
    heads = []
    total = 0
    for payload in payloads:
        head = _plain_header(payload)
        if head is None:
            return None
        heads.append(head)
        total += head[0]
    t_s = np.empty(total)
    ident = np.empty(total, dtype=np.int64)
    data = np.empty((total, 8), dtype=np.uint8)
    if not _plain_kernel(np.frombuffer(b"".join(payloads), dtype=np.uint8), HEADER_BYTES,
                         PLAIN_FRAME_BYTES, np.array([(h[0], h[4]) for h in heads]), t_s,
                         ident, data):
        return None
    return PlainGroup(tuple((seq, count, dropped_f, dropped_b)
                            for count, seq, dropped_f, dropped_b, _ in heads),
                      t_s, ident, data)


def _plain_kernel_py(buf, header_bytes, frame_bytes, heads, t_s, ident, data):  # type: ignore[no-untyped-def]
    """decode_plain's frames of the batches laid end to end in ``buf`` (``heads``: each one's
    frame count and base time in us) into one set of arrays (False at the first frame that is
    not plain)."""
    at_batch = 0
    row = 0
    for j in range(heads.shape[0]):
        count = heads[j, 0]
        base_us = heads[j, 1]
        for k in range(count):
            at = at_batch + header_bytes + k * frame_bytes
            dt_us = (np.int64(buf[at]) | (np.int64(buf[at + 1]) << 8)
                     | (np.int64(buf[at + 2]) << 16) | (np.int64(buf[at + 3]) << 24))
            can_id = (np.int64(buf[at + 4]) | (np.int64(buf[at + 5]) << 8)
                      | (np.int64(buf[at + 6]) << 16) | (np.int64(buf[at + 7]) << 24))
            if buf[at + 8] != 8 or can_id > 0x7FF:
                return False
            t_us = base_us + dt_us
            if t_us >= MAX_EXACT_US:
                return False
            t_s[row] = t_us / 1e6  # (as Frame.t_s: the exact float of t_us, divided once)
            ident[row] = can_id
            for b in range(8):
                data[row, b] = buf[at + 9 + b]
            row += 1
        at_batch += header_bytes + count * frame_bytes
    return True


#: (the fleet core imports no numba, nor the I/O it brings, until a batch is decoded)
_plain_kernel = njit_at_first_use(_plain_kernel_py)


def rendezvous_score(member: str, rover_id: str) -> int:
    """The rendezvous (highest random weight) score of ``member`` for ``rover_id``."""
    digest = hashlib.blake2b(f"{member}/{rover_id}".encode(), digest_size=8).digest()
    return int.from_bytes(digest, "big")


def owner_of(rover_id: str, members: Iterable[str]) -> str | None:
    """The member that owns ``rover_id`` (``None`` without members); ties by name."""
    best: tuple[int, str] | None = None
    for m in members:
        key = (rendezvous_score(m, rover_id), m)
        if best is None or key > best:
            best = key
    return None if best is None else best[1]


def assign_sysid(rover_id: str, taken: set[int], base: int = 1) -> int:
    """The MAVLink system id for ``rover_id`` (see the module docstring); raises if none free."""
    m = _TRAILING_NUMBER.search(rover_id)
    if m is not None:
        number = int(m.group(1))
        if number in SYSID_RANGE and number not in taken:
            return number
    for sysid in range(max(base, SYSID_RANGE.start), SYSID_RANGE.stop):
        if sysid not in taken:
            return sysid
    raise ValueError("no free MAVLink system id left (1-250)")


class RoverHealth(Enum):
    """A rover's state in the fleet summary, worst first."""

    SHORT_CONFIRMED = "short confirmed"
    SHORT_SUSPECTED = "short suspected"
    LOST = "lost"
    CORRUPT = "corrupt"
    OK = "ok"
    WAITING = "waiting"

    @property
    def rank(self) -> int:
        """0 for the worst state."""
        return list(RoverHealth).index(self)


_OPEN = (AlertState.SUSPECTED, AlertState.CONFIRMED)


def rover_health(snap: RoverSnapshot) -> RoverHealth:
    """The worst open alert of a rover snapshot."""
    wheels = snap.wheels
    if any(w.short_state is AlertState.CONFIRMED for w in wheels):
        return RoverHealth.SHORT_CONFIRMED
    if any(w.short_state is AlertState.SUSPECTED for w in wheels):
        return RoverHealth.SHORT_SUSPECTED
    if any(w.lost_state in _OPEN for w in wheels):
        return RoverHealth.LOST
    if snap.corrupt_state in _OPEN or any(w.corrupt_state in _OPEN for w in wheels):
        return RoverHealth.CORRUPT
    if any(w.frames for w in wheels):
        return RoverHealth.OK
    return RoverHealth.WAITING


@dataclass
class FleetRover:
    """One watched rover: its pipeline, downlink accounting and receive-clock bookkeeping."""

    rover_id: str
    #: its MAVLink system id, None once ids 1-250 are all taken (no MAVLink vehicle)
    sysid: int | None
    pipeline: MonitorPipeline
    receiver: DownlinkReceiver = field(default_factory=DownlinkReceiver)
    first_rx_s: float | None = None
    last_rx_s: float | None = None
    last_frame_t_s: float | None = None
    first_frame_t_s: float | None = None
    bad_batches: int = 0
    last_error: str | None = None

    def on_batch(self, decoded: DecodedBatch, now_s: float) -> list[AlertRecord]:
        """Feed one decoded batch received at ``now_s`` (receive clock, s)."""
        self.receiver.on_batch(decoded)
        if decoded.error is not None:
            self.last_error = f"batch {decoded.batch.seq}: {decoded.error}"
        frames = decoded.batch.frames
        t_s: list[float] = []
        for f in frames:
            t = f.t_s
            if self.last_frame_t_s is not None and t < self.last_frame_t_s:
                t = self.last_frame_t_s  # never backwards, as on the bus
            self.last_frame_t_s = t
            if self.first_frame_t_s is None:
                self.first_frame_t_s = t
            t_s.append(t)
        out: list[AlertRecord] = []
        if frames:
            batch = FrameBatch.from_frames(t_s, [f.arbitration_id for f in frames],
                                           [f.data for f in frames])
            for k, f in enumerate(frames):
                if f.is_extended_id or f.is_remote_frame or f.is_error_frame or f.is_fd:
                    batch.is_extended_id[k] = f.is_extended_id
                    batch.is_remote_frame[k] = f.is_remote_frame
                    batch.is_error_frame[k] = f.is_error_frame
                    batch.is_fd[k] = f.is_fd
            out = self.pipeline.on_batch(batch)
        if self.first_rx_s is None:
            self.first_rx_s = now_s
        if decoded.batch.frames:
            self.last_rx_s = now_s
        return out

    def on_plain(self, plain: PlainBatch, now_s: float) -> list[AlertRecord]:
        """:meth:`on_batch` of a batch :func:`decode_plain` read (the same records)."""
        return self.on_plains((plain,), now_s)

    def on_plains(self, plains: Sequence[PlainBatch], now_s: float) -> list[AlertRecord]:
        """:meth:`on_plain` of each of consecutive batches, in one pipeline call (the same
        records: the pipeline's alerts do not depend on where its batches end)."""
        for plain in plains:
            self.receiver.on_header(plain.seq, len(plain.t_s), plain.dropped_frames,
                                    plain.dropped_batches)
        if len(plains) == 1:
            t_in, ident, data = plains[0].t_s, plains[0].arbitration_id, plains[0].data
        else:
            t_in = np.concatenate([p.t_s for p in plains])
            ident = np.concatenate([p.arbitration_id for p in plains])
            data = np.concatenate([p.data for p in plains])
        return self._on_frames(t_in, ident, data, now_s)

    def on_plain_group(self, group: PlainGroup, now_s: float) -> list[AlertRecord]:
        """:meth:`on_plains` of the batches of ``group`` (the same records and state)."""
        for seq, count, dropped_f, dropped_b in group.headers:
            self.receiver.on_header(seq, count, dropped_f, dropped_b)
        return self._on_frames(group.t_s, group.arbitration_id, group.data, now_s)

    def _on_frames(self, t_in: npt.NDArray[np.float64], ident: npt.NDArray[np.int64],
                   data: npt.NDArray[np.uint8], now_s: float) -> list[AlertRecord]:
        t = np.maximum.accumulate(t_in)  # never backwards, as on the bus
        if self.last_frame_t_s is not None:
            t = np.maximum(t, self.last_frame_t_s)
        last = float(t[-1])
        if self.first_frame_t_s is None:
            self.first_frame_t_s = float(t[0])
        self.last_frame_t_s = last
        out = self.pipeline.on_batch(FrameBatch.from_arrays(t, ident, data),
                                     times_canonical=last < _CANONICAL_BELOW_S, plain=True)
        if self.first_rx_s is None:
            self.first_rx_s = now_s
        self.last_rx_s = now_s
        return out

    def silent_s(self, now_s: float) -> float:
        """Receive-clock seconds since the last frame arrived (0 before any)."""
        return 0.0 if self.last_rx_s is None else max(0.0, now_s - self.last_rx_s)

    def tick(self, now_s: float) -> list[AlertRecord]:
        """Advance the loss watch of a silent rover on its extrapolated clock."""
        if self.last_rx_s is None or self.last_frame_t_s is None:
            return []
        silent = now_s - self.last_rx_s
        if silent <= SILENCE_TICK_S:
            return []
        return self.pipeline.tick(self.last_frame_t_s + silent)

    @property
    def snapshot(self) -> RoverSnapshot:
        return self.pipeline.snapshot()


class EventKind(Enum):
    """What happened to a rover's place in this ground station."""

    NEW = "new"                # first batch of a rover this member owns
    TAKEN_OVER = "taken over"  # a rover that moved here from another member
    HANDED_OFF = "handed off"  # a rover that moved to another member


@dataclass(frozen=True)
class FleetEvent:
    kind: EventKind
    rover_id: str
    member: str | None = None  # the other member, where known


@dataclass
class FleetCounts:
    """Batches seen by this member: all, of rovers owned elsewhere, undecodable."""

    batches: int = 0
    not_mine: int = 0
    undecodable: int = 0
    last_error: str | None = None
    #: rovers watched without a MAVLink system id (more than 250)
    without_sysid: int = 0


class FleetCore:
    """Every rover this ground station watches (see the module docstring).

    ``member``: this ground station's name, or ``None`` to watch every rover alone.
    ``sysid_base``: the first MAVLink system id for rovers without a number.
    """

    def __init__(self, member: str | None = None, sysid_base: int = 1,
                 config: FdiConfig | None = None) -> None:
        self.member = member
        #: The FDI configuration (the nominal motor of ``--motor``) of every rover's pipeline.
        self.config = config
        self.sysid_base = sysid_base
        self.rovers: dict[str, FleetRover] = {}
        self.members: frozenset[str] = frozenset({member}) if member else frozenset()
        self.counts = FleetCounts()
        self._seen: set[str] = set()     # every rover id ever heard of
        self._handed: dict[str, str] = {}  # rover -> member it was handed to

    def owns(self, rover_id: str) -> bool:
        return self.member is None or owner_of(rover_id, self.members) == self.member

    def set_members(self, members: Iterable[str]) -> list[FleetEvent]:
        """Replace the live member set (this member is always in it); hand rovers off."""
        if self.member is None:
            return []
        self.members = frozenset(members) | {self.member}
        events = []
        for rover_id in list(self.rovers):
            if not self.owns(rover_id):
                del self.rovers[rover_id]
                new_owner = owner_of(rover_id, self.members)
                if new_owner is not None:
                    self._handed[rover_id] = new_owner
                events.append(FleetEvent(EventKind.HANDED_OFF, rover_id, new_owner))
        return events

    def on_payload(self, rover_id: str, payload: bytes, now_s: float
                   ) -> tuple[list[AlertRecord], list[FleetEvent]]:
        """One sample of ``rover/<rover_id>/can`` received at ``now_s``."""
        return self.on_payloads(rover_id, (payload,), now_s)

    def on_payloads(self, rover_id: str, payloads: Sequence[bytes], now_s: float
                    ) -> tuple[list[AlertRecord], list[FleetEvent]]:
        """Consecutive samples of ``rover/<rover_id>/can``, in the order they arrived, all
        received by ``now_s``: the records and events of :meth:`on_payload` of each in turn.

        Consecutive plain batches go to the pipeline as one (:meth:`FleetRover.on_plains`).
        Its alerts do not depend on where batches begin and end, and each call has a cost of
        its own whatever its size, so a monitor that has fallen behind, and finds several
        batches of a rover waiting, catches up at a lower cost per frame."""
        self.counts.batches += len(payloads)
        if not self.owns(rover_id):
            self.counts.not_mine += len(payloads)
            self._seen.add(rover_id)
            return [], []
        rover = self.rovers.get(rover_id)
        if rover is not None and len(payloads) > 1:
            group = decode_plains(payloads)
            if group is not None:
                return rover.on_plain_group(group, now_s), []
        records: list[AlertRecord] = []
        events: list[FleetEvent] = []
        plains: list[PlainBatch] = []
        for payload in payloads:
            plain = decode_plain(payload)
            decoded = None
            if plain is None:
                try:
                    decoded = decode_batch(payload)
                except DownlinkError as exc:
                    self.counts.undecodable += 1
                    self.counts.last_error = f"rover {rover_id}: {exc}"
                    if rover is not None:
                        rover.bad_batches += 1
                        rover.last_error = str(exc)
                    continue
            if rover is None:
                rover = self._add(rover_id)
                kind = EventKind.TAKEN_OVER if rover_id in self._seen else EventKind.NEW
                events.append(FleetEvent(kind, rover_id, None))
                self._handed.pop(rover_id, None)
                self._seen.add(rover_id)
            if decoded is None:
                assert plain is not None
                plains.append(plain)
                continue
            if plains:
                records += rover.on_plains(plains, now_s)
                plains = []
            records += rover.on_batch(decoded, now_s)
        if plains:
            assert rover is not None
            records += rover.on_plains(plains, now_s)
        return records, events

    def tick(self, now_s: float) -> list[AlertRecord]:
        """Loss watch of every silent rover (receive clock ``now_s``)."""
        out: list[AlertRecord] = []
        for rover in self.rovers.values():
            out += rover.tick(now_s)
        return out

    def _add(self, rover_id: str) -> FleetRover:
        taken = {r.sysid for r in self.rovers.values() if r.sysid is not None}
        try:
            sysid: int | None = assign_sysid(rover_id, taken, self.sysid_base)
        except ValueError:
            sysid = None  # watched all the same, without a MAVLink vehicle of its own
            self.counts.without_sysid += 1
        rover = FleetRover(rover_id, sysid,
                           MonitorPipeline(rover_id, self.config))
        self.rovers[rover_id] = rover
        return rover

    def worst_first(self) -> list[tuple[FleetRover, RoverHealth, RoverSnapshot]]:
        """Every watched rover with its health, worst first, then by id."""
        rows = []
        for rover in self.rovers.values():
            snap = rover.snapshot
            rows.append((rover, rover_health(snap), snap))
        rows.sort(key=lambda r: (r[1].rank, r[0].rover_id))
        return rows

    def summary(self) -> dict[RoverHealth, int]:
        """How many watched rovers are in each state."""
        counts = {h: 0 for h in RoverHealth}
        for _, health, _ in self.worst_first():
            counts[health] += 1
        return counts

    def frames(self) -> int:
        return sum(r.pipeline.frames for r in self.rovers.values())


def silence_horizon_s(rover: FleetRover, now_s: float) -> float:
    """Seconds a rover has been silent, ``inf`` if it never sent a frame."""
    return math.inf if rover.last_rx_s is None else now_s - rover.last_rx_s
