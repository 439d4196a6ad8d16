"""Fault detection and isolation for one rover: four wheel detectors, their alert lifecycles,
and the watch on the telemetry itself.

:class:`RoverFdi` is sans-I/O: the adapter that reads CAN frames calls

* :meth:`RoverFdi.on_sample` for every accepted wheel frame (telemetry timestamp, wheel 1-4,
  current, speed, voltage): the wheel's :class:`~ground_station.detector.WheelDetector` runs and
  its short-circuit lifecycle advances (isolation is per wheel: each wheel has its own baseline
  and test, so the alarm names the wheel). The model (A or B) is the detector's electrical
  log-odds plus, 0.8 s after the change point, the rover's torque balance: the sum over the
  four wheels of the apparent load ``Kt0 I - b0 w - J0 dw/dt`` does not jump for Model A and
  jumps by ``Kt0 (2 delta - delta^2) I`` for Model B, whatever the wheels' coupling. The
  confirmed record waits for it (until the lifecycle's ``confirm_max_s``);
* :meth:`RoverFdi.on_tick` with the current telemetry time, often (e.g. every frame of any wheel
  or at 10 Hz): a wheel seen before but silent for more than ``lost_after_s`` raises
  ``telemetry_lost`` (suspected, then confirmed), cleared by its next frame. A silent wheel
  never raises ``short_circuit``: its detector is not fed while silent and its sequential tests
  restart on resumption, and frames older than ``max_late_s`` behind the wheel's newest one are
  dropped rather than fed as stale data;
* :meth:`RoverFdi.on_corrupt` for frames the checker rejected (``wheel`` None when the frame
  cannot be attributed): a sustained rate and fraction of such frames raises
  ``telemetry_corrupt``;
* :meth:`RoverFdi.on_integrity` with every wheel frame's stream verdict
  (:class:`protocols.stream.StreamMonitor`): while a wheel's stream is inconsistent
  (``ok`` False) it raises ``telemetry_conflict``; the caller feeds none of that wheel's
  samples meanwhile, the wheel counts as heard (not lost), and its tests restart when the
  stream is consistent again, so no short-circuit verdict comes from a mixed stream;
* :meth:`RoverFdi.on_temperature` with each MotorThermal reading (kept per wheel).

Each returns the :class:`~protocols.alerts.AlertRecord` transitions it caused, with ``t`` the
telemetry time of the frame (or tick) at which they happened. :meth:`RoverFdi.snapshot` gives a
frozen view of every wheel for displays, a zenoh queryable or MAVLink ESC messages. Time is only
ever the telemetry's; slightly reordered frames are used (the short test is algebraic per
sample) but never move a wheel's clock backwards.
"""

from __future__ import annotations

import math
from bisect import bisect_left, bisect_right
from collections import deque
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from itertools import islice
from operator import le as _le
from typing import TYPE_CHECKING

import numpy as np

from ground_station.detector import (
    DetectorConfig,
    WheelDetector,
    WheelStatus,
    WheelVerdict,
)
from ground_station.errors import ConfigError, WheelError
from ground_station.estimator import (
    Assessment,
    DriftConfig,
    EstimatorConfig,
    FallFit,
    MotorEstimator,
    ParameterEstimate,
    ResistanceDrift,
    assess,
    with_model_ratio,
    without_verdict,
)
from ground_station.intermittent import IntermittencyTracker
from ground_station.lifecycle import AlertLifecycle, AlertSequence, LifecycleConfig, Phase
from protocols.alerts import AlertKind, AlertRecord, AlertState
from protocols.motor import TABLE_I

if TYPE_CHECKING:
    from ground_station.detector_bank import DetectorBank
from protocols.domain import ShortModel

WHEELS = (1, 2, 3, 4)

# Module names for the hot path: ``WheelStatus.FAULT`` and the like are lookups through the
# enum's metaclass each time, and ``math.exp`` one attribute more.
_FAULT = WheelStatus.FAULT
_MODEL_A = ShortModel.A
_MODEL_B = ShortModel.B
_IDLE = Phase.IDLE
_SUSPECTED = Phase.SUSPECTED
_CONFIRMED = Phase.CONFIRMED
#: Blocks the fall's fit needs (since a change restarted it) before it sizes a short.
_FALL_MIN_BLOCKS = 5
_NEVER = -math.inf
_exp = math.exp
_isfinite = math.isfinite


def _lost_lifecycle() -> LifecycleConfig:
    # Suspected after lost_after_s of silence, confirmed 0.7 s later, cleared by the next frame.
    return LifecycleConfig(
        confirm_hold_s=0.7, confirm_max_s=0.7, drop_hold_s=0.0, clear_hold_s=0.0, rearm_s=0.0,
        burst=5, refill_s=30.0,
    )


def _conflict_lifecycle() -> LifecycleConfig:
    # The stream verdict has its own hysteresis; confirmed if it lasts 0.5 s.
    return LifecycleConfig(
        confirm_hold_s=0.5, confirm_max_s=0.5, drop_hold_s=0.0, clear_hold_s=0.0, rearm_s=2.0,
        burst=3, refill_s=60.0,
    )


def _corrupt_lifecycle() -> LifecycleConfig:
    return LifecycleConfig(
        confirm_hold_s=1.0, confirm_max_s=1.0, drop_hold_s=1.0, clear_hold_s=3.0, rearm_s=2.0,
        burst=3, refill_s=60.0,
    )


#: The torque balance's jump is also measured at earlier moments, this far apart (s), over the
#: ``torque_before_s`` before its own windows begin; the spread they show counts where at least
#: :data:`_PSEUDO_MIN` of them fit in the wheels' recent samples (see
#: :meth:`RoverFdi._torque_balance`).
_PSEUDO_STEP_S = 0.1
_PSEUDO_MIN = 5
#: The wheels keep at least this many recent samples for the torque balance, and as many more
#: as its last look needs (:func:`_recent_horizon_s`).
_RECENT_MIN = 512
#: A look of the torque balance may come this long after its time (s): it is taken with the
#: next sample the wheel's judgement sees, which may come later.
_LOOK_SLACK_S = 1.0


