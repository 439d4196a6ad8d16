"""The CAN frame codec of rover-hil: motor telemetry, motor thermal, emulator status, rover pose.

Every frame is a classical CAN data frame with an 11-bit identifier and 8 data bytes,
little-endian, described by ``rover_hil.dbc`` (shipped beside this module):

=========  ================  ============================================================
ID         frame             payload
=========  ================  ============================================================
0x201-204  MotorTelemetry    wheel 1-4: current 0.001 A, speed 0.01 rad/s, voltage 0.001 V
0x210      EmulatorStatus    simulated time ms (uint32, wraps), 4 flags, motor rate Hz
0x211      RoverPose         x, y 0.01 m, heading 0.0001 rad
0x221-224  MotorThermal      wheel 1-4: winding temperature 0.1 degC (int16), 10 Hz;
                             bytes 2-5 reserved (zero)
=========  ================  ============================================================

Bits 48-51 of every frame are the alive counter (+1 modulo 16 per frame of that ID), bits
52-55 are zero and byte 7 is the CRC-8/SAE-J1850 of :func:`protocols.crc.frame_crc`. No
frame carries the ground truth of injected faults.

Two codecs, one contract. The hot path (the encoders the emulator sends with, the ``*_fast``
decoders and :class:`~protocols.checker.FrameChecker`) is ``struct`` plus the 256-entry CRC
table and does not import cantools (importing cantools imports python-can: ~0.6 s of CPU at
every start). The cantools codec, driven by the DBC (:func:`load_database`,
:func:`decode_motor_telemetry`, :func:`encode_motor_telemetry_reference`, ...), is the
reference: the tests prove the two identical on every frame, so the DBC and the code cannot
drift apart. cantools is imported lazily, on the first call of a reference function.
Out-of-range values are saturated at the signal's DBC range (+-inf too); NaN is refused.

Measured with ``benchmarks/bench_codec.py`` (one core of the development machine, Python 3.11,
best of 7 over 100,000 distinct frames): cantools ``Message.decode`` alone ~520,000 frames/s;
:func:`decode_motor_telemetry` (cantools plus the length, CRC and reserved-bit checks)
~205,000 frames/s (4.9 us); :func:`decode_motor_telemetry_fast` ~740,000 frames/s (1.35 us);
the cantools encoder ~95,000 frames/s.

Pure: no I/O and no bus access.
"""

from __future__ import annotations

import dataclasses
import math
import operator
import struct
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache, partial
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final

from protocols.crc import frame_crc
from protocols.domain import Wheel
from protocols.errors import FrameError

if TYPE_CHECKING:
    from cantools.database.can import Database
    from cantools.database.can import Message as DbcMessage


MOTOR_TELEMETRY_IDS: Final[tuple[int, ...]] = (0x201, 0x202, 0x203, 0x204)
EMULATOR_STATUS_ID: Final = 0x210
ROVER_POSE_ID: Final = 0x211
MOTOR_THERMAL_IDS: Final[tuple[int, ...]] = (0x221, 0x222, 0x223, 0x224)
#: Every identifier of the contract, motor telemetry first.
FRAME_IDS: Final[tuple[int, ...]] = (
    *MOTOR_TELEMETRY_IDS, EMULATOR_STATUS_ID, ROVER_POSE_ID, *MOTOR_THERMAL_IDS)

FRAME_LENGTH: Final = 8
COUNTER_MODULUS: Final = 16
#: Mask of the reserved (always zero) bits 52-55 within data byte 6.
RESERVED_MASK_BYTE6: Final = 0xF0

MOTOR_RATE_HZ_DEFAULT: Final = 100.0
MOTOR_RATE_HZ_MIN: Final = 10.0
MOTOR_RATE_HZ_MAX: Final = 1000.0
#: Cycle times, equal to the DBC's GenMsgCycleTime attributes.
MOTOR_CYCLE_S_DEFAULT: Final = 0.010
STATUS_CYCLE_S: Final = 0.100
POSE_CYCLE_S: Final = 0.100
THERMAL_CYCLE_S: Final = 0.100

SIM_TIME_MODULUS_MS: Final = 1 << 32
#: File name of the DBC inside the ``protocols`` package.
DBC_NAME: Final = "rover_hil.dbc"

# Signal scales, identical to the DBC (the tests compare them with the loaded database).
CURRENT_A_PER_BIT: Final = 0.001
SPEED_RAD_S_PER_BIT: Final = 0.01
VOLTAGE_V_PER_BIT: Final = 0.001
POSITION_M_PER_BIT: Final = 0.01
HEADING_RAD_PER_BIT: Final = 0.0001
TEMPERATURE_C_PER_BIT: Final = 0.1

