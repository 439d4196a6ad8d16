"""The emulator core: frames per wheel per second, counters, CRC, control requests."""

from __future__ import annotations

import numpy as np
import pytest

from emulator.mission import builtin_mission
from emulator.runtime import EmulatorCore, check_rate
from emulator.sim import RoverSim
from protocols.checker import FrameChecker, Verdict
from protocols.control import (
    ClearRequest,
    InjectRequest,
    ShortCircuitModel,
    StatusRequest,
)
from protocols.telemetry import (
    EMULATOR_STATUS_ID,
    FRAME_IDS,
    MOTOR_TELEMETRY_IDS,
    ROVER_POSE_ID,
    decode_emulator_status,
    decode_motor_telemetry,
    decode_motor_thermal,
    motor_thermal_id,
)


def _core(rate_hz: float = 100.0, seed: int = 1) -> EmulatorCore:
    sim = RoverSim(mission=builtin_mission("patrol"), rng=np.random.default_rng(seed))
    return EmulatorCore(sim, "rover1", rate_hz=rate_hz, rng=np.random.default_rng(seed + 1))


@pytest.mark.parametrize("rate_hz", [10.0, 100.0, 250.0, 1000.0])
def test_rate_times_duration_frames_per_wheel(rate_hz: float) -> None:
    core = _core(rate_hz)
    frames = core.advance_to(2.0)
    for ident in MOTOR_TELEMETRY_IDS:
        n = sum(1 for f in frames if f.arbitration_id == ident)
        assert n == int(rate_hz * 2.0)
    assert sum(1 for f in frames if f.arbitration_id == EMULATOR_STATUS_ID) == 20
    assert sum(1 for f in frames if f.arbitration_id == ROVER_POSE_ID) == 20
    assert core.counters.motor == {w: int(rate_hz * 2.0) for w in (1, 2, 3, 4)}


def test_frames_are_valid_continuous_and_in_time_order() -> None:
    core = _core()
    frames = core.advance_to(1.0) + core.advance_to(3.0)
    checker = FrameChecker()
    verdicts = [checker.check(f.arbitration_id, f.data).verdict for f in frames]
    # The first frame of each ID is INITIAL, every other one OK: CRC valid, no gap.
    assert verdicts.count(Verdict.INITIAL) == len(FRAME_IDS)
    assert all(v in (Verdict.OK, Verdict.INITIAL) for v in verdicts)
    times = [f.t_s for f in frames]
    assert times == sorted(times)
    status = [decode_emulator_status(f.data) for f in frames
              if f.arbitration_id == EMULATOR_STATUS_ID]
    assert status[-1].sim_time_ms == 3000


def test_thermal_frames_carry_the_winding_temperatures_at_10_hz() -> None:
    core = _core()
    frames = core.advance_to(2.0)
    for wheel in (1, 2, 3, 4):
        mine = [f for f in frames if f.arbitration_id == motor_thermal_id(wheel)]
        assert len(mine) == 20
        last = decode_motor_thermal(motor_thermal_id(wheel), mine[-1].data)
        assert last.temperature_c == pytest.approx(float(core.sim.temperature_c[wheel - 1]),
                                                   abs=0.05)


def test_chunked_advance_equals_one_advance() -> None:
    a, b = _core(seed=5), _core(seed=5)
    fa = a.advance_to(1.5)
    fb: list = []
    t = 0.0
    while t < 1.5 - 1e-9:
        t = min(1.5, t + 0.0137)
        fb += b.advance_to(t)
    assert [(f.arbitration_id, f.data) for f in fa] == [(f.arbitration_id, f.data) for f in fb]


def test_inject_changes_only_the_faulted_wheel_current() -> None:
    core = _core()
    core.advance_to(6.0)
    before = [f for f in core.advance_to(7.0) if f.arbitration_id in MOTOR_TELEMETRY_IDS]
    reply = core.handle(InjectRequest(2, ShortCircuitModel.B, 0.3))
    assert reply.ok and "wheel 2" in reply.message
    core.advance_to(8.0)
    after = [f for f in core.advance_to(9.0) if f.arbitration_id in MOTOR_TELEMETRY_IDS]

    def mean_current(frames: list, wheel: int) -> float:
        vals = [decode_motor_telemetry(f.arbitration_id, f.data).current_a for f in frames
                if f.arbitration_id == MOTOR_TELEMETRY_IDS[wheel - 1]]
        return float(np.mean(vals))

    assert mean_current(after, 2) > 1.8 * mean_current(before, 2)
    assert abs(mean_current(after, 1) - mean_current(before, 1)) < 0.5 * mean_current(before, 1)
    status = core.handle(StatusRequest()).status
    assert status is not None and len(status.faults) == 1 and status.faults[0].wheel == 2
    assert core.handle(ClearRequest(2)).ok
    status = core.handle(StatusRequest()).status
    assert status is not None and status.faults == ()


def test_status_reports_time_and_frames() -> None:
    core = _core()
    core.advance_to(0.5)
    status = core.handle(StatusRequest()).status
    assert status is not None
    assert status.t_s == pytest.approx(0.5)
    assert status.frames_sent == {1: 50, 2: 50, 3: 50, 4: 50}


@pytest.mark.parametrize("rate", [5.0, 1001.0, float("nan"), 0.0])
def test_rate_outside_contract_is_refused(rate: float) -> None:
    with pytest.raises(ValueError, match="rate"):
        check_rate(rate)