@dataclass(frozen=True)
class FdiConfig:
    """Settings of :class:`RoverFdi` (telemetry seconds)."""

    detector: DetectorConfig = field(default_factory=DetectorConfig)
    #: The parameter estimator; the nominal motor every wheel is judged against is
    #: ``detector.motor``.
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    #: Each wheel's resistance against the rover's other wheels (a short growing too slowly
    #: for the change test, without a temperature reading).
    drift: DriftConfig = field(default_factory=DriftConfig)
    #: Consecutive estimator blocks outside the nominal band before that counts as a short.
    nominal_hold_blocks: int = 5
    #: Blocks the estimator must have learnt since it last forgot (a change, a re-learn)
    #: before its estimate is judged at all.
    settle_blocks: int = 10
    #: How far R must have fallen against the wheel's start before the change test fired for
    #: the short to be sized by the re-learnt estimate alone (see :meth:`RoverFdi.on_sample`).
    ramp_fall_ratio: float = 0.05
    #: That fall counts only as read at a block at most this old (s): the drift judge reads
    #: it only at operating points with current (``DriftConfig.point_sigma_max``).
    fall_max_age_s: float = 5.0
    #: An intermittent short stays open this long after its last shorted sample.
    intermittent_hold_s: float = 5.0
    short_lifecycle: LifecycleConfig = field(default_factory=LifecycleConfig)
    lost_lifecycle: LifecycleConfig = field(default_factory=_lost_lifecycle)
    corrupt_lifecycle: LifecycleConfig = field(default_factory=_corrupt_lifecycle)
    #: A wheel with no frame for longer than this (after having been seen) is lost (PX4: 300 ms).
    lost_after_s: float = 0.3
    #: Frames this much older than the wheel's newest frame are stale and dropped.
    max_late_s: float = 0.2
    #: Corrupt frames: time constant of the rate estimate, and the rate and fraction that count
    #: as sustained corruption.
    corrupt_window_s: float = 1.0
    corrupt_rate_hz: float = 2.0
    corrupt_fraction: float = 0.05
    #: Rover torque balance for the model choice (see :meth:`RoverFdi._torque_balance`): used
    #: ``torque_after_s`` after the change point, comparing ``torque_before_s`` before it with
    #: the time from ``torque_skip_s`` after it; ``torque_sigma_nm`` is the spread of the
    #: rover's total apparent-load change without a fault on steady driving (terrain; a drive
    #: that moved its load more just before the change gets that spread instead), N m, for the
    #: Table I motor
    #: (rated torque 0.35 N m/A x 1.6 A); a rover with another motor is a rover of another size,
    #: and the spread is scaled by its motor's rated torque (a 24 V, 0.9 N m/A, 5 A rover saw
    #: load changes of 0.1-0.7 N m across turns, 60 sigma of the Table I figure).
    use_torque_balance: bool = True
    torque_after_s: float = 0.25
    torque_final_s: float = 0.8
    #: A last look this long after the change point: a short that ramps up over seconds has
    #: moved the balance little at the first two (0 disables it).
    torque_late_s: float = 2.0
    #: The largest |ln P(A)/P(B)| the electrical fits alone may contribute (see
    #: :meth:`RoverFdi._model_choice`).
    electrical_odds_cap: float = 20.0
    torque_before_s: float = 1.0
    torque_skip_s: float = 0.05
    torque_sigma_nm: float = 0.008
    #: Where the capped electrical evidence and the capped torque balance contradict each other
    #: at full strength, the suspicion is not confirmed by ``confirm_max_s`` on a tie: it waits
    #: up to this long after the change point for the parameter estimate's verdict.
    conflict_wait_s: float = 3.0

    def __post_init__(self) -> None:
        for name in ("lost_after_s", "max_late_s", "corrupt_window_s", "corrupt_rate_hz",
                     "torque_after_s", "torque_before_s", "torque_sigma_nm"):
            value = getattr(self, name)
            if not math.isfinite(value) or value <= 0:
                raise ConfigError(f"{name} must be a positive finite number, got {value!r}")
        if not 0.0 <= self.corrupt_fraction <= 1.0:
            raise ConfigError("corrupt_fraction must be in [0, 1]")
        if not 0.0 <= self.torque_skip_s < self.torque_after_s <= self.torque_final_s:
            raise ConfigError("need 0 <= torque_skip_s < torque_after_s <= torque_final_s")


@dataclass(frozen=True)
class WheelSnapshot:
    """One wheel's latest state. Values are None before its first frame.

    ``short_state`` / ``lost_state`` / ``corrupt_state``: the open alert of that kind, or None.
    ``ratio_sigma``: 1-sigma of ``ratio`` when it comes from the parameter estimate;
    ``resistance_ohm`` / ``emf_constant_v_s_rad`` and their sigmas: the continuous estimate
    (R at the reference temperature when ``temperature_c`` is known); ``pattern`` /
    ``duty``: ``steady`` or ``intermittent`` and the shorted fraction of the time.
    """

    wheel: int
    t_s: float | None
    current_a: float | None
    speed_rad_s: float | None
    voltage_v: float | None
    status: WheelStatus | None
    residual_v: float | None
    statistic: float | None
    model: ShortModel | None
    ratio: float | None
    noise_v: float | None
    short_state: AlertState | None
    lost_state: AlertState | None
    corrupt_state: AlertState | None
    frames: int
    stale_frames: int
    ratio_sigma: float | None = None
    resistance_ohm: float | None = None
    resistance_sigma_ohm: float | None = None
    emf_constant_v_s_rad: float | None = None
    emf_sigma_v_s_rad: float | None = None
    temperature_c: float | None = None
    pattern: str | None = None
    duty: float | None = None


@dataclass(frozen=True, slots=True)
class WheelDiagnosis:
    """The detector's verdict joined with what the FDI concluded for the wheel, for plots and
    live channels (Foxglove, ``report``): the change test (``residual_v``, ``statistic``,
    ``ratio_a`` / ``ratio_b``, ``change_t_s``), the reported ``model``, ``ratio`` and its
    ``ratio_sigma``, and the continuous estimate of R and Ke with their 1-sigma."""

    t_s: float
    status: WheelStatus
    residual_v: float
    residual_sigma_v: float
    statistic: float
    noise_v: float
    model: ShortModel | None
    ratio: float | None
    ratio_sigma: float | None
    resistance_ohm: float
    resistance_sigma_ohm: float | None
    emf_constant_v_s_rad: float
    emf_sigma_v_s_rad: float | None
    ratio_a: float | None
    ratio_b: float | None
    model_log_odds: float
    change_t_s: float | None
    pattern: str | None
    duty: float | None


@dataclass(frozen=True)
class RoverSnapshot:
    """Every wheel of one rover, as of telemetry time ``t_s`` (None before any input)."""

    rover: str
    t_s: float | None
    wheels: tuple[WheelSnapshot, ...]
    corrupt_state: AlertState | None  # frames that could not be attributed to a wheel

    def wheel(self, wheel: int) -> WheelSnapshot:
        for w in self.wheels:
            if w.wheel == wheel:
                return w
        raise WheelError(f"no wheel {wheel!r}")


class _Rate:
    """Exponentially decaying counts of good and corrupt frames (telemetry time)."""

    def __init__(self, tau_s: float) -> None:
        self.tau_s = tau_s
        self.good = 0.0
        self.bad = 0.0
        self.t_s = -math.inf

    def advance(self, t_s: float) -> None:
        # (Inlined, the same arithmetic, in RoverFdi.on_sample and RoverFdi._corrupt_update.)
        if self.t_s == -math.inf:
            self.t_s = t_s
        elif t_s > self.t_s:
            decay = math.exp(-(t_s - self.t_s) / self.tau_s)
            self.good *= decay
            self.bad *= decay
            self.t_s = t_s


#: the rings' first capacity (each grows as needed: RecentStore.reserve)
RECENT_CAPACITY = 1024


class RecentStore:
    """The wheels' recent samples ``(t, I, w)``, each wheel's a ring in one array row, oldest
    first: the batch kernel (:mod:`ground_station.fdi_batch`) appends and drops in the same
    arrays as :class:`RecentSamples` does."""

    def __init__(self, rows: int, capacity: int = 1024) -> None:
        self.buf = np.zeros((rows, capacity, 3))
        #: per row: the oldest entry's index, and how many there are
        self.hc = np.zeros((rows, 2), dtype=np.int64)

    def reserve(self, extra: int) -> None:
        """Room for ``extra`` more entries in every row (the rings unrolled into a larger
        array)."""
        cap = self.buf.shape[1]
        need = int(self.hc[:, 1].max()) + extra
        if need <= cap:
            return
        new_cap = cap
        while new_cap < need:
            new_cap *= 2
        buf = np.zeros((self.buf.shape[0], new_cap, 3))
        for r in range(self.buf.shape[0]):
            head, count = (int(x) for x in self.hc[r])
            idx = (head + np.arange(count)) % cap
            buf[r, :count] = self.buf[r, idx]
            self.hc[r, 0] = 0
        self.buf = buf

    def rows(self, r: int) -> list[tuple[float, float, float]]:
        return list(zip(*self.columns(r)))

    def columns(self, r: int) -> tuple[list[float], list[float], list[float]]:
        """Row ``r``'s times, currents and speeds, oldest first."""
        head, count = (int(x) for x in self.hc[r])
        cap = self.buf.shape[1]
        if head + count <= cap:
            part = self.buf[r, head:head + count]
        else:
            part = np.concatenate((self.buf[r, head:], self.buf[r, :head + count - cap]))
        t, i, w = part.T.tolist()
        return t, i, w


