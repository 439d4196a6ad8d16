"""MAVLink 2 reporting of wheel health to the operators' ground control stations.

The monitor tells QGroundControl and MAVProxy (UDP 14550) what it sees. Three modules:

* :mod:`ground_station.mavlink_messages`: the messages pymavlink's common dialect lacks
  (ESC_INFO, ESC_STATUS; ESC_TELEMETRY_1_TO_4 from ArduPilot's dialect) and the enums;
* :mod:`ground_station.mavlink_reporter`: :class:`MavlinkReporter`, the pure core (alerts and
  wheel reports in, messages out; time passed in);
* :mod:`ground_station.mavlink_transport`: :class:`MavlinkOutput`, the loopback-only MAVLink 2
  connection, and the command-line options.

This module re-exports all three, so ``from ground_station.mavlink_out import ...`` keeps
working. Mappings and choices are in ``docs/mavlink.md``.
"""

from __future__ import annotations

from ground_station.mavlink_messages import (
    ALL_SENSOR_BITS,
    ESC_CONNECTION_TYPE_CAN,
    ESC_MESSAGES,
    STATUSTEXT_LEN,
    TEMPERATURE_UNKNOWN,
    EscFailure,
    MAVLink_esc_info_message,
    MAVLink_esc_status_message,
    MAVLink_esc_telemetry_1_to_4_message,
    Severity,
    SysStatusSensor,
    register_esc_messages,
)
from ground_station.mavlink_reporter import (
    COMPONENT_ID,
    CRITICAL_KINDS,
    MAX_TEXT_LEN,
    N_WHEELS,
    RAD_S_TO_RPM,
    RATED_CURRENT_A,
    SEVERITY,
    MavlinkReporter,
    ReporterConfig,
    WheelReport,
    alert_text,
    failure_flags,
    reporter_config,
    rpm_from_rad_s,
    statustext_chunks,
    temperature_cdeg,
)
from ground_station.mavlink_transport import (
    DEFAULT_URL,
    LoopbackError,
    MavlinkOutput,
    MavlinkOutputError,
    check_url,
)

__all__ = [
    "ALL_SENSOR_BITS", "COMPONENT_ID", "CRITICAL_KINDS", "DEFAULT_URL", "ESC_CONNECTION_TYPE_CAN",
    "ESC_MESSAGES", "MAX_TEXT_LEN", "N_WHEELS", "RAD_S_TO_RPM", "RATED_CURRENT_A", "SEVERITY",
    "STATUSTEXT_LEN", "TEMPERATURE_UNKNOWN", "EscFailure", "LoopbackError",
    "MAVLink_esc_info_message", "MAVLink_esc_status_message",
    "MAVLink_esc_telemetry_1_to_4_message", "MavlinkOutput", "MavlinkOutputError",
    "MavlinkReporter", "ReporterConfig", "Severity", "SysStatusSensor", "WheelReport",
    "alert_text", "check_url", "failure_flags", "register_esc_messages", "reporter_config",
    "rpm_from_rad_s", "statustext_chunks", "temperature_cdeg",
]
