"""The monitor's DroneCAN source: ``uavcan.equipment.esc.Status`` frames in, diagnosis out.

:class:`DronecanSource` is sans-I/O. Each received CAN frame goes to a
:class:`~protocols.dronecan.TransferAssembler`; a whole esc.Status is mapped to its wheel
(``esc_index`` from the rover file), turned back into armature quantities
(:func:`~protocols.dronecan.reading_from_status`; rpm is the motor shaft's, divided by the gear
ratio) and fed to the same :class:`~ground_station.pipeline.MonitorPipeline` as the rover's own
telemetry, at the timestamp of the transfer's last frame.

On real hardware esc.Status ``voltage`` and ``current`` are the ESC's *input* side (bus voltage,
battery current), not the motor's terminal voltage and armature current that the parity
``V - R I - Ke w`` needs. With ``esc_quantities = "input"`` (the default) the source estimates
them, terminal voltage ~ duty x bus voltage and armature current ~ input current / duty (duty
from ``power_rating_pct``; losses ignored), and every short-circuit alert it raises says so in
its detail. Samples below 5 % duty carry no usable current and are skipped (counted).
NodeStatus frames are noted per node; other transfers are counted.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

from ground_station.pipeline import MonitorPipeline
from protocols.alerts import AlertKind, AlertRecord
from protocols.domain import Wheel
from protocols.dronecan import (
    RoverDronecan,
    TransferAssembler,
    load_dronecan,
    reading_from_status,
)
from protocols.telemetry import MotorSample

#: appended to the detail of short-circuit alerts diagnosed from input-side values
APPROXIMATION_NOTE = ("V and I estimated from ESC input side (duty x bus V, input I / duty), "
                      "not measured at the motor")


@dataclass
class SourceCounts:
    esc_status: int = 0
    unusable: int = 0  # unknown esc_index, low duty, NaN
    node_status: dict[int, int] = field(default_factory=dict)  # node id -> health last seen
    other_transfers: int = 0


class DronecanSource:
    """Feed ``pipeline`` from DroneCAN frames (see the module docstring)."""

    def __init__(self, pipeline: MonitorPipeline, rover: RoverDronecan,
                 dronecan: Any = None) -> None:
        self.pipeline = pipeline
        self.rover = rover
        self.assembler = TransferAssembler(dronecan or load_dronecan())
        self.counts = SourceCounts()
        self.temperature_c: dict[int, float] = {}

    def on_frame(self, t_s: float, can_id: int, data: bytes | bytearray | memoryview, *,
                 is_extended_id: bool = True, is_remote_frame: bool = False,
                 is_error_frame: bool = False) -> list[AlertRecord]:
        """One received CAN frame at telemetry time ``t_s``; returns alert transitions."""
        self.pipeline.counts.frames += 1
        received = self.assembler.feed(t_s, can_id, data, is_extended_id=is_extended_id,
                                       is_remote_frame=is_remote_frame,
                                       is_error_frame=is_error_frame)
        if received is None:
            return []
        if received.type_name == "uavcan.protocol.NodeStatus":
            self.counts.node_status[received.source_node_id] = int(received.payload.health)
            return []
        if received.type_name != "uavcan.equipment.esc.Status":
            self.counts.other_transfers += 1
            return []
        self.counts.esc_status += 1
        reading = reading_from_status(received.payload, self.rover)
        if reading is None:
            self.counts.unusable += 1
            return []
        if reading.temperature_c is not None:
            self.temperature_c[reading.wheel] = reading.temperature_c
        sample = MotorSample(Wheel(reading.wheel), reading.current_a, reading.speed_rad_s,
                             reading.voltage_v, 0)
        records = self.pipeline.on_sample(received.t_s, sample)
        if reading.approximated:
            records = [_noted(r) for r in records]
        return records

    def summary_rows(self) -> list[tuple[str, dict[str, int]]]:
        a = self.assembler.counts
        rows = [("dronecan", {"frames": a.frames, "transfers": a.transfers,
                              "esc_status": self.counts.esc_status,
                              "unusable": self.counts.unusable, "bad": a.bad,
                              "not_dronecan": a.not_dronecan, "timed_out": a.timed_out})]
        for node, health in sorted(self.counts.node_status.items()):
            rows.append((f"node {node}", {"health": health}))
        return rows


def _noted(record: AlertRecord) -> AlertRecord:
    if record.kind is not AlertKind.SHORT_CIRCUIT:
        return record
    detail = f"{record.detail}; {APPROXIMATION_NOTE}" if record.detail else APPROXIMATION_NOTE
    return replace(record, detail=detail)


__all__ = ["APPROXIMATION_NOTE", "DronecanSource", "SourceCounts"]
