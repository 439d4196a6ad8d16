"""MAVLink 2 reporting of wheel health to the operators' ground control stations.

The monitor tells QGroundControl and MAVProxy (UDP 14550) what it sees. Two layers:

* :class:`MavlinkReporter`, the pure core: alert transitions (:class:`AlertRecord`) become
  STATUSTEXT (253), and periodic ticks with per-wheel telemetry (:class:`WheelReport`) become
  HEARTBEAT (0) at 1 Hz, ESC_STATUS (291) at 10 Hz, ESC_INFO (290) at 1 Hz and
  NAMED_VALUE_FLOAT (251) residuals at 1 Hz. Time comes in as an argument; nothing here opens a
  socket or reads a clock. Messages are pymavlink message objects; packing (sequence numbers,
  signing) happens when the encoder sends them.
* :class:`MavlinkOutput`, the thin transport adapter: a pymavlink ``mavutil`` connection,
  forced to MAVLink 2, optionally signing, refusing any destination that is not loopback unless
  told otherwise. ``mavutil`` is imported only when an output is opened.

pymavlink 2.4.50 does not generate ESC_INFO and ESC_STATUS (they are work-in-progress in
``common.xml`` and absent from every shipped dialect), so this module defines both messages
with the upstream field layout and CRC extras; :func:`register_esc_messages` teaches a
pymavlink dialect module to decode them. Mappings and choices are in ``docs/mavlink.md``.
"""

from __future__ import annotations

import argparse
import math
import struct
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from enum import IntEnum
from os import PathLike
from types import ModuleType
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2
from pymavlink.dialects.v20.common import MAVLink
from pymavlink.dialects.v20.common import MAVLink_message as Message

from ground_station.errors import GroundStationError
from ground_station.signing import load_key_file
from protocols.alerts import AlertKind, AlertRecord, AlertState
from protocols.loopback import is_loopback_host

DEFAULT_URL = "udpout:127.0.0.1:14550"
#: QGroundControl shows a vehicle only if its heartbeat comes from component 1.
COMPONENT_ID = 1
N_WHEELS = 4
#: STATUSTEXT.text is char[50].
STATUSTEXT_LEN = 50
#: longest operator text sent; longer texts are cut (4 chunks of 50).
MAX_TEXT_LEN = 4 * STATUSTEXT_LEN
#: ESC_INFO.temperature value meaning "not supplied by the ESC" (upstream definition).
TEMPERATURE_UNKNOWN = 32767
#: Paper Table I: rated current of the 12 V wheel motor.
RATED_CURRENT_A = 1.6
RAD_S_TO_RPM = 60.0 / (2.0 * math.pi)
_INT32_MIN, _INT32_MAX = -(2**31), 2**31 - 1
_INT16_MIN = -(2**15)
#: slack on "is a periodic message due": keeps k * 0.01 s ticks on a 0.1 s grid.
_DUE_SLACK_S = 1e-6


class MavlinkOutputError(GroundStationError):
    """Base of the errors the MAVLink output raises on purpose."""


class LoopbackError(MavlinkOutputError, ValueError):
    """A connection URL that would send or listen beyond this machine."""


class Severity(IntEnum):
    """MAV_SEVERITY: lower is more urgent. QGroundControl pops up ERROR and above."""

    EMERGENCY = mavlink2.MAV_SEVERITY_EMERGENCY
    ALERT = mavlink2.MAV_SEVERITY_ALERT
    CRITICAL = mavlink2.MAV_SEVERITY_CRITICAL
    ERROR = mavlink2.MAV_SEVERITY_ERROR
    WARNING = mavlink2.MAV_SEVERITY_WARNING
    NOTICE = mavlink2.MAV_SEVERITY_NOTICE
    INFO = mavlink2.MAV_SEVERITY_INFO
    DEBUG = mavlink2.MAV_SEVERITY_DEBUG