_WHEEL_BY_ID: Final[dict[int, Wheel]] = {0x200 + w: w for w in Wheel}
_WHEEL_BY_THERMAL_ID: Final[dict[int, Wheel]] = {0x220 + w: w for w in Wheel}
_CYCLE_S: Final[dict[int, float]] = {
    **{i: MOTOR_CYCLE_S_DEFAULT for i in MOTOR_TELEMETRY_IDS},
    EMULATOR_STATUS_ID: STATUS_CYCLE_S,
    ROVER_POSE_ID: POSE_CYCLE_S,
    **{i: THERMAL_CYCLE_S for i in MOTOR_THERMAL_IDS},
}
_TWO_PI: Final = 2.0 * math.pi


@dataclass(frozen=True, slots=True)
class MotorSample:
    """One decoded MotorTelemetry frame.

    ``wheel`` 1-4; ``current_a`` armature current in A; ``speed_rad_s`` wheel speed in rad/s
    (positive drives the rover forward); ``voltage_v`` armature voltage in V; ``counter``
    alive counter 0-15.
    """

    wheel: Wheel
    current_a: float
    speed_rad_s: float
    voltage_v: float
    counter: int


@dataclass(frozen=True, slots=True)
class EmulatorStatus:
    """One decoded EmulatorStatus frame.

    ``sim_time_ms`` simulated time in ms modulo 2**32; ``running`` the simulation steps;
    ``realtime`` paced to the wall clock; ``overrun`` a cycle deadline was missed since the
    previous status frame; ``stopping`` orderly shutdown under way; ``motor_rate_hz`` motor
    telemetry rate per wheel (0-4095); ``counter`` alive counter 0-15.
    """

    sim_time_ms: int
    running: bool
    realtime: bool
    overrun: bool
    stopping: bool
    motor_rate_hz: int
    counter: int


@dataclass(frozen=True, slots=True)
class RoverPose:
    """One decoded RoverPose frame: ``x_m``, ``y_m`` in m, ``heading_rad`` in [-pi, pi)."""

    x_m: float
    y_m: float
    heading_rad: float
    counter: int


@dataclass(frozen=True, slots=True)
class ThermalSample:
    """One decoded MotorThermal frame: ``wheel`` 1-4, ``temperature_c`` winding temperature in
    degC (0.1 degC steps), ``counter`` alive counter 0-15."""

    wheel: Wheel
    temperature_c: float
    counter: int


Sample = MotorSample | EmulatorStatus | RoverPose | ThermalSample


# --------------------------------------------------------------------------- hot-path objects


def frozen_slot_setters(cls: type) -> tuple[Callable[[Any, Any], None], ...]:
    """The slot setters of the frozen, slotted dataclass ``cls``, in field order: for hot-path
    constructors that build ``cls(*values)`` in half the time.

    A frozen dataclass's ``__init__`` sets each field with ``object.__setattr__`` (plain
    assignment raises), ~0.1 us a field; ``obj = object.__new__(cls)`` and then each setter
    ``set_field(obj, value)`` makes the same object (same class, same slots, equal, the same
    repr and hash) in about half the time. Only for classes without ``__post_init__`` and
    with every field given. TypeError for any other class.
    """
    params = getattr(cls, "__dataclass_params__", None)
    if (params is None or not params.frozen or "__slots__" not in cls.__dict__
            or hasattr(cls, "__post_init__")):
        raise TypeError(f"{cls.__name__} is not a frozen, slotted dataclass")
    return tuple(cls.__dict__[f.name].__set__ for f in dataclasses.fields(cls))


# --------------------------------------------------------------------------- database


@cache
def load_database() -> Database:
    """The contract's DBC, loaded once from the package data (``protocols/rover_hil.dbc``)."""
    try:
        text = resources.files("protocols").joinpath(DBC_NAME).read_text(encoding="utf-8")
    except (OSError, TypeError, ValueError):
        # A stale editable install can register the package as a namespace package, where
        # importlib.resources fails; the file still sits beside this module.
        text = Path(__file__).with_name(DBC_NAME).read_text(encoding="utf-8")
    import cantools  # the reference codec only: the hot path never imports it

    db = cantools.database.load_string(text, database_format="dbc")
    if not isinstance(db, cantools.database.can.Database):  # pragma: no cover - format fixed
        raise FrameError("rover_hil.dbc is not a CAN database")
    return db


def _dbc_message(arbitration_id: int) -> DbcMessage:
    return load_database().get_message_by_frame_id(arbitration_id)


def cycle_time_s(arbitration_id: int) -> float:
    """Nominal cycle time in s of a frame (equal to the DBC's GenMsgCycleTime; tested)."""
    cycle_s = _CYCLE_S.get(arbitration_id)
    if cycle_s is None:
        raise FrameError(f"0x{arbitration_id:X} is not a rover-hil frame")
    return cycle_s


