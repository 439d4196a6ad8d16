"""The control protocol of the emulator: request and reply records and their JSON (pure).

A client sends one request as the payload of a zenoh ``get`` on ``rover/<id>/control``; the
emulator answers with one reply. Requests (field ``op`` chooses the kind):

``{"op": "inject", "wheel": 2, "model": "B", "ratio": 0.3, "ramp_s": 0.0}``
    start a winding short on ``wheel`` (1-4) now: Model ``A`` or ``B``, shorted fraction
    ``ratio`` in [0, 1), growing linearly over ``ramp_s`` seconds of simulated time, 0 to
    :data:`MAX_TIME_S` (``ramp_s`` is optional, default 0: abrupt). The new short *replaces*
    any short the wheel already has, unless ``"add": true`` stacks it on top. Optional
    ``"period_s": P, "duty": D`` make it intermittent: active for the first ``D`` (0 < D <= 1)
    of every ``P`` seconds (0 < P <= :data:`MAX_TIME_S`; ``period_s`` 0, the default, means
    always on).
``{"op": "clear", "wheel": 2}``
    remove the faults of ``wheel``; ``"wheel": null`` (or no ``wheel``) clears all wheels.
``{"op": "status"}``
    ask for the active faults, the simulated time and the frames sent per wheel.

Replies: ``{"ok": true, "error": null, "message": "...", "status": {...} | null}`` or
``{"ok": false, "error": "why", "message": "", "status": null}``. ``status`` (present for a
status request, optional otherwise) is ``{"rover": id, "t_s": simulated time in s,
"frames_sent": {"1": n1, ...}, "faults": [fault summaries]}``; a fault summary is ``{"wheel",
"kind", "model", "ratio", "onset_s", "ramp_s", "severity", "detail"}``.

Parsing is strict: exact field sets, typed values, one :class:`ControlError` with a message
meant for people (``wheel must be 1-4, got 7``). ``*_to_json`` and ``*_from_json`` are exact
inverses. A request may also come as selector parameters (``rover/rover1/control?op=status``,
for zenoh's stock tools): :func:`request_from_parameters`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import Enum
from typing import Any, ClassVar

from protocols.domain import WHEELS as WHEELS
from protocols.domain import ShortModel
from protocols.errors import ProtocolError

#: the longest time (onset, ramp, period) any fault description may give, in seconds of
#: simulated time (about 11.6 days): far beyond any run, small enough for exact arithmetic
MAX_TIME_S = 1.0e6


class ControlError(ProtocolError, ValueError):
    """A control request or reply that does not fit the schema."""


class ControlOp(Enum):
    """What a request asks for."""

    INJECT = "inject"
    CLEAR = "clear"
    STATUS = "status"


#: the short-circuit model, defined once in :mod:`protocols.domain` (old name kept)
ShortCircuitModel = ShortModel


# ---------------------------------------------------------------------------------------------
# Field checks: one message style everywhere.

def _as_float(value: object) -> float | None:
    """``value`` as a finite float if it is a real number (not a bool), else ``None``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    try:
        number = float(value)
    except OverflowError:  # an integer too large for a float
        return None
    return number if math.isfinite(number) else None


def check_wheel(wheel: object) -> int:
    """Return ``wheel`` if it is an ``int`` 1-4, else raise ``wheel must be 1-4, got ...``."""
    if isinstance(wheel, bool) or not isinstance(wheel, int) or wheel not in WHEELS:
        raise ControlError(f"wheel must be 1-4, got {wheel!r}")
    return wheel


def check_ratio(ratio: object) -> float:
    """Return ``ratio`` as a float if it is a finite number in [0, 1), else raise."""
    number = _as_float(ratio)
    if number is None or not 0.0 <= number < 1.0:
        raise ControlError(f"ratio must be in [0, 1), got {ratio!r}")
    return number


def check_model(model: object) -> ShortCircuitModel:
    """Return the model for ``"A"``/``"B"`` (or the enum itself), else raise."""
    if isinstance(model, ShortCircuitModel):
        return model
    if isinstance(model, str) and model in ("A", "B"):
        return ShortCircuitModel(model)
    raise ControlError(f"model must be A or B, got {model!r}")


def _check_nonneg(name: str, value: object) -> float:
    number = _as_float(value)
    if number is None or number < 0.0:
        raise ControlError(f"{name} must be a finite number >= 0, got {value!r}")
    return number


