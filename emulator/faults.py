"""Faults as data, applied by pure functions (paper eqs 4-6 and the kinds around them).

A fault says which wheel, what happens, how much, when it starts and how it grows. The
simulator asks each fault for its *severity* at time ``t_s`` and applies it:

* :class:`ShortCircuitFault` -- a fraction ``ratio`` (delta) of the armature turns shorted.
  Model A (eqs 4-5): R and L scale by (1 - delta). Model B (eqs 4-6): R and L by (1 - delta),
  and the flux linkage, hence Ke and Kt, by (1 - delta)^2.
* :class:`FrictionFault` -- extra viscous friction (a sticking bearing, dust in the gearbox).
* :class:`SensorFault` -- bias, stuck value or dropout on one measured signal.

Every kind shares :class:`Schedule` (onset, ramp, optional intermittency), so a scenario file,
the command line and a test describe faults the same way. New kinds add a dataclass and, where
they touch the motor, a term in :func:`motor_scales`; nothing else needs rework.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

from emulator.errors import ParameterError
from protocols.control import MAX_TIME_S
from protocols.domain import WHEELS as WHEELS
from protocols.domain import ShortModel, is_wheel

#: the short-circuit model, defined once in :mod:`protocols.domain` (old name kept)
FaultModel = ShortModel
#: largest extra viscous friction a fault may add (N m s/rad; the motor's own b is 0.008)
MAX_EXTRA_FRICTION_NM_S_RAD = 10.0
#: largest sensor bias magnitude, in the signal's unit (A, rad/s or V)
MAX_SENSOR_VALUE = 1000.0
#: scenario limits: faults per scenario (file and --fault options together) and file size
MAX_SCENARIO_FAULTS = 1000
MAX_SCENARIO_BYTES = 1 << 20


class SensorSignal(Enum):
    CURRENT = "current"
    SPEED = "speed"
    VOLTAGE = "voltage"


class SensorFaultKind(Enum):
    BIAS = "bias"  # adds ``value`` (in the signal's unit) scaled by severity
    STUCK = "stuck"  # holds the last good reading while active
    DROPOUT = "dropout"  # the frame is not sent while active


@dataclass(frozen=True)
class Schedule:
    """When a fault acts and how strongly, as a fraction of its full size in [0, 1].

    ``onset_s``: start time; ``ramp_s``: duration of a linear growth from 0 to full (0 means
    abrupt); ``period_s``/``duty``: if ``period_s`` > 0 the fault is intermittent, active for
    the first ``duty`` fraction of each period after onset; ``end_s``: optional end.
    """

    onset_s: float = 0.0
    ramp_s: float = 0.0
    period_s: float = 0.0
    duty: float = 1.0
    end_s: float | None = None

    def __post_init__(self) -> None:
        for name in ("onset_s", "ramp_s", "period_s"):
            value = getattr(self, name)
            if not math.isfinite(value) or value < 0.0:
                raise ParameterError(f"{name} must be a finite number >= 0, got {value!r}")
        if not (0.0 < self.duty <= 1.0):
            raise ParameterError(f"duty must be in (0, 1], got {self.duty!r}")
        if self.end_s is not None and not (self.end_s >= self.onset_s):
            raise ParameterError("end_s must not come before onset_s")

    def severity(self, t_s: float) -> float:
        """Fraction of the fault's full size acting at ``t_s`` (0 before onset)."""
        if t_s < self.onset_s or (self.end_s is not None and t_s >= self.end_s):
            return 0.0
        since = t_s - self.onset_s
        if self.period_s > 0.0 and (since % self.period_s) >= self.duty * self.period_s:
            return 0.0
        if self.ramp_s > 0.0:
            return min(1.0, since / self.ramp_s)
        return 1.0


def _check_wheel(wheel: int) -> None:
    if not is_wheel(wheel):
        raise ParameterError(f"wheel must be an integer 1-4, got {wheel!r}")


def check_ratio(ratio: float) -> float:
    """Return ``ratio`` if it is a valid short-circuit fraction delta in [0, 1), else raise."""
    if not isinstance(ratio, (int, float)) or not math.isfinite(ratio) or not 0.0 <= ratio < 1.0:
        raise ParameterError(f"short-circuit ratio must be in [0, 1), got {ratio!r}")
    return float(ratio)


@dataclass(frozen=True)
class ShortCircuitFault:
    """A winding short on one wheel's motor (paper Section III)."""

    wheel: int
    model: FaultModel
    ratio: float
    schedule: Schedule = field(default_factory=Schedule)

    def __post_init__(self) -> None:
        _check_wheel(self.wheel)
        if not isinstance(self.model, FaultModel):
            raise ParameterError(f"model must be A or B, got {self.model!r}")
        check_ratio(self.ratio)

    def ratio_at(self, t_s: float) -> float:
        """Shorted fraction delta at ``t_s``."""
        return self.ratio * self.schedule.severity(t_s)


