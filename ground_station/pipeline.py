"""The monitor's sans-I/O pipeline: raw CAN frames in, alert transitions out.

One :class:`MonitorPipeline` serves both the live ``monitor`` and offline ``replay``, so the
same frames give exactly the same alerts: every frame goes through the
:class:`~protocols.checker.FrameChecker` (CRC, counter, length, ID), then each wheel's frames
through the :class:`~protocols.stream.StreamMonitor` (the stream as a sequence over time: its
verdict goes to :meth:`RoverFdi.on_integrity`, and only the samples it releases, one frame
late and never while the stream is inconsistent, feed :class:`~ground_station.fdi.RoverFdi`;
MotorThermal readings go to :meth:`RoverFdi.on_temperature`), rejected and physically
impossible frames count as corrupt, and each frame's timestamp also ticks the telemetry-loss
watch. Timestamps are rounded to the
microsecond first, the resolution logs keep, so a replayed ``.log`` or ``.csv`` recording
reproduces the live values to the bit.

A live process whose bus falls silent calls :meth:`MonitorPipeline.tick` with its receive
clock so a vanished emulator still raises ``telemetry_lost``; that is the one input a replay
cannot have (it sees the silence only when the next frame arrives).

Observers (``observers=[callable, ...]``) see what the pipeline sees: after each frame that
decoded to a sample or raised alerts, each is called with one :class:`PipelineEvent` (the
sample, the wheel's fresh detector verdict, the alerts). They must not raise.
"""

from __future__ import annotations

import functools
import math
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from ground_station.fastlog import FrameBatch, plain_columns
from ground_station.fdi import FdiConfig, RoverFdi, RoverSnapshot, WheelDiagnosis
from protocols.alerts import AlertRecord
from protocols.checker import FrameChecker, Verdict
from protocols.stream import Plausibility, StreamConfig, StreamMonitor, StreamVerdict
from protocols.telemetry import (
    MOTOR_TELEMETRY_IDS,
    MOTOR_THERMAL_IDS,
    EmulatorStatus,
    MotorSample,
    RoverPose,
    Sample,
    ThermalSample,
)

#: ticks of the loss watch are only needed this often (telemetry seconds)
TICK_PERIOD_S = 0.01
# Identity tests on the hot path (``Verdict.X`` is a lookup through the enum's metaclass).
_BAD_CRC = Verdict.BAD_CRC
_WRONG_LENGTH = Verdict.WRONG_LENGTH
_BAD_FORMAT = Verdict.BAD_FORMAT
#: where the checker counts its OK verdicts (the batch front end adds its own to them)
_OK_POSITION = list(Verdict).index(Verdict.OK)
#: the identifiers the batch front end judges (the wheels' MotorTelemetry and MotorThermal)
_SLOT_IDS = frozenset(MOTOR_TELEMETRY_IDS) | frozenset(MOTOR_THERMAL_IDS)


#: below this many frames a batch's times are formatted one by one (np.unique costs more)
_SMALL_BATCH = 64


@functools.cache
def _fdi_names() -> tuple[Any, ...]:
    """The FDI kernel's codes MonitorPipeline._events reads (imported at first use: numba)."""
    from ground_station import detector_bank as k

    return (k.I_TEMP_KNOWN, k.STOP_AFTER_DETECTOR, k.STOP_BLOCK, k.STOP_END, k.STOP_ERROR,
            k.STOP_FULL, k.STOP_SAMPLE, k.STOP_THERMAL, k.STOP_TICK, k._raise_for)