def check_time(name: str, value: object) -> float:
    """Return ``value`` as a float if it is a finite number of seconds in [0, MAX_TIME_S]."""
    number = _as_float(value)
    if number is None or not 0.0 <= number <= MAX_TIME_S:
        raise ControlError(f"{name} must be a number of seconds in [0, {MAX_TIME_S:g}], "
                           f"got {value!r}")
    return number


def check_duty(value: object) -> float:
    """Return ``value`` as a float if it is a duty fraction in (0, 1]."""
    number = _as_float(value)
    if number is None or not 0.0 < number <= 1.0:
        raise ControlError(f"duty must be in (0, 1], got {value!r}")
    return number


def _check_bool(name: str, value: object) -> bool:
    if not isinstance(value, bool):
        raise ControlError(f"{name} must be true or false, got {value!r}")
    return value


def _check_finite(name: str, value: object) -> float:
    number = _as_float(value)
    if number is None:
        raise ControlError(f"{name} must be a finite number, got {value!r}")
    return number


def _check_str(name: str, value: object) -> str:
    if not isinstance(value, str):
        raise ControlError(f"{name} must be a string, got {value!r}")
    return value


# ---------------------------------------------------------------------------------------------
# Requests

@dataclass(frozen=True)
class InjectRequest:
    """Start a short on ``wheel`` now, ``ratio`` of the turns, reached after ``ramp_s`` s.

    The short replaces the wheel's present shorts unless ``add``. ``period_s`` > 0 makes it
    intermittent: on for the first ``duty`` fraction of every ``period_s`` seconds.
    """

    wheel: int
    model: ShortCircuitModel
    ratio: float
    ramp_s: float = 0.0
    add: bool = False
    period_s: float = 0.0
    duty: float = 1.0
    op: ClassVar[ControlOp] = ControlOp.INJECT

    def __post_init__(self) -> None:
        check_wheel(self.wheel)
        if not isinstance(self.model, ShortCircuitModel):
            raise ControlError(f"model must be A or B, got {self.model!r}")
        object.__setattr__(self, "ratio", check_ratio(self.ratio))
        object.__setattr__(self, "ramp_s", check_time("ramp_s", self.ramp_s))
        _check_bool("add", self.add)
        object.__setattr__(self, "period_s", check_time("period_s", self.period_s))
        object.__setattr__(self, "duty", check_duty(self.duty))


@dataclass(frozen=True)
class ClearRequest:
    """Remove the faults of ``wheel``, or of every wheel when ``wheel`` is ``None``."""

    wheel: int | None = None
    op: ClassVar[ControlOp] = ControlOp.CLEAR

    def __post_init__(self) -> None:
        if self.wheel is not None:
            check_wheel(self.wheel)


@dataclass(frozen=True)
class StatusRequest:
    """Ask for the active faults, simulated time and frames sent."""

    op: ClassVar[ControlOp] = ControlOp.STATUS


ControlRequest = InjectRequest | ClearRequest | StatusRequest


def describe_request(request: ControlRequest) -> str:
    """Plain words, e.g. ``inject wheel 2 model B ratio 0.300 ramp 0 s``."""
    if isinstance(request, InjectRequest):
        text = (f"inject wheel {request.wheel} model {request.model.value} ratio "
                f"{request.ratio:.3f} ramp {request.ramp_s:g} s")
        if request.period_s > 0:
            text += f" every {request.period_s:g} s for {request.duty:.0%}"
        return text + (" (added)" if request.add else "")
    if isinstance(request, ClearRequest):
        return "clear all wheels" if request.wheel is None else f"clear wheel {request.wheel}"
    return "status"


def request_to_dict(request: ControlRequest) -> dict[str, Any]:
    """The JSON-able dict of ``request`` (see the module docstring)."""
    if isinstance(request, InjectRequest):
        d: dict[str, Any] = {"op": "inject", "wheel": request.wheel,
                             "model": request.model.value, "ratio": request.ratio,
                             "ramp_s": request.ramp_s}
        if request.add:
            d["add"] = True
        if request.period_s > 0:
            d.update(period_s=request.period_s, duty=request.duty)
        return d
    if isinstance(request, ClearRequest):
        return {"op": "clear", "wheel": request.wheel}
    if isinstance(request, StatusRequest):
        return {"op": "status"}
    raise ControlError(f"not a control request: {request!r}")


