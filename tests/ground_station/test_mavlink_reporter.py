"""SYS_STATUS propulsion health and ESC_TELEMETRY_1_TO_4: built by the reporter, packed into
memory and parsed back by pymavlink, and decoded by MAVProxy's own dialect over UDP loopback."""

from __future__ import annotations

import io

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as apm
from pymavlink.dialects.v20 import common as mavlink2

from ground_station.mavlink_messages import ALL_SENSOR_BITS, SysStatusSensor, register_esc_messages
from ground_station.mavlink_reporter import MavlinkReporter, ReporterConfig, WheelReport
from ground_station.mavlink_transport import MavlinkOutput
from protocols.alerts import AlertKind, AlertRecord, AlertState

register_esc_messages()
PROPULSION = int(SysStatusSensor.PROPULSION)
GEOFENCE = int(SysStatusSensor.GEOFENCE)


def _reporter() -> tuple[io.BytesIO, MavlinkReporter]:
    buf = io.BytesIO()
    return buf, MavlinkReporter(mavlink2.MAVLink(buf, srcSystem=5, srcComponent=1))


def _parse(messages: list, decoder_module=mavlink2) -> list:
    buf = io.BytesIO()
    enc = mavlink2.MAVLink(buf, srcSystem=5, srcComponent=1)
    for m in messages:
        enc.send(m)
    return decoder_module.MAVLink(None).parse_buffer(buf.getvalue()) or []


def _wheel(w: int, **kw: object) -> WheelReport:
    values: dict = dict(current_a=0.48, speed_rad_s=14.56, voltage_v=7.0)
    values.update(kw)
    return WheelReport(w, **values)


def _short(state: AlertState, wheel: int = 2) -> AlertRecord:
    return AlertRecord("rover1", wheel, AlertKind.SHORT_CIRCUIT, state, "B", 0.3, 10.0)


def _sys_status(reporter: MavlinkReporter, wheels: list[WheelReport] | None = None):
    wheels = [_wheel(w) for w in range(1, 5)] if wheels is None else wheels
    reporter._wheels = {r.wheel: r for r in wheels}
    (msg,) = _parse([reporter.sys_status()])
    return msg


def test_every_sensor_bit_is_healthy_including_the_geofence() -> None:
    _, rep = _reporter()
    msg = _sys_status(rep)
    assert msg.get_msgId() == 1
    assert msg.onboard_control_sensors_present == PROPULSION
    assert msg.onboard_control_sensors_enabled == PROPULSION
    assert msg.onboard_control_sensors_health == ALL_SENSOR_BITS
    assert msg.onboard_control_sensors_health & GEOFENCE
    assert ALL_SENSOR_BITS == 0x7FFFFFFF  # every sensor bit, not EXTENSION_USED
    assert msg.voltage_battery == 65535 and msg.current_battery == -1
    assert msg.battery_remaining == -1


def test_a_confirmed_short_clears_only_the_propulsion_bit_until_cleared() -> None:
    _, rep = _reporter()
    rep.on_alert(_short(AlertState.SUSPECTED))
    assert _sys_status(rep).onboard_control_sensors_health == ALL_SENSOR_BITS
    rep.on_alert(_short(AlertState.CONFIRMED))
    msg = _sys_status(rep)
    assert msg.onboard_control_sensors_health == ALL_SENSOR_BITS & ~PROPULSION
    assert msg.errors_count2 == 1 and msg.errors_count1 == 0
    rep.on_alert(_short(AlertState.CLEARED))
    assert _sys_status(rep).onboard_control_sensors_health == ALL_SENSOR_BITS


def test_a_wheel_report_alone_marks_propulsion_unhealthy() -> None:
    _, rep = _reporter()
    wheels = [_wheel(1), _wheel(2, short_state=AlertState.CONFIRMED)]
    assert _sys_status(rep, wheels).onboard_control_sensors_health & PROPULSION == 0


def test_telemetry_loss_is_not_a_propulsion_fault() -> None:
    _, rep = _reporter()
    rep.on_alert(AlertRecord("rover1", 3, AlertKind.TELEMETRY_LOST, AlertState.CONFIRMED,
                             None, None, 4.0))
    assert _sys_status(rep).onboard_control_sensors_health == ALL_SENSOR_BITS


def _mavproxy_fence_says(statuses: list) -> list[str]:
    """MAVProxy's fence module on a stream of SYS_STATUS (it starts out 'healthy')."""
    healthy, said = True, []
    for m in statuses:
        now = (m.onboard_control_sensors_health & GEOFENCE) == GEOFENCE
        if healthy and not now:
            said.append("fence breach")
        elif not healthy and now:
            said.append("fence OK")
        healthy = now
    return said


def test_mavproxy_never_hears_fence_breach_through_a_short() -> None:
    _, rep = _reporter()
    wheels = [_wheel(w) for w in range(1, 5)]
    statuses = []
    for k in range(40):
        if k == 10:
            rep.on_alert(_short(AlertState.CONFIRMED))
        if k == 30:
            rep.on_alert(_short(AlertState.CLEARED))
        statuses += [m for m in _parse(rep.tick(k * 0.5, wheels)) if m.get_msgId() == 1]
    assert len(statuses) == 20  # 1 Hz over 20 s
    assert _mavproxy_fence_says(statuses) == []
    assert any(not m.onboard_control_sensors_health & PROPULSION for m in statuses)


