"""The fleet core in memory: one pipeline per rover, sender time, silence, partition, sysids."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from emulator.fleet_runtime import FleetEmulatorCore, rover_ids
from emulator.mission import resolve_mission
from ground_station.fleet_core import (
    EventKind,
    FleetCore,
    RoverHealth,
    assign_sysid,
    owner_of,
)
from protocols.alerts import AlertKind, AlertState
from protocols.downlink import Batch, Frame, Uplink, encode_batch

T0_S = 1_800_000_000.0


def _drive(fleet: FleetEmulatorCore, core: FleetCore, uplinks: list[Uplink], t_end_s: float,
           skew_s: float = 0.0) -> list:
    """Emulate to ``t_end_s`` in 20 ms batches, receive clock = sender clock + ``skew_s``."""
    records = []
    while fleet.t_s < t_end_s - 1e-9:
        pairs = fleet.advance_to(fleet.t_s + 0.02)
        per: dict[int, list[Frame]] = {}
        for k, f in pairs:
            per.setdefault(k, []).append(Frame(round((T0_S + f.t_s) * 1e6), f.arbitration_id,
                                               f.data))
        for k, frames in sorted(per.items()):
            payload = encode_batch(uplinks[k].seal(frames))
            got, _ = core.on_payload(fleet.ids[k], payload, T0_S + fleet.t_s + skew_s)
            records += got
    return records


def test_each_rover_has_its_own_pipeline_and_a_short_names_its_rover() -> None:
    fleet = FleetEmulatorCore(rover_ids(3), resolve_mission("patrol"), seed=1)
    core = FleetCore()
    ups = [Uplink() for _ in range(3)]
    assert _drive(fleet, core, ups, 2.5) == []
    assert sorted(core.rovers) == ["rover1", "rover2", "rover3"]
    assert len({id(r.pipeline) for r in core.rovers.values()}) == 3
    fleet.core("rover2").inject(3, "B", 0.3)
    records = _drive(fleet, core, ups, 4.0)
    shorts = [r for r in records if r.kind is AlertKind.SHORT_CIRCUIT]
    assert shorts and {(r.rover, r.wheel) for r in shorts} == {("rover2", 3)}
    assert any(r.state is AlertState.CONFIRMED for r in shorts)
    # timestamps are the sender's
    assert all(T0_S + 2.5 <= r.t <= T0_S + 4.0 for r in shorts)
    health = core.summary()
    assert health[RoverHealth.SHORT_CONFIRMED] == 1 and health[RoverHealth.OK] == 2
    assert core.worst_first()[0][0].rover_id == "rover2"
    assert [r.sysid for r in core.rovers.values()] == [1, 2, 3]


def test_a_silent_rover_is_lost_on_its_own_clock_not_forgotten() -> None:
    fleet = FleetEmulatorCore(rover_ids(1), resolve_mission("patrol"), seed=2)
    core = FleetCore()
    # the ground clock runs 100 s ahead of the rover's: silence is still timed correctly
    _drive(fleet, core, [Uplink()], 2.5, skew_s=100.0)
    last_rx = core.rovers["rover1"].last_rx_s
    assert last_rx is not None
    assert core.tick(last_rx + 0.2) == []
    records = core.tick(last_rx + 0.5) + core.tick(last_rx + 1.5)
    lost = [r for r in records if r.kind is AlertKind.TELEMETRY_LOST]
    assert {r.wheel for r in lost} == {1, 2, 3, 4}
    assert {r.state for r in lost} == {AlertState.SUSPECTED, AlertState.CONFIRMED}
    assert "rover1" in core.rovers
    assert core.summary()[RoverHealth.LOST] == 1


def test_undecodable_and_damaged_batches_are_counted() -> None:
    core = FleetCore()
    records, events = core.on_payload("rover1", b"\x07garbage", 0.0)
    assert records == [] and events == [] and core.counts.undecodable == 1
    good = encode_batch(Batch(0, (Frame(1_000_000, 0x7FF, b"\x01"),)))
    core.on_payload("rover1", good[:-1], 1.0)
    rover = core.rovers["rover1"]
    assert rover.receiver.damaged == 1 and rover.last_error is not None
    assert "byte" in rover.last_error


def test_rendezvous_moves_only_the_rovers_of_a_member_that_leaves() -> None:
    rovers = [f"rover{k}" for k in range(1, 41)]
    three = {r: owner_of(r, ["a", "b", "c"]) for r in rovers}
    two = {r: owner_of(r, ["a", "c"]) for r in rovers}
    assert set(three.values()) == {"a", "b", "c"}
    for r in rovers:
        if three[r] != "b":
            assert two[r] == three[r]
    assert owner_of("rover1", []) is None


def test_partition_hands_off_and_takes_over() -> None:
    rovers = [f"rover{k}" for k in range(1, 9)]
    core = FleetCore(member="a")
    core.set_members(["a", "b"])
    payload = encode_batch(Batch(0, (Frame(1_000_000, 0x7FF, b""),)))
    mine = [r for r in rovers if owner_of(r, ["a", "b"]) == "a"]
    theirs = [r for r in rovers if r not in mine]
    assert mine and theirs
    for r in rovers:
        core.on_payload(r, payload, 0.0)
    assert sorted(core.rovers) == sorted(mine)
    assert core.counts.not_mine == len(theirs)
    # b dies: its rovers are taken over at their next batch
    assert core.set_members(["a"]) == []
    events = [e for r in theirs for e in core.on_payload(r, payload, 1.0)[1]]
    assert {e.rover_id for e in events} == set(theirs)
    assert {e.kind for e in events} == {EventKind.TAKEN_OVER}
    # b is back: the same rovers go back to it
    handed = core.set_members(["a", "b"])
    assert {e.rover_id for e in handed} == set(theirs)
    assert {e.kind for e in handed} == {EventKind.HANDED_OFF}
    assert {e.member for e in handed} == {"b"}


@pytest.mark.parametrize("rover,taken,base,expected", [
    ("rover3", set(), 1, 3), ("rover3", {3}, 1, 1), ("alpha", {1, 2}, 1, 3),
    ("rover0", set(), 10, 10), ("rover999", set(), 1, 1)])
def test_sysids(rover: str, taken: set[int], base: int, expected: int) -> None:
    assert assign_sysid(rover, taken, base) == expected


def test_sysids_run_out() -> None:
    with pytest.raises(ValueError):
        assign_sysid("x", set(range(1, 251)))


def _rover_state(core: FleetCore) -> dict:
    from dataclasses import asdict
    out = {}
    for rover_id, rover in core.rovers.items():
        p = rover.pipeline
        out[rover_id] = (asdict(rover.receiver), rover.first_frame_t_s, rover.last_frame_t_s,
                         rover.first_rx_s, rover.last_rx_s, p.counts.frames,
                         {w: dict(c) for w, c in p.counts.verdicts.items()}, p.summary_rows(),
                         p.fdi.snapshot())
    return out


def test_plain_batches_as_arrays_give_what_decoded_frames_give(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """A fleet whose batches are all read by decode_plain (arrays, no rounding) and one whose
    batches all go through decode_batch's frames: the same records, counts and state, with
    a short, a silence tick and a rover's clock that steps back in between."""
    from ground_station import fleet_core

    def run(plain: bool) -> tuple[list, dict]:
        if not plain:
            monkeypatch.setattr(fleet_core, "decode_plain", lambda payload: None)
            monkeypatch.setattr(fleet_core, "decode_plains", lambda payloads: None)
        fleet = FleetEmulatorCore(rover_ids(2), resolve_mission("patrol"), seed=5)
        core = FleetCore()
        ups = [Uplink() for _ in range(2)]
        records = _drive(fleet, core, ups, 2.6)
        fleet.core("rover1").inject(2, "A", 0.3)
        records += _drive(fleet, core, ups, 3.4)
        # a batch whose first frame is older than the rover's last: held at the last time
        back = encode_batch(ups[1].seal((Frame(round((T0_S + 3.0) * 1e6), 0x7FF, bytes(8)),
                                         Frame(round((T0_S + 3.5) * 1e6), 0x7FF, bytes(8)))))
        records += core.on_payload("rover2", back, T0_S + 3.41)[0]
        records += core.tick(T0_S + 3.9)
        records += _drive(fleet, core, ups, 4.5)
        monkeypatch.undo()
        return [r.to_dict() if hasattr(r, "to_dict") else repr(r) for r in records], \
            _rover_state(core)

    got, got_state = run(plain=True)
    want, want_state = run(plain=False)
    assert any("short" in repr(r) for r in want)
    assert got == want
    assert got_state == want_state