class EscFailure(IntEnum):
    """ESC_FAILURE_FLAGS bits (upstream ``common.xml``)."""

    NONE = 0
    OVER_CURRENT = 1
    OVER_VOLTAGE = 2
    OVER_TEMPERATURE = 4
    OVER_RPM = 8
    INCONSISTENT_CMD = 16
    MOTOR_STUCK = 32
    GENERIC = 64


#: ESC_CONNECTION_TYPE_CAN: the wheel drives report over CAN.
ESC_CONNECTION_TYPE_CAN = 4

#: Alert transition -> STATUSTEXT severity. A confirmed winding short is CRITICAL (it can
#: burn further and the rover must stop or drop the wheel); confirmed telemetry loss or
#: corruption is ERROR: QGroundControl still pops it up, but it may be the link, not the motor.
SEVERITY: dict[tuple[AlertKind, AlertState], Severity] = {
    (AlertKind.SHORT_CIRCUIT, AlertState.SUSPECTED): Severity.WARNING,
    (AlertKind.SHORT_CIRCUIT, AlertState.CONFIRMED): Severity.CRITICAL,
    (AlertKind.SHORT_CIRCUIT, AlertState.UPDATED): Severity.CRITICAL,
    (AlertKind.SHORT_CIRCUIT, AlertState.CLEARED): Severity.NOTICE,
    (AlertKind.TELEMETRY_LOST, AlertState.SUSPECTED): Severity.WARNING,
    (AlertKind.TELEMETRY_LOST, AlertState.CONFIRMED): Severity.ERROR,
    (AlertKind.TELEMETRY_LOST, AlertState.UPDATED): Severity.ERROR,
    (AlertKind.TELEMETRY_LOST, AlertState.CLEARED): Severity.NOTICE,
    (AlertKind.TELEMETRY_CORRUPT, AlertState.SUSPECTED): Severity.WARNING,
    (AlertKind.TELEMETRY_CORRUPT, AlertState.CONFIRMED): Severity.ERROR,
    (AlertKind.TELEMETRY_CORRUPT, AlertState.UPDATED): Severity.ERROR,
    (AlertKind.TELEMETRY_CORRUPT, AlertState.CLEARED): Severity.NOTICE,
    (AlertKind.TELEMETRY_CONFLICT, AlertState.SUSPECTED): Severity.WARNING,
    (AlertKind.TELEMETRY_CONFLICT, AlertState.CONFIRMED): Severity.ERROR,
    (AlertKind.TELEMETRY_CONFLICT, AlertState.CLEARED): Severity.NOTICE,
    (AlertKind.RECORDING_FAILED, AlertState.SUSPECTED): Severity.WARNING,
    (AlertKind.RECORDING_FAILED, AlertState.CONFIRMED): Severity.ERROR,
    (AlertKind.RECORDING_FAILED, AlertState.CLEARED): Severity.NOTICE,
}

#: Confirmed alerts of these kinds put the HEARTBEAT in MAV_STATE_CRITICAL until cleared.
CRITICAL_KINDS = frozenset({AlertKind.SHORT_CIRCUIT, AlertKind.TELEMETRY_LOST})


# --------------------------------------------------------------------------------------------
# ESC_INFO (290) and ESC_STATUS (291), missing from pymavlink 2.4.50's dialects.


def _wire_values(msg: Message) -> list[Any]:
    """Field values in wire order with arrays flattened (what the generated ``pack`` does)."""
    values: list[Any] = []
    for name, n in zip(msg.ordered_fieldnames, msg.lengths, strict=True):
        value = getattr(msg, name)
        if n > 1:
            if len(value) != n:
                raise ValueError(f"{msg.msgname}.{name} needs {n} values, got {len(value)}")
            values.extend(value)
        else:
            values.append(value)
    return values


class _LocalMessage(Message):
    """What pymavlink's generated message classes share: constructor preamble and ``pack``."""

    id: int
    msgname: str
    fieldnames: list[str]
    instance_field: str
    instance_offset: int
    crc_extra: int
    unpacker: struct.Struct

    def _init_message(self) -> None:
        Message.__init__(self, self.id, self.msgname)
        self._fieldnames = self.fieldnames
        self._instance_field = self.instance_field
        self._instance_offset = self.instance_offset

    def pack(self, mav: MAVLink, force_mavlink1: bool = False) -> bytes:
        payload = self.unpacker.pack(*_wire_values(self))
        return self._pack(mav, self.crc_extra, payload, force_mavlink1=force_mavlink1)