def motor_cycle_s(rate_hz: float = MOTOR_RATE_HZ_DEFAULT) -> float:
    """Cycle time in s of each wheel's MotorTelemetry at ``rate_hz`` (10-1000 Hz allowed)."""
    if not MOTOR_RATE_HZ_MIN <= rate_hz <= MOTOR_RATE_HZ_MAX:
        raise FrameError(
            f"motor telemetry rate {rate_hz} Hz outside "
            f"{MOTOR_RATE_HZ_MIN:g}-{MOTOR_RATE_HZ_MAX:g} Hz"
        )
    return 1.0 / rate_hz


# --------------------------------------------------------------------------- helpers


def wheel_of(arbitration_id: int) -> Wheel:
    """Wheel (1-4) of a MotorTelemetry identifier; FrameError for any other identifier."""
    wheel = _WHEEL_BY_ID.get(arbitration_id)
    if wheel is None:
        raise FrameError(f"0x{arbitration_id:X} is not a MotorTelemetry identifier")
    return wheel


def motor_telemetry_id(wheel: int) -> int:
    """MotorTelemetry identifier of ``wheel`` (1-4)."""
    if wheel not in _WHEEL_BY_ID.values():
        raise FrameError(f"wheel {wheel!r} is not 1-4")
    return 0x200 + int(wheel)


def next_counter(counter: int) -> int:
    """The alive counter that follows ``counter`` (+1 modulo 16)."""
    return (counter + 1) % COUNTER_MODULUS


class AliveCounters:
    """Per-identifier alive counters for a sender: :meth:`take` returns 0, 1, ... 15, 0, ..."""

    def __init__(self) -> None:
        self._next: dict[int, int] = {}

    def take(self, arbitration_id: int) -> int:
        """Counter for the next frame of ``arbitration_id``, then advance it."""
        counter = self._next.get(arbitration_id, 0)
        self._next[arbitration_id] = next_counter(counter)
        return counter

    def reset(self) -> None:
        """Start every identifier again at 0 (an emulator restart)."""
        self._next.clear()


def _counter(counter: object) -> int:
    try:
        value = operator.index(counter)  # type: ignore[arg-type]
    except TypeError:
        raise FrameError(f"alive counter {counter!r} is not an integer") from None
    if not 0 <= value < COUNTER_MODULUS:
        raise FrameError(f"alive counter {value} outside 0-15")
    return value


def _saturated(message: DbcMessage, signal: str, value: object) -> float:
    """``value`` as a float clamped to the DBC range of ``signal``; NaN is refused."""
    try:
        number = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise FrameError(f"{signal} value {value!r} is not a number") from None
    if math.isnan(number):
        raise FrameError(f"{signal} is NaN")
    sig = message.get_signal_by_name(signal)
    lo = float(sig.minimum) if sig.minimum is not None else number
    hi = float(sig.maximum) if sig.maximum is not None else number
    return min(max(number, lo), hi)


def _finish(arbitration_id: int, message: DbcMessage, signals: dict[str, float | int]) -> bytes:
    """cantools-encode ``signals`` (Reserved 0, Crc placeholder 0), then fill in the CRC."""
    signals["Reserved"] = 0
    signals["Crc"] = 0
    frame = bytearray(message.encode(signals, scaling=True, padding=False, strict=True))
    frame[7] = frame_crc(arbitration_id, frame)
    return bytes(frame)


def _decoded(arbitration_id: int, frame: bytes) -> dict[str, object]:
    """cantools decode of a checked 8-byte frame: signal name -> scaled value."""
    values = _dbc_message(arbitration_id).decode(
        frame, decode_choices=False, scaling=True, allow_truncated=False, allow_excess=False
    )
    if not isinstance(values, dict):  # pragma: no cover - no container frames in the DBC
        raise FrameError(f"frame 0x{arbitration_id:X} decodes to a container")
    return dict(values)


def _number(values: dict[str, object], name: str) -> float:
    value = values[name]
    if not isinstance(value, int | float):  # pragma: no cover - decode_choices is off
        raise FrameError(f"{name} decoded to {value!r}")
    return float(value)


def _integer(values: dict[str, object], name: str) -> int:
    value = values[name]
    if not isinstance(value, int):  # pragma: no cover - integer signals decode to int
        raise FrameError(f"{name} decoded to {value!r}")
    return value


def _check_frame(arbitration_id: int, data: bytes | bytearray | memoryview) -> bytes:
    """Length, CRC and reserved-bit checks shared by every decoder; returns ``bytes(data)``."""
    frame = bytes(data)
    if len(frame) != FRAME_LENGTH:
        raise FrameError(f"frame 0x{arbitration_id:X} has {len(frame)} bytes, expected 8")
    if frame[7] != frame_crc(arbitration_id, frame):
        raise FrameError(f"frame 0x{arbitration_id:X} fails its CRC")
    if frame[6] & RESERVED_MASK_BYTE6:
        raise FrameError(f"frame 0x{arbitration_id:X} has reserved bits set")
    return frame


