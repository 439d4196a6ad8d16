"""The hot path's shortcuts give what the plain code gives: decoders, constructors, CRC."""

from __future__ import annotations

import dataclasses
import pickle
from dataclasses import dataclass

import pytest
from hypothesis import given
from hypothesis import strategies as st

from protocols.checker import _ACCEPTED, CheckResult, FrameChecker, Verdict
from protocols.crc import crc8_sae_j1850_bitwise, data_id_bytes, frame_crc
from protocols.errors import FrameError
from protocols.stream import IntegrityReason, StreamVerdict
from protocols.telemetry import (
    FRAME_IDS,
    MOTOR_THERMAL_IDS,
    MotorSample,
    ThermalSample,
    Wheel,
    checked_frame_decoder,
    decode_frame,
    encode_motor_telemetry,
    frozen_slot_setters,
)


def _checked(arbitration_id: int, payload: bytes) -> bytes:
    """``payload`` made a frame that passes every check: reserved bits clear, CRC in byte 7."""
    frame = bytearray(payload)
    frame[6] &= 0x0F
    if arbitration_id in MOTOR_THERMAL_IDS:
        frame[2:6] = bytes(4)
    frame[7] = frame_crc(arbitration_id, frame)
    return bytes(frame)


@given(st.sampled_from(FRAME_IDS), st.binary(min_size=8, max_size=8))
def test_checked_frame_decoder_equals_decode_frame(arbitration_id: int, payload: bytes) -> None:
    frame = _checked(arbitration_id, payload)
    fast = checked_frame_decoder(arbitration_id)(frame)
    reference = decode_frame(arbitration_id, frame)
    assert fast == reference
    assert type(fast) is type(reference)
    assert repr(fast) == repr(reference)  # bit for bit: repr shows every float exactly


def test_checked_frame_decoder_refuses_other_identifiers() -> None:
    for arbitration_id in (0x200, 0x205, 0x212, 0x225, 0x123):
        with pytest.raises(FrameError):
            checked_frame_decoder(arbitration_id)


def _built(cls: type, values: tuple[object, ...]) -> object:
    obj = object.__new__(cls)
    for setter, value in zip(frozen_slot_setters(cls), values, strict=True):
        setter(obj, value)
    return obj


@pytest.mark.parametrize("cls,values", [
    (MotorSample, (Wheel(2), 1.25, -3.5, 7.0, 9)),
    (ThermalSample, (Wheel(4), 81.5, 3)),
    (CheckResult, (Verdict.OK_SOME_LOST, 0x203, Wheel(3), None, 2)),
    (StreamVerdict, (1, True, False, True, IntegrityReason.REPEATED, "counter 3 repeated",
                     False, MotorSample(Wheel(1), 0.5, 1.0, 2.0, 3), 12.5)),
])
def test_frozen_slot_setters_build_the_constructors_object(cls: type,
                                                           values: tuple[object, ...]) -> None:
    built, constructed = _built(cls, values), cls(*values)
    assert type(built) is cls
    assert built == constructed and hash(built) == hash(constructed)
    assert repr(built) == repr(constructed)
    assert dataclasses.astuple(built) == dataclasses.astuple(constructed)  # type: ignore[call-overload]
    assert pickle.loads(pickle.dumps(built)) == constructed
    with pytest.raises(dataclasses.FrozenInstanceError):
        built.__setattr__(dataclasses.fields(cls)[0].name, values[0])


def test_frozen_slot_setters_refuse_other_classes() -> None:
    @dataclass(slots=True)
    class Mutable:
        x: int

    @dataclass(frozen=True)
    class NoSlots:
        x: int

    @dataclass(frozen=True, slots=True)
    class PostInit:
        x: int

        def __post_init__(self) -> None:
            pass

    class Plain:
        __slots__ = ("x",)

    for cls in (Mutable, NoSlots, PostInit, Plain):
        with pytest.raises(TypeError):
            frozen_slot_setters(cls)


@given(st.integers(min_value=0, max_value=0x7FF), st.binary(min_size=0, max_size=16))
def test_frame_crc_is_the_same_for_every_kind_of_data(arbitration_id: int, data: bytes) -> None:
    expected = crc8_sae_j1850_bitwise(data_id_bytes(arbitration_id) + data[:7])
    assert frame_crc(arbitration_id, data) == expected
    assert frame_crc(arbitration_id, bytearray(data)) == expected
    assert frame_crc(arbitration_id, memoryview(data)) == expected


def test_accepted_is_membership_of_the_accepted_verdicts() -> None:
    for verdict in Verdict:
        assert verdict.accepted is (verdict in _ACCEPTED)
        assert CheckResult(verdict, 0x201, Wheel(1), None).accepted is (verdict in _ACCEPTED)


def test_counts_are_keyed_by_every_verdict_in_definition_order() -> None:
    checker = FrameChecker()
    frames = [encode_motor_telemetry(1, 0.5, 10.0, 6.0, c) for c in (0, 1, 3, 3, 2)]
    for frame in frames:
        checker.check(0x201, frame)
    checker.check(0x201, frames[0][:7])
    checker.check(0x123, frames[0])
    counts = checker.counts(0x201)
    assert list(counts) == list(Verdict)
    assert dict(counts) == {**dict.fromkeys(Verdict, 0), Verdict.INITIAL: 1, Verdict.OK: 1,
                            Verdict.OK_SOME_LOST: 1, Verdict.REPEATED: 1,
                            Verdict.WRONG_SEQUENCE: 1, Verdict.WRONG_LENGTH: 1}
    assert checker.unknown_counts()[Verdict.UNKNOWN_ID] == 1
    assert list(checker.unknown_counts()) == list(Verdict)
    assert checker.counts()[Verdict.UNKNOWN_ID] == 1 and checker.counts()[Verdict.OK] == 1
    assert checker.wheel_counts(1) == counts
