"""Scoring of one campaign run from what a ground station would have said: alert records.

Pure functions, no simulation: a run is judged only from its
:class:`~protocols.alerts.AlertRecord` transitions (for the default detector) or its
fixed-threshold alarms (for the paper's baseline, turned into the same records), against the
ground truth of the shorts that were injected (:class:`~rover_hil.results.FaultTruth`).

Definitions (the evaluation report repeats them). "Short records" are ``short_circuit``
records; only those on the truth's wheel between its onset and the end of the window count
for it.

* **detected**: a CONFIRMED record; **delay** = the *first* CONFIRMED record's ``t`` minus
  the reference (the onset, or the first motion / the monitor's start when later). For a
  ramped or growing short the onset is the start of the growth (delta = 0);
* **first-alert delay**: the same for the first record of any state but CLEARED;
* **isolation**: the first CONFIRMED short after the onset, on any wheel, is on a faulted wheel;
* **model right**: the first CONFIRMED record's model; **within 1 s**: detected by
  reference + 1 s with the right model;
* **ratio error at alert**: ``|ratio - delta(t)|`` of the first CONFIRMED record, with the
  shorted delta acting at that time (for an intermittent short the delta while in contact);
  **final**: against the final delta;
* **last ratio**: the latest short record in the window that carries a delta (a detector may
  re-emit a CONFIRMED record as its estimate moves); its error is against the shorted delta at
  the end of the window;
* **intermittent flagged**: a short record on the wheel whose ``detail`` contains the word
  ``intermittent`` (or whose ``intermittent`` field is true);
* **checkpoints** (growing shorts): at each checkpoint the latest record's delta against the
  truth; **in time**: confirmed by the truth's deadline;
* **false alarm**: a CONFIRMED short on a wheel without a fault, or on a faulted wheel before
  its onset, while the monitor listens; a CONFIRMED record re-emitted with a new estimate (no
  SUSPECTED or CLEARED record of the wheel since the last CONFIRMED one) is the same alarm.
  Exposure: the healthy wheel time;
* **passed**, per family: abrupt / ramped: detected; power-on and late start: confirmed within
  5 s of the reference, right model, first delta within +-0.05; growing: confirmed in time and
  every checkpoint within +-0.05; intermittent: confirmed, flagged intermittent, first delta
  within +-0.05 of the shorted value; two faults: both wheels confirmed with the right model and
  delta within +-0.05;
* **baseline alarm**: the paper's fixed threshold has no lifecycle; it raises at most one
  alarm per wheel per time bin in which its residual crosses the threshold
  (:func:`first_in_bins`), scored like a CONFIRMED record;
* **telemetry-lost misfire**: a ``telemetry_lost`` SUSPECTED record that does not fall within a
  silence that was injected on that wheel (plus a tolerance).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import numpy as np
import numpy.typing as npt

from protocols.alerts import AlertKind, AlertRecord, AlertState
from rover_hil.results import (
    Checkpoint,
    DetectionScore,
    Family,
    FaultTruth,
    LostScore,
    RunResult,
    RunScore,
    Silence,
)

__all__ = ["FaultTruth", "Silence", "DetectionScore", "LostScore"]

BoolArray = npt.NDArray[np.bool_]
FloatArray = npt.NDArray[np.float64]

#: A confirmed alert this close after the reference counts as "within 1 s" (A/B accuracy).
EARLY_MODEL_S = 1.0
#: The delta tolerance of every target (absolute shorted fraction).
RATIO_TOLERANCE = 0.05
#: Timestamps are float seconds; a record at onset - 1e-9 is at the onset.
_EPS_S = 1e-9


def _shorts(alerts: Iterable[AlertRecord], state: AlertState | None = None) -> list[AlertRecord]:
    return sorted((a for a in alerts if a.kind is AlertKind.SHORT_CIRCUIT
                   and (state is None or a.state is state)), key=lambda a: (a.t, a.seq))


def _truths(truth: FaultTruth | Sequence[FaultTruth] | None) -> tuple[FaultTruth, ...]:
    if truth is None:
        return ()
    if isinstance(truth, FaultTruth):
        return (truth,)
    return tuple(truth)


def is_false_alarm(record: AlertRecord,
                   truth: FaultTruth | Sequence[FaultTruth] | None) -> bool:
    """A CONFIRMED short that belongs to no injected short."""
    if record.kind is not AlertKind.SHORT_CIRCUIT or record.state is not AlertState.CONFIRMED:
        return False
    for f in _truths(truth):
        if record.wheel == f.wheel and record.t >= f.onset_s - _EPS_S:
            return False
    return True


def count_false_alarms(alerts: Iterable[AlertRecord],
                       truth: FaultTruth | Sequence[FaultTruth] | None = None,
                       merge_reemitted: bool = True) -> int:
    """Number of false alarms: CONFIRMED shorts on healthy wheels (all wheels when ``truth``
    is None) or on a faulted wheel before its onset.

    A detector may re-emit CONFIRMED as its estimate moves; with ``merge_reemitted`` a
    CONFIRMED record that follows another CONFIRMED record of the same wheel (no SUSPECTED or
    CLEARED between them) is the same alarm and not counted again. The baseline's alarms are
    all separate (``merge_reemitted=False``).
    """
    last: dict[int | None, AlertState] = {}
    count = 0
    for a in _shorts(alerts):
        repeat = merge_reemitted and last.get(a.wheel) is AlertState.CONFIRMED
        last[a.wheel] = a.state
        if not repeat and is_false_alarm(a, truth):
            count += 1
    return count


def healthy_exposure_h(duration_s: float,
                       truth: FaultTruth | Sequence[FaultTruth] | None = None,
                       start_s: float = 0.0) -> float:
    """Wheel-hours in which a confirmed short is a false alarm: 4 wheels from ``start_s`` to
    ``duration_s``, less each faulted wheel's time from its onset on."""
    wheel_s = 4.0 * max(0.0, duration_s - start_s)
    for f in _truths(truth):
        wheel_s -= max(0.0, duration_s - max(f.onset_s, start_s))
    return wheel_s / 3600.0


