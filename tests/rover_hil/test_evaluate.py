"""The evaluation campaign: scoring on hand-made alert lists, the link nuisances, and a tiny
campaign end to end (files written, numbers consistent, independent of the worker count)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocols.alerts import AlertKind, AlertRecord, AlertState
from rover_hil.campaign import (
    CampaignConfig,
    FaultShape,
    LinkNuisance,
    campaign_specs,
    held,
    link_frames,
    quantise,
)
from rover_hil.cli import build_parser
from rover_hil.evaluate import evaluate, run_campaign, score_result
from rover_hil.scoring import (
    FaultTruth,
    Silence,
    alarms_to_records,
    binomial_lower_bound,
    count_false_alarms,
    first_in_bins,
    healthy_exposure_h,
    nearest_rank,
    score_fault_run,
    score_silences,
    time_bins,
)

SC, LOST = AlertKind.SHORT_CIRCUIT, AlertKind.TELEMETRY_LOST
SUS, CONF, CLR = AlertState.SUSPECTED, AlertState.CONFIRMED, AlertState.CLEARED


def rec(wheel: int | None, state: AlertState, t: float, model: str | None = None,
        ratio: float | None = None, kind: AlertKind = SC) -> AlertRecord:
    return AlertRecord("r", wheel, kind, state, model, ratio, t)


TRUTH = FaultTruth(wheel=2, model="A", ratio=0.10, onset_s=10.0, ramp_s=0.0, end_s=15.0)


# ----------------------------------------------------------------------------- scoring

def test_detection_delay_model_and_ratio_from_the_confirmed_record() -> None:
    alerts = [rec(2, SUS, 10.02, "A", 0.12), rec(2, CONF, 10.25, "A", 0.11)]
    s = score_fault_run(alerts, TRUTH)
    assert s.detected and s.isolated and s.model_right and s.model_right_within_1s
    assert s.delay_s == pytest.approx(0.25)
    assert s.suspected_delay_s == pytest.approx(0.02)
    assert s.ratio_error_at_alert == pytest.approx(0.01)
    assert s.false_alarms == 0


def test_no_confirmation_is_a_miss_even_with_a_suspicion() -> None:
    s = score_fault_run([rec(2, SUS, 10.5, "A", 0.1), rec(2, CLR, 11.5)], TRUTH)
    assert not s.detected and s.delay_s is None and s.isolated is None
    assert s.suspected_delay_s == pytest.approx(0.5)
    assert not s.model_right_within_1s


def test_wrong_wheel_first_breaks_isolation_and_counts_as_a_false_alarm() -> None:
    alerts = [rec(4, CONF, 10.3, "A", 0.1), rec(2, CONF, 10.6, "A", 0.1)]
    s = score_fault_run(alerts, TRUTH)
    assert s.detected and s.isolated is False
    assert s.delay_s == pytest.approx(0.6)
    assert s.false_alarms == 1


def test_a_confirmation_before_the_onset_is_a_false_alarm_not_a_detection() -> None:
    alerts = [rec(2, CONF, 9.0, "A", 0.1), rec(2, CLR, 9.8)]
    s = score_fault_run(alerts, TRUTH)
    assert not s.detected
    assert s.false_alarms == 1


def test_records_after_the_window_are_ignored() -> None:
    assert not score_fault_run([rec(2, CONF, 15.5, "A", 0.1)], TRUTH).detected


def test_model_right_and_within_one_second() -> None:
    wrong = score_fault_run([rec(2, CONF, 10.3, "B", 0.01)], TRUTH)
    assert wrong.detected and wrong.model_right is False and not wrong.model_right_within_1s
    late = score_fault_run([rec(2, CONF, 11.4, "A", 0.1)], TRUTH)
    assert late.model_right and not late.model_right_within_1s
    undecided = score_fault_run([rec(2, CONF, 10.3, None, None)], TRUTH)
    assert undecided.model_right is False and undecided.ratio_error_at_alert is None


def test_ramped_fault_ratio_error_against_delta_at_alert_and_final() -> None:
    ramp = FaultTruth(wheel=1, model="B", ratio=0.2, onset_s=5.0, ramp_s=2.0, end_s=10.0)
    assert ramp.delta_at(4.9) == 0.0
    assert ramp.delta_at(6.0) == pytest.approx(0.1)
    assert ramp.delta_at(8.0) == pytest.approx(0.2)
    s = score_fault_run([rec(1, CONF, 6.0, "B", 0.12)], ramp)
    assert s.ratio_error_at_alert == pytest.approx(0.02)
    assert s.ratio_error_final == pytest.approx(0.08)
    assert s.delay_s == pytest.approx(1.0)  # from the start of the ramp


def test_false_alarm_counting_ignores_other_kinds_and_states() -> None:
    alerts = [rec(1, SUS, 1.0), rec(1, CONF, 1.2, "A", 0.1), rec(1, CLR, 3.0),
              rec(3, CONF, 4.0, "B", 0.02), rec(2, SUS, 5.0, kind=LOST),
              rec(2, CONF, 5.7, kind=LOST)]
    assert count_false_alarms(alerts) == 2
    assert count_false_alarms(alerts, FaultTruth(3, "B", 0.02, 3.0, 0.0, 9.0)) == 1


def test_healthy_exposure() -> None:
    assert healthy_exposure_h(3600.0) == pytest.approx(4.0)
    truth = FaultTruth(1, "A", 0.1, onset_s=1800.0, ramp_s=0.0, end_s=3600.0)
    assert healthy_exposure_h(3600.0, truth) == pytest.approx(3.5)


def test_silences_lost_alerts_misfires_and_shorts() -> None:
    silences = [Silence(3, 10.0, 1.2)]
    alerts = [rec(3, SUS, 10.31, kind=LOST), rec(3, CONF, 11.01, kind=LOST),
              rec(3, CLR, 11.2, kind=LOST), rec(1, SUS, 20.0, kind=LOST),
              rec(3, SUS, 12.0, "A", 0.1)]
    s = score_silences(alerts, silences)
    assert (s.silences, s.suspected, s.confirmed) == (1, 1, 1)
    assert s.misfires == 1
    assert s.shorts_near_silence == 1
    assert score_silences([], silences).suspected == 0


def test_first_in_bins_one_alarm_per_bin_and_column() -> None:
    t = np.arange(0.0, 3.0, 0.5)  # bins of 1 s: 0 0 1 1 2 2
    alarm = np.array([[1, 0], [1, 1], [0, 0], [1, 0], [1, 1], [1, 1]], dtype=bool)
    got = first_in_bins(alarm, time_bins(t, 1.0))
    assert got.tolist() == [[True, False], [False, True], [False, False], [True, False],
                            [True, True], [False, False]]
    records = alarms_to_records(t, got)
    assert [(r.wheel, r.t) for r in records] == [(1, 0.0), (2, 0.5), (1, 1.5), (1, 2.0),
                                                  (2, 2.0)]
    # A bin boundary on the onset: the first alarm after the onset is always a record.
    bins = time_bins(t, 1.0, origin_s=0.25)
    assert bins.tolist() == [-1, 0, 0, 1, 1, 2]


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(0.0, 1.0), min_size=1, max_size=60), st.floats(0.0, 1.0),
       st.floats(0.0, 1.0))
def test_baseline_alarm_count_grows_as_the_threshold_falls(values: list[float], a: float,
                                                           b: float) -> None:
    mag = np.array(values)[:, None]
    bins = time_bins(np.arange(len(values)) * 0.1, 1.0)
    lo, hi = min(a, b), max(a, b)
    assert first_in_bins(mag > lo, bins).sum() >= first_in_bins(mag > hi, bins).sum()


def test_statistics_helpers() -> None:
    assert nearest_rank(list(range(1, 11)), 0.95) == 10
    assert nearest_rank([3.0], 0.5) == 3.0
    assert math.isnan(nearest_rank([], 0.5))
    assert binomial_lower_bound(10, 10) == pytest.approx(0.05 ** 0.1)
    assert binomial_lower_bound(0, 10) == 0.0
    assert 0.0 < binomial_lower_bound(5, 10) < 0.5


# ---------------------------------------------------------------------------- the wire

def test_quantise_to_the_frame_steps_and_range() -> None:
    got = quantise([0.12344, -0.0006, 1e9], 0.001)
    assert got[0] == pytest.approx(0.123)
    assert got[1] == pytest.approx(-0.001)
    assert got[2] == pytest.approx(32.767)


def test_link_frames_drop_silence_duplicate_and_order() -> None:
    n = 2000
    t = np.arange(n) * 0.01
    vals = np.tile(np.arange(n, dtype=float)[:, None], (1, 4))
    link = LinkNuisance(drop_fraction=0.03, duplicate_fraction=0.02, jitter_s=0.003,
                        late_fraction=0.02, silences=(Silence(2, 5.0, 1.0),))
    fr = link_frames(t, vals, vals, vals, link, np.random.default_rng(3))
    assert np.all(np.diff(fr.arrival_s) >= 0)
    silent = (fr.wheel == 2) & (fr.t_s >= 5.0) & (fr.t_s < 6.0)
    assert not silent.any()
    lost = 1.0 - fr.sent.mean()
    assert 0.03 < lost < 0.05  # 3 % random plus 100 of 8000 samples silenced
    assert fr.counts["duplicated"] > 0 and fr.counts["late"] > 0
    assert fr.arrival_s.size == fr.counts["sent"] + fr.counts["duplicated"]
    # Late frames keep their timestamps: some arrive behind a newer frame of the same wheel.
    w1 = fr.t_s[fr.wheel == 1]
    assert np.any(np.diff(w1) < 0)
    same = link_frames(t, vals, vals, vals, link, np.random.default_rng(3))
    assert np.array_equal(same.t_s, fr.t_s)


def test_held_repeats_the_last_delivered_sample() -> None:
    v = np.arange(5, dtype=float)[:, None] * np.ones((1, 4))
    sent = np.ones((5, 4), dtype=bool)
    sent[2:4, 1] = False
    h = held(v, sent)
    assert h[:, 1].tolist() == [0.0, 1.0, 1.0, 1.0, 4.0]
    assert h[:, 0].tolist() == [0.0, 1.0, 2.0, 3.0, 4.0]


def test_specs_are_drawn_from_the_seed() -> None:
    cfg = CampaignConfig.quick(seed=5)
    a, b = campaign_specs(cfg), campaign_specs(cfg)
    assert [s.describe() for s in a[0] + a[1]] == [s.describe() for s in b[0] + b[1]]
    other = campaign_specs(CampaignConfig.quick(seed=6))
    assert [s.describe() for s in a[0]] != [s.describe() for s in other[0]]
    lo, hi = cfg.onset_range_s
    for spec in a[0]:
        assert spec.fault is not None and lo <= spec.fault.schedule.onset_s <= hi
        assert spec.duration_s == pytest.approx(spec.fault.schedule.onset_s + cfg.post_onset_s,
                                                abs=0.01)
    full = CampaignConfig.full()
    assert full.healthy_hours >= 10.0


def test_cli_options() -> None:
    args = build_parser(["evaluate"]).parse_args(
        ["evaluate", "--out", "x", "--quick", "--workers", "3", "--seed", "7"])
    assert (args.quick, args.workers, args.seed, str(args.out)) == (True, 3, 7, "x")


# ------------------------------------------------------------------ a tiny campaign

TINY = CampaignConfig(
    seed=11, models=("A", "B"), ratios=(0.3,), shapes=(FaultShape.ABRUPT,), runs_per_cell=1,
    target_cells=(), onset_range_s=(3.0, 3.5), post_onset_s=1.5, profiles=("link",),
    healthy_runs_per_profile=1, healthy_duration_s=8.0, fault_chunk=2, healthy_chunk=1)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    out = tmp_path_factory.mktemp("eval")
    evaluate(TINY, out, mode="test", workers=1)
    return out, json.loads((out / "evaluation.json").read_text())


@pytest.mark.slow
def test_tiny_campaign_writes_its_files(tiny: tuple[Path, dict[str, Any]]) -> None:
    out, doc = tiny
    for name in ("evaluation.md", "evaluation.json", "delay_vs_ratio.png",
                 "detection_vs_false_alarms.png"):
        assert (out / name).stat().st_size > 0
    assert doc["meta"]["fault_runs"] == 2 and doc["meta"]["healthy_runs"] == 1
    text = (out / "evaluation.md").read_text()
    assert "| A | 30% | abrupt | 1 |" in text and "| B | 30% | abrupt | 1 |" in text
    assert "## Targets" in text and "per wheel-h" in text


@pytest.mark.slow
def test_tiny_campaign_numbers_are_consistent(tiny: tuple[Path, dict[str, Any]]) -> None:
    _, doc = tiny
    runs = doc["runs"]
    cells = {(c["model"], c["ratio"]): c for c in doc["summary"]["cells"]}
    for r in runs:
        assert r["score"] == json.loads(json.dumps(score_result(r)))  # re-scored from raw
        if r["kind"] != "fault":
            continue
        c = cells[(r["fault"]["model"], r["fault"]["ratio"])]
        assert c["runs"] == 1
        assert c["detected"] == int(r["score"]["detector"]["detected"])
        confirmed = [a for a in r["alerts"] if a["kind"] == "short_circuit"
                     and a["state"] == "confirmed" and a["wheel"] == r["fault"]["wheel"]
                     and a["t"] >= r["fault"]["onset_s"]]
        assert bool(confirmed) == r["score"]["detector"]["detected"]
        if confirmed:
            assert r["score"]["detector"]["delay_s"] == pytest.approx(
                confirmed[0]["t"] - r["fault"]["onset_s"])
    # A 30 % short is large: the default detector must catch both models.
    assert all(c["detected"] == 1 for c in cells.values())
    healthy = next(f for f in doc["summary"]["false_alarms"] if f["group"] == "all healthy")
    h_runs = [r for r in runs if r["kind"] == "healthy"]
    assert healthy["false_alarms"] == sum(r["score"]["false_alarms"] for r in h_runs)
    assert healthy["wheel_hours"] == pytest.approx(4 * 8.0 / 3600)
    assert healthy["silences"] == sum(len(r["link"]["silences"]) for r in h_runs)
    assert healthy["shorts_near_silence"] == 0
    sweep = doc["summary"]["sweep"]
    rates = [p["per_wheel_h"] for p in sweep]
    assert all(a >= b for a, b in zip(rates, rates[1:]))  # thresholds ascend


@pytest.mark.slow
def test_results_do_not_depend_on_the_worker_count(tiny: tuple[Path, dict[str, Any]]) -> None:
    _, doc = tiny
    again = run_campaign(TINY, workers=2)
    for r in again:
        r["score"] = score_result(r)
    assert json.loads(json.dumps(again)) == doc["runs"]
