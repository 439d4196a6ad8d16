"""The frame codec: layout from the contract, round trips, saturation, DBC, fast decoders."""

from __future__ import annotations

import math
from importlib import resources

import cantools
import pytest
from hypothesis import given
from hypothesis import strategies as st

from protocols.checker import FrameChecker, Verdict
from protocols.crc import crc8_sae_j1850_bitwise
from protocols.errors import FrameError
from protocols.telemetry import (
    EMULATOR_STATUS_ID,
    FRAME_IDS,
    MOTOR_CYCLE_S_DEFAULT,
    MOTOR_TELEMETRY_IDS,
    MOTOR_THERMAL_IDS,
    POSE_CYCLE_S,
    ROVER_POSE_ID,
    STATUS_CYCLE_S,
    THERMAL_CYCLE_S,
    AliveCounters,
    EmulatorStatus,
    MotorSample,
    RoverPose,
    ThermalSample,
    Wheel,
    cycle_time_s,
    decode_emulator_status,
    decode_emulator_status_fast,
    decode_frame,
    decode_motor_telemetry,
    decode_motor_telemetry_fast,
    decode_motor_thermal,
    decode_motor_thermal_fast,
    decode_rover_pose,
    decode_rover_pose_fast,
    encode_emulator_status,
    encode_emulator_status_reference,
    encode_motor_telemetry,
    encode_motor_telemetry_reference,
    encode_motor_thermal,
    encode_motor_thermal_reference,
    encode_rover_pose,
    encode_rover_pose_reference,
    encode_sample,
    load_database,
    motor_cycle_s,
    motor_telemetry_id,
    motor_thermal_id,
    next_counter,
    wheel_of,
    wrap_heading_rad,
)

CURRENT_LSB = 0.001
SPEED_LSB = 0.01
VOLTAGE_LSB = 0.001
POSITION_LSB = 0.01
HEADING_LSB = 0.0001

wheels = st.sampled_from([1, 2, 3, 4])
counters = st.integers(min_value=0, max_value=15)


def signed(raw: int, bits: int) -> int:
    return raw - (1 << bits) if raw & (1 << (bits - 1)) else raw


def field(data: bytes, start: int, length: int) -> int:
    """Bits ``start .. start+length-1`` of a little-endian frame (contract bit numbering)."""
    return (int.from_bytes(data, "little") >> start) & ((1 << length) - 1)


def within(decoded: float, sent: float, lsb: float) -> bool:
    return abs(decoded - sent) <= 0.5 * lsb + 1e-9


def valid_frame(arbitration_id: int, payload7: bytes, clear_reserved: bool = True) -> bytes:
    """Any payload made valid: reserved bits cleared, CRC by the reference implementation."""
    body = bytearray(payload7)
    if clear_reserved:
        body[6] &= 0x0F
    crc = crc8_sae_j1850_bitwise(bytes((arbitration_id & 0xFF, arbitration_id >> 8)) + body)
    return bytes(body) + bytes([crc])


# ---------------------------------------------------------------------------- layout


def test_motor_frame_matches_the_contract_by_hand() -> None:
    # 1 A -> 1000 = 0x03E8, 10 rad/s -> 1000, 7 V -> 7000 = 0x1B58, counter 5.
    data = encode_motor_telemetry(1, 1.0, 10.0, 7.0, 5)
    body = bytes.fromhex("E803E803581B05")
    assert data[:7] == body
    assert data[7] == crc8_sae_j1850_bitwise(bytes((0x01, 0x02)) + body)


@given(
    wheels,
    st.floats(-32.768, 32.767),
    st.floats(-327.68, 327.67),
    st.floats(-32.768, 32.767),
    counters,
)
def test_motor_bit_layout(wheel: int, current: float, speed: float, volt: float, c: int) -> None:
    data = encode_motor_telemetry(wheel, current, speed, volt, c)
    assert len(data) == 8
    assert within(signed(field(data, 0, 16), 16) * CURRENT_LSB, current, CURRENT_LSB)
    assert within(signed(field(data, 16, 16), 16) * SPEED_LSB, speed, SPEED_LSB)
    assert within(signed(field(data, 32, 16), 16) * VOLTAGE_LSB, volt, VOLTAGE_LSB)
    assert field(data, 48, 4) == c
    assert field(data, 52, 4) == 0
    arbitration_id = 0x200 + wheel
    ident = bytes((arbitration_id & 0xFF, arbitration_id >> 8))
    assert field(data, 56, 8) == crc8_sae_j1850_bitwise(ident + data[:7])