# --------------------------------------------------------------------------- motor telemetry


def encode_motor_telemetry_reference(
    wheel: int, current_a: float, speed_rad_s: float, voltage_v: float, counter: int
) -> bytes:
    """cantools reference of :func:`encode_motor_telemetry` (same bytes; tested).

    Values are rounded to the nearest step (0.001 A, 0.01 rad/s, 0.001 V); values beyond a
    signal's range (and +-inf) saturate at its limit; NaN raises FrameError, as does a counter
    outside 0-15 or a wheel outside 1-4.
    """
    arbitration_id = motor_telemetry_id(wheel)
    message = _dbc_message(arbitration_id)
    signals: dict[str, float | int] = {
        "ArmatureCurrent": _saturated(message, "ArmatureCurrent", current_a),
        "WheelSpeed": _saturated(message, "WheelSpeed", speed_rad_s),
        "ArmatureVoltage": _saturated(message, "ArmatureVoltage", voltage_v),
        "AliveCounter": _counter(counter),
    }
    return _finish(arbitration_id, message, signals)


def decode_motor_telemetry(
    arbitration_id: int, data: bytes | bytearray | memoryview
) -> MotorSample:
    """Decode a MotorTelemetry frame with cantools (reference decoder).

    Raises FrameError for a non-motor identifier, a length other than 8, a CRC mismatch or
    non-zero reserved bits.
    """
    wheel = wheel_of(arbitration_id)
    frame = _check_frame(arbitration_id, data)
    values = _decoded(arbitration_id, frame)
    return MotorSample(
        wheel=wheel,
        current_a=_number(values, "ArmatureCurrent"),
        speed_rad_s=_number(values, "WheelSpeed"),
        voltage_v=_number(values, "ArmatureVoltage"),
        counter=_integer(values, "AliveCounter"),
    )


_MOTOR_STRUCT: Final = struct.Struct("<hhhBB")


def decode_motor_telemetry_fast(
    arbitration_id: int, data: bytes | bytearray | memoryview, *, verify: bool = True
) -> MotorSample:
    """Same result as :func:`decode_motor_telemetry`, without cantools (the hot path).

    Replaces cantools on the hot path: one ``struct.unpack('<hhhBB')`` plus seven CRC table
    look-ups, measured ~740,000 frames/s against ~205,000 frames/s for the checked cantools
    decoder (benchmarks/bench_codec.py; see the module docstring).
    ``verify=False`` skips the CRC and reserved-bit checks for a caller that has already done
    them (the FrameChecker); the length and identifier are always checked.
    """
    wheel = _WHEEL_BY_ID.get(arbitration_id)
    if wheel is None:
        raise FrameError(f"0x{arbitration_id:X} is not a MotorTelemetry identifier")
    if len(data) != FRAME_LENGTH:
        raise FrameError(f"frame 0x{arbitration_id:X} has {len(data)} bytes, expected 8")
    current_raw, speed_raw, voltage_raw, byte6, crc = _MOTOR_STRUCT.unpack(data)
    if verify:
        if crc != frame_crc(arbitration_id, data):
            raise FrameError(f"frame 0x{arbitration_id:X} fails its CRC")
        if byte6 & RESERVED_MASK_BYTE6:
            raise FrameError(f"frame 0x{arbitration_id:X} has reserved bits set")
    # raw * scale, exactly as cantools' LinearConversion computes raw * scale + 0.
    return MotorSample(
        wheel,
        current_raw * CURRENT_A_PER_BIT,
        speed_raw * SPEED_RAD_S_PER_BIT,
        voltage_raw * VOLTAGE_V_PER_BIT,
        byte6 & 0x0F,
    )


# --------------------------------------------------------------------------- emulator status


def encode_emulator_status_reference(
    sim_time_ms: int,
    *,
    running: bool,
    realtime: bool,
    overrun: bool = False,
    stopping: bool = False,
    motor_rate_hz: float = MOTOR_RATE_HZ_DEFAULT,
    counter: int,
) -> bytes:
    """cantools reference of :func:`encode_emulator_status`: the 8 data bytes of 0x210.

    ``sim_time_ms`` (an integer) is sent modulo 2**32; ``motor_rate_hz`` is rounded and
    saturated to 0-4095; NaN raises FrameError.
    """
    try:
        time_ms = operator.index(sim_time_ms)
    except TypeError:
        raise FrameError(f"sim_time_ms {sim_time_ms!r} is not an integer") from None
    message = _dbc_message(EMULATOR_STATUS_ID)
    rate = round(_saturated(message, "MotorRate", motor_rate_hz))
    signals: dict[str, float | int] = {
        "SimTime": time_ms % SIM_TIME_MODULUS_MS,
        "Running": int(bool(running)),
        "RealTime": int(bool(realtime)),
        "Overrun": int(bool(overrun)),
        "Stopping": int(bool(stopping)),
        "MotorRate": rate,
        "AliveCounter": _counter(counter),
    }
    return _finish(EMULATOR_STATUS_ID, message, signals)


