"""MAVLink message definitions the monitor needs beyond pymavlink's common dialect.

pymavlink 2.4.50 does not generate ESC_INFO (290) and ESC_STATUS (291) (work in progress in
``common.xml``, absent from every shipped dialect), so they are defined here with the upstream
field layout and CRC extras. ESC_TELEMETRY_1_TO_4 (11030) is ArduPilot's (``ardupilotmega.xml``),
read by ArduPilot GCSs, MAVProxy and Mission Planner; pymavlink generates it and it is taken
from there. :func:`register_esc_messages` teaches a pymavlink common-dialect module to decode
all three. Also the closed sets the reporter uses: severities, ESC failure flags and the
SYS_STATUS sensor bits. Pure: no sockets, no clock.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from enum import IntEnum
from types import ModuleType
from typing import Any, Final

from pymavlink.dialects.v20 import common as mavlink2
from pymavlink.dialects.v20.ardupilotmega import (
    MAVLink_esc_telemetry_1_to_4_message as MAVLink_esc_telemetry_1_to_4_message,
)
from pymavlink.dialects.v20.common import MAVLink
from pymavlink.dialects.v20.common import MAVLink_message as Message

#: STATUSTEXT.text is char[50].
STATUSTEXT_LEN = 50
#: ESC_INFO.temperature value meaning "not supplied by the ESC" (upstream definition).
TEMPERATURE_UNKNOWN = 32767
#: ESC_CONNECTION_TYPE_CAN: the wheel drives report over CAN.
ESC_CONNECTION_TYPE_CAN = 4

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




class SysStatusSensor(IntEnum):
    """MAV_SYS_STATUS_SENSOR bits the reporter names (``common.xml``)."""

    MOTOR_OUTPUTS = mavlink2.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS  # 0x8000
    GEOFENCE = mavlink2.MAV_SYS_STATUS_GEOFENCE  # 0x100000
    PROPULSION = mavlink2.MAV_SYS_STATUS_SENSOR_PROPULSION  # 0x40000000


#: Every MAV_SYS_STATUS_SENSOR health bit (0x1 ... 0x40000000; not EXTENSION_USED).
ALL_SENSOR_BITS: Final = sum(
    bit for bit in mavlink2.enums["MAV_SYS_STATUS_SENSOR"]
    if bit < mavlink2.MAV_SYS_STATUS_EXTENSION_USED and bit & (bit - 1) == 0)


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



ESC_MESSAGES: tuple[type[Message], ...] = (
    MAVLink_esc_info_message, MAVLink_esc_status_message, MAVLink_esc_telemetry_1_to_4_message)


def register_esc_messages(dialect: ModuleType = mavlink2) -> None:
    """Let a pymavlink v2 dialect module decode ESC_INFO/ESC_STATUS/ESC_TELEMETRY_1_TO_4.

    Idempotent; ids the dialect already knows are left alone. Pass ``mavutil.mavlink`` to make
    a mavutil receiver decode them too.
    """
    for cls in ESC_MESSAGES:
        dialect.mavlink_map.setdefault(cls.id, cls)
