"""Receiver-side end-to-end check of rover-hil frames (sans-I/O).

:class:`FrameChecker` takes every received frame (identifier, data bytes and the CAN flags) and
returns a :class:`CheckResult` whose :class:`Verdict` says whether the frame may be used. The
checks run in this order, and the first failure is the verdict:

1. ``UNKNOWN_ID``: the identifier is not an integer, is an extended (29-bit) identifier, or is
   not one of :data:`protocols.telemetry.FRAME_IDS`.
2. ``BAD_FORMAT``: a remote, error or CAN FD frame on one of our identifiers, or data that is
   not bytes-like (``str``, ``int``, a list, ...).
3. ``WRONG_LENGTH``: no data (``None``) or a length other than 8.
4. ``BAD_CRC``: byte 7 is not the CRC-8/SAE-J1850 of the identifier and bytes 0-6. Every
   single-bit error and every burst of up to 8 bits is caught.
5. ``BAD_FORMAT``: a valid CRC but non-zero reserved bits 52-55 (a sender of another version),
   or, in a MotorThermal frame, non-zero reserved bytes 2-5.
6. the alive counter, per identifier, against the last *accepted* counter of that identifier,
   with ``delta = (counter - last) mod 16``:

   ==============  ====================  ==================================================
   delta           verdict               meaning
   ==============  ====================  ==================================================
   (no last)       ``INITIAL``           first frame of a stream; accepted
   1               ``OK``                the next frame; accepted
   2 .. max_delta  ``OK_SOME_LOST``      accepted, ``lost = delta - 1`` frames missing
   0               ``REPEATED``          the same counter again; rejected
   > max_delta     ``WRONG_SEQUENCE``    "backwards": a late or reordered frame; rejected
   ==============  ====================  ==================================================

   ``max_delta`` defaults to 8: deltas 9-15 are read as 7-1 frames back, not 8-14 lost.

A rejected frame never moves the last accepted counter, so after ``5, 7, 6, 8`` the ``6`` is
WRONG_SEQUENCE and the ``8`` is OK.

Resynchronisation. After an outage of more than ``max_delta`` frames, or when the emulator
restarts and its counters start again at 0, the counter may land "backwards" and every frame
would be WRONG_SEQUENCE forever. So the checker also keeps, per identifier, resynchronisation
evidence: the counter of the latest rejected REPEATED or WRONG_SEQUENCE frame and how many such
frames in a row have each followed the previous one by exactly +1. Only frames that passed
checks 1-5 count, so a corrupted frame can never contribute. When that run reaches
``resync_frames`` (default 3), the stream has evidently restarted: the frame is accepted as
``INITIAL`` and becomes the new reference. Any accepted frame discards the evidence. So after
a restart or an outage of any length, at most ``resync_frames - 1`` frames are rejected before
one is accepted again. The price: a reordering that delivers ``resync_frames`` late frames in
a row, in order, is taken for a restart (frames of one identifier are not reordered on a
single CAN bus; over loopback UDP multicast none was seen in 20,000 unthrottled frames).
:meth:`FrameChecker.reset` forgets a stream at once (e.g. when the caller sees a long gap in
receive timestamps). ``INITIAL`` says: the loss since the previous frame is unknown.

So "a rejected frame never changes the receiver state" holds for what decides acceptance next
(the last accepted counter); the resynchronisation evidence is the one, deliberate, exception,
and frames rejected by checks 1-5 change nothing but the verdict counts.

Limits of a 4-bit counter: a loss of ``n`` frames with ``n >= 16`` is seen modulo 16 (16 lost
frames look like none were lost, 17 like one). Catching that needs receive timestamps, which
this module deliberately does not use: :class:`protocols.stream.StreamMonitor` judges each
stream over time (losses counted by time, counters that run ahead of the clock, two sources on
one identifier, a wrong period) on top of these per-frame verdicts.

No input raises out of :meth:`FrameChecker.check`: any identifier, any data (``None``, any
length, any type) and any flag values give a verdict.
"""