def decode_emulator_status(data: bytes | bytearray | memoryview) -> EmulatorStatus:
    """Decode an EmulatorStatus frame with cantools; FrameError on length, CRC, reserved bits."""
    frame = _check_frame(EMULATOR_STATUS_ID, data)
    values = _decoded(EMULATOR_STATUS_ID, frame)
    return EmulatorStatus(
        sim_time_ms=_integer(values, "SimTime"),
        running=bool(_integer(values, "Running")),
        realtime=bool(_integer(values, "RealTime")),
        overrun=bool(_integer(values, "Overrun")),
        stopping=bool(_integer(values, "Stopping")),
        motor_rate_hz=_integer(values, "MotorRate"),
        counter=_integer(values, "AliveCounter"),
    )


_STATUS_STRUCT: Final = struct.Struct("<IHBB")


def decode_emulator_status_fast(
    data: bytes | bytearray | memoryview, *, verify: bool = True
) -> EmulatorStatus:
    """Same result as :func:`decode_emulator_status`, with ``struct`` instead of cantools."""
    if len(data) != FRAME_LENGTH:
        raise FrameError(f"frame 0x{EMULATOR_STATUS_ID:X} has {len(data)} bytes, expected 8")
    time_ms, word, byte6, crc = _STATUS_STRUCT.unpack(data)
    if verify:
        if crc != frame_crc(EMULATOR_STATUS_ID, data):
            raise FrameError(f"frame 0x{EMULATOR_STATUS_ID:X} fails its CRC")
        if byte6 & RESERVED_MASK_BYTE6:
            raise FrameError(f"frame 0x{EMULATOR_STATUS_ID:X} has reserved bits set")
    return EmulatorStatus(
        sim_time_ms=time_ms,
        running=bool(word & 0x1),
        realtime=bool(word & 0x2),
        overrun=bool(word & 0x4),
        stopping=bool(word & 0x8),
        motor_rate_hz=word >> 4,
        counter=byte6 & 0x0F,
    )


# --------------------------------------------------------------------------- rover pose


def wrap_heading_rad(heading_rad: float) -> float:
    """``heading_rad`` wrapped to [-pi, pi)."""
    return (heading_rad + math.pi) % _TWO_PI - math.pi


def encode_rover_pose_reference(x_m: float, y_m: float, heading_rad: float, counter: int) -> bytes:
    """cantools reference of :func:`encode_rover_pose`: the 8 data bytes of 0x211.

    ``x_m`` and ``y_m`` are rounded to 0.01 m and saturate at +-327.67 m (+-inf too);
    ``heading_rad`` is wrapped to [-pi, pi) and rounded to 0.0001 rad. NaN anywhere, or an
    infinite heading (which has no direction), raises FrameError.
    """
    message = _dbc_message(ROVER_POSE_ID)
    try:
        heading = float(heading_rad)
    except (TypeError, ValueError):
        raise FrameError(f"heading {heading_rad!r} is not a number") from None
    if not math.isfinite(heading):
        raise FrameError(f"heading {heading} is not finite")
    signals: dict[str, float | int] = {
        "PositionX": _saturated(message, "PositionX", x_m),
        "PositionY": _saturated(message, "PositionY", y_m),
        "Heading": _saturated(message, "Heading", wrap_heading_rad(heading)),
        "AliveCounter": _counter(counter),
    }
    return _finish(ROVER_POSE_ID, message, signals)


def decode_rover_pose(data: bytes | bytearray | memoryview) -> RoverPose:
    """Decode a RoverPose frame with cantools; FrameError on length, CRC, reserved bits."""
    frame = _check_frame(ROVER_POSE_ID, data)
    values = _decoded(ROVER_POSE_ID, frame)
    return RoverPose(
        x_m=_number(values, "PositionX"),
        y_m=_number(values, "PositionY"),
        heading_rad=_number(values, "Heading"),
        counter=_integer(values, "AliveCounter"),
    )