def _is_intermittent(a: AlertRecord) -> bool:
    return "intermittent" in a.detail.lower() or bool(getattr(a, "intermittent", False))


def score_fault(alerts: Sequence[AlertRecord], truth: FaultTruth,
                fault_wheels: Iterable[int] | None = None) -> DetectionScore:
    """Score one injected short from a run's records (any order, any kinds)."""
    wheels = set(fault_wheels) if fault_wheels is not None else {truth.wheel}

    def in_window(a: AlertRecord) -> bool:
        return truth.onset_s - _EPS_S <= a.t <= truth.end_s + _EPS_S

    window = [a for a in _shorts(alerts) if in_window(a)]
    confirmed = [a for a in window if a.state is AlertState.CONFIRMED]
    mine = [a for a in window if a.wheel == truth.wheel]
    hit = next((a for a in mine if a.state is AlertState.CONFIRMED), None)
    first = next((a for a in mine if a.state is not AlertState.CLEARED), None)
    with_ratio = [a for a in mine if a.ratio is not None]
    last = with_ratio[-1] if with_ratio else None
    checkpoints = []
    for t_c in truth.checkpoints_s:
        before = [a for a in with_ratio if a.t <= t_c + _EPS_S]
        checkpoints.append(Checkpoint(t_c, truth.shorted_at(t_c),
                                      before[-1].ratio if before else None))
    ref = truth.ref_s
    end_delta = truth.shorted_at(truth.end_s)
    last_error = None if last is None or last.ratio is None else abs(last.ratio - end_delta)
    common = dict(
        first_alert_delay_s=None if first is None else max(0.0, first.t - ref),
        isolated=None if not confirmed else confirmed[0].wheel in wheels,
        last_model=None if last is None else last.model,
        last_ratio=None if last is None else last.ratio,
        last_ratio_error=last_error,
        intermittent_flagged=any(_is_intermittent(a) for a in mine),
        checkpoints=tuple(checkpoints),
    )
    if hit is None:
        return DetectionScore(detected=False, delay_s=None, model=None, model_right=None,
                              model_right_within_1s=False, ratio=None,
                              ratio_error_at_alert=None, ratio_error_final=None,
                              in_time=None if truth.deadline_s is None else False,
                              **common)  # type: ignore[arg-type]
    delay = max(0.0, hit.t - ref)
    model_right = hit.model == truth.model
    return DetectionScore(
        detected=True, delay_s=delay, model=hit.model, model_right=model_right,
        model_right_within_1s=model_right and delay <= EARLY_MODEL_S + _EPS_S,
        ratio=hit.ratio,
        ratio_error_at_alert=None if hit.ratio is None
        else abs(hit.ratio - truth.shorted_at(hit.t)),
        ratio_error_final=None if hit.ratio is None else abs(hit.ratio - truth.ratio),
        in_time=None if truth.deadline_s is None else hit.t <= truth.deadline_s + _EPS_S,
        **common)  # type: ignore[arg-type]


