"""Alert lifecycle of one (wheel, kind) channel: suspected -> confirmed -> cleared, as a table.

A detector says, sample by sample, whether its condition is *active* (a short's statistic over
its threshold, a wheel silent, a corrupt-frame rate too high). The lifecycle turns that into
few, stable alert transitions:

* hysteresis: ``suspected`` at the first active sample, ``confirmed`` once it has stayed active
  for ``confirm_hold_s`` (and the caller says the verdict is ready, e.g. the model is known, or
  ``confirm_max_s`` has passed), ``cleared`` once it has stayed inactive for ``clear_hold_s``
  (``drop_hold_s`` for a suspicion that never got confirmed);
* de-duplicated: every transition changes the phase, so no identical record repeats;
* rate-limited: a new episode (``suspected``) needs a token from a small bucket (``burst``
  tokens, one back every ``refill_s``) and ``rearm_s`` since the last ``cleared``; a flapping
  input therefore gives at most a few episodes, never a stream of records.

:data:`TRANSITIONS` is the whole behaviour: ``(phase, event) -> (next phase, emitted state)``.
Each record's ``t`` is the telemetry timestamp passed with the update at which the transition
happened.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum

from ground_station.errors import ConfigError
from protocols.alerts import UPDATE_RATIO_STEP, AlertKind, AlertRecord, AlertState

#: Timestamps are float seconds: a hold of 0.2 s from t = 1.0 ends at t = 1.2, not 1.21.
_EPS_S = 1e-9


class Phase(Enum):
    """Where a channel is; ``IDLE`` means no open alert."""

    IDLE = "idle"
    SUSPECTED = "suspected"
    CONFIRMED = "confirmed"


class Event(Enum):
    """What the inputs amount to at one update (derived from the activity and the timers)."""

    RAISE = "raise"  # active while idle, a token available
    CONFIRM = "confirm"  # active for the confirm hold, verdict ready
    RELAX = "relax"  # a suspicion inactive for the drop hold
    CLEAR = "clear"  # a confirmed alert inactive for the clear hold
    UPDATE = "update"  # a confirmed alert whose model or ratio moved (see update_ratio_step)


# The members as module names for the hot path: ``Phase.IDLE`` is a lookup through the enum's
# metaclass each time (about as long as the whole of an idle update).
_IDLE = Phase.IDLE
_SUSPECTED = Phase.SUSPECTED
_CONFIRMED = Phase.CONFIRMED
_STATE_SUSPECTED = AlertState.SUSPECTED
_STATE_CONFIRMED = AlertState.CONFIRMED
_NEVER = -math.inf

#: The lifecycle: (phase, event) -> (next phase, AlertState emitted).
TRANSITIONS: dict[tuple[Phase, Event], tuple[Phase, AlertState]] = {
    (Phase.IDLE, Event.RAISE): (Phase.SUSPECTED, AlertState.SUSPECTED),
    (Phase.SUSPECTED, Event.CONFIRM): (Phase.CONFIRMED, AlertState.CONFIRMED),
    (Phase.SUSPECTED, Event.RELAX): (Phase.IDLE, AlertState.CLEARED),
    (Phase.CONFIRMED, Event.CLEAR): (Phase.IDLE, AlertState.CLEARED),
    (Phase.CONFIRMED, Event.UPDATE): (Phase.CONFIRMED, AlertState.UPDATED),
}


@dataclass(frozen=True)
class LifecycleConfig:
    """Hold times (telemetry seconds) and the rate limit of one channel."""

    confirm_hold_s: float = 0.2
    #: The longest a suspicion waits for a decisive model before it is confirmed with the
    #: best one so far: the torque balance's last look is 0.8 s after the change point, and
    #: an operator wants the model within 1 s.
    confirm_max_s: float = 0.9
    drop_hold_s: float = 0.5
    clear_hold_s: float = 2.0
    rearm_s: float = 2.0
    burst: int = 3
    refill_s: float = 60.0
    #: A confirmed alert is re-reported when its ratio moves by this much or its model changes,
    #: at most once per ``update_min_s`` (0 step: never).
    update_ratio_step: float = UPDATE_RATIO_STEP
    update_min_s: float = 1.0

    def __post_init__(self) -> None:
        for name in ("confirm_hold_s", "confirm_max_s", "drop_hold_s", "clear_hold_s",
                     "rearm_s"):
            value = getattr(self, name)
            if not math.isfinite(value) or value < 0:
                raise ConfigError(f"{name} must be a finite number >= 0, got {value!r}")
        if self.confirm_max_s < self.confirm_hold_s:
            raise ConfigError("confirm_max_s must be >= confirm_hold_s")
        if self.burst < 1 or not (math.isfinite(self.refill_s) and self.refill_s > 0):
            raise ConfigError("burst must be >= 1 and refill_s > 0")


class AlertSequence:
    """The ground station's transition counter (``seq`` of every record), from 0."""

    def __init__(self, start: int = 0) -> None:
        self._next = start

    def take(self) -> int:
        """The next sequence number."""
        value = self._next
        self._next += 1
        return value