@dataclass(frozen=True)
class FrictionFault:
    """Extra viscous friction ``extra_nm_s_rad`` on one wheel's motor."""

    wheel: int
    extra_nm_s_rad: float
    schedule: Schedule = field(default_factory=Schedule)

    def __post_init__(self) -> None:
        _check_wheel(self.wheel)
        if not math.isfinite(self.extra_nm_s_rad) or self.extra_nm_s_rad < 0:
            raise ParameterError("extra_nm_s_rad must be a finite number >= 0")


@dataclass(frozen=True)
class SensorFault:
    """A measurement fault on one wheel's telemetry (the motor itself is healthy)."""

    wheel: int
    signal: SensorSignal
    kind: SensorFaultKind
    value: float = 0.0
    schedule: Schedule = field(default_factory=Schedule)

    def __post_init__(self) -> None:
        _check_wheel(self.wheel)
        if not math.isfinite(self.value):
            raise ParameterError("sensor fault value must be finite")


Fault = ShortCircuitFault | FrictionFault | SensorFault


@dataclass(frozen=True)
class MotorScales:
    """Multipliers on the healthy motor parameters of one wheel at one instant."""

    resistance: float = 1.0
    inductance: float = 1.0
    flux: float = 1.0  # multiplies both Ke and Kt
    extra_friction_nm_s_rad: float = 0.0


def short_circuit_scales(model: FaultModel, ratio: float) -> MotorScales:
    """Eqs 4-6: parameter multipliers for a shorted fraction ``ratio`` under ``model``."""
    check_ratio(ratio)
    healthy = 1.0 - ratio
    # Eq. 4: R ~ conductor length; eq. 5: L ~ N^2 A / l, so both fall with (1 - delta).
    # Eq. 6 (Model B only): flux linkage ~ turns x active length, falls with (1 - delta)^2.
    flux = healthy * healthy if model is FaultModel.B else 1.0
    return MotorScales(resistance=healthy, inductance=healthy, flux=flux)


def motor_scales(faults: Iterable[Fault], wheel: int, t_s: float) -> MotorScales:
    """Combine every motor fault acting on ``wheel`` at ``t_s`` into one set of multipliers."""
    r = l_ = k = 1.0
    friction = 0.0
    for fault in faults:
        if fault.wheel != wheel:
            continue
        if isinstance(fault, ShortCircuitFault):
            delta = fault.ratio_at(t_s)
            if delta > 0.0:
                s = short_circuit_scales(fault.model, delta)
                r *= s.resistance
                l_ *= s.inductance
                k *= s.flux
        elif isinstance(fault, FrictionFault):
            friction += fault.extra_nm_s_rad * fault.schedule.severity(t_s)
    return MotorScales(resistance=r, inductance=l_, flux=k, extra_friction_nm_s_rad=friction)


# ---------------------------------------------------------------------------------------------
# Text forms: ``wheel=2,model=B,ratio=0.3,at=5,ramp=0`` on the command line; dicts in scenarios.

_KINDS = ("short_circuit", "friction", "sensor_bias", "sensor_stuck", "sensor_dropout")


def _wheel_value(value: object) -> int:
    """A wheel from JSON (an int, never a bool or float) or from spec text (``"2"``)."""
    if isinstance(value, str) and value.strip() in ("1", "2", "3", "4"):
        return int(value.strip())
    if is_wheel(value):
        return int(value)  # type: ignore[call-overload]
    raise ParameterError(f"wheel must be an integer 1-4, got {value!r}")


def _number(name: str, value: object, lo: float, hi: float, *, lo_open: bool = False,
            hi_open: bool = False) -> float:
    """``value`` (a JSON number or spec text) as a finite float within the given bounds."""
    number: float | None
    if isinstance(value, str):
        try:
            number = float(value)
        except ValueError:
            number = None
    elif isinstance(value, bool) or not isinstance(value, (int, float)):
        number = None
    else:
        try:
            number = float(value)
        except OverflowError:
            number = None
    low_ok = number is not None and (number > lo if lo_open else number >= lo)
    high_ok = number is not None and (number < hi if hi_open else number <= hi)
    if number is None or not math.isfinite(number) or not (low_ok and high_ok):
        interval = f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
        raise ParameterError(f"{name} must be a number in {interval}, got {value!r}")
    return number


def _choice(name: str, value: object, choices: Iterable[str]) -> str:
    options = tuple(choices)
    if isinstance(value, str) and value in options:
        return value
    raise ParameterError(f"{name} must be one of {', '.join(options)}, got {value!r}")