@pytest.mark.parametrize("frame", [
    Frame(1_000_000, 0x201, bytes(4)),                       # another length
    Frame(1_000_000, 0x201, bytes(8), is_extended_id=True),  # extended
    Frame(1_000_000, 0x201, bytes(8), is_remote_frame=True),
    Frame(1_000_000, 0x201, bytes(8), is_error_frame=True),
    Frame(1_000_000, 0x201, bytes(8), is_fd=True),
    Frame(2 ** 53, 0x201, bytes(8)),                         # beyond exact microseconds
])
def test_a_batch_that_is_not_plain_is_left_to_decode_batch(frame: Frame) -> None:
    from ground_station.fleet_core import decode_plain

    first = Frame(frame.t_us, 0x202, bytes(range(8)))
    assert decode_plain(encode_batch(Batch(0, (first, frame)))) is None
    plain = Frame(1_000_000, 0x202, bytes(range(8)))
    assert decode_plain(encode_batch(Batch(0, (plain,)))) is not None
    assert decode_plain(encode_batch(Batch(0, (plain,)))[:-1]) is None  # damaged
    assert decode_plain(encode_batch(Batch(0, ()))) is None
    assert decode_plain(b"\x02" + encode_batch(Batch(0, (plain,)))[1:]) is None  # version