class MAVLink_esc_info_message(_LocalMessage):  # noqa: N801 (pymavlink naming)
    """ESC_INFO (290): per-ESC slow status, recommended at 1 Hz (upstream common.xml)."""

    id = 290
    msgname = "ESC_INFO"
    fieldnames = [
        "index", "time_usec", "counter", "count", "connection_type", "info",
        "failure_flags", "error_count", "temperature",
    ]
    ordered_fieldnames = [
        "time_usec", "error_count", "counter", "failure_flags", "temperature",
        "index", "count", "connection_type", "info",
    ]
    fieldtypes = [
        "uint8_t", "uint64_t", "uint16_t", "uint8_t", "uint8_t", "uint8_t",
        "uint16_t", "uint32_t", "int16_t",
    ]
    fielddisplays_by_name = {"info": "bitmask", "failure_flags": "bitmask"}
    fieldenums_by_name = {
        "connection_type": "ESC_CONNECTION_TYPE", "failure_flags": "ESC_FAILURE_FLAGS",
    }
    fieldunits_by_name = {"time_usec": "us", "temperature": "cdegC"}
    native_format = bytearray(b"<QIHHhBBBB")
    orders = [5, 0, 2, 6, 7, 8, 3, 1, 4]
    lengths = [1, 4, 1, 4, 4, 1, 1, 1, 1]
    array_lengths = [0, 4, 0, 4, 4, 0, 0, 0, 0]
    crc_extra = 251
    unpacker = struct.Struct("<Q4IH4H4hBBBB")
    instance_field = "index"
    instance_offset = 42

    def __init__(
        self,
        index: int,
        time_usec: int,
        counter: int,
        count: int,
        connection_type: int,
        info: int,
        failure_flags: Sequence[int],
        error_count: Sequence[int],
        temperature: Sequence[int],
    ) -> None:
        self._init_message()
        self.index = index
        self.time_usec = time_usec
        self.counter = counter
        self.count = count
        self.connection_type = connection_type
        self.info = info
        self.failure_flags = failure_flags
        self.error_count = error_count
        self.temperature = temperature


class MAVLink_esc_status_message(_LocalMessage):  # noqa: N801 (pymavlink naming)
    """ESC_STATUS (291): per-ESC fast telemetry, recommended at ~10 Hz (upstream common.xml)."""

    id = 291
    msgname = "ESC_STATUS"
    fieldnames = ["index", "time_usec", "rpm", "voltage", "current"]
    ordered_fieldnames = ["time_usec", "rpm", "voltage", "current", "index"]
    fieldtypes = ["uint8_t", "uint64_t", "int32_t", "float", "float"]
    fielddisplays_by_name: dict[str, str] = {}
    fieldenums_by_name: dict[str, str] = {}
    fieldunits_by_name = {"time_usec": "us", "rpm": "rpm", "voltage": "V", "current": "A"}
    native_format = bytearray(b"<QiffB")
    orders = [4, 0, 1, 2, 3]
    lengths = [1, 4, 4, 4, 1]
    array_lengths = [0, 4, 4, 4, 0]
    crc_extra = 10
    unpacker = struct.Struct("<Q4i4f4fB")
    instance_field = "index"
    instance_offset = 56

    def __init__(
        self,
        index: int,
        time_usec: int,
        rpm: Sequence[int],
        voltage: Sequence[float],
        current: Sequence[float],
    ) -> None:
        self._init_message()
        self.index = index
        self.time_usec = time_usec
        self.rpm = rpm
        self.voltage = voltage
        self.current = current


ESC_MESSAGES: tuple[type[Message], ...] = (MAVLink_esc_info_message, MAVLink_esc_status_message)