def canonical_times(t_s: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """:func:`canonical_time_s` of every element (the distinct values formatted once)."""
    if t_s.shape[0] <= _SMALL_BATCH:
        return np.array([canonical_time_s(v) for v in t_s.tolist()], dtype=np.float64)
    values, where = np.unique(t_s, return_inverse=True)
    canonical = np.array([float(f"{v:f}") for v in values.tolist()], dtype=np.float64)
    out = canonical[where.reshape(-1)]
    zero = t_s == 0.0
    out[zero] = t_s[zero]  # (unique takes -0.0 for 0.0; each formats as itself)
    return out


def canonical_time_s(t_s: float) -> float:
    """``t_s`` rounded to 1 us exactly as a ``.log`` recording writes it (``f"{t:f}"``).

    Formatting, not ``round(t * 1e6) / 1e6``: the product rounds in binary first and can
    land on the other side of a half-microsecond, so the two disagree now and then.
    """
    return float(f"{t_s:f}")


@dataclass(frozen=True)
class PipelineEvent:
    """What one frame (or a silent tick) gave: telemetry time ``t_s`` (s), the decoded sample
    (None for a tick or a rejected frame), the wheel's :class:`~ground_station.fdi.WheelDiagnosis`
    after the sample the detector has just used (None unless a MotorSample reached it) and the
    alert transitions it caused."""

    t_s: float
    sample: Sample | None
    verdict: WheelDiagnosis | None
    alerts: tuple[AlertRecord, ...]


Observer = Callable[[PipelineEvent], None]


@dataclass
class PipelineCounts:
    """What the pipeline has seen: frames, checker verdicts per wheel (0 = not a wheel)."""

    frames: int = 0
    verdicts: dict[int, Counter[str]] = field(
        default_factory=lambda: {w: Counter() for w in (0, 1, 2, 3, 4)})
    alerts: int = 0


class MonitorPipeline:
    """Frame checker + per-rover FDI. Feed it with :meth:`on_frame`; see the module docstring."""

    def __init__(self, rover_id: str, config: FdiConfig | None = None,
                 stream_config: StreamConfig | None = None,
                 observers: Sequence[Observer] = ()) -> None:
        self.rover_id = rover_id
        self.observers: list[Observer] = list(observers)
        self._checker = FrameChecker()
        if stream_config is None and config is not None:
            # The stream's physical bounds come from the same motor the FDI judges against: a
            # 24 V rover's genuine frames are beyond Table I's 13.7 V and would be withheld.
            stream_config = StreamConfig(plausibility=Plausibility(motor=config.detector.motor))
        self._streams = StreamMonitor(stream_config)
        self._fdi = RoverFdi(rover_id, config)
        self._counts = PipelineCounts()
        self.status: EmulatorStatus | None = None
        self.pose: RoverPose | None = None
        self.last_frame_t_s: float | None = None
        #: Telemetry time of the first frame (human output counts from it).
        self.first_frame_t_s: float | None = None
        self._next_tick_s = -float("inf")
        # on_frame's last float timestamp as received, and canonical_time_s of it
        self._memo_raw_t_s = math.nan
        self._memo_t_s = math.nan
        # True when the batch kernels' arrays are ahead of the objects (after on_batch): the
        # objects are brought up to date the first time anything else uses them (_sync).
        self._ahead = False
        self._front: Any = None  # the batch front end, made at the first batch
        self._fdi_batch: Any = None  # and the FDI's quiet path
        #: Called before on_frame hands the FDI a frame's news (batch mode: the FDI's quiet
        #: path writes its state back first), else None.
        self._before_fdi: Callable[[], None] | None = None

    # -- the objects (up to date whenever anything outside on_batch looks at them) ---------

    @property
    def checker(self) -> FrameChecker:
        self._hand_over()
        return self._checker

    @property
    def streams(self) -> StreamMonitor:
        self._hand_over()
        return self._streams

    @property
    def fdi(self) -> RoverFdi:
        self._hand_over()
        return self._fdi

    @property
    def counts(self) -> PipelineCounts:
        self._hand_over()
        return self._counts

    @property
    def frames(self) -> int:
        """Frames seen so far (``counts.frames``, which on_batch keeps up to date itself: no
        sync, so a live view may read it every refresh)."""
        return self._counts.frames

    def _hand_over(self) -> None:
        """The objects up to date, for a user who may change them (the next batch reads them
        again)."""
        if self._ahead:
            self._sync()

    def _sync(self) -> None:
        """Write what the batch kernels did since the last batch into the objects."""
        self._ahead = False
        self._front.store_carried(_OK_POSITION)
        self._fdi_batch.store()

    def snapshot(self) -> RoverSnapshot:
        """:meth:`RoverFdi.snapshot <ground_station.fdi.RoverFdi.snapshot>`, which changes
        nothing: after it the next batch goes on from the kernels' arrays as they are."""
        if self._ahead:
            # The FDI's objects are all a snapshot reads (the front end's stay behind its
            # arrays, and _sync writes them when they are used). Writing the FDI's twice is
            # harmless: a wheel's row is written only once after the kernel changed it.
            self._fdi_batch.store()
        return self._fdi.snapshot()

    def on_frame(self, t_s: float, arbitration_id: int, data: bytes | bytearray | memoryview,
                 *, is_extended_id: bool = False, is_remote_frame: bool = False,
                 is_error_frame: bool = False, is_fd: bool = False) -> list[AlertRecord]:
        """Check and use one received frame at telemetry time ``t_s``; return alert records."""
        self._hand_over()  # (they change the objects)
        if type(t_s) is float and t_s == self._memo_raw_t_s and t_s != 0.0:
            # The frames of one cycle often share a timestamp: its rounding is reused. (Two
            # equal floats are the same number, so round the same, but for 0.0 == -0.0; other
            # types format their own way, so are never reused.)
            t = self._memo_t_s
        else:
            t = canonical_time_s(t_s)
            if type(t_s) is float:
                self._memo_raw_t_s, self._memo_t_s = t_s, t
        counts = self._counts
        counts.frames += 1
        if type(data) is bytearray:
            # python-can's Message.data: one copy, for the checker and the stream judge both
            # (each would make its own; the same verdicts, as both take any bytes-like data).
            data = bytes(data)
        result = self._checker.check(arbitration_id, data, is_extended_id=is_extended_id,
                                    is_remote_frame=is_remote_frame,
                                    is_error_frame=is_error_frame, is_fd=is_fd)
        verdict = result.verdict
        accepted = result.accepted
        wheel = int(result.wheel) if result.wheel is not None else 0
        # (``_value_``, the enum's documented attribute: ``.value`` is a Python-level property.)
        counts.verdicts[wheel][verdict._value_] += 1
        sample = result.sample
        stream = self._streams.on_frame(t, result, data)
        out: list[AlertRecord]
        if stream is not None:
            out = self._on_stream(t, stream)
        else:
            out = []
            if accepted and sample is not None:
                if isinstance(sample, EmulatorStatus):
                    self.status = sample
                    self._streams.on_status(t, sample)
                elif isinstance(sample, RoverPose):
                    self.pose = sample
        if not accepted and (verdict is _BAD_CRC or verdict is _WRONG_LENGTH
                             or verdict is _BAD_FORMAT):
            # UNKNOWN_ID is only counted: a shared bus carries other nodes' frames.
            if self._before_fdi is not None:
                self._before_fdi()
            out += self._fdi.on_corrupt(t, wheel or None)
        if self.last_frame_t_s is None or t > self.last_frame_t_s:
            self.last_frame_t_s = t
        if self.first_frame_t_s is None:
            self.first_frame_t_s = t
        if t >= self._next_tick_s:
            if self._before_fdi is not None:
                self._before_fdi()
            out += self._fdi.on_tick(t)
            self._next_tick_s = t + TICK_PERIOD_S
        counts.alerts += len(out)
        if self.observers and (out or accepted):
            # The stream monitor may hand a wheel's sample to the detector a frame later (or
            # hold it): the verdict is the one of the sample the detector has just used.
            diagnosis = None
            if stream is not None and isinstance(stream.release, MotorSample):
                diagnosis = self._fdi.diagnosis(int(stream.release.wheel))
            self._notify(t, sample if accepted else None, out, diagnosis)
        return out

    def _on_stream(self, t: float, stream: StreamVerdict) -> list[AlertRecord]:
        """A wheel frame's stream verdict: integrity, corruption, the released sample."""
        out = self._fdi.on_integrity(t, stream.wheel, stream.consistent, stream.detail)
        if stream.implausible:
            out += self._fdi.on_corrupt(t, stream.wheel)
        released, t_released = stream.release, stream.release_t_s
        if isinstance(released, MotorSample) and t_released is not None:
            out += self._fdi.on_sample(t_released, int(released.wheel), released.current_a,
                                      released.speed_rad_s, released.voltage_v)
        elif isinstance(released, ThermalSample) and t_released is not None:
            self._fdi.on_temperature(t_released, int(released.wheel), released.temperature_c)
        elif stream.held and stream.consistent:
            # Its frames arrive but are withheld for a moment (a duplicate, a late frame): the
            # wheel is heard, not lost.
            out += self._fdi.on_heard(t, stream.wheel)
        return out

    def on_sample(self, t_s: float, sample: Sample) -> list[AlertRecord]:
        """Use one sample another adapter decoded (e.g. DroneCAN esc.Status) at ``t_s``.

        No frame check (that adapter did its own); the frame count is the adapter's to keep.
        """
        self._hand_over()  # (they change the objects)
        t = canonical_time_s(t_s)
        out: list[AlertRecord] = []
        if isinstance(sample, MotorSample):
            out += self._fdi.on_sample(t, int(sample.wheel), sample.current_a,
                                      sample.speed_rad_s, sample.voltage_v)
        elif isinstance(sample, EmulatorStatus):
            self.status = sample
        elif isinstance(sample, RoverPose):
            self.pose = sample
        if self.last_frame_t_s is None or t > self.last_frame_t_s:
            self.last_frame_t_s = t
        if self.first_frame_t_s is None:
            self.first_frame_t_s = t
        if t >= self._next_tick_s:
            out += self._fdi.on_tick(t)
            self._next_tick_s = t + TICK_PERIOD_S
        self._counts.alerts += len(out)
        if self.observers:
            diag = (self._fdi.diagnosis(int(sample.wheel)) if isinstance(sample, MotorSample)
                    else None)
            self._notify(t, sample, out, diag)
        return out

    def on_message(self, msg: Any) -> list[AlertRecord]:
        """One python-can ``Message`` (or anything with its attributes) at its own timestamp:
        the one entry ``monitor`` and ``replay`` both feed."""
        return self.on_frame(msg.timestamp, msg.arbitration_id, msg.data,
                             is_extended_id=msg.is_extended_id,
                             is_remote_frame=msg.is_remote_frame,
                             is_error_frame=msg.is_error_frame, is_fd=msg.is_fd)

    def on_batch(self, batch: FrameBatch, *, times_canonical: bool = False,
                 plain: bool = False) -> list[AlertRecord]:
        """Every frame of ``batch`` in order: the same alerts, counts and state as
        :meth:`on_frame` one frame at a time. The wheels' steady frames are judged by the
        compiled front end (:mod:`ground_station.frontend`), the rest by :meth:`on_frame`.

        ``times_canonical``: the caller knows every timestamp is already
        :func:`canonical_time_s` of itself (whole microseconds below 2**33 s, as a downlink
        batch's are), so they are not rounded again. ``plain``: every frame is an 8-byte data
        frame with a standard identifier and no flags (:meth:`FrameBatch.from_arrays
        <ground_station.fastlog.FrameBatch.from_arrays>` of 8 columns)."""
        n = len(batch)
        if not n:
            return []
        if self.observers:
            return self._each_frame(batch)  # observers see every frame as it is used
        front = self._front
        if front is None:
            from ground_station.frontend import BatchFrontEnd

            front = self._front = BatchFrontEnd(self, TICK_PERIOD_S)
        raw_t = batch.t_s
        t = raw_t if times_canonical else canonical_times(raw_t)
        ident = batch.arbitration_id
        if plain:
            simple = plain_columns(n, 8)[1]  # (all True)
        else:
            odd = (batch.is_extended_id | batch.is_remote_frame | batch.is_error_frame
                   | batch.is_fd)
            simple = ~odd & (batch.length == 8)
        data = batch.data
        if data.shape[1] < 8:
            data = np.zeros((n, 8), dtype=np.uint8)
        events = front.events(n)
        fb = self._fdi_batch
        if fb is None:
            from ground_station.fdi_batch import FdiBatch

            fb = self._fdi_batch = FdiBatch(self._fdi)
        out: list[AlertRecord] = []
        counts = self._counts
        # dirty: the kernel moved on from the FDI's objects; touched: Python is moving them
        ahead = self._ahead
        self._ahead = False
        flags = {"dirty": ahead, "touched": False}

        def before_fdi() -> None:
            if flags["dirty"]:
                fb.store()
                flags["dirty"] = False
            flags["touched"] = True

        row = 0
        if not ahead:
            # (Else the arrays are where the last batch left them, and nothing has changed
            # the objects since: this batch goes on from there as if the two were one.)
            front.load()
            fb.load()
        self._before_fdi = before_fdi
        try:
            while row < n:
                stop, n_ev = front.run(row, t, ident, simple, data, events)
                if n_ev:
                    flags["dirty"] = True
                    out += self._events(fb, n_ev, events)
                counts.frames += stop - row
                if stop >= n:
                    break
                # A frame that is not steady: the objects judge it, with the kernels' state.
                # (A frame of no wheel's stream, e.g. EmulatorStatus, touches only the
                # pipeline's own times, through the status the periods, and the FDI only if
                # it ticks or is corrupt: before_fdi.)
                i = stop
                wheel_frame = int(ident[i]) in _SLOT_IDS
                if wheel_frame:
                    front.store_tracks(data, _OK_POSITION)
                    before_fdi()
                front.store_pipeline()
                periods = front.period_key()
                tick_before = self._next_tick_s
                alerts = self.on_frame(float(raw_t[i]), int(ident[i]), batch.data[i, :int(
                    batch.length[i])].tobytes(), is_extended_id=bool(batch.is_extended_id[i]),
                    is_remote_frame=bool(batch.is_remote_frame[i]),
                    is_error_frame=bool(batch.is_error_frame[i]), is_fd=bool(batch.is_fd[i]))
                if alerts:
                    out += alerts
                if front.period_key() != periods:
                    # (an EmulatorStatus frame moved every slot's period)
                    if not wheel_frame:
                        front.store_tracks(data, _OK_POSITION)
                    front.load_tracks()
                elif wheel_frame:
                    front.load_tracks(only=front.slot_of(int(ident[i])))
                front.load_pipeline()
                if flags["touched"]:
                    # The FDI's objects moved on: a wheel's frame moves its own wheel and the
                    # rover's clocks, unless it ticked the loss watch, which moves every wheel.
                    if wheel_frame and self._next_tick_s == tick_before:
                        fb.load_wheel(front.slot_of(int(ident[i])) % 4)
                        fb.load_global()
                    else:
                        fb.load()
                    flags["touched"] = False
                row = stop + 1
        finally:
            self._before_fdi = None
            # The objects are written when something uses them (_sync), not after every
            # batch: small batches (a fleet's) cost little more than their frames.
            front.carry(data)
            front.store_pipeline()
            self._ahead = True
        return out

    def _events(self, fb: Any, n_ev: int, events: tuple[Any, ...]) -> list[AlertRecord]:
        """The FDI's share of the front end's events, quiet ones in the kernel."""
        (I_TEMP_KNOWN, STOP_AFTER_DETECTOR, STOP_BLOCK, STOP_END, STOP_ERROR, STOP_FULL,
         STOP_SAMPLE, STOP_THERMAL, STOP_TICK, _raise_for) = _fdi_names()

        ev_kind, _, ev_slot, ev_t, ev_v = events
        fdi = self._fdi
        bank_cache = fdi.bank._cache
        out: list[AlertRecord] = []
        n_alerts = 0
        e = 0
        while e < n_ev:
            e, why, outcome = fb.run(e, n_ev, events)
            # (The block ends the kernel left for later come before anything else reads the
            # objects, and all before the event it stopped at.)
            deferred = fb.finish_deferred(events)
            if deferred:
                out += deferred
                n_alerts += len(deferred)
            if why == STOP_END:
                break
            if why == STOP_FULL:
                fdi.recent.reserve(1)  # and the kernel goes on with the same event
                continue
            slot = int(ev_slot[e])
            t_ev = float(ev_t[e])
            v0, v1, v2 = ev_v[e].tolist()
            alerts: list[AlertRecord] = []
            if why == STOP_THERMAL:
                fdi.on_temperature(t_ev, slot - 3, v0)
                fb.iw[slot - 4, I_TEMP_KNOWN] = int(fdi._wheels[slot - 3].temperature_c
                                                    is not None)
            elif why == STOP_TICK:
                fb.store()
                alerts = fdi.on_tick(t_ev)
                fb.load()
            else:
                # (Any wheel's judgement may read any detector's latest verdict.)
                for ch in range(len(bank_cache)):
                    bank_cache[ch] = None
                fb.store_wheel(slot)
                fb.store_global()
                if why == STOP_SAMPLE:
                    alerts = fdi.on_sample(t_ev, slot + 1, v0, v1, v2)
                elif why == STOP_AFTER_DETECTOR:
                    ws = fdi._wheels[slot + 1]
                    verdict = ws.detector.verdict
                    assert verdict is not None
                    alerts = fdi._after_detector(ws, t_ev, v0, v1, v2, verdict, ws.t_last, [])
                elif why == STOP_BLOCK:
                    ws = fdi._wheels[slot + 1]
                    verdict = ws.detector.verdict
                    assert verdict is not None
                    alerts = fdi._from_estimator(ws, t_ev, v0, v1, v2, verdict, False, [])
                else:
                    assert why == STOP_ERROR
                    fb.store()
                    _raise_for(outcome)
                fb.load_wheel(slot)
                fb.load_global()
            if alerts:
                out += alerts
                n_alerts += len(alerts)
            e += 1
        self._counts.alerts += n_alerts
        return out

    def _each_frame(self, batch: FrameBatch) -> list[AlertRecord]:
        out: list[AlertRecord] = []
        on_frame = self.on_frame
        for t_s, ident, data, ext, remote, error, fd in zip(
                batch.t_s.tolist(), batch.arbitration_id.tolist(), batch.payloads(),
                batch.is_extended_id.tolist(), batch.is_remote_frame.tolist(),
                batch.is_error_frame.tolist(), batch.is_fd.tolist(), strict=True):
            alerts = on_frame(t_s, ident, data, is_extended_id=ext, is_remote_frame=remote,
                              is_error_frame=error, is_fd=fd)
            if alerts:
                out += alerts
        return out

    def tick(self, t_s: float) -> list[AlertRecord]:
        """Advance the loss watch to ``t_s`` without a frame (live silence only)."""
        self._hand_over()  # (they change the objects)
        t = canonical_time_s(t_s)
        out = self._fdi.on_tick(t)
        self._counts.alerts += len(out)
        if self.observers and out:
            self._notify(t, None, out)
        return out

    def _notify(self, t_s: float, sample: Sample | None, alerts: list[AlertRecord],
                verdict: WheelDiagnosis | None = None) -> None:
        event = PipelineEvent(t_s, sample, verdict, tuple(alerts))
        for observer in self.observers:
            observer(event)

    def summary_rows(self) -> list[tuple[str, dict[str, int]]]:
        """Checker counts per wheel, for a printed summary."""
        if self._ahead:
            self._sync()
        rows = []
        for wheel in (1, 2, 3, 4, 0):
            counts = dict(self._counts.verdicts[wheel])
            if wheel and counts:
                # Lost by the clock as well as by the counter (a 4-bit counter wraps).
                counts["lost"] = self._streams.lost(0x200 + wheel)
            if counts:
                rows.append((f"wheel {wheel}" if wheel else "other", counts))
        return rows


#: The checker's verdicts in plain words, for printed summaries (JSON keeps the names).
PLAIN_WORDS: dict[str, str] = {
    "initial": "first", "ok": "good", "ok_some_lost": "good after a gap",
    "repeated": "repeated (dropped)", "wrong_sequence": "out of order (dropped)",
    "bad_crc": "bad CRC", "wrong_length": "wrong length", "bad_format": "malformed",
    "unknown_id": "not rover-hil frames", "lost": "lost",
}


def plain_counts(counts: dict[str, int]) -> str:
    """``{"ok": 4964, "repeated": 3}`` as ``4964 good, 3 repeated (dropped)``."""
    order = list(PLAIN_WORDS)
    keys = sorted(counts, key=lambda k: (order.index(k) if k in order else len(order), k))
    return ", ".join(f"{counts[k]} {PLAIN_WORDS.get(k, k)}" for k in keys)