def test_ids_and_wheels() -> None:
    assert MOTOR_TELEMETRY_IDS == (0x201, 0x202, 0x203, 0x204)
    assert [wheel_of(i) for i in MOTOR_TELEMETRY_IDS] == [1, 2, 3, 4]
    assert wheel_of(0x201) is Wheel.FRONT_LEFT and wheel_of(0x204) is Wheel.REAR_RIGHT
    assert [motor_telemetry_id(w) for w in (1, 2, 3, 4)] == list(MOTOR_TELEMETRY_IDS)
    assert EMULATOR_STATUS_ID not in MOTOR_TELEMETRY_IDS
    assert ROVER_POSE_ID not in MOTOR_TELEMETRY_IDS
    for bad in (0x200, 0x205, EMULATOR_STATUS_ID, -1):
        with pytest.raises(FrameError):
            wheel_of(bad)
    for bad_wheel in (0, 5):
        with pytest.raises(FrameError):
            motor_telemetry_id(bad_wheel)


# ---------------------------------------------------------------------------- round trips


@given(
    wheels,
    st.floats(-32.768, 32.767),
    st.floats(-327.68, 327.67),
    st.floats(-32.768, 32.767),
    counters,
)
def test_motor_round_trip_within_half_lsb(
    wheel: int, current: float, speed: float, volt: float, c: int
) -> None:
    data = encode_motor_telemetry(wheel, current, speed, volt, c)
    for sample in (
        decode_motor_telemetry(0x200 + wheel, data),
        decode_motor_telemetry_fast(0x200 + wheel, data),
    ):
        assert sample.wheel == wheel
        assert within(sample.current_a, current, CURRENT_LSB)
        assert within(sample.speed_rad_s, speed, SPEED_LSB)
        assert within(sample.voltage_v, volt, VOLTAGE_LSB)
        assert sample.counter == c


@given(
    st.floats(-327.68, 327.67),
    st.floats(-327.68, 327.67),
    st.floats(-1e4, 1e4),
    counters,
)
def test_pose_round_trip(x: float, y: float, heading: float, c: int) -> None:
    data = encode_rover_pose(x, y, heading, c)
    pose = decode_rover_pose(data)
    assert pose == decode_rover_pose_fast(data)
    assert within(pose.x_m, x, POSITION_LSB) and within(pose.y_m, y, POSITION_LSB)
    # Compare headings as angles: the wrapped value may sit on either side of +-pi.
    diff = math.remainder(pose.heading_rad - heading, 2 * math.pi)
    assert abs(diff) <= 0.5 * HEADING_LSB + 1e-9
    assert -math.pi - HEADING_LSB <= pose.heading_rad <= math.pi + HEADING_LSB
    assert pose.counter == c


@given(
    st.integers(min_value=-(2**40), max_value=2**40),
    st.booleans(),
    st.booleans(),
    st.booleans(),
    st.booleans(),
    st.integers(min_value=0, max_value=4095),
    counters,
)
def test_status_round_trip(
    t_ms: int, running: bool, realtime: bool, overrun: bool, stopping: bool, rate: int, c: int
) -> None:
    data = encode_emulator_status(
        t_ms,
        running=running,
        realtime=realtime,
        overrun=overrun,
        stopping=stopping,
        motor_rate_hz=rate,
        counter=c,
    )
    expected = EmulatorStatus(t_ms % 2**32, running, realtime, overrun, stopping, rate, c)
    assert decode_emulator_status(data) == expected
    assert decode_emulator_status_fast(data) == expected
    assert field(data, 0, 32) == t_ms % 2**32
    assert field(data, 36, 12) == rate


@given(st.sampled_from(MOTOR_TELEMETRY_IDS), st.binary(min_size=7, max_size=7))
def test_fast_motor_decoder_equals_cantools_on_every_valid_frame(
    arbitration_id: int, payload7: bytes
) -> None:
    data = valid_frame(arbitration_id, payload7)
    reference = decode_motor_telemetry(arbitration_id, data)
    fast = decode_motor_telemetry_fast(arbitration_id, data)
    assert fast == reference
    # Identical floats, not merely close ones.
    assert [fast.current_a, fast.speed_rad_s, fast.voltage_v] == [
        reference.current_a,
        reference.speed_rad_s,
        reference.voltage_v,
    ]
    assert decode_frame(arbitration_id, data) == reference
    assert encode_sample(reference) == (arbitration_id, data)