def test_a_plain_batch_reads_the_frames_decode_batch_reads() -> None:
    from ground_station.fleet_core import decode_plain
    from protocols.downlink import decode_batch

    frames = tuple(Frame(1_800_000_000_000_000 + 7 * k, 0x201 + k % 8, bytes([k] * 8))
                   for k in range(40))
    payload = encode_batch(Batch(9, frames, 3, 2))
    plain = decode_plain(payload)
    decoded = decode_batch(payload).batch
    assert plain is not None
    assert (plain.seq, plain.dropped_frames, plain.dropped_batches) == (9, 3, 2)
    assert plain.t_s.tolist() == [f.t_s for f in decoded.frames]
    assert plain.arbitration_id.tolist() == [f.arbitration_id for f in decoded.frames]
    assert [bytes(row) for row in plain.data] == [f.data for f in decoded.frames]


def test_plain_batches_waiting_together_read_as_each_reads_alone() -> None:
    from ground_station.fleet_core import decode_plain, decode_plains

    payloads = [encode_batch(Batch(seq, tuple(
        Frame(1_800_000_000_000_000 + 10_000 * seq + 7 * k, 0x201 + (seq + k) % 8,
              bytes([seq, k] * 4)) for k in range(1 + seq % 5)), seq % 3, seq % 2))
        for seq in range(7)]
    group = decode_plains(payloads)
    alone = [decode_plain(p) for p in payloads]
    assert group is not None and all(a is not None for a in alone)
    assert group.headers == tuple((a.seq, len(a.t_s), a.dropped_frames, a.dropped_batches)
                                  for a in alone if a is not None)
    assert group.t_s.tolist() == [t for a in alone if a for t in a.t_s.tolist()]
    assert group.arbitration_id.tolist() == [
        i for a in alone if a for i in a.arbitration_id.tolist()]
    assert [bytes(r) for r in group.data] == [bytes(r) for a in alone if a for r in a.data]
    # one batch that is not plain, anywhere: each goes its own way
    odd = encode_batch(Batch(9, (Frame(1_800_000_000_000_000, 0x201, bytes(4)),)))
    for at in (0, 3, 7):
        assert decode_plains(payloads[:at] + [odd] + payloads[at:]) is None
    assert decode_plains(payloads[:2] + [payloads[2][:-1]]) is None  # damaged


@settings(max_examples=2000)
@given(st.integers(min_value=0, max_value=2 ** 33 * 10 ** 6 - 1))
def test_whole_microseconds_below_2_pow_33_s_are_canonical(t_us: int) -> None:
    from ground_station.pipeline import canonical_time_s

    assert canonical_time_s(t_us / 1e6) == t_us / 1e6


def test_rovers_past_250_are_watched_without_a_mavlink_system_id() -> None:
    """MAVLink has 250 system ids: the 251st rover is watched all the same (no exit)."""
    core = FleetCore()
    frame = Frame(1_800_000_000_000_000, 0x7FF, bytes(8))
    for k in range(1, 253):
        core.on_payload(f"r{k}", encode_batch(Batch(0, (frame,))), 0.0)
    assert len(core.rovers) == 252
    sysids = [r.sysid for r in core.rovers.values()]
    assert sorted(s for s in sysids if s is not None) == list(range(1, 251))
    assert sysids.count(None) == 2 and core.counts.without_sysid == 2
    assert core.rovers["r252"].pipeline.counts.frames == 1


