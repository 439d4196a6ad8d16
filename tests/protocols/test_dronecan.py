"""DroneCAN transfers as dronecan itself encodes them: reassembled, checked, mapped to wheels."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocols.dronecan import (
    EscQuantities,
    RoverDronecan,
    RoverFileError,
    TransferAssembler,
    encode,
    parse_rover_file,
    reading_from_status,
)

dronecan = pytest.importorskip("dronecan")
esc = dronecan.uavcan.equipment.esc


def _status(**kw: object) -> object:
    values: dict = dict(error_count=7, voltage=12.0, current=0.25, temperature=303.15,
                        rpm=150, power_rating_pct=50, esc_index=2)
    values.update(kw)
    return esc.Status(**values)


def _frames(payload: object, tid: int = 3, node: int = 42) -> list:
    frames = dronecan.transport.Transfer(payload=payload, source_node_id=node, transfer_id=tid,
                                         transfer_priority=16).to_frames()
    return [(f.message_id, bytes(f.bytes)) for f in frames]


def test_our_frames_are_dronecans_frames() -> None:
    status = _status()
    assert encode(dronecan, status, source_node_id=42, transfer_id=3) == _frames(status)
    assert len(_frames(status)) == 3  # esc.Status is a 3-frame transfer


def test_a_transfer_is_reassembled_from_dronecans_frames() -> None:
    asm = TransferAssembler(dronecan)
    got = [asm.feed(10.0 + k * 1e-4, cid, data) for k, (cid, data) in enumerate(_frames(_status()))]
    assert got[:2] == [None, None]
    r = got[2]
    assert r is not None and r.type_name == "uavcan.equipment.esc.Status"
    assert (r.source_node_id, r.transfer_id, r.t_s) == (42, 3, pytest.approx(10.0002))
    assert r.payload.esc_index == 2 and r.payload.rpm == 150
    assert asm.counts.transfers == 1 and asm.counts.bad == 0


def test_interleaved_transfers_of_two_escs() -> None:
    asm = TransferAssembler(dronecan)
    a, b = _frames(_status(esc_index=0), tid=1), _frames(_status(esc_index=1), tid=2)
    out = [asm.feed(1.0, *f) for pair in zip(a, b) for f in pair]
    done = [r.payload.esc_index for r in out if r is not None]
    assert done == [0, 1]


def test_a_corrupted_frame_is_counted_and_the_next_transfer_decodes() -> None:
    asm = TransferAssembler(dronecan)
    frames = _frames(_status())
    cid, data = frames[1]
    broken = [frames[0], (cid, bytes([data[0] ^ 0xFF]) + data[1:]), frames[2]]
    assert [asm.feed(1.0, *f) for f in broken] == [None, None, None]
    assert asm.counts.bad == 1 and "CRC" in asm.counts.errors[0]
    assert asm.feed(1.1, *_frames(_status(), tid=4)[0]) is None
    assert [asm.feed(1.1, *f) for f in _frames(_status(), tid=4)][-1] is not None


def test_frames_that_are_no_dronecan_are_counted() -> None:
    asm = TransferAssembler(dronecan)
    assert asm.feed(1.0, 0x201, bytes(8), is_extended_id=False) is None
    assert asm.feed(1.0, 0x10040A0A, b"") is None
    assert asm.feed(1.0, *_frames(_status())[1]) is None  # a middle without its start
    assert asm.counts.not_dronecan == 3 and asm.counts.transfers == 0


def test_a_stale_partial_transfer_times_out() -> None:
    asm = TransferAssembler(dronecan, timeout_s=0.5)
    first, second, third = _frames(_status())
    asm.feed(1.0, *first)
    asm.feed(1.1, *second)
    assert asm.feed(2.0, *third) is None
    assert asm.counts.timed_out == 1


def test_armature_readings_map_esc_index_and_gear_ratio() -> None:
    rover = RoverDronecan(gear_ratio=2.0, esc_index=(3, 2, 1, 0),
                          esc_quantities=EscQuantities.ARMATURE)
    r = reading_from_status(_status(esc_index=2, voltage=7.0, current=0.5, rpm=300), rover)
    assert r is not None and r.wheel == 2 and not r.approximated
    assert r.speed_rad_s == pytest.approx(300 * 2 * math.pi / 60 / 2.0)
    assert (r.voltage_v, r.current_a) == (7.0, 0.5)
    assert r.temperature_c == pytest.approx(30.0, abs=0.25)  # float16 near 303 K: 0.25 K steps
    assert r.error_count == 7
    assert reading_from_status(_status(esc_index=9), rover) is None


def test_input_side_readings_are_turned_into_armature_values() -> None:
    rover = RoverDronecan(esc_quantities=EscQuantities.INPUT)
    # a brushed ESC at 50 % duty from 12 V driving 0.5 A takes 0.25 A from the battery
    r = reading_from_status(_status(voltage=12.0, current=0.25, power_rating_pct=50), rover)
    assert r is not None and r.approximated
    assert r.voltage_v == pytest.approx(6.0) and r.current_a == pytest.approx(0.5, rel=1e-3)
    backwards = reading_from_status(_status(rpm=-150, power_rating_pct=50), rover)
    assert backwards is not None and backwards.voltage_v == pytest.approx(-6.0)
    assert reading_from_status(_status(power_rating_pct=2), rover) is None  # too little duty


def test_rover_file() -> None:
    text = """
[motor]
resistance_ohm = 4.0

[rover]
gear_ratio = 30.0
esc_index = [1, 0, 3, 2]
esc_quantities = "armature"
node_id = 11
"""
    rover = parse_rover_file(text)
    assert rover.gear_ratio == 30.0 and rover.wheel_of_esc == {1: 1, 0: 2, 3: 3, 2: 4}
    assert rover.esc_quantities is EscQuantities.ARMATURE and rover.node_id == 11
    assert parse_rover_file("") == RoverDronecan()


@pytest.mark.parametrize("text, words", [
    ("[rover]\ngear_ratio = 0", "gear_ratio"),
    ("[rover]\nesc_index = [0, 0, 1, 2]", "esc_index"),
    ("[rover]\nesc_quantities = 'battery'", "battery"),
    ("[rover]\nnode_id = 200", "node_id"),
    ("[rover]\ngear = 2", "unknown"),
    ("[rover", "not TOML"),
])
def test_bad_rover_files(text: str, words: str) -> None:
    with pytest.raises(RoverFileError, match=words):
        parse_rover_file(text)


_frame = st.tuples(st.integers(0, 2**29 - 1), st.binary(max_size=9), st.booleans())


@settings(max_examples=60, deadline=None)
@given(st.lists(_frame, max_size=30))
def test_any_frames_are_counted_never_raised_and_a_good_transfer_still_decodes(
        garbage: list[tuple[int, bytes, bool]]) -> None:
    asm = TransferAssembler(dronecan)
    for k, (cid, data, ext) in enumerate(garbage):
        asm.feed(k * 1e-3, cid, data, is_extended_id=ext)
    c = asm.counts
    assert c.frames == len(garbage)
    assert c.transfers + c.bad + c.not_dronecan <= c.frames
    # a whole transfer under a CAN ID and transfer id nobody used above still comes through
    last = [asm.feed(1.0, cid, data) for cid, data in _frames(_status(), tid=30, node=127)][-1]
    assert last is not None and last.payload.esc_index == 2