@given(st.binary(min_size=7, max_size=7))
def test_fast_status_and_pose_decoders_equal_cantools(payload7: bytes) -> None:
    status = valid_frame(EMULATOR_STATUS_ID, payload7)
    assert decode_emulator_status_fast(status) == decode_emulator_status(status)
    assert encode_sample(decode_emulator_status(status)) == (EMULATOR_STATUS_ID, status)
    pose = valid_frame(ROVER_POSE_ID, payload7)
    assert decode_rover_pose_fast(pose) == decode_rover_pose(pose)
    assert decode_frame(ROVER_POSE_ID, pose) == decode_rover_pose(pose)


# ---------------------------------------------------------------------------- saturation


@pytest.mark.parametrize(
    ("kwarg", "limit_lo", "limit_hi"),
    [
        ("current_a", -32.768, 32.767),
        ("speed_rad_s", -327.68, 327.67),
        ("voltage_v", -32.768, 32.767),
    ],
)
def test_motor_values_saturate(kwarg: str, limit_lo: float, limit_hi: float) -> None:
    base = {"current_a": 0.5, "speed_rad_s": 12.0, "voltage_v": 7.0}
    for value, limit in (
        (1e9, limit_hi),
        (math.inf, limit_hi),
        (-1e9, limit_lo),
        (-math.inf, limit_lo),
        (limit_hi + 0.0004, limit_hi),
    ):
        args = {**base, kwarg: value}
        sample = decode_motor_telemetry(0x203, encode_motor_telemetry(3, counter=0, **args))
        assert getattr(sample, kwarg) == pytest.approx(limit, abs=1e-9)
        other = [k for k in base if k != kwarg]
        for k in other:
            assert getattr(sample, k) == pytest.approx(base[k], abs=1e-9)


def test_pose_saturates_positions_and_refuses_nonfinite_heading() -> None:
    pose = decode_rover_pose(encode_rover_pose(1e6, -math.inf, 0.0, 1))
    assert pose.x_m == pytest.approx(327.67) and pose.y_m == pytest.approx(-327.68)
    for heading in (math.nan, math.inf, -math.inf):
        with pytest.raises(FrameError):
            encode_rover_pose(0.0, 0.0, heading, 0)


def test_status_rate_saturates() -> None:
    status = decode_emulator_status(
        encode_emulator_status(0, running=True, realtime=True, motor_rate_hz=1e6, counter=0)
    )
    assert status.motor_rate_hz == 4095


def test_nan_and_bad_arguments_raise_frame_error() -> None:
    for args in ((math.nan, 0.0, 0.0), (0.0, math.nan, 0.0), (0.0, 0.0, math.nan)):
        with pytest.raises(FrameError):
            encode_motor_telemetry(1, *args, counter=0)
    with pytest.raises(FrameError):
        encode_motor_telemetry(1, "x", 0.0, 0.0, 0)  # type: ignore[arg-type]
    for counter in (-1, 16, 1.5):
        with pytest.raises(FrameError):
            encode_motor_telemetry(1, 0.0, 0.0, 0.0, counter)  # type: ignore[arg-type]
    with pytest.raises(FrameError):
        encode_motor_telemetry(0, 0.0, 0.0, 0.0, 0)
    with pytest.raises(FrameError):
        encode_emulator_status(1.5, running=True, realtime=True, counter=0)  # type: ignore[arg-type]
    with pytest.raises(FrameError):
        encode_emulator_status(0, running=True, realtime=True, motor_rate_hz=math.nan, counter=0)
    with pytest.raises(FrameError):
        encode_sample("not a sample")  # type: ignore[arg-type]


# ---------------------------------------------------------------------------- decode errors


@pytest.mark.parametrize("decoder", [decode_motor_telemetry, decode_motor_telemetry_fast])
def test_motor_decoders_refuse_what_does_not_fit(decoder: object) -> None:
    assert callable(decoder)
    good = encode_motor_telemetry(2, 0.3, 4.0, 6.5, 9)
    assert decoder(0x202, good) == MotorSample(Wheel.FRONT_RIGHT, 0.3, 4.0, 6.5, 9)
    bad_crc = good[:7] + bytes([good[7] ^ 0x01])
    reserved = valid_frame(0x202, good[:6] + bytes([good[6] | 0x10]), clear_reserved=False)
    for ident, data in (
        (0x202, good[:7]),
        (0x202, good + b"\x00"),
        (0x202, bad_crc),
        (0x202, reserved),
        (0x203, good),  # another wheel's ID: the CRC covers the ID
        (0x205, good),
    ):
        with pytest.raises(FrameError):
            decoder(ident, data)