def test_a_live_view_counting_frames_leaves_the_kernels_arrays_alone() -> None:
    """FleetCore.frames (the live view's title, every refresh) reads the frame counts without
    writing any rover's arrays into its objects."""
    fleet = FleetEmulatorCore(rover_ids(2), resolve_mission("patrol"), seed=6)
    core = FleetCore()
    ups = [Uplink() for _ in range(2)]
    _drive(fleet, core, ups, 1.0)
    pipelines = [r.pipeline for r in core.rovers.values()]
    assert all(p._ahead for p in pipelines)
    frames = core.frames()
    assert all(p._ahead for p in pipelines)  # nothing synced
    assert frames == sum(p.counts.frames for p in pipelines) > 0


def test_batches_waiting_together_give_what_they_give_one_by_one() -> None:
    """A rover's batches handed over several at a time (``on_payloads``, as by a monitor that
    finds them waiting) and the same batches one at a time: the same records, counts and
    state. Among them a short, a batch that is not plain, an undecodable one, a lost one and
    one whose clock steps back."""
    fleet = FleetEmulatorCore(rover_ids(2), resolve_mission("patrol"), seed=7)
    ups = [Uplink() for _ in range(2)]
    sent: list[tuple[str, bytes, float]] = []
    while fleet.t_s < 4.0 - 1e-9:
        if abs(fleet.t_s - 2.6) < 1e-9:
            fleet.core("rover2").inject(1, "B", 0.3)
        per: dict[int, list[Frame]] = {}
        for k, f in fleet.advance_to(fleet.t_s + 0.02):
            per.setdefault(k, []).append(Frame(round((T0_S + f.t_s) * 1e6), f.arbitration_id,
                                               f.data))
        for k, frames in sorted(per.items()):
            if k == 0 and abs(fleet.t_s - 3.0) < 1e-9:
                frames.append(Frame(frames[-1].t_us, 0x1ABCDEF, bytes(8), is_extended_id=True))
            if k == 0 and abs(fleet.t_s - 3.2) < 1e-9:
                ups[k].seal(frames)  # lost on the way
                continue
            payload = encode_batch(ups[k].seal(frames))
            if k == 1 and abs(fleet.t_s - 3.3) < 1e-9:
                sent.append((fleet.ids[k], payload[:-3], T0_S + fleet.t_s))  # damaged
                sent.append((fleet.ids[k], b"\x07garbage", T0_S + fleet.t_s))  # undecodable
                payload = encode_batch(ups[k].seal((Frame(round((T0_S + 3.0) * 1e6), 0x7FF,
                                                          bytes(8)),)))  # steps back
            sent.append((fleet.ids[k], payload, T0_S + fleet.t_s))

    def records_of(got: list) -> list:
        return [r.to_dict() for r in got]

    one = FleetCore()
    want = []
    for rover_id, payload, now_s in sent:
        want += records_of(one.on_payload(rover_id, payload, now_s)[0])
    for waiting in (2, 7):
        core = FleetCore()
        got = []
        for at in range(0, len(sent), 2 * waiting):
            part = sent[at:at + 2 * waiting]
            for rover_id in ("rover1", "rover2"):
                payloads = [p for r, p, _ in part if r == rover_id]
                if not payloads:
                    continue
                # the same receive time for a group as for its last batch one by one
                now_s = max(n for r, _, n in part if r == rover_id)
                got += records_of(core.on_payloads(rover_id, payloads, now_s)[0])
        key = sorted  # the groups interleave the two rovers' records differently
        assert key(map(repr, got)) == key(map(repr, want))
        # (but the first receive time: a group's is its last batch's)
        assert {r: s[:3] + s[4:] for r, s in _rover_state(core).items()} \
            == {r: s[:3] + s[4:] for r, s in _rover_state(one).items()}
        assert core.counts == one.counts
    assert any(r["kind"] == "short_circuit" and r["state"] == "confirmed" for r in want)
    assert one.counts.undecodable == 1
    assert one.rovers["rover2"].receiver.damaged == 1
    assert one.rovers["rover1"].receiver.lost_batches == 1
