"""MAVLink output: messages parsed back with pymavlink, rates over simulated time, chunking,
loopback-only URLs, and an end-to-end run over UDP on 127.0.0.1."""

from __future__ import annotations

import io
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink2
from pymavlink.generator import mavparse

import ground_station.mavlink_out as mo
from ground_station.mavlink_out import (
    MAX_TEXT_LEN,
    RATED_CURRENT_A,
    SEVERITY,
    STATUSTEXT_LEN,
    TEMPERATURE_UNKNOWN,
    EscFailure,
    LoopbackError,
    MavlinkOutput,
    MavlinkOutputError,
    MavlinkReporter,
    ReporterConfig,
    Severity,
    WheelReport,
    alert_text,
    check_url,
    register_esc_messages,
    statustext_chunks,
)
from protocols.alerts import AlertKind, AlertRecord, AlertState

SYSID = 17
register_esc_messages()


def _encoder(sysid: int = SYSID) -> tuple[io.BytesIO, mavlink2.MAVLink]:
    buf = io.BytesIO()
    return buf, mavlink2.MAVLink(buf, srcSystem=sysid, srcComponent=1)


def _roundtrip(messages: list, sysid: int = SYSID) -> list:
    """Pack with a fresh encoder into memory and parse back with an independent decoder."""
    buf, enc = _encoder(sysid)
    for m in messages:
        enc.send(m)
    return _parse(buf.getvalue())


def _parse(data: bytes) -> list:
    decoder = mavlink2.MAVLink(None)
    return decoder.parse_buffer(data) or []


def _record(
    wheel: int | None = 2,
    kind: AlertKind = AlertKind.SHORT_CIRCUIT,
    state: AlertState = AlertState.CONFIRMED,
    model: str | None = "B",
    ratio: float | None = 0.3,
    detail: str = "",
) -> AlertRecord:
    return AlertRecord("rover1", wheel, kind, state, model, ratio, 12.5, detail, 0)


def _healthy(wheel: int, **kw: object) -> WheelReport:
    values: dict = dict(current_a=0.48, speed_rad_s=14.56, voltage_v=7.0)
    values.update(kw)
    return WheelReport(wheel, **values)


def _by_id(messages: list, msg_id: int) -> list:
    return [m for m in messages if m.get_msgId() == msg_id]


# -- the pure core stays pure -----------------------------------------------------------------


