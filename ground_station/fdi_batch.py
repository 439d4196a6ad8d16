"""The FDI's quiet path for a batch of released samples and ticks, as one compiled loop.

:mod:`ground_station.frontend` turns a batch of frames into *events*: samples released to a
wheel's diagnosis, and the loss watch's ticks. Most of them find the wheel *quiet*: no short
open or starting, no loss or corruption alarm, the estimate inside its band, no episode
under way, and the sample not ending an estimator block. For those, :meth:`RoverFdi.on_sample
<ground_station.fdi.RoverFdi.on_sample>` and :meth:`~ground_station.fdi.RoverFdi.on_tick` do
the same few things every time: move the lifecycles' clocks, decay the corrupt-frame rates,
step the detector (the same compiled ``_sample`` of :mod:`ground_station.detector_bank`, on the
same state arrays), keep the recent samples (:class:`~ground_station.fdi.RecentStore`, the
same arrays) and add the sample to the estimator's block. :func:`_fdi_kernel` does exactly
that, and stops at the first event that is not quiet:

* a sample of a wheel that is not quiet, or that comes too late: :meth:`RoverFdi.on_sample`
  takes it whole;
* a quiet sample that ends an estimator block: the kernel has done all but the block, and
  :meth:`RoverFdi._from_estimator <ground_station.fdi.RoverFdi._from_estimator>` does the rest.
  While the wheel's nominal hold cannot be reached by the blocks it leaves (fewer than
  ``nominal_hold_blocks`` in a row outside the band, so each ends in the quiet path), the
  kernel does not stop there: it keeps the block as it was, the temperature and the
  detector's verdict, goes on, and :meth:`FdiBatch.finish_deferred` runs those block ends in
  order at its next stop, before anything else reads the objects;
* a sample after which the detector names a model or the change test fires: the kernel has
  done what ``on_sample`` does up to the detector, and
  :meth:`RoverFdi._after_detector <ground_station.fdi.RoverFdi._after_detector>` does the rest;
* a tick that finds a wheel silent or a corrupt-frame rate active: :meth:`RoverFdi.on_tick`.

Around each of those, the state the kernel keeps (:class:`FdiBatch`) is written back into the
FDI's objects and read again after, so the FDI's Python stays the one definition of the
diagnosis and the kernel is its quiet path. ``tests/ground_station/test_frontend.py`` checks
that a batch gives the same alerts and the same FDI state as frame by frame.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

# The kernel lives beside the detector's (numba's disk cache follows the file a function is
# in, not the functions it calls: in another module it would keep an old detector).
from ground_station.detector_bank import (
    D_BLOCK,
    D_EVENT,
    D_HAS_PREV,
    D_N,
    D_TEMP,
    D_TEMP_SET,
    D_VERDICT,
    EV_MOTOR,
    EV_THERMAL,
    EV_TICK,
    G_CORRUPT_FRACTION,
    G_CORRUPT_HZ,
    G_DEFERRED,
    G_HORIZON,
    G_LOST_AFTER,
    G_MAX_LATE,
    G_RECENT_MIN,
    G_ROVER_BAD,
    G_ROVER_CLOCK,
    G_ROVER_GOOD,
    G_ROVER_OK,
    G_ROVER_RATE_T,
    G_T,
    G_TAU,
    I_BLOCK_MIN,
    I_CHANNEL,
    I_DEFER_LEFT,
    I_DIRTY,
    I_FRAMES,
    I_HAS_PREV,
    I_HAS_T_LAST,
    I_MOVED,
    I_N,
    I_QUIET,
    I_STEADY,
    I_TEMP_KNOWN,
    I_TEMP_SET,
    I_TICK_OK,
    N_BLOCK,
    N_DEFERRED,
    N_FDI_G,
    N_FDI_I,
    N_FDI_W,
    N_VERDICT,
    STOP_AFTER_DETECTOR,
    STOP_BLOCK,
    STOP_END,
    STOP_ERROR,
    STOP_FULL,
    STOP_SAMPLE,
    STOP_THERMAL,
    STOP_TICK,
    W_BAD,
    W_BLOCK_END,
    W_CORRUPT_CLOCK,
    W_DI,
    W_DW,
    W_GOOD,
    W_I,
    W_LOST_CLOCK,
    W_PREV_I,
    W_PREV_W,
    W_QI,
    W_QW,
    W_RATE_T,
    W_SHORT_CLOCK,
    W_SI,
    W_SV,
    W_SW,
    W_T0,
    W_T_LAST,
    W_TEMP,
    W_V,
    W_W,
    _fdi_kernel,
    _make_verdict,
)

__all__ = ["EV_MOTOR", "EV_THERMAL", "EV_TICK", "STOP_AFTER_DETECTOR", "STOP_BLOCK", "STOP_END",
           "STOP_ERROR", "STOP_FULL", "STOP_SAMPLE", "STOP_THERMAL", "STOP_TICK", "FdiBatch"]

if TYPE_CHECKING:
    from ground_station.fdi import RoverFdi
    from protocols.alerts import AlertRecord

def _set_block(est: Any, n: int, block: list[float], has_prev: Any) -> None:
    """The estimator block of :class:`~ground_station.estimator.MotorEstimator` ``est``: its
    sample count and the values of ``W_T0..W_PREV_W`` in their order (``has_prev``: whether
    the previous sample's current is one)."""
    t0, si, sw, sv, di, dw, q_i, q_w, prev_i, prev_w = block
    est._n = n
    est._t0 = t0
    est._si, est._sw, est._sv = si, sw, sv
    est._di, est._dw = di, dw
    est._q_i, est._q_w = q_i, q_w
    est._prev_i = prev_i if has_prev else None
    est._prev_w = prev_w


class FdiBatch:
    """The kernel's state for one :class:`~ground_station.fdi.RoverFdi`, read from and
    written into its objects around every event the kernel leaves to them."""

    def __init__(self, fdi: RoverFdi) -> None:
        from ground_station.fdi import _RECENT_MIN, WHEELS

        self.fdi = fdi
        self.wheels = [fdi._wheels[w] for w in WHEELS]
        cfg = fdi.config
        self.g = np.zeros(N_FDI_G)
        self.fw = np.zeros((4, N_FDI_W))
        self.iw = np.zeros((4, N_FDI_I), dtype=np.int64)
        g = self.g
        g[G_MAX_LATE] = fdi._max_late_s
        g[G_LOST_AFTER] = fdi._lost_after_s
        g[G_TAU] = cfg.corrupt_window_s
        g[G_CORRUPT_HZ] = fdi._corrupt_rate_hz
        g[G_CORRUPT_FRACTION] = fdi._corrupt_fraction
        g[G_HORIZON] = fdi._recent_horizon_s
        g[G_RECENT_MIN] = _RECENT_MIN
        self._hold_blocks = fdi._nominal_hold_blocks
        #: block ends the kernel left for later (:meth:`finish_deferred`): each wheel at most
        #: ``nominal_hold_blocks - 1`` between two of its readings
        self.deferred = np.zeros((4 * max(self._hold_blocks - 1, 1), N_DEFERRED))
        self._row_f = [0.0] * N_FDI_W
        self._row_i = [0] * N_FDI_I
        for ws in self.wheels:
            # (Every wheel's rate decays with the same window; the kernel keeps one.)
            assert ws.rate.tau_s == cfg.corrupt_window_s
        assert fdi._rover_rate.tau_s == cfg.corrupt_window_s

    # -- state in and out ----------------------------------------------------------------

    def load(self) -> None:
        for w in range(4):
            self.load_wheel(w)
        self.load_global()

    def store(self) -> None:
        for w in range(4):
            self.store_wheel(w)
        self.store_global()

    def load_global(self) -> None:
        fdi = self.fdi
        g = self.g
        g[G_T] = math.nan if fdi._t is None else fdi._t
        rate = fdi._rover_rate
        g[G_ROVER_RATE_T] = rate.t_s
        g[G_ROVER_GOOD] = rate.good
        g[G_ROVER_BAD] = rate.bad
        life = fdi._rover_corrupt
        g[G_ROVER_CLOCK] = life.clock_s
        g[G_ROVER_OK] = 1.0 if (rate.t_s == -math.inf or life.quiet) else 0.0

    def store_global(self) -> None:
        fdi = self.fdi
        g = self.g
        fdi._t = None if math.isnan(g[G_T]) else float(g[G_T])
        rate = fdi._rover_rate
        rate.t_s = float(g[G_ROVER_RATE_T])
        rate.good = float(g[G_ROVER_GOOD])
        rate.bad = float(g[G_ROVER_BAD])
        fdi._rover_corrupt.clock_s = float(g[G_ROVER_CLOCK])

    def load_wheel(self, w: int) -> None:
        ws = self.wheels[w]
        # (The rows built as lists and written at once: a numpy element written alone costs
        # about as much as the whole row.)
        fw = self._row_f
        iw = self._row_i
        est = ws.estimator
        t_last = ws.t_last
        rate = ws.rate
        lost, short, corrupt = ws.lost, ws.short, ws.corrupt
        iw[I_HAS_T_LAST] = int(t_last is not None)
        fw[W_T_LAST] = t_last if t_last is not None else math.nan
        fw[W_RATE_T] = rate.t_s
        fw[W_GOOD] = rate.good
        fw[W_BAD] = rate.bad
        fw[W_LOST_CLOCK] = lost.clock_s
        fw[W_SHORT_CLOCK] = short.clock_s
        fw[W_CORRUPT_CLOCK] = corrupt.clock_s
        iw[I_TICK_OK] = int((t_last is None or lost.quiet)
                            and (rate.t_s == -math.inf or corrupt.quiet))
        iw[I_STEADY] = int(t_last is not None and not ws.silent and lost.quiet and short.quiet
                           and not ws.changed and not ws.tracker.samples
                           and (ws.nominal_run < self._hold_blocks or ws.assessment is None))
        iw[I_FRAMES] = iw[I_QUIET] = iw[I_DIRTY] = iw[I_MOVED] = iw[I_TEMP_SET] = 0
        iw[I_TEMP_KNOWN] = int(ws.temperature_c is not None)
        iw[I_DEFER_LEFT] = max(self._hold_blocks - 1 - ws.nominal_run, 0)
        iw[I_CHANNEL] = ws.detector.channel
        iw[I_N] = est._n
        iw[I_BLOCK_MIN] = est._block_min_samples
        fw[W_BLOCK_END] = est._block_end_s
        fw[W_T0] = est._t0
        fw[W_SI] = est._si
        fw[W_SW] = est._sw
        fw[W_SV] = est._sv
        fw[W_DI] = est._di
        fw[W_DW] = est._dw
        fw[W_QI] = est._q_i
        fw[W_QW] = est._q_w
        prev_i = est._prev_i
        iw[I_HAS_PREV] = int(prev_i is not None)
        fw[W_PREV_I] = prev_i if prev_i is not None else 0.0
        fw[W_PREV_W] = est._prev_w
        self.fw[w] = fw
        self.iw[w] = iw

    def store_wheel(self, w: int) -> None:
        iw_row = self.iw[w]
        if not iw_row[I_DIRTY]:
            return
        iw = iw_row.tolist()
        ws = self.wheels[w]
        fw = self.fw[w].tolist()
        fdi = self.fdi
        fdi.bank._cache[ws.detector.channel] = None  # the kernel stepped its state
        ws.frames += iw[I_FRAMES]
        rate = ws.rate
        rate.t_s, rate.good, rate.bad = fw[W_RATE_T], fw[W_GOOD], fw[W_BAD]
        ws.lost.clock_s = fw[W_LOST_CLOCK]
        ws.short.clock_s = fw[W_SHORT_CLOCK]
        ws.corrupt.clock_s = fw[W_CORRUPT_CLOCK]
        if iw[I_TEMP_SET]:
            # (RoverFdi.on_temperature with the temperature known: MotorEstimator.set_temperature
            # then only takes the value)
            ws.temperature_c = ws.estimator._temperature_c = fw[W_TEMP]
        if iw[I_MOVED]:
            ws.t_last = fw[W_T_LAST]
            ws.values = (fw[W_I], fw[W_W], fw[W_V])
        if iw[I_QUIET]:
            _set_block(ws.estimator, iw[I_N], fw[W_T0:W_PREV_W + 1], iw[I_HAS_PREV])
            # the quiet judgement's conclusions (RoverFdi._after_detector, its short path)
            ws.last_nominal = None
            ws.model = None
            ws.ratio = None
            ws.ratio_sigma = None
            ws.pattern = ws.duty = None
        iw_row[I_FRAMES] = iw_row[I_QUIET] = iw_row[I_DIRTY] = iw_row[I_MOVED] = 0
        iw_row[I_TEMP_SET] = 0

    def run(self, e: int, n_ev: int, events: tuple[Any, ...]) -> tuple[int, int, int]:
        ev_kind, _, ev_slot, ev_t, ev_v = events
        bank = self.fdi.bank
        store = self.fdi.recent  # (room reserved by the caller, RecentStore.reserve)
        stop, why, outcome = _fdi_kernel(e, n_ev, ev_kind, ev_slot, ev_t, ev_v, self.g,
                                         self.fw, self.iw, bank._params, bank._state,
                                         bank._hist, store.buf, store.hc, self.deferred)
        return int(stop), int(why), int(outcome)

    def finish_deferred(self, events: tuple[Any, ...]) -> list[AlertRecord]:
        """The block ends the kernel left for later (``G_DEFERRED``), in their order: each one
        :meth:`RoverFdi._from_estimator <ground_station.fdi.RoverFdi._from_estimator>` from the
        estimator's block as it was before the event's sample, with the temperature and the
        detector's verdict of then. Called before anything else reads the FDI's objects.

        A wheel's block ends are left only while ``nominal_run`` plus their number stays
        below ``nominal_hold_blocks`` (``I_DEFER_LEFT``), so each ends in the quiet path,
        whatever its assessment: the kernel's own state after it (the cleared block, the
        lifecycle's clock, the quiet conclusions) is what that path leaves, and nothing the
        kernel reads depends on the assessment. Only the objects the block ends alone move
        (the estimate, the assessment, the drift and fall) are moved here."""
        k = int(self.g[G_DEFERRED])
        if not k:
            return []
        self.g[G_DEFERRED] = 0.0
        _, _, ev_slot, ev_t, ev_v = events
        fdi = self.fdi
        wheels = self.wheels
        out: list[AlertRecord] = []
        seen = 0
        for row in self.deferred[:k].tolist():
            e = int(row[D_EVENT])
            w = int(ev_slot[e])
            seen |= 1 << w
            ws = wheels[w]
            est = ws.estimator
            _set_block(est, int(row[D_N]), row[D_BLOCK:D_BLOCK + N_BLOCK], row[D_HAS_PREV])
            if row[D_TEMP_SET]:
                est._temperature_c = row[D_TEMP]
            verdict = _make_verdict(row[D_VERDICT:D_VERDICT + N_VERDICT])
            v0, v1, v2 = ev_v[e].tolist()
            alerts = fdi._from_estimator(ws, float(ev_t[e]), v0, v1, v2, verdict, False, [])
            if alerts:
                out += alerts
        iw = self.iw
        hold = self._hold_blocks
        for w in range(4):
            if seen >> w & 1:
                iw[w, I_DEFER_LEFT] = max(hold - 1 - wheels[w].nominal_run, 0)
        return out