def decode_rover_pose_fast(
    data: bytes | bytearray | memoryview, *, verify: bool = True
) -> RoverPose:
    """Same result as :func:`decode_rover_pose`, with ``struct`` instead of cantools."""
    if len(data) != FRAME_LENGTH:
        raise FrameError(f"frame 0x{ROVER_POSE_ID:X} has {len(data)} bytes, expected 8")
    x_raw, y_raw, heading_raw, byte6, crc = _MOTOR_STRUCT.unpack(data)
    if verify:
        if crc != frame_crc(ROVER_POSE_ID, data):
            raise FrameError(f"frame 0x{ROVER_POSE_ID:X} fails its CRC")
        if byte6 & RESERVED_MASK_BYTE6:
            raise FrameError(f"frame 0x{ROVER_POSE_ID:X} has reserved bits set")
    return RoverPose(
        x_raw * POSITION_M_PER_BIT,
        y_raw * POSITION_M_PER_BIT,
        heading_raw * HEADING_RAD_PER_BIT,
        byte6 & 0x0F,
    )


# --------------------------------------------------------------------------- fast encoders
#
# The same bytes as the cantools references above (tests/protocols/test_telemetry_codec.py
# proves it over the whole value range): saturate at the DBC range, round like cantools
# (``round(value / scale)``, Python's half-to-even), pack with ``struct``, add the CRC.

_INT16_MIN: Final = -(1 << 15)
_INT16_MAX: Final = (1 << 15) - 1


def _number_or_raise(name: str, value: object) -> float:
    try:
        number = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise FrameError(f"{name} value {value!r} is not a number") from None
    if math.isnan(number):
        raise FrameError(f"{name} is NaN")
    return number


def _raw16(name: str, value: object, scale: float) -> int:
    """``value`` saturated at the int16 signal range of step ``scale``, as its raw integer."""
    number = _number_or_raise(name, value)
    number = min(max(number, _INT16_MIN * scale), _INT16_MAX * scale)
    return min(max(round(number / scale), _INT16_MIN), _INT16_MAX)


def _with_crc(arbitration_id: int, body: bytes) -> bytes:
    return body + bytes((frame_crc(arbitration_id, body),))


_BODY_HHH: Final = struct.Struct("<hhhB")


def encode_motor_telemetry(
    wheel: int, current_a: float, speed_rad_s: float, voltage_v: float, counter: int
) -> bytes:
    """The 8 data bytes of wheel ``wheel``'s MotorTelemetry frame (ID ``0x200 + wheel``).

    Values are rounded to the nearest step (0.001 A, 0.01 rad/s, 0.001 V); values beyond a
    signal's range (and +-inf) saturate at its limit; NaN raises FrameError, as does a counter
    outside 0-15 or a wheel outside 1-4. No cantools (see the module docstring).
    """
    arbitration_id = motor_telemetry_id(wheel)
    body = _BODY_HHH.pack(
        _raw16("ArmatureCurrent", current_a, CURRENT_A_PER_BIT),
        _raw16("WheelSpeed", speed_rad_s, SPEED_RAD_S_PER_BIT),
        _raw16("ArmatureVoltage", voltage_v, VOLTAGE_V_PER_BIT),
        _counter(counter),
    )
    return _with_crc(arbitration_id, body)


_STATUS_BODY: Final = struct.Struct("<IHB")


def encode_emulator_status(
    sim_time_ms: int,
    *,
    running: bool,
    realtime: bool,
    overrun: bool = False,
    stopping: bool = False,
    motor_rate_hz: float = MOTOR_RATE_HZ_DEFAULT,
    counter: int,
) -> bytes:
    """The 8 data bytes of the EmulatorStatus frame (ID 0x210).

    ``sim_time_ms`` (an integer) is sent modulo 2**32; ``motor_rate_hz`` is rounded and
    saturated to 0-4095; NaN raises FrameError.
    """
    try:
        time_ms = operator.index(sim_time_ms)
    except TypeError:
        raise FrameError(f"sim_time_ms {sim_time_ms!r} is not an integer") from None
    rate = round(min(max(_number_or_raise("MotorRate", motor_rate_hz), 0.0), 4095.0))
    word = (int(bool(running)) | int(bool(realtime)) << 1 | int(bool(overrun)) << 2
            | int(bool(stopping)) << 3 | rate << 4)
    body = _STATUS_BODY.pack(time_ms % SIM_TIME_MODULUS_MS, word, _counter(counter))
    return _with_crc(EMULATOR_STATUS_ID, body)


def encode_rover_pose(x_m: float, y_m: float, heading_rad: float, counter: int) -> bytes:
    """The 8 data bytes of the RoverPose frame (ID 0x211).

    ``x_m`` and ``y_m`` are rounded to 0.01 m and saturate at +-327.67 m (+-inf too);
    ``heading_rad`` is wrapped to [-pi, pi) and rounded to 0.0001 rad. NaN anywhere, or an
    infinite heading (which has no direction), raises FrameError.
    """
    try:
        heading = float(heading_rad)
    except (TypeError, ValueError):
        raise FrameError(f"heading {heading_rad!r} is not a number") from None
    if not math.isfinite(heading):
        raise FrameError(f"heading {heading} is not finite")
    body = _BODY_HHH.pack(
        _raw16("PositionX", x_m, POSITION_M_PER_BIT),
        _raw16("PositionY", y_m, POSITION_M_PER_BIT),
        _raw16("Heading", wrap_heading_rad(heading), HEADING_RAD_PER_BIT),
        _counter(counter),
    )
    return _with_crc(ROVER_POSE_ID, body)