class AlertLifecycle:
    """One channel's lifecycle. Feed :meth:`update` at every sample (or tick) of its input."""

    def __init__(
        self,
        rover: str,
        wheel: int | None,
        kind: AlertKind,
        config: LifecycleConfig | None = None,
        sequence: AlertSequence | None = None,
    ) -> None:
        self.rover = rover
        self.wheel = wheel
        self.kind = kind
        self.config = config or LifecycleConfig()
        self.sequence = sequence or AlertSequence()
        self.phase = Phase.IDLE
        self._active: bool | None = None
        self._since = -math.inf  # start of the current run of equal activity
        #: The channel's clock: the latest ``t_s`` it was updated with (it never runs backwards).
        self.clock_s = -math.inf
        self._tokens = float(self.config.burst)
        self._last_cleared = -math.inf
        self._last_record: AlertRecord | None = None
        #: True while an inactive update can change nothing but :attr:`clock_s`: idle, the
        #: input already inactive, the token bucket full (set by :meth:`update` only, which
        #: then returns at once). A caller may skip work whose only use is an inactive update.
        self.quiet = False

    @property
    def state(self) -> AlertState | None:
        """The open alert's state, or None when idle."""
        phase = self.phase
        if phase is _IDLE:
            return None
        if phase is _SUSPECTED:
            return _STATE_SUSPECTED
        if phase is _CONFIRMED:
            return _STATE_CONFIRMED
        return None

    @property
    def last_record(self) -> AlertRecord | None:
        return self._last_record

    def _moved(self, t_s: float, model: str | None, ratio: float | None,
               pattern: str | None = None) -> bool:
        c, last = self.config, self._last_record
        if last is None or c.update_ratio_step <= 0 or t_s - last.t + _EPS_S < c.update_min_s:
            return False
        if (model is not None and model != last.model) or (
                pattern is not None and pattern != last.pattern):
            return True
        return (ratio is not None and (last.ratio is None
                                       or abs(ratio - last.ratio) >= c.update_ratio_step))

    def _event(self, t_s: float, active: bool, ready: bool, model: str | None = None,
               ratio: float | None = None, pattern: str | None = None,
               wait: bool = False) -> Event | None:
        c = self.config
        held = t_s - self._since + _EPS_S
        if self.phase is _IDLE:
            rearmed = t_s - self._last_cleared + _EPS_S >= c.rearm_s
            if active and self._tokens + 1e-9 >= 1.0 and rearmed:
                return Event.RAISE
            return None
        if self.phase is _SUSPECTED:
            if active and held >= c.confirm_hold_s and (
                    ready or (held >= c.confirm_max_s and not wait)):
                return Event.CONFIRM
            if not active and held >= c.drop_hold_s:
                return Event.RELAX
            return None
        if not active and held >= c.clear_hold_s:
            return Event.CLEAR
        if active and self._moved(t_s, model, ratio, pattern):
            return Event.UPDATE
        return None

    def update(
        self,
        t_s: float,
        active: bool,
        ready: bool = True,
        model: str | None = None,
        ratio: float | None = None,
        detail: str | Callable[[], str] = "",
        pattern: str | None = None,
        duty: float | None = None,
        wait: bool = False,
    ) -> AlertRecord | None:
        """Advance to telemetry time ``t_s`` with the input's activity; return a record or None.

        ``ready`` gates confirmation (until ``confirm_max_s``, which does not apply while
        ``wait``: the caller's evidence conflicts and more is coming); ``model`` and ``ratio``
        go into the record (short circuits); ``detail`` may be a callable, called only when a
        record is made. A ``t_s`` earlier than the last one (a late frame) counts
        as the last one: the lifecycle's clock never runs backwards.
        """
        t_last = self.clock_s
        if self.quiet and not active:
            # Nothing open, nothing starting (most calls): only the clock moves.
            if not t_s < t_last:  # (as below: a NaN time is taken as given)
                self.clock_s = t_s
            return None
        if t_s < t_last:
            t_s = t_last
        c = self.config
        if t_last > _NEVER and self._tokens != c.burst:
            # The bucket refills: min(burst, tokens + dt / refill_s), without the calls. A full
            # bucket (most calls) is skipped: it stays full, the clock never runs backwards.
            burst = float(c.burst)
            tokens = self._tokens + (t_s - t_last) / c.refill_s
            self._tokens = tokens if tokens < burst else burst
        self.clock_s = t_s
        if not active and self._active is False and self.phase is _IDLE:
            # Idle and inactive: nothing can happen but the clock and the tokens.
            self.quiet = self._tokens == c.burst
            return None
        if active is not self._active:
            self._active = active
            self._since = t_s
        if ratio is not None and not (math.isfinite(ratio) and 0.0 <= ratio < 1.0):
            ratio = None
        event = self._event(t_s, active, ready, model, ratio, pattern, wait)
        if event is None:
            self.quiet = (self._active is False and self.phase is _IDLE
                          and self._tokens == c.burst)
            return None
        phase, state = TRANSITIONS[(self.phase, event)]
        self.phase = phase
        if event is Event.RAISE:
            self._tokens -= 1.0
            self._since = t_s  # the confirm hold counts from the suspicion
        if state is AlertState.CLEARED:
            self._last_cleared = t_s
        record = AlertRecord(
            rover=self.rover,
            wheel=self.wheel,
            kind=self.kind,
            state=state,
            model=model,
            ratio=ratio,
            t=t_s,
            detail=detail if isinstance(detail, str) else detail(),
            seq=self.sequence.take(),
            pattern=pattern if state is not AlertState.CLEARED else None,
            duty=duty if state is not AlertState.CLEARED else None,
        )
        self._last_record = record
        self.quiet = self._active is False and phase is _IDLE and self._tokens == c.burst
        return record
