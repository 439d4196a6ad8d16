"""The emulated rover as a DroneCAN node: each wheel an ESC, on a bus of its own.

:class:`DronecanEscNode` is the pure part. From each wheel's measured sample it builds one
``uavcan.equipment.esc.Status`` (1034) transfer, ``esc_index`` from the rover file: error_count
(telemetry frames the sensor faults suppressed so far), voltage and current (V, A; the ESC's
input side, bus voltage and battery current, unless the rover file says ``armature``),
temperature (K), rpm (motor shaft: wheel speed x gear ratio) and power_rating_pct (duty, %).
``uavcan.protocol.NodeStatus`` goes out at 1 Hz with health OK, WARNING (a friction or sensor
fault is active) or ERROR (a winding short is active). A ``GetNodeInfo`` request to its node id
is answered; ``esc.RawCommand`` is consumed and counted (this twin follows its own mission).

With ``esc_quantities = "input"`` the node reports what a brushed-motor ESC measures: duty =
|V| / V_bus, ``voltage`` = V_bus and ``current`` = V I / V_bus (power balance, no losses).

:class:`DronecanPublisher` is the thin adapter: it opens the DroneCAN bus (default the
interface-local ``udp_multicast`` group :data:`~protocols.dronecan.DRONECAN_CHANNEL`, hop limit
0; never dronecan's own drivers), publishes, and answers requests. Frame timestamps are
simulated time; the adapter sends them when the emulator does.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from protocols.dronecan import (
    KELVIN_0C,
    RAD_S_TO_RPM,
    EscQuantities,
    RoverDronecan,
    TransferAssembler,
    encode,
)

NODE_STATUS_PERIOD_S = 1.0
NODE_NAME = "org.roverhil.emulator"
#: DroneCAN NodeStatus health values
HEALTH_OK, HEALTH_WARNING, HEALTH_ERROR = 0, 1, 2
_PRIORITY_ESC = 16
_PRIORITY_NODE_STATUS = 20
_FLOAT16_MAX = 65504.0
_RPM_MAX = 2**17 - 1  # int18


@dataclass
class NodeCounts:
    esc_status: int = 0
    node_status: int = 0
    node_info_answered: int = 0
    raw_commands: int = 0
    other: int = 0


def health_of(faults: Sequence[Any], t_s: float) -> int:
    """NodeStatus health from the active faults: ERROR a short, WARNING another fault."""
    health = HEALTH_OK
    for fault in faults:
        if hasattr(fault, "ratio_at"):
            if fault.ratio_at(t_s) > 0:
                return HEALTH_ERROR
        elif fault.schedule.severity(t_s) > 0:
            health = HEALTH_WARNING
    return health


def _f16(value: float) -> float:
    return max(-_FLOAT16_MAX, min(_FLOAT16_MAX, value)) if math.isfinite(value) else 0.0


class DronecanEscNode:
    """Pure: the rover's DroneCAN node (see the module docstring). ``dronecan`` is the module.

    Every method returns the ``(can_id, data)`` frames to send; time is passed in.
    """

    def __init__(self, dronecan: Any, rover: RoverDronecan, node_id: int | None = None) -> None:
        self._dc = dronecan
        self.rover = rover
        self.node_id = rover.node_id if node_id is None else node_id
        if not 1 <= self.node_id <= 127:
            raise ValueError(f"DroneCAN node id must be 1-127, got {self.node_id}")
        self.counts = NodeCounts()
        self.health = HEALTH_OK
        self._transfer_ids: dict[str, int] = {}
        self._next_node_status_s: float | None = None
        self._t0_s: float | None = None
        self._assembler = TransferAssembler(dronecan)

    def _tid(self, key: str) -> int:
        tid = self._transfer_ids.get(key, 0)
        self._transfer_ids[key] = (tid + 1) & 0x1F
        return tid

    def esc_status(self, wheel: int, current_a: float, speed_rad_s: float, voltage_v: float,
                   temperature_c: float | None = None, error_count: int = 0
                   ) -> list[tuple[int, bytes]]:
        """Frames of one esc.Status of ``wheel`` (armature values in, as measured)."""
        r = self.rover
        duty = min(1.0, abs(voltage_v) / r.bus_voltage_v) if math.isfinite(voltage_v) else 0.0
        if r.esc_quantities is EscQuantities.INPUT:
            volts, amps = r.bus_voltage_v, voltage_v * current_a / r.bus_voltage_v
        else:
            volts, amps = voltage_v, current_a
        rpm = speed_rad_s * r.gear_ratio * RAD_S_TO_RPM if math.isfinite(speed_rad_s) else 0.0
        status = self._dc.uavcan.equipment.esc.Status(
            error_count=max(0, min(2**32 - 1, int(error_count))),
            voltage=_f16(volts), current=_f16(amps),
            temperature=_f16(temperature_c + KELVIN_0C) if temperature_c is not None
            and math.isfinite(temperature_c) else 0.0,
            rpm=max(-_RPM_MAX, min(_RPM_MAX, round(rpm))),
            power_rating_pct=max(0, min(127, round(duty * 100.0))),
            esc_index=r.esc_of_wheel(wheel))
        self.counts.esc_status += 1
        return encode(self._dc, status, source_node_id=self.node_id,
                      transfer_id=self._tid(f"esc{wheel}"), priority=_PRIORITY_ESC)

    def _node_status(self, t_s: float) -> Any:
        uptime = 0 if self._t0_s is None else int(max(0.0, t_s - self._t0_s))
        return self._dc.uavcan.protocol.NodeStatus(uptime_sec=uptime, health=self.health,
                                                   mode=0, sub_mode=0,
                                                   vendor_specific_status_code=0)

    def tick(self, t_s: float, health: int) -> list[tuple[int, bytes]]:
        """NodeStatus at 1 Hz (first at the first tick), with ``health`` (OK/WARNING/ERROR)."""
        if self._t0_s is None:
            self._t0_s = t_s
        self.health = health
        if self._next_node_status_s is not None and t_s < self._next_node_status_s:
            return []
        self._next_node_status_s = t_s + NODE_STATUS_PERIOD_S
        self.counts.node_status += 1
        return encode(self._dc, self._node_status(t_s), source_node_id=self.node_id,
                      transfer_id=self._tid("node_status"), priority=_PRIORITY_NODE_STATUS)

    def on_frame(self, t_s: float, can_id: int, data: bytes, *, is_extended_id: bool = True
                 ) -> list[tuple[int, bytes]]:
        """A frame heard on the bus; the reply frames (GetNodeInfo), if any."""
        received = self._assembler.feed(t_s, can_id, data, is_extended_id=is_extended_id)
        if received is None or received.source_node_id == self.node_id:
            return []
        if received.type_name == "uavcan.protocol.GetNodeInfo" and received.request:
            if received.dest_node_id != self.node_id:
                return []
            self.counts.node_info_answered += 1
            return encode(self._dc, self._node_info(t_s), source_node_id=self.node_id,
                          dest_node_id=received.source_node_id, service=True, request=False,
                          transfer_id=received.transfer_id, priority=_PRIORITY_NODE_STATUS)
        if received.type_name == "uavcan.equipment.esc.RawCommand":
            self.counts.raw_commands += 1  # consumed: the twin drives its own mission
        else:
            self.counts.other += 1
        return []

    def _node_info(self, t_s: float) -> Any:
        info = self._dc.uavcan.protocol.GetNodeInfo.Response()
        info.status = self._node_status(t_s)
        info.software_version.major, info.software_version.minor = 0, 1
        info.hardware_version.major = 0
        info.name = NODE_NAME
        return info


class DronecanPublisher:
    """The emulator's DroneCAN output: a bus of its own, fed from the emulator's frames.

    ``bus_config`` is a :class:`protocols.bus.BusConfig`. :meth:`publish` takes the
    emulator core and the frames it just produced; :meth:`close` is idempotent.
    """

    def __init__(self, rover: RoverDronecan, bus_config: Any, node_id: int | None = None) -> None:
        from protocols.bus import open_bus
        from protocols.dronecan import load_dronecan

        self.node = DronecanEscNode(load_dronecan(), rover, node_id)
        self.bus = open_bus(bus_config)
        self.sent = 0
        self.send_errors = 0
        self._closed = False

    def _send(self, frames: list[tuple[int, bytes]], stamp_s: float) -> None:
        import can

        for can_id, data in frames:
            try:
                self.bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=True,
                                          timestamp=stamp_s))
                self.sent += 1
            except Exception:
                self.send_errors += 1

    def publish(self, core: Any, frames: Sequence[Any], now_s: float) -> None:
        """esc.Status for each MotorTelemetry frame in ``frames``, NodeStatus, replies."""
        from protocols.telemetry import MOTOR_TELEMETRY_IDS, decode_motor_telemetry_fast

        temps = core.sim.temperature_c
        out: list[tuple[int, bytes]] = []
        for f in frames:
            if f.arbitration_id not in MOTOR_TELEMETRY_IDS:
                continue
            s = decode_motor_telemetry_fast(f.arbitration_id, f.data, verify=False)
            w = int(s.wheel)
            out += self.node.esc_status(w, s.current_a, s.speed_rad_s, s.voltage_v,
                                        float(temps[w - 1]), core.counters.suppressed[w])
        out += self.node.tick(core.t_s, health_of(core.sim.faults, core.t_s))
        self._send(out, now_s)
        self._poll(core.t_s, now_s)

    def _poll(self, t_s: float, now_s: float) -> None:
        """Answer what arrived (non-blocking); our own frames come back and are skipped."""
        for _ in range(256):
            try:
                msg = self.bus.recv(0.0)
            except Exception:  # a malformed datagram: skip it
                continue
            if msg is None:
                return
            replies = self.node.on_frame(t_s, msg.arbitration_id, bytes(msg.data),
                                         is_extended_id=msg.is_extended_id)
            self._send(replies, now_s)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self.bus.shutdown()
