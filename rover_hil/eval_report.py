"""The campaign's report: ``evaluation.md`` (how it was measured, targets, findings, tables)
and the plots ``delay_vs_ratio.png`` and ``detection_vs_false_alarms.png``.

Reads only typed values (:class:`~rover_hil.summary.Summary`, :class:`CampaignMeta`); writes
nothing but the files it is asked for.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rover_hil.campaign import LOAD_STEP_NM, PROFILES, CampaignConfig, FaultShape
from rover_hil.runner import BASELINE_BIN_S, BASELINE_SILENCE_GUARD_S, BASELINE_WARMUP_S
from rover_hil.scoring import median
from rover_hil.summary import (
    TARGET_FALSE_ALARMS_PER_WHEEL_H,
    CellSummary,
    Summary,
    fmt,
    fmt_ms,
    fmt_pct,
)


@dataclass(frozen=True)
class CampaignMeta:
    """How a campaign was run: mode, seed, executor, wall time, sizes and configurations."""

    mode: str
    seed: int
    workers: int
    executor: str
    runtime_s: float
    fault_runs: int
    healthy_runs: int
    healthy_hours: float
    config: CampaignConfig
    baseline_threshold_rad_s: float
    baseline_sweep_rad_s: tuple[float, ...]
    monitor: dict[str, Any]  # the monitor's configuration as JSON values, for the record


PROFILE_TEXT = {
    "terrain": "roughness 2-10 mN m; a slope band (grade 5-20 %) on the path; slope steps "
               f"under one wheel, one side or all of +-{LOAD_STEP_NM * 1e3:.0f} to "
               f"+-{2 * LOAD_STEP_NM * 1e3:.0f} mN m (+-26 to +-52 % of the 0.05 N m nominal load) "
               "every ~12 s for 2-10 s; soft ground (+20-50 mN m rolling resistance) every ~25 s "
               "for 5-15 s",
    "turns": "square, zigzag (out and back) or octagon patrol at 0.3-1.2 m/s: skid-steer turns "
             "and U-turns",
    "thermal": "ambient -20-0 degC (cold motor) or 35-45 degC (warm) against the 25 degC "
               "reference; +30-70 mN m drag on every wheel for the first 40-70 % of the run "
               "(windings heat), then released (they cool)",
    "noise": "sensor noise 0.5-3x the default (5 mA, 0.05 rad/s, 10 mV), one scale per run",
    "link": "1-5 % lost frames, 0.5-2 % duplicated (half exact copies, half re-sent 1-5 ms "
            "later), 0-4 ms timestamp jitter, 0.5-2 % frames 1-3 periods late (out of order), "
            "0.1 % 250 ms late (stale), a wheel silent for 1.0-1.5 s every ~40 s",
    "mixed": "terrain nuisances, cold or warm ambient, noise 0.5-3x and half-strength link "
             "nuisances at once",
    "tolerance": "every motor's R, Ke and Kt drawn uniformly within +-5 % of the nominal "
                 "(Table I) values, independently per motor",
    "heating": "bogged down: 0.35-0.38 N m of drag on every wheel (about 1.35 A) for 85 % of "
               "the run (240 s in the full campaign) heats the windings by 40 K or more, then "
               "they cool",
    "stop_and_go": "the rover stands still (0 V) for 1-5 s at every waypoint, then drives on",
    "rate_50hz": "motor telemetry at 50 Hz per wheel instead of 100 Hz",
    "late_start": "stop-and-go turning missions; the monitor receives nothing before a moment "
                  "drawn in 5 s .. end - 20 s: at random, mid-turn (yaw rate >= 0.3 rad/s) or at "
                  "standstill, in turn",
}


def findings(summary: Summary, meta: CampaignMeta) -> list[str]:
    """Plain statements drawn from the numbers: what is met, missed, and where it is weak."""
    out = []
    met = [t.name for t in summary.targets if t.met]
    missed = [t.name for t in summary.targets if t.met is False]
    out.append(f"- Met: {'; '.join(met) if met else 'none'}.")
    out.append(f"- **Missed**: {'; '.join(missed) if missed else 'none'}.")
    gaps = [c.delay_median_s - c.first_alert_median_s for c in summary.cells
            if c.shape == FaultShape.ABRUPT.value and math.isfinite(c.delay_median_s)
            and math.isfinite(c.first_alert_median_s)]
    if gaps:
        out.append(
            f"- Abrupt faults: the median time from the first alert to the first CONFIRMED "
            f"record is {median(gaps) * 1e3:.0f} ms (cells' medians, median over cells).")
    weak = [f"{c.model} {c.ratio:.0%} {c.shape} ({c.detected}/{c.runs})" for c in summary.cells
            if c.detection_rate < 1.0]
    if weak:
        out.append("- Cells with missed detections (within onset + "
                   f"{meta.config.post_onset_s:g} s): {', '.join(weak)}.")
    ab = [f"{c.model} {c.ratio:.0%} {c.shape} ({fmt_pct(c.model_right)})" for c in summary.cells
          if math.isfinite(c.model_right) and c.model_right < 0.8]
    if ab:
        out.append(f"- A/B choice right in fewer than 80 % of detections: {', '.join(ab)}.")
    iso = [f"{c.model} {c.ratio:.0%} {c.shape}" for c in summary.cells
           if math.isfinite(c.isolation) and c.isolation < 1.0]
    out.append("- Isolation (first confirmed short on the faulted wheel): "
               + (f"wrong in some runs of {', '.join(iso)}." if iso else
                  "right in every detected run."))
    failed = [f"{s.cell} ({s.passed}/{s.runs})" for s in summary.scenarios if s.passed < s.runs]
    if failed:
        out.append(f"- Runs that miss their family's definition: {', '.join(failed)}.")
    all_fa = next((f for f in summary.false_alarms if f.group == "all healthy"), None)
    if all_fa is not None:
        noisy = [f"{f.group} ({f.false_alarms})" for f in summary.false_alarms
                 if f.false_alarms and f.group in PROFILES]
        out.append(
            f"- Healthy driving: {all_fa.false_alarms} confirmed false alarms"
            + (f" ({', '.join(noisy)})" if noisy else "")
            + f" and {all_fa.suspected_false} suspicions in {all_fa.wheel_hours:.1f} "
            f"wheel-hours; {all_fa.silences} injected silences gave telemetry_lost "
            f"{all_fa.silences_suspected} times suspected, {all_fa.silences_confirmed} "
            f"confirmed, {all_fa.lost_misfires} misfires, {all_fa.shorts_near_silence} "
            "short-circuit suspicions near a silence. The paper's baseline at its default "
            f"threshold: {all_fa.baseline_per_wheel_h:.0f} alarms per wheel-hour; it needs "
            f"{summary.matched_threshold_rad_s:g} rad/s to stay within 1 per wheel-hour"
            + _matched_reach(summary.cells) + ".")
    return out


def _matched_reach(cells: Sequence[CellSummary]) -> str:
    """Where the false-alarm-matched baseline reaches 90 % detection of abrupt faults."""
    parts = []
    for model in ("A", "B"):
        cs = sorted((c for c in cells if c.model == model and c.shape == FaultShape.ABRUPT.value),
                    key=lambda c: c.ratio)
        if not cs:
            continue
        good = [c.ratio for c in cs if c.matched_detection_rate >= 0.9]
        parts.append(f"Model {model} from delta = {good[0]:.0%}" if good
                     else f"Model {model} at no tested delta")
    if not parts:
        return ""
    return ("; there it detects 90 % or more of abrupt faults only for " + " and ".join(parts)
            + " (the default detector's rows are above)")


def _how(meta: CampaignMeta) -> list[str]:
    cfg = meta.config
    return [
        "## How it was measured",
        "",
        "- Closed loop on `BatchRoverSim` (1 kHz physics, LoS guidance and PIDs at 100 Hz, "
        "body and wheel-ground contact, winding heating); telemetry = every 10th step (100 Hz "
        "per wheel; every 20th in the 50 Hz profile) with Gaussian sensor noise "
        "(`emulator.sensors.measure`), link nuisances applied, **encoded as CAN frames** with "
        "the contract's codec (`protocols.telemetry.encode_motor_telemetry`: scaling, "
        "saturation, the sender's alive counter per identifier, which advances for every "
        "sample whether or not the link delivers it, CRC-8), plus EmulatorStatus and "
        "RoverPose at 10 Hz, and fed in arrival order, with the arrival time as the frame "
        "timestamp, to a fresh `ground_station.pipeline.MonitorPipeline` per rover (the one "
        "`monitor` and `replay` use: frame checker, then the FDI). Lost, duplicated, late and "
        "stale frames are therefore judged by the checker (REPEATED, WRONG_SEQUENCE, "
        "OK_SOME_LOST) and the detector as they would be live.",
        f"- Abrupt / ramped runs: Models A and B, delta in "
        f"{', '.join(f'{r:.0%}' for r in cfg.ratios)}, abrupt and ramped (linear over "
        f"{cfg.ramp_s:g} s), {cfg.runs_per_cell} runs per cell ({cfg.target_runs} in the target "
        f"cells {', '.join(f'{m} {r:.0%} {s.value}' for m, r, s in cfg.target_cells)}); random "
        f"wheel; onset uniform in {cfg.onset_range_s[0]:g}-{cfg.onset_range_s[1]:g} s; scored "
        f"until onset + {cfg.post_onset_s:g} s. Mission drawn from straight (out and back), "
        "square, zigzag (out and back), octagon patrol at 0.4-0.9 m/s; roughness 0-8 mN m; "
        "ambient 0-40 degC; 30 % of runs on a 3-10 % slope band; default sensor noise; 1 % lost "
        "frames and 0-2 ms jitter. The other fault families share these conditions.",
        f"- Power-on: A and B at {', '.join(f'{r:.0%}' for r in cfg.power_on_ratios)} present "
        f"from t = 0, {cfg.power_on_runs} runs each of {cfg.power_on_duration_s:g} s.",
        f"- Growing: A and B from 0 at "
        f"{', '.join(f'{r * 100:g}' for r in cfg.growing_rates_per_s)} %/s up to "
        f"{cfg.growing_final:.0%}, onset {cfg.growing_onset_range_s[0]:g}-"
        f"{cfg.growing_onset_range_s[1]:g} s, {cfg.growing_runs} runs each, scored until the "
        "full delta + 1 s; checkpoints every 5 % of delta from the confirmation deadline on.",
        f"- Intermittent: A and B at {', '.join(f'{r:.0%}' for r in cfg.intermittent_ratios)}; "
        "period 0.5-2 s, contact 0.2-1 s (at most 80 % of the period); "
        f"{cfg.intermittent_runs} runs each, scored for {cfg.intermittent_post_onset_s:g} s.",
        f"- Two faults: two different wheels, each Model A or B at random and delta 10, 20 or "
        f"30 %, {', '.join(cfg.two_fault_modes)} (the second 2-6 s later), "
        f"{cfg.two_fault_runs} runs each.",
        f"- Late start: a {cfg.late_start_ratio:.0%} short 2-6 s into a stop-and-go drive "
        "(3 s at each waypoint); the monitor starts "
        f"{cfg.late_start_delay_s[0]:g}-{cfg.late_start_delay_s[1]:g} s after the onset, at "
        "random, "
        f"mid-turn or at standstill in turn; {cfg.late_start_runs} runs per model.",
        f"- Healthy runs: {cfg.healthy_runs_per_profile} runs of {cfg.healthy_duration_s:g} s "
        f"per nuisance profile (tolerance, stop-and-go and 50 Hz: {cfg.extra_profile_runs}; "
        f"heating: {cfg.heating_runs} of {cfg.heating_duration_s:g} s; "
        f"staggered starts: {cfg.staggered_starts} of {cfg.staggered_duration_s:g} s), missions "
        "and speeds drawn as for the fault runs.",
        "- Seeds: every run has its own `numpy.random.SeedSequence(seed, spawn_key=...)` keyed "
        "by what it is, with children for the scenario draws, the simulation, the sensor "
        "noise, the link and the monitor's start; runs are simulated in fixed chunks (one cell "
        "each), so the numbers depend on the seed only, not on the workers or the executor "
        "(local pool or Dask).",
        "- **Detected**: a `short_circuit` CONFIRMED record on the faulted wheel at or after "
        "the onset. **Delay (confirmed)** = the *first* CONFIRMED record's `t` minus the "
        "reference (the onset; for power-on the first motion, for a late start the monitor's "
        "start or the first motion after it); for ramped and growing shorts the onset is the "
        "start of the growth. **First alert** = the same for the first record of any state "
        "(the README's 50 / 100 ms target is on it).",
        "- **Isolation**: the first CONFIRMED short after the onset names a faulted wheel. "
        "**A/B right**: the first CONFIRMED record's model; **within 1 s**: detected by "
        "reference + 1 s with the right model (fraction of all runs of the cell).",
        "- **Delta error**: |ratio of the first CONFIRMED record - the shorted delta at that "
        "time| ('at alert'; for abrupt faults the final delta), and against the final delta "
        "('vs final'); **last** = the latest record that carries a delta (a detector may re-emit "
        "CONFIRMED as its estimate moves) against the shorted delta at the end of the window.",
        "- **Intermittent flagged**: a short record on the wheel whose `detail` contains the "
        "word `intermittent`.",
        "- **False alarm**: a CONFIRMED short on a wheel without a fault (or on a faulted wheel "
        "before its onset) while the monitor listens, per wheel-hour of such exposure. 95 % "
        "upper bounds are Poisson (one-sided); detection lower bounds Clopper-Pearson "
        "(one-sided). p95 is by nearest rank: with 10 runs it is the largest value.",
        f"- **Baseline** (the paper's method, `ground_station.baseline.batch_residuals`): speed "
        "Kalman filter on the mechanical equation driven by the measured current, nominal "
        f"load; fixed threshold {meta.baseline_threshold_rad_s:g} rad/s on |innovation|. It "
        "gets the same quantised streams on the regular grid, a lost sample replaced by the "
        "last delivered one, from t = 0 whatever the monitor's start. Alarms are ignored in the "
        f"first {BASELINE_WARMUP_S:g} s and on a silent wheel until "
        f"{BASELINE_SILENCE_GUARD_S:g} s after it resumes; at most one alarm per wheel per "
        f"{BASELINE_BIN_S:g} s bin (bins start at the first onset in fault runs). Its sweep "
        "detection is judged on the first fault of a run.",
        "",
    ]


def markdown(summary: Summary, meta: CampaignMeta) -> str:
    """The evaluation report."""
    lines = [
        "# Detection campaign",
        "",
        f"Mode **{meta.mode}**, seed {meta.seed}, {meta.fault_runs} fault runs and "
        f"{meta.healthy_runs} healthy runs ({meta.healthy_hours:.2f} h of healthy "
        f"driving), {meta.workers} worker(s) on {meta.executor}, wall time "
        f"{meta.runtime_s:.0f} s.",
        "",
        *_how(meta),
        "## Targets",
        "",
        "| target | wanted | measured | met |",
        "|---|---|---|---|",
    ]
    for t in summary.targets:
        verdict = "n/a" if t.met is None else ("**yes**" if t.met else "**no**")
        lines.append(f"| {t.name} | {t.wanted} | {t.measured} | {verdict} |")
    lines += ["", "## Findings", ""] + findings(summary, meta) + [
        "",
        "## Default detector, abrupt and ramped cells",
        "",
        "Delays in ms over the detected runs (median / p95). Delta errors over the detected "
        "runs (median / p95).",
        "",
        "| model | delta | shape | runs | detected | first alert med / p95 | confirmed med / p95 "
        "| isolation | A/B right | A/B right <= 1 s | delta err at alert | vs final | last |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c in summary.cells:
        lines.append(
            f"| {c.model} | {c.ratio:.0%} | {c.shape} | {c.runs} | {fmt_pct(c.detection_rate)} "
            f"| {fmt_ms(c.first_alert_median_s)} / {fmt_ms(c.first_alert_p95_s)} "
            f"| {fmt_ms(c.delay_median_s)} / {fmt_ms(c.delay_p95_s)} "
            f"| {fmt_pct(c.isolation)} | {fmt_pct(c.model_right)} "
            f"| {fmt_pct(c.model_right_within_1s)} "
            f"| {fmt(c.ratio_error_median)} / {fmt(c.ratio_error_p95)} "
            f"| {fmt(c.ratio_error_final_median)} "
            f"| {fmt(c.last_ratio_error_median)} / {fmt(c.last_ratio_error_p95)} |")
    lines += [
        "",
        "## Power-on, growing, intermittent, two-fault and late-start shorts",
        "",
        "Passed: runs that meet their family's definition (Targets). Over every injected short "
        "(two per two-fault run): detected, in time (by the deadline), delays in ms from the "
        "reference, A/B right of the first confirmed record, delta errors (first confirmed; "
        "last reported), intermittent flag, growing checkpoints within +-0.05.",
        "",
        "| cell | runs | passed | shorts | detected | in time | first alert med | confirmed "
        "med / p95 | A/B right | delta err first med / p95 | last med / p95 | intermittent "
        "flagged | checkpoints within | false alarms |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for s in summary.scenarios:
        lines.append(
            f"| {s.cell} | {s.runs} | {s.passed} | {s.shorts} | {s.detected} "
            f"| {fmt_pct(s.in_time)} | {fmt_ms(s.first_alert_median_s)} "
            f"| {fmt_ms(s.delay_median_s)} / {fmt_ms(s.delay_p95_s)} | {fmt_pct(s.model_right)} "
            f"| {fmt(s.ratio_error_median)} / {fmt(s.ratio_error_p95)} "
            f"| {fmt(s.last_ratio_error_median)} / {fmt(s.last_ratio_error_p95)} "
            f"| {fmt_pct(s.intermittent_flagged)} "
            f"| {fmt_pct(s.checkpoints_within)} of {s.checkpoints} | {s.false_alarms} |")
    thr = summary.matched_threshold_rad_s
    base = meta.baseline_threshold_rad_s
    lines += [
        "",
        "## Default detector beside the paper's baseline",
        "",
        "Same runs, same telemetry. Delays in ms (median / p95) over detected runs. The "
        f"baseline is shown at its default threshold ({base:g} rad/s) and at the lowest swept "
        "threshold whose healthy false-alarm rate is <= "
        f"{TARGET_FALSE_ALARMS_PER_WHEEL_H:g} per wheel-hour (**{thr:g} rad/s**, chosen on "
        "this campaign's own healthy runs, so optimistic for the baseline).",
        "",
        "| model | delta | shape | runs | detector detected | detector confirmed delay | "
        f"baseline {base:g} detected | delay | isolation | baseline {thr:g} detected "
        "| delay | isolation |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c in summary.cells:
        lines.append(
            f"| {c.model} | {c.ratio:.0%} | {c.shape} | {c.runs} | {fmt_pct(c.detection_rate)} "
            f"| {fmt_ms(c.delay_median_s)} / {fmt_ms(c.delay_p95_s)} "
            f"| {fmt_pct(c.baseline_detection_rate)} "
            f"| {fmt_ms(c.baseline_delay_median_s)} / {fmt_ms(c.baseline_delay_p95_s)} "
            f"| {fmt_pct(c.baseline_isolation)} | {fmt_pct(c.matched_detection_rate)} "
            f"| {fmt_ms(c.matched_delay_median_s)} / {fmt_ms(c.matched_delay_p95_s)} "
            f"| {fmt_pct(c.matched_isolation)} |")
    lines += [
        "",
        "## False alarms and telemetry checks",
        "",
        "Per nuisance profile (healthy runs), all healthy runs, and the healthy wheels of the "
        "fault runs; hours are the time the monitor listened. 'suspected' counts SUSPECTED "
        "short records on healthy wheels. Silences: telemetry_lost raised (suspected / "
        "confirmed) within the silence + 0.5 s; misfires: telemetry_lost outside any silence; "
        "'short near silence': a short_circuit suspicion on a silent wheel up to 2 s after it "
        "resumed (must be 0).",
        "",
        "| group | runs | hours | wheel-h | false alarms | per wheel-h (95 % upper) "
        "| suspected | baseline false alarms | baseline per wheel-h | silences (lost susp. / "
        "conf.) | lost misfires | short near silence | max winding rise K | ambient degC |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for f in summary.false_alarms:
        lines.append(
            f"| {f.group} | {f.runs} | {f.hours:.2f} | {f.wheel_hours:.1f} | {f.false_alarms} "
            f"| {f.per_wheel_h:.3f} ({f.upper95_per_wheel_h:.3f}) | {f.suspected_false} "
            f"| {f.baseline_false_alarms} | {f.baseline_per_wheel_h:.1f} "
            f"| {f.silences} ({f.silences_suspected} / {f.silences_confirmed}) "
            f"| {f.lost_misfires} | {f.shorts_near_silence} | {f.max_temperature_rise_k:.1f} "
            f"| {f.ambient_range_c[0]:.0f} to {f.ambient_range_c[1]:.0f} |")
    lines += ["", "Profiles:", ""]
    lines += [f"- **{p}**: {PROFILE_TEXT[p]}" for p in PROFILES if p in meta.config.profiles]
    keys = sorted(summary.detector_points, key=lambda k: (k[0], float(k[2:])))
    show = [k for k in keys if k in ("A:0.05", "A:0.1", "A:0.3", "A:0.9", "B:0.02", "B:0.05",
                                     "B:0.1", "B:0.3")]
    lines += [
        "",
        "## Baseline threshold sweep",
        "",
        "Healthy false alarms per wheel-hour (all missions; straight-line missions only) and "
        "detection rate of the abrupt and ramped runs (both shapes, by the end of the scored "
        "window) at each fixed threshold. The last row is the default detector.",
        "",
        "| threshold rad/s | false alarms / wheel-h | straight only | " + " | ".join(
            f"{k.replace(':', ' ')}" for k in show) + " |",
        "|---|---|---|" + "---|" * len(show),
    ]
    for p in summary.sweep:
        lines.append(f"| {p.threshold_rad_s:g} | {p.per_wheel_h:.2f} "
                     f"| {p.per_wheel_h_straight:.2f} | " + " | ".join(
                         fmt_pct(p.detection.get(k, math.nan)) for k in show) + " |")
    all_fa = next((f for f in summary.false_alarms if f.group == "all healthy"), None)
    if all_fa is not None:
        lines.append(f"| default detector | {all_fa.per_wheel_h:.3f} "
                     f"| {summary.detector_false_straight_per_wheel_h:.3f} | " + " | ".join(
                         fmt_pct(summary.detector_points.get(k, math.nan)) for k in show)
                     + " |")
    lines += [
        "",
        "Plots: `delay_vs_ratio.png` (median and p95 delay against delta for both models and "
        "shapes: the default detector, confirmed and first alert, and the baseline at both "
        "thresholds), `detection_vs_false_alarms.png` (detection rate against healthy "
        "false-alarm rate: the baseline over its threshold sweep, the default detector at its "
        "operating point; all missions, and straight-line missions only).",
        "",
    ]
    return "\n".join(lines)


def write_plots(summary: Summary, out_dir: Path) -> list[Path]:
    """``delay_vs_ratio.png`` and ``detection_vs_false_alarms.png``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    thr = summary.matched_threshold_rad_s
    fig, axes = plt.subplots(2, 2, figsize=(12, 8.5), sharex=True, sharey=True)
    for row, model in enumerate(("A", "B")):
        for col, shape in enumerate((FaultShape.ABRUPT.value, FaultShape.RAMPED.value)):
            ax = axes[row, col]
            cs = [c for c in summary.cells if c.model == model and c.shape == shape]
            x = np.array([c.ratio * 100 for c in cs])

            def line(values: Sequence[float], style: str, color: str, label: str,
                     ax: Any = ax, x: Any = x) -> None:
                ax.plot(x, np.array(values) * 1e3, style, color=color, label=label)

            line([c.delay_median_s for c in cs], "o-", "tab:blue", "detector confirmed, median")
            line([c.delay_p95_s for c in cs], "s--", "tab:blue", "detector confirmed, p95")
            line([c.first_alert_median_s for c in cs], "^:", "tab:cyan",
                 "detector first alert, median")
            line([c.baseline_delay_median_s for c in cs], "o-", "tab:grey",
                 "baseline default threshold, median")
            line([c.baseline_delay_p95_s for c in cs], "s--", "tab:grey",
                 "baseline default threshold, p95")
            line([c.matched_delay_median_s for c in cs], "o-", "tab:red",
                 f"baseline {thr:g} rad/s (FA-matched), median")
            line([c.matched_delay_p95_s for c in cs], "s--", "tab:red",
                 f"baseline {thr:g} rad/s (FA-matched), p95")
            for c, xv in zip(cs, x):
                ax.annotate(f"{c.detection_rate:.0%}" if math.isfinite(c.detection_rate)
                            else "", (xv, 1.2), fontsize=6, color="tab:blue", ha="center")
                ax.annotate(f"{c.matched_detection_rate:.0%}"
                            if math.isfinite(c.matched_detection_rate) else "",
                            (xv, 1.7), fontsize=6, color="tab:red", ha="center")
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_ylim(1.0, 2e4)
            ax.set_title(f"Model {model}, {shape} (delay from onset, detected runs; "
                         "numbers: detection rate)", fontsize=9)
            ax.grid(True, which="both", alpha=0.3)
            if row == 1:
                ax.set_xlabel("shorted fraction delta (%)")
            if col == 0:
                ax.set_ylabel("detection delay (ms)")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=4, fontsize=7)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    path = out_dir / "delay_vs_ratio.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    written.append(path)

    fig, axes = plt.subplots(2, 2, figsize=(12, 8.5), sharey=True)
    all_fa = next((f for f in summary.false_alarms if f.group == "all healthy"), None)
    wh = all_fa.wheel_hours if all_fa is not None else 0.0
    floor = 0.5 / wh if wh else 1e-3
    for row, straight in enumerate((False, True)):
        for col, model in enumerate(("A", "B")):
            ax = axes[row, col]
            pts = summary.detector_points_straight if straight else summary.detector_points
            keys = sorted((k for k in pts if k.startswith(model + ":")),
                          key=lambda k: float(k[2:]))
            cmap = plt.get_cmap("viridis")
            for n, key in enumerate(keys):
                color = cmap(n / max(1, len(keys) - 1))
                fa = np.array([max(p.per_wheel_h_straight if straight else p.per_wheel_h, floor)
                               for p in summary.sweep])
                det = np.array([(p.detection_straight if straight else p.detection)
                                .get(key, math.nan) for p in summary.sweep])
                ax.plot(fa, det * 100, "-", color=color,
                        label=f"baseline sweep, delta {float(key[2:]):.0%}")
                own = (summary.detector_false_straight_per_wheel_h if straight
                       else (all_fa.per_wheel_h if all_fa is not None else math.nan))
                ax.plot([max(own, floor)], [pts[key] * 100], "*", color=color, ms=12,
                        markeredgecolor="k")
            ax.set_xscale("log")
            ax.axvline(TARGET_FALSE_ALARMS_PER_WHEEL_H, color="grey", ls="--", lw=1)
            where = "straight-line missions" if straight else "all missions"
            ax.set_title(f"Model {model}, {where}: baseline sweep (lines), default detector "
                         "(stars)", fontsize=9)
            ax.grid(True, which="both", alpha=0.3)
            if row == 1:
                ax.set_xlabel("false alarms per wheel-hour (healthy driving)")
            if col == 0:
                ax.set_ylabel("detection rate (%)")
    axes[0, 1].legend(fontsize=7, loc="lower right")
    fig.text(0.01, 0.005, f"Zero false alarms are drawn at {floor:.3g}/wheel-h. Dashed: the "
             "1 per wheel-hour target.", fontsize=7)
    fig.tight_layout(rect=(0, 0.02, 1, 1))
    path = out_dir / "detection_vs_false_alarms.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    written.append(path)
    return written
