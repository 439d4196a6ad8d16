"""MAV_CMD_INJECT_FAILURE endpoint: mapping to shorts, COMMAND_ACK, signed-only acceptance and
the verify-before-timestamp rule (a forged future-timestamp frame must not lock out the real
operator), plus the UDP adapter on 127.0.0.1."""

from __future__ import annotations

import io

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from emulator.faults import FaultModel
from emulator.mavlink_inject import (
    InjectConfigError,
    InjectCore,
    MavlinkInjectServer,
    SignatureGate,
    SignatureVerdict,
    check_bind_url,
    parse_key,
    signing_timestamp,
)
from protocols.control import ClearRequest, ControlReply, ControlRequest, InjectRequest

KEY = bytes(range(100, 132))
WRONG_KEY = bytes(range(1, 33))
NOW_UNIX_S = 1.75e9
EMU_SYSID = 1


class Operator:
    """A MAVLink 2 client that builds COMMAND_LONG frames, signed with ``key`` if given."""

    def __init__(self, key: bytes | None = KEY, sysid: int = 255, comp: int = 190,
                 link_id: int = 0, unix_s: float = NOW_UNIX_S) -> None:
        self.mav = mavlink2.MAVLink(io.BytesIO(), srcSystem=sysid, srcComponent=comp)
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = link_id
            self.mav.signing.timestamp = signing_timestamp(unix_s)

    def frame(self, msg: mavlink2.MAVLink_message) -> bytes:
        data = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        return data

    def inject(self, wheel: int, failure_type: int = 4, ratio: float = 0.3, model: int = 2,
               unit: int = 101, target: int = EMU_SYSID) -> bytes:
        return self.frame(self.mav.command_long_encode(
            target, 1, mavlink2.MAV_CMD_INJECT_FAILURE, 0, unit, failure_type, wheel, ratio,
            model, 0, 0))


class Emulator:
    """Records the control requests the endpoint handed over, as (wheel, model, ratio)."""

    def __init__(self, accept: bool = True) -> None:
        self.calls: list[tuple[int | None, FaultModel | None, float | None]] = []
        self.requests: list[ControlRequest] = []
        self.accept = accept

    def __call__(self, request: ControlRequest) -> ControlReply:
        self.requests.append(request)
        if isinstance(request, InjectRequest):
            self.calls.append((request.wheel, request.model, request.ratio))
            what = f"model {request.model.value} {request.ratio:.0%}"
        else:
            assert isinstance(request, ClearRequest)
            self.calls.append((request.wheel, None, None))
            what = "cleared"
        if not self.accept:
            return ControlReply.failure(f"W{self.calls[-1][0]} refused")
        return ControlReply.success(f"W{self.calls[-1][0]} {what}")


def _parse(frames: list[bytes]) -> list:
    parser = mavlink2.MAVLink(None)
    return [m for f in frames for m in (parser.parse_buffer(f) or [])]


def _acks(frames: list[bytes]) -> list:
    return [m for m in _parse(frames) if m.get_type() == "COMMAND_ACK"]


# -- command mapping ----------------------------------------------------------------------------


def test_signed_inject_becomes_a_short_and_is_acked():
    core, emu, op = InjectCore(EMU_SYSID, KEY), Emulator(), Operator()
    replies = core.datagram(op.inject(wheel=2, ratio=0.3, model=2), NOW_UNIX_S, emu)
    assert emu.calls == [(2, FaultModel.B, pytest.approx(0.3))]
    (ack,) = _acks(replies)
    assert ack.command == mavlink2.MAV_CMD_INJECT_FAILURE
    assert ack.result == mavlink2.MAV_RESULT_ACCEPTED
    assert (ack.target_system, ack.target_component) == (255, 190)
    texts = [m.text for m in _parse(replies) if m.get_type() == "STATUSTEXT"]
    assert texts and "W2" in texts[0]


def test_replies_are_signed_with_the_key():
    core, op = InjectCore(EMU_SYSID, KEY), Operator()
    replies = core.datagram(op.inject(wheel=1), NOW_UNIX_S, Emulator())
    verifier = SignatureGate(KEY)
    assert replies and all(verifier.check(f, NOW_UNIX_S) is SignatureVerdict.OK for f in replies)