# --------------------------------------------------------------------------- motor thermal


def motor_thermal_id(wheel: int) -> int:
    """MotorThermal identifier of ``wheel`` (1-4): ``0x220 + wheel``."""
    if wheel not in _WHEEL_BY_THERMAL_ID.values():
        raise FrameError(f"wheel {wheel!r} is not 1-4")
    return 0x220 + int(wheel)


def thermal_wheel_of(arbitration_id: int) -> Wheel:
    """Wheel (1-4) of a MotorThermal identifier; FrameError for any other identifier."""
    wheel = _WHEEL_BY_THERMAL_ID.get(arbitration_id)
    if wheel is None:
        raise FrameError(f"0x{arbitration_id:X} is not a MotorThermal identifier")
    return wheel


_THERMAL_STRUCT: Final = struct.Struct("<hIBB")
_THERMAL_BODY: Final = struct.Struct("<hIB")


def encode_motor_thermal(wheel: int, temperature_c: float, counter: int) -> bytes:
    """The 8 data bytes of wheel ``wheel``'s MotorThermal frame (ID ``0x220 + wheel``).

    ``temperature_c`` is rounded to 0.1 degC and saturates at -3276.8 / +3276.7 degC; bytes
    2-5 are zero; NaN, a counter outside 0-15 or a wheel outside 1-4 raise FrameError.
    """
    arbitration_id = motor_thermal_id(wheel)
    body = _THERMAL_BODY.pack(
        _raw16("WindingTemperature", temperature_c, TEMPERATURE_C_PER_BIT), 0, _counter(counter))
    return _with_crc(arbitration_id, body)


def encode_motor_thermal_reference(wheel: int, temperature_c: float, counter: int) -> bytes:
    """cantools reference of :func:`encode_motor_thermal` (same bytes; tested)."""
    arbitration_id = motor_thermal_id(wheel)
    message = _dbc_message(arbitration_id)
    signals: dict[str, float | int] = {
        "WindingTemperature": _saturated(message, "WindingTemperature", temperature_c),
        "Spare": 0,
        "AliveCounter": _counter(counter),
    }
    return _finish(arbitration_id, message, signals)


def decode_motor_thermal(
    arbitration_id: int, data: bytes | bytearray | memoryview
) -> ThermalSample:
    """Decode a MotorThermal frame with cantools (reference decoder); FrameError on length,
    CRC, reserved bits (52-55 and bytes 2-5)."""
    wheel = thermal_wheel_of(arbitration_id)
    frame = _check_frame(arbitration_id, data)
    values = _decoded(arbitration_id, frame)
    if _integer(values, "Spare"):
        raise FrameError(f"frame 0x{arbitration_id:X} has reserved bytes set")
    return ThermalSample(wheel, _number(values, "WindingTemperature"),
                         _integer(values, "AliveCounter"))


def decode_motor_thermal_fast(
    arbitration_id: int, data: bytes | bytearray | memoryview, *, verify: bool = True
) -> ThermalSample:
    """Same result as :func:`decode_motor_thermal`, with ``struct`` instead of cantools."""
    wheel = _WHEEL_BY_THERMAL_ID.get(arbitration_id)
    if wheel is None:
        raise FrameError(f"0x{arbitration_id:X} is not a MotorThermal identifier")
    if len(data) != FRAME_LENGTH:
        raise FrameError(f"frame 0x{arbitration_id:X} has {len(data)} bytes, expected 8")
    raw, spare, byte6, crc = _THERMAL_STRUCT.unpack(data)
    if verify:
        if crc != frame_crc(arbitration_id, data):
            raise FrameError(f"frame 0x{arbitration_id:X} fails its CRC")
        if byte6 & RESERVED_MASK_BYTE6:
            raise FrameError(f"frame 0x{arbitration_id:X} has reserved bits set")
        if spare:
            raise FrameError(f"frame 0x{arbitration_id:X} has reserved bytes set")
    return ThermalSample(wheel, raw * TEMPERATURE_C_PER_BIT, byte6 & 0x0F)


def is_motor_thermal_id(arbitration_id: int) -> bool:
    """True for a MotorThermal identifier (0x221-0x224)."""
    return arbitration_id in _WHEEL_BY_THERMAL_ID


# --------------------------------------------------------------------------- any frame


