"""Typed results of the evaluation campaign, and their one JSON form.

Everything a run produces and everything it is scored to is a frozen dataclass here (or in
:mod:`rover_hil.summary` for the tables); dicts exist only at the JSON boundary, through
:func:`to_jsonable` and :func:`from_jsonable`, which are exact inverses for every type below
(NaN becomes ``null`` and back, tuples become lists and back, Enums their values, alert
records :meth:`~protocols.alerts.AlertRecord.to_dict`).
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import dataclass
from enum import Enum
from typing import Any, TypeVar, Union

from protocols.alerts import AlertRecord, from_dict

T = TypeVar("T")


class RunKind(Enum):
    FAULT = "fault"
    HEALTHY = "healthy"


class Family(Enum):
    """What a run tests; each family is scored by its own definition (:mod:`rover_hil.scoring`)."""

    ABRUPT = "abrupt"  # a short appearing at once, after the monitor has learnt the motor
    RAMPED = "ramped"  # ... growing linearly over ``CampaignConfig.ramp_s``
    POWER_ON = "power_on"  # present from t = 0
    GROWING = "growing"  # growing at a fixed rate (%/s) up to ``growing_final``
    INTERMITTENT = "intermittent"  # contact for 0.2-1 s every 0.5-2 s
    TWO_FAULTS = "two_faults"  # two wheels, own model and delta, together or staggered
    LATE_START = "late_start"  # already present when the monitor starts
    HEALTHY = "healthy"


class MonitorStart(Enum):
    """When the monitor starts receiving: at t = 0, or at a drawn moment of the drive."""

    AT_ZERO = "at_zero"
    RANDOM = "random"
    MID_TURN = "mid_turn"
    STANDSTILL = "standstill"


@dataclass(frozen=True)
class FaultTruth:
    """One injected short as the scorer sees it (times in s of the run's clock).

    ``ratio`` is the final delta; ``ramp_s`` the linear growth from the onset; ``period_s`` /
    ``duty`` an intermittent contact (shorted for the first ``duty`` of every period);
    ``end_s`` the end of the scored window; ``reference_s`` the instant delays are counted
    from (the onset, or the first motion / the monitor's start when later); ``deadline_s`` the
    time by which it must be confirmed (None: by ``end_s``); ``checkpoints_s`` instants at
    which the latest reported delta is compared with the truth.
    """

    wheel: int
    model: str
    ratio: float
    onset_s: float
    ramp_s: float
    end_s: float
    period_s: float = 0.0
    duty: float = 1.0
    reference_s: float | None = None
    deadline_s: float | None = None
    checkpoints_s: tuple[float, ...] = ()

    @property
    def ref_s(self) -> float:
        return self.onset_s if self.reference_s is None else self.reference_s

    def shorted_at(self, t_s: float) -> float:
        """Delta of the shorted turns at ``t_s`` while in contact (ramp applied, 0 before)."""
        if t_s < self.onset_s:
            return 0.0
        if self.ramp_s <= 0.0:
            return self.ratio
        return self.ratio * min(1.0, (t_s - self.onset_s) / self.ramp_s)

    def delta_at(self, t_s: float) -> float:
        """Delta acting at ``t_s``: :meth:`shorted_at`, and 0 between intermittent contacts."""
        if self.period_s > 0.0 and t_s >= self.onset_s:
            if (t_s - self.onset_s) % self.period_s >= self.duty * self.period_s:
                return 0.0
        return self.shorted_at(t_s)


@dataclass(frozen=True)
class Silence:
    """An injected silence: no frame of ``wheel`` arrives in ``[start_s, start_s + duration_s)``."""

    wheel: int
    start_s: float
    duration_s: float

    @property
    def end_s(self) -> float:
        return self.start_s + self.duration_s


@dataclass(frozen=True)
class RunConditions:
    """What a run drove through, flat enough to read in the JSON."""

    id: str
    kind: RunKind
    family: Family
    cell: str
    profile: str
    mission: str
    cruise_speed_m_s: float
    dwell_s: float
    ambient_c: float
    roughness_nm: float
    grade: tuple[float, float, float] | None  # x_start_m, x_end_m, dz_dx of a slope band
    loads: int
    noise_scale: float
    telemetry_period_s: float
    drop_fraction: float
    duplicate_fraction: float
    jitter_s: float
    late_fraction: float
    stale_fraction: float
    silences: tuple[Silence, ...]
    spread_resistance: tuple[float, ...]
    spread_emf: tuple[float, ...]
    spread_torque: tuple[float, ...]
    start: MonitorStart
    duration_s: float
    faults: tuple[FaultTruth, ...]


@dataclass(frozen=True)
class FrameCounts:
    """Frames of one run: grid samples, what the link did, what reached the pipeline and the
    checker's verdicts (name -> count over the four wheels)."""

    grid_samples: int
    lost: int
    duplicated: int
    late: int
    stale: int
    fed: int
    verdicts: tuple[tuple[str, int], ...]


@dataclass(frozen=True)
class BaselineResult:
    """The paper's fixed-threshold filter on one run (see :mod:`rover_hil.runner`).

    ``alarms`` (t_s, wheel) at the default threshold; per sweep threshold: healthy false
    alarms, and for fault runs whether / how soon the (first) faulted wheel alarmed and which
    wheel alarmed first.
    """

    threshold_rad_s: float
    alarms: tuple[tuple[float, int], ...]
    exposure_wheel_h: float
    sweep_false: tuple[int, ...]
    max_abs_rad_s: tuple[float, ...]
    sweep_detected: tuple[bool, ...] = ()
    sweep_delay_s: tuple[float | None, ...] = ()
    sweep_first_wheel: tuple[int | None, ...] = ()


@dataclass(frozen=True)
class RunResult:
    """One simulated run: its conditions, the monitor's records, the baseline, the frames.

    ``monitor_start_s``: when the monitor began to receive; ``first_motion_s``: the first
    telemetry sample at or after it at which a wheel turns at 0.5 rad/s or more;
    ``temperature_c``: the coldest and hottest winding of the run.
    """

    conditions: RunConditions
    monitor_start_s: float
    first_motion_s: float
    temperature_c: tuple[float, float]
    frames: FrameCounts
    alerts: tuple[AlertRecord, ...]
    baseline: BaselineResult


@dataclass(frozen=True)
class Checkpoint:
    """At ``t_s`` the truth was ``truth`` and the latest record said ``reported`` (None: no
    record with a delta yet)."""

    t_s: float
    truth: float
    reported: float | None

    @property
    def within(self) -> bool:
        return self.reported is not None and abs(self.reported - self.truth) <= 0.05 + 1e-12


@dataclass(frozen=True)
class DetectionScore:
    """The score of one injected short (definitions in :mod:`rover_hil.scoring`)."""

    detected: bool
    delay_s: float | None
    first_alert_delay_s: float | None
    isolated: bool | None
    model: str | None
    model_right: bool | None
    model_right_within_1s: bool
    ratio: float | None
    ratio_error_at_alert: float | None
    ratio_error_final: float | None
    last_model: str | None
    last_ratio: float | None
    last_ratio_error: float | None
    intermittent_flagged: bool
    checkpoints: tuple[Checkpoint, ...]
    in_time: bool | None


@dataclass(frozen=True)
class LostScore:
    """Telemetry-lost behaviour of one run around the injected silences."""

    silences: int
    suspected: int
    confirmed: int
    misfires: int
    shorts_near_silence: int


@dataclass(frozen=True)
class RunScore:
    """Every score of one run. ``passed``: the run meets its family's definition (None for
    healthy runs, which are counted, not passed)."""

    false_alarms: int
    exposure_wheel_h: float
    suspected_false: int
    baseline_false_alarms: int
    lost: LostScore
    detector: tuple[DetectionScore, ...]
    baseline: tuple[DetectionScore, ...]
    passed: bool | None


@dataclass(frozen=True)
class ScoredRun:
    """A run and its score, as written to ``evaluation.json``."""

    result: RunResult
    score: RunScore


# ------------------------------------------------------------------------- JSON boundary

def to_jsonable(value: Any) -> Any:
    """A typed value as plain JSON values (NaN and inf as None)."""
    if isinstance(value, AlertRecord):
        return value.to_dict()
    if isinstance(value, Enum):
        return value.value
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: to_jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if value is None or isinstance(value, (bool, int, str)):
        return value
    if hasattr(value, "tolist"):  # numpy arrays and scalars
        return to_jsonable(value.tolist())
    return str(value)  # anything else (a configuration's odd member): its text, for the record


def _hints(cls: type) -> dict[str, Any]:
    import sys

    module = sys.modules[cls.__module__]
    return typing.get_type_hints(cls, vars(module))


def _from(tp: Any, data: Any) -> Any:
    origin = typing.get_origin(tp)
    if origin in (Union, types.UnionType):
        args = typing.get_args(tp)
        if data is None and type(None) in args:
            return None
        rest = [a for a in args if a is not type(None)]
        if len(rest) == 1:
            return _from(rest[0], data)
        for a in rest:  # e.g. bool | None handled above; int | float
            try:
                return _from(a, data)
            except (TypeError, ValueError, KeyError):
                continue
        raise ValueError(f"no type of {tp} fits {data!r}")
    if origin is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_from(args[0], v) for v in data)
        return tuple(_from(a, v) for a, v in zip(args, data, strict=True))
    if origin is dict:
        k_tp, v_tp = typing.get_args(tp)
        return {_from(k_tp, k): _from(v_tp, v) for k, v in data.items()}
    if tp is AlertRecord:
        return from_dict(data)
    if isinstance(tp, type) and issubclass(tp, Enum):
        return tp(data)
    if dataclasses.is_dataclass(tp):
        return from_jsonable(tp, data)  # type: ignore[arg-type]
    if tp is float:
        return math.nan if data is None else float(data)
    if tp is bool:
        if not isinstance(data, bool):
            raise TypeError(f"expected a bool, got {data!r}")
        return data
    if tp is int:
        if isinstance(data, bool) or not isinstance(data, int):
            raise TypeError(f"expected an int, got {data!r}")
        return data
    if tp is str:
        if not isinstance(data, str):
            raise TypeError(f"expected a string, got {data!r}")
        return data
    if tp is Any:
        return data
    raise TypeError(f"cannot read {tp!r} from JSON")


def from_jsonable(cls: type[T], data: Any) -> T:
    """Inverse of :func:`to_jsonable` for the dataclass ``cls``."""
    if not isinstance(data, dict):
        raise TypeError(f"{cls.__name__} needs an object, got {type(data).__name__}")
    hints = _hints(cls)
    kwargs = {f.name: _from(hints[f.name], data[f.name])
              for f in dataclasses.fields(cls)  # type: ignore[arg-type]
              if f.name in data}
    return cls(**kwargs)
