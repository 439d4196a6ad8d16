"""The monitor diagnoses a short from DroneCAN esc.Status frames encoded by dronecan itself,
and says when the diagnosis rests on the ESC's input-side values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from emulator.faults import FaultModel, Schedule, ShortCircuitFault
from emulator.mission import builtin_mission
from emulator.runtime import EmulatorCore
from emulator.sim import RoverSim
from ground_station.dronecan_in import APPROXIMATION_NOTE, DronecanSource
from ground_station.pipeline import MonitorPipeline
from protocols.alerts import AlertKind, AlertRecord, AlertState
from protocols.dronecan import RoverDronecan
from protocols.telemetry import MOTOR_TELEMETRY_IDS, decode_motor_telemetry_fast

dronecan = pytest.importorskip("dronecan")
pytestmark = pytest.mark.slow  # 8 s of four ESCs through dronecan's decoder
T0 = 1.8e9
BUS_V = 12.0
ESC_OF_WHEEL = {1: 3, 2: 2, 3: 1, 4: 0}  # wired in reverse


def _esc_frames(t_s: float, wheel: int, current_a: float, speed_rad_s: float,
                voltage_v: float, tid: int) -> list[tuple[float, int, bytes]]:
    """What a brushed-motor ESC on the input side would send, encoded by dronecan."""
    duty = abs(voltage_v) / BUS_V
    status = dronecan.uavcan.equipment.esc.Status(
        error_count=0, voltage=BUS_V, current=voltage_v * current_a / BUS_V,
        temperature=298.15, rpm=round(speed_rad_s * 60 / (2 * math.pi)),
        power_rating_pct=round(duty * 100), esc_index=ESC_OF_WHEEL[wheel])
    transfer = dronecan.transport.Transfer(payload=status, source_node_id=42,
                                           transfer_id=tid, transfer_priority=16)
    return [(t_s + k * 1e-5, f.message_id, bytes(f.bytes))
            for k, f in enumerate(transfer.to_frames())]


@pytest.fixture(scope="module")
def run() -> tuple[DronecanSource, list[AlertRecord], int]:
    fault = ShortCircuitFault(2, FaultModel.B, 0.3, Schedule(onset_s=6.0))
    sim = RoverSim(mission=builtin_mission("patrol"), faults=[fault],
                   rng=np.random.default_rng(11))
    core = EmulatorCore(sim, "rover1", rng=np.random.default_rng(12))
    rover = RoverDronecan(esc_index=tuple(ESC_OF_WHEEL[w] for w in (1, 2, 3, 4)))
    source = DronecanSource(MonitorPipeline("rover1"), rover, dronecan)
    alerts: list[AlertRecord] = []
    tids = dict.fromkeys(ESC_OF_WHEEL, 0)
    n_frames = 0
    for f in core.advance_to(8.0):
        if f.arbitration_id not in MOTOR_TELEMETRY_IDS:
            continue
        s = decode_motor_telemetry_fast(f.arbitration_id, f.data, verify=False)
        w = int(s.wheel)
        for t, cid, data in _esc_frames(T0 + f.t_s, w, s.current_a, s.speed_rad_s,
                                        s.voltage_v, tids[w]):
            alerts += source.on_frame(t, cid, data)
            n_frames += 1
        tids[w] = (tids[w] + 1) % 32
    # a frame from someone else's bus traffic is counted, not used
    alerts += source.on_frame(T0 + 8.0, 0x201, bytes(8), is_extended_id=False)
    return source, alerts, n_frames


def test_the_short_is_confirmed_on_the_right_wheel(run) -> None:
    _source, alerts, _ = run
    shorts = [r for r in alerts if r.kind is AlertKind.SHORT_CIRCUIT]
    confirmed = [r for r in shorts if r.state is AlertState.CONFIRMED]
    assert confirmed and {r.wheel for r in shorts} == {2}
    assert confirmed[0].model == "B" and abs((confirmed[0].ratio or 0) - 0.3) < 0.05
    assert 6.0 <= confirmed[0].t - T0 < 7.5


def test_alerts_say_the_values_are_input_side_estimates(run) -> None:
    _source, alerts, _ = run
    assert alerts and all(APPROXIMATION_NOTE in r.detail for r in alerts
                          if r.kind is AlertKind.SHORT_CIRCUIT)


def test_every_frame_counted_and_every_status_used_or_skipped(run) -> None:
    source, _alerts, n_frames = run
    a = source.assembler.counts
    assert a.frames == n_frames + 1 and a.not_dronecan == 1 and a.bad == 0
    assert source.pipeline.counts.frames == n_frames + 1
    assert a.transfers == source.counts.esc_status == n_frames // 3
    snap = source.pipeline.fdi.snapshot()
    used = sum(snap.wheel(w).frames for w in (1, 2, 3, 4))
    assert used + source.counts.unusable == source.counts.esc_status
    assert source.temperature_c[3] == pytest.approx(25.0, abs=0.25)


def test_armature_sources_carry_no_note() -> None:
    from protocols.dronecan import EscQuantities

    rover = RoverDronecan(esc_quantities=EscQuantities.ARMATURE)
    source = DronecanSource(MonitorPipeline("rover1"), rover, dronecan)
    status = dronecan.uavcan.equipment.esc.Status(error_count=0, voltage=7.0, current=0.4,
                                                  temperature=0.0, rpm=150,
                                                  power_rating_pct=58, esc_index=0)
    frames = dronecan.transport.Transfer(payload=status, source_node_id=5,
                                         transfer_id=0).to_frames()
    for f in frames:
        source.on_frame(1.0, f.message_id, bytes(f.bytes))
    snap = source.pipeline.fdi.snapshot().wheel(1)
    assert snap.frames == 1 and snap.voltage_v == 7.0
    assert source.temperature_c == {}  # 0 K: not reported