def score_fault_run(alerts: Sequence[AlertRecord], truth: FaultTruth) -> DetectionScore:
    """Score a run with one injected short (see :func:`score_fault`)."""
    return score_fault(alerts, truth)


def _ratio_ok(error: float | None) -> bool:
    return error is not None and error <= RATIO_TOLERANCE + 1e-12


def passed(family: Family, scores: Sequence[DetectionScore]) -> bool | None:
    """Whether a run meets its family's definition (module docstring); None for healthy."""
    if family is Family.HEALTHY or not scores:
        return None
    if family in (Family.ABRUPT, Family.RAMPED):
        return all(s.detected for s in scores)
    if family in (Family.POWER_ON, Family.LATE_START):
        return all(s.detected and bool(s.in_time) and bool(s.model_right)
                   and _ratio_ok(s.ratio_error_at_alert) for s in scores)
    if family is Family.GROWING:
        return all(s.detected and bool(s.in_time) and all(c.within for c in s.checkpoints)
                   for s in scores)
    if family is Family.INTERMITTENT:
        return all(s.detected and s.intermittent_flagged and _ratio_ok(s.ratio_error_at_alert)
                   for s in scores)
    if family is Family.TWO_FAULTS:
        return all(s.detected and bool(s.model_right) and _ratio_ok(s.ratio_error_at_alert)
                   for s in scores)
    raise ValueError(f"no definition for {family}")


def score_silences(alerts: Sequence[AlertRecord], silences: Sequence[Silence],
                   tolerance_s: float = 0.5) -> LostScore:
    """How ``telemetry_lost`` (and ``short_circuit``) behaved around injected silences.

    A silence is *caught* by a telemetry_lost record on its wheel between its start and its end
    plus ``tolerance_s``; a telemetry_lost SUSPECTED record outside every silence of its wheel
    is a misfire; a short_circuit SUSPECTED record on a silent wheel from the silence's start
    to 2 s after its end is counted in ``shorts_near_silence`` (it should never happen).
    """
    lost = [a for a in alerts if a.kind is AlertKind.TELEMETRY_LOST]

    def within(a: AlertRecord, s: Silence, before_s: float, after_s: float) -> bool:
        return a.wheel == s.wheel and s.start_s - before_s <= a.t <= s.end_s + after_s

    suspected = confirmed = 0
    for s in silences:
        if any(a.state is AlertState.SUSPECTED and within(a, s, 0.0, tolerance_s) for a in lost):
            suspected += 1
        if any(a.state is AlertState.CONFIRMED and within(a, s, 0.0, tolerance_s) for a in lost):
            confirmed += 1
    misfires = sum(1 for a in lost if a.state is AlertState.SUSPECTED
                   and not any(within(a, s, 0.0, tolerance_s) for s in silences))
    shorts = sum(1 for a in _shorts(alerts, AlertState.SUSPECTED)
                 if any(within(a, s, 0.0, 2.0) for s in silences))
    return LostScore(len(silences), suspected, confirmed, misfires, shorts)


def baseline_records(result: RunResult) -> list[AlertRecord]:
    """The baseline's alarms at its default threshold as CONFIRMED short records."""
    return [AlertRecord("baseline", int(w), AlertKind.SHORT_CIRCUIT, AlertState.CONFIRMED,
                        None, None, float(t), seq=k)
            for k, (t, w) in enumerate(result.baseline.alarms)]


