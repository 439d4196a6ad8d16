"""The emulated DroneCAN node: esc.Status per wheel, NodeStatus health from the faults,
GetNodeInfo answered, RawCommand consumed; every frame decoded by dronecan itself."""

from __future__ import annotations

import math

import pytest

from emulator.dronecan_out import (
    HEALTH_ERROR,
    HEALTH_OK,
    HEALTH_WARNING,
    NODE_NAME,
    DronecanEscNode,
    health_of,
)
from emulator.faults import (
    FaultModel,
    Schedule,
    SensorFault,
    SensorFaultKind,
    SensorSignal,
    ShortCircuitFault,
)
from protocols.dronecan import EscQuantities, RoverDronecan

dronecan = pytest.importorskip("dronecan")


def _decode(frames: list[tuple[int, bytes]]):
    transfer = dronecan.transport.Transfer()
    transfer.from_frames([dronecan.transport.Frame(cid, data) for cid, data in frames])
    return transfer


def test_esc_status_in_armature_units() -> None:
    rover = RoverDronecan(gear_ratio=3.0, esc_index=(4, 5, 6, 7),
                          esc_quantities=EscQuantities.ARMATURE)
    node = DronecanEscNode(dronecan, rover, node_id=17)
    t = _decode(node.esc_status(2, 0.476, 14.56, 7.0, 40.0, error_count=5))
    s = t.payload
    assert t.source_node_id == 17 and dronecan.get_dronecan_data_type(s).default_dtid == 1034
    assert s.esc_index == 5 and s.error_count == 5
    assert s.voltage == pytest.approx(7.0, abs=0.01) and s.current == pytest.approx(0.476, 1e-3)
    assert s.temperature == pytest.approx(313.15, abs=0.25)  # kelvin
    assert s.rpm == round(14.56 * 3.0 * 60 / (2 * math.pi))  # the motor shaft's
    assert s.power_rating_pct == round(7.0 / 12.0 * 100)


def test_esc_status_on_the_input_side() -> None:
    node = DronecanEscNode(dronecan, RoverDronecan(esc_quantities=EscQuantities.INPUT))
    s = _decode(node.esc_status(1, 0.5, 10.0, 6.0)).payload
    assert s.voltage == 12.0  # the bus
    assert s.current == pytest.approx(0.25, abs=1e-3)  # V I / V_bus
    assert s.power_rating_pct == 50
    assert s.temperature == 0.0  # not given: 0 K means unknown


def test_transfer_ids_count_per_wheel() -> None:
    node = DronecanEscNode(dronecan, RoverDronecan())
    ids = [_decode(node.esc_status(w, 0.4, 10.0, 5.0)).transfer_id for w in (1, 1, 2, 1)]
    assert ids == [0, 1, 0, 2]


def test_node_status_at_1_hz_with_health() -> None:
    node = DronecanEscNode(dronecan, RoverDronecan())
    sent = [(k * 0.1, node.tick(k * 0.1, HEALTH_WARNING)) for k in range(31)]
    times = [t for t, frames in sent if frames]
    assert times == pytest.approx([0.0, 1.0, 2.0, 3.0])
    status = _decode(sent[-1][1]).payload
    assert status.health == HEALTH_WARNING and status.uptime_sec == 3


def test_health_follows_the_injected_faults() -> None:
    short = ShortCircuitFault(2, FaultModel.A, 0.2, Schedule(onset_s=5.0))
    sensor = SensorFault(1, SensorSignal.CURRENT, SensorFaultKind.DROPOUT,
                         schedule=Schedule(onset_s=2.0))
    assert health_of([], 10.0) == HEALTH_OK
    assert health_of([short], 4.0) == HEALTH_OK
    assert health_of([short], 6.0) == HEALTH_ERROR
    assert health_of([sensor, short], 3.0) == HEALTH_WARNING
    assert health_of([sensor, short], 6.0) == HEALTH_ERROR


def test_get_node_info_is_answered_to_the_asker() -> None:
    node = DronecanEscNode(dronecan, RoverDronecan(node_id=42))
    request = dronecan.transport.Transfer(
        payload=dronecan.uavcan.protocol.GetNodeInfo.Request(), source_node_id=100,
        dest_node_id=42, transfer_id=9, service_not_message=True, request_not_response=True)
    replies: list = []
    for f in request.to_frames():
        replies += node.on_frame(1.0, f.message_id, bytes(f.bytes))
    t = _decode(replies)
    assert t.service_not_message and not t.request_not_response
    assert (t.source_node_id, t.dest_node_id, t.transfer_id) == (42, 100, 9)
    assert t.payload.name.decode() == NODE_NAME
    # a request to another node is not ours
    other = dronecan.transport.Transfer(
        payload=dronecan.uavcan.protocol.GetNodeInfo.Request(), source_node_id=100,
        dest_node_id=43, transfer_id=1, service_not_message=True, request_not_response=True)
    assert [r for f in other.to_frames() for r in node.on_frame(1.0, f.message_id,
                                                                 bytes(f.bytes))] == []
    assert node.counts.node_info_answered == 1


def test_raw_command_is_consumed() -> None:
    node = DronecanEscNode(dronecan, RoverDronecan())
    cmd = dronecan.transport.Transfer(payload=dronecan.uavcan.equipment.esc.RawCommand(
        cmd=[100, 200, 300, 400]), source_node_id=1, transfer_id=0)
    out = [r for f in cmd.to_frames() for r in node.on_frame(1.0, f.message_id, bytes(f.bytes))]
    assert out == [] and node.counts.raw_commands == 1
