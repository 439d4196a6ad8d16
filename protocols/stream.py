"""Is each wheel's telemetry one consistent stream? Sequence integrity over time (sans-I/O).

:class:`~protocols.checker.FrameChecker` judges one frame at a time against the last accepted
counter. Valid-CRC frames from a second sender still pass it: a stuck counter, random
counters, a second emulator on the same bus, or forged frames whose counter is advanced past
the real one (the genuine frames are then rejected as "repeated"). A detector fed with such a
mixture sees a short circuit that is not there. :class:`StreamMonitor` therefore judges each
identifier's frames as a *sequence*, with their timestamps, after the checker, and says per
wheel whether its stream is consistent and which samples may go on to diagnosis.

Evidence (an *anomaly*), for a frame that passed the CRC and shape checks, against the last
accepted frame of its identifier (counter ``c0`` at ``t0``), with ``k = (t - t0) / period``
the periods elapsed and ``d = (c - c0) mod 16`` the counter step:

==================  ===============================================================  =======
reason              rule                                                             alarm
==================  ===============================================================  =======
content_conflict    ``d == 0``, ``k < 15`` and bytes 0-5 differ: two frames with the  at once
                    same counter and different content (two sources, or a forger)
repeated            ``d == 0``, ``0.5 <= k < 15``, same content: a stuck counter      3 / 1 s
                    (the same frame within half a period is a network duplicate)
counter_ahead       ``d > k + 1.5`` and ``k < 14``: the counter ran ahead of the      3 / 1 s
                    clock (random counters, interleaved sources). A frame up to 3
                    counts *behind* whose counter the stream skipped within 3 periods
                    is a late (reordered) frame, and a counter behind the clock is a
                    sender that stalled and catches up: neither is an anomaly.
too_many_frames     more frames than the period allows: a token bucket of             3 / 1 s
                    ``burst_s`` worth of frames refilled at ``rate_margin`` (1.25)
                    per period (a wrong period, or a second source)
implausible         a sample the motor cannot produce (see below); counted as         3 / 1 s
                    corruption as well
==================  ===============================================================  =======

Beyond 14-15 periods the 4-bit counter cannot be checked against the clock (it wraps), so
nothing is concluded from it. A wheel is *inconsistent* (the alarm, raised by the caller as
``telemetry_conflict``) from a content conflict, or from ``alarm_anomalies`` anomalies within
``alarm_window_s``, until ``clear_s`` without any anomaly. Any single anomaly also *holds*
the wheel's samples for ``hold_s`` without an alarm.

Samples are released one frame late: a wheel's accepted sample is kept pending and released
(``StreamVerdict.release``) when the next frame of its identifier arrives without an anomaly;
an anomaly discards the pending sample. So the first forged frame of an attack (accepted by the
counter, e.g. a 30 A frame one count ahead) never reaches the detector: the genuine frame that
follows it conflicts with it. The price is one period of latency.

Losses are counted by the clock as well as by the counter: ``lost_by_time`` is the number of
frames the period says should have arrived since the first one minus those accepted (never
negative), so a 6 s hole is 600 lost frames at 100 Hz where the wrapping counter sees at most
15; a sender that stalls and then catches up loses nothing by this count.

The period: ``StreamConfig.period_s`` (and 0.1 s for MotorThermal) until EmulatorStatus frames
arrive (a sender without them, e.g. another simulator at 200 Hz, has each identifier's period
learnt from its first clean frames, see :meth:`StreamMonitor._learn_period`); then
``1 / motor_rate_hz`` (believed once three status frames in a row agree on it) scaled by the
ratio of frame time to simulated time over each second of status frames, so a
log recorded faster than real time is judged by its own clock.

Physically impossible samples (:class:`Plausibility`, bounds from the
:class:`~protocols.motor.NominalMotor`):

* ``|V| > supply_voltage_v * (1 + voltage_margin_rel) + voltage_margin_v``;
* ``|w| > speed_margin * w_max``, with ``w_max`` the largest unloaded steady-state speed of a
  motor with any Model B short up to ``max_ratio`` at the supply voltage (a short lowers Ke,
  so a shorted motor can turn faster than the healthy no-load speed; Table I with its
  tolerances: 51 rad/s at 12 V against the healthy 34 rad/s, so the bound is 77 rad/s);
* ``|I| > current_margin * (|V| + Ke_hi |w|) / R_short_min + rated_current_a``: the current
  the frame's own voltage and back-EMF could drive through the lowest resistance any short
  up to ``max_ratio`` leaves (``R_short_min = R_cold_low (1 - max_ratio)``; the electrical
  time constant is 25 us, so the current is quasi-static). A severe short is therefore never
  called corruption (a Model B 90 % short draws 17 A at 7 V, well inside), but 30 A with no
  voltage and no speed is (Table I: 1.6 A at standstill, 62 A at 7 V and 15 rad/s; a
  current above the signal range cannot be sent, so in practice this catches currents with
  neither voltage nor speed to drive them);
* a winding temperature outside ``ambient_min_c - 30`` .. ``winding_max_c + 150`` degC.

Pure: no I/O, no clock; time is the frames' timestamps.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from enum import Enum
from typing import Final

from protocols.checker import CheckResult, Verdict
from protocols.domain import WHEELS
from protocols.motor import TABLE_I, NominalMotor
from protocols.telemetry import (
    COUNTER_MODULUS,
    MOTOR_CYCLE_S_DEFAULT,
    MOTOR_TELEMETRY_IDS,
    MOTOR_THERMAL_IDS,
    THERMAL_CYCLE_S,
    EmulatorStatus,
    MotorSample,
    ThermalSample,
    frozen_slot_setters,
)


class IntegrityReason(Enum):
    """Why a frame is evidence against its stream (see the module docstring)."""

    CONTENT_CONFLICT = "content_conflict"
    REPEATED = "repeated"
    COUNTER_AHEAD = "counter_ahead"
    TOO_MANY_FRAMES = "too_many_frames"
    IMPLAUSIBLE = "implausible"


_WHEEL_OF: Final[dict[int, int]] = {
    **dict(zip(MOTOR_TELEMETRY_IDS, WHEELS, strict=True)),
    **dict(zip(MOTOR_THERMAL_IDS, WHEELS, strict=True)),
}
_THERMAL: Final = frozenset(MOTOR_THERMAL_IDS)
# Frames judged here: those that passed the CRC and shape checks, i.e. the accepted ones and
# these two rejected verdicts. As module names, tested by identity on the hot path (``Verdict.X``
# is a lookup through the enum's metaclass, and a frozenset of members would call their
# ``__hash__``, Python code, for every frame).
_REPEATED: Final = Verdict.REPEATED
_WRONG_SEQUENCE: Final = Verdict.WRONG_SEQUENCE
#: Simulated time over which the frame-time scale is measured from status frames.
SCALE_BASELINE_MS: Final = 1000
#: Status frames in a row that must agree before a new motor rate is believed.
RATE_VOTES: Final = 3


@dataclass(frozen=True)
class Plausibility:
    """Bounds of physically possible samples, derived from a motor (module docstring)."""

    motor: NominalMotor = TABLE_I
    max_ratio: float = 0.9
    current_margin: float = 1.5
    voltage_margin_rel: float = 0.10
    voltage_margin_v: float = 0.5
    speed_margin: float = 1.5

    def __post_init__(self) -> None:
        if not 0.0 <= self.max_ratio < 1.0:
            raise ValueError(f"max_ratio {self.max_ratio} outside [0, 1)")
        for name in ("current_margin", "speed_margin"):
            if not getattr(self, name) >= 1.0:
                raise ValueError(f"{name} must be >= 1")

    @property
    def short_resistance_min_ohm(self) -> float:
        """Lowest armature resistance any allowed short leaves (cold, low tolerance)."""
        return self.motor.resistance_band_ohm()[0] * (1.0 - self.max_ratio)

    @property
    def voltage_max_v(self) -> float:
        """Largest possible |armature voltage|, V."""
        m = self.motor
        return m.supply_voltage_v * (1.0 + self.voltage_margin_rel) + self.voltage_margin_v

    @property
    def speed_max_rad_s(self) -> float:
        """Largest possible |wheel speed|, rad/s (the fastest shorted motor times the margin)."""
        m = self.motor
        r_lo = m.resistance_band_ohm()[0]
        ke_lo, _ = m.emf_band_v_s_rad()
        kt_lo = m.torque_constant_nm_a * (1.0 - m.tolerance_rel)
        fastest = m.no_load_speed_rad_s
        for step in range(101):
            delta = self.max_ratio * step / 100.0
            flux = (1.0 - delta) ** 2  # Model B: Ke and Kt scale by (1 - delta)^2
            ke, kt, r = ke_lo * flux, kt_lo * flux, r_lo * (1.0 - delta)
            # Unloaded steady state of eqs 2-3: w = Ke V / (Ke Kt + b R).
            speed = ke * m.supply_voltage_v / (ke * kt + m.viscous_friction_nm_s_rad * r)
            fastest = max(fastest, speed)
        return self.speed_margin * fastest

    def current_max_a(self, voltage_v: float, speed_rad_s: float) -> float:
        """Largest possible |current| with this voltage and speed, A."""
        ke_hi = self.motor.emf_band_v_s_rad()[1]
        drive_v = abs(voltage_v) + ke_hi * abs(speed_rad_s)
        return (self.current_margin * drive_v / self.short_resistance_min_ohm
                + self.motor.rated_current_a)

    def temperature_range_c(self) -> tuple[float, float]:
        """Possible winding temperatures, degC."""
        return self.motor.ambient_min_c - 30.0, self.motor.winding_max_c + 150.0


class PlausibilityCheck:
    """:class:`Plausibility` with its derived bounds computed once (the hot path)."""

    def __init__(self, rule: Plausibility) -> None:
        self.rule = rule
        self._v_max = rule.voltage_max_v
        self._w_max = rule.speed_max_rad_s
        self._ke_hi = rule.motor.emf_band_v_s_rad()[1]
        self._i_scale = rule.current_margin / rule.short_resistance_min_ohm
        self._i_floor = rule.motor.rated_current_a
        self._temp_lo, self._temp_hi = rule.temperature_range_c()

    def motor(self, current_a: float, speed_rad_s: float, voltage_v: float) -> str | None:
        """``None`` if possible, else why not (words for an operator)."""
        voltage_abs_v = abs(voltage_v)
        speed_abs_rad_s = abs(speed_rad_s)
        if not voltage_abs_v <= self._v_max:
            return f"voltage {voltage_v:.2f} V beyond {self._v_max:.1f} V"
        if not speed_abs_rad_s <= self._w_max:
            return f"speed {speed_rad_s:.1f} rad/s beyond {self._w_max:.1f} rad/s"
        i_max = self._i_scale * (voltage_abs_v + self._ke_hi * speed_abs_rad_s) + self._i_floor
        if not abs(current_a) <= i_max:
            return (f"current {current_a:.2f} A beyond the {i_max:.1f} A that "
                    f"{voltage_v:.2f} V at {speed_rad_s:.1f} rad/s can drive")
        return None

    def temperature(self, temperature_c: float) -> str | None:
        if not self._temp_lo <= temperature_c <= self._temp_hi:
            return f"winding temperature {temperature_c:.1f} degC impossible"
        return None


#: A frame up to this many counts behind the last one, whose counter the stream skipped within
#: as many periods, is late (a reordered frame the checker drops), not evidence of a second
#: source.
LATE_COUNTS: Final = 3
#: Counter steps that must agree before a foreign sender's period is adopted, and its bounds.
LEARN_STEPS: Final = 32
LEARN_MIN_PERIOD_S: Final = 0.0005
LEARN_MAX_PERIOD_S: Final = 0.2


@dataclass(frozen=True)
class StreamConfig:
    """Settings of :class:`StreamMonitor` (periods in s of frame time; see module docstring)."""

    period_s: float = MOTOR_CYCLE_S_DEFAULT
    ahead_tolerance: float = 1.5
    unverifiable_periods: float = 14.0
    hold_s: float = 0.2
    alarm_anomalies: int = 3
    alarm_window_s: float = 1.0
    clear_s: float = 2.0
    burst_s: float = 1.0
    burst_slack: int = 8
    rate_margin: float = 1.25
    plausibility: Plausibility = field(default_factory=Plausibility)

    def __post_init__(self) -> None:
        for name in ("period_s", "ahead_tolerance", "unverifiable_periods", "alarm_window_s",
                     "clear_s", "burst_s", "rate_margin"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")
        if not (math.isfinite(self.hold_s) and self.hold_s >= 0):
            raise ValueError(f"hold_s must be >= 0, got {self.hold_s!r}")
        if self.alarm_anomalies < 1 or self.burst_slack < 0:
            raise ValueError("alarm_anomalies must be >= 1 and burst_slack >= 0")


@dataclass(frozen=True, slots=True)
class StreamVerdict:
    """What :meth:`StreamMonitor.on_frame` concluded from one frame of a wheel.

    ``wheel`` 1-4; ``consistent`` False while the wheel's alarm is on; ``changed`` the alarm
    switched on or off at this frame; ``held`` the wheel's samples are withheld now (alarm or
    a recent anomaly); ``reason`` the latest evidence (``None``: none at this frame);
    ``detail`` words for an operator; ``implausible`` this frame's sample is physically
    impossible (corruption); ``release`` the sample now released for diagnosis (the previous
    accepted frame of this identifier) and ``release_t_s`` its timestamp, or ``None``.
    """

    wheel: int
    consistent: bool
    changed: bool
    held: bool
    reason: IntegrityReason | None
    detail: str
    implausible: bool
    release: MotorSample | ThermalSample | None
    release_t_s: float | None


_SET_VERDICT: Final = frozen_slot_setters(StreamVerdict)


class _Track:
    """Sequence state of one identifier, with its wheel's alarm state (shared by the wheel's
    two identifiers) and whether it is a MotorThermal identifier."""

    __slots__ = ("wheel", "wheel_state", "thermal", "last_counter", "last_t", "last_frame",
                 "pending", "pending_t", "tokens", "tokens_t", "expected", "received",
                 "first_t", "lost_by_counter", "steps", "learnt_period_s", "missing")

    def __init__(self, wheel: int, wheel_state: _WheelState, thermal: bool) -> None:
        self.wheel = wheel
        self.wheel_state = wheel_state
        self.thermal = thermal
        self.last_counter: int | None = None
        self.last_t = -math.inf
        #: the last accepted frame (its bytes 0-5 are compared with a frame of equal counter)
        self.last_frame = b""
        self.pending: MotorSample | ThermalSample | None = None
        self.pending_t = 0.0
        self.tokens: float | None = None
        self.tokens_t = -math.inf
        self.expected = 0.0
        self.received = 0
        self.first_t: float | None = None
        self.lost_by_counter = 0
        self.steps: list[float] = []  # seconds per counter step, while learning the period
        self.learnt_period_s: float | None = None
        #: counters skipped by accepted frames (lost or still on their way), and when
        self.missing: dict[int, float] = {}


class _WheelState:
    """Alarm state of one wheel (both of its identifiers)."""

    __slots__ = ("anomalies", "last_anomaly_t", "alarmed", "reason", "detail", "counts")

    def __init__(self) -> None:
        self.anomalies: deque[float] = deque()
        self.last_anomaly_t = -math.inf
        self.alarmed = False
        self.reason: IntegrityReason | None = None
        self.detail = ""
        self.counts: dict[IntegrityReason, int] = dict.fromkeys(IntegrityReason, 0)


class StreamMonitor:
    """Judges every wheel's MotorTelemetry and MotorThermal streams; see the module docstring.

    Feed every frame's :class:`~protocols.checker.CheckResult` with its timestamp and data to
    :meth:`on_frame`, and EmulatorStatus samples to :meth:`on_status`.
    """

    def __init__(self, config: StreamConfig | None = None) -> None:
        self.config = config if config is not None else StreamConfig()
        self._plausible = PlausibilityCheck(self.config.plausibility)
        self._wheels: dict[int, _WheelState] = {w: _WheelState() for w in WHEELS}
        self._tracks: dict[int, _Track] = {
            i: _Track(w, self._wheels[w], i in _THERMAL) for i, w in _WHEEL_OF.items()}
        self._motor_period_s = self.config.period_s
        self._time_scale = 1.0  # frame seconds per simulated second
        self._rate_hz: int | None = None
        self._rate_candidate: int | None = None
        self._rate_votes = 0
        self._status: tuple[float, int] | None = None

    # ------------------------------------------------------------------ period

    def period_s(self, arbitration_id: int) -> float:
        """The period the identifier is judged against now (frame seconds)."""
        if arbitration_id in _THERMAL:
            return THERMAL_CYCLE_S * self._time_scale
        if self._rate_hz is None:
            track = self._tracks.get(arbitration_id)
            if track is not None and track.learnt_period_s is not None:
                return track.learnt_period_s
        return self._motor_period_s

    def _learn_period(self, track: _Track, t_s: float, frame: bytes) -> None:
        """Without EmulatorStatus frames (a foreign sender), learn an identifier's period from
        its first clean frames: the median time per counter step, adopted once
        ``LEARN_STEPS`` steps agree (interquartile range under half the median), then fixed,
        so a later second source or forger cannot move it. A sender at 200 Hz or 1 kHz is
        then judged by its own rate, not the 100 Hz default."""
        if track.learnt_period_s is not None or track.last_counter is None:
            return
        d = ((frame[6] & 0x0F) - track.last_counter) % COUNTER_MODULUS
        dt = t_s - track.last_t
        if not (1 <= d <= 3 and dt > 0.0):
            return
        track.steps.append(dt / d)
        if len(track.steps) < LEARN_STEPS:
            return
        steps = sorted(track.steps)
        n = len(steps)
        median, q1, q3 = steps[n // 2], steps[n // 4], steps[(3 * n) // 4]
        if q3 - q1 < 0.5 * median and LEARN_MIN_PERIOD_S <= median <= LEARN_MAX_PERIOD_S:
            track.learnt_period_s = median
        track.steps = track.steps[n // 2:]

    def on_status(self, t_s: float, status: EmulatorStatus) -> None:
        """An accepted EmulatorStatus at frame time ``t_s``: motor rate and time scale.

        The time scale (frame seconds per simulated second) is measured over at least
        ``SCALE_BASELINE_MS`` of simulated time, so one late status frame or a sender's
        catch-up burst does not move the period.
        """
        anchor = self._status
        if anchor is None or status.sim_time_ms < anchor[1] or t_s < anchor[0]:
            self._status = (t_s, status.sim_time_ms)  # first frame, or the emulator restarted
        elif status.sim_time_ms - anchor[1] >= SCALE_BASELINE_MS:
            scale = (t_s - anchor[0]) / ((status.sim_time_ms - anchor[1]) / 1000.0)
            if 1e-3 <= scale <= 1e3:
                self._time_scale = scale
            self._status = (t_s, status.sim_time_ms)
        # A new motor rate counts after RATE_VOTES status frames in a row agree on it, so one
        # forged status frame cannot blind the counter checks.
        rate = status.motor_rate_hz
        if rate == self._rate_candidate:
            self._rate_votes += 1
        else:
            self._rate_candidate, self._rate_votes = rate, 1
        if 10 <= rate <= 1000 and (self._rate_votes >= RATE_VOTES or rate == self._rate_hz):
            self._rate_hz = rate
        if self._rate_hz is not None:
            self._motor_period_s = self._time_scale / self._rate_hz

    # ------------------------------------------------------------------ frames

    def on_frame(self, t_s: float, result: CheckResult,
                 data: bytes | bytearray | memoryview | None) -> StreamVerdict | None:
        """Judge one checked frame at frame time ``t_s``; ``None`` if not a wheel's frame."""
        track = self._tracks.get(result.arbitration_id)  # type: ignore[arg-type]
        if track is None:
            return None
        accepted = result.accepted
        verdict = result.verdict
        if (not (accepted or verdict is _REPEATED or verdict is _WRONG_SEQUENCE)
                or data is None or not math.isfinite(t_s)):
            # Not judged: a frame that failed the CRC or shape checks (or has no time).
            return self._verdict(track.wheel, track.wheel_state, t_s, None, "", False, None,
                                 None)
        frame = data if type(data) is bytes else bytes(data)
        counter = frame[6] & 0x0F
        # period_s(), without the identifier look-up (every frame).
        if track.thermal:
            period = THERMAL_CYCLE_S * self._time_scale
        elif self._rate_hz is None and track.learnt_period_s is not None:
            period = track.learnt_period_s
        else:
            period = self._motor_period_s
        reason, detail = self._sequence(track, t_s, frame, counter, period)
        bucket = self._bucket(track, t_s, period)
        if reason is None and bucket is not None:
            reason, detail = IntegrityReason.TOO_MANY_FRAMES, bucket
        implausible = False
        sample = result.sample if accepted else None
        if isinstance(sample, MotorSample):
            why = self._plausible.motor(sample.current_a, sample.speed_rad_s, sample.voltage_v)
        elif isinstance(sample, ThermalSample):
            why = self._plausible.temperature(sample.temperature_c)
        else:
            sample, why = None, None
        if why is not None:
            implausible = True
            if reason is None:
                reason, detail = IntegrityReason.IMPLAUSIBLE, why
        if accepted:
            if reason is None and not track.thermal and track.learnt_period_s is None:
                self._learn_period(track, t_s, frame)
            self._accept(track, t_s, counter, frame, period, result.lost)
        return self._conclude(track, t_s, reason, detail, implausible, sample)

    def _sequence(self, track: _Track, t_s: float, frame: bytes, counter: int,
                  period: float) -> tuple[IntegrityReason | None, str]:
        """The counter against the clock and the last accepted frame (module docstring)."""
        last_counter = track.last_counter
        if last_counter is None:
            return None, ""
        k = (t_s - track.last_t) / period
        d = (counter - last_counter) % COUNTER_MODULUS
        cfg = self.config
        if d == 0:
            if k >= cfg.unverifiable_periods + 1.0:
                return None, ""
            same = frame[:6] == track.last_frame[:6]
            if same and k < 0.5:
                return None, ""  # the same frame again within half a period: a duplicate
            if not same:
                return (IntegrityReason.CONTENT_CONFLICT,
                        f"two frames with counter {counter} and different content "
                        f"{(t_s - track.last_t) * 1000:.1f} ms apart")
            return IntegrityReason.REPEATED, f"counter {counter} repeated"
        if COUNTER_MODULUS - d <= LATE_COUNTS:
            missed_t = track.missing.get(counter)
            if missed_t is not None and t_s - missed_t < LATE_COUNTS * period:
                # A counter the stream skipped a moment ago, arriving now: a late (reordered)
                # frame. A second source's frames a few counts behind reuse counters the
                # stream has already had, and stay evidence.
                del track.missing[counter]
                return None, ""
        if k < cfg.unverifiable_periods and d > k + cfg.ahead_tolerance:
            return (IntegrityReason.COUNTER_AHEAD,
                    f"counter {last_counter} -> {counter} in {k:.1f} periods")
        return None, ""

    def _bucket(self, track: _Track, t_s: float, period: float) -> str | None:
        """Token bucket of the frame rate; a message when a frame finds it empty."""
        cfg = self.config
        cap = cfg.burst_s / period + cfg.burst_slack
        tokens = track.tokens
        if tokens is None:
            tokens = cap
        elif t_s > track.tokens_t:
            refill = (t_s - track.tokens_t) / period * cfg.rate_margin
            tokens += refill
            if not tokens < cap:  # min(cap, tokens), without the call
                tokens = cap
        if t_s > track.tokens_t:
            track.tokens_t = t_s
        tokens -= 1.0
        if tokens < 0.0:
            track.tokens = 0.0
            return f"more frames than one per {period * 1000:.1f} ms"
        track.tokens = tokens
        return None

    @staticmethod
    def _accept(track: _Track, t_s: float, counter: int, frame: bytes, period: float,
                lost: int) -> None:
        last_t = track.last_t
        if track.first_t is None:
            track.first_t = t_s
            track.expected = 1.0
        elif t_s > last_t:
            track.expected += (t_s - last_t) / period
        track.received += 1
        track.lost_by_counter += lost
        last_counter = track.last_counter
        missing = track.missing
        if last_counter is not None:
            step = (counter - last_counter) % COUNTER_MODULUS
            if 1 < step <= LATE_COUNTS + 1:
                for k in range(1, step):
                    missing[(last_counter + k) % COUNTER_MODULUS] = t_s
            if len(missing) > COUNTER_MODULUS:
                missing.clear()
        if missing:
            missing.pop(counter, None)
        track.last_counter = counter
        if not last_t > t_s:  # max(t_s, last_t), without the call
            track.last_t = t_s
        track.last_frame = frame

    def _conclude(self, track: _Track, t_s: float, reason: IntegrityReason | None,
                  detail: str, implausible: bool,
                  sample: MotorSample | ThermalSample | None) -> StreamVerdict:
        cfg = self.config
        ws = track.wheel_state
        if reason is not None:
            ws.counts[reason] += 1
            ws.last_anomaly_t = t_s
            ws.anomalies.append(t_s)
            ws.reason, ws.detail = reason, detail
            track.pending = None  # the frame before this one is not to be trusted either
        anomalies = ws.anomalies
        while anomalies and anomalies[0] <= t_s - cfg.alarm_window_s:
            anomalies.popleft()
        changed = False
        if not ws.alarmed and reason is not None and (
                reason is IntegrityReason.CONTENT_CONFLICT
                or len(anomalies) >= cfg.alarm_anomalies):
            ws.alarmed = changed = True
        elif ws.alarmed and t_s - ws.last_anomaly_t >= cfg.clear_s:
            ws.alarmed = False
            changed = True
        held = ws.alarmed or t_s - ws.last_anomaly_t < cfg.hold_s
        release: MotorSample | ThermalSample | None = None
        release_t: float | None = None
        if sample is not None:
            if held or implausible:
                track.pending = None
            else:
                if track.pending is not None:
                    release, release_t = track.pending, track.pending_t
                track.pending, track.pending_t = sample, t_s
        elif held:
            track.pending = None
        # StreamVerdict(track.wheel, not ws.alarmed, changed, held, reason, detail or
        # ws.detail, implausible, release, release_t), built by its slot setters in half the
        # time (see frozen_slot_setters): one per frame.
        (set_wheel, set_consistent, set_changed, set_held, set_reason, set_detail,
         set_implausible, set_release, set_release_t) = _SET_VERDICT
        verdict = object.__new__(StreamVerdict)
        set_wheel(verdict, track.wheel)
        set_consistent(verdict, not ws.alarmed)
        set_changed(verdict, changed)
        set_held(verdict, held)
        set_reason(verdict, reason)
        set_detail(verdict, detail or ws.detail)
        set_implausible(verdict, implausible)
        set_release(verdict, release)
        set_release_t(verdict, release_t)
        return verdict

    def _verdict(self, wheel: int, ws: _WheelState, t_s: float,
                 reason: IntegrityReason | None, detail: str, implausible: bool,
                 release: MotorSample | ThermalSample | None, release_t: float | None,
                 *, changed: bool = False, held: bool | None = None) -> StreamVerdict:
        if held is None:
            held = ws.alarmed or t_s - ws.last_anomaly_t < self.config.hold_s
        return StreamVerdict(wheel, not ws.alarmed, changed, held, reason,
                             detail or ws.detail, implausible, release, release_t)

    # ------------------------------------------------------------------ state

    def consistent(self, wheel: int) -> bool:
        """False while the wheel's integrity alarm is on."""
        return not self._wheels[wheel].alarmed

    def reason(self, wheel: int) -> IntegrityReason | None:
        """The latest evidence seen on the wheel, or ``None``."""
        return self._wheels[wheel].reason

    def anomaly_counts(self, wheel: int) -> dict[IntegrityReason, int]:
        """How often each kind of evidence was seen on the wheel."""
        return dict(self._wheels[wheel].counts)

    def lost_by_time(self, arbitration_id: int) -> int:
        """Frames of the identifier missing by the clock (see the module docstring)."""
        track = self._tracks[arbitration_id]
        return max(0, round(track.expected) - track.received)

    def lost_by_counter(self, arbitration_id: int) -> int:
        """Frames of the identifier missing by the counter (sum of OK_SOME_LOST gaps)."""
        return self._tracks[arbitration_id].lost_by_counter

    def lost(self, arbitration_id: int) -> int:
        """The larger of the two loss counts."""
        return max(self.lost_by_time(arbitration_id), self.lost_by_counter(arbitration_id))