def test_status_and_pose_decoders_refuse_bad_frames() -> None:
    status = encode_emulator_status(1, running=True, realtime=True, counter=0)
    pose = encode_rover_pose(1.0, 2.0, 0.5, 0)
    for decoder, data in (
        (decode_emulator_status, status),
        (decode_emulator_status_fast, status),
        (decode_rover_pose, pose),
        (decode_rover_pose_fast, pose),
    ):
        decoder(data)
        with pytest.raises(FrameError):
            decoder(data[:7] + bytes([data[7] ^ 0x80]))
        with pytest.raises(FrameError):
            decoder(data[:5])
    # The status frame does not pass as a pose (the CRC covers the identifier).
    with pytest.raises(FrameError):
        decode_rover_pose(status)
    with pytest.raises(FrameError):
        decode_frame(0x7FF, status)


# ---------------------------------------------------------------------------- DBC


def test_dbc_is_package_data_and_loads_with_cantools() -> None:
    path = resources.files("protocols").joinpath("rover_hil.dbc")
    assert path.is_file()
    db = load_database()
    assert load_database() is db
    assert sorted(m.frame_id for m in db.messages) == sorted(FRAME_IDS)
    assert {n.name for n in db.nodes} == {"EMULATOR", "GROUND_STATION"}
    for message in db.messages:
        assert message.length == 8
        assert not message.is_extended_frame
        assert message.senders == ["EMULATOR"]
        assert message.comment
        names = {s.name for s in message.signals}
        assert {"AliveCounter", "Reserved", "Crc"} <= names
        # The ground truth of injected faults never goes on the bus.
        assert not any("fault" in n.lower() or "short" in n.lower() for n in names)
        crc = message.get_signal_by_name("Crc")
        assert (crc.start, crc.length) == (56, 8)
        counter = message.get_signal_by_name("AliveCounter")
        assert (counter.start, counter.length, counter.minimum, counter.maximum) == (48, 4, 0, 15)


def test_dbc_cycle_times_and_scales_match_the_code() -> None:
    assert cycle_time_s(0x201) == MOTOR_CYCLE_S_DEFAULT
    assert all(cycle_time_s(i) == MOTOR_CYCLE_S_DEFAULT for i in MOTOR_TELEMETRY_IDS)
    assert cycle_time_s(EMULATOR_STATUS_ID) == STATUS_CYCLE_S
    assert cycle_time_s(ROVER_POSE_ID) == POSE_CYCLE_S
    motor = load_database().get_message_by_frame_id(0x201)
    scales = {s.name: (s.scale, s.is_signed, s.length) for s in motor.signals}
    assert scales["ArmatureCurrent"] == (CURRENT_LSB, True, 16)
    assert scales["WheelSpeed"] == (SPEED_LSB, True, 16)
    assert scales["ArmatureVoltage"] == (VOLTAGE_LSB, True, 16)


@given(wheels, st.floats(-40, 40), st.floats(-400, 400), st.floats(-40, 40), counters)
def test_plain_cantools_decodes_what_the_codec_encodes(
    wheel: int, current: float, speed: float, volt: float, c: int
) -> None:
    with resources.as_file(resources.files("protocols").joinpath("rover_hil.dbc")) as path:
        db = cantools.database.load_file(str(path))
    data = encode_motor_telemetry(wheel, current, speed, volt, c)
    values = db.decode_message(0x200 + wheel, data)
    assert isinstance(values, dict)
    assert within(float(values["ArmatureCurrent"]), min(max(current, -32.768), 32.767), 0.001)
    assert within(float(values["WheelSpeed"]), min(max(speed, -327.68), 327.67), 0.01)
    assert values["AliveCounter"] == c and values["Reserved"] == 0
    assert values["Crc"] == data[7]


def test_motor_rate_range() -> None:
    assert motor_cycle_s() == pytest.approx(0.01)
    assert motor_cycle_s(10.0) == pytest.approx(0.1)
    assert motor_cycle_s(1000.0) == pytest.approx(0.001)
    for rate in (9.9, 1000.1, math.nan):
        with pytest.raises(FrameError):
            motor_cycle_s(rate)


# ---------------------------------------------------------------------------- counters


def test_counters_count_modulo_16_per_id() -> None:
    assert [next_counter(c) for c in (0, 14, 15)] == [1, 15, 0]
    counters_ = AliveCounters()
    first = [counters_.take(0x201) for _ in range(18)]
    assert first == [*range(16), 0, 1]
    assert counters_.take(0x202) == 0
    counters_.reset()
    assert counters_.take(0x201) == 0