def decode_frame(
    arbitration_id: int, data: bytes | bytearray | memoryview, *, verify: bool = True
) -> Sample:
    """Decode any rover-hil frame on the fast path; FrameError for anything that does not fit."""
    if arbitration_id in _WHEEL_BY_ID:
        return decode_motor_telemetry_fast(arbitration_id, data, verify=verify)
    if arbitration_id == EMULATOR_STATUS_ID:
        return decode_emulator_status_fast(data, verify=verify)
    if arbitration_id == ROVER_POSE_ID:
        return decode_rover_pose_fast(data, verify=verify)
    if arbitration_id in _WHEEL_BY_THERMAL_ID:
        return decode_motor_thermal_fast(arbitration_id, data, verify=verify)
    raise FrameError(f"0x{arbitration_id:X} is not a rover-hil frame")


_MOTOR_SETTERS: Final = frozen_slot_setters(MotorSample)
_THERMAL_SETTERS: Final = frozen_slot_setters(ThermalSample)


def checked_frame_decoder(arbitration_id: int) -> Callable[[bytes], Sample]:
    """The decoder of one identifier's frames that have passed every check of
    :class:`~protocols.checker.FrameChecker` (8 bytes, CRC, reserved bits): ``frame -> sample``,
    the same value as ``decode_frame(arbitration_id, frame, verify=False)``, without the
    dispatch on the identifier and the length check (the checker keeps one per identifier).
    FrameError for an identifier of no rover-hil frame."""
    new = object.__new__
    motor_wheel = _WHEEL_BY_ID.get(arbitration_id)
    thermal_wheel = _WHEEL_BY_THERMAL_ID.get(arbitration_id)
    if motor_wheel is not None:
        wheel, unpack_motor = motor_wheel, _MOTOR_STRUCT.unpack
        set_wheel, set_current, set_speed, set_voltage, set_counter = _MOTOR_SETTERS

        def motor(frame: bytes) -> Sample:
            current_raw, speed_raw, voltage_raw, byte6, _ = unpack_motor(frame)
            # MotorSample(wheel, ...) as decode_motor_telemetry_fast makes it (raw * scale),
            # built by its slot setters (see frozen_slot_setters): one per frame.
            sample = new(MotorSample)
            set_wheel(sample, wheel)
            set_current(sample, current_raw * CURRENT_A_PER_BIT)
            set_speed(sample, speed_raw * SPEED_RAD_S_PER_BIT)
            set_voltage(sample, voltage_raw * VOLTAGE_V_PER_BIT)
            set_counter(sample, byte6 & 0x0F)
            return sample

        return motor
    if thermal_wheel is not None:
        hot_wheel, unpack_thermal = thermal_wheel, _THERMAL_STRUCT.unpack
        set_hot_wheel, set_temperature, set_hot_counter = _THERMAL_SETTERS

        def thermal(frame: bytes) -> Sample:
            raw, _, byte6, _ = unpack_thermal(frame)
            # ThermalSample(hot_wheel, raw * TEMPERATURE_C_PER_BIT, byte6 & 0x0F), as above.
            sample = new(ThermalSample)
            set_hot_wheel(sample, hot_wheel)
            set_temperature(sample, raw * TEMPERATURE_C_PER_BIT)
            set_hot_counter(sample, byte6 & 0x0F)
            return sample

        return thermal
    if arbitration_id == EMULATOR_STATUS_ID:
        return partial(decode_emulator_status_fast, verify=False)
    if arbitration_id == ROVER_POSE_ID:
        return partial(decode_rover_pose_fast, verify=False)
    raise FrameError(f"0x{arbitration_id:X} is not a rover-hil frame")


def encode_sample(sample: Sample) -> tuple[int, bytes]:
    """``(arbitration_id, data)`` of a decoded value: the inverse of :func:`decode_frame`."""
    if isinstance(sample, MotorSample):
        data = encode_motor_telemetry(
            sample.wheel, sample.current_a, sample.speed_rad_s, sample.voltage_v, sample.counter
        )
        return motor_telemetry_id(sample.wheel), data
    if isinstance(sample, EmulatorStatus):
        data = encode_emulator_status(
            sample.sim_time_ms,
            running=sample.running,
            realtime=sample.realtime,
            overrun=sample.overrun,
            stopping=sample.stopping,
            motor_rate_hz=sample.motor_rate_hz,
            counter=sample.counter,
        )
        return EMULATOR_STATUS_ID, data
    if isinstance(sample, RoverPose):
        return ROVER_POSE_ID, encode_rover_pose(
            sample.x_m, sample.y_m, sample.heading_rad, sample.counter
        )
    if isinstance(sample, ThermalSample):
        return motor_thermal_id(sample.wheel), encode_motor_thermal(
            sample.wheel, sample.temperature_c, sample.counter)
    raise FrameError(f"cannot encode {type(sample).__name__}")