def test_model_a_and_clear_and_all_wheels():
    core, emu, op = InjectCore(EMU_SYSID, KEY), Emulator(), Operator()
    core.datagram(op.inject(wheel=3, ratio=0.1, model=1), NOW_UNIX_S, emu)
    core.datagram(op.inject(wheel=3, failure_type=0), NOW_UNIX_S, emu)
    core.datagram(op.inject(wheel=0, failure_type=0), NOW_UNIX_S, emu)
    assert emu.calls[0] == (3, FaultModel.A, pytest.approx(0.1))
    assert emu.calls[1] == (3, None, None)
    assert emu.calls[2:] == [(None, None, None)]  # one clear of every wheel


@pytest.mark.parametrize(
    ("kwargs", "result"),
    [
        (dict(unit=106), mavlink2.MAV_RESULT_UNSUPPORTED),  # ESC, not motor
        (dict(failure_type=2), mavlink2.MAV_RESULT_UNSUPPORTED),  # STUCK
        (dict(wheel=5), mavlink2.MAV_RESULT_DENIED),
        (dict(ratio=-0.1), mavlink2.MAV_RESULT_DENIED),
        (dict(ratio=1.0), mavlink2.MAV_RESULT_DENIED),
        (dict(model=3), mavlink2.MAV_RESULT_DENIED),
        (dict(ratio=float("inf")), mavlink2.MAV_RESULT_DENIED),
    ],
)
def test_bad_parameters_are_refused_without_touching_the_emulator(kwargs, result):
    core, emu, op = InjectCore(EMU_SYSID, KEY), Emulator(), Operator()
    args = dict(wheel=1) | kwargs
    (ack,) = _acks(core.datagram(op.inject(**args), NOW_UNIX_S, emu))
    assert ack.result == result
    assert emu.calls == []


def test_emulator_refusal_and_failure_reach_the_ack():
    core, op = InjectCore(EMU_SYSID, KEY), Operator()
    (ack,) = _acks(core.datagram(op.inject(wheel=1), NOW_UNIX_S, Emulator(accept=False)))
    assert ack.result == mavlink2.MAV_RESULT_DENIED

    def broken(request):
        raise RuntimeError("motor model diverged")

    replies = core.datagram(op.inject(wheel=1), NOW_UNIX_S, broken)
    (ack,) = _acks(replies)
    assert ack.result == mavlink2.MAV_RESULT_FAILED
    assert core.counters.handler_errors == 1


