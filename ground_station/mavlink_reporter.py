"""MAVLink reporting of wheel health, the pure core: alerts and wheel reports in, messages out.

:class:`MavlinkReporter` turns alert transitions (:class:`AlertRecord`) into STATUSTEXT (253),
and periodic ticks with per-wheel telemetry (:class:`WheelReport`) into HEARTBEAT (0) and
SYS_STATUS (1) at 1 Hz, ESC_STATUS (291) and ESC_TELEMETRY_1_TO_4 (11030) at 10 Hz, ESC_INFO
(290) at 1 Hz and NAMED_VALUE_FLOAT (251) residuals at 1 Hz. Time comes in as an argument;
nothing here opens a socket or reads a clock. Messages are pymavlink message objects; packing
(sequence numbers, signing) happens when the encoder sends them
(:class:`~ground_station.mavlink_transport.MavlinkOutput`). Mappings are in ``docs/mavlink.md``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mavlink2
from pymavlink.dialects.v20.common import MAVLink
from pymavlink.dialects.v20.common import MAVLink_message as Message

from ground_station.mavlink_messages import (
    ALL_SENSOR_BITS,
    ESC_CONNECTION_TYPE_CAN,
    STATUSTEXT_LEN,
    TEMPERATURE_UNKNOWN,
    EscFailure,
    MAVLink_esc_info_message,
    MAVLink_esc_status_message,
    MAVLink_esc_telemetry_1_to_4_message,
    Severity,
    SysStatusSensor,
)
from protocols.alerts import AlertKind, AlertRecord, AlertState
from protocols.motor import TABLE_I, NominalMotor

if TYPE_CHECKING:  # pragma: no cover - typing only
    from ground_station.fdi import RoverSnapshot

#: QGroundControl shows a vehicle only if its heartbeat comes from component 1.
COMPONENT_ID = 1
N_WHEELS = 4
#: longest operator text sent; longer texts are cut (4 chunks of 50).
MAX_TEXT_LEN = 4 * STATUSTEXT_LEN
#: Rated current of the nominal motor (Table I, :data:`protocols.motor.TABLE_I`).
RATED_CURRENT_A = TABLE_I.rated_current_a
RAD_S_TO_RPM = 60.0 / (2.0 * math.pi)
_INT32_MIN, _INT32_MAX = -(2**31), 2**31 - 1
_INT16_MIN = -(2**15)
_UINT16_MAX = 2**16 - 1
#: slack on "is a periodic message due": keeps k * 0.01 s ticks on a 0.1 s grid.
_DUE_SLACK_S = 1e-6

#: Alert transition -> STATUSTEXT severity. A confirmed winding short is CRITICAL (it can
#: burn further and the rover must stop or drop the wheel); confirmed telemetry loss or
#: corruption is ERROR: QGroundControl still pops it up, but it may be the link, not the motor.
_CONFIRMED_SEVERITY: dict[AlertKind, Severity] = {AlertKind.SHORT_CIRCUIT: Severity.CRITICAL}
_STATE_SEVERITY: dict[AlertState, Severity] = {
    AlertState.SUSPECTED: Severity.WARNING, AlertState.CLEARED: Severity.NOTICE}
#: Every (kind, state): an update of a confirmed alert keeps the confirmed severity.
SEVERITY: dict[tuple[AlertKind, AlertState], Severity] = {
    (kind, state): _STATE_SEVERITY.get(state, _CONFIRMED_SEVERITY.get(kind, Severity.ERROR))
    for kind in AlertKind for state in AlertState
}

#: Confirmed alerts of these kinds put the HEARTBEAT in MAV_STATE_CRITICAL until cleared.
CRITICAL_KINDS = frozenset({AlertKind.SHORT_CIRCUIT, AlertKind.TELEMETRY_LOST})


# --------------------------------------------------------------------------------------------
# Values in, messages out.


@dataclass(frozen=True)
class WheelReport:
    """The monitor's latest view of one wheel, as given to :meth:`MavlinkReporter.tick`.

    ``wheel`` 1-4; ``current_a`` A; ``speed_rad_s`` rad/s (signed); ``voltage_v`` V (armature);
    ``online`` False once its telemetry is lost; ``short_state`` ``None``,
    ``AlertState.SUSPECTED`` or ``AlertState.CONFIRMED`` (the strings ``"suspected"`` /
    ``"confirmed"`` are accepted); ``model`` ``"A"``/``"B"``/``None``; ``ratio`` estimated
    shorted fraction delta; ``residual_v`` detector residual in V; ``temperature_c`` winding
    temperature in °C if known.
    """

    wheel: int
    current_a: float
    speed_rad_s: float
    voltage_v: float
    online: bool = True
    short_state: AlertState | None = None
    model: str | None = None
    ratio: float | None = None
    residual_v: float | None = None
    temperature_c: float | None = None

    def __post_init__(self) -> None:
        if self.wheel not in range(1, N_WHEELS + 1):
            raise ValueError(f"wheel must be 1-{N_WHEELS}, got {self.wheel!r}")
        state = self.short_state
        if isinstance(state, str):
            state = AlertState(state)
            object.__setattr__(self, "short_state", state)
        if state not in (None, AlertState.SUSPECTED, AlertState.CONFIRMED):
            raise ValueError(f"short_state must be None, suspected or confirmed, got {state!r}")
        if self.model not in (None, "A", "B"):
            raise ValueError(f"model must be 'A', 'B' or None, got {self.model!r}")


def wheel_reports(snap: RoverSnapshot) -> list[WheelReport]:
    """The MAVLink view of every wheel of a :class:`~ground_station.fdi.RoverSnapshot`."""
    open_states = (AlertState.SUSPECTED, AlertState.CONFIRMED)
    return [
        WheelReport(
            wheel=w.wheel, current_a=w.current_a or 0.0, speed_rad_s=w.speed_rad_s or 0.0,
            voltage_v=w.voltage_v or 0.0,
            online=w.frames > 0 and w.lost_state not in open_states,
            short_state=w.short_state if w.short_state in open_states else None,
            model=None if w.model is None else w.model.value, ratio=w.ratio,
            residual_v=w.residual_v, temperature_c=w.temperature_c)
        for w in snap.wheels]


@dataclass(frozen=True)
class ReporterConfig:
    """Stream periods in seconds (``None`` turns a stream off) and flag thresholds."""

    heartbeat_period_s: float = 1.0
    esc_status_period_s: float | None = 0.1
    esc_info_period_s: float | None = 1.0
    residual_period_s: float | None = 1.0
    sys_status_period_s: float | None = 1.0
    esc_telemetry_period_s: float | None = 0.1
    #: |current| above this sets ESC_FAILURE_OVER_CURRENT (paper Table I rated current).
    rated_current_a: float = RATED_CURRENT_A

    def __post_init__(self) -> None:
        for name in ("heartbeat_period_s", "esc_status_period_s", "esc_info_period_s",
                     "residual_period_s", "sys_status_period_s", "esc_telemetry_period_s"):
            value = getattr(self, name)
            if value is None and name == "heartbeat_period_s":
                raise ValueError("the heartbeat cannot be turned off")
            if value is not None and not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number of seconds, got {value!r}")


def alert_text(record: AlertRecord) -> str:
    """Plain words for one transition, e.g. ``W2 short circuit CONFIRMED model B 30%``.

    The record's ``detail`` follows after ``"; "``. ASCII only, at most :data:`MAX_TEXT_LEN`.
    """
    where = f"W{record.wheel}" if record.wheel is not None else "rover"
    words = [where, record.kind.value.replace("_", " "), record.state.value.upper()]
    if record.model is not None:
        words.append(f"model {record.model}")
    if record.ratio is not None:
        words.append(f"{record.ratio * 100:.0f}%")
    if record.pattern == "intermittent":
        words.append("intermittent" if record.duty is None
                     else f"intermittent {record.duty * 100:.0f}% of the time")
    text = " ".join(words)
    detail = " ".join(record.detail.split())
    if detail:
        text += "; " + detail
    return _clean_text(text)


def _clean_text(text: str) -> str:
    ascii_text = "".join(c if 32 <= ord(c) < 127 else "?" for c in text)
    if len(ascii_text) > MAX_TEXT_LEN:
        ascii_text = ascii_text[: MAX_TEXT_LEN - 3] + "..."
    return ascii_text


def statustext_chunks(text: str) -> list[str]:
    """Split ``text`` into STATUSTEXT chunks of at most 50 characters.

    A text that fits is one chunk. A longer one is cut every 50 characters; if its last chunk
    is exactly full, an empty chunk follows, because receivers take a chunk shorter than 50
    (a NUL in ``text``) as the end of the sequence.
    """
    if len(text) <= STATUSTEXT_LEN:
        return [text]
    chunks = [text[i : i + STATUSTEXT_LEN] for i in range(0, len(text), STATUSTEXT_LEN)]
    if len(chunks[-1]) == STATUSTEXT_LEN:
        chunks.append("")
    return chunks


def rpm_from_rad_s(speed_rad_s: float) -> int:
    """Shaft speed in rad/s -> signed int32 rpm (``x * 60 / 2pi``, rounded, clamped; NaN -> 0)."""
    if not math.isfinite(speed_rad_s):
        return 0
    return max(_INT32_MIN, min(_INT32_MAX, round(speed_rad_s * RAD_S_TO_RPM)))


def temperature_cdeg(temperature_c: float | None) -> int:
    """°C -> int16 cdegC; unknown (``None``/NaN) -> :data:`TEMPERATURE_UNKNOWN` (INT16_MAX)."""
    if temperature_c is None or not math.isfinite(temperature_c):
        return TEMPERATURE_UNKNOWN
    return max(_INT16_MIN, min(TEMPERATURE_UNKNOWN - 1, round(temperature_c * 100.0)))


def failure_flags(report: WheelReport | None, rated_current_a: float = RATED_CURRENT_A) -> int:
    """ESC_FAILURE_FLAGS for one wheel.

    A confirmed short sets GENERIC (no ESC_FAILURE bit means "winding short"; suspected sets
    nothing). OVER_CURRENT is set whenever the measured |current| exceeds the rated current,
    fault or not: that is what Model B shorts do (2.4 A at delta 0.5). An offline wheel reports
    no flags; its ``info`` bit is cleared instead.
    """
    flags = int(EscFailure.NONE)
    if report is None or not report.online:
        return flags
    if report.short_state is AlertState.CONFIRMED:
        flags |= EscFailure.GENERIC
    if math.isfinite(report.current_a) and abs(report.current_a) > rated_current_a:
        flags |= EscFailure.OVER_CURRENT
    return flags


def _finite_or_zero(x: float) -> float:
    return float(x) if math.isfinite(x) else 0.0


@dataclass
class _Stream:
    """A periodic message: due at the first tick, then every ``period_s`` on a fixed grid."""

    period_s: float
    next_due_s: float | None = None

    def due(self, now_s: float) -> bool:
        if self.next_due_s is None or now_s < self.next_due_s - self.period_s - _DUE_SLACK_S:
            # first tick, or the clock went back (a replay restarted): start over
            self.next_due_s = now_s + self.period_s
            return True
        if now_s + _DUE_SLACK_S < self.next_due_s:
            return False
        self.next_due_s += self.period_s
        if self.next_due_s <= now_s:
            # missed more than one period (a stall): resume from now, no burst
            self.next_due_s = now_s + self.period_s
        return True


@dataclass
class _Health:
    """Alerts currently confirmed, per (wheel, kind), and confirmed counts per wheel."""

    confirmed: set[tuple[int | None, AlertKind]] = field(default_factory=set)
    error_count: dict[int, int] = field(default_factory=dict)


class MavlinkReporter:
    """Pure core: alert transitions and wheel telemetry -> MAVLink 2 messages.

    Parameters
    ----------
    mav
        A ``pymavlink.dialects.v20.common.MAVLink`` encoder with ``srcSystem`` (the rover's
        system id) and ``srcComponent`` 1. The reporter only builds messages with it; whoever
        sends them packs them with the same encoder (sequence numbers, signing).
    config
        Stream periods and thresholds.

    :meth:`on_alert` returns the STATUSTEXT chunks for one transition; :meth:`tick` returns the
    periodic messages due at ``now_s``. Call ``tick`` often (every telemetry frame, or at least
    at 20 Hz) with one clock, in seconds, that never runs faster than real time: monotonic time
    live, telemetry time in a replay. The same inputs give the same messages.
    """

    def __init__(self, mav: MAVLink, config: ReporterConfig | None = None) -> None:
        if mav.srcComponent != COMPONENT_ID:
            raise ValueError(f"the encoder must use component id {COMPONENT_ID} (QGroundControl)")
        if not 1 <= mav.srcSystem <= 255:
            raise ValueError(f"system id must be 1-255, got {mav.srcSystem}")
        self.mav = mav
        self.config = config or ReporterConfig()
        c = self.config
        self._heartbeat = _Stream(c.heartbeat_period_s)
        self._esc_status = None if c.esc_status_period_s is None else _Stream(c.esc_status_period_s)
        self._esc_info = None if c.esc_info_period_s is None else _Stream(c.esc_info_period_s)
        self._residual = None if c.residual_period_s is None else _Stream(c.residual_period_s)
        self._sys_status = _stream(c.sys_status_period_s)
        self._esc_telemetry = _stream(c.esc_telemetry_period_s)
        self._charge_mah = [0.0] * N_WHEELS  # ESC_TELEMETRY totalcurrent, integrated |I|
        self._telemetry_count = [0] * N_WHEELS
        self._last_tick_s: float | None = None
        self._health = _Health()
        self._wheels: dict[int, WheelReport] = {}
        self._text_id = 0
        self._ticks = 0

    # -- health -------------------------------------------------------------------------------

    @property
    def system_status(self) -> int:
        """MAV_STATE_CRITICAL while a short or a telemetry loss is confirmed, else ACTIVE."""
        critical = any(kind in CRITICAL_KINDS for _, kind in self._health.confirmed)
        critical = critical or any(
            r.short_state is AlertState.CONFIRMED for r in self._wheels.values()
        )
        return mavlink2.MAV_STATE_CRITICAL if critical else mavlink2.MAV_STATE_ACTIVE

    def error_count(self, wheel: int) -> int:
        """Confirmed alerts (any kind) seen for ``wheel`` since start."""
        return self._health.error_count.get(wheel, 0)

    # -- alerts -------------------------------------------------------------------------------

    def on_alert(self, record: AlertRecord) -> list[Message]:
        """STATUSTEXT message(s) for one alert transition; updates the health state."""
        key = (record.wheel, record.kind)
        if record.state is AlertState.CONFIRMED:
            self._health.confirmed.add(key)
            if record.wheel is not None:
                self._health.error_count[record.wheel] = self.error_count(record.wheel) + 1
        elif record.state is AlertState.CLEARED:
            self._health.confirmed.discard(key)
        return self.statustext(alert_text(record), SEVERITY[(record.kind, record.state)])

    def statustext(self, text: str, severity: Severity) -> list[Message]:
        """STATUSTEXT message(s) for any operator text, chunked with ``id``/``chunk_seq``."""
        chunks = statustext_chunks(_clean_text(text))
        if len(chunks) == 1:
            return [self.mav.statustext_encode(severity, chunks[0].encode("ascii"))]
        self._text_id = self._text_id % 0xFFFF + 1  # 1..65535; 0 means "not chunked"
        return [
            self.mav.statustext_encode(severity, chunk.encode("ascii"), self._text_id, seq)
            for seq, chunk in enumerate(chunks)
        ]

    # -- periodic -----------------------------------------------------------------------------

    def tick(self, now_s: float, wheels: Sequence[WheelReport] = ()) -> list[Message]:
        """Messages due at ``now_s`` given the latest report of each wheel.

        Wheels missing from ``wheels`` are reported offline. Order: HEARTBEAT, SYS_STATUS,
        ESC_STATUS, ESC_TELEMETRY_1_TO_4, ESC_INFO, NAMED_VALUE_FLOAT.
        """
        if not math.isfinite(now_s):
            raise ValueError("now_s must be finite")
        latest: dict[int, WheelReport] = {}
        for report in wheels:
            if report.wheel in latest:
                raise ValueError(f"wheel {report.wheel} reported twice")
            latest[report.wheel] = report
        self._wheels = latest
        self._ticks += 1
        self._integrate_charge(now_s)
        out: list[Message] = []
        if self._heartbeat.due(now_s):
            out.append(self.heartbeat())
        if self._sys_status is not None and self._sys_status.due(now_s):
            out.append(self.sys_status())
        if self._esc_status is not None and self._esc_status.due(now_s):
            out.append(self.esc_status(now_s))
        if self._esc_telemetry is not None and self._esc_telemetry.due(now_s):
            out.append(self.esc_telemetry())
        if self._esc_info is not None and self._esc_info.due(now_s):
            out.append(self.esc_info(now_s))
        if self._residual is not None and self._residual.due(now_s):
            out.extend(self.residuals(now_s))
        return out

    def heartbeat(self) -> Message:
        """HEARTBEAT: ground rover, generic autopilot, status from :attr:`system_status`."""
        return self.mav.heartbeat_encode(
            mavlink2.MAV_TYPE_GROUND_ROVER,
            mavlink2.MAV_AUTOPILOT_GENERIC,
            0,
            0,
            self.system_status,
        )

    @property
    def propulsion_healthy(self) -> bool:
        """False while a short circuit is confirmed on any wheel (alerts or wheel reports)."""
        if any(kind is AlertKind.SHORT_CIRCUIT for _, kind in self._health.confirmed):
            return False
        return not any(r.short_state is AlertState.CONFIRMED for r in self._wheels.values())

    def sys_status(self) -> Message:
        """SYS_STATUS: propulsion present and enabled; its health bit cleared for a short.

        Every other MAV_SYS_STATUS_SENSOR health bit is set, the geofence's included: MAVProxy
        says "fence breach" for a SYS_STATUS whose health lacks that bit, whatever is present.
        Battery values read "not measured"; ``errors_count1..4`` are the confirmed alerts of
        wheels 1-4.
        """
        propulsion = int(SysStatusSensor.PROPULSION)
        health = ALL_SENSOR_BITS if self.propulsion_healthy else ALL_SENSOR_BITS & ~propulsion
        errors = [min(self.error_count(w), _UINT16_MAX) for w in range(1, N_WHEELS + 1)]
        return self.mav.sys_status_encode(
            propulsion, propulsion, health,
            0,  # load, per mille
            _UINT16_MAX,  # voltage_battery: not sent
            -1,  # current_battery: not measured
            -1,  # battery_remaining: not estimated
            0, 0,  # drop_rate_comm, errors_comm
            *errors,
        )

    def _integrate_charge(self, now_s: float) -> None:
        """Add |I| dt of each online wheel to its charge (mAh); a stall or reset adds none."""
        last, self._last_tick_s = self._last_tick_s, now_s
        if last is None or not 0.0 < now_s - last <= 1.0:
            return
        dt_s = now_s - last
        for i, r in enumerate(self._slots()):
            if r is not None and r.online and math.isfinite(r.current_a):
                self._charge_mah[i] += abs(r.current_a) * dt_s / 3.6  # A s -> mAh

    def esc_telemetry(self) -> Message:
        """ESC_TELEMETRY_1_TO_4 (ArduPilot): degC, cV, cA, mAh, rpm and a count per wheel.

        The fields are unsigned: voltage, current and rpm are magnitudes (a wheel turning
        backwards reads positive rpm; ESC_STATUS keeps the sign). Unknown temperature reads 0.
        ``count`` is the number of these messages that found the wheel online (wraps at 65536).
        """
        slots = [r if r is not None and r.online else None for r in self._slots()]
        for i, r in enumerate(slots):
            if r is not None:
                self._telemetry_count[i] = (self._telemetry_count[i] + 1) & _UINT16_MAX
        return MAVLink_esc_telemetry_1_to_4_message(
            temperature=[0 if r is None else _clamp(r.temperature_c, 1.0, 255) for r in slots],
            voltage=[0 if r is None else _clamp(r.voltage_v, 100.0, _UINT16_MAX) for r in slots],
            current=[0 if r is None else _clamp(r.current_a, 100.0, _UINT16_MAX) for r in slots],
            totalcurrent=[min(_UINT16_MAX, round(q)) for q in self._charge_mah],
            rpm=[0 if r is None else min(_UINT16_MAX, abs(rpm_from_rad_s(r.speed_rad_s)))
                 for r in slots],
            count=list(self._telemetry_count),
        )

    def _slots(self) -> list[WheelReport | None]:
        return [self._wheels.get(w) for w in range(1, N_WHEELS + 1)]

    def esc_status(self, now_s: float) -> Message:
        """ESC_STATUS: rpm, voltage V and current A of wheels 1-4 (offline wheels read 0)."""
        slots = [r if r is not None and r.online else None for r in self._slots()]
        return MAVLink_esc_status_message(
            index=0,
            time_usec=_usec(now_s),
            rpm=[0 if r is None else rpm_from_rad_s(r.speed_rad_s) for r in slots],
            voltage=[0.0 if r is None else _finite_or_zero(r.voltage_v) for r in slots],
            current=[0.0 if r is None else _finite_or_zero(r.current_a) for r in slots],
        )

    def esc_info(self, now_s: float) -> Message:
        """ESC_INFO: CAN, online bits, failure flags, confirmed-alert counts, cdegC."""
        slots = self._slots()
        online = 0
        for i, r in enumerate(slots):
            if r is not None and r.online:
                online |= 1 << i
        return MAVLink_esc_info_message(
            index=0,
            time_usec=_usec(now_s),
            counter=self._ticks & 0xFFFF,
            count=N_WHEELS,
            connection_type=ESC_CONNECTION_TYPE_CAN,
            info=online,
            failure_flags=[failure_flags(r, self.config.rated_current_a) for r in slots],
            error_count=[min(self.error_count(w), 2**32 - 1) for w in range(1, N_WHEELS + 1)],
            temperature=[
                temperature_cdeg(None if r is None or not r.online else r.temperature_c)
                for r in slots
            ],
        )

    def residuals(self, now_s: float) -> list[Message]:
        """NAMED_VALUE_FLOAT ``res_w<n>`` (V) for each online wheel with a residual."""
        time_boot_ms = int(max(0.0, now_s) * 1000.0) & 0xFFFFFFFF
        return [
            self.mav.named_value_float_encode(
                time_boot_ms, f"res_w{r.wheel}".encode("ascii"), float(r.residual_v)
            )
            for r in self._slots()
            if r is not None and r.online and r.residual_v is not None
            and math.isfinite(r.residual_v)
        ]


def _stream(period_s: float | None) -> _Stream | None:
    return None if period_s is None else _Stream(period_s)


def _clamp(value: float | None, scale: float, top: int) -> int:
    """``|value| * scale`` rounded into ``0..top``; None, NaN and inf read 0."""
    if value is None or not math.isfinite(value):
        return 0
    return min(top, round(abs(value) * scale))


def _usec(now_s: float) -> int:
    return max(0, round(now_s * 1e6))


def reporter_config(motor: NominalMotor) -> ReporterConfig:
    """The reporter's configuration for a monitor judging against ``motor`` (``--motor``, as
    the FDI already parsed it): the over-current threshold is its rated current."""
    return ReporterConfig(rated_current_a=motor.rated_current_a)
