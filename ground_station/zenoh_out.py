"""The monitor's zenoh output: alerts, per-wheel health, a state queryable and a liveliness token.

Keys (:mod:`protocols.keys`):

``rover/<id>/alert``
    one :func:`protocols.alerts.to_json` record per alert transition (reliable, congestion
    control BLOCK: an alert is never dropped locally);
``rover/<id>/wheel/<n>/health``
    JSON object of the wheel's current estimates (congestion control DROP: a newer estimate
    follows). Expected fields: ``residual``, ``statistic``, ``state``, ``model``, ``ratio``,
    ``current_a``, ``speed_rad_s``, ``voltage_v`` (plus any others); ``wheel`` is added.
    Non-finite numbers become ``null``, enums their value, numpy scalars plain numbers;
``rover/<id>/state``
    queryable answering a late joiner's ``get`` with ``state_provider()`` as JSON;
``rover/<id>/alive/monitor``
    liveliness token, gone when the publisher closes or the process dies.

Threading: the state queryable uses a bounded channel, not a callback, so ``state_provider``
is called only from the thread that calls :meth:`ZenohPublisher.poll`: the monitor's main
loop calls ``poll()`` once per tick and the provider needs no lock. A ``get`` waits until the
next poll (so up to one tick) for its answer.
"""

from __future__ import annotations

import enum
import json
import logging
import math
from collections.abc import Callable, Mapping
from types import TracebackType
from typing import TYPE_CHECKING, Any

from protocols.alerts import AlertRecord, AlertState, to_json
from protocols.keys import DEFAULT_ROVER_ID, WHEELS, RoverKeys, check_wheel
from protocols.zenoh_config import (
    MONITOR_PORT,
    drain_queries,
    loopback_config,
    open_session,
    undeclare_all,
)

if TYPE_CHECKING:  # pragma: no cover - typing only
    import zenoh

    from ground_station.fdi import RoverSnapshot, WheelSnapshot

log = logging.getLogger(__name__)

#: state queries held between two polls before the oldest is dropped
QUEUE_CAPACITY = 64
#: state queries answered by one poll at most
MAX_QUERIES_PER_POLL = 16
#: the fields a health payload is expected to carry
HEALTH_FIELDS = ("residual", "statistic", "state", "model", "ratio", "current_a",
                 "speed_rad_s", "voltage_v")

StateProvider = Callable[[], Mapping[str, Any]]


class ZenohOutError(RuntimeError):
    """The publisher used after close, or given something it cannot publish."""


def _plain(value: Any) -> Any:
    """``value`` as plain JSON data: enums by value, numpy scalars as numbers, NaN as None."""
    kind = type(value)  # (the common exact types first: a fleet's health is thousands a second)
    if kind is float:
        return value if math.isfinite(value) else None
    if kind is str or kind is int or value is None:
        return value
    if kind is dict:
        return {k if type(k) is str else str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, enum.Enum):
        return _plain(value.value)
    if isinstance(value, bool) or value is None or isinstance(value, (str, int)):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    item = getattr(value, "item", None)  # numpy scalars and 0-d arrays
    if callable(item):
        return _plain(item())
    tolist = getattr(value, "tolist", None)  # numpy arrays
    if callable(tolist):
        return _plain(tolist())
    raise ZenohOutError(f"cannot publish a value of type {type(value).__name__}")


def health_to_json(wheel: int, payload: Mapping[str, Any]) -> str:
    """The JSON of one wheel's health message (``wheel`` added to ``payload``)."""
    check_wheel(wheel)
    if not isinstance(payload, Mapping):
        raise ZenohOutError("health payload must be a mapping")
    body = _plain(payload)
    body["wheel"] = wheel
    return _COMPACT.encode(body)


#: json.dumps(separators=(",", ":"), allow_nan=False), made once
_COMPACT = json.JSONEncoder(separators=(",", ":"), allow_nan=False)


