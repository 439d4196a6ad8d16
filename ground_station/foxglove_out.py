"""What the monitor sees, as Foxglove channels: live on a websocket, recorded in MCAP.

The pure part, :class:`FoxgloveAdapter`, turns each :class:`~ground_station.pipeline.PipelineEvent`
into :class:`FoxgloveMessage` values (topic, log time in ns, a JSON-able payload), one channel
per thing a user plots (``<id>`` the rover, ``<n>`` the wheel 1-4):

- ``/rover/<id>/wheel/<n>/telemetry``: ``current_a``, ``speed_rad_s``, ``voltage_v``,
  ``temperature_c`` (null where the source carries none), as decoded;
- ``/rover/<id>/wheel/<n>/diagnosis``: the detector after that sample: residual
  ``V - R I - Ke w - c`` (V) with its ±3 sigma band, the CUSUM ``statistic`` against its
  ``threshold`` 1, the baseline ``resistance_ohm`` and ``emf_constant_v_s_rad`` with bands
  where the detector gives a sigma, and the shorted fraction ``ratio`` (delta) with its band;
- ``/rover/<id>/pose``: ``x_m``, ``y_m``, ``heading_rad``;
- ``/rover/<id>/alerts``: every alert transition as a ``foxglove.Log`` (JSON encoding), level
  ERROR confirmed, WARNING suspected, INFO cleared.

Every schema is a JSON schema (:func:`channel_specs`); log times are the telemetry timestamps,
so a replayed log and the live run give the same file. :class:`FoxgloveSink` is the thin I/O
side: it opens an MCAP writer and/or a websocket server bound to 127.0.0.1 with the
``foxglove-sdk`` package (extra ``rover-hil[foxglove]``) and logs each message.
:func:`layout` builds the Foxglove layout shipped as ``docs/foxglove/rover-hil-layout.json``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ground_station.errors import GroundStationError
from ground_station.pipeline import PipelineEvent
from protocols.alerts import AlertRecord, AlertState
from protocols.domain import WHEELS
from protocols.telemetry import MotorSample, RoverPose

#: default websocket port of ``monitor --foxglove`` (Foxglove's own default)
DEFAULT_PORT = 8765
#: half-width of the residual band, in predicted standard deviations
RESIDUAL_BAND_SIGMA = 3.0
#: half-width of the R, Ke and delta bands, in standard deviations (95 %)
ESTIMATE_BAND_SIGMA = 1.96

# foxglove.Log levels (foxglove schemas: UNKNOWN 0, DEBUG 1, INFO 2, WARNING 3, ERROR 4, FATAL 5)
LOG_LEVEL = {AlertState.CLEARED: 2, AlertState.SUSPECTED: 3, AlertState.CONFIRMED: 4,
             AlertState.UPDATED: 4}


class FoxgloveError(GroundStationError):
    """Foxglove output cannot be set up (package missing, port taken, file unwritable)."""


@dataclass(frozen=True)
class ChannelSpec:
    """One channel: ``topic``, ``schema_name`` and its JSON ``schema``."""

    topic: str
    schema_name: str
    schema: dict[str, Any]


@dataclass(frozen=True)
class FoxgloveMessage:
    """One message for a channel: ``topic``, ``log_time_ns`` (telemetry time), ``payload``."""

    topic: str
    log_time_ns: int
    payload: dict[str, Any]


def _number(description: str, nullable: bool = False) -> dict[str, Any]:
    return {"type": ["number", "null"] if nullable else "number", "description": description}


def _object(title: str, properties: dict[str, dict[str, Any]]) -> dict[str, Any]:
    return {"title": title, "type": "object", "properties": properties,
            "required": list(properties)}


TELEMETRY_SCHEMA = _object("rover_hil.WheelTelemetry", {
    "t_s": _number("telemetry time (s)"),
    "wheel": {"type": "integer", "description": "wheel 1-4"},
    "current_a": _number("armature current (A)"),
    "speed_rad_s": _number("wheel speed (rad/s)"),
    "voltage_v": _number("armature voltage (V)"),
    "temperature_c": _number("winding temperature (degC), null if not measured", True),
})

_BAND = "band of the estimate above"
DIAGNOSIS_SCHEMA = _object("rover_hil.WheelDiagnosis", {
    "t_s": _number("telemetry time (s)"),
    "wheel": {"type": "integer", "description": "wheel 1-4"},
    "status": {"type": "string", "description": "detector status"},
    "residual_v": _number("V - R I - Ke w - c against the healthy baseline (V)"),
    "residual_sigma_v": _number("predicted standard deviation of the residual (V)"),
    "residual_low_v": _number("residual - 3 sigma (V)"),
    "residual_high_v": _number("residual + 3 sigma (V)"),
    "statistic": _number("CUSUM over its threshold (>= 1 is a fault)"),
    "threshold": _number("the statistic's fault threshold (1)"),
    "noise_v": _number("online noise estimate (V)"),
    "resistance_ohm": _number("baseline armature resistance (ohm)"),
    "resistance_low_ohm": _number(_BAND, True),
    "resistance_high_ohm": _number(_BAND, True),
    "emf_constant_v_s_rad": _number("baseline back-EMF constant (V s/rad)"),
    "emf_low_v_s_rad": _number(_BAND, True),
    "emf_high_v_s_rad": _number(_BAND, True),
    "model": {"type": ["string", "null"], "description": "short model A/B once suspected"},
    "ratio": _number("estimated shorted fraction delta, once suspected", True),
    "ratio_low": _number(_BAND, True),
    "ratio_high": _number(_BAND, True),
    "ratio_a": _number("delta under model A", True),
    "ratio_b": _number("delta under model B", True),
    "model_log_odds": _number("ln P(A)/P(B)"),
    "change_t_s": _number("estimated fault onset (s)", True),
})

POSE_SCHEMA = _object("rover_hil.RoverPose", {
    "t_s": _number("telemetry time (s)"),
    "x_m": _number("east (m)"),
    "y_m": _number("north (m)"),
    "heading_rad": _number("heading (rad)"),
})

_TIME = {"type": "object", "properties": {"sec": {"type": "integer", "minimum": 0},
                                          "nsec": {"type": "integer", "minimum": 0}}}
#: JSON schema of foxglove.Log (the Log panel reads it)
LOG_SCHEMA: dict[str, Any] = {
    "title": "foxglove.Log", "type": "object",
    "properties": {
        "timestamp": _TIME,
        "level": {"type": "integer", "description": "1 DEBUG, 2 INFO, 3 WARNING, 4 ERROR, 5 FATAL"},
        "message": {"type": "string"},
        "name": {"type": "string"},
        "file": {"type": "string"},
        "line": {"type": "integer", "minimum": 0},
    },
}


def telemetry_topic(rover_id: str, wheel: int) -> str:
    return f"/rover/{rover_id}/wheel/{wheel}/telemetry"


def diagnosis_topic(rover_id: str, wheel: int) -> str:
    return f"/rover/{rover_id}/wheel/{wheel}/diagnosis"


def pose_topic(rover_id: str) -> str:
    return f"/rover/{rover_id}/pose"


def alerts_topic(rover_id: str) -> str:
    return f"/rover/{rover_id}/alerts"


def channel_specs(rover_id: str) -> list[ChannelSpec]:
    """Every channel of one rover, in a fixed order."""
    specs = []
    for w in WHEELS:
        specs.append(ChannelSpec(telemetry_topic(rover_id, w), TELEMETRY_SCHEMA["title"],
                                 TELEMETRY_SCHEMA))
        specs.append(ChannelSpec(diagnosis_topic(rover_id, w), DIAGNOSIS_SCHEMA["title"],
                                 DIAGNOSIS_SCHEMA))
    specs.append(ChannelSpec(pose_topic(rover_id), POSE_SCHEMA["title"], POSE_SCHEMA))
    specs.append(ChannelSpec(alerts_topic(rover_id), "foxglove.Log", LOG_SCHEMA))
    return specs


def _ns(t_s: float) -> int:
    return max(0, round(t_s * 1e9))


def _finite(value: Any) -> float | None:
    """A float for JSON, or None (JSON has no NaN or infinity)."""
    if value is None:
        return None
    x = float(value)
    return x if math.isfinite(x) else None


def _band(value: float | None, sigma: Any, k: float,
          lo: float = -math.inf, hi: float = math.inf) -> tuple[float | None, float | None]:
    s = _finite(sigma)
    if value is None or s is None:
        return None, None
    return max(lo, value - k * s), min(hi, value + k * s)


def telemetry_payload(t_s: float, sample: MotorSample,
                      temperature_c: float | None = None) -> dict[str, Any]:
    """The telemetry message of one decoded sample."""
    return {"t_s": t_s, "wheel": int(sample.wheel), "current_a": _finite(sample.current_a),
            "speed_rad_s": _finite(sample.speed_rad_s), "voltage_v": _finite(sample.voltage_v),
            "temperature_c": _finite(temperature_c)}


def diagnosis_payload(t_s: float, wheel: int, verdict: Any) -> dict[str, Any]:
    """The diagnosis message of one detector verdict.

    Fields the detector may or may not have (``ratio_sigma``, ``resistance_sigma_ohm``,
    ``emf_sigma_v_s_rad``) are read with ``getattr``; without them the bands are null.
    """
    residual = _finite(verdict.residual_v)
    sigma = _finite(verdict.residual_sigma_v)
    r = _finite(verdict.resistance_ohm)
    ke = _finite(verdict.emf_constant_v_s_rad)
    ratio = _finite(verdict.ratio)
    r_lo, r_hi = _band(r, getattr(verdict, "resistance_sigma_ohm", None), ESTIMATE_BAND_SIGMA)
    ke_lo, ke_hi = _band(ke, getattr(verdict, "emf_sigma_v_s_rad", None), ESTIMATE_BAND_SIGMA)
    d_lo, d_hi = _band(ratio, getattr(verdict, "ratio_sigma", None), ESTIMATE_BAND_SIGMA,
                       0.0, 1.0)
    res_lo, res_hi = _band(residual, sigma, RESIDUAL_BAND_SIGMA)
    model = verdict.model
    status = verdict.status
    return {
        "t_s": t_s, "wheel": wheel,
        "status": getattr(status, "value", str(status)),
        "residual_v": residual, "residual_sigma_v": sigma,
        "residual_low_v": res_lo, "residual_high_v": res_hi,
        "statistic": _finite(verdict.statistic), "threshold": 1.0,
        "noise_v": _finite(getattr(verdict, "noise_v", None)),
        "resistance_ohm": r, "resistance_low_ohm": r_lo, "resistance_high_ohm": r_hi,
        "emf_constant_v_s_rad": ke, "emf_low_v_s_rad": ke_lo, "emf_high_v_s_rad": ke_hi,
        "model": None if model is None else getattr(model, "value", str(model)),
        "ratio": ratio, "ratio_low": d_lo, "ratio_high": d_hi,
        "ratio_a": _finite(getattr(verdict, "ratio_a", None)),
        "ratio_b": _finite(getattr(verdict, "ratio_b", None)),
        "model_log_odds": _finite(getattr(verdict, "model_log_odds", 0.0)),
        "change_t_s": _finite(getattr(verdict, "change_t_s", None)),
    }


def pose_payload(t_s: float, pose: RoverPose) -> dict[str, Any]:
    return {"t_s": t_s, "x_m": _finite(pose.x_m), "y_m": _finite(pose.y_m),
            "heading_rad": _finite(pose.heading_rad)}


def alert_payload(record: AlertRecord) -> dict[str, Any]:
    """A ``foxglove.Log`` for one alert transition (``name`` says which wheel)."""
    ns = _ns(record.t)
    text = record.headline()
    if record.detail:
        text += f": {record.detail}"
    return {"timestamp": {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000},
            "level": LOG_LEVEL[record.state], "message": text,
            "name": f"{record.rover}/wheel{record.wheel}" if record.wheel else record.rover,
            "file": record.kind.value, "line": record.seq}


class FoxgloveAdapter:
    """Pure: pipeline events in, Foxglove messages out (see the module docstring).

    ``temperature_c`` optionally maps a wheel to its latest winding temperature (degC) for
    sources that carry one.
    """

    def __init__(self, rover_id: str) -> None:
        self.rover_id = rover_id
        self.temperature_c: dict[int, float] = {}

    def messages(self, event: PipelineEvent) -> list[FoxgloveMessage]:
        out: list[FoxgloveMessage] = []
        t = event.t_s
        ns = _ns(t)
        sample = event.sample
        if isinstance(sample, MotorSample):
            w = int(sample.wheel)
            out.append(FoxgloveMessage(telemetry_topic(self.rover_id, w), ns,
                                       telemetry_payload(t, sample, self.temperature_c.get(w))))
            if event.verdict is not None:
                out.append(FoxgloveMessage(diagnosis_topic(self.rover_id, w), ns,
                                           diagnosis_payload(t, w, event.verdict)))
        elif isinstance(sample, RoverPose):
            out.append(FoxgloveMessage(pose_topic(self.rover_id), ns, pose_payload(t, sample)))
        for record in event.alerts:
            out.append(FoxgloveMessage(alerts_topic(self.rover_id), _ns(record.t),
                                       alert_payload(record)))
        return out


class FoxgloveSink:
    """Pipeline observer that logs to an MCAP file and/or a websocket on 127.0.0.1.

    Use as ``pipeline.observers.append(sink)``; :meth:`close` (idempotent) finishes the file
    and stops the server. Raises :class:`FoxgloveError` if the package is missing, the file
    cannot be written or the port is taken.
    """

    def __init__(self, rover_id: str, *, mcap_path: Path | None = None,
                 port: int | None = None, host: str = "127.0.0.1") -> None:
        try:
            import foxglove
        except ImportError:
            raise FoxgloveError("Foxglove output needs the foxglove-sdk package: "
                                "pip install 'rover-hil[foxglove]'") from None
        if host not in ("127.0.0.1", "::1", "localhost"):
            raise FoxgloveError(f"the Foxglove server binds to loopback only, not {host!r}")
        self.adapter = FoxgloveAdapter(rover_id)
        self._closed = False
        self._context = foxglove.Context()
        self._writer: Any = None
        self.server: Any = None
        self._channels: dict[str, Any] = {}
        try:
            for spec in channel_specs(rover_id):
                schema = foxglove.Schema(name=spec.schema_name, encoding="jsonschema",
                                         data=json.dumps(spec.schema).encode("utf-8"))
                self._channels[spec.topic] = foxglove.Channel(
                    spec.topic, message_encoding="json", schema=schema, context=self._context)
            if mcap_path is not None:
                mcap_path.parent.mkdir(parents=True, exist_ok=True)
                self._writer = foxglove.open_mcap(str(mcap_path), allow_overwrite=True,
                                                  context=self._context)
            if port is not None:
                self.server = foxglove.start_server(name=f"rover-hil {rover_id}", host=host,
                                                    port=port, context=self._context)
        except FoxgloveError:
            self.close()
            raise
        except Exception as exc:  # the SDK raises its own errors for ports and files
            self.close()
            raise FoxgloveError(f"cannot start Foxglove output: {exc}") from None

    @property
    def port(self) -> int | None:
        """The websocket port actually bound (useful with port 0), or None."""
        return None if self.server is None else int(self.server.port)

    def __call__(self, event: PipelineEvent) -> None:
        if self._closed:
            return
        for m in self.adapter.messages(event):
            self._channels[m.topic].log(json.dumps(m.payload).encode("utf-8"),
                                        log_time=m.log_time_ns)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self.server is not None:
            self.server.stop()
        if self._writer is not None:
            self._writer.close()
        for ch in self._channels.values():
            ch.close()

    def __enter__(self) -> FoxgloveSink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --------------------------------------------------------------------------- layout

def _series(topic: str, field: str, label: str, color: str | None = None) -> dict[str, Any]:
    s: dict[str, Any] = {"value": f"{topic}.{field}", "enabled": True,
                         "timestampMethod": "receiveTime", "label": label}
    if color is not None:
        s["color"] = color
    return s


def _plot(title: str, paths: list[dict[str, Any]], **extra: Any) -> dict[str, Any]:
    return {"title": title, "paths": paths, "showLegend": True, "legendDisplay": "floating",
            "showXAxisLabels": True, "showYAxisLabels": True, "isSynced": True,
            "xAxisVal": "timestamp", **extra}


def _split(direction: str, items: list[Any]) -> Any:
    """A balanced mosaic tree of ``items`` split in ``direction``."""
    if len(items) == 1:
        return items[0]
    half = len(items) // 2
    return {"direction": direction, "first": _split(direction, items[:half]),
            "second": _split(direction, items[half:]),
            "splitPercentage": round(100 * half / len(items), 1)}


def layout(rover_id: str = "rover1") -> dict[str, Any]:
    """A Foxglove / Lichtblick layout: per wheel telemetry and diagnosis plots, alerts, path.

    Classic layout file format (``configById`` + a mosaic ``layout``), accepted by
    "Import layout" in Foxglove and Lichtblick.
    """
    config: dict[str, Any] = {}
    columns = []
    for w in WHEELS:
        tel = telemetry_topic(rover_id, w)
        dia = diagnosis_topic(rover_id, w)
        ids = [f"Plot!w{w}iv", f"Plot!w{w}speed", f"Plot!w{w}residual", f"Plot!w{w}delta"]
        config[ids[0]] = _plot(f"wheel {w}: current (A), voltage (V)", [
            _series(tel, "current_a", "current A"), _series(tel, "voltage_v", "voltage V")])
        config[ids[1]] = _plot(f"wheel {w}: speed (rad/s)", [
            _series(tel, "speed_rad_s", "speed rad/s")])
        config[ids[2]] = _plot(f"wheel {w}: residual (V) and statistic", [
            _series(dia, "residual_v", "residual V"),
            _series(dia, "residual_low_v", "-3 sigma", "#999999"),
            _series(dia, "residual_high_v", "+3 sigma", "#999999"),
            _series(dia, "statistic", "statistic"),
            _series(dia, "threshold", "threshold", "#d62728")])
        config[ids[3]] = _plot(f"wheel {w}: delta estimate and band", [
            _series(dia, "ratio", "delta"),
            _series(dia, "ratio_low", "delta low", "#999999"),
            _series(dia, "ratio_high", "delta high", "#999999")], minYValue=0, maxYValue=1)
        columns.append(_split("column", ids))
    config["RosOut!alerts"] = {"searchTerms": [], "minLogLevel": 1,
                               "topicToRender": alerts_topic(rover_id)}
    pose = pose_topic(rover_id)
    config["Plot!path"] = _plot("path: y (m) against x (m)", [
        _series(pose, "y_m", "path")], xAxisVal="custom",
        xAxisPath={"value": f"{pose}.x_m", "enabled": True})
    side = {"direction": "column", "first": "Plot!path", "second": "RosOut!alerts",
            "splitPercentage": 50}
    return {
        "configById": config,
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": {"speed": 1},
        "layout": {"direction": "row", "first": _split("row", columns), "second": side,
                   "splitPercentage": 75},
    }


def layout_paths(doc: dict[str, Any]) -> list[str]:
    """Every ``/topic.field`` message path and ``topicToRender`` a layout refers to."""
    found: list[str] = []

    def walk(node: Any) -> None:
        if isinstance(node, dict):
            for key, value in node.items():
                if key in ("value", "topicToRender") and isinstance(value, str):
                    found.append(value)
                else:
                    walk(value)
        elif isinstance(node, list):
            for item in node:
                walk(item)

    walk(doc.get("configById", {}))
    return found


__all__ = ["DEFAULT_PORT", "ChannelSpec", "FoxgloveAdapter", "FoxgloveError", "FoxgloveMessage",
           "FoxgloveSink", "alert_payload", "channel_specs", "diagnosis_payload", "layout",
           "layout_paths", "pose_payload", "telemetry_payload"]