class RecentSamples:
    """One wheel's row of a :class:`RecentStore`, used as a deque of ``(t, I, w)``: append,
    popleft, len, indexing and iteration (oldest first)."""

    __slots__ = ("store", "row")

    def __init__(self, store: RecentStore, row: int) -> None:
        self.store = store
        self.row = row

    def __len__(self) -> int:
        return int(self.store.hc[self.row, 1])

    def append(self, item: tuple[float, float, float]) -> None:
        store, r = self.store, self.row
        hc = store.hc
        count = int(hc[r, 1])
        if count >= store.buf.shape[1]:
            store.reserve(1)
        cap = store.buf.shape[1]
        store.buf[r, (int(hc[r, 0]) + count) % cap] = item
        hc[r, 1] = count + 1

    def push(self, t_s: float, current_a: float, speed_rad_s: float, horizon_s: float,
             keep: int) -> None:
        """``append((t_s, current_a, speed_rad_s))``, then ``popleft()`` while more than
        ``keep`` are held and the oldest is older than ``horizon_s``: one read and one write of
        the ring's head and count."""
        store, r = self.store, self.row
        hc = store.hc
        head, count = hc[r].tolist()
        if count >= store.buf.shape[1]:
            store.reserve(1)
            head, count = hc[r].tolist()
        buf = store.buf
        cap = buf.shape[1]
        buf[r, (head + count) % cap] = (t_s, current_a, speed_rad_s)
        count += 1
        while count > keep and buf[r, head, 0] < horizon_s:
            head = (head + 1) % cap
            count -= 1
        hc[r, 0] = head
        hc[r, 1] = count

    def extend(self, items: Iterable[tuple[float, float, float]]) -> None:
        for item in items:
            self.append(item)

    def popleft(self) -> tuple[float, float, float]:
        store, r = self.store, self.row
        hc = store.hc
        head, count = int(hc[r, 0]), int(hc[r, 1])
        if not count:
            raise IndexError("pop from an empty RecentSamples")
        a, b, c = store.buf[r, head].tolist()
        hc[r, 0] = (head + 1) % store.buf.shape[1]
        hc[r, 1] = count - 1
        return (a, b, c)

    def __getitem__(self, k: int) -> tuple[float, float, float]:
        store, r = self.store, self.row
        head, count = int(store.hc[r, 0]), int(store.hc[r, 1])
        if k < 0:
            k += count
        if not 0 <= k < count:
            raise IndexError("RecentSamples index out of range")
        a, b, c = store.buf[r, (head + k) % store.buf.shape[1]].tolist()
        return (a, b, c)

    def __iter__(self) -> Iterator[tuple[float, float, float]]:
        return iter(self.store.rows(self.row))


class _TimeRows:
    """A wheel's recent samples ``(t, I, w)`` read once, and the ones within a time window:
    what ``[s for s in rows if lo <= s[0] < hi]`` (``<= hi`` when closed) gives, in the same
    order. Where the times never decrease (always, but for a log whose clock stepped back),
    by bisection: the torque balance asks for a dozen windows at each look, and reading the
    samples every time cost 10-20 ms per look."""

    __slots__ = ("rows", "times", "ordered")

    def __init__(self, recent: Iterable[tuple[float, float, float]]) -> None:
        if isinstance(recent, RecentSamples):
            times, currents, speeds = recent.store.columns(recent.row)
            self.rows = list(zip(times, currents, speeds))
        else:
            self.rows = list(recent)
            times = [s[0] for s in self.rows]
        self.times = times
        # (False with a NaN anywhere: every pair holding one compares False, and a lone
        # sample is checked on its own)
        self.ordered = (all(map(_le, times, islice(times, 1, None)))
                        and all(t == t for t in times[:1]))

    def within(self, lo: float, hi: float, closed: bool) -> list[tuple[float, float, float]]:
        if not self.ordered or lo != lo or hi != hi:  # (a NaN bound: no sample is within)
            if closed:
                return [s for s in self.rows if lo <= s[0] <= hi]
            return [s for s in self.rows if lo <= s[0] < hi]
        i = bisect_left(self.times, lo)
        j = bisect_right(self.times, hi) if closed else bisect_left(self.times, hi)
        return self.rows[i:j]


def _recent_horizon_s(config: FdiConfig) -> float:
    """How far back the torque balance reads a wheel's samples at its last look ``span``
    after the change point: its own window from ``torque_before_s`` before the change, and the
    earlier moments of its spread, down to ``span + torque_before_s`` before the change, each
    with its own ``torque_before_s`` before it. (A fixed 512 samples covered only the first
    look at 200 Hz and none of the last one's earlier moments at 100 Hz: the last look then
    fell back to the steady-driving spread, and a rover starting a climb 2 s after a growing
    Model A short's change point read as Model B at 258 nats.)"""
    span = max(config.torque_after_s, config.torque_final_s, config.torque_late_s)
    span += _LOOK_SLACK_S
    return 2.0 * span + 2.0 * config.torque_before_s + 2.0 * _PSEUDO_STEP_S


class _Wheel:
    def __init__(self, rover: str, wheel: int, config: FdiConfig, seq: AlertSequence,
                 bank: DetectorBank, recent: RecentSamples) -> None:
        self.wheel = wheel
        self.detector = WheelDetector(bank=bank)
        self.short = AlertLifecycle(rover, wheel, AlertKind.SHORT_CIRCUIT,
                                    config.short_lifecycle, seq)
        self.lost = AlertLifecycle(rover, wheel, AlertKind.TELEMETRY_LOST,
                                   config.lost_lifecycle, seq)
        self.corrupt = AlertLifecycle(rover, wheel, AlertKind.TELEMETRY_CORRUPT,
                                      config.corrupt_lifecycle, seq)
        self.rate = _Rate(config.corrupt_window_s)
        self.t_last: float | None = None
        self.values: tuple[float, float, float] | None = None
        self.silent = False
        self.frames = 0
        self.stale = 0
        #: (t, I, w) of the recent samples: at least _RECENT_MIN, and all within the rover's
        #: ``_recent_horizon_s`` (the torque balance's windows and the earlier moments it
        #: measures the spread at).
        self.recent = recent
        self.torque_change: float | None = None  # change point the torque balance refers to
        self.torque_llr: float | None = None  # ln p(balance | B) / p(balance | A), or None
        self.torque_tried = False
        self.torque_looks = 0
        #: The capped electrical evidence and torque balance contradict each other at full
        #: strength (as of the latest model choice).
        self.conflict = False
        self.model: ShortModel | None = None
        self.ratio: float | None = None
        self.estimator = MotorEstimator(config.detector.motor, config.estimator)
        self.assessment: Assessment | None = None
        self.drift = ResistanceDrift(config.detector.motor, config.drift)
        self.fall = FallFit()
        #: When the change test last made the estimator forget its certainty, or None.
        self.widen_t_s: float | None = None
        #: ``fall.fitted()`` as of the latest block (None before the reference), and whether
        #: the latest change came inside a fall under way (a ramp).
        self.fall_fit: tuple[float, float, float] | None = None
        self.in_ramp = False
        #: (block time, the drift judge's fall in Model A's units) of the latest blocks whose
        #: operating point told it.
        self.fall_history: deque[tuple[float, float]] = deque(maxlen=64)
        self.drift_before_change = 0.0
        self.nominal_run = 0
        self.last_nominal: Assessment | None = None
        self.changed = False
        self.tracker = IntermittencyTracker()
        # How often a decisive sample of the open episode named Model A, and Model B.
        self.votes_a = 0
        self.votes_b = 0
        self.pattern: str | None = None
        self.duty: float | None = None
        self.ratio_sigma: float | None = None
        self.temperature_c: float | None = None
        self.held = False  # samples withheld: the stream is inconsistent


