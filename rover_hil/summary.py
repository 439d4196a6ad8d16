"""The campaign's numbers: cells, false alarms, the baseline sweep and the targets.

:func:`summarise` turns scored runs (:class:`~rover_hil.results.ScoredRun`) into a
:class:`Summary` of frozen dataclasses; :mod:`rover_hil.eval_report` prints and plots it. Each
target is judged by the definition the README states: the *first alert* (any state) is what the
50 / 100 ms delay target is about; the *confirmed* record (model and delta) carries the A/B and
delta targets; the confirmed delay is reported, with no target of its own.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from rover_hil.campaign import PROFILES, FaultShape
from rover_hil.results import DetectionScore, Family, RunKind, ScoredRun
from rover_hil.runner import BASELINE_SWEEP_RAD_S
from rover_hil.scoring import (
    RATIO_TOLERANCE,
    binomial_lower_bound,
    median,
    nearest_rank,
    poisson_upper95,
)

#: What the targets are checked on (the README's table).
TARGET_MODEL, TARGET_RATIO, STRETCH_RATIO = "A", 0.10, 0.05
TARGET_DETECTION = 0.99
TARGET_MEDIAN_DELAY_S = 0.050
TARGET_P95_DELAY_S = 0.100
TARGET_FALSE_ALARMS_PER_WHEEL_H = 1.0
TARGET_MODEL_RIGHT = 0.95
TARGET_RATIO_ERROR = RATIO_TOLERANCE
#: Staggered monitor starts wanted on healthy driving (each must give no alarm).
TARGET_STAGGERED_STARTS = 20


def _rate(k: int, n: int) -> float:
    return k / n if n else math.nan


@dataclass(frozen=True)
class CellSummary:
    """One abrupt / ramped (model, ratio, shape) cell: detector and baseline side by side.

    ``delay_*``: first CONFIRMED record; ``first_alert_*``: first record of any state;
    ``ratio_error_*``: the first confirmed record's delta; ``last_ratio_error_*``: the latest
    reported delta."""

    model: str
    ratio: float
    shape: str
    runs: int
    detected: int
    detection_rate: float
    detection_lower95: float
    delay_median_s: float
    delay_p95_s: float
    first_alert_median_s: float
    first_alert_p95_s: float
    isolation: float
    model_right: float
    model_right_within_1s: float
    ratio_error_median: float
    ratio_error_p95: float
    ratio_error_final_median: float
    last_ratio_error_median: float
    last_ratio_error_p95: float
    early_false_alarms: int
    baseline_detected: int
    baseline_detection_rate: float
    baseline_delay_median_s: float
    baseline_delay_p95_s: float
    baseline_isolation: float
    matched_detection_rate: float
    matched_delay_median_s: float
    matched_delay_p95_s: float
    matched_isolation: float


@dataclass(frozen=True)
class ScenarioSummary:
    """One cell of the power-on, growing, intermittent, two-fault and late-start families.

    ``passed``: runs that meet the family's definition; the rest over every injected short
    (two per two-fault run)."""

    family: str
    cell: str
    runs: int
    passed: int
    pass_rate: float
    pass_lower95: float
    shorts: int
    detected: int
    in_time: float
    delay_median_s: float
    delay_p95_s: float
    first_alert_median_s: float
    model_right: float
    ratio_error_median: float
    ratio_error_p95: float
    last_ratio_error_median: float
    last_ratio_error_p95: float
    intermittent_flagged: float
    checkpoints: int
    checkpoints_within: float
    false_alarms: int


@dataclass(frozen=True)
class FalseAlarmSummary:
    """False alarms of one group of runs (a healthy profile, all healthy runs, fault runs)."""

    group: str
    runs: int
    hours: float
    wheel_hours: float
    false_alarms: int
    per_wheel_h: float
    upper95_per_wheel_h: float
    suspected_false: int
    baseline_wheel_hours: float
    baseline_false_alarms: int
    baseline_per_wheel_h: float
    silences: int
    silences_suspected: int
    silences_confirmed: int
    lost_misfires: int
    shorts_near_silence: int
    max_temperature_rise_k: float
    ambient_range_c: tuple[float, float]


@dataclass(frozen=True)
class SweepPoint:
    """The baseline at one threshold: healthy false alarms and detection per (model, ratio) of
    the abrupt / ramped runs, over all missions and over straight-line missions only."""

    threshold_rad_s: float
    per_wheel_h: float
    detection: dict[str, float]  # "A:0.1" -> rate over both shapes
    per_wheel_h_straight: float
    detection_straight: dict[str, float]


@dataclass(frozen=True)
class Target:
    name: str
    wanted: str
    measured: str
    met: bool | None  # None: reported, no target (or not measurable in this campaign)


@dataclass(frozen=True)
class Summary:
    cells: tuple[CellSummary, ...]
    scenarios: tuple[ScenarioSummary, ...]
    false_alarms: tuple[FalseAlarmSummary, ...]
    sweep: tuple[SweepPoint, ...]
    detector_points: dict[str, float]  # "A:0.1" -> detection rate over both shapes
    detector_points_straight: dict[str, float]
    detector_false_straight_per_wheel_h: float
    matched_threshold_rad_s: float
    targets: tuple[Target, ...]


def _key(model: str, ratio: float) -> str:
    return f"{model}:{ratio:g}"


def matched_index(sweep: Sequence[SweepPoint],
                  budget_per_wheel_h: float = TARGET_FALSE_ALARMS_PER_WHEEL_H) -> int:
    """Index of the lowest sweep threshold whose healthy false-alarm rate is within budget
    (the largest threshold when none is)."""
    ok = [k for k, p in enumerate(sweep)
          if math.isfinite(p.per_wheel_h) and p.per_wheel_h <= budget_per_wheel_h]
    return min(ok) if ok else len(sweep) - 1


def _first(run: ScoredRun) -> DetectionScore:
    return run.score.detector[0]


def summarise_cell(model: str, ratio: float, shape: str, runs: Sequence[ScoredRun],
                   matched: int) -> CellSummary:
    """One abrupt / ramped cell; ``matched`` is the sweep threshold matched to the detector's
    false-alarm budget."""
    det = [_first(r) for r in runs]
    bl = [r.score.baseline[0] for r in runs]
    hits = [d for d in det if d.detected]
    bhits = [d for d in bl if d.detected]
    delays = [d.delay_s for d in hits if d.delay_s is not None]
    first = [d.first_alert_delay_s for d in det if d.first_alert_delay_s is not None]
    iso = [d.isolated for d in det if d.isolated is not None]
    biso = [d.isolated for d in bl if d.isolated is not None]
    err = [d.ratio_error_at_alert for d in hits if d.ratio_error_at_alert is not None]
    err_f = [d.ratio_error_final for d in hits if d.ratio_error_final is not None]
    last = [d.last_ratio_error for d in hits if d.last_ratio_error is not None]
    n = len(runs)
    base = [r.result.baseline for r in runs]
    m_hits = [b.sweep_delay_s[matched] for b in base
              if b.sweep_detected and b.sweep_detected[matched]]
    m_delays = [x for x in m_hits if x is not None]
    m_iso = [b.sweep_first_wheel[matched] == r.result.conditions.faults[0].wheel
             for r, b in zip(runs, base)
             if b.sweep_first_wheel and b.sweep_first_wheel[matched] is not None]
    return CellSummary(
        model=model, ratio=ratio, shape=shape, runs=n, detected=len(hits),
        detection_rate=_rate(len(hits), n),
        detection_lower95=binomial_lower_bound(len(hits), n),
        delay_median_s=median(delays), delay_p95_s=nearest_rank(delays, 0.95),
        first_alert_median_s=median(first), first_alert_p95_s=nearest_rank(first, 0.95),
        isolation=_rate(sum(iso), len(iso)),
        model_right=_rate(sum(1 for d in hits if d.model_right), len(hits)),
        model_right_within_1s=_rate(sum(1 for d in det if d.model_right_within_1s), n),
        ratio_error_median=median(err), ratio_error_p95=nearest_rank(err, 0.95),
        ratio_error_final_median=median(err_f),
        last_ratio_error_median=median(last), last_ratio_error_p95=nearest_rank(last, 0.95),
        early_false_alarms=sum(r.score.false_alarms for r in runs),
        baseline_detected=len(bhits), baseline_detection_rate=_rate(len(bhits), n),
        baseline_delay_median_s=median([d.delay_s for d in bhits if d.delay_s is not None]),
        baseline_delay_p95_s=nearest_rank([d.delay_s for d in bhits if d.delay_s is not None],
                                          0.95),
        baseline_isolation=_rate(sum(biso), len(biso)),
        matched_detection_rate=_rate(len(m_hits), n),
        matched_delay_median_s=median(m_delays),
        matched_delay_p95_s=nearest_rank(m_delays, 0.95),
        matched_isolation=_rate(sum(m_iso), len(m_iso)),
    )


def summarise_scenario(family: Family, cell: str, runs: Sequence[ScoredRun]) -> ScenarioSummary:
    """One cell of the newer families (see :class:`ScenarioSummary`)."""
    det = [d for r in runs for d in r.score.detector]
    hits = [d for d in det if d.detected]
    ok = sum(1 for r in runs if r.score.passed)
    delays = [d.delay_s for d in hits if d.delay_s is not None]
    first = [d.first_alert_delay_s for d in det if d.first_alert_delay_s is not None]
    err = [d.ratio_error_at_alert for d in hits if d.ratio_error_at_alert is not None]
    last = [d.last_ratio_error for d in hits if d.last_ratio_error is not None]
    timed = [bool(d.in_time) for d in det if d.in_time is not None]
    cps = [c for d in det for c in d.checkpoints]
    return ScenarioSummary(
        family=family.value, cell=cell, runs=len(runs), passed=ok, pass_rate=_rate(ok, len(runs)),
        pass_lower95=binomial_lower_bound(ok, len(runs)), shorts=len(det), detected=len(hits),
        in_time=_rate(sum(timed), len(timed)),
        delay_median_s=median(delays), delay_p95_s=nearest_rank(delays, 0.95),
        first_alert_median_s=median(first),
        model_right=_rate(sum(1 for d in hits if d.model_right), len(hits)),
        ratio_error_median=median(err), ratio_error_p95=nearest_rank(err, 0.95),
        last_ratio_error_median=median(last), last_ratio_error_p95=nearest_rank(last, 0.95),
        intermittent_flagged=_rate(sum(1 for d in det if d.intermittent_flagged), len(det)),
        checkpoints=len(cps), checkpoints_within=_rate(sum(1 for c in cps if c.within), len(cps)),
        false_alarms=sum(r.score.false_alarms for r in runs))


def summarise_false_alarms(group: str, runs: Sequence[ScoredRun]) -> FalseAlarmSummary:
    """False alarms, telemetry-lost checks and temperatures of a group of runs."""
    res = [r.result for r in runs]
    sc = [r.score for r in runs]
    hours = sum(r.conditions.duration_s - r.monitor_start_s for r in res) / 3600.0
    wh = sum(s.exposure_wheel_h for s in sc)
    fa = sum(s.false_alarms for s in sc)
    bwh = sum(r.baseline.exposure_wheel_h for r in res)
    bfa = sum(s.baseline_false_alarms for s in sc)
    lost = [s.lost for s in sc]
    rise = max((r.temperature_c[1] - r.conditions.ambient_c for r in res), default=math.nan)
    amb = [r.conditions.ambient_c for r in res]
    return FalseAlarmSummary(
        group=group, runs=len(res), hours=hours, wheel_hours=wh, false_alarms=fa,
        per_wheel_h=fa / wh if wh else math.nan,
        upper95_per_wheel_h=poisson_upper95(fa) / wh if wh else math.nan,
        suspected_false=sum(s.suspected_false for s in sc),
        baseline_wheel_hours=bwh, baseline_false_alarms=bfa,
        baseline_per_wheel_h=bfa / bwh if bwh else math.nan,
        silences=sum(x.silences for x in lost),
        silences_suspected=sum(x.suspected for x in lost),
        silences_confirmed=sum(x.confirmed for x in lost),
        lost_misfires=sum(x.misfires for x in lost),
        shorts_near_silence=sum(x.shorts_near_silence for x in lost),
        max_temperature_rise_k=rise,
        ambient_range_c=(min(amb, default=math.nan), max(amb, default=math.nan)),
    )


def _detection_by_ratio(runs: Iterable[ScoredRun], k: int) -> dict[str, float]:
    by: dict[str, list[bool]] = {}
    for r in runs:
        f = r.result.conditions.faults[0]
        b = r.result.baseline
        by.setdefault(_key(f.model, f.ratio), []).append(bool(b.sweep_detected[k]))
    return {key: float(np.mean(v)) for key, v in by.items()}


def _points(runs: Iterable[ScoredRun]) -> dict[str, float]:
    by: dict[str, list[bool]] = {}
    for r in runs:
        f = r.result.conditions.faults[0]
        by.setdefault(_key(f.model, f.ratio), []).append(_first(r).detected)
    return {k: float(np.mean(v)) for k, v in by.items()}


def summarise(runs: Sequence[ScoredRun]) -> Summary:
    """All tables of the report from the scored runs."""
    classic = [r for r in runs if r.result.conditions.family in (Family.ABRUPT, Family.RAMPED)]
    faults = [r for r in runs if r.result.conditions.kind is RunKind.FAULT]
    newer = [r for r in faults if r not in classic]
    healthy = [r for r in runs if r.result.conditions.kind is RunKind.HEALTHY]
    straight_h = [r for r in healthy if r.result.conditions.mission == "straight"]
    straight_f = [r for r in classic if r.result.conditions.mission == "straight"]
    # Baseline threshold sweep (healthy false alarms, detection per ratio).
    bwh = sum(r.result.baseline.exposure_wheel_h for r in healthy)
    bwh_s = sum(r.result.baseline.exposure_wheel_h for r in straight_h)
    sweep = []
    for k, thr in enumerate(BASELINE_SWEEP_RAD_S):
        fa = sum(r.result.baseline.sweep_false[k] for r in healthy)
        fa_s = sum(r.result.baseline.sweep_false[k] for r in straight_h)
        sweep.append(SweepPoint(
            thr, fa / bwh if bwh else math.nan, _detection_by_ratio(classic, k),
            fa_s / bwh_s if bwh_s else math.nan, _detection_by_ratio(straight_f, k)))
    matched = matched_index(sweep)
    groups: dict[tuple[str, float, str], list[ScoredRun]] = {}
    for r in classic:
        f = r.result.conditions.faults[0]
        groups.setdefault((f.model, f.ratio, r.result.conditions.family.value), []).append(r)
    cells = tuple(summarise_cell(m, q, sh, groups[(m, q, sh)], matched)
                  for (m, q, sh) in sorted(groups))
    by_cell: dict[tuple[str, str], list[ScoredRun]] = {}
    for r in newer:
        c = r.result.conditions
        by_cell.setdefault((c.family.value, c.cell), []).append(r)
    order = [f.value for f in Family]
    scenarios = tuple(summarise_scenario(Family(fam), cell, by_cell[(fam, cell)])
                      for fam, cell in sorted(by_cell, key=lambda k: (order.index(k[0]), k[1])))
    fas: list[FalseAlarmSummary] = []
    for profile in PROFILES:
        group = [r for r in healthy if r.result.conditions.profile == profile]
        if group:
            fas.append(summarise_false_alarms(profile, group))
    if healthy:
        fas.append(summarise_false_alarms("all healthy", healthy))
    if straight_h:
        fas.append(summarise_false_alarms("healthy, straight-line missions only", straight_h))
    if faults:
        fas.append(summarise_false_alarms("fault runs (other wheels, before onset)", faults))
    wh_s = sum(r.score.exposure_wheel_h for r in straight_h)
    fa_s = sum(r.score.false_alarms for r in straight_h)
    all_fa = next((f for f in fas if f.group == "all healthy"), None)
    staggered = next((f for f in fas if f.group == "late_start"), None)
    return Summary(
        cells=cells, scenarios=scenarios, false_alarms=tuple(fas), sweep=tuple(sweep),
        detector_points=_points(classic),
        detector_points_straight=_points(straight_f),
        detector_false_straight_per_wheel_h=fa_s / wh_s if wh_s else math.nan,
        matched_threshold_rad_s=BASELINE_SWEEP_RAD_S[matched],
        targets=tuple(check_targets(cells, scenarios, all_fa, staggered)))


def fmt_ms(x: float) -> str:
    return "-" if not math.isfinite(x) else f"{x * 1e3:.0f}"


def fmt_pct(x: float) -> str:
    return "-" if not math.isfinite(x) else f"{x * 100:.0f} %"


def fmt(x: float, digits: int = 3) -> str:
    return "-" if not math.isfinite(x) else f"{x:.{digits}f}"


def _le(x: float, limit: float) -> bool:
    return math.isfinite(x) and x <= limit


def check_targets(cells: Sequence[CellSummary], scenarios: Sequence[ScenarioSummary],
                  fa: FalseAlarmSummary | None,
                  staggered: FalseAlarmSummary | None = None) -> list[Target]:
    """The README's targets (abrupt Model A cells, healthy false alarms) and each newer
    family's definition, against the measured numbers."""
    out: list[Target] = []

    def cell(ratio: float) -> CellSummary | None:
        return next((c for c in cells if c.model == TARGET_MODEL and math.isclose(c.ratio, ratio)
                     and c.shape == FaultShape.ABRUPT.value), None)

    c = cell(TARGET_RATIO)
    if c is not None:
        tag = f"Model A {TARGET_RATIO:.0%} abrupt"
        out += [
            Target(f"{tag}: detected (confirmed)", f">= {TARGET_DETECTION:.0%}",
                   f"{c.detected}/{c.runs} = {fmt_pct(c.detection_rate)} (95 % lower bound "
                   f"{fmt_pct(c.detection_lower95)})", c.detection_rate >= TARGET_DETECTION),
            Target(f"{tag}: delay to the first alert, median",
                   f"<= {TARGET_MEDIAN_DELAY_S * 1e3:.0f} ms",
                   f"{fmt_ms(c.first_alert_median_s)} ms",
                   _le(c.first_alert_median_s, TARGET_MEDIAN_DELAY_S)),
            Target(f"{tag}: delay to the first alert, p95",
                   f"<= {TARGET_P95_DELAY_S * 1e3:.0f} ms", f"{fmt_ms(c.first_alert_p95_s)} ms",
                   _le(c.first_alert_p95_s, TARGET_P95_DELAY_S)),
            Target(f"{tag}: delay to the confirmed alert, median / p95", "- (reported)",
                   f"{fmt_ms(c.delay_median_s)} / {fmt_ms(c.delay_p95_s)} ms", None),
            Target(f"{tag}: model A/B right within 1 s", f">= {TARGET_MODEL_RIGHT:.0%} of runs",
                   fmt_pct(c.model_right_within_1s),
                   c.model_right_within_1s >= TARGET_MODEL_RIGHT),
            Target(f"{tag}: delta error of the confirmed alert, p95",
                   f"<= {TARGET_RATIO_ERROR:g}",
                   f"{fmt(c.ratio_error_p95)} (last reported: {fmt(c.last_ratio_error_p95)})",
                   _le(c.ratio_error_p95, TARGET_RATIO_ERROR)),
        ]
    s = cell(STRETCH_RATIO)
    if s is not None:
        out.append(Target(
            f"stretch: Model A {STRETCH_RATIO:.0%} abrupt detected / first-alert delay median",
            f">= {TARGET_DETECTION:.0%} / <= {TARGET_MEDIAN_DELAY_S * 1e3:.0f} ms",
            f"{fmt_pct(s.detection_rate)} / {fmt_ms(s.first_alert_median_s)} ms",
            s.detection_rate >= TARGET_DETECTION
            and _le(s.first_alert_median_s, TARGET_MEDIAN_DELAY_S)))
    if fa is not None:
        out.append(Target(
            "false alarms on healthy driving", f"<= {TARGET_FALSE_ALARMS_PER_WHEEL_H:g} per "
            "wheel-hour",
            f"{fa.false_alarms} in {fa.wheel_hours:.1f} wheel-h = {fa.per_wheel_h:.3f}/wheel-h "
            f"(95 % upper bound {fa.upper95_per_wheel_h:.3f})",
            fa.per_wheel_h <= TARGET_FALSE_ALARMS_PER_WHEEL_H))
    if staggered is not None:
        few = (f" (this mode runs {staggered.runs}, not {TARGET_STAGGERED_STARTS})"
               if staggered.runs < TARGET_STAGGERED_STARTS else "")
        out.append(Target(
            "staggered monitor starts on healthy driving: no alarm",
            f"0 false alarms in {TARGET_STAGGERED_STARTS} starts",
            f"{staggered.false_alarms} in {staggered.runs} starts{few}",
            staggered.false_alarms == 0))
    wanted = {
        Family.POWER_ON.value: "confirmed within 5 s of the first motion, right model, "
                               "delta +-0.05",
        Family.GROWING.value: "confirmed by delta 10 % (A) / 5 % (B), then the latest delta "
                              "+-0.05 at every 5 % checkpoint",
        Family.INTERMITTENT.value: "confirmed, flagged intermittent, delta +-0.05",
        Family.TWO_FAULTS.value: "both wheels confirmed, right models, deltas +-0.05",
        Family.LATE_START.value: "confirmed within 5 s of the monitor's start (or the first "
                                 "motion after it), right model, delta +-0.05",
    }
    for sc in scenarios:
        out.append(Target(f"{sc.cell}", f"every run: {wanted.get(sc.family, '')}",
                          f"{sc.passed}/{sc.runs} runs", sc.passed == sc.runs))
    return out