def score_run(result: RunResult) -> RunScore:
    """Every score of one run: detector and baseline per injected short, false alarms, link."""
    cond = result.conditions
    truths = cond.faults
    alerts = result.alerts
    base = baseline_records(result)
    wheels = [f.wheel for f in truths]
    detector = tuple(score_fault(alerts, f, wheels) for f in truths)
    return RunScore(
        false_alarms=count_false_alarms(alerts, truths),
        exposure_wheel_h=healthy_exposure_h(cond.duration_s, truths, result.monitor_start_s),
        suspected_false=sum(
            1 for a in _shorts(alerts, AlertState.SUSPECTED)
            if not any(a.wheel == f.wheel and a.t >= f.onset_s - _EPS_S for f in truths)),
        baseline_false_alarms=count_false_alarms(base, truths, merge_reemitted=False),
        lost=score_silences(alerts, cond.silences),
        detector=detector,
        baseline=tuple(score_fault(base, f, wheels) for f in truths),
        passed=passed(cond.family, detector),
    )


# ------------------------------------------------------------------ the paper's baseline

def first_in_bins(alarm: npt.ArrayLike, bins: npt.ArrayLike) -> BoolArray:
    """The first alarm sample of every time bin, per column.

    ``alarm`` has shape ``(n_samples, ...)`` and ``bins`` ``(n_samples,)`` holds each sample's
    bin number (non-decreasing). A per-sample threshold that flickers in noise then raises at
    most one alarm per bin: the count grows monotonically as the threshold falls, and a
    threshold below the noise alarms once per bin, not once in all.
    """
    a = np.asarray(alarm, dtype=bool)
    b = np.asarray(bins)
    if a.ndim < 1 or b.shape != a.shape[:1]:
        raise ValueError("alarm needs a time axis matching bins")
    n = a.shape[0]
    if n == 0:
        return a.copy()
    start = np.ones(n, dtype=bool)
    start[1:] = b[1:] != b[:-1]
    first = np.maximum.accumulate(np.where(start, np.arange(n), 0))
    c = np.cumsum(a, axis=0, dtype=np.int64)
    before = c[first] - a[first]
    return a & ((c - before) == 1)


def time_bins(t_s: npt.ArrayLike, bin_s: float, origin_s: float = 0.0) -> npt.NDArray[np.int64]:
    """Bin numbers ``floor((t - origin) / bin_s)`` (a bin boundary falls on ``origin_s``)."""
    t = np.asarray(t_s, dtype=np.float64)
    return np.floor((t - origin_s) / bin_s + 1e-9).astype(np.int64)


def alarms_to_records(t_s: npt.ArrayLike, starts: npt.ArrayLike,
                      rover: str = "baseline") -> list[AlertRecord]:
    """Baseline alarms as CONFIRMED short-circuit records (no model, no ratio).

    ``t_s`` has shape ``(n,)`` and ``starts`` ``(n, 4)`` (wheel j + 1 in column j), e.g. from
    :func:`first_in_bins`. The paper's method has no confirmation step: a crossing is its alarm.
    """
    t = np.asarray(t_s, dtype=np.float64)
    s = np.asarray(starts, dtype=bool)
    ks, js = np.nonzero(s)
    order = np.lexsort((js, ks))
    return [AlertRecord(rover, int(js[i]) + 1, AlertKind.SHORT_CIRCUIT, AlertState.CONFIRMED,
                        None, None, float(t[ks[i]]), seq=n)
            for n, i in enumerate(order)]


# ---------------------------------------------------------------------------- statistics

def median(values: Sequence[float]) -> float:
    """Median, NaN for no values."""
    return float(np.median(values)) if len(values) else math.nan


def nearest_rank(values: Sequence[float], q: float) -> float:
    """The ``q`` quantile (0-1) by nearest rank, NaN for no values.

    Nearest rank never interpolates: with 10 values p95 is the largest one.
    """
    if not len(values):
        return math.nan
    ordered = sorted(values)
    k = max(1, math.ceil(q * len(ordered)))
    return float(ordered[k - 1])


def binomial_lower_bound(successes: int, trials: int, confidence: float = 0.95) -> float:
    """One-sided Clopper-Pearson lower confidence bound of a success rate."""
    if trials <= 0:
        return math.nan
    if successes <= 0:
        return 0.0
    from scipy.stats import beta

    return float(beta.ppf(1.0 - confidence, successes, trials - successes + 1))


def poisson_upper95(k: int) -> float:
    """One-sided 95 % upper bound of a Poisson mean with ``k`` observed events."""
    from scipy.stats import chi2

    return float(chi2.ppf(0.95, 2 * (k + 1)) / 2.0)