def register_esc_messages(dialect: ModuleType = mavlink2) -> None:
    """Let a pymavlink v2 dialect module decode ESC_INFO/ESC_STATUS (idempotent).

    Ids the dialect already knows are left alone. Pass ``mavutil.mavlink`` to make a mavutil
    receiver decode them too.
    """
    for cls in ESC_MESSAGES:
        dialect.mavlink_map.setdefault(cls.id, cls)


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


@dataclass(frozen=True)
class ReporterConfig:
    """Stream periods in seconds (``None`` turns a stream off) and flag thresholds."""

    heartbeat_period_s: float = 1.0
    esc_status_period_s: float | None = 0.1
    esc_info_period_s: float | None = 1.0
    residual_period_s: float | None = 1.0
    #: |current| above this sets ESC_FAILURE_OVER_CURRENT (paper Table I rated current).
    rated_current_a: float = RATED_CURRENT_A

    def __post_init__(self) -> None:
        for name in ("heartbeat_period_s", "esc_status_period_s", "esc_info_period_s",
                     "residual_period_s"):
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

        Wheels missing from ``wheels`` are reported offline. Order: HEARTBEAT, ESC_STATUS,
        ESC_INFO, NAMED_VALUE_FLOAT.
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
        out: list[Message] = []
        if self._heartbeat.due(now_s):
            out.append(self.heartbeat())
        if self._esc_status is not None and self._esc_status.due(now_s):
            out.append(self.esc_status(now_s))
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


def _usec(now_s: float) -> int:
    return max(0, round(now_s * 1e6))


# --------------------------------------------------------------------------------------------
# The transport adapter.

_NETWORK_SCHEMES = ("udpout", "udpin", "udp", "tcp", "tcpin")
_BROADCAST_SCHEMES = ("udpbcast", "mcast")


def check_url(url: str, *, allow_remote: bool = False) -> tuple[str, str, int]:
    """Parse a mavutil URL ``scheme:host:port`` and enforce loopback-only.

    Returns ``(scheme, host, port)``. Raises :class:`LoopbackError` for a host outside
    127.0.0.0/8 / ``localhost`` (including 0.0.0.0, which listens on every interface) and for
    broadcast/multicast, unless ``allow_remote``; :class:`MavlinkOutputError` for anything that
    is not a UDP/TCP URL (serial ports and files are not outputs here). Names other than
    ``localhost`` are refused rather than resolved.
    """
    scheme, sep, rest = url.partition(":")
    if not sep:
        raise MavlinkOutputError(f"MAVLink URL must look like udpout:127.0.0.1:14550, got {url!r}")
    if scheme in _BROADCAST_SCHEMES:
        if not allow_remote:
            raise LoopbackError(
                f"{scheme} sends beyond this machine; pass the allow-remote flag to use {url!r}"
            )
        host, _, port_text = rest.rpartition(":")
        return scheme, host, int(port_text) if port_text.isdigit() else 0
    if scheme not in _NETWORK_SCHEMES:
        raise MavlinkOutputError(
            f"unsupported MAVLink URL scheme {scheme!r}; use one of {', '.join(_NETWORK_SCHEMES)}"
        )
    host, sep, port_text = rest.rpartition(":")
    if not sep or not host or ":" in host or not port_text.isdigit():
        raise MavlinkOutputError(f"MAVLink URL must be {scheme}:HOST:PORT (IPv4), got {url!r}")
    port = int(port_text)
    listening = scheme in ("udpin", "tcpin")
    if not (0 if listening else 1) <= port <= 65535:
        raise MavlinkOutputError(f"bad port in {url!r}")
    if not allow_remote and not is_loopback_host(host):
        raise LoopbackError(
            f"{host} is not a loopback address; MAVLink output stays on this machine unless "
            "the allow-remote flag is given"
        )
    return scheme, host, port


