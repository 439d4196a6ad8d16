"""The alert record: the zenoh payload on ``rover/<id>/alert`` and one JSON line per transition.

Fields (all always present, in this order):

``rover``   rover id string
``wheel``   1-4, or ``None`` for the whole rover
``kind``    :class:`AlertKind` value: ``short_circuit``, ``telemetry_lost``,
            ``telemetry_corrupt`` (frames that fail their checks, physically impossible
            values), ``telemetry_conflict`` (a wheel's stream is not one consistent
            sequence: a stuck or erratic alive counter, two sources on one identifier, a
            counter that runs ahead of the clock, a wrong period; while it is open that
            wheel's short-circuit verdicts are held), ``recording_failed`` (``wheel`` None:
            the ``--log`` recording stopped on a write error; detection goes on)
``state``   :class:`AlertState` value: ``suspected``, ``confirmed``, ``updated`` (a confirmed
            alert whose model changed or whose ratio moved by ``UPDATE_RATIO_STEP`` or more
            since the last record: the alert stays confirmed), ``cleared``
``model``   ``"A"``, ``"B"`` or ``None`` (short circuits only, once classified)
``ratio``   estimated shorted fraction delta, or ``None``
``t``       telemetry timestamp in seconds (the CAN frame's timestamp) of the frame at which
            the transition happened
``detail``  free text for people (may be empty)
``seq``     transition counter of this ground station, from 0
``pattern`` short circuits: ``"steady"``, or ``"intermittent"`` for a short that makes and
            breaks contact (``ratio`` is then delta while it is shorted), else ``None``
``duty``    intermittent shorts: the fraction of the time it is shorted, else ``None``

Records are frozen dataclasses; :func:`to_json` / :func:`from_json` are exact inverses.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from enum import Enum
from typing import Any

from protocols.errors import AlertRecordError


class AlertKind(Enum):
    SHORT_CIRCUIT = "short_circuit"
    TELEMETRY_LOST = "telemetry_lost"
    TELEMETRY_CORRUPT = "telemetry_corrupt"
    TELEMETRY_CONFLICT = "telemetry_conflict"
    RECORDING_FAILED = "recording_failed"


class AlertState(Enum):
    SUSPECTED = "suspected"
    CONFIRMED = "confirmed"
    UPDATED = "updated"  # still confirmed, with a new model or ratio
    CLEARED = "cleared"


#: A confirmed short is re-reported (``updated``) when its ratio moves by this much: half the
#: +-0.05 an operator needs, so the latest record stays within it while a short grows.
UPDATE_RATIO_STEP = 0.025

FIELDS = ("rover", "wheel", "kind", "state", "model", "ratio", "t", "detail", "seq", "pattern",
          "duty")
#: Fields a record from an older ground station may lack (they read as None).
OPTIONAL_FIELDS = ("pattern", "duty")
#: Values of ``pattern``.
PATTERNS = ("steady", "intermittent")


@dataclass(frozen=True)
class AlertRecord:
    """One alert transition. See the module docstring for the fields."""

    rover: str
    wheel: int | None
    kind: AlertKind
    state: AlertState
    model: str | None
    ratio: float | None
    t: float
    detail: str = ""
    seq: int = 0
    pattern: str | None = None
    duty: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.rover, str) or not self.rover:
            raise AlertRecordError("rover must be a non-empty string")
        if self.wheel is not None and self.wheel not in (1, 2, 3, 4):
            raise AlertRecordError(f"wheel must be 1-4 or None, got {self.wheel!r}")
        if not isinstance(self.kind, AlertKind) or not isinstance(self.state, AlertState):
            raise AlertRecordError("kind and state must be AlertKind and AlertState")
        if self.model not in (None, "A", "B"):
            raise AlertRecordError(f"model must be 'A', 'B' or None, got {self.model!r}")
        if self.ratio is not None and not (math.isfinite(self.ratio) and 0 <= self.ratio < 1):
            raise AlertRecordError(f"ratio must be in [0, 1) or None, got {self.ratio!r}")
        if not math.isfinite(self.t):
            raise AlertRecordError("t must be finite")
        if self.pattern is not None and self.pattern not in PATTERNS:
            raise AlertRecordError(f"pattern must be one of {', '.join(PATTERNS)} or None")
        if self.duty is not None and not (math.isfinite(self.duty) and 0 < self.duty <= 1):
            raise AlertRecordError(f"duty must be in (0, 1] or None, got {self.duty!r}")

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["kind"] = self.kind.value
        d["state"] = self.state.value
        return {k: d[k] for k in FIELDS}

    def headline(self) -> str:
        """Plain words for an operator, e.g. ``wheel 2 short circuit CONFIRMED, model B, 30 %``."""
        where = f"wheel {self.wheel}" if self.wheel is not None else "rover"
        words = [where, self.kind.value.replace("_", " "), self.state.value.upper()]
        text = " ".join(words)
        if self.model is not None:
            text += f", model {self.model}"
        if self.ratio is not None:
            text += f", {self.ratio * 100:.0f} %"
        if self.pattern == "intermittent":
            text += ", intermittent"
            if self.duty is not None:
                text += f" ({self.duty * 100:.0f} % of the time)"
        return text


def to_json(record: AlertRecord) -> str:
    """One compact JSON line (no newline)."""
    return json.dumps(record.to_dict(), separators=(",", ":"))


def from_dict(d: dict[str, Any]) -> AlertRecord:
    """Parse a dict with exactly the record's fields; raise :class:`AlertRecordError`."""
    if not isinstance(d, dict) or not set(FIELDS) - set(OPTIONAL_FIELDS) <= set(d) <= set(FIELDS):
        raise AlertRecordError(f"alert record needs exactly the fields {', '.join(FIELDS)}")
    try:
        return AlertRecord(
            rover=d["rover"],
            wheel=d["wheel"],
            kind=AlertKind(d["kind"]),
            state=AlertState(d["state"]),
            model=d["model"],
            ratio=None if d["ratio"] is None else float(d["ratio"]),
            t=float(d["t"]),
            detail=str(d["detail"]),
            seq=int(d["seq"]),
            pattern=d.get("pattern"),
            duty=None if d.get("duty") is None else float(d["duty"]),
        )
    except (TypeError, ValueError) as exc:
        if isinstance(exc, AlertRecordError):
            raise
        raise AlertRecordError(f"bad alert record: {exc}") from None


def from_json(text: str | bytes) -> AlertRecord:
    """Inverse of :func:`to_json`."""
    try:
        d = json.loads(text)
    except (ValueError, UnicodeDecodeError) as exc:
        raise AlertRecordError(f"alert record is not JSON: {exc}") from None
    return from_dict(d)