_REQUEST_FIELDS: dict[ControlOp, tuple[frozenset[str], frozenset[str]]] = {
    # op -> (required fields besides op, optional fields)
    ControlOp.INJECT: (frozenset({"wheel", "model", "ratio"}),
                       frozenset({"ramp_s", "add", "period_s", "duty"})),
    ControlOp.CLEAR: (frozenset(), frozenset({"wheel"})),
    ControlOp.STATUS: (frozenset(), frozenset()),
}


def _check_fields(
    d: Mapping[str, Any], what: str, required: frozenset[str], optional: frozenset[str]
) -> None:
    missing = sorted(required - set(d))
    if missing:
        raise ControlError(f"{what} needs {', '.join(missing)}")
    unknown = sorted(set(d) - required - optional)
    if unknown:
        raise ControlError(f"unknown field(s) in {what}: {', '.join(map(str, unknown))}")


def request_from_dict(d: Mapping[str, Any]) -> ControlRequest:
    """Parse a request dict; raise :class:`ControlError` with a message for people."""
    if not isinstance(d, Mapping):
        raise ControlError("a control request must be a JSON object")
    op_text = d.get("op")
    try:
        op = ControlOp(op_text)
    except ValueError:
        raise ControlError(
            f"op must be one of inject, clear, status, got {op_text!r}"
        ) from None
    body = {k: v for k, v in d.items() if k != "op"}
    required, optional = _REQUEST_FIELDS[op]
    _check_fields(body, f"{op.value} request", required, optional)
    if op is ControlOp.INJECT:
        return InjectRequest(
            wheel=check_wheel(body["wheel"]),
            model=check_model(body["model"]),
            ratio=check_ratio(body["ratio"]),
            ramp_s=check_time("ramp_s", body.get("ramp_s", 0.0)),
            add=_check_bool("add", body.get("add", False)),
            period_s=check_time("period_s", body.get("period_s", 0.0)),
            duty=check_duty(body.get("duty", 1.0)),
        )
    if op is ControlOp.CLEAR:
        wheel = body.get("wheel")
        return ClearRequest(None if wheel is None else check_wheel(wheel))
    return StatusRequest()


def request_to_json(request: ControlRequest) -> str:
    """One compact JSON object."""
    return json.dumps(request_to_dict(request), separators=(",", ":"), allow_nan=False)


def _loads(text: str | bytes, what: str) -> Any:
    try:
        return json.loads(text)
    except (ValueError, UnicodeDecodeError) as exc:
        raise ControlError(f"{what} is not JSON: {exc}") from None
    except RecursionError:
        raise ControlError(f"{what} is nested too deeply") from None


def request_from_json(text: str | bytes) -> ControlRequest:
    """Inverse of :func:`request_to_json`."""
    return request_from_dict(_loads(text, "control request"))


def request_from_parameters(params: Mapping[str, str]) -> ControlRequest:
    """Parse selector parameters (``op=inject;wheel=2;model=B;ratio=0.3;ramp_s=0``).

    Values arrive as text; numbers are converted before the usual checks, so the messages
    are the same as for JSON (``wheel must be 1-4, got '7x'``).
    """
    d: dict[str, Any] = dict(params)
    if "wheel" in d:
        d["wheel"] = _maybe(int, d["wheel"])
    for name in ("ratio", "ramp_s", "period_s", "duty"):
        if name in d:
            d[name] = _maybe(float, d[name])
    if "add" in d:
        d["add"] = {"true": True, "false": False}.get(str(d["add"]).lower(), d["add"])
    return request_from_dict(d)


def _maybe(convert: Any, text: str) -> Any:
    try:
        return convert(text)
    except (TypeError, ValueError):
        return text


# ---------------------------------------------------------------------------------------------
# Replies

