"""The pipeline's front end for a batch of frames: checker and stream judge as one compiled loop.

:meth:`MonitorPipeline.on_batch <ground_station.pipeline.MonitorPipeline.on_batch>` hands a
:class:`~ground_station.fastlog.FrameBatch` here. The wheels' MotorTelemetry and MotorThermal
frames are judged by :func:`_steady_kernel` (numba), which does exactly what
:class:`~protocols.checker.FrameChecker` and :class:`~protocols.stream.StreamMonitor` do for
a frame in the *steady state*: shape and CRC good, the counter one on from the last accepted
frame, within the clock and the token bucket, a plausible sample, the wheel's stream
consistent, not held and without anomalies in its window, and the FDI's conflict alarm idle.
For such a frame the checker's verdict is OK, the stream concludes nothing, the wheel's pending
sample is released and this frame's becomes pending; the kernel writes that down (an *event*:
a released sample, or a loss-watch tick when one is due) and goes on.

Every other frame (the first of a stream, a gap, a repeat, a forger's conflict, a rejected or
implausible frame, EmulatorStatus and RoverPose, anything of another identifier) stops the
kernel. The frame then goes through :meth:`MonitorPipeline.on_frame` itself, with the state
the kernel kept written back into the checker's and the stream judge's objects first and read
again after, and the kernel resumes with the next frame. So the checker and stream judge stay
the one definition of what a frame is; the kernel is their steady-state path, and
``tests/ground_station/test_frontend.py`` checks that a batch gives the same alerts, counts
and state as the same frames one by one, on logs with every kind of anomaly.

The released samples go to :class:`~ground_station.fdi.RoverFdi` in frame order, as the
per-frame path gives them, after the kernel has judged its stretch of rows. So where the
detector's arithmetic fails on one of them (only with settings far outside the intended
ranges: WheelDetector then raises, and so does ``on_batch``), the checker and stream judge
have already judged the rest of that stretch.

Before the motor rate or an identifier's period is known, the kernel learns the period as
``StreamMonitor._learn_period`` does, step by step, but for the step that completes its window
(where the period is adopted or not), which stops it. With the motor rate known from
EmulatorStatus frames, the kernel does not go on learning an identifier's period from its
counter steps: the stream judge never reads a learnt period once the rate is known, and the
rate is never forgotten.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, cast

import numpy as np
import numpy.typing as npt

from ground_station import detector_bank as _db
from ground_station.detector_bank import _njit
from protocols.crc import _REGISTER_AFTER_ID, CRC8_TABLE, CRC8_XOR_OUT
from protocols.stream import LEARN_STEPS
from protocols.telemetry import (
    COUNTER_MODULUS,
    CURRENT_A_PER_BIT,
    MOTOR_TELEMETRY_IDS,
    MOTOR_THERMAL_IDS,
    RESERVED_MASK_BYTE6,
    SPEED_RAD_S_PER_BIT,
    TEMPERATURE_C_PER_BIT,
    THERMAL_CYCLE_S,
    VOLTAGE_V_PER_BIT,
    ThermalSample,
)

if TYPE_CHECKING:
    from ground_station.pipeline import MonitorPipeline
    from protocols.telemetry import MotorSample

#: track slots: 0-3 the wheels' MotorTelemetry, 4-7 their MotorThermal
SLOT_IDS = tuple(MOTOR_TELEMETRY_IDS) + tuple(MOTOR_THERMAL_IDS)
N_SLOTS = len(SLOT_IDS)
_SLOT_OF = np.full(0x800, -1, dtype=np.int64)
for _j, _ident in enumerate(SLOT_IDS):
    _SLOT_OF[_ident] = _j
_CRC_TABLE = np.array(CRC8_TABLE, dtype=np.int64)
_CRC_AFTER_ID = np.array(_REGISTER_AFTER_ID, dtype=np.int64)

# event kinds (the FDI's quiet path reads the same codes)
EV_MOTOR = 1
EV_THERMAL = 2
EV_TICK = 3
assert (EV_MOTOR, EV_THERMAL, EV_TICK) == (_db.EV_MOTOR, _db.EV_THERMAL, _db.EV_TICK)

# scalar state (float64 vector ``g``)
G_NEXT_TICK = 0
G_FIRST_T = 1  # nan: none yet
G_LAST_T = 2  # nan: none yet
G_TICK_PERIOD = 3
G_UNVERIFIABLE = 4
G_AHEAD_TOL = 5
G_RATE_MARGIN = 6
G_HOLD_S = 7
G_V_MAX = 8
G_W_MAX = 9
G_KE_HI = 10
G_I_SCALE = 11
G_I_FLOOR = 12
G_TEMP_LO = 13
G_TEMP_HI = 14
G_CRC_XOR = 15
G_CURRENT_BIT = 16
G_SPEED_BIT = 17
G_VOLTAGE_BIT = 18
G_TEMPERATURE_BIT = 19
G_RESERVED_MASK = 20
G_MODULUS = 21
G_LEARN_STEPS = 22
N_G = 23

# per-slot float state (``tf[slot, X]``)
TF_LAST_T = 0
TF_TOKENS = 1
TF_TOKENS_T = 2
TF_EXPECTED = 3
TF_PERIOD = 4
TF_CAP = 5
TF_PEND_T = 6
TF_PEND_0 = 7  # current A / temperature degC
TF_PEND_1 = 8  # speed rad/s
TF_PEND_2 = 9  # voltage V
N_TF = 10

# per-slot integer state (``ti[slot, X]``)
TI_READY = 0  # the slot's state is steady (see load)
TI_LAST = 1  # last accepted counter (checker and stream agree on it when ready)
TI_RECEIVED = 2
TI_OK = 3  # OK verdicts the kernel gave (added to the counts on store)
TI_PENDING = 4  # a sample is pending
TI_PEND_FRAME = 5  # the batch row of the pending sample, -1: from before this batch
TI_LAST_FRAME = 6  # the batch row of the last accepted frame, -1: from before this batch
#: a slot's frame row kept from an earlier batch (BatchFrontEnd.carry), not yet stored
CARRIED = -2
TI_WHEEL_OK = 7  # the wheel's stream and conflict alarm are quiet
TI_MISSING = 8  # bit k: counter k was skipped lately (the stream track's ``missing``)
#: steps in the slot's period learning (the stream track's ``steps``), -1: not learning
TI_STEPS = 9
N_TI = 10


@_njit
def _steady_kernel(start, t, ident, simple, data, g, tf, ti, steps, last_anomaly_t, slot_of,
                   crc_table, crc_after_id, ev_kind, ev_row, ev_slot, ev_t, ev_v, n_ev):
    """Judge rows ``start..`` of the batch while they are steady (module docstring); return
    ``(the first row that is not, events written)``."""
    n = t.shape[0]
    i = start
    while i < n:
        t_s = t[i]
        ident_i = ident[i]
        if not simple[i] or ident_i < 0 or ident_i >= 0x800 or not math.isfinite(t_s):
            return i, n_ev
        j = slot_of[ident_i]
        if j < 0 or ti[j, TI_READY] == 0 or ti[j, TI_WHEEL_OK] == 0:
            return i, n_ev
        thermal = j >= 4
        # checker: CRC, reserved bits, MotorThermal padding, the counter one on
        reg = crc_after_id[ident_i]
        for b in range(7):
            reg = crc_table[reg ^ data[i, b]]
        if (data[i, 7] != (reg ^ np.int64(g[G_CRC_XOR]))
                or (data[i, 6] & np.int64(g[G_RESERVED_MASK])) != 0):
            return i, n_ev
        if thermal and (data[i, 2] | data[i, 3] | data[i, 4] | data[i, 5]) != 0:
            return i, n_ev
        modulus = np.int64(g[G_MODULUS])
        counter = data[i, 6] % modulus
        if (counter - ti[j, TI_LAST]) % modulus != 1:
            return i, n_ev
        # stream: the counter against the clock
        period = tf[j, TF_PERIOD]
        last_t = tf[j, TF_LAST_T]
        k = (t_s - last_t) / period
        if k < g[G_UNVERIFIABLE] and 1.0 > k + g[G_AHEAD_TOL]:
            return i, n_ev
        # the token bucket
        tokens = tf[j, TF_TOKENS]
        tokens_t = tf[j, TF_TOKENS_T]
        cap = tf[j, TF_CAP]
        if t_s > tokens_t:
            tokens += (t_s - tokens_t) / period * g[G_RATE_MARGIN]
            if not tokens < cap:
                tokens = cap
            tokens_t = t_s
        tokens -= 1.0
        if tokens < 0.0:
            return i, n_ev
        # the sample, decoded as the checker decodes it, and its plausibility
        if thermal:
            raw = np.int64(data[i, 0]) | (np.int64(data[i, 1]) << 8)
            if raw >= 32768:
                raw -= 65536
            v0 = raw * g[G_TEMPERATURE_BIT]
            v1 = 0.0
            v2 = 0.0
            if not (g[G_TEMP_LO] <= v0 <= g[G_TEMP_HI]):
                return i, n_ev
        else:
            raw0 = np.int64(data[i, 0]) | (np.int64(data[i, 1]) << 8)
            raw1 = np.int64(data[i, 2]) | (np.int64(data[i, 3]) << 8)
            raw2 = np.int64(data[i, 4]) | (np.int64(data[i, 5]) << 8)
            if raw0 >= 32768:
                raw0 -= 65536
            if raw1 >= 32768:
                raw1 -= 65536
            if raw2 >= 32768:
                raw2 -= 65536
            v0 = raw0 * g[G_CURRENT_BIT]
            v1 = raw1 * g[G_SPEED_BIT]
            v2 = raw2 * g[G_VOLTAGE_BIT]
            v_abs = abs(v2)
            w_abs = abs(v1)
            if not v_abs <= g[G_V_MAX] or not w_abs <= g[G_W_MAX]:
                return i, n_ev
            i_max = g[G_I_SCALE] * (v_abs + g[G_KE_HI] * w_abs) + g[G_I_FLOOR]
            if not abs(v0) <= i_max:
                return i, n_ev
        # the wheel not held: no anomaly within hold_s
        if not (t_s - last_anomaly_t[j % 4] >= g[G_HOLD_S]):
            return i, n_ev
        # the period being learnt (StreamMonitor._learn_period: a counter one on is a step of
        # dt); the step that completes the window, where it is adopted or not, is the objects'
        n_steps = ti[j, TI_STEPS]
        if n_steps >= 0 and t_s - last_t > 0.0:
            if n_steps + 1 >= g[G_LEARN_STEPS]:
                return i, n_ev
            steps[j, n_steps] = t_s - last_t
            ti[j, TI_STEPS] = n_steps + 1
        # steady: commit (checker OK, stream accept, release the pending sample)
        ti[j, TI_LAST] = counter
        ti[j, TI_OK] += 1
        # (StreamMonitor._accept: a counter one on skips none, and is no longer missing)
        ti[j, TI_MISSING] &= ~(np.int64(1) << counter)
        tf[j, TF_TOKENS] = tokens
        tf[j, TF_TOKENS_T] = tokens_t
        if t_s > last_t:
            tf[j, TF_EXPECTED] += (t_s - last_t) / period
            tf[j, TF_LAST_T] = t_s
        ti[j, TI_RECEIVED] += 1
        ti[j, TI_LAST_FRAME] = i
        if ti[j, TI_PENDING] != 0:
            ev_kind[n_ev] = EV_THERMAL if thermal else EV_MOTOR
            ev_row[n_ev] = i
            ev_slot[n_ev] = j
            ev_t[n_ev] = tf[j, TF_PEND_T]
            ev_v[n_ev, 0] = tf[j, TF_PEND_0]
            ev_v[n_ev, 1] = tf[j, TF_PEND_1]
            ev_v[n_ev, 2] = tf[j, TF_PEND_2]
            n_ev += 1
        ti[j, TI_PENDING] = 1
        ti[j, TI_PEND_FRAME] = i
        tf[j, TF_PEND_T] = t_s
        tf[j, TF_PEND_0] = v0
        tf[j, TF_PEND_1] = v1
        tf[j, TF_PEND_2] = v2
        # the pipeline: first and last frame time, the loss watch's tick
        if math.isnan(g[G_FIRST_T]):
            g[G_FIRST_T] = t_s
        if math.isnan(g[G_LAST_T]) or t_s > g[G_LAST_T]:
            g[G_LAST_T] = t_s
        if t_s >= g[G_NEXT_TICK]:
            ev_kind[n_ev] = EV_TICK
            ev_row[n_ev] = i
            ev_slot[n_ev] = -1
            ev_t[n_ev] = t_s
            n_ev += 1
            g[G_NEXT_TICK] = t_s + g[G_TICK_PERIOD]
        i += 1
    return i, n_ev


@_njit
def _carry_kernel(ti, data, carried):
    """BatchFrontEnd.carry: copy the rows the slots point at, and mark them CARRIED. (A slot's
    pending sample is the frame it accepted last: the kernel points both at the same row.)"""
    for j in range(ti.shape[0]):
        row = ti[j, TI_LAST_FRAME]
        if row >= 0:
            for b in range(8):
                carried[j, b] = data[row, b]
            ti[j, TI_LAST_FRAME] = CARRIED
        if ti[j, TI_PEND_FRAME] >= 0:
            ti[j, TI_PEND_FRAME] = CARRIED


class BatchFrontEnd:
    """The kernel's state for one :class:`MonitorPipeline`, loaded from and stored into the
    pipeline's checker, stream judge and FDI objects around each stretch of steady rows."""

    def __init__(self, pipeline: MonitorPipeline, tick_period_s: float) -> None:
        self.p = pipeline
        # (The objects themselves: the pipeline's properties of the same names would first
        # write the kernel's state into them.)
        self.streams = pipeline._streams
        self.checker = pipeline._checker
        self.fdi = pipeline._fdi
        self.counts = pipeline._counts
        self.g = np.zeros(N_G)
        self.tf = np.zeros((N_SLOTS, N_TF))
        self.ti = np.zeros((N_SLOTS, N_TI), dtype=np.int64)
        self.steps = np.zeros((N_SLOTS, LEARN_STEPS))  # the learning slots' steps (TI_STEPS)
        self.last_anomaly_t = np.zeros(4)
        streams = self.streams
        cfg = streams.config
        plaus = streams._plausible
        g = self.g
        g[G_TICK_PERIOD] = tick_period_s
        g[G_UNVERIFIABLE] = cfg.unverifiable_periods
        g[G_AHEAD_TOL] = cfg.ahead_tolerance
        g[G_RATE_MARGIN] = cfg.rate_margin
        g[G_HOLD_S] = cfg.hold_s
        g[G_V_MAX] = plaus._v_max
        g[G_W_MAX] = plaus._w_max
        g[G_KE_HI] = plaus._ke_hi
        g[G_I_SCALE] = plaus._i_scale
        g[G_I_FLOOR] = plaus._i_floor
        g[G_TEMP_LO] = plaus._temp_lo
        g[G_TEMP_HI] = plaus._temp_hi
        # (Passed, not read as globals: numba's disk cache would keep another module's old
        # values.)
        g[G_CRC_XOR] = CRC8_XOR_OUT
        g[G_CURRENT_BIT] = CURRENT_A_PER_BIT
        g[G_SPEED_BIT] = SPEED_RAD_S_PER_BIT
        g[G_VOLTAGE_BIT] = VOLTAGE_V_PER_BIT
        g[G_TEMPERATURE_BIT] = TEMPERATURE_C_PER_BIT
        g[G_RESERVED_MASK] = RESERVED_MASK_BYTE6
        g[G_MODULUS] = COUNTER_MODULUS
        g[G_LEARN_STEPS] = LEARN_STEPS
        # (The counter is the low nibble of byte 6: the modulus is 16, and a byte modulo 16
        # is its low nibble.)
        assert COUNTER_MODULUS == 16 and RESERVED_MASK_BYTE6 == 0xF0
        self._events: tuple[Any, ...] | None = None
        self._rows_f: list[list[float]] = [[0.0] * N_TF for _ in range(N_SLOTS)]
        self._rows_i: list[list[int]] = [[0] * N_TI for _ in range(N_SLOTS)]
        # the frames of the slots' rows that are CARRIED (see carry)
        self._carried = np.zeros((N_SLOTS, 8), dtype=np.uint8)

    # -- state in and out ----------------------------------------------------------------

    def load(self) -> None:
        """Read the objects' state into the arrays."""
        self.load_tracks()
        self.load_pipeline()

    @staticmethod
    def slot_of(ident: int) -> int:
        """The slot of a wheel's MotorTelemetry or MotorThermal identifier."""
        return int(_SLOT_OF[ident])

    def period_key(self) -> tuple[Any, ...]:
        """What the slots' periods follow (EmulatorStatus frames move it)."""
        streams = self.streams
        return (streams._rate_hz, streams._motor_period_s, streams._time_scale)

    def load_tracks(self, only: int | None = None) -> None:
        """The checker's and stream judge's state of the slots; which slots are steady.

        ``only``: the one slot whose frame the objects have just judged (a frame judges its
        own identifier's checker and stream track, and its wheel's stream state); the other
        slots' rows stand, but for their wheel's state (``TI_WHEEL_OK``), which is read for
        every slot."""
        streams = self.streams
        checker_streams = self.checker._streams
        fdi = self.fdi
        from ground_station.fdi import _IDLE

        rate_known = streams._rate_hz is not None
        cfg = streams.config
        wheel_ok = []
        anomaly_t = []
        for w in range(1, 5):
            ws = streams._wheels[w]
            anomaly_t.append(ws.last_anomaly_t)
            wheel_ok.append(int(not ws.alarmed and not ws.anomalies
                                and fdi._conflict[w].phase is _IDLE and not fdi._wheels[w].held))
        self.last_anomaly_t[:] = anomaly_t
        # (Each slot's rows built as lists and written at once: a numpy element written
        # alone costs about as much as the whole row.)
        rows_f = self._rows_f
        rows_i = self._rows_i
        if only is not None:
            self.ti[:, TI_WHEEL_OK] = wheel_ok + wheel_ok  # (slots 0-3 and 4-7: wheels 1-4)
        for j, ident in enumerate(SLOT_IDS):
            if only is not None and j != only:
                continue
            track = streams._tracks[ident]
            cs = checker_streams[ident]
            thermal = j >= 4
            row_i = rows_i[j]
            row_i[TI_WHEEL_OK] = wheel_ok[j % 4]
            last = cs.last
            ready = (last is not None and cs.candidate is None and cs.run == 0
                     and track.last_counter == last and track.tokens is not None
                     and track.first_t is not None)
            if not ready:
                row_i[TI_READY] = 0
                continue
            # (Neither the rate nor a learnt period: the period is being learnt. With the rate
            # known the objects go on learning, and the kernel does not: see the docstring.)
            learning = not (thermal or rate_known or track.learnt_period_s is not None)
            row_i[TI_STEPS] = len(track.steps) if learning else -1
            if learning and track.steps:
                self.steps[j, :len(track.steps)] = track.steps
            if thermal:
                period = THERMAL_CYCLE_S * streams._time_scale
            elif streams._rate_hz is None and track.learnt_period_s is not None:
                period = track.learnt_period_s
            else:
                period = streams._motor_period_s
            pending = track.pending
            row_i[TI_READY] = 1
            row_i[TI_LAST] = cast(int, last)
            row_i[TI_RECEIVED] = row_i[TI_OK] = 0
            row_i[TI_PENDING] = int(pending is not None)
            row_i[TI_PEND_FRAME] = row_i[TI_LAST_FRAME] = -1
            mask = 0
            for k in track.missing:
                mask |= 1 << k
            row_i[TI_MISSING] = mask
            row_f = rows_f[j]
            row_f[TF_LAST_T] = track.last_t
            row_f[TF_TOKENS] = cast(float, track.tokens)
            row_f[TF_TOKENS_T] = track.tokens_t
            row_f[TF_EXPECTED] = track.expected
            row_f[TF_PERIOD] = period
            row_f[TF_CAP] = cfg.burst_s / period + cfg.burst_slack
            if pending is not None:
                row_f[TF_PEND_T] = track.pending_t
                if isinstance(pending, ThermalSample):
                    row_f[TF_PEND_0] = pending.temperature_c
                    row_f[TF_PEND_1] = row_f[TF_PEND_2] = 0.0
                else:
                    row_f[TF_PEND_0] = pending.current_a
                    row_f[TF_PEND_1] = pending.speed_rad_s
                    row_f[TF_PEND_2] = pending.voltage_v
        if only is None:
            self.tf[:] = rows_f
            self.ti[:] = rows_i
        else:
            self.tf[only] = rows_f[only]
            self.ti[only] = rows_i[only]

    def load_pipeline(self) -> None:
        p = self.p
        g = self.g
        g[G_NEXT_TICK] = p._next_tick_s
        g[G_FIRST_T] = math.nan if p.first_frame_t_s is None else p.first_frame_t_s
        g[G_LAST_T] = math.nan if p.last_frame_t_s is None else p.last_frame_t_s

    def carry(self, data: npt.NDArray[np.uint8]) -> None:
        """Keep the batch rows the slots' state points at (the last accepted frame, the
        pending sample's): the next batch goes on from these arrays, and its rows are others."""
        _carry_kernel(self.ti, data, self._carried)

    def store_carried(self, ok_position: int) -> None:
        """:meth:`store_tracks` after :meth:`carry` (every row in hand is a carried one)."""
        self.store_tracks(self._carried, ok_position)

    def store_tracks(self, data: npt.NDArray[np.uint8], ok_position: int) -> None:
        ti = self.ti
        moved = np.flatnonzero((ti[:, TI_READY] != 0) & (ti[:, TI_OK] != 0)).tolist()
        if not moved:
            return
        streams = self.streams
        checker_streams = self.checker._streams
        verdicts = self.counts.verdicts
        rows_f = self.tf.tolist()
        rows_i = ti.tolist()
        for j in moved:
            ident = SLOT_IDS[j]
            row_f, row_i = rows_f[j], rows_i[j]
            ok = row_i[TI_OK]
            cs = checker_streams[ident]
            track = streams._tracks[ident]
            cs.last = track.last_counter = row_i[TI_LAST]
            cs.counts[ok_position] += ok
            verdicts[(j % 4) + 1]["ok"] += ok
            track.last_t = row_f[TF_LAST_T]
            track.tokens = row_f[TF_TOKENS]
            track.tokens_t = row_f[TF_TOKENS_T]
            track.expected = row_f[TF_EXPECTED]
            track.received += row_i[TI_RECEIVED]
            n_steps = row_i[TI_STEPS]
            if n_steps > len(track.steps):
                track.steps = self.steps[j, :n_steps].tolist()
            if track.missing:
                mask = row_i[TI_MISSING]
                for k in [k for k in track.missing if not (mask >> k) & 1]:
                    del track.missing[k]
            row = row_i[TI_LAST_FRAME]
            last_frame = self._carried[j] if row == CARRIED else data[row, :8]
            track.last_frame = last_frame.tobytes()
            row = row_i[TI_PEND_FRAME]
            if row != -1:
                pending = self._carried[j] if row == CARRIED else data[row, :8]
                track.pending = cast("MotorSample | ThermalSample",
                                     cs.decode(pending.tobytes()))
                track.pending_t = row_f[TF_PEND_T]
        ti[moved, TI_OK] = 0
        ti[moved, TI_RECEIVED] = 0
        ti[moved, TI_PEND_FRAME] = -1
        ti[moved, TI_LAST_FRAME] = -1

    def store_pipeline(self) -> None:
        p = self.p
        g = self.g
        p._next_tick_s = float(g[G_NEXT_TICK])
        p.first_frame_t_s = None if math.isnan(g[G_FIRST_T]) else float(g[G_FIRST_T])
        p.last_frame_t_s = None if math.isnan(g[G_LAST_T]) else float(g[G_LAST_T])

    def events(self, n: int) -> tuple[Any, ...]:
        """Event buffers for a batch of ``n`` rows (at most a release and a tick per row)."""
        if self._events is None or self._events[0].shape[0] < 2 * n + 1:
            size = 2 * n + 1
            self._events = (np.zeros(size, dtype=np.int64), np.zeros(size, dtype=np.int64),
                            np.zeros(size, dtype=np.int64), np.zeros(size),
                            np.zeros((size, 3)))
        return self._events

    def run(self, start: int, t: npt.NDArray[np.float64], ident: npt.NDArray[np.int64],
            simple: npt.NDArray[np.bool_], data: npt.NDArray[np.uint8],
            events: tuple[Any, ...]) -> tuple[int, int]:
        ev_kind, ev_row, ev_slot, ev_t, ev_v = events
        stop, n_ev = _steady_kernel(start, t, ident, simple, data, self.g, self.tf, self.ti,
                                    self.steps, self.last_anomaly_t, _SLOT_OF, _CRC_TABLE,
                                    _CRC_AFTER_ID,
                                    ev_kind, ev_row, ev_slot, ev_t, ev_v, 0)
        return int(stop), int(n_ev)