def fault_from_mapping(spec: Mapping[str, Any]) -> Fault:
    """Build a fault from a mapping (a parsed ``--fault`` spec or one scenario entry).

    Keys: ``wheel`` (an integer 1-4); ``kind`` (``short_circuit`` default, ``friction``,
    ``sensor_bias``, ``sensor_stuck``, ``sensor_dropout``); for shorts ``model`` (A|B) and
    ``ratio`` in [0, 1); for friction ``extra`` in [0, 10] N m s/rad; for sensors ``signal``
    (current, speed, voltage) and ``value`` in [-1000, 1000] of the signal's unit; schedule
    keys ``at`` and ``ramp`` and ``period`` in [0, 1e6] s, ``duty`` in (0, 1], ``until`` in
    [at, 1e6] s. Values are JSON numbers or, from the command line, text; booleans and
    fractional wheels are refused. Errors name the keys as written here.
    """
    spec = dict(spec)
    if "wheel" not in spec:
        raise ParameterError("a fault needs wheel=1..4")
    wheel = _wheel_value(spec.pop("wheel"))
    kind = _choice("kind", spec.pop("kind", "short_circuit"), _KINDS)
    at = _number("at", spec.pop("at", 0.0), 0.0, MAX_TIME_S)
    until_value = spec.pop("until", None)
    schedule = Schedule(
        onset_s=at,
        ramp_s=_number("ramp", spec.pop("ramp", 0.0), 0.0, MAX_TIME_S),
        period_s=_number("period", spec.pop("period", 0.0), 0.0, MAX_TIME_S),
        duty=_number("duty", spec.pop("duty", 1.0), 0.0, 1.0, lo_open=True),
        end_s=None if until_value is None else _number("until", until_value, at, MAX_TIME_S),
    )
    fault: Fault
    if kind == "short_circuit":
        model = spec.pop("model", None)
        if isinstance(model, str):
            model = model.upper()
        model_text = _choice("model", model, ("A", "B"))
        if "ratio" not in spec:
            raise ParameterError("a short-circuit fault needs ratio=0..1")
        ratio = _number("ratio", spec.pop("ratio"), 0.0, 1.0, hi_open=True)
        fault = ShortCircuitFault(wheel, FaultModel(model_text), ratio, schedule)
    elif kind == "friction":
        if "extra" not in spec:
            raise ParameterError("a friction fault needs extra=N_M_S_RAD")
        extra = _number("extra", spec.pop("extra"), 0.0, MAX_EXTRA_FRICTION_NM_S_RAD)
        fault = FrictionFault(wheel, extra, schedule)
    else:
        if "signal" not in spec:
            raise ParameterError(f"a {kind} fault needs signal=current|speed|voltage")
        signal = _choice("signal", spec.pop("signal"), (s.value for s in SensorSignal))
        fault = SensorFault(wheel, SensorSignal(signal),
                            SensorFaultKind(kind.removeprefix("sensor_")),
                            _number("value", spec.pop("value", 0.0), -MAX_SENSOR_VALUE,
                                    MAX_SENSOR_VALUE), schedule)
    if spec:
        raise ParameterError(f"unknown fault field(s): {', '.join(sorted(map(str, spec)))}")
    return fault


def faults_from_scenario(data: object, source: str = "scenario") -> list[Fault]:
    """The faults of a parsed scenario: ``{"faults": [mapping, ...]}`` or a bare list.

    At most :data:`MAX_SCENARIO_FAULTS`; errors name the entry (``scenario s.json: fault 3:
    at must be ...``).
    """
    entries = data.get("faults") if isinstance(data, dict) else data
    if not isinstance(entries, list):
        raise ParameterError(f"{source}: expected a list of faults")
    if len(entries) > MAX_SCENARIO_FAULTS:
        raise ParameterError(f"{source}: {len(entries)} faults, at most "
                             f"{MAX_SCENARIO_FAULTS} allowed")
    faults = []
    for k, entry in enumerate(entries):
        if not isinstance(entry, dict):
            raise ParameterError(f"{source}: fault {k} is not an object")
        try:
            faults.append(fault_from_mapping(entry))
        except ParameterError as exc:
            raise ParameterError(f"{source}: fault {k}: {exc}") from None
    return faults


def parse_fault_spec(text: str) -> Fault:
    """Parse ``wheel=2,model=B,ratio=0.3,at=5,ramp=0`` into a fault."""
    fields: dict[str, str] = {}
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        key, sep, value = part.partition("=")
        if not sep or not key.strip():
            raise ParameterError(f"fault spec parts are key=value, got {part!r}")
        fields[key.strip().lower()] = value.strip()
    return fault_from_mapping(fields)


def fault_to_mapping(fault: Fault) -> dict[str, Any]:
    """Inverse of :func:`fault_from_mapping` (for scenario files and status replies)."""
    s = fault.schedule
    out: dict[str, Any] = {"wheel": fault.wheel}
    if isinstance(fault, ShortCircuitFault):
        out.update(kind="short_circuit", model=fault.model.value, ratio=fault.ratio)
    elif isinstance(fault, FrictionFault):
        out.update(kind="friction", extra=fault.extra_nm_s_rad)
    else:
        out.update(kind=f"sensor_{fault.kind.value}", signal=fault.signal.value, value=fault.value)
    out.update(at=s.onset_s, ramp=s.ramp_s)
    if s.period_s > 0:
        out.update(period=s.period_s, duty=s.duty)
    if s.end_s is not None:
        out["until"] = s.end_s
    return out