@dataclass(frozen=True)
class FaultSummary:
    """One fault the emulator holds: where, what, how much, since when, how strong now.

    ``kind`` is ``short_circuit`` or another kind name of the emulator (``friction``,
    ``sensor_bias``, ...); ``model``/``ratio`` are set for short circuits; ``severity`` is the
    fraction of the full size acting at the status time (``None`` if not reported); ``detail``
    carries the other kinds' parameters as text.
    """

    wheel: int
    kind: str = "short_circuit"
    model: ShortCircuitModel | None = None
    ratio: float | None = None
    onset_s: float = 0.0
    ramp_s: float = 0.0
    severity: float | None = None
    detail: str = ""

    def __post_init__(self) -> None:
        check_wheel(self.wheel)
        if not isinstance(self.kind, str) or not self.kind:
            raise ControlError(f"fault kind must be a non-empty string, got {self.kind!r}")
        if self.model is not None and not isinstance(self.model, ShortCircuitModel):
            raise ControlError(f"model must be A or B, got {self.model!r}")
        if self.ratio is not None:
            object.__setattr__(self, "ratio", check_ratio(self.ratio))
        object.__setattr__(self, "onset_s", _check_finite("onset_s", self.onset_s))
        object.__setattr__(self, "ramp_s", _check_nonneg("ramp_s", self.ramp_s))
        if self.severity is not None:
            sev = _check_nonneg("severity", self.severity)
            if sev > 1.0:
                raise ControlError(f"severity must be in [0, 1], got {self.severity!r}")
            object.__setattr__(self, "severity", sev)
        _check_str("detail", self.detail)

    @classmethod
    def from_spec(cls, spec: Mapping[str, Any], severity: float | None = None) -> FaultSummary:
        """Build from the emulator's fault mapping (``emulator.faults.fault_to_mapping``).

        Keys ``wheel``, ``kind``, ``model``, ``ratio``, ``at`` (onset, s), ``ramp`` (s); any
        other keys become ``detail`` as ``key=value`` text.
        """
        rest = {k: v for k, v in spec.items()
                if k not in ("wheel", "kind", "model", "ratio", "at", "ramp")}
        model = spec.get("model")
        return cls(
            wheel=check_wheel(spec.get("wheel")),
            kind=str(spec.get("kind", "short_circuit")),
            model=None if model is None else check_model(model),
            ratio=spec.get("ratio"),
            onset_s=spec.get("at", 0.0),
            ramp_s=spec.get("ramp", 0.0),
            severity=severity,
            detail=" ".join(f"{k}={v}" for k, v in rest.items()),
        )

    def to_dict(self) -> dict[str, Any]:
        return {"wheel": self.wheel, "kind": self.kind,
                "model": None if self.model is None else self.model.value,
                "ratio": self.ratio, "onset_s": self.onset_s, "ramp_s": self.ramp_s,
                "severity": self.severity, "detail": self.detail}

    def describe(self) -> str:
        """Plain words, e.g. ``wheel 2 short circuit model B ratio 0.300 since t=5.00 s``."""
        text = f"wheel {self.wheel} {self.kind.replace('_', ' ')}"
        if self.model is not None:
            text += f" model {self.model.value}"
        if self.ratio is not None:
            text += f" ratio {self.ratio:.3f}"
        if self.detail:
            text += f" {self.detail}"
        text += f" since t={self.onset_s:.2f} s"
        if self.ramp_s > 0:
            text += f" ramp {self.ramp_s:g} s"
        if self.severity is not None and self.severity < 1.0:
            text += f" ({self.severity * 100:.0f} % now)"
        return text


_FAULT_FIELDS = frozenset({"wheel", "kind", "model", "ratio", "onset_s", "ramp_s",
                           "severity", "detail"})


def fault_summary_from_dict(d: Mapping[str, Any]) -> FaultSummary:
    """Inverse of :meth:`FaultSummary.to_dict`."""
    if not isinstance(d, Mapping):
        raise ControlError("a fault summary must be a JSON object")
    _check_fields(d, "fault summary", _FAULT_FIELDS, frozenset())
    model = d["model"]
    return FaultSummary(
        wheel=check_wheel(d["wheel"]),
        kind=_check_str("fault kind", d["kind"]),
        model=None if model is None else check_model(model),
        ratio=None if d["ratio"] is None else check_ratio(d["ratio"]),
        onset_s=_check_finite("onset_s", d["onset_s"]),
        ramp_s=_check_nonneg("ramp_s", d["ramp_s"]),
        severity=None if d["severity"] is None else _check_nonneg("severity", d["severity"]),
        detail=_check_str("detail", d["detail"]),
    )