from __future__ import annotations

import operator
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from enum import Enum
from types import MappingProxyType
from typing import Final, NamedTuple

from protocols.crc import frame_crc
from protocols.telemetry import (
    COUNTER_MODULUS,
    FRAME_IDS,
    FRAME_LENGTH,
    MOTOR_THERMAL_IDS,
    RESERVED_MASK_BYTE6,
    Sample,
    Wheel,
    checked_frame_decoder,
    frozen_slot_setters,
    motor_telemetry_id,
)


class Verdict(Enum):
    """Classification of one received frame. Only OK, OK_SOME_LOST and INITIAL are accepted."""

    OK = "ok"
    OK_SOME_LOST = "ok_some_lost"
    INITIAL = "initial"
    REPEATED = "repeated"
    WRONG_SEQUENCE = "wrong_sequence"
    #: Alias of WRONG_SEQUENCE.
    OUT_OF_ORDER = "wrong_sequence"
    BAD_CRC = "bad_crc"
    WRONG_LENGTH = "wrong_length"
    BAD_FORMAT = "bad_format"
    UNKNOWN_ID = "unknown_id"

    @property
    def accepted(self) -> bool:
        """True if the frame's sample may be used."""
        return self is _OK or self is _OK_SOME_LOST or self is _INITIAL


_ACCEPTED: Final = frozenset({Verdict.OK, Verdict.OK_SOME_LOST, Verdict.INITIAL})
# The members as module names, for the hot path: ``Verdict.OK`` is a lookup through the enum's
# metaclass each time, and set membership calls the members' ``__hash__``, Python code; identity
# tests against these names are several times cheaper.
_OK: Final = Verdict.OK
_OK_SOME_LOST: Final = Verdict.OK_SOME_LOST
_INITIAL: Final = Verdict.INITIAL
_BAD_CRC: Final = Verdict.BAD_CRC
_WRONG_LENGTH: Final = Verdict.WRONG_LENGTH
_BAD_FORMAT: Final = Verdict.BAD_FORMAT
_UNKNOWN_ID: Final = Verdict.UNKNOWN_ID


@dataclass(frozen=True, slots=True)
class CheckResult:
    """Outcome of :meth:`FrameChecker.check`.

    ``verdict``; ``arbitration_id`` as received (``None`` if it was not an integer);
    ``wheel`` 1-4 for a MotorTelemetry or MotorThermal identifier, else ``None``; ``sample``
    the decoded value for accepted frames only (``None`` for every rejected frame); ``lost``
    the number of frames missing before this one (non-zero only with OK_SOME_LOST).
    """

    verdict: Verdict
    arbitration_id: int | None
    wheel: Wheel | None
    sample: Sample | None
    lost: int = 0

    @property
    def accepted(self) -> bool:
        """True if ``sample`` may be used."""
        verdict = self.verdict
        return verdict is _OK or verdict is _OK_SOME_LOST or verdict is _INITIAL


_SET_RESULT: Final = frozen_slot_setters(CheckResult)


def _accepted_result(verdict: Verdict, arbitration_id: int, wheel: Wheel | None,
                     sample: Sample, lost: int) -> CheckResult:
    """``CheckResult(verdict, arbitration_id, wheel, sample, lost)`` for the hot path (every
    accepted frame), built by its slot setters in half the time (see frozen_slot_setters)."""
    set_verdict, set_arbitration_id, set_wheel, set_sample, set_lost = _SET_RESULT
    result = object.__new__(CheckResult)
    set_verdict(result, verdict)
    set_arbitration_id(result, arbitration_id)
    set_wheel(result, wheel)
    set_sample(result, sample)
    set_lost(result, lost)
    return result