def test_the_pure_core_loads_no_socket_or_clock():
    """Imported in a fresh interpreter, the reporter pulls in no transport."""
    import subprocess
    import sys

    code = ("import sys, ground_station.mavlink_reporter; "
            "print(sorted(m for m in ('pymavlink.mavutil', 'socket', 'zenoh', 'can') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "[]"


# -- HEARTBEAT ----------------------------------------------------------------------------------


def test_heartbeat_is_a_ground_rover_from_component_1_in_mavlink2():
    _, enc = _encoder()
    reporter = MavlinkReporter(enc)
    (hb,) = _roundtrip(_by_id(reporter.tick(0.0, [_healthy(w) for w in range(1, 5)]), 0))
    assert hb.type == mavlink2.MAV_TYPE_GROUND_ROVER
    assert hb.autopilot == mavlink2.MAV_AUTOPILOT_GENERIC
    assert hb.autopilot != mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.system_status == mavlink2.MAV_STATE_ACTIVE
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (SYSID, 1)
    assert hb.get_msgbuf()[0] == 0xFD  # MAVLink 2 magic


def test_every_frame_is_mavlink2():
    buf, enc = _encoder()
    reporter = MavlinkReporter(enc)
    for m in reporter.on_alert(_record(detail="x" * 120)) + reporter.tick(
        0.0, [_healthy(1, residual_v=0.1)]
    ):
        enc.send(m)
    parsed = _parse(buf.getvalue())
    assert {m.get_msgId() for m in parsed} == {0, 1, 253, 290, 291, 251, 11030}
    assert all(m.get_msgbuf()[0] == 0xFD for m in parsed)
    assert sum(len(m.get_msgbuf()) for m in parsed) == len(buf.getvalue())


def _status_after(reporter: MavlinkReporter, t: float, wheels=()) -> int:
    reporter._heartbeat.next_due_s = None  # force a heartbeat now
    (hb,) = _roundtrip(_by_id(reporter.tick(t, wheels), 0))
    return hb.system_status


def test_heartbeat_status_follows_confirmed_and_cleared_alerts():
    _, enc = _encoder()
    reporter = MavlinkReporter(enc)
    reporter.on_alert(_record(state=AlertState.SUSPECTED))
    assert _status_after(reporter, 0.0) == mavlink2.MAV_STATE_ACTIVE
    reporter.on_alert(_record(state=AlertState.CONFIRMED))
    assert _status_after(reporter, 1.0) == mavlink2.MAV_STATE_CRITICAL
    reporter.on_alert(_record(state=AlertState.CLEARED))
    assert _status_after(reporter, 2.0) == mavlink2.MAV_STATE_ACTIVE
    reporter.on_alert(_record(wheel=4, kind=AlertKind.TELEMETRY_LOST, model=None, ratio=None))
    assert _status_after(reporter, 3.0) == mavlink2.MAV_STATE_CRITICAL


def test_heartbeat_status_critical_from_wheel_report_alone():
    _, enc = _encoder()
    reporter = MavlinkReporter(enc)
    wheels = [_healthy(1), _healthy(2, short_state="confirmed", model="A", ratio=0.2)]
    assert _status_after(reporter, 0.0, wheels) == mavlink2.MAV_STATE_CRITICAL
    assert _status_after(reporter, 1.0, [_healthy(1), _healthy(2)]) == mavlink2.MAV_STATE_ACTIVE


def test_reporter_requires_component_1():
    with pytest.raises(ValueError, match="component"):
        MavlinkReporter(mavlink2.MAVLink(io.BytesIO(), srcSystem=1, srcComponent=190))


# -- STATUSTEXT ---------------------------------------------------------------------------------


def test_confirmed_short_is_critical_and_names_wheel_kind_model_and_delta():
    _, enc = _encoder()
    (msg,) = _roundtrip(MavlinkReporter(enc).on_alert(_record(wheel=2, model="B", ratio=0.3)))
    assert msg.get_msgId() == 253
    assert msg.severity == Severity.CRITICAL
    text = msg.text
    for words in ("W2", "short circuit", "CONFIRMED", "model B", "30%"):
        assert words in text
    assert (msg.id, msg.chunk_seq) == (0, 0)


@pytest.mark.parametrize(
    ("kind", "state", "pops_up"),
    [
        (AlertKind.SHORT_CIRCUIT, AlertState.SUSPECTED, False),
        (AlertKind.SHORT_CIRCUIT, AlertState.CONFIRMED, True),
        (AlertKind.SHORT_CIRCUIT, AlertState.CLEARED, False),
        (AlertKind.TELEMETRY_LOST, AlertState.CONFIRMED, True),
        (AlertKind.TELEMETRY_CORRUPT, AlertState.CONFIRMED, True),
    ],
)
def test_severity_reaches_qgc_popup_only_for_confirmed(kind, state, pops_up):
    _, enc = _encoder()
    (msg,) = _roundtrip(MavlinkReporter(enc).on_alert(_record(kind=kind, state=state)))
    assert (msg.severity <= mavlink2.MAV_SEVERITY_ERROR) is pops_up
    assert state.value.upper() in msg.text


def test_brief_severities():
    assert SEVERITY[AlertKind.SHORT_CIRCUIT, AlertState.SUSPECTED] is Severity.WARNING
    assert SEVERITY[AlertKind.SHORT_CIRCUIT, AlertState.CONFIRMED] is Severity.CRITICAL
    assert SEVERITY[AlertKind.SHORT_CIRCUIT, AlertState.CLEARED] is Severity.NOTICE
    assert SEVERITY[AlertKind.TELEMETRY_LOST, AlertState.CONFIRMED] in (
        Severity.ERROR, Severity.CRITICAL)
    assert set(SEVERITY) == {(k, s) for k in AlertKind for s in AlertState}


def test_rover_level_alert_without_model_or_ratio():
    text = alert_text(_record(wheel=None, kind=AlertKind.TELEMETRY_LOST, model=None, ratio=None))
    assert text.startswith("rover telemetry lost CONFIRMED")
    assert "model" not in text and "%" not in text


def test_long_text_is_chunked_with_id_and_chunk_seq():
    _, enc = _encoder()
    reporter = MavlinkReporter(enc)
    record = _record(detail="residual 0.42 V above 0.10 V for 0.50 s; isolated by the bank " * 2)
    first = _roundtrip(reporter.on_alert(record))
    second = _roundtrip(reporter.on_alert(record))
    full = alert_text(record)
    assert len(first) == math.ceil(len(full) / STATUSTEXT_LEN)
    assert [m.chunk_seq for m in first] == list(range(len(first)))
    assert len({m.id for m in first}) == 1 and first[0].id != 0
    assert second[0].id not in (0, first[0].id)  # a new logical message gets a new id
    assert "".join(m.text for m in first) == full
    assert all(len(m.text) <= STATUSTEXT_LEN for m in first)
    assert {m.severity for m in first} == {Severity.CRITICAL}


def test_exactly_full_last_chunk_is_followed_by_an_empty_terminator():
    chunks = statustext_chunks("a" * (2 * STATUSTEXT_LEN))
    assert chunks == ["a" * STATUSTEXT_LEN, "a" * STATUSTEXT_LEN, ""]
    assert statustext_chunks("b" * STATUSTEXT_LEN) == ["b" * STATUSTEXT_LEN]


@settings(deadline=None)  # a loaded machine is no failure
@given(st.text(alphabet=st.characters(min_codepoint=32, max_codepoint=126), max_size=MAX_TEXT_LEN))
def test_chunks_reassemble(text):
    chunks = statustext_chunks(text)
    assert "".join(chunks) == text
    assert all(len(c) <= STATUSTEXT_LEN for c in chunks)
    if len(chunks) > 1:
        assert len(chunks[-1]) < STATUSTEXT_LEN


@settings(deadline=None)  # a loaded machine is no failure
@given(st.text(max_size=400))
def test_any_detail_becomes_bounded_ascii(detail):
    text = alert_text(_record(detail=detail))
    assert len(text) <= MAX_TEXT_LEN
    assert all(32 <= ord(c) < 127 for c in text)
    _, enc = _encoder()
    parsed = _roundtrip(MavlinkReporter(enc).on_alert(_record(detail=detail)))
    assert "".join(m.text for m in parsed) == text


# -- rates over simulated time ------------------------------------------------------------------


def _counts(times: np.ndarray, config: ReporterConfig | None = None) -> dict[int, list[float]]:
    _, enc = _encoder()
    reporter = MavlinkReporter(enc, config)
    wheels = [_healthy(w, residual_v=0.01) for w in range(1, 5)]
    seen: dict[int, list[float]] = {0: [], 1: [], 251: [], 290: [], 291: [], 11030: []}
    for t in times:
        for m in reporter.tick(float(t), wheels):
            seen[m.get_msgId()].append(float(t))
    return seen


def test_rates_over_ten_seconds_of_100_hz_ticks():
    duration_s, dt_s = 10.0, 0.01
    times = np.arange(round(duration_s / dt_s)) * dt_s
    seen = _counts(times)
    c = ReporterConfig()
    assert len(seen[291]) == round(duration_s / c.esc_status_period_s)
    assert len(seen[290]) == round(duration_s / c.esc_info_period_s)
    assert len(seen[0]) == round(duration_s / c.heartbeat_period_s)
    assert len(seen[251]) == 4 * round(duration_s / c.residual_period_s)
    gaps = np.diff(seen[291])
    assert np.allclose(gaps, c.esc_status_period_s)


def test_rates_with_irregular_ticks():
    rng = np.random.default_rng(20240611)
    duration_s, max_dt_s = 10.0, 0.03
    times = np.cumsum(rng.uniform(0.002, max_dt_s, size=2000))
    times = times[times < duration_s]
    seen = _counts(times)
    c = ReporterConfig()
    for msg_id, period_s in ((291, c.esc_status_period_s), (290, c.esc_info_period_s),
                             (0, c.heartbeat_period_s)):
        assert abs(len(seen[msg_id]) - duration_s / period_s) <= 1
        gaps = np.diff(seen[msg_id])
        assert gaps.max() <= period_s + max_dt_s
        assert gaps.min() >= period_s - max_dt_s


def test_a_stall_does_not_burst_and_a_clock_reset_restarts():
    _, enc = _encoder()
    reporter = MavlinkReporter(enc)
    assert len(_by_id(reporter.tick(0.0), 291)) == 1
    assert len(_by_id(reporter.tick(5.0), 291)) == 1  # 5 s stall: one message, not fifty
    assert _by_id(reporter.tick(5.05), 291) == []
    assert len(_by_id(reporter.tick(0.0), 0)) == 1  # replay restarted at t = 0


def test_streams_can_be_turned_off():
    times = np.arange(100) * 0.01
    seen = _counts(times, ReporterConfig(esc_status_period_s=None, residual_period_s=None))
    assert seen[291] == [] and seen[251] == []
    assert seen[0] and seen[290]
    with pytest.raises(ValueError):
        ReporterConfig(heartbeat_period_s=0.0)


# -- ESC_STATUS / ESC_INFO / NAMED_VALUE_FLOAT ---------------------------------------------------


def test_esc_status_fields():
    _, enc = _encoder()
    reporter = MavlinkReporter(enc)
    wheels = [
        WheelReport(1, current_a=0.48, speed_rad_s=14.56, voltage_v=7.0),
        WheelReport(2, current_a=2.55, speed_rad_s=-21.66, voltage_v=-7.0),
        WheelReport(3, current_a=0.3, speed_rad_s=9.0, voltage_v=5.0, online=False),
    ]
    (msg,) = _roundtrip(_by_id(reporter.tick(12.345678, wheels), 291))
    assert msg.index == 0
    assert msg.time_usec == round(12.345678e6)
    for slot, w in enumerate(wheels[:2]):
        assert msg.rpm[slot] == round(w.speed_rad_s * 60 / (2 * math.pi))
        assert msg.voltage[slot] == pytest.approx(w.voltage_v, rel=1e-6)
        assert msg.current[slot] == pytest.approx(w.current_a, rel=1e-6)
    assert msg.rpm[1] < 0
    assert (msg.rpm[2], msg.voltage[2], msg.current[2]) == (0, 0.0, 0.0)  # offline
    assert (msg.rpm[3], msg.voltage[3], msg.current[3]) == (0, 0.0, 0.0)  # never reported


def test_esc_info_fields():
    _, enc = _encoder()
    reporter = MavlinkReporter(enc)
    reporter.on_alert(_record(wheel=2, state=AlertState.CONFIRMED))
    reporter.on_alert(_record(wheel=2, state=AlertState.CLEARED))
    reporter.on_alert(_record(wheel=2, state=AlertState.CONFIRMED))
    reporter.on_alert(_record(wheel=1, state=AlertState.SUSPECTED))
    over = RATED_CURRENT_A * 1.5
    wheels = [
        _healthy(1, short_state=AlertState.SUSPECTED, temperature_c=31.25),
        _healthy(2, short_state=AlertState.CONFIRMED, model="B", ratio=0.5, current_a=over),
        _healthy(3, online=False, temperature_c=40.0),
    ]
    (msg,) = _roundtrip(_by_id(reporter.tick(3.0, wheels), 290))
    assert msg.connection_type == 4  # CAN
    assert msg.count == 4
    assert msg.info == 0b0011  # wheels 1 and 2 online, 3 offline, 4 never heard
    assert msg.failure_flags[0] == 0  # suspected only: no failure yet
    assert msg.failure_flags[1] & EscFailure.GENERIC
    assert msg.failure_flags[1] & EscFailure.OVER_CURRENT
    assert msg.failure_flags[2] == msg.failure_flags[3] == 0
    assert list(msg.error_count) == [0, 2, 0, 0]
    assert msg.temperature[0] == round(31.25 * 100)
    assert msg.temperature[1] == TEMPERATURE_UNKNOWN
    assert msg.temperature[2] == TEMPERATURE_UNKNOWN  # offline: not supplied
    assert msg.time_usec == 3_000_000


def test_over_current_flag_is_independent_of_the_detector():
    _, enc = _encoder()
    reporter = MavlinkReporter(enc)
    wheels = [_healthy(1, current_a=-RATED_CURRENT_A * 2), _healthy(2, current_a=RATED_CURRENT_A)]
    (msg,) = _roundtrip(_by_id(reporter.tick(0.0, wheels), 290))
    assert msg.failure_flags[0] == EscFailure.OVER_CURRENT
    assert msg.failure_flags[1] == 0


def test_residuals_as_named_value_float():
    _, enc = _encoder()
    reporter = MavlinkReporter(enc)
    wheels = [_healthy(1, residual_v=0.125), _healthy(3, residual_v=-0.5), _healthy(4)]
    parsed = _roundtrip(_by_id(reporter.tick(2.5, wheels), 251))
    assert {m.name: m.value for m in parsed} == {"res_w1": 0.125, "res_w3": -0.5}
    assert all(len(m.name) <= 10 and m.time_boot_ms == 2500 for m in parsed)


def test_wheel_report_validation():
    with pytest.raises(ValueError):
        WheelReport(5, 0.0, 0.0, 0.0)
    with pytest.raises(ValueError):
        WheelReport(1, 0.0, 0.0, 0.0, short_state="cleared")
    with pytest.raises(ValueError):
        WheelReport(1, 0.0, 0.0, 0.0, model="C")
    assert WheelReport(1, 0, 0, 0, short_state="confirmed").short_state is AlertState.CONFIRMED
    _, enc = _encoder()
    with pytest.raises(ValueError, match="twice"):
        MavlinkReporter(enc).tick(0.0, [_healthy(1), _healthy(1)])


def test_rpm_and_temperature_conversions_clamp():
    assert mo.rpm_from_rad_s(2 * math.pi) == 60
    assert mo.rpm_from_rad_s(-math.pi) == -30
    assert mo.rpm_from_rad_s(float("nan")) == 0
    assert mo.rpm_from_rad_s(1e12) == 2**31 - 1
    assert mo.temperature_cdeg(None) == TEMPERATURE_UNKNOWN
    assert mo.temperature_cdeg(1e6) < TEMPERATURE_UNKNOWN


# -- the hand-written ESC messages match the upstream definitions ------------------------------

_UPSTREAM_XML = """<?xml version="1.0"?>
<mavlink><version>3</version><dialect>0</dialect><messages>
<message id="290" name="ESC_INFO"><description>d</description>
<field type="uint8_t" name="index" instance="true">d</field>
<field type="uint64_t" name="time_usec" units="us">d</field>
<field type="uint16_t" name="counter">d</field>
<field type="uint8_t" name="count">d</field>
<field type="uint8_t" name="connection_type">d</field>
<field type="uint8_t" name="info">d</field>
<field type="uint16_t[4]" name="failure_flags">d</field>
<field type="uint32_t[4]" name="error_count">d</field>
<field type="int16_t[4]" name="temperature" units="cdegC">d</field>
</message>
<message id="291" name="ESC_STATUS"><description>d</description>
<field type="uint8_t" name="index" instance="true">d</field>
<field type="uint64_t" name="time_usec" units="us">d</field>
<field type="int32_t[4]" name="rpm" units="rpm">d</field>
<field type="float[4]" name="voltage" units="V">d</field>
<field type="float[4]" name="current" units="A">d</field>
</message></messages></mavlink>
"""


def test_esc_messages_match_pymavlink_generator(tmp_path):
    xml = tmp_path / "esc.xml"
    xml.write_text(_UPSTREAM_XML)
    parsed = {m.id: m for m in mavparse.MAVXML(str(xml), mavparse.PROTOCOL_2_0).message}
    for cls in (mo.MAVLink_esc_info_message, mo.MAVLink_esc_status_message):
        spec = parsed[cls.id]
        assert cls.msgname == spec.name
        assert cls.crc_extra == spec.crc_extra
        assert cls.unpacker.size == spec.wire_length
        assert cls.fieldnames == spec.fieldnames
        assert cls.ordered_fieldnames == [f.name for f in spec.ordered_fields]
    assert mavlink2.mavlink_map[290] is mo.MAVLink_esc_info_message
    assert mavlink2.mavlink_map[291] is mo.MAVLink_esc_status_message


_u16 = st.integers(0, 2**16 - 1)


@settings(deadline=None)  # a loaded machine is no failure
@given(
    st.integers(0, 2**64 - 1), _u16, st.integers(0, 255),
    st.lists(_u16, min_size=4, max_size=4),
    st.lists(st.integers(0, 2**32 - 1), min_size=4, max_size=4),
    st.lists(st.integers(-(2**15), 2**15 - 1), min_size=4, max_size=4),
)
def test_esc_info_roundtrip(time_usec, counter, info, flags, errors, temps):
    msg = mo.MAVLink_esc_info_message(0, time_usec, counter, 4, 4, info, flags, errors, temps)
    (back,) = _roundtrip([msg])
    assert (back.time_usec, back.counter, back.info) == (time_usec, counter, info)
    assert (list(back.failure_flags), list(back.error_count), list(back.temperature)) == (
        flags, errors, temps)


@settings(deadline=None)  # a loaded machine is no failure
@given(
    st.lists(st.integers(-(2**31), 2**31 - 1), min_size=4, max_size=4),
    st.lists(st.floats(-1e6, 1e6, width=32), min_size=4, max_size=4),
)
def test_esc_status_roundtrip(rpm, values):
    msg = mo.MAVLink_esc_status_message(0, 123, rpm, values, values[::-1])
    (back,) = _roundtrip([msg])
    assert list(back.rpm) == rpm
    assert list(back.voltage) == values and list(back.current) == values[::-1]


# -- URLs: loopback only ----------------------------------------------------------------------


@pytest.mark.parametrize(
    "url",
    ["udpout:127.0.0.1:14550", "udpout:localhost:14550", "udpin:127.0.0.1:0",
     "tcp:127.0.0.1:5760", "udp:127.3.2.1:14550"],
)
def test_loopback_urls_accepted(url):
    scheme, host, _ = check_url(url)
    assert scheme == url.split(":")[0] and host == url.split(":")[1]


@pytest.mark.parametrize(
    "url",
    ["udpout:192.168.1.20:14550", "udpout:10.0.0.1:14550", "udpin:0.0.0.0:14550",
     "tcp:8.8.8.8:5760", "udpout:gcs.example.com:14550", "udpbcast:255.255.255.255:14550",
     "mcast:239.255.145.50:14550"],
)
def test_non_loopback_urls_refused_unless_allowed(url):
    with pytest.raises(LoopbackError, match="allow"):
        check_url(url)
    with pytest.raises(LoopbackError):
        MavlinkOutput(url)
    check_url(url, allow_remote=True)


@pytest.mark.parametrize(
    "url", ["/dev/ttyUSB0", "udpout:127.0.0.1", "udpout:127.0.0.1:99999", "file.tlog"]
)
def test_malformed_or_unsupported_urls_refused(url):
    with pytest.raises(MavlinkOutputError):
        check_url(url, allow_remote=True)


def test_default_url_is_loopback_gcs_port():
    assert check_url(mo.DEFAULT_URL) == ("udpout", "127.0.0.1", 14550)


# -- end to end over UDP on 127.0.0.1 ---------------------------------------------------------


@pytest.fixture
def receiver(monkeypatch):
    """A plain pymavlink ``udpin`` receiver on a free loopback port, as MAVProxy would run.

    mavutil switches its global dialect to MAVLink 2 (and sets MAVLINK20 in the environment)
    when the first v2 frame arrives; the monkeypatches undo that after the test.
    """
    from pymavlink import mavutil

    monkeypatch.delenv("MAVLINK20", raising=False)
    monkeypatch.setattr(mavutil, "mavlink", mavutil.mavlink)
    monkeypatch.setattr(mavutil, "current_dialect", mavutil.current_dialect)
    conn = mavutil.mavlink_connection("udpin:127.0.0.1:0")
    try:
        yield conn
    finally:
        conn.close()


def test_end_to_end_critical_statustext_over_udp(receiver):
    port = receiver.port.getsockname()[1]
    with MavlinkOutput(f"udpout:127.0.0.1:{port}", system_id=42) as out:
        reporter = MavlinkReporter(out.mav)
        out.send(reporter.tick(0.0, [_healthy(w) for w in range(1, 5)]))
        out.send(reporter.on_alert(_record(wheel=3, model="A", ratio=0.1)))
        msg = receiver.recv_match(type="STATUSTEXT", blocking=True, timeout=5)
        hb = receiver.messages.get("HEARTBEAT")
    assert msg is not None
    assert msg.severity == mavlink2.MAV_SEVERITY_CRITICAL
    assert "W3" in msg.text and "CONFIRMED" in msg.text
    assert (msg.get_srcSystem(), msg.get_srcComponent()) == (42, 1)
    assert msg.get_msgbuf()[0] == 0xFD
    assert hb is not None and hb.type == mavlink2.MAV_TYPE_GROUND_ROVER


def test_end_to_end_esc_status_decodes_after_registration(receiver):
    from pymavlink import mavutil

    port = receiver.port.getsockname()[1]
    with MavlinkOutput(f"udpout:127.0.0.1:{port}", system_id=3) as out:
        reporter = MavlinkReporter(out.mav)
        out.send(reporter.tick(0.0, [_healthy(1, speed_rad_s=-10.0)]))
        first = receiver.recv_match(blocking=True, timeout=5)  # switches receiver to v2
        assert first is not None and first.get_type() == "HEARTBEAT"
        register_esc_messages(mavutil.mavlink)
        out.send(reporter.tick(0.1, [_healthy(1, speed_rad_s=-10.0)]))
        msg = receiver.recv_match(type="ESC_STATUS", blocking=True, timeout=5)
    assert msg is not None
    assert msg.rpm[0] == round(-10.0 * 60 / (2 * math.pi))


def test_output_close_twice_and_send_after_close():
    out = MavlinkOutput("udpout:127.0.0.1:9")  # discard port: nothing listens, nothing leaves
    out.close()
    out.close()
    assert out.closed
    with pytest.raises(MavlinkOutputError, match="closed"):
        out.send([])


def test_output_encodes_mavlink2_whatever_the_environment(monkeypatch):
    monkeypatch.delenv("MAVLINK20", raising=False)
    with MavlinkOutput("udpout:127.0.0.1:9", system_id=9) as out:
        msg = MavlinkReporter(out.mav).heartbeat()
        frame = msg.pack(out.mav)
    assert frame[0] == 0xFD
    (back,) = _parse(frame)
    assert back.get_srcSystem() == 9