class RoverFdi:
    """The per-rover pipeline; see the module docstring.

    ``sequence`` numbers the records; share one between the rovers of a ground station.
    """

    def __init__(
        self,
        rover_id: str,
        config: FdiConfig | None = None,
        sequence: AlertSequence | None = None,
    ) -> None:
        if not isinstance(rover_id, str) or not rover_id:
            raise ConfigError("rover_id must be a non-empty string")
        self.rover_id = rover_id
        self.config = config or FdiConfig()
        self.sequence = sequence or AlertSequence()
        # Imported here, not at the top: numba (the kernel's compiler) costs ~0.3 s to import
        # and loads threads and sockets of its own; `--help` and the pure imports stay light.
        from ground_station.detector_bank import DetectorBank

        #: The four wheels' detectors: channels 0-3 of one bank (one set of arrays).
        self.bank = DetectorBank(self.config.detector, 0)
        #: The wheels' recent samples, in one array (rows in the order of WHEELS).
        self.recent = RecentStore(len(WHEELS), RECENT_CAPACITY)
        self._wheels = {w: _Wheel(rover_id, w, self.config, self.sequence, self.bank,
                                  RecentSamples(self.recent, k))
                        for k, w in enumerate(WHEELS)}
        self._rover_rate = _Rate(self.config.corrupt_window_s)
        self._rover_corrupt = AlertLifecycle(
            rover_id, None, AlertKind.TELEMETRY_CORRUPT, self.config.corrupt_lifecycle,
            self.sequence,
        )
        self._t: float | None = None
        self._conflict = {w: AlertLifecycle(rover_id, w, AlertKind.TELEMETRY_CONFLICT,
                                            _conflict_lifecycle(), self.sequence)
                          for w in WHEELS}
        # Settings the per-sample paths read, taken once from the (frozen) config.
        cfg = self.config
        self._max_late_s = cfg.max_late_s
        self._lost_after_s = cfg.lost_after_s
        self._nominal_hold_blocks = cfg.nominal_hold_blocks
        self._intermittent_hold_s = cfg.intermittent_hold_s
        self._corrupt_rate_hz = cfg.corrupt_rate_hz
        self._corrupt_fraction = cfg.corrupt_fraction
        self._max_ratio = cfg.detector.max_ratio
        self._model_margin = cfg.detector.model_margin
        self._odds_cap = cfg.electrical_odds_cap
        self._gate_fraction = cfg.detector.gate_fraction
        self._recent_horizon_s = _recent_horizon_s(cfg)
        # The torque balance's looks, in seconds after the change point (see _model_choice).
        looks: tuple[float, ...] = (cfg.torque_after_s, cfg.torque_final_s)
        if cfg.torque_late_s > cfg.torque_final_s:
            looks += (cfg.torque_late_s,)
        self._torque_looks_s = looks
        # A peer's resistance estimate counts only with a 1-sigma below this (ohm).
        motor = cfg.detector.motor
        self._peer_sigma_max_ohm = motor.tolerance_rel * motor.resistance_ohm

    def _wheel(self, wheel: int) -> _Wheel:
        try:
            return self._wheels[wheel]
        except (KeyError, TypeError):
            raise _wheel_error(wheel) from None

    def _clock(self, t_s: float) -> None:
        if self._t is None or t_s > self._t:
            self._t = t_s

    def on_sample(
        self, t_s: float, wheel: int, current_a: float, speed_rad_s: float, voltage_v: float
    ) -> list[AlertRecord]:
        """One accepted telemetry frame of ``wheel``; returns the alert transitions it caused."""
        try:
            ws = self._wheels[wheel]  # (self._wheel, inlined)
        except (KeyError, TypeError):
            raise _wheel_error(wheel) from None
        if not _isfinite(t_s):
            return []
        out: list[AlertRecord] = []
        t_last = ws.t_last
        if t_last is not None and t_s < t_last - self._max_late_s:
            ws.stale += 1
            return out
        if self._t is None or t_s > self._t:  # (self._clock, inlined)
            self._t = t_s
        ws.frames += 1
        # ws.rate.advance(t_s), inlined (the same arithmetic), and one good frame more.
        rate = ws.rate
        rate_t_s = rate.t_s
        if rate_t_s == _NEVER:
            rate.t_s = t_s
        elif t_s > rate_t_s:
            decay = _exp(-(t_s - rate_t_s) / rate.tau_s)
            rate.good *= decay
            rate.bad *= decay
            rate.t_s = t_s
        rate.good += 1.0
        if ws.silent:
            # Resumed after a loss: the tests restart, no stale state carries over.
            ws.silent = False
            ws.detector.note_gap()
        rec = ws.lost.update(t_s, False)
        if rec is not None:
            out.append(rec)
        verdict = ws.detector.update(t_s, current_a, speed_rad_s, voltage_v)
        return self._after_detector(ws, t_s, current_a, speed_rad_s, voltage_v, verdict, t_last,
                                    out)

    def _after_detector(self, ws: _Wheel, t_s: float, current_a: float, speed_rad_s: float,
                        voltage_v: float, verdict: WheelVerdict, t_last: float | None,
                        out: list[AlertRecord]) -> list[AlertRecord]:
        """The rest of :meth:`on_sample` once the detector has seen the sample (``t_last``: the
        wheel's newest time before it); the batch kernel goes on from here where it cannot."""
        # (append, then drop the oldest while more than _RECENT_MIN are older than the horizon)
        ws.recent.push(t_s, current_a, speed_rad_s, t_s - self._recent_horizon_s, _RECENT_MIN)
        if t_last is None or t_s > t_last:
            ws.t_last = t_s
        ws.values = (current_a, speed_rad_s, voltage_v)
        # Against the nominal motor: the parameter estimate, judged at every block. An abrupt
        # change seen by the sequential test makes the estimator forget its certainty, so it
        # re-learns the changed motor instead of smearing the step over the wrong parameter.
        change = verdict.status is _FAULT
        if change and not ws.changed:
            # How far R had already fallen against the other wheels: the change test's
            # baseline may have followed that much of a short that grew into it.
            # (Only as read at a recent point that told it: on a long coast it is not known.)
            history = ws.fall_history
            fresh = bool(history) and t_s - history[-1][0] <= self.config.fall_max_age_s
            ws.drift_before_change = max(ws.drift.last_ratio, 0.0) if fresh else 0.0
            # The fall's fit assumes delta smooth in time: a step it would read as the wrong
            # model (an abrupt Model B 10 % short as A at +4 nats), so it starts again here;
            # but a change inside a fall already under way is a ramp, which it does model
            # and the change fit (a step) does not: then it names the model in the change
            # fit's place (_model_choice).
            # (As of the change point, not now: the test fires a while after an abrupt short
            # began, and the blocks in between have seen that short's own fall.)
            change_t = verdict.change_t_s
            before = [b for b in history if change_t is not None and b[0] < change_t]
            ws.in_ramp = (change_t is not None and bool(before)
                          and before[-1][1] >= self.config.ramp_fall_ratio
                          and change_t - before[-1][0] <= self.config.fall_max_age_s)
            if not ws.in_ramp:
                ws.fall.reset()
            a = ws.assessment
            if a is None or a.model is None or a.relative:
                # (An estimate that already places the motor outside its nominal band has
                # seen the change: a short that began while the change test was still
                # learning its baseline. Forgetting it would only delay the verdict.)
                ws.estimator.widen()
                ws.widen_t_s = t_s
                ws.nominal_run = 0
        ws.changed = change
        return self._from_estimator(ws, t_s, current_a, speed_rad_s, voltage_v, verdict, change,
                                    out)

    def _from_estimator(self, ws: _Wheel, t_s: float, current_a: float, speed_rad_s: float,
                        voltage_v: float, verdict: WheelVerdict, change: bool,
                        out: list[AlertRecord]) -> list[AlertRecord]:
        """The rest of :meth:`on_sample` from the estimator on (``change``: the change test
        fires now); the batch kernel hands a quiet sample that ends a block over here."""
        # The estimator weighs blocks by the differences' noise: the test's own level may
        # carry a short that was there while the baseline was learnt.
        if ws.estimator.update(t_s, current_a, speed_rad_s, voltage_v, verdict.noise_fast_v):
            ws.assessment = self._assess(ws, t_s)
            ws.nominal_run = ws.nominal_run + 1 if ws.assessment.model is not None else 0
        nominal = ws.assessment if ws.nominal_run >= self._nominal_hold_blocks else None
        short = ws.short
        if nominal is None and not change and verdict.model is None and short.quiet:
            # A healthy wheel with no short open (most samples): exactly what the judgement
            # below concludes then, without its steps. No model from the detector (so
            # _model_choice has nothing to weigh and leaves the torque balance alone), none
            # from the estimate, no episode for _pattern, and an inactive update of the
            # quiet short-circuit lifecycle.
            ws.last_nominal = None
            ws.model = None
            ws.ratio = verdict.ratio
            ws.ratio_sigma = None
            ws.pattern = ws.duty = None
            tracker = ws.tracker
            if tracker.samples and t_s - tracker.last_on_t_s > self._intermittent_hold_s:
                tracker.reset()  # (as _pattern does between episodes)
                ws.votes_a = ws.votes_b = 0
            short.update(t_s, False)
            return out
        rec = self._judge_short(ws, verdict, t_s, current_a, speed_rad_s, change, nominal)
        if rec is not None:
            out.append(rec)
        return out

    def _judge_short(
        self, ws: _Wheel, verdict: WheelVerdict, t_s: float, current_a: float,
        speed_rad_s: float, change: bool, nominal: Assessment | None,
    ) -> AlertRecord | None:
        """The rest of :meth:`on_sample` for a wheel with something to judge: the model and
        ratio from the change test, the estimate and the episode's pattern, and the
        short-circuit lifecycle's update."""
        short = ws.short
        if nominal is not None:
            ws.last_nominal = nominal
        elif short.phase is _IDLE:
            ws.last_nominal = None
        model, ratio, log_odds, ready = self._model_choice(ws, verdict, t_s)
        if change and model is _MODEL_A and ratio is not None and not (
                ws.in_ramp and ws.fall_fit is not None):
            # The change fit's delta is relative to the baseline at the change point (the
            # fall's, inside a ramp, to the wheel's healthy start).
            ratio = 1.0 - (1.0 - ws.drift_before_change) * (1.0 - ratio)
        building = ws.assessment
        if (nominal is None and change and ready and building is not None
                and building.model is not None and not building.relative
                and model is not building.model):
            # The estimate has just left the nominal band on the other model's side: wait for
            # its verdict (nominal_hold_blocks) rather than confirm the change fit's model.
            ready = False
        named_by = nominal or ws.last_nominal
        standing = self._standing(ws) if ws.tracker.last_off_t_s is not None else None
        if named_by is not None and standing is not None and named_by.model is not standing[0]:
            # The short has switched off in this episode: the estimate averages shorted and
            # healthy blocks, so its model is neither's (a Model B 25 % short making contact
            # half the time was re-reported as A 0.13). It may not overturn the confirmed
            # model; the episode's pattern sizes the short.
            named_by = None
        if (named_by is not None and change and ready and model is not None
                and model is not named_by.model
                and (named_by.relative or (ws.widen_t_s is not None
                                           and verdict.change_t_s is not None
                                           and ws.widen_t_s >= verdict.change_t_s))):
            # The change test has decided the model (with the torque balance) and the
            # comparison with the wheel's start says otherwise: that comparison rests on an
            # estimate that was re-learning through the change, the test on the change itself.
            # So does the band's verdict of an estimate that forgot its certainty at this
            # change and re-learnt at one operating point (a 12 V rover's growing Model B
            # short re-read as A 0.24-0.38 for 5 s, against the change test's -22 nats).
            named_by = None
        if named_by is not None:
            # The estimate outside the band (or, while the alert is open and the estimate has
            # lost its certainty, e.g. at a standstill, its last such verdict) names the model
            # and the present delta; it follows a growing short. Until then the change fit's
            # delta (relative to the motor just before the change) stands.
            if (change and model is named_by.model and ratio is not None
                    and named_by.ratio is not None
                    and (ws.drift_before_change < self.config.ramp_fall_ratio
                         or ws.estimator.blocks_since_widen < 2 * self.config.settle_blocks)):
                # Both see the same short. Each errs low in its own way: the change fit is
                # relative to a baseline that may have absorbed part of a growing short, the
                # estimate lags an abrupt one while it re-learns. The larger is the better;
                # but where R had already fallen by ramp_fall_ratio or more before the change
                # (a ramp), once the estimate has re-learnt (twice the settling blocks) it alone
                # sizes the short: the change fit, composed with that earlier fall, counts it
                # twice where the baseline had not followed all of it (a Model A ramp to 30 %
                # over 20 s was reported at 0.41).
                ratio = max(ratio, named_by.ratio)
            else:
                ratio = named_by.ratio
            model, ready = named_by.model, named_by.decided
        # Electrical evidence and torque balance contradicting each other at full strength
        # are no tie to break by a rule: the suspicion waits for the parameter estimate (a
        # late-started monitor's Model B 20 % short was confirmed as A 0.48 on such a tie,
        # while the estimate was 1 s from naming B 0.19).
        # A verdict of the estimate that is being held (nominal_hold_blocks) is waited for
        # too, also by a change fit that has just become decisive: it either stands a few
        # blocks later or breaks, which ends the wait (the same late-started B 20 % run was
        # then confirmed by the change fit at 0.099, against its baseline, 0.1 s before the
        # estimate's B 0.19 stood).
        change_t = verdict.change_t_s
        held_next = (ws.nominal_run > 0 and building is not None
                     and building.model is not None)
        wait = (change and ws.conflict and named_by is None and change_t is not None
                and (t_s - change_t < self.config.conflict_wait_s or held_next))
        if wait and held_next:
            ready = False
        model, ratio, ready, pattern, duty = self._pattern(
            ws, verdict, t_s, current_a, speed_rad_s, change, model, ratio, ready)
        ws.model, ws.ratio = model, ratio
        ws.ratio_sigma = (named_by.ratio_sigma if named_by is not None and pattern != "intermittent"
                          else None)
        ws.pattern, ws.duty = pattern, duty
        # An intermittent short stays open through its off times (while it keeps making
        # contact), instead of clearing and re-raising with every cycle.
        held_open = (pattern == "intermittent" and short.phase is not _IDLE
                     and t_s - ws.tracker.last_on_t_s <= self._intermittent_hold_s)
        active = change or nominal is not None or held_open
        if not active and short.quiet:
            return short.update(t_s, False)  # returns at once: no detail to make
        # A suspicion names the model and ratio only once the choice is decisive: the first
        # guess right after onset is often the wrong model (both explain a mean shift).
        # Once confirmed, an undecided choice that keeps the confirmed model still moves delta
        # (at one operating point a growing short's model stays undecided for seconds, and
        # its record froze meanwhile: confirmed A 0.084, the next record 3 s later, at 0.15).
        last = short.last_record
        named = (ready or short.phase is _SUSPECTED
                 or (model is not None and last is not None and last.model == model._value_))
        return short.update(
            t_s,
            active,
            ready=ready,
            model=None if model is None or not named else model._value_,
            ratio=ratio if named else None,
            detail=lambda: _short_detail(verdict, log_odds, ws.torque_llr, nominal,
                                         ws.estimator, pattern, duty),
            pattern=pattern if named else None,
            duty=duty if named else None,
            wait=wait,
        )

    def _pattern(
        self, ws: _Wheel, verdict: WheelVerdict, t_s: float, current_a: float,
        speed_rad_s: float, change: bool, model: ShortModel | None, ratio: float | None,
        ready: bool,
    ) -> tuple[ShortModel | None, float | None, bool, str | None, float | None]:
        """Steady or intermittent: during an open episode each sample is judged shorted or not
        against the frozen baseline; an intermittent short is sized on its shorted samples,
        and its model is the one its contacts chose most often (each contact is its own
        change, and one contact alone may not decide)."""
        tracker = ws.tracker
        if ws.short.phase is _IDLE and not change:
            # Between contacts the record is kept a while: a short contact may relax its
            # suspicion before the next one comes.
            if tracker.samples and t_s - tracker.last_on_t_s > self._intermittent_hold_s:
                tracker.reset()
                ws.votes_a = ws.votes_b = 0
            return model, ratio, ready, None, None
        tracker.update(t_s, verdict.residual_v, verdict.residual_sigma_v, current_a,
                       speed_rad_s, verdict.resistance_ohm, verdict.emf_constant_v_s_rad,
                       noise_v=verdict.noise_v, noise_rho=ws.detector.noise_correlation,
                       baseline_frozen=verdict.statistic >= self._gate_fraction)
        if model is not None and ready:
            if model is _MODEL_A:
                ws.votes_a += 1
            else:
                ws.votes_b += 1
        if not tracker.intermittent:
            return model, ratio, ready, "steady", None
        voted = tracker.choose(self._max_ratio, self._model_margin)
        if voted is None and (ws.votes_a or ws.votes_b):
            # The model named most often, A on a tie.
            voted = _MODEL_A if ws.votes_a >= ws.votes_b else _MODEL_B
        voted = voted or model
        if voted is None:
            return model, ratio, ready, "intermittent", tracker.duty
        on_ratio = tracker.ratio(voted)
        if on_ratio is not None:
            ratio = min(max(on_ratio, 0.0), self._max_ratio)
        return voted, ratio, True, "intermittent", tracker.duty

    def _assess(self, ws: _Wheel, t_s: float) -> Assessment:
        """The wheel's estimate against the nominal band, else against its own start
        relative to the other wheels (:class:`~ground_station.estimator.ResistanceDrift`)."""
        cfg = self.config
        est = ws.estimator.estimate
        ws.drift.load(t_s, ws.estimator.block_current_a)
        peer, peer_sigma = self._peer_resistance(ws)
        drift = ws.drift
        fall = None
        if drift.reference is not None and drift.emf_reference is not None and peer is not None:
            e = ws.estimator
            ws.fall.add(t_s, e.block_current_a, e.block_speed_rad_s, e.block_voltage_v,
                        e.block_var_v2, drift.reference * peer, drift.emf_reference,
                        e.block_resistance_factor)
            if ws.fall.blocks >= _FALL_MIN_BLOCKS:
                fall = ws.fall.fitted()
        ws.fall_fit = fall
        # Hysteresis: a verdict that stands is kept down to half the sigmas, so an estimate
        # near the line does not clear and raise the alert in turn.
        sigma = cfg.estimator.decide_sigma
        if ws.nominal_run >= cfg.nominal_hold_blocks:
            sigma *= 0.5
        verdict = assess(est, cfg.detector.motor, sigma, cfg.detector.max_ratio, peer)
        if ws.estimator.blocks_since_widen < cfg.settle_blocks or (
                verdict.model is _MODEL_A and ws.drift.emf_risen(est)):
            # Re-learning after a change (a handful of blocks fit many motors), or an
            # estimate no short explains: no verdict from it yet.
            return without_verdict(verdict)
        k_ref = ws.drift.emf_reference
        # A Ke below the band is Model B, unless this wheel's own Ke was inside the band when
        # its reference was learnt and has fallen from there by less than the tolerance: then
        # the comparison with that start names the model. (A healthy motor at the low end of
        # its tolerance whose R falls, Model A, reads a little of that fall as Ke along the
        # direction the drive does not excite, and crossed the band's edge as a small Model B.)
        motor = cfg.detector.motor
        edge = (verdict.model is _MODEL_B and k_ref is not None
                and k_ref >= motor.emf_band_v_s_rad()[0]
                and est.emf_constant_v_s_rad > k_ref * (1.0 - motor.tolerance_rel))
        if verdict.model is not None and not edge:
            if fall is not None and drift.healthy_reference():
                # The wheel was healthy when its reference was learnt: the fall against it
                # sizes the short without the estimate's lag (Model B) and without the
                # coldest ambient's bound (Model A, no temperature: a lower bound on delta).
                # Where the fall's own evidence says the other model beyond twice the margin,
                # it names it: an estimate re-learnt at one operating point after a change
                # puts the whole fall into R (a 24 V rover's growing Model B short was
                # reported as A 0.7-0.95 for 4 s).
                model, log_odds = verdict.model, fall[2]
                flip = 2.0 * cfg.detector.model_margin
                if model is _MODEL_A and log_odds <= -flip:
                    model = _MODEL_B
                elif model is _MODEL_B and log_odds >= flip:
                    model = _MODEL_A
                ratio = fall[1] if model is _MODEL_B else fall[0]
                return with_model_ratio(verdict, model,
                                        min(max(ratio, 0.0), cfg.detector.max_ratio))
            return verdict  # a verdict already
        w1, w2, w3, w4 = self._wheels.values()
        peak_i2 = max(w1.drift.peak_i2, w2.drift.peak_i2, w3.drift.peak_i2, w4.drift.peak_i2)
        allowance = ws.drift.heat_allowance(peak_i2, est.temperature_known)
        prior = ws.assessment
        standing = (prior.model if prior is not None and prior.relative and prior.decided
                    and ws.nominal_run >= cfg.nominal_hold_blocks else None)
        told = ws.drift.points_told
        drifted = ws.drift.judge(est, peer, peer_sigma, allowance,
                                 ws.estimator.block_current_a, ws.estimator.block_speed_rad_s,
                                 sigma, cfg.detector.max_ratio, cfg.detector.model_margin,
                                 standing, fall)
        if ws.drift.points_told != told:
            ws.fall_history.append((t_s, ws.drift.last_ratio))
        if drifted is None or ws.drift.emf_risen(est):
            if edge:  # the comparison with the wheel's start is not decided yet: wait for it
                return without_verdict(verdict)
            return verdict
        return drifted

    def _peer_resistance(self, ws: _Wheel) -> tuple[float | None, float]:
        """Median resistance estimate of the rover's other wheels that are judged healthy and
        well estimated (they share the ambient) and its 1-sigma, or None with fewer than two."""
        tol = self._peer_sigma_max_ohm
        peers = []
        for o in self._wheels.values():
            if o is not ws:
                a = o.assessment
                if a is not None and a.model is None:
                    e = o.estimator.estimate
                    if e.resistance_sigma_ohm < tol:
                        peers.append(e)
        n = len(peers)
        if n < 2:
            return None, 0.0
        peers.sort(key=_resistance_of)
        vals = [e.resistance_ohm for e in peers]
        mid = n // 2
        median = vals[mid] if n % 2 else 0.5 * (vals[mid - 1] + vals[mid])
        # The median of n estimates scatters about 1.25 / sqrt(n) times one estimate's sigma.
        # (Summed in the same order as the sorted estimates.)
        sigma = 1.25 * sum([e.resistance_sigma_ohm for e in peers]) / n / math.sqrt(n)
        return median, sigma

    @staticmethod
    def _standing(ws: _Wheel) -> tuple[ShortModel, float | None] | None:
        """The model and ratio of the wheel's confirmed short-circuit alert, or None."""
        if ws.short.phase is not _CONFIRMED:
            return None
        last = ws.short.last_record
        if last is None or last.model is None:
            return None
        return ShortModel(last.model), last.ratio

    def _model_choice(
        self, ws: _Wheel, verdict: WheelVerdict, t_s: float
    ) -> tuple[ShortModel | None, float | None, float, bool]:
        """Electrical log-odds of the wheel's detector, plus the rover torque balance."""
        margin = self._model_margin
        # The electrical evidence separates the models by how I varies against w since the
        # change; a short whose shape the fits do not have (a ramp that stops) piles up
        # misfit into thousands of nats for either side. It counts for at most
        # electrical_odds_cap, so the torque balance, which sees Kt directly, can outvote it.
        # The balance counts for at most as much: it assumes the short leaves the rover's
        # motion alone, and a large one can turn the rover (a Model A 70 % short read as B at
        # 127 nats as the guidance steered against it). Where both saturate against each other
        # the odds are 0: undecided, the lifecycle waits, and A is taken at its end.
        cap = self._odds_cap
        log_odds = min(max(verdict.model_log_odds, -cap), cap)
        change = verdict.change_t_s
        off = ws.tracker.last_off_t_s
        if change is not None and off is not None and off > change:
            standing = self._standing(ws)
            if standing is not None and verdict.model is not None \
                    and verdict.model is not standing[0]:
                # The short has switched off since the change point the test placed (a
                # contact that comes and goes): the fit since then mixes shorted and healthy
                # samples, and its model is neither's (a Model B 25 % short re-read as A 0.67
                # at +20 nats). It may not overturn the confirmed model.
                return standing[0], standing[1], 0.0, True
        if change is None:
            ws.conflict = False
        if verdict.model is None or change is None or not self.config.use_torque_balance:
            return verdict.model, verdict.ratio, log_odds, abs(log_odds) >= margin
        if ws.torque_change != change:
            ws.torque_change = change
            ws.torque_llr = None
            ws.torque_tried = False
            ws.torque_looks = 0
            ws.conflict = False
        # The balance is read early (torque_after_s), once more with the longer window
        # (torque_final_s), and a last time at torque_late_s for a short that ramps up; the
        # early look decides only where it is decisive on its own.
        looks = self._torque_looks_s
        if ws.torque_looks < len(looks) and t_s >= change + looks[ws.torque_looks]:
            ws.torque_looks += 1
            ws.torque_tried = True
            ws.torque_llr = self._torque_balance(ws, verdict, t_s)
        torque_llr = ws.torque_llr
        torque = 0.0 if torque_llr is None else min(max(torque_llr, -cap), cap)
        if torque_llr is not None:
            # Both saturated against each other: a conflict, not a tie to break; it stands for
            # the rest of this change (the fits move on, the estimate has not spoken yet).
            ws.conflict = ws.conflict or (abs(log_odds) >= cap and abs(torque_llr) >= cap
                                          and (log_odds > 0.0) is (torque_llr > 0.0))
        log_odds -= torque
        fall = ws.fall_fit if ws.in_ramp else None
        if fall is not None:
            # A ramp: the change fit's step misfits both models and its odds say little. Nor
            # does its delta, relative to a baseline that followed an unknown part of the
            # ramp: the fall against the wheel's healthy start sizes it (a Model A short
            # growing at 2 %/s was re-reported at 0.40 for a true 0.18).
            log_odds = fall[2] - torque
            model = _MODEL_A if log_odds >= 0.0 else _MODEL_B
            delta = fall[0] if model is _MODEL_A else fall[1]
            return (model, min(max(delta, 0.0), self._max_ratio), log_odds,
                    ws.torque_tried and abs(log_odds) >= margin)
        if log_odds >= 0.0:
            model, ratio = _MODEL_A, verdict.ratio_a
        else:
            model, ratio = _MODEL_B, verdict.ratio_b
        return model, ratio, log_odds, ws.torque_tried and abs(log_odds) >= margin

    def _torque_balance(self, faulty: _Wheel, verdict: WheelVerdict, t_s: float) -> float | None:
        """ln p(jump | B) / p(jump | A) of the rover's total apparent load at the change point.

        Eq. 3 per wheel gives an apparent load ``Kt0 I - b0 w - J0 dw/dt``; summed over the four
        wheels it is the rover's total load, which a short does not change, however the
        wheels share it (rigid ground contact, skid steer). Model A leaves Kt alone, so the sum
        does not jump at the change point; Model B lowers Kt by (1 - delta)^2 and the speed
        loops make up the torque with current, so the sum computed with the nominal Kt0 jumps
        by ``Kt0 (2 delta - delta^2) I_f``. Gaussian likelihoods with ``torque_sigma_nm``, or
        with the mean square of the same jump measured at the moments (every
        :data:`_PSEUDO_STEP_S`) of the ``torque_before_s`` just before, where that is larger.
        None when a wheel lacks data on either side of the change point.
        """
        cfg = self.config
        m = cfg.detector.motor
        change = verdict.change_t_s
        delta_b = verdict.ratio_b
        if change is None or delta_b is None:
            return None
        # Another wheel's change in the same window would move the sum too (two shorts at
        # once): the balance then says nothing about this wheel, and the electrical evidence
        # decides alone.
        for other in self._wheels.values():
            ov = other.detector.verdict
            if other is not faulty and ov is not None and ov.change_t_s is not None and \
                    change - cfg.torque_before_s <= ov.change_t_s <= t_s:
                return None
        # (Each wheel's recent samples read once for the look and the moments before it.)
        rows = {id(ws): _TimeRows(ws.recent) for ws in self._wheels.values()}
        jump = self._load_jump(faulty, change, t_s, rows)
        if jump is None:
            return None
        total, i_faulty = jump
        mu_b = m.torque_constant_nm_a * (2.0 * delta_b - delta_b * delta_b) * i_faulty
        # torque_sigma_nm is the spread over the reference window (torque_final_s -
        # torque_skip_s after the change); a shorter window averages less terrain.
        window = max(t_s - change - cfg.torque_skip_s, 0.05)
        reference = max(cfg.torque_final_s - cfg.torque_skip_s, 0.05)
        sigma_nm = cfg.torque_sigma_nm * (
            (m.torque_constant_nm_a * m.rated_current_a)
            / (TABLE_I.torque_constant_nm_a * TABLE_I.rated_current_a))
        sigma2 = sigma_nm * sigma_nm * max(reference / window, 1.0)
        # The same jump, measured at earlier moments just before this change, where no short
        # had begun: a rover coming out of a turn, stopping or climbing moves its total load
        # by far more than the steady-driving spread (campaign runs whose short began as a turn
        # ended read 7-29 nats of the wrong model here), and the balance is then worth only
        # what those moments show. Never less than the configured spread.
        span = t_s - change
        oldest = min(ws.recent[0][0] for ws in self._wheels.values())  # each has >= 10 (above)
        squares = []
        tau = change - span - _PSEUDO_STEP_S
        last = change - span - cfg.torque_before_s - 1e-9
        while tau >= last and tau - cfg.torque_before_s >= oldest:
            got = self._load_jump(faulty, tau, tau + span, rows)
            if got is not None:
                squares.append(got[0] * got[0])
            tau -= _PSEUDO_STEP_S
        if len(squares) >= _PSEUDO_MIN:
            sigma2 = max(sigma2, sum(squares) / len(squares))
        return (total * mu_b - 0.5 * mu_b * mu_b) / sigma2

    def _load_jump(self, faulty: _Wheel, change: float, t_s: float,
                   rows: dict[int, _TimeRows]) -> tuple[float, float] | None:
        """The rover's total apparent load after ``change`` (to ``t_s``) less before it, and the
        faulty wheel's mean current after it; None when a wheel lacks data on either side.
        ``rows``: each wheel's recent samples already read (by ``id`` of the wheel)."""
        cfg = self.config
        m = cfg.detector.motor
        total = 0.0
        i_faulty = 0.0
        for ws in self._wheels.values():
            recent = rows[id(ws)]
            before = recent.within(change - cfg.torque_before_s, change, closed=False)
            after = recent.within(change + cfg.torque_skip_s, t_s, closed=True)
            if len(before) < 10 or len(after) < 10:
                return None
            loads = []
            for part in (before, after):
                part.sort()
                n = len(part)
                span = part[-1][0] - part[0][0]
                if span <= 0.0:
                    return None
                # (The columns as tuples: the same sums in the same order, without a Python
                # step per sample; a look sums a dozen windows of each wheel.)
                _, currents, speeds = zip(*part)
                i_mean = sum(currents) / n
                w_mean = sum(speeds) / n
                w_first = sum(speeds[:5]) / 5.0
                w_last = sum(speeds[-5:]) / 5.0
                accel = (w_last - w_first) / (span - 4.0 * span / max(n - 1, 1))
                loads.append(m.torque_constant_nm_a * i_mean
                             - m.viscous_friction_nm_s_rad * w_mean - m.inertia_kg_m2 * accel)
                if ws is faulty:
                    i_faulty = i_mean
            total += loads[1] - loads[0]
        return total, i_faulty

    def on_temperature(self, t_s: float, wheel: int, temperature_c: float) -> list[AlertRecord]:
        """The winding temperature of ``wheel`` (degC, e.g. a MotorThermal frame): from now on
        its resistance is judged at that temperature, heat compensated exactly."""
        ws = self._wheel(wheel)
        if not (math.isfinite(t_s) and math.isfinite(temperature_c)):
            return []
        ws.temperature_c = temperature_c
        ws.estimator.set_temperature(temperature_c)
        return []

    def on_tick(self, t_s: float) -> list[AlertRecord]:
        """Advance to telemetry time ``t_s``: silent wheels, corrupt-frame rates."""
        if not math.isfinite(t_s):
            return []
        self._clock(t_s)
        out: list[AlertRecord] = []
        for ws in self._wheels.values():
            if ws.t_last is not None:
                silent = t_s - ws.t_last > self._lost_after_s
                if silent:
                    ws.silent = True
                rec = ws.lost.update(
                    t_s, silent,
                    detail=f"no frame for {t_s - ws.t_last:.2f} s" if silent else "")
                if rec is not None:
                    out.append(rec)
            rec = self._corrupt_update(ws.rate, ws.corrupt, t_s)
            if rec is not None:
                out.append(rec)
        rec = self._corrupt_update(self._rover_rate, self._rover_corrupt, t_s)
        if rec is not None:
            out.append(rec)
        return out

    def on_corrupt(self, t_s: float, wheel: int | None, count: int = 1) -> list[AlertRecord]:
        """``count`` frames of ``wheel`` (None: unattributable) rejected by the frame checker."""
        if not math.isfinite(t_s) or count < 0:
            return []
        self._clock(t_s)
        if wheel is None:
            rate, life = self._rover_rate, self._rover_corrupt
        else:
            ws = self._wheel(wheel)
            rate, life = ws.rate, ws.corrupt
        rate.advance(t_s)
        rate.bad += float(count)
        rec = self._corrupt_update(rate, life, t_s)
        return [] if rec is None else [rec]

    def on_integrity(self, t_s: float, wheel: int, ok: bool, reason: str = "") -> list[AlertRecord]:
        """The stream verdict of a frame of ``wheel`` at ``t_s`` (see the module docstring)."""
        try:
            ws = self._wheels[wheel]  # (self._wheel, inlined: a call for every wheel frame)
        except (KeyError, TypeError):
            raise _wheel_error(wheel) from None
        life = self._conflict[wheel]
        if ok and life.phase is _IDLE and not ws.held:
            return []
        if not math.isfinite(t_s):
            return []
        self._clock(t_s)
        if not ok:
            # Frames arrive, they are only not trusted: the wheel is not lost.
            ws.held = True
            ws.t_last = t_s if ws.t_last is None or t_s > ws.t_last else ws.t_last
        elif ws.held:
            ws.held = False
            ws.detector.note_gap()  # a fresh start: nothing of the mixed stream carries over
        rec = life.update(t_s, not ok, detail=reason if not ok else "stream consistent again")
        return [] if rec is None else [rec]

    def on_heard(self, t_s: float, wheel: int) -> list[AlertRecord]:
        """A frame of ``wheel`` arrived at ``t_s`` whose sample is withheld for now: the wheel
        is alive (no ``telemetry_lost``), its detector is not fed."""
        ws = self._wheel(wheel)
        if not math.isfinite(t_s):
            return []
        self._clock(t_s)
        if ws.t_last is None or t_s > ws.t_last:
            ws.t_last = t_s
        rec = ws.lost.update(t_s, False) if ws.lost.state is not None else None
        return [] if rec is None else [rec]

    def conflict_state(self, wheel: int) -> AlertState | None:
        """The open ``telemetry_conflict`` alert of ``wheel``, or None."""
        self._wheel(wheel)
        return self._conflict[wheel].state

    def detector_verdict(self, wheel: int) -> WheelVerdict | None:
        """The latest verdict of ``wheel``'s detector, or None before its first sample."""
        return self._wheel(wheel).detector.verdict

    def diagnosis(self, wheel: int) -> WheelDiagnosis | None:
        """``wheel``'s latest :class:`WheelDiagnosis`, or None before its first sample."""
        ws = self._wheel(wheel)
        v = ws.detector.verdict
        if v is None:
            return None
        est = ws.estimator.estimate
        learnt = est.blocks > 0
        return WheelDiagnosis(
            t_s=v.t_s, status=v.status, residual_v=v.residual_v,
            residual_sigma_v=v.residual_sigma_v, statistic=v.statistic, noise_v=v.noise_v,
            model=ws.model, ratio=ws.ratio, ratio_sigma=ws.ratio_sigma,
            resistance_ohm=est.resistance_ohm if learnt else v.resistance_ohm,
            resistance_sigma_ohm=est.resistance_sigma_ohm if learnt else None,
            emf_constant_v_s_rad=est.emf_constant_v_s_rad if learnt else v.emf_constant_v_s_rad,
            emf_sigma_v_s_rad=est.emf_sigma_v_s_rad if learnt else None,
            ratio_a=v.ratio_a, ratio_b=v.ratio_b, model_log_odds=v.model_log_odds,
            change_t_s=v.change_t_s, pattern=ws.pattern, duty=ws.duty)

    def temperature_c(self, wheel: int) -> float | None:
        """The latest winding temperature of ``wheel`` in degC, or None before any."""
        return self._wheel(wheel).temperature_c

    def _corrupt_update(self, rate: _Rate, life: AlertLifecycle, t_s: float) -> AlertRecord | None:
        rate_t_s = rate.t_s
        if rate_t_s == _NEVER:
            return None
        # rate.advance(t_s), inlined (the same arithmetic), and whether corrupt frames come
        # faster than corrupt_rate_hz and make up corrupt_fraction of the wheel's frames.
        if t_s > rate_t_s:
            decay = _exp(-(t_s - rate_t_s) / rate.tau_s)
            rate.good *= decay
            rate.bad *= decay
            rate.t_s = t_s
        bad = rate.bad
        total = rate.good + bad
        active = (bad / rate.tau_s >= self._corrupt_rate_hz and total > 0
                  and bad / total >= self._corrupt_fraction)
        if not active:
            return life.update(t_s, False, detail="")
        return life.update(t_s, True, detail=f"{bad / rate.tau_s:.1f} corrupt frames/s")

    def snapshot(self) -> RoverSnapshot:
        """A frozen view of every wheel (latest values, residual, statistic, alert states)."""
        wheels = []
        for w, ws in self._wheels.items():
            v = ws.detector.verdict
            est = ws.estimator.estimate
            values = ws.values
            wheels.append(
                WheelSnapshot(
                    wheel=w,
                    t_s=ws.t_last,
                    current_a=None if values is None else values[0],
                    speed_rad_s=None if values is None else values[1],
                    voltage_v=None if values is None else values[2],
                    status=None if v is None else v.status,
                    residual_v=None if v is None else v.residual_v,
                    statistic=None if v is None else v.statistic,
                    model=ws.model,
                    ratio=ws.ratio,
                    noise_v=None if v is None else v.noise_v,
                    short_state=ws.short.state,
                    lost_state=ws.lost.state,
                    corrupt_state=ws.corrupt.state,
                    frames=ws.frames,
                    stale_frames=ws.stale,
                    ratio_sigma=ws.ratio_sigma,
                    resistance_ohm=est.resistance_ohm if est.blocks else None,
                    resistance_sigma_ohm=est.resistance_sigma_ohm if est.blocks else None,
                    emf_constant_v_s_rad=est.emf_constant_v_s_rad if est.blocks else None,
                    emf_sigma_v_s_rad=est.emf_sigma_v_s_rad if est.blocks else None,
                    temperature_c=ws.temperature_c,
                    pattern=ws.pattern,
                    duty=ws.duty,
                )
            )
        return RoverSnapshot(self.rover_id, self._t, tuple(wheels), self._rover_corrupt.state)