def test_other_systems_and_other_commands():
    core, emu, op = InjectCore(EMU_SYSID, KEY), Emulator(), Operator()
    assert core.datagram(op.inject(wheel=1, target=9), NOW_UNIX_S, emu) == []
    other = op.frame(op.mav.command_long_encode(EMU_SYSID, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
    (ack,) = _acks(core.datagram(other, NOW_UNIX_S, emu))
    assert ack.result == mavlink2.MAV_RESULT_UNSUPPORTED
    as_int = op.frame(op.mav.command_int_encode(
        EMU_SYSID, 1, 0, mavlink2.MAV_CMD_INJECT_FAILURE, 0, 0, 101, 4, 1, 0.3, 2, 0, 0))
    (ack,) = _acks(core.datagram(as_int, NOW_UNIX_S, emu))
    assert ack.result == mavlink2.MAV_RESULT_COMMAND_LONG_ONLY
    assert emu.calls == []


def test_garbage_is_ignored():
    core, emu = InjectCore(EMU_SYSID, KEY), Emulator()
    assert core.datagram(b"\xfd\x00garbage\xff" * 5, NOW_UNIX_S, emu) == []
    assert core.datagram(b"", NOW_UNIX_S, emu) == []
    assert emu.calls == []


# -- authentication -----------------------------------------------------------------------------


def test_unsigned_and_wrongly_signed_commands_are_dropped_silently():
    core, emu = InjectCore(EMU_SYSID, KEY), Emulator()
    assert core.datagram(Operator(key=None).inject(wheel=1), NOW_UNIX_S, emu) == []
    assert core.datagram(Operator(key=WRONG_KEY).inject(wheel=1), NOW_UNIX_S, emu) == []
    assert emu.calls == []
    assert core.counters.dropped == {SignatureVerdict.UNSIGNED: 1,
                                     SignatureVerdict.BAD_SIGNATURE: 1}


def test_no_key_needs_the_explicit_insecure_switch():
    with pytest.raises(InjectConfigError, match="signing key"):
        InjectCore(EMU_SYSID, None)
    core, emu = InjectCore(EMU_SYSID, None, allow_unsigned=True), Emulator()
    (ack,) = _acks(core.datagram(Operator(key=None).inject(wheel=4), NOW_UNIX_S, emu))
    assert ack.result == mavlink2.MAV_RESULT_ACCEPTED and emu.calls[0][0] == 4


def test_insecure_switch_with_key_still_rejects_bad_signatures():
    core, emu = InjectCore(EMU_SYSID, KEY, allow_unsigned=True), Emulator()
    assert _acks(core.datagram(Operator(key=None).inject(wheel=1), NOW_UNIX_S, emu))
    assert core.datagram(Operator(key=WRONG_KEY).inject(wheel=2), NOW_UNIX_S, emu) == []
    assert [c[0] for c in emu.calls] == [1]


def test_replayed_frame_is_dropped():
    core, emu, op = InjectCore(EMU_SYSID, KEY), Emulator(), Operator()
    frame = op.inject(wheel=1)
    assert _acks(core.datagram(frame, NOW_UNIX_S, emu))
    assert core.datagram(frame, NOW_UNIX_S, emu) == []
    assert len(emu.calls) == 1
    assert core.counters.dropped == {SignatureVerdict.REPLAYED: 1}


def test_stale_new_stream_is_dropped():
    core, emu = InjectCore(EMU_SYSID, KEY), Emulator()
    old = Operator(unix_s=NOW_UNIX_S - 3600).inject(wheel=1)
    assert core.datagram(old, NOW_UNIX_S, emu) == []
    assert core.counters.dropped == {SignatureVerdict.STALE_STREAM: 1}


def _forged_future_frame(op: Operator) -> bytes:
    """Same link/system/component as ``op``, timestamp one day ahead, signed with a wrong key."""
    forger = Operator(key=WRONG_KEY, sysid=255, comp=190, link_id=0,
                      unix_s=NOW_UNIX_S + 86_400)
    return forger.inject(wheel=4, ratio=0.9, model=2)


def test_pymavlink_own_check_is_locked_out_by_one_forged_frame():
    """The quirk this module works around: documents pymavlink 2.4.50's behaviour."""
    op = Operator()
    receiver = mavlink2.MAVLink(None)
    receiver.signing.secret_key = KEY
    assert receiver.parse_buffer(op.inject(wheel=1))
    with pytest.raises(mavlink2.MAVError):
        receiver.parse_buffer(_forged_future_frame(op))
    with pytest.raises(mavlink2.MAVError):  # the real operator's next command
        receiver.parse_buffer(op.inject(wheel=2))


def test_forged_future_timestamp_does_not_lock_out_the_real_stream():
    core, emu, op = InjectCore(EMU_SYSID, KEY), Emulator(), Operator()
    assert _acks(core.datagram(op.inject(wheel=1), NOW_UNIX_S, emu))
    assert core.datagram(_forged_future_frame(op), NOW_UNIX_S, emu) == []
    (ack,) = _acks(core.datagram(op.inject(wheel=2), NOW_UNIX_S, emu))
    assert ack.result == mavlink2.MAV_RESULT_ACCEPTED
    assert [c[0] for c in emu.calls] == [1, 2]
    assert core.counters.dropped == {SignatureVerdict.BAD_SIGNATURE: 1}


def test_gate_state_changes_only_on_ok():
    gate, op = SignatureGate(KEY), Operator()
    forged = _forged_future_frame(op)
    assert gate.check(forged, NOW_UNIX_S) is SignatureVerdict.BAD_SIGNATURE
    assert gate.stream_timestamps == {}
    assert gate.check(op.inject(wheel=1), NOW_UNIX_S) is SignatureVerdict.OK
    assert list(gate.stream_timestamps) == [(0, 255, 190)]


def test_key_parsing():
    assert parse_key(KEY) == KEY
    assert parse_key(KEY.hex().encode() + b"\n") == KEY
    for bad in (b"", b"\x00" * 32, b"g" * 64, b"a" * 63):
        with pytest.raises(InjectConfigError):
            parse_key(bad)


# -- UDP adapter on 127.0.0.1 -------------------------------------------------------------------


def test_bind_url_is_loopback_only():
    assert check_bind_url("udpin:127.0.0.1:14560") == ("127.0.0.1", 14560)
    assert check_bind_url("udpin:localhost:0") == ("127.0.0.1", 0)
    for url in ("udpin:0.0.0.0:14560", "udpin:192.168.0.2:14560"):
        with pytest.raises(InjectConfigError, match="loopback"):
            check_bind_url(url)
    with pytest.raises(InjectConfigError):
        check_bind_url("udpout:127.0.0.1:14560")
    assert check_bind_url("udpin:0.0.0.0:14560", allow_remote=True)[0] == "0.0.0.0"


def test_signed_inject_over_udp(tmp_path):
    from pymavlink import mavutil

    key_file = tmp_path / "emu.key"
    key_file.write_bytes(KEY)
    key_file.chmod(0o600)
    emu = Emulator()
    with MavlinkInjectServer("udpin:127.0.0.1:0", key_file=key_file,
                             clock=lambda: NOW_UNIX_S) as server:
        port = server.address[1]
        client = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255,
                                            source_component=190)
        try:
            client.mav = mavlink2.MAVLink(client, srcSystem=255, srcComponent=190)
            client.first_byte = False
            client.setup_signing(KEY, sign_outgoing=True, link_id=2,
                                 initial_timestamp=signing_timestamp(NOW_UNIX_S))
            client.mav.command_long_send(EMU_SYSID, 1, mavlink2.MAV_CMD_INJECT_FAILURE, 0,
                                         101, 4, 3, 0.25, 1, 0, 0)
            assert server.poll(emu, timeout_s=5.0) == 1
            ack = client.recv_match(type="COMMAND_ACK", blocking=True, timeout=5)
        finally:
            client.close()
    assert server.closed
    server.close()
    assert emu.calls == [(3, FaultModel.A, pytest.approx(0.25))]
    assert ack is not None and ack.result == mavlink2.MAV_RESULT_ACCEPTED
    assert ack.get_signed()  # the client had the key and verified our reply


def test_server_refuses_without_key_or_remote_bind(tmp_path):
    with pytest.raises(InjectConfigError):
        MavlinkInjectServer("udpin:127.0.0.1:0")
    with pytest.raises(InjectConfigError):
        MavlinkInjectServer("udpin:0.0.0.0:0", allow_unsigned=True)


# -- one datagram at a time ---------------------------------------------------------------------


def test_a_partial_header_swallows_nothing_of_the_next_datagrams():
    """A 10-byte datagram (a v2 header cut short) used to eat the next 5 signed commands."""
    core, emu, op = InjectCore(EMU_SYSID, KEY), Emulator(), Operator()
    first = op.inject(wheel=1)
    assert core.datagram(first[:10], NOW_UNIX_S, emu) == []
    acks = [a for w in (1, 2, 3, 4, 1) for a in _acks(core.datagram(op.inject(wheel=w),
                                                                       NOW_UNIX_S, emu))]
    assert [a.result for a in acks] == [mavlink2.MAV_RESULT_ACCEPTED] * 5
    assert [c[0] for c in emu.calls] == [1, 2, 3, 4, 1]
    assert core.counters.garbage_datagrams == 1


def test_garbage_floods_are_counted_and_warned_about_rarely(caplog):
    core, emu = InjectCore(EMU_SYSID, KEY), Emulator()
    junk = bytes(range(7, 57))  # fixed bytes, no frame in them
    with caplog.at_level("WARNING", logger="emulator.mavlink_inject"):
        for k in range(10_000):
            core.datagram(junk, NOW_UNIX_S + k * 1e-3, emu)  # 10 s of flood
    assert core.counters.garbage_datagrams == 10_000
    lines = [r for r in caplog.records if "not MAVLink" in r.getMessage()]
    assert 1 <= len(lines) <= 2  # one per WARNING_INTERVAL_S
    assert core.counters.warnings_suppressed == 10_000 - len(lines)


# -- the one control path -----------------------------------------------------------------------


def _real_core():
    from emulator.mission import builtin_mission
    from emulator.runtime import EmulatorCore
    from emulator.sim import RoverSim

    return EmulatorCore(RoverSim(mission=builtin_mission("patrol")), "rover1")


def test_mavlink_goes_through_the_emulator_core_handle_and_replaces_the_short():
    core, op = InjectCore(EMU_SYSID, KEY), Operator()
    emulator = _real_core()
    for ratio in (0.2, 0.4):
        (ack,) = _acks(core.datagram(op.inject(wheel=2, ratio=ratio, model=1), NOW_UNIX_S,
                                     emulator.handle))
        assert ack.result == mavlink2.MAV_RESULT_ACCEPTED
    faults = emulator.status().faults
    assert [(f.wheel, f.model.value, f.ratio) for f in faults] == [(2, "A", pytest.approx(0.4))]
    (ack,) = _acks(core.datagram(op.inject(wheel=0, failure_type=0), NOW_UNIX_S,
                                 emulator.handle))
    assert ack.result == mavlink2.MAV_RESULT_ACCEPTED and emulator.status().faults == ()


def test_unset_parameters_take_the_documented_defaults():
    from emulator.mavlink_inject import DEFAULT_DUTY, DEFAULT_MODEL, DEFAULT_PERIOD_S, DEFAULT_RATIO

    core, emu, op = InjectCore(EMU_SYSID, KEY), Emulator(), Operator()
    nan = float("nan")
    frame = op.frame(op.mav.command_long_encode(EMU_SYSID, 1, mavlink2.MAV_CMD_INJECT_FAILURE, 0,
                                                101, 4, 3, nan, nan, nan, nan))
    (ack,) = _acks(core.datagram(frame, NOW_UNIX_S, emu))
    assert ack.result == mavlink2.MAV_RESULT_ACCEPTED
    (request,) = emu.requests
    assert (request.wheel, request.model, request.ratio, request.ramp_s, request.period_s) == (
        3, DEFAULT_MODEL, DEFAULT_RATIO, 0.0, 0.0)
    core.datagram(op.inject(wheel=1, failure_type=7, ratio=0, model=0), NOW_UNIX_S, emu)
    intermittent = emu.requests[-1]
    assert (intermittent.period_s, intermittent.duty) == (DEFAULT_PERIOD_S, DEFAULT_DUTY)


@pytest.mark.parametrize("failure_type,name", [(1, "OFF"), (2, "STUCK"), (3, "GARBAGE"),
                                               (5, "SLOW"), (6, "DELAYED")])
def test_failure_types_without_a_winding_short_are_unsupported_by_name(failure_type, name):
    core, emu, op = InjectCore(EMU_SYSID, KEY), Emulator(), Operator()
    replies = core.datagram(op.inject(wheel=1, failure_type=failure_type), NOW_UNIX_S, emu)
    (ack,) = _acks(replies)
    assert ack.result == mavlink2.MAV_RESULT_UNSUPPORTED and emu.calls == []
    texts = [m.text for m in _parse(replies) if m.get_type() == "STATUSTEXT"]
    assert name in texts[0]


# -- looking like a vehicle: HEARTBEAT and SYS_FAILURE_EN ---------------------------------------


def test_param_requests_answer_sys_failure_en():
    import struct

    core, op = InjectCore(EMU_SYSID, KEY), Operator()
    read = op.frame(op.mav.param_request_read_encode(EMU_SYSID, 1, b"SYS_FAILURE_EN", -1))
    listing = op.frame(op.mav.param_request_list_encode(EMU_SYSID, 1))
    other = op.frame(op.mav.param_request_read_encode(EMU_SYSID, 1, b"BAT_CAPACITY", -1))
    for frame in (read, listing):
        (value,) = [m for m in _parse(core.datagram(frame, NOW_UNIX_S, Emulator()))
                    if m.get_type() == "PARAM_VALUE"]
        assert value.param_id == "SYS_FAILURE_EN"
        assert value.param_type == mavlink2.MAV_PARAM_TYPE_INT32
        assert struct.unpack("<i", struct.pack("<f", value.param_value))[0] == 1
        assert (value.param_count, value.param_index) == (1, 0)
    assert core.datagram(other, NOW_UNIX_S, Emulator()) == []


def test_heartbeat_is_a_ground_rover_from_component_1():
    (frame,) = InjectCore(EMU_SYSID, KEY).heartbeat(NOW_UNIX_S)
    (hb,) = _parse([frame])
    assert hb.get_type() == "HEARTBEAT"
    assert (hb.type, hb.autopilot) == (mavlink2.MAV_TYPE_GROUND_ROVER,
                                       mavlink2.MAV_AUTOPILOT_GENERIC)
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (EMU_SYSID, 1)
    assert SignatureGate(KEY).check(frame, NOW_UNIX_S) is SignatureVerdict.OK


def test_server_sends_heartbeats_only_to_authenticated_operators(tmp_path):
    import socket

    key_file = tmp_path / "emu.key"
    key_file.write_bytes(KEY)
    key_file.chmod(0o600)
    clock = [NOW_UNIX_S]
    with MavlinkInjectServer("udpin:127.0.0.1:0", key_file=key_file,
                             clock=lambda: clock[0]) as server, \
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as stranger, \
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as operator:
        for s in (stranger, operator):
            s.bind(("127.0.0.1", 0))
            s.settimeout(5.0)
        stranger.sendto(Operator(key=WRONG_KEY).inject(wheel=1), server.address)
        assert server.poll(Emulator(), timeout_s=5.0) == 1
        assert server.peers == ()
        hb = Operator().frame(Operator().mav.heartbeat_encode(6, 8, 0, 0, 4))
        operator.sendto(hb, server.address)
        assert server.poll(Emulator(), timeout_s=5.0) == 1
        assert server.peers == (operator.getsockname(),)
        (got,) = _parse([operator.recv(1024)])
        assert got.get_type() == "HEARTBEAT"
        clock[0] += 30.0  # the operator went quiet
        server.poll(Emulator())
        assert server.peers == ()


# -- replay protection across restarts ----------------------------------------------------------


def test_a_captured_command_is_refused_after_a_restart(tmp_path):
    import os
    import socket
    import stat

    from emulator.mavlink_inject import link_state_path

    key_file = tmp_path / "emu.key"
    key_file.write_bytes(KEY)
    key_file.chmod(0o600)
    captured = Operator(link_id=3).inject(wheel=2)
    results = []
    for _run in range(2):  # the same frame, before and after a restart
        emu = Emulator()
        with MavlinkInjectServer("udpin:127.0.0.1:0", key_file=key_file,
                                 clock=lambda: NOW_UNIX_S) as server, \
                socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as client:
            client.settimeout(0.2)
            client.sendto(captured, server.address)
            assert server.poll(emu, timeout_s=5.0) == 1
        results.append(len(emu.calls))
    assert results == [1, 0]
    state = link_state_path(key_file)
    assert stat.S_IMODE(os.stat(state).st_mode) == 0o600
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_link_state_round_trip_and_corrupt_file_is_refused(tmp_path):
    from emulator.mavlink_inject import link_state_from_json, link_state_path, link_state_to_json

    state = {(0, 255, 190): 123456789, (2, 1, 1): 5}
    assert link_state_from_json(link_state_to_json(state)) == state
    for bad in (b"{", b'{"links": [[1, 2, 3]]}', b'{"links": [[1, 2, 3, -1]]}', b"[]"):
        with pytest.raises(ValueError):
            link_state_from_json(bad)
    key_file = tmp_path / "emu.key"
    key_file.write_bytes(KEY)
    key_file.chmod(0o600)
    link_state_path(key_file).write_bytes(b"{broken")
    link_state_path(key_file).chmod(0o600)
    with pytest.raises(InjectConfigError, match="remove it to start afresh"):
        MavlinkInjectServer("udpin:127.0.0.1:0", key_file=key_file)


def test_key_file_readable_by_others_is_refused(tmp_path):
    key_file = tmp_path / "emu.key"
    key_file.write_bytes(KEY)
    key_file.chmod(0o644)
    with pytest.raises(InjectConfigError, match=f"chmod 600 {key_file}"):
        MavlinkInjectServer("udpin:127.0.0.1:0", key_file=key_file)
