"""The downlink batch codec: round trips, damage kept local, drop and gap accounting."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from protocols.downlink import (
    HEADER_BYTES,
    Batch,
    Batcher,
    DownlinkError,
    DownlinkReceiver,
    Frame,
    Uplink,
    decode_batch,
    encode_batch,
    encoded_size,
)

T0_US = 1_765_000_000_000_000


def _frame(k: int, t_us: int | None = None) -> Frame:
    return Frame(T0_US + 2500 * k if t_us is None else t_us, 0x100 + (k % 4),
                 bytes([k % 256, 1, 2, 3, 4, 5, 6, 7]))


frames_st = st.lists(
    st.builds(
        lambda dt, ident, ext, data, rtr, err: Frame(
            T0_US + dt, ident if ext else ident & 0x7FF, data, ext, rtr, err, False),
        st.integers(0, 10**9), st.integers(0, 0x1FFFFFFF), st.booleans(),
        st.binary(max_size=8), st.booleans(), st.booleans()),
    max_size=40)


@given(frames_st, st.integers(0, 2**32 - 1), st.integers(0, 2**32 - 1), st.booleans())
def test_round_trip(frames: list[Frame], seq: int, dropped: int, gap: bool) -> None:
    frames.sort(key=lambda f: f.t_us)
    batch = Batch(seq, tuple(frames), dropped, dropped // 3, gap)
    payload = encode_batch(batch)
    assert len(payload) == encoded_size(frames)
    decoded = decode_batch(payload)
    assert decoded.error is None
    assert decoded.batch == batch


def test_fd_frame_round_trips() -> None:
    f = Frame(T0_US, 0x123, bytes(range(64)), is_fd=True)
    assert decode_batch(encode_batch(Batch(0, (f,)))).batch.frames == (f,)


def test_eight_byte_frame_costs_17_bytes() -> None:
    assert encoded_size([_frame(0)]) == HEADER_BYTES + 17


@pytest.mark.parametrize("frame", [
    Frame(T0_US, 0x800, b""),                 # too big for an 11-bit id
    Frame(T0_US, 0x1, bytes(9)),              # 9 bytes on classical CAN
    Frame(T0_US, 0x1, bytes(65), is_fd=True),
])
def test_unsendable_frames_raise(frame: Frame) -> None:
    with pytest.raises(DownlinkError):
        encode_batch(Batch(0, (frame,)))


def test_frame_older_than_the_first_raises() -> None:
    with pytest.raises(DownlinkError):
        encode_batch(Batch(0, (_frame(1), _frame(0))))


def test_truncated_batch_keeps_the_frames_before_the_damage() -> None:
    payload = encode_batch(Batch(7, tuple(_frame(k) for k in range(5))))
    decoded = decode_batch(payload[:-3])
    assert decoded.batch.frames == tuple(_frame(k) for k in range(4))
    assert decoded.frames_expected == 5
    assert decoded.error is not None and f"byte {HEADER_BYTES + 4 * 17 + 9}" in decoded.error


def test_bad_length_byte_stops_decoding_at_its_frame() -> None:
    payload = bytearray(encode_batch(Batch(0, tuple(_frame(k) for k in range(3)))))
    payload[HEADER_BYTES + 17 + 8] = 9  # frame 1 claims 9 bytes, not FD
    decoded = decode_batch(bytes(payload))
    assert len(decoded.batch.frames) == 1
    assert decoded.error is not None and "frame 1 of 3" in decoded.error


def test_trailing_bytes_are_reported() -> None:
    decoded = decode_batch(encode_batch(Batch(0, (_frame(0),))) + b"\x00\x01")
    assert decoded.batch.frames == (_frame(0),)
    assert decoded.error is not None and "2 trailing bytes" in decoded.error


@pytest.mark.parametrize("payload", [b"", b"\x01" * 10, b"\x02" + bytes(23)])
def test_bad_header_raises(payload: bytes) -> None:
    with pytest.raises(DownlinkError):
        decode_batch(payload)


def test_batcher_closes_by_sender_time() -> None:
    b = Batcher(period_s=0.02, max_frames=100)
    closed: list[list[Frame]] = []
    for k in range(20):  # 2.5 ms apart: 8 frames per 20 ms
        closed += b.add(_frame(k), now_s=k * 0.0025)
    assert [len(c) for c in closed] == [8, 8]
    assert closed[1][0] == _frame(8)


def test_batcher_closes_by_count_and_flushes_a_quiet_bus() -> None:
    b = Batcher(period_s=1.0, max_frames=3)
    closed: list[list[Frame]] = []
    for k in range(4):
        closed += b.add(_frame(k), now_s=0.0)
    assert [len(c) for c in closed] == [3]
    assert b.flush_due(0.5) is None
    assert b.flush_due(1.0) == [_frame(3)]
    assert b.flush() is None


def test_receiver_tells_uplink_drops_from_losses_on_the_way() -> None:
    up = Uplink()
    batches = [up.seal([_frame(k)]) for k in range(3)]  # seq 0, 1, 2
    up.dropped(batches[1])                                # rover dropped seq 1
    rx = DownlinkReceiver()
    rx.on_batch(decode_batch(encode_batch(batches[0])))
    b2 = up.restamp(batches[2])
    assert b2.gap and b2.dropped_batches == 1 and b2.dropped_frames == 1
    rx.on_batch(decode_batch(encode_batch(b2)))
    assert rx.lost_batches == 0 and rx.uplink_dropped_batches == 1
    b4 = up.seal([_frame(4)])                             # seq 3 vanishes on the way
    b5 = up.seal([_frame(5)])
    assert b4.seq == 3
    rx.on_batch(decode_batch(encode_batch(up.restamp(b5))))
    assert rx.lost_batches == 1
    assert rx.batches == 3 and rx.frames == 3


def test_gap_flag_survives_batches_sealed_before_the_next_send() -> None:
    up = Uplink()
    a = up.seal([_frame(0)])
    b = up.seal([_frame(1)])
    up.dropped(a)
    up.seal([_frame(2)])            # sealed while b waits: must not clear the gap
    sent = up.restamp(b)
    assert sent.gap and sent.dropped_batches == 1
    assert not up.restamp(up.seal([_frame(3)])).gap