class ZenohPublisher:
    """The monitor's zenoh side for rover ``rover_id``.

    ``config``: a ``zenoh.Config`` (default: loopback peer listening on
    ``tcp/127.0.0.1:7451`` for subscribers); ignored when ``session`` is given (that session
    is used and left open on :meth:`close`). ``state_provider``: returns the JSON-able dict
    that answers ``rover/<id>/state``; without one, state queries get an error reply. A
    context manager; closing twice is harmless.
    """

    def __init__(
        self,
        rover_id: str = DEFAULT_ROVER_ID,
        config: zenoh.Config | None = None,
        *,
        state_provider: StateProvider | None = None,
        session: zenoh.Session | None = None,
    ) -> None:
        import zenoh

        self.keys = RoverKeys(rover_id)
        self._state_provider = state_provider
        self._owns_session = session is None
        if session is None:
            if config is None:
                config = loopback_config(listen_port=MONITOR_PORT)
            session = open_session(config, "the monitor's zenoh session")
        self._session: zenoh.Session = session
        self._closed = False
        self._health: dict[int, Any] = {}
        #: alerts and health messages published, state queries answered
        self.alerts_published = 0
        self.health_published = 0
        self.state_queries_answered = 0
        try:
            self._alert_pub: Any = session.declare_publisher(
                self.keys.alert,
                encoding=zenoh.Encoding.APPLICATION_JSON,
                congestion_control=zenoh.CongestionControl.BLOCK,
                priority=zenoh.Priority.INTERACTIVE_HIGH,
                reliability=zenoh.Reliability.RELIABLE,
            )
            # Declared once, up front: publishing never declares on the monitor's hot path.
            for wheel in WHEELS:
                self._health[wheel] = session.declare_publisher(
                    self.keys.wheel_health(wheel),
                    encoding=zenoh.Encoding.APPLICATION_JSON,
                    congestion_control=zenoh.CongestionControl.DROP,
                )
            self._queryable: Any = session.declare_queryable(
                self.keys.state, zenoh.handlers.RingChannel(QUEUE_CAPACITY)
            )
            self._token: Any = session.liveliness().declare_token(self.keys.alive_monitor)
        except Exception:
            self.close()
            raise

    @property
    def session(self) -> zenoh.Session:
        return self._session

    @property
    def closed(self) -> bool:
        return self._closed

    def _check_open(self) -> None:
        if self._closed:
            raise ZenohOutError("the zenoh publisher is closed")

    def publish_alert(self, record: AlertRecord) -> None:
        """Publish ``record`` on ``rover/<id>/alert`` (its rover must be this publisher's)."""
        self._check_open()
        if not isinstance(record, AlertRecord):
            raise ZenohOutError("publish_alert needs an AlertRecord")
        if record.rover != self.keys.rover_id:
            raise ZenohOutError(f"alert of rover {record.rover!r} given to the publisher of "
                                f"rover {self.keys.rover_id!r}")
        self._alert_pub.put(to_json(record))
        self.alerts_published += 1

    def publish_health(self, wheel: int, payload: Mapping[str, Any]) -> None:
        """Publish wheel ``wheel``'s estimates on ``rover/<id>/wheel/<n>/health``."""
        self._check_open()
        text = health_to_json(wheel, payload)
        self._health[wheel].put(text)
        self.health_published += 1

    def poll(self) -> int:
        """Answer the state queries waiting now, from the calling thread; never blocks.

        Returns the number answered.
        """
        self._check_open()
        return drain_queries(self._queryable, self._answer, MAX_QUERIES_PER_POLL)

    def _answer(self, query: Any) -> None:
        try:
            if self._state_provider is None:
                query.reply_err("this monitor publishes no state")
                return
            text = json.dumps(_plain(self._state_provider()), separators=(",", ":"),
                              allow_nan=False)
        except Exception as exc:  # a failing provider must not stop the monitor
            log.exception("state provider failed")
            try:
                query.reply_err(f"the monitor could not build its state: {exc}")
            except Exception:
                log.debug("could not send an error reply", exc_info=True)
            return
        import zenoh

        self.state_queries_answered += 1
        try:
            query.reply(self.keys.state, text, encoding=zenoh.Encoding.APPLICATION_JSON)
        except Exception:  # the client may be gone
            log.warning("could not answer a state query", exc_info=True)

    def close(self) -> None:
        """Undeclare everything; close the session if this publisher opened it."""
        if self._closed:
            return
        self._closed = True
        entities = [getattr(self, name, None) for name in ("_token", "_queryable", "_alert_pub")]
        entities.extend(self._health.values())
        undeclare_all(entities)
        self._health.clear()
        if self._owns_session:
            self._session.close()

    def __enter__(self) -> ZenohPublisher:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


# -- the payload schemas published above ------------------------------------------------

def snapshot_to_dict(snap: RoverSnapshot) -> dict[str, Any]:
    """JSON-able view of a snapshot (the zenoh state queryable's answer)."""
    return {"rover": snap.rover, "t": snap.t_s,
            "wheels": {str(w.wheel): wheel_health(w) for w in snap.wheels},
            "corrupt_state": None if snap.corrupt_state is None else snap.corrupt_state.value}


def wheel_health(w: WheelSnapshot) -> dict[str, Any]:
    """One wheel's estimates as published on ``rover/<id>/wheel/<n>/health``."""
    state = w.short_state or w.lost_state or w.corrupt_state
    return {
        "t": w.t_s, "current_a": w.current_a, "speed_rad_s": w.speed_rad_s,
        "voltage_v": w.voltage_v, "residual_v": w.residual_v, "statistic": w.statistic,
        "status": None if w.status is None else w.status.value,
        "state": state_word(w) if state is not None or w.status is not None else None,
        "model": None if w.model is None else w.model.value, "ratio": w.ratio,
        "noise_v": w.noise_v, "frames": w.frames,
        "ratio_sigma": w.ratio_sigma, "pattern": w.pattern, "duty": w.duty,
        "resistance_ohm": w.resistance_ohm, "resistance_sigma_ohm": w.resistance_sigma_ohm,
        "emf_constant_v_s_rad": w.emf_constant_v_s_rad, "emf_sigma_v_s_rad": w.emf_sigma_v_s_rad,
        "temperature_c": w.temperature_c,
        "short_state": None if w.short_state is None else w.short_state.value,
        "lost_state": None if w.lost_state is None else w.lost_state.value,
    }


def state_word(w: WheelSnapshot) -> str:
    if w.lost_state in (AlertState.SUSPECTED, AlertState.CONFIRMED):
        return f"lost ({w.lost_state.value})"
    if w.short_state in (AlertState.SUSPECTED, AlertState.CONFIRMED):
        return f"short ({w.short_state.value})"
    return w.status.value if w.status is not None else "-"