@dataclass(frozen=True)
class StatusReport:
    """What a status request returns.

    ``rover``: rover id; ``t_s``: simulated time in s; ``frames_sent``: wheel (1-4) -> number
    of telemetry frames sent so far; ``faults``: the faults the emulator holds.
    """

    rover: str
    t_s: float
    frames_sent: Mapping[int, int] = field(default_factory=dict)
    faults: tuple[FaultSummary, ...] = ()

    def __post_init__(self) -> None:
        if not isinstance(self.rover, str) or not self.rover:
            raise ControlError(f"rover must be a non-empty string, got {self.rover!r}")
        object.__setattr__(self, "t_s", _check_finite("t_s", self.t_s))
        if not isinstance(self.frames_sent, Mapping):
            raise ControlError("frames_sent must map wheel to a count")
        frames: dict[int, int] = {}
        for wheel, count in self.frames_sent.items():
            check_wheel(wheel)
            if isinstance(count, bool) or not isinstance(count, int) or count < 0:
                raise ControlError(f"frames sent must be an integer >= 0, got {count!r}")
            frames[wheel] = count
        object.__setattr__(self, "frames_sent", dict(sorted(frames.items())))
        faults = tuple(self.faults)
        if not all(isinstance(f, FaultSummary) for f in faults):
            raise ControlError("faults must be FaultSummary records")
        object.__setattr__(self, "faults", faults)

    def to_dict(self) -> dict[str, Any]:
        return {"rover": self.rover, "t_s": self.t_s,
                "frames_sent": {str(w): n for w, n in self.frames_sent.items()},
                "faults": [f.to_dict() for f in self.faults]}


def status_from_dict(d: Mapping[str, Any]) -> StatusReport:
    """Inverse of :meth:`StatusReport.to_dict`."""
    if not isinstance(d, Mapping):
        raise ControlError("a status report must be a JSON object")
    _check_fields(d, "status report", frozenset({"rover", "t_s", "frames_sent", "faults"}),
                  frozenset())
    frames_in = d["frames_sent"]
    if not isinstance(frames_in, Mapping):
        raise ControlError("frames_sent must be an object of wheel: count")
    frames: dict[int, int] = {}
    for key, count in frames_in.items():
        wheel = _maybe(int, key) if isinstance(key, str) and key.isdigit() else key
        frames[check_wheel(wheel)] = count
    faults_in = d["faults"]
    if not isinstance(faults_in, list):
        raise ControlError("faults must be a list")
    return StatusReport(
        rover=_check_str("rover", d["rover"]),
        t_s=_check_finite("t_s", d["t_s"]),
        frames_sent=frames,
        faults=tuple(fault_summary_from_dict(f) for f in faults_in),
    )


@dataclass(frozen=True)
class ControlReply:
    """The emulator's answer: ``ok`` with a ``message``, or not ``ok`` with an ``error``."""

    ok: bool
    error: str | None = None
    message: str = ""
    status: StatusReport | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.ok, bool):
            raise ControlError(f"ok must be true or false, got {self.ok!r}")
        if self.ok and self.error is not None:
            raise ControlError("a successful reply carries no error")
        if not self.ok and (not isinstance(self.error, str) or not self.error):
            raise ControlError("a failed reply needs an error message")
        _check_str("message", self.message)
        if self.status is not None and not isinstance(self.status, StatusReport):
            raise ControlError("status must be a StatusReport")

    @classmethod
    def success(cls, message: str = "", status: StatusReport | None = None) -> ControlReply:
        """A successful reply."""
        return cls(ok=True, error=None, message=message, status=status)

    @classmethod
    def failure(cls, error: str) -> ControlReply:
        """A refused or failed request (``error`` is shown to the user as is)."""
        return cls(ok=False, error=error)


def reply_to_dict(reply: ControlReply) -> dict[str, Any]:
    return {"ok": reply.ok, "error": reply.error, "message": reply.message,
            "status": None if reply.status is None else reply.status.to_dict()}


def reply_from_dict(d: Mapping[str, Any]) -> ControlReply:
    """Inverse of :func:`reply_to_dict`."""
    if not isinstance(d, Mapping):
        raise ControlError("a control reply must be a JSON object")
    _check_fields(d, "control reply", frozenset({"ok", "error", "message", "status"}),
                  frozenset())
    error = d["error"]
    if error is not None:
        _check_str("error", error)
    status = d["status"]
    return ControlReply(
        ok=d["ok"],
        error=error,
        message=_check_str("message", d["message"]),
        status=None if status is None else status_from_dict(status),
    )


def reply_to_json(reply: ControlReply) -> str:
    """One compact JSON object."""
    return json.dumps(reply_to_dict(reply), separators=(",", ":"), allow_nan=False)


def reply_from_json(text: str | bytes) -> ControlReply:
    """Inverse of :func:`reply_to_json`."""
    return reply_from_dict(_loads(text, "control reply"))
