"""StreamMonitor: each wheel's stream judged as a sequence; attacks that used to become shorts.

The unit tests feed hand-made frames to the checker and the stream monitor. The attack tests at
the end run the emulator core (healthy rover, seeded) through the whole monitor pipeline with a
spoofer's frames merged in, and assert an integrity alert within 1 s and no short circuit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from emulator.faults import FaultModel, Schedule, ShortCircuitFault
from emulator.mission import resolve_mission
from emulator.runtime import EmulatorCore
from emulator.sim import RoverSim
from ground_station.pipeline import MonitorPipeline
from protocols.alerts import AlertKind, AlertRecord, AlertState
from protocols.checker import FrameChecker
from protocols.crc import frame_crc
from protocols.motor import TABLE_I, NominalMotor
from protocols.stream import (
    IntegrityReason,
    Plausibility,
    PlausibilityCheck,
    StreamMonitor,
    StreamVerdict,
)
from protocols.telemetry import (
    MotorSample,
    encode_emulator_status,
    encode_motor_telemetry,
    encode_motor_thermal,
)

PERIOD_S = 0.01
W3 = 0x203


@dataclass
class Harness:
    """A checker and a stream monitor, fed together as the pipeline does."""

    checker: FrameChecker
    streams: StreamMonitor

    @classmethod
    def new(cls) -> Harness:
        return cls(FrameChecker(), StreamMonitor())

    def feed(self, t_s: float, ident: int, data: bytes) -> StreamVerdict:
        result = self.checker.check(ident, data)
        verdict = self.streams.on_frame(t_s, result, data)
        assert verdict is not None
        return verdict


def motor(counter: int, current_a: float = 0.5, wheel: int = 3) -> bytes:
    return encode_motor_telemetry(wheel, current_a, 14.0, 6.0, counter % 16)


def genuine(h: Harness, n: int, t0_s: float = 0.0, c0: int = 0) -> list[StreamVerdict]:
    """``n`` clean frames of wheel 3 at 100 Hz; the current carries the index."""
    return [h.feed(t0_s + i * PERIOD_S, W3, motor(c0 + i, 0.5 + 0.001 * i)) for i in range(n)]


# ---------------------------------------------------------------------------- clean streams


def test_a_clean_stream_is_consistent_and_released_one_frame_late() -> None:
    h = Harness.new()
    verdicts = genuine(h, 50)
    assert all(v.consistent and not v.held and v.reason is None for v in verdicts)
    assert verdicts[0].release is None
    released = [v.release for v in verdicts[1:]]
    assert all(isinstance(s, MotorSample) for s in released)
    assert [round(s.current_a, 3) for s in released if s is not None] == [
        round(0.5 + 0.001 * i, 3) for i in range(49)]
    assert verdicts[1].release_t_s == 0.0
    assert h.streams.lost_by_time(W3) == 0 and h.streams.lost_by_counter(W3) == 0


def test_a_sender_that_stalls_and_catches_up_is_no_anomaly() -> None:
    h = Harness.new()
    genuine(h, 20)
    # 300 ms of nothing, then the 30 frames that fell due arrive 0.1 ms apart.
    late = [h.feed(0.5 + i * 1e-4, W3, motor(20 + i)) for i in range(30)]
    assert all(v.consistent and v.reason is None for v in late)
    assert h.streams.lost_by_time(W3) <= 1  # the clock's count is exact to +-1 frame


def test_a_long_hole_is_counted_by_the_clock() -> None:
    h = Harness.new()
    genuine(h, 10)
    # 6 s of silence: the 4-bit counter cannot tell 600 lost frames from a few. The checker
    # takes the resumed stream after three frames in sequence.
    for i in range(3):
        h.feed(6.09 + i * PERIOD_S, W3, motor(610 + i))
    assert h.streams.lost_by_counter(W3) < 16
    assert h.streams.lost_by_time(W3) == pytest.approx(601, abs=1)
    assert h.streams.lost(W3) == h.streams.lost_by_time(W3)
    assert h.streams.consistent(3)


def test_a_real_loss_is_no_anomaly() -> None:
    h = Harness.new()
    genuine(h, 10)
    v = h.feed(0.09 + 4 * PERIOD_S, W3, motor(13))  # three frames lost, time agrees
    assert v.reason is None and v.consistent
    assert h.streams.lost_by_counter(W3) == 3 and h.streams.lost_by_time(W3) == 3


def test_an_emulator_restart_is_no_conflict() -> None:
    h = Harness.new()
    genuine(h, 37)
    verdicts = genuine(h, 30, t0_s=2.0, c0=0)  # counters start again at 0 after 1.6 s
    assert all(v.consistent for v in verdicts)


# ---------------------------------------------------------------------------- attacks, unit


def test_same_counter_different_content_is_a_conflict_at_once() -> None:
    h = Harness.new()
    genuine(h, 20)
    forged = h.feed(0.195, W3, motor(20, 30.0))  # one ahead of the real counter, 30 A
    assert forged.consistent and forged.release is not None  # the counter cannot tell yet
    real = h.feed(0.20, W3, motor(20, 0.52))  # the genuine frame: "repeated", other content
    assert real.reason is IntegrityReason.CONTENT_CONFLICT
    assert not real.consistent and real.changed and real.held
    assert real.release is None
    # The forged 30 A sample was pending and is never released.
    following = genuine(h, 50, t0_s=0.21, c0=21)
    assert all(v.release is None or v.release.current_a < 1.0 for v in following)


def test_a_stuck_counter_raises_the_alarm() -> None:
    h = Harness.new()
    genuine(h, 20)
    verdicts = [h.feed(0.2 + i * PERIOD_S, W3, motor(20)) for i in range(5)]  # frozen frame
    assert verdicts[1].reason is IntegrityReason.REPEATED
    assert not verdicts[3].consistent
    assert all(v.release is None for v in verdicts[1:])


def test_random_counters_raise_the_alarm() -> None:
    h = Harness.new()
    genuine(h, 20)
    rng = np.random.default_rng(7)
    verdicts = [h.feed(0.2 + i * PERIOD_S, W3, motor(int(rng.integers(16)), 0.6))
                for i in range(20)]
    assert not verdicts[-1].consistent
    assert {v.reason for v in verdicts} & {IntegrityReason.COUNTER_AHEAD,
                                           IntegrityReason.REPEATED}


def test_two_interleaved_sources_raise_the_alarm() -> None:
    h = Harness.new()
    verdicts = []
    for i in range(40):
        verdicts.append(h.feed(i * PERIOD_S, W3, motor(i, 0.5)))
        verdicts.append(h.feed(i * PERIOD_S + 0.003, W3, motor(i + 7, 0.9)))
    assert not verdicts[-1].consistent
    first_alarm = next(k for k, v in enumerate(verdicts) if not v.consistent)
    assert first_alarm < 10


def test_too_many_frames_with_a_consistent_counter_is_a_wrong_period() -> None:
    h = Harness.new()
    for k in range(4):  # the emulator says 100 Hz
        data = encode_emulator_status(100 * k, running=True, realtime=True, motor_rate_hz=100,
                                      counter=k % 16)
        h.streams.on_status(k * 0.1, h.checker.check(0x210, data).sample)  # type: ignore[arg-type]
    verdicts = [h.feed(0.4 + i * PERIOD_S / 3, W3, motor(i)) for i in range(400)]  # 300 Hz
    assert any(v.reason is IntegrityReason.TOO_MANY_FRAMES for v in verdicts)
    assert not verdicts[-1].consistent


def test_the_alarm_clears_after_a_quiet_stretch_and_samples_flow_again() -> None:
    h = Harness.new()
    genuine(h, 20)
    h.feed(0.195, W3, motor(20, 30.0))
    h.feed(0.20, W3, motor(20, 0.52))
    assert not h.streams.consistent(3)
    after = genuine(h, 300, t0_s=0.21, c0=21)
    cleared = next(k for k, v in enumerate(after) if v.changed)
    assert after[cleared].consistent
    assert after[cleared].release is None and after[cleared + 1].release is not None
    assert all(v.release is None for v in after[:cleared])


def test_other_wheels_are_not_affected() -> None:
    h = Harness.new()
    for i in range(20):
        h.feed(i * PERIOD_S, W3, motor(i))
        h.feed(i * PERIOD_S, 0x201, motor(i, wheel=1))
    h.feed(0.195, W3, motor(20, 30.0))
    h.feed(0.20, W3, motor(20, 0.52))
    assert not h.streams.consistent(3)
    assert h.streams.consistent(1)


def test_rejected_frames_and_other_identifiers() -> None:
    h = Harness.new()
    genuine(h, 5)
    bad = bytearray(motor(5))
    bad[0] ^= 1
    v = h.feed(0.05, W3, bytes(bad))  # BAD_CRC: not judged here, counted as corrupt elsewhere
    assert v.reason is None and v.release is None
    status = encode_emulator_status(100, running=True, realtime=True, counter=0)
    assert h.streams.on_frame(0.05, h.checker.check(0x210, status), status) is None


def test_one_late_status_frame_does_not_move_the_period() -> None:
    h = Harness.new()
    for k in range(25):
        status = encode_emulator_status(100 * k, running=True, realtime=True, counter=k % 16)
        result = h.checker.check(0x210, status)
        late = 0.3 if k == 1 else 0.0  # the second status frame 300 ms late
        h.streams.on_status(k * 0.1 + late, result.sample)  # type: ignore[arg-type]
    assert h.streams.period_s(W3) == pytest.approx(0.01, rel=0.01)


def test_a_forged_status_frame_does_not_change_the_period() -> None:
    h = Harness.new()

    def status(k: int, rate_hz: float) -> None:
        data = encode_emulator_status(100 * k, running=True, realtime=True,
                                      motor_rate_hz=rate_hz, counter=k % 16)
        h.streams.on_status(k * 0.1, h.checker.check(0x210, data).sample)  # type: ignore[arg-type]

    for k in range(5):
        status(k, 100)
    status(5, 1000)  # one forged claim of 1000 Hz
    status(6, 100)
    assert h.streams.period_s(W3) == pytest.approx(0.01)
    for k in range(7, 10):  # a rate that really changed: three in a row
        status(k, 250)
    assert h.streams.period_s(W3) == pytest.approx(0.004)


def test_thermal_frames_are_judged_at_their_own_period() -> None:
    h = Harness.new()
    verdicts = [h.feed(i * 0.1, 0x223, encode_motor_thermal(3, 30.0 + 0.1 * i, i % 16))
                for i in range(20)]
    assert all(v.consistent and v.reason is None for v in verdicts)
    assert verdicts[-1].release is not None


def test_status_frames_set_the_period_of_a_fast_log() -> None:
    h = Harness.new()
    # A log recorded 5 times faster than real time: 2 ms between frames of one wheel.
    for k in range(12):
        status = encode_emulator_status(100 * k, running=True, realtime=False, counter=k)
        result = h.checker.check(0x210, status)
        assert result.sample is not None
        h.streams.on_status(k * 0.02, result.sample)  # type: ignore[arg-type]
    assert h.streams.period_s(W3) == pytest.approx(0.002, rel=0.05)
    verdicts = [h.feed(0.3 + i * 0.002, W3, motor(i)) for i in range(300)]
    assert all(v.consistent for v in verdicts)


# ---------------------------------------------------------------------------- plausibility


def test_the_fdi_holds_a_conflicted_wheel_without_calling_it_lost() -> None:
    from ground_station.fdi import RoverFdi

    fdi = RoverFdi("rover1")
    out = []
    for i in range(100):  # healthy frames, then 1 s of an inconsistent stream, then healthy
        t = i * 0.01
        out += fdi.on_sample(t, 3, 0.5, 14.0, 6.0)
        out += fdi.on_integrity(t, 3, True)
        out += fdi.on_tick(t)
    for i in range(100, 200):
        t = i * 0.01
        out += fdi.on_integrity(t, 3, False, "two frames with counter 4 and different content")
        out += fdi.on_tick(t)
    assert fdi.conflict_state(3) is AlertState.CONFIRMED
    for i in range(200, 300):
        t = i * 0.01
        out += fdi.on_integrity(t, 3, True)
        out += fdi.on_sample(t, 3, 0.5, 14.0, 6.0)
        out += fdi.on_tick(t)
    kinds = [(r.kind, r.state) for r in out]
    assert kinds == [(AlertKind.TELEMETRY_CONFLICT, AlertState.SUSPECTED),
                     (AlertKind.TELEMETRY_CONFLICT, AlertState.CONFIRMED),
                     (AlertKind.TELEMETRY_CONFLICT, AlertState.CLEARED)]
    assert out[0].wheel == 3 and "different content" in out[0].detail
    assert fdi.conflict_state(3) is None
    fdi.on_temperature(3.0, 3, 41.5)
    assert fdi.temperature_c(3) == 41.5 and fdi.temperature_c(1) is None


def test_plausibility_bounds_from_table_i() -> None:
    rule = Plausibility(TABLE_I)
    check = PlausibilityCheck(rule)
    assert rule.voltage_max_v == pytest.approx(12.0 * 1.1 + 0.5)
    # A Model B short lowers Ke: faster than the healthy no-load speed, but bounded.
    assert TABLE_I.no_load_speed_rad_s < rule.speed_max_rad_s / rule.speed_margin < 60.0
    # A Model B 90 % short at 7 V (17.4 A at 7.6 rad/s) is a short, not corruption.
    assert check.motor(17.43, 7.63, 7.0) is None
    assert check.motor(17.49, 1.40, 7.0) is None
    assert check.motor(0.48, 14.5, 7.0) is None
    # Impossible: 30 A with no voltage and no speed; a voltage above the supply; a speed
    # no shorted motor reaches.
    assert check.motor(30.0, 0.0, 0.0) is not None
    assert check.motor(0.4, 14.0, 20.0) is not None
    assert check.motor(0.4, 200.0, 7.0) is not None
    assert check.temperature(45.0) is None and check.temperature(900.0) is not None


def test_plausibility_follows_the_motor() -> None:
    stiff = NominalMotor(supply_voltage_v=24.0)
    assert Plausibility(stiff).voltage_max_v > Plausibility(TABLE_I).voltage_max_v
    with pytest.raises(ValueError):
        Plausibility(max_ratio=1.0)


def test_an_impossible_sample_is_withheld_and_flagged() -> None:
    h = Harness.new()
    genuine(h, 10)
    v = h.feed(0.10, W3, encode_motor_telemetry(3, 30.0, 0.0, 0.0, 10))
    assert v.implausible and v.reason is IntegrityReason.IMPLAUSIBLE
    nxt = h.feed(0.11, W3, motor(11))
    assert nxt.release is None  # the impossible sample never goes to the detector


# ---------------------------------------------------------------------------- attacks, end to end

ATTACK_START_S = 4.0
ATTACK_END_S = 7.0
RUN_S = 10.0


def _core(seed: int, faults: list[ShortCircuitFault] | None = None) -> EmulatorCore:
    sim = RoverSim(mission=resolve_mission("patrol"), faults=faults or [],
                   rng=np.random.default_rng(seed))
    return EmulatorCore(sim, "rover1", rng=np.random.default_rng(seed + 100))


Frame = tuple[float, int, bytes]


def _genuine(core: EmulatorCore | None = None) -> list[Frame]:
    core = core or _core(1)
    return [(f.t_s, f.arbitration_id, f.data) for f in core.advance_to(RUN_S)]


def _run(frames: list[Frame]) -> list[AlertRecord]:
    pipeline = MonitorPipeline("rover1")
    out: list[AlertRecord] = []
    for t, ident, data in sorted(frames, key=lambda f: f[0]):
        out += pipeline.on_frame(t, ident, data)
    return out


def _attacked_wheel3(real: list[Frame]) -> list[Frame]:
    return [f for f in real if f[1] == W3 and ATTACK_START_S <= f[0] < ATTACK_END_S]


def _stuck(real: list[Frame]) -> list[Frame]:
    # Valid-CRC frames with the counter stuck at 5, 2 ms after each genuine frame, 20 % more
    # current (what used to give a suspected short on wheel 3).
    out = []
    for t, _, data in _attacked_wheel3(real):
        current = int.from_bytes(data[0:2], "little", signed=True) * 0.001
        out.append((t + 0.002, W3, encode_motor_telemetry(3, current * 1.2, 14.0, 6.0, 5)))
    return out


def _random(real: list[Frame]) -> list[Frame]:
    rng = np.random.default_rng(11)
    out = []
    for t, _, data in _attacked_wheel3(real):
        sample = MotorSample(3, *(int.from_bytes(data[k:k + 2], "little", signed=True) * s
                                  for k, s in ((0, 0.001), (2, 0.01), (4, 0.001))), 0)  # type: ignore[arg-type]
        out.append((t + 0.004, W3, encode_motor_telemetry(
            3, sample.current_a * 1.13, sample.speed_rad_s, sample.voltage_v,
            int(rng.integers(16)))))
    return out


def _second_emulator(real: list[Frame]) -> list[Frame]:
    other = _core(2)
    frames = other.advance_to(ATTACK_END_S - ATTACK_START_S)
    return [(ATTACK_START_S + f.t_s + 0.003, f.arbitration_id, f.data) for f in frames]


def _forged_ahead(real: list[Frame]) -> list[Frame]:
    # 30 A with the counter one past the genuine one, 1 ms after it: the genuine frames that
    # follow are "repeated" to the frame checker.
    out = []
    for t, _, data in _attacked_wheel3(real):
        counter = (data[6] + 1) & 0x0F
        out.append((t + 0.001, W3, encode_motor_telemetry(3, 30.0, 12.0, 6.5, counter)))
    return out


@pytest.fixture(scope="module")
def real() -> list[Frame]:
    return _genuine()


def test_the_genuine_run_gives_no_alert(real: list[Frame]) -> None:
    assert _run(real) == []


@pytest.mark.parametrize("attack,wheels", [(_stuck, {3}), (_random, {3}),
                                           (_second_emulator, {1, 2, 3, 4}),
                                           (_forged_ahead, {3})],
                         ids=["stuck-counter", "random-counters", "second-emulator",
                              "forged-30A-ahead"])
def test_attacks_raise_an_integrity_alert_within_1s_and_no_short(
        real: list[Frame], attack: object, wheels: set[int]) -> None:
    records = _run(real + attack(real))  # type: ignore[operator]
    assert not [r for r in records if r.kind is AlertKind.SHORT_CIRCUIT], records
    conflict = [r for r in records if r.kind is AlertKind.TELEMETRY_CONFLICT
                and r.state is AlertState.SUSPECTED]
    assert {r.wheel for r in conflict} == wheels
    assert all(ATTACK_START_S <= r.t <= ATTACK_START_S + 1.0 for r in conflict)
    assert not [r for r in records if r.kind is AlertKind.TELEMETRY_LOST]
    cleared = [r for r in records if r.kind is AlertKind.TELEMETRY_CONFLICT
               and r.state is AlertState.CLEARED]
    assert cleared and cleared[-1].t > ATTACK_END_S


def test_a_real_short_is_still_confirmed() -> None:
    fault = ShortCircuitFault(2, FaultModel.B, 0.3, Schedule(onset_s=5.0))
    records = _run(_genuine(_core(1, [fault])))
    confirmed = [r for r in records if r.kind is AlertKind.SHORT_CIRCUIT
                 and r.state is AlertState.CONFIRMED]
    assert confirmed and confirmed[0].wheel == 2 and confirmed[0].model == "B"
    assert not [r for r in records if r.kind is AlertKind.TELEMETRY_CONFLICT]


# ---------------------------------------------------------------------------- properties


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(0.0, 0.05), st.sampled_from([0x201, 0x203, 0x223, 0x210]),
                          st.binary(min_size=0, max_size=9)), max_size=80))
def test_any_frames_give_a_verdict_and_never_raise(frames: list[tuple[float, int, bytes]]
                                                   ) -> None:
    h = Harness(FrameChecker(), StreamMonitor())
    t = 0.0
    for dt, ident, body in frames:
        t += dt
        data = body
        if len(body) == 8:  # make some of them valid, so they reach the sequence checks
            data = body[:6] + bytes([body[6] & 0x0F])
            data += bytes([frame_crc(ident, data)])
        result = h.checker.check(ident, data)
        verdict = h.streams.on_frame(t, result, data)
        assert verdict is None or verdict.wheel in (1, 2, 3, 4)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.floats(-0.3, 0.3), st.integers(0, 3)), min_size=50, max_size=400))
def test_a_genuine_stream_with_jitter_and_losses_never_alarms(
        steps: list[tuple[float, int]]) -> None:
    # Each step: timestamp jitter within +-0.3 period, and 0-3 frames lost before it.
    h = Harness.new()
    k = 0
    for jitter, lost in steps:
        k += 1 + lost
        v = h.feed((k + jitter) * PERIOD_S, W3, motor(k, 0.5))
        assert v.consistent and v.reason is None, (k, jitter, lost)


def test_the_summary_counts_a_long_hole_by_the_clock() -> None:
    pipeline = MonitorPipeline("rover1")
    for i in range(100):
        pipeline.on_frame(i * PERIOD_S, W3, motor(i))
    for i in range(700, 710):  # 6 s later
        pipeline.on_frame(i * PERIOD_S, W3, motor(i))
    row = dict(pipeline.summary_rows())["wheel 3"]
    assert row["lost"] == pytest.approx(600, abs=3)
    assert row.get("ok_some_lost", 0) <= 1


def test_a_healthy_but_lossy_link_raises_no_conflict_and_no_loss() -> None:
    """Duplicates re-sent a few ms later, frames 2 periods late (out of order), 3 % lost and
    jitter, as UDP links do: neither a conflict nor a lost wheel (the stream holds a frame for
    a moment, but the wheel is heard)."""
    from emulator.mission import builtin_mission
    from emulator.runtime import EmulatorCore
    from emulator.sim import RoverSim
    from ground_station.pipeline import MonitorPipeline
    from protocols.alerts import AlertKind

    sim = RoverSim(mission=builtin_mission("patrol"), rng=np.random.default_rng(1))
    frames = EmulatorCore(sim, "rover1", rng=np.random.default_rng(2)).advance_to(40.0)
    rng = np.random.default_rng(3)
    arrivals = []
    for f in frames:
        t = 1000.0 + f.t_s + rng.uniform(0.0, 0.004)
        r = rng.random()
        if r < 0.03:
            continue  # lost
        arrivals.append((t, f))
        if r < 0.045:
            arrivals.append((t + rng.uniform(0.001, 0.005), f))  # duplicate
        elif r < 0.06:
            arrivals[-1] = (t + 0.02, f)  # two periods late
    arrivals.sort(key=lambda a: a[0])
    pipeline = MonitorPipeline("rover1")
    kinds = {rec.kind for t, f in arrivals for rec in pipeline.on_frame(t, f.arbitration_id,
                                                                         f.data)}
    assert AlertKind.TELEMETRY_CONFLICT not in kinds and AlertKind.TELEMETRY_LOST not in kinds
    assert AlertKind.SHORT_CIRCUIT not in kinds