@dataclass(frozen=True, slots=True)
class CheckerConfig:
    """Counter tolerance of a :class:`FrameChecker`.

    ``max_delta`` (1-15): largest forward counter step accepted, so at most ``max_delta - 1``
    lost frames are reported as OK_SOME_LOST; ``resync_frames`` (>= 1): consecutive
    consistent WRONG_SEQUENCE frames that resynchronise a stream.
    """

    max_delta: int = 8
    resync_frames: int = 3

    def __post_init__(self) -> None:
        if not 1 <= self.max_delta < COUNTER_MODULUS:
            raise ValueError(f"max_delta {self.max_delta} outside 1-15")
        if self.resync_frames < 1:
            raise ValueError(f"resync_frames {self.resync_frames} < 1")


@dataclass(frozen=True, slots=True)
class StreamState:
    """Snapshot of one identifier's sequence state.

    ``last_counter`` last accepted counter (``None`` before the first frame or after a reset);
    ``resync_counter`` / ``resync_run`` the pending resynchronisation evidence.
    """

    last_counter: int | None
    resync_counter: int | None
    resync_run: int


class _Stream:
    """Mutable per-identifier state, private to the checker, and what the identifier fixes:
    its wheel, whether it is a MotorThermal frame, and its decoder."""

    __slots__ = ("last", "candidate", "run", "counts", "lost", "wheel", "thermal", "decode")

    def __init__(self, arbitration_id: int) -> None:
        self.last: int | None = None
        self.candidate: int | None = None
        self.run = 0
        #: verdict counts, indexed by the verdict's position in ``_VERDICTS``
        self.counts: list[int] = [0] * len(_VERDICTS)
        self.lost = 0
        self.wheel: Wheel | None = _WHEELS.get(arbitration_id) or _THERMAL_WHEELS.get(
            arbitration_id)
        self.thermal = arbitration_id in _THERMAL_WHEELS
        self.decode: Callable[[bytes], Sample] = checked_frame_decoder(arbitration_id)

    def forget(self) -> None:
        self.last = None
        self.candidate = None
        self.run = 0


_VERDICTS: Final = tuple(Verdict)
#: Position of each verdict in ``_VERDICTS``: the per-identifier counts are lists indexed by it
#: (a dict keyed by the members would hash them, in Python, twice per frame).
_POSITION: Final[dict[Verdict, int]] = {v: i for i, v in enumerate(_VERDICTS)}
_WHEELS: Final[dict[int, Wheel]] = {motor_telemetry_id(w): w for w in Wheel}
_THERMAL_WHEELS: Final[dict[int, Wheel]] = dict(zip(MOTOR_THERMAL_IDS, Wheel, strict=True))


class _Step(NamedTuple):
    """One row of the counter's transition table: the verdict of a counter delta, with what
    the hot path needs of it precomputed."""

    verdict: Verdict
    position: int  # of the verdict in _VERDICTS
    lost: int
    accepted: bool


def _step(verdict: Verdict, lost: int = 0) -> _Step:
    return _Step(verdict, _POSITION[verdict], lost, verdict.accepted)


def _delta_table(max_delta: int) -> tuple[_Step, ...]:
    """(verdict, its position, lost, accepted) for each counter delta 0..15: the transition
    table of the counter."""
    table = []
    for delta in range(COUNTER_MODULUS):
        if delta == 0:
            table.append(_step(Verdict.REPEATED))
        elif delta == 1:
            table.append(_step(Verdict.OK))
        elif delta <= max_delta:
            table.append(_step(Verdict.OK_SOME_LOST, delta - 1))
        else:
            table.append(_step(Verdict.WRONG_SEQUENCE))
    return tuple(table)


#: The first frame of a stream (or the first after a reset or a resynchronisation).
_INITIAL_STEP: Final = _step(Verdict.INITIAL)
_UNKNOWN_POSITION: Final = _POSITION[Verdict.UNKNOWN_ID]


def _as_bytes(data: object) -> bytes | None:
    """``data`` as bytes if it is bytes-like, else None (never raises)."""
    if isinstance(data, bytes):
        return data
    if isinstance(data, bytearray):
        return bytes(data)
    if isinstance(data, str | int) or data is None:
        return None
    try:
        with memoryview(data) as view:  # type: ignore[arg-type]
            return view.tobytes()
    except Exception:
        return None