def test_esc_telemetry_fields_in_ardupilot_units() -> None:
    _, rep = _reporter()
    wheels = [_wheel(1, current_a=0.476, voltage_v=7.0, speed_rad_s=14.56, temperature_c=41.6),
              _wheel(2, current_a=-2.367, voltage_v=-6.5, speed_rad_s=-25.89),
              _wheel(3, online=False)]
    rep.tick(0.0, wheels)  # the reporter learns the wheels (and sends a first one)
    (msg,) = _parse([rep.esc_telemetry()])
    assert msg.get_msgId() == 11030
    assert list(msg.voltage) == [700, 650, 0, 0]  # cV, magnitude
    assert list(msg.current) == [48, 237, 0, 0]  # cA
    assert list(msg.rpm) == [139, 247, 0, 0]  # |rad/s| * 60 / 2 pi
    assert list(msg.temperature) == [42, 0, 0, 0]  # degC; unknown reads 0
    # tick(0.0) already sent one (count 1), esc_telemetry() above another (count 2)
    assert list(msg.count) == [2, 2, 0, 0]


def test_esc_telemetry_total_current_integrates_the_current() -> None:
    _, rep = _reporter()
    wheels = [_wheel(1, current_a=3.6), _wheel(2, current_a=-1.8)]
    last = None
    for t in np.arange(1001) * 0.01:  # 10 s at 100 Hz
        for m in _parse(rep.tick(float(t), wheels)):
            if m.get_msgId() == 11030:
                last = m
    assert last is not None
    assert list(last.totalcurrent) == [10, 5, 0, 0]  # 3.6 A * 10 s = 10 mAh


def test_esc_telemetry_and_sys_status_rates_over_ten_seconds() -> None:
    _, rep = _reporter()
    wheels = [_wheel(w) for w in range(1, 5)]
    seen: dict[int, int] = {1: 0, 11030: 0}
    for t in np.arange(1000) * 0.01:
        for m in rep.tick(float(t), wheels):
            if m.get_msgId() in seen:
                seen[m.get_msgId()] += 1
    assert seen == {1: 10, 11030: 100}
    _, off = _reporter()
    off = MavlinkReporter(off.mav, ReporterConfig(sys_status_period_s=None,
                                                  esc_telemetry_period_s=None))
    assert {m.get_msgId() for m in off.tick(0.0, wheels)} == {0, 290, 291}  # no residuals given


def test_esc_telemetry_is_the_ardupilot_definition() -> None:
    """Packed by our common-dialect encoder, decoded by ArduPilot's dialect (MAVProxy's)."""
    _, rep = _reporter()
    rep.tick(0.0, [_wheel(1)])
    (msg,) = _parse([rep.esc_telemetry()], apm)
    assert isinstance(msg, apm.MAVLink_esc_telemetry_1_to_4_message)
    assert msg.voltage[0] == 700


@pytest.fixture
def apm_receiver(monkeypatch):
    """A pymavlink ``udpin`` receiver on a free loopback port speaking ArduPilot's dialect."""
    from pymavlink import mavutil

    monkeypatch.delenv("MAVLINK20", raising=False)
    monkeypatch.setattr(mavutil, "mavlink", mavutil.mavlink)
    monkeypatch.setattr(mavutil, "current_dialect", mavutil.current_dialect)
    conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", dialect="ardupilotmega")
    try:
        yield conn
    finally:
        conn.close()


def test_end_to_end_sys_status_and_esc_telemetry_over_udp(apm_receiver) -> None:
    port = apm_receiver.port.getsockname()[1]
    with MavlinkOutput(f"udpout:127.0.0.1:{port}", system_id=7) as out:
        reporter = MavlinkReporter(out.mav)
        reporter.on_alert(_short(AlertState.CONFIRMED, wheel=4))
        wheels = [_wheel(w, speed_rad_s=-10.0 if w == 4 else 14.0) for w in range(1, 5)]
        got: dict[str, object] = {}
        for k in range(5):
            out.send(reporter.tick(k * 0.1, wheels))
        deadline = 50
        while len(got) < 2 and deadline:
            deadline -= 1
            m = apm_receiver.recv_match(type=["SYS_STATUS", "ESC_TELEMETRY_1_TO_4"],
                                        blocking=True, timeout=2)
            if m is None:
                break
            if m.get_srcSystem() == 7:
                got.setdefault(m.get_type(), m)
    status, telemetry = got.get("SYS_STATUS"), got.get("ESC_TELEMETRY_1_TO_4")
    assert status is not None and telemetry is not None
    assert status.onboard_control_sensors_health == ALL_SENSOR_BITS & ~PROPULSION
    assert status.errors_count4 == 1
    assert telemetry.rpm[3] == round(10.0 * 60 / (2 * 3.141592653589793))


def test_wheel_reports_of_a_snapshot_mark_lost_and_shorted_wheels() -> None:
    from ground_station.fdi import RoverFdi
    from ground_station.mavlink_reporter import wheel_reports

    fdi = RoverFdi("r")
    for k in range(50):
        fdi.on_sample(k * 0.01, 1, 0.4, 10.0, 5.1)
    fdi.on_tick(0.49 + 1.5)  # wheel 1 silent for 1.5 s: lost
    reports = wheel_reports(fdi.snapshot())
    assert [r.wheel for r in reports] == [1, 2, 3, 4]
    assert not reports[0].online and reports[0].current_a == 0.4
    assert not reports[1].online  # never heard
    assert all(r.short_state is None for r in reports)


def test_an_intermittent_short_says_so_in_its_statustext() -> None:
    from ground_station.mavlink_reporter import alert_text
    from protocols.alerts import AlertKind, AlertRecord, AlertState

    rec = AlertRecord("r", 2, AlertKind.SHORT_CIRCUIT, AlertState.UPDATED, "A", 0.2, 5.0,
                      pattern="intermittent", duty=0.4)
    assert alert_text(rec).startswith("W2 short circuit UPDATED model A 20% intermittent 40% ")