class MavlinkOutput:
    """Send reporter messages over a pymavlink connection, MAVLink 2 only.

    Parameters
    ----------
    url
        mavutil connection string; default ``udpout:127.0.0.1:14550`` (QGC / MAVProxy).
        Non-loopback hosts are refused unless ``allow_remote`` (see :func:`check_url`).
    system_id
        MAVLink system id of the rover (1-255); the component is always 1.
    signing_key_file
        Key file (32 raw bytes or 64 hex chars); when given every outgoing frame is signed.
    link_id
        Signing link id (0-255).

    Use as a context manager; :meth:`close` may be called any number of times. Build the
    reporter on :attr:`mav`: ``MavlinkReporter(out.mav)``.
    """

    def __init__(
        self,
        url: str = DEFAULT_URL,
        system_id: int = 1,
        signing_key_file: str | PathLike[str] | None = None,
        *,
        allow_remote: bool = False,
        link_id: int = 0,
    ) -> None:
        check_url(url, allow_remote=allow_remote)
        if not 1 <= system_id <= 255:
            raise MavlinkOutputError(f"system id must be 1-255, got {system_id}")
        if not 0 <= link_id <= 255:
            raise MavlinkOutputError(f"link id must be 0-255, got {link_id}")
        key = None if signing_key_file is None else load_key_file(signing_key_file)
        from pymavlink import mavutil  # adapter-only import: keeps the core socket-free

        self.url = url
        self._conn: Any = mavutil.mavlink_connection(
            url, source_system=system_id, source_component=COMPONENT_ID
        )
        # mavutil encodes with the dialect picked at import time, MAVLink 1 unless MAVLINK20 was
        # set in the environment. Give the connection a v2 encoder of our own instead, and stop
        # mavutil from swapping it out when the first byte arrives.
        mav = MAVLink(self._conn, srcSystem=system_id, srcComponent=COMPONENT_ID)
        mav.robust_parsing = True
        self._conn.mav = mav
        self._conn.WIRE_PROTOCOL_VERSION = "2.0"
        self._conn.first_byte = False
        if key is not None:
            # initial timestamp: now, in 10 us units since 2015 (mavutil reads the clock)
            self._conn.setup_signing(key, sign_outgoing=True, link_id=link_id)
        self.mav: MAVLink = mav
        self.signed = key is not None

    @property
    def closed(self) -> bool:
        return self._conn is None

    def send(self, messages: Iterable[Message]) -> int:
        """Pack and send ``messages`` in order; return how many were sent.

        UDP send errors (nobody listening) are swallowed by mavutil, as a GCS link should.
        """
        if self._conn is None:
            raise MavlinkOutputError("MAVLink output is closed")
        n = 0
        for msg in messages:
            self.mav.send(msg)
            n += 1
        return n

    def close(self) -> None:
        """Close the connection; harmless if already closed."""
        conn, self._conn = self._conn, None
        if conn is not None:
            conn.close()

    def __enter__(self) -> MavlinkOutput:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --------------------------------------------------------------------------------------------
# Command-line helpers for the monitor.


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--mavlink``, ``--mavlink-sysid``, ``--mavlink-key``, ``--mavlink-allow-remote``."""
    g = parser.add_argument_group("MAVLink output")
    g.add_argument("--mavlink", metavar="URL", default=DEFAULT_URL,
                   help=f"mavutil URL for alerts and ESC telemetry, 'none' to disable "
                        f"(default {DEFAULT_URL})")
    g.add_argument("--mavlink-sysid", metavar="ID", type=int, default=1,
                   help="MAVLink system id of the rover (default 1)")
    g.add_argument("--mavlink-key", metavar="FILE", default=None,
                   help="sign MAVLink 2 frames with this key (32 raw bytes or 64 hex chars)")
    g.add_argument("--mavlink-allow-remote", action="store_true",
                   help="allow a non-loopback MAVLink destination")


def output_from_args(args: argparse.Namespace) -> MavlinkOutput | None:
    """Open the output described by :func:`add_arguments`'s options (``None`` if disabled)."""
    if args.mavlink in (None, "", "none"):
        return None
    return MavlinkOutput(
        args.mavlink,
        system_id=args.mavlink_sysid,
        signing_key_file=args.mavlink_key,
        allow_remote=args.mavlink_allow_remote,
    )