def test_wrap_heading() -> None:
    assert wrap_heading_rad(math.pi) == pytest.approx(-math.pi)
    assert wrap_heading_rad(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_heading_rad(-0.25) == pytest.approx(-0.25)


def test_samples_are_frozen() -> None:
    sample = MotorSample(Wheel.REAR_LEFT, 0.1, 0.2, 0.3, 4)
    with pytest.raises(AttributeError):
        sample.current_a = 1.0  # type: ignore[misc]
    with pytest.raises(AttributeError):
        RoverPose(0.0, 0.0, 0.0, 0).x_m = 1.0  # type: ignore[misc]


# ------------------------------------------------------------------------ the cantools-free codec

finite_or_not = st.one_of(st.floats(allow_nan=False), st.sampled_from([0.0005, -0.0005, 32.7675]))


@given(wheels, finite_or_not, finite_or_not, finite_or_not, counters)
def test_fast_motor_encoder_equals_the_cantools_reference(
    wheel: int, current: float, speed: float, volt: float, c: int
) -> None:
    assert encode_motor_telemetry(wheel, current, speed, volt, c) == (
        encode_motor_telemetry_reference(wheel, current, speed, volt, c))


@given(st.floats(allow_nan=False), st.floats(allow_nan=False),
       st.floats(allow_nan=False, allow_infinity=False, min_value=-1e6, max_value=1e6), counters)
def test_fast_pose_encoder_equals_the_cantools_reference(
    x: float, y: float, heading: float, c: int
) -> None:
    assert encode_rover_pose(x, y, heading, c) == encode_rover_pose_reference(x, y, heading, c)


@given(st.integers(0, 1 << 40), st.booleans(), st.booleans(), st.booleans(), st.booleans(),
       st.floats(allow_nan=False), counters)
def test_fast_status_encoder_equals_the_cantools_reference(
    t_ms: int, running: bool, realtime: bool, overrun: bool, stopping: bool, rate: float, c: int
) -> None:
    kwargs = dict(running=running, realtime=realtime, overrun=overrun, stopping=stopping,
                  motor_rate_hz=rate, counter=c)
    assert encode_emulator_status(t_ms, **kwargs) == (  # type: ignore[arg-type]
        encode_emulator_status_reference(t_ms, **kwargs))  # type: ignore[arg-type]


@given(wheels, finite_or_not, counters)
def test_thermal_codec_equals_the_cantools_reference(wheel: int, temp: float, c: int) -> None:
    data = encode_motor_thermal(wheel, temp, c)
    assert data == encode_motor_thermal_reference(wheel, temp, c)
    ident = motor_thermal_id(wheel)
    fast = decode_motor_thermal_fast(ident, data)
    assert fast == decode_motor_thermal(ident, data) == decode_frame(ident, data)
    assert fast.wheel == wheel and fast.counter == c
    assert within(fast.temperature_c, min(max(temp, -3276.8), 3276.7), 0.1)
    assert encode_sample(fast) == (ident, data)


def test_thermal_frame_by_hand_and_its_refusals() -> None:
    # 45.3 degC -> 453 = 0x01C5, counter 7 (docs/wire_contract.md).
    data = encode_motor_thermal(2, 45.3, 7)
    assert data.hex(" ").upper() == "C5 01 00 00 00 00 07 6A"
    assert MOTOR_THERMAL_IDS == (0x221, 0x222, 0x223, 0x224)
    assert cycle_time_s(0x221) == THERMAL_CYCLE_S
    message = load_database().get_message_by_frame_id(0x221)
    assert message.cycle_time == 100
    assert message.get_signal_by_name("WindingTemperature").scale == 0.1
    spare = bytearray(data)
    spare[3] = 1
    spare[7] = crc8_sae_j1850_bitwise(bytes((0x22, 0x02)) + bytes(spare[:7]))
    for decoder in (decode_motor_thermal, decode_motor_thermal_fast):
        with pytest.raises(FrameError):
            decoder(0x222, bytes(spare))
        with pytest.raises(FrameError):
            decoder(0x201, data)
    with pytest.raises(FrameError):
        encode_motor_thermal(5, 20.0, 0)
    with pytest.raises(FrameError):
        encode_motor_thermal(1, math.nan, 0)
    assert FrameChecker().check(0x222, bytes(spare)).verdict is Verdict.BAD_FORMAT
    result = FrameChecker().check(0x222, data)
    assert result.verdict is Verdict.INITIAL and result.wheel == 2
    assert isinstance(result.sample, ThermalSample)


def test_the_hot_path_does_not_load_cantools() -> None:
    import subprocess
    import sys

    code = ("import sys, protocols.checker as c, protocols.telemetry as t; "
            "d = t.encode_motor_telemetry(1, 0.5, 1.0, 2.0, 3); "
            "c.FrameChecker().check(0x201, d); t.decode_frame(0x201, d); "
            "print('cantools' in sys.modules, 'can' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60, check=True)
    assert done.stdout.split() == ["False", "False"]
