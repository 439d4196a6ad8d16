"""The shared MAVLink 2 signing core and loopback check: key formats, signatures that verify with
the right key only, the verify-first block, loopback hosts, and no I/O imports."""

from __future__ import annotations

import hashlib
import io

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from protocols.errors import ProtocolError
from protocols.loopback import is_loopback_host
from protocols.mavlink_signing import (
    KEY_LEN,
    MavlinkFrameError,
    MavlinkKeyError,
    MavlinkSigningError,
    expected_signature,
    is_v2_frame,
    load_key_file,
    parse_key,
    signature_block,
    signing_timestamp,
    verified_block,
    verify_frame,
)

KEY = bytes(range(7, 7 + KEY_LEN))
OTHER_KEY = bytes(reversed(KEY))
NOW_UNIX_S = 1.75e9


def _frames(key: bytes | None = KEY, n: int = 3) -> list[bytes]:
    """HEARTBEAT frames from system 9 / component 1 on link 4, signed with ``key`` if given."""
    mav = mavlink2.MAVLink(io.BytesIO(), srcSystem=9, srcComponent=1)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = 4
        mav.signing.timestamp = signing_timestamp(NOW_UNIX_S)
    frames = []
    for _ in range(n):
        frames.append(mav.heartbeat_encode(10, 0, 0, 0, 4).pack(mav))
        mav.seq = (mav.seq + 1) % 256
    return frames


# -- keys ---------------------------------------------------------------------------------------


def test_key_formats(tmp_path):
    assert parse_key(KEY) == KEY
    assert parse_key(KEY.hex().encode()) == KEY
    assert parse_key(KEY.hex().upper().encode()) == KEY
    assert parse_key(b" \t" + KEY.hex().encode() + b"\r\n") == KEY
    raw, hexfile = tmp_path / "raw.key", tmp_path / "hex.key"
    raw.write_bytes(KEY)
    hexfile.write_text(KEY.hex() + "\n")
    assert load_key_file(raw) == load_key_file(str(hexfile)) == KEY
    passphrase = hashlib.sha256(b"PASSPHRASE").hexdigest().encode()
    assert parse_key(passphrase) == bytes.fromhex(passphrase.decode())


@pytest.mark.parametrize(
    "data",
    [b"", b"\x01" * 31, b"\x01" * 33, b"zz" * 32, KEY.hex().encode()[:-1],
     KEY.hex().encode() + b"0", "é".encode() * 20, b"\xff" * 64],
)
def test_bad_keys_refused(data):
    with pytest.raises(MavlinkKeyError, match="signing key must be"):
        parse_key(data)


@pytest.mark.parametrize("data", [b"\x00" * KEY_LEN, b"00" * KEY_LEN, b"00" * KEY_LEN + b"\n"])
def test_all_zero_key_refused(data):
    with pytest.raises(MavlinkKeyError, match="all zeros"):
        parse_key(data)


def test_unreadable_key_file(tmp_path):
    with pytest.raises(MavlinkKeyError, match="cannot read"):
        load_key_file(tmp_path / "nope.key")
    with pytest.raises(MavlinkKeyError, match="cannot read"):
        load_key_file(tmp_path)  # a directory


def test_errors_are_protocol_and_value_errors():
    for cls in (MavlinkKeyError, MavlinkFrameError):
        assert issubclass(cls, MavlinkSigningError)
        assert issubclass(cls, ProtocolError)
        assert issubclass(cls, ValueError)


def test_signing_timestamp():
    assert signing_timestamp(1420070400) == 0
    assert signing_timestamp(1420070400.00001) == 1
    assert signing_timestamp(1420070401.5) == 150_000
    assert signing_timestamp(0) == 0


# -- signatures ---------------------------------------------------------------------------------


def test_verify_with_right_and_wrong_key():
    frames = _frames()
    for frame in frames:
        assert is_v2_frame(frame)
        assert verify_frame(frame, KEY)
        assert not verify_frame(frame, OTHER_KEY)
        assert expected_signature(frame, KEY) == frame[-6:]
        assert expected_signature(frame, OTHER_KEY) != frame[-6:]


def test_verified_block_only_for_the_right_key():
    frame = _frames(n=1)[0]
    block = verified_block(frame, KEY)
    assert block is not None and block == signature_block(frame)
    assert block.stream == (4, 9, 1)
    assert block.timestamp >= signing_timestamp(NOW_UNIX_S)
    assert block.signature == frame[-6:]
    assert verified_block(frame, OTHER_KEY) is None


def test_timestamps_rise_per_frame():
    stamps = [signature_block(f).timestamp for f in _frames()]
    assert all(b > a for a, b in zip(stamps, stamps[1:], strict=False))


def test_tampered_unsigned_and_malformed_frames_fail():
    frame = bytearray(_frames(n=1)[0])
    frame[11] ^= 0x01  # a payload byte
    assert not verify_frame(bytes(frame), KEY)
    assert verified_block(bytes(frame), KEY) is None

    unsigned = _frames(key=None, n=1)[0]
    assert is_v2_frame(unsigned)
    assert signature_block(unsigned) is None
    assert not verify_frame(unsigned, KEY) and verified_block(unsigned, KEY) is None

    for junk in (b"", b"\xfd\x05\x01", b"\xfe\x09" + bytes(15), _frames(n=1)[0][:-1]):
        assert not verify_frame(junk, KEY)
        with pytest.raises(MavlinkFrameError):
            signature_block(junk)
    assert not is_v2_frame(b"\xfe" + bytes(20))


# -- loopback hosts -----------------------------------------------------------------------------


@pytest.mark.parametrize("host", ["127.0.0.1", "127.3.2.1", "127.255.255.254", "localhost",
                                  "LocalHost"])
def test_loopback_hosts(host):
    assert is_loopback_host(host)


@pytest.mark.parametrize(
    "host",
    ["0.0.0.0", "255.255.255.255", "239.255.145.50", "224.0.0.1", "192.168.1.20", "10.0.0.1",
     "8.8.8.8", "gcs.example.com", "localhost.example.com", "", "::1", "127.0.0.1.", "127.1"],
)
def test_non_loopback_hosts(host):
    assert not is_loopback_host(host)