def _wheel_error(wheel: object) -> WheelError:
    return WheelError(f"wheel must be one of 1, 2, 3, 4, got {wheel!r}")


def _resistance_of(estimate: ParameterEstimate) -> float:
    return estimate.resistance_ohm


def _short_detail(v: WheelVerdict, log_odds: float, torque_llr: float | None,
                  nominal: Assessment | None, estimator: MotorEstimator,
                  pattern: str | None = None, duty: float | None = None) -> str:
    torque = "" if torque_llr is None else f" (torque balance {-torque_llr:+.1f})"
    e = estimator.estimate
    text = (
        f"statistic {v.statistic:.2f}, log-odds A:B {log_odds:+.1f}{torque}, "
        f"residual {v.residual_v:+.3f} V, noise {v.noise_v:.3f} V; "
        f"R {e.resistance_ohm:.3f}+-{e.resistance_sigma_ohm:.3f} ohm"
        f"{' at reference temperature' if e.temperature_known else ''}, "
        f"Ke {e.emf_constant_v_s_rad:.4f}+-{e.emf_sigma_v_s_rad:.4f} V s/rad"
    )
    if pattern == "intermittent" and duty is not None:
        text += f"; intermittent, shorted {duty:.0%} of the time (delta while shorted)"
    if nominal is not None and nominal.ratio_sigma is not None:
        if nominal.relative:
            text += (f"; below the wheel's own start against its peers, "
                     f"delta +-{nominal.ratio_sigma:.3f}")
            if not nominal.decided:
                text += " (model undecided: the drive has not moved since the fall began)"
        else:
            text += f"; outside the nominal band, delta +-{nominal.ratio_sigma:.3f}"
            if nominal.ambient_bound and nominal.model is ShortModel.A:
                text += " (no winding temperature: R judged against the coldest ambient)"
    return text