def _flag(value: object) -> bool:
    """Truth of a CAN flag; an object without a truth value counts as set."""
    try:
        return bool(value)
    except Exception:
        return True


class FrameChecker:
    """Classifies received frames; one per receiver. See the module docstring.

    Keeps, per identifier of the contract, the sequence state and the count of every verdict;
    frames of unknown identifiers are counted together.
    """

    def __init__(self, config: CheckerConfig | None = None) -> None:
        self.config = config if config is not None else CheckerConfig()
        self._table = _delta_table(self.config.max_delta)
        self._streams: dict[int, _Stream] = {i: _Stream(i) for i in FRAME_IDS}
        #: counts of frames of no identifier of the contract, indexed like ``_Stream.counts``
        self._unknown: list[int] = [0] * len(_VERDICTS)

    # ------------------------------------------------------------------ checking

    def check(
        self,
        arbitration_id: object,
        data: object,
        *,
        is_extended_id: object = False,
        is_remote_frame: object = False,
        is_error_frame: object = False,
        is_fd: object = False,
    ) -> CheckResult:
        """Classify one frame and update the state; never raises.

        ``arbitration_id`` int; ``data`` bytes-like (8 bytes for a valid frame); the flags as in
        ``can.Message``.
        """
        try:
            return self._check(
                arbitration_id, data, is_extended_id, is_remote_frame, is_error_frame, is_fd
            )
        except Exception:  # pragma: no cover - a last guard; every path above is total
            self._unknown[_POSITION[Verdict.BAD_FORMAT]] += 1
            return CheckResult(Verdict.BAD_FORMAT, None, None, None)

    def check_message(self, message: object) -> CheckResult:
        """Classify a ``can.Message`` (or anything with its attribute names); never raises."""
        try:
            return self.check(
                getattr(message, "arbitration_id", None),
                getattr(message, "data", None),
                is_extended_id=getattr(message, "is_extended_id", False),
                is_remote_frame=getattr(message, "is_remote_frame", False),
                is_error_frame=getattr(message, "is_error_frame", False),
                is_fd=getattr(message, "is_fd", False),
            )
        except Exception:  # a property that raises
            self._unknown[_POSITION[Verdict.BAD_FORMAT]] += 1
            return CheckResult(Verdict.BAD_FORMAT, None, None, None)

    def _check(
        self,
        arbitration_id: object,
        data: object,
        is_extended_id: object,
        is_remote_frame: object,
        is_error_frame: object,
        is_fd: object,
    ) -> CheckResult:
        # 1. identifier
        ident: int | None
        if type(arbitration_id) is int:  # the usual case, without operator.index's try
            ident = arbitration_id
        else:
            try:
                ident = operator.index(arbitration_id)  # type: ignore[arg-type]
            except Exception:
                ident = None
        stream = self._streams.get(ident) if ident is not None else None
        # (``is not False`` first: a flag is almost always the bool False, and _flag is a call.)
        if stream is None or (is_extended_id is not False and _flag(is_extended_id)):
            self._unknown[_UNKNOWN_POSITION] += 1
            return CheckResult(_UNKNOWN_ID, ident, None, None)
        assert ident is not None
        wheel = stream.wheel

        # 2.-5. shape, CRC, reserved bits; a rejection here touches only the counts.
        if type(data) is bytes:
            frame: bytes | None = data
        elif type(data) is bytearray:  # python-can's Message.data
            frame = bytes(data)
        else:
            frame = _as_bytes(data)
        rejected = _shape_verdict(ident, data, frame, is_remote_frame, is_error_frame, is_fd,
                                  stream.thermal)
        if rejected is not None or frame is None:
            rejected = rejected if rejected is not None else _BAD_FORMAT
            stream.counts[_POSITION[rejected]] += 1
            return CheckResult(rejected, ident, wheel, None)

        # 6. alive counter
        counter = frame[6] & 0x0F
        step: _Step
        if stream.last is None:
            step = _INITIAL_STEP
        else:
            step = self._table[(counter - stream.last) % COUNTER_MODULUS]
            if not step.accepted:  # REPEATED or WRONG_SEQUENCE: resynchronisation evidence
                follows = stream.candidate is not None and (
                    (counter - stream.candidate) % COUNTER_MODULUS == 1
                )
                if follows:
                    stream.run += 1
                else:
                    stream.run = 1
                stream.candidate = counter
                if stream.run >= self.config.resync_frames:
                    step = _INITIAL_STEP
        verdict, position, lost, accepted = step
        stream.counts[position] += 1
        if not accepted:
            return CheckResult(verdict, ident, wheel, None)

        stream.last = counter
        stream.candidate = None
        stream.run = 0
        stream.lost += lost
        return _accepted_result(verdict, ident, wheel, stream.decode(frame), lost)

    # ------------------------------------------------------------------ state

    def reset(self, wheel: int | None = None, *, arbitration_id: int | None = None) -> None:
        """Forget the sequence state of one wheel, one identifier, or (no argument) all.

        The next frame of a forgotten stream is INITIAL. Verdict counts are kept.
        """
        if wheel is not None:
            self._streams[motor_telemetry_id(wheel)].forget()
        elif arbitration_id is not None:
            stream = self._streams.get(arbitration_id)
            if stream is None:
                raise KeyError(f"0x{arbitration_id:X} is not a rover-hil frame")
            stream.forget()
        else:
            for stream in self._streams.values():
                stream.forget()

    def state(self, arbitration_id: int) -> StreamState:
        """Sequence state of one identifier of the contract."""
        stream = self._streams[arbitration_id]
        return StreamState(stream.last, stream.candidate, stream.run)

    def counts(self, arbitration_id: int | None = None) -> Mapping[Verdict, int]:
        """Verdict counts of one identifier of the contract, or (``None``) of every frame."""
        if arbitration_id is not None:
            counts = self._streams[arbitration_id].counts
            return MappingProxyType(dict(zip(_VERDICTS, counts, strict=True)))
        total = dict(zip(_VERDICTS, self._unknown, strict=True))
        for stream in self._streams.values():
            for verdict, n in zip(_VERDICTS, stream.counts, strict=True):
                total[verdict] += n
        return MappingProxyType(total)

    def wheel_counts(self, wheel: int) -> Mapping[Verdict, int]:
        """Verdict counts of wheel ``wheel``'s MotorTelemetry (1-4)."""
        return self.counts(motor_telemetry_id(wheel))

    def unknown_counts(self) -> Mapping[Verdict, int]:
        """Counts of frames that matched no identifier of the contract (UNKNOWN_ID, guards)."""
        return MappingProxyType(dict(zip(_VERDICTS, self._unknown, strict=True)))

    def lost_frames(self, arbitration_id: int) -> int:
        """Frames of one identifier reported lost so far (sum of OK_SOME_LOST ``lost``)."""
        return self._streams[arbitration_id].lost


def _shape_verdict(
    ident: int,
    data: object,
    frame: bytes | None,
    is_remote_frame: object,
    is_error_frame: object,
    is_fd: object,
    thermal: bool,
) -> Verdict | None:
    """Checks 2-5 of the module docstring (``thermal``: a MotorThermal identifier); ``None`` if
    the frame passes them all."""
    # (A flag is almost always the bool False: ``is False`` spares the three _flag calls.)
    if not (is_remote_frame is False and is_error_frame is False and is_fd is False) and (
            _flag(is_remote_frame) or _flag(is_error_frame) or _flag(is_fd)):
        return _BAD_FORMAT
    if frame is None:
        return _WRONG_LENGTH if data is None else _BAD_FORMAT
    if len(frame) != FRAME_LENGTH:
        return _WRONG_LENGTH
    if frame[7] != frame_crc(ident, frame):
        return _BAD_CRC
    if frame[6] & RESERVED_MASK_BYTE6:
        return _BAD_FORMAT
    if thermal and any(frame[2:6]):
        return _BAD_FORMAT
    return None
