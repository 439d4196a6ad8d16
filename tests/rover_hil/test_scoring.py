"""Scoring of campaign runs on hand-made alert lists: every family by its own definition."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocols.alerts import AlertKind, AlertRecord, AlertState
from rover_hil.results import Family, FaultTruth, Silence
from rover_hil.scoring import (
    alarms_to_records,
    binomial_lower_bound,
    count_false_alarms,
    first_in_bins,
    healthy_exposure_h,
    nearest_rank,
    passed,
    score_fault,
    score_fault_run,
    score_silences,
    time_bins,
)

SC, LOST = AlertKind.SHORT_CIRCUIT, AlertKind.TELEMETRY_LOST
SUS, CONF, CLR = AlertState.SUSPECTED, AlertState.CONFIRMED, AlertState.CLEARED


def rec(wheel: int | None, state: AlertState, t: float, model: str | None = None,
        ratio: float | None = None, kind: AlertKind = SC, detail: str = "") -> AlertRecord:
    return AlertRecord("r", wheel, kind, state, model, ratio, t, detail)


TRUTH = FaultTruth(wheel=2, model="A", ratio=0.10, onset_s=10.0, ramp_s=0.0, end_s=15.0)


def test_first_alert_and_first_confirmed_are_scored_separately() -> None:
    alerts = [rec(2, SUS, 10.02, "A", 0.12), rec(2, CONF, 10.25, "A", 0.11)]
    s = score_fault_run(alerts, TRUTH)
    assert s.detected and s.isolated and s.model_right and s.model_right_within_1s
    assert s.delay_s == pytest.approx(0.25)
    assert s.first_alert_delay_s == pytest.approx(0.02)
    assert s.ratio_error_at_alert == pytest.approx(0.01)
    assert passed(Family.ABRUPT, [s]) is True


def test_a_re_emitted_confirmation_moves_the_last_ratio_not_the_first() -> None:
    alerts = [rec(2, CONF, 10.3, "B", 0.20), rec(2, CONF, 11.0, "A", 0.105)]
    s = score_fault_run(alerts, TRUTH)
    assert s.delay_s == pytest.approx(0.3) and s.model == "B" and s.model_right is False
    assert s.ratio_error_at_alert == pytest.approx(0.10)
    assert (s.last_model, s.last_ratio) == ("A", 0.105)
    assert s.last_ratio_error == pytest.approx(0.005)


def test_no_confirmation_is_a_miss_even_with_a_suspicion() -> None:
    s = score_fault_run([rec(2, SUS, 10.5, "A", 0.1), rec(2, CLR, 11.5)], TRUTH)
    assert not s.detected and s.delay_s is None and s.isolated is None
    assert s.first_alert_delay_s == pytest.approx(0.5)
    assert not s.model_right_within_1s
    assert passed(Family.ABRUPT, [s]) is False


def test_wrong_wheel_first_breaks_isolation_and_counts_as_a_false_alarm() -> None:
    alerts = [rec(4, CONF, 10.3, "A", 0.1), rec(2, CONF, 10.6, "A", 0.1)]
    s = score_fault_run(alerts, TRUTH)
    assert s.detected and s.isolated is False
    assert s.delay_s == pytest.approx(0.6)
    assert count_false_alarms(alerts, TRUTH) == 1


def test_a_confirmation_before_the_onset_is_a_false_alarm_not_a_detection() -> None:
    alerts = [rec(2, CONF, 9.0, "A", 0.1), rec(2, CLR, 9.8)]
    assert not score_fault_run(alerts, TRUTH).detected
    assert count_false_alarms(alerts, TRUTH) == 1


def test_records_after_the_window_are_ignored() -> None:
    assert not score_fault_run([rec(2, CONF, 15.5, "A", 0.1)], TRUTH).detected


def test_ramped_fault_ratio_error_against_delta_at_alert_and_final() -> None:
    ramp = FaultTruth(wheel=1, model="B", ratio=0.2, onset_s=5.0, ramp_s=2.0, end_s=10.0)
    assert ramp.delta_at(4.9) == 0.0
    assert ramp.delta_at(6.0) == pytest.approx(0.1)
    assert ramp.delta_at(8.0) == pytest.approx(0.2)
    s = score_fault_run([rec(1, CONF, 6.0, "B", 0.12)], ramp)
    assert s.ratio_error_at_alert == pytest.approx(0.02)
    assert s.ratio_error_final == pytest.approx(0.08)
    assert s.delay_s == pytest.approx(1.0)  # from the start of the ramp


def test_power_on_counts_from_the_first_motion_within_five_seconds() -> None:
    truth = FaultTruth(3, "B", 0.2, onset_s=0.0, ramp_s=0.0, end_s=8.0, reference_s=0.4,
                       deadline_s=5.4)
    good = score_fault([rec(3, CONF, 2.4, "B", 0.23)], truth)
    assert good.delay_s == pytest.approx(2.0) and good.in_time
    assert passed(Family.POWER_ON, [good]) is True
    late = score_fault([rec(3, CONF, 5.6, "B", 0.2)], truth)
    assert late.in_time is False and passed(Family.POWER_ON, [late]) is False
    wrong_model = score_fault([rec(3, CONF, 2.0, "A", 0.2)], truth)
    assert passed(Family.POWER_ON, [wrong_model]) is False
    far = score_fault([rec(3, CONF, 2.0, "B", 0.26)], truth)
    assert passed(Family.POWER_ON, [far]) is False
    assert passed(Family.LATE_START, [good]) is True


def test_growing_needs_the_deadline_and_every_checkpoint() -> None:
    # 1 %/s from t = 5 to 30 %: Model A confirmed by delta 10 % (t = 15), checkpoints at
    # 10, 15, 20, 25, 30 % (t = 15, 20, 25, 30, 35).
    cps = (15.0, 20.0, 25.0, 30.0, 35.0)
    truth = FaultTruth(1, "A", 0.30, onset_s=5.0, ramp_s=30.0, end_s=36.0, deadline_s=15.0,
                       checkpoints_s=cps)
    follow = [rec(1, CONF, 14.0, "A", 0.09)] + [
        rec(1, CONF, t, "A", round(0.01 * (t - 5.0) + 0.02, 3)) for t in (19.0, 24.0, 29.0, 34.0)]
    s = score_fault(follow, truth)
    assert s.in_time and [c.within for c in s.checkpoints] == [True] * 5
    assert s.checkpoints[1].truth == pytest.approx(0.15)
    assert s.checkpoints[1].reported == pytest.approx(0.16)
    assert passed(Family.GROWING, [s]) is True
    stale = score_fault(follow[:1], truth)  # never updates its delta
    assert [c.within for c in stale.checkpoints] == [True, False, False, False, False]
    assert passed(Family.GROWING, [stale]) is False
    assert passed(Family.GROWING, [score_fault([rec(1, CONF, 16.0, "A", 0.11)],
                                               truth)]) is False


def test_intermittent_needs_the_word_and_the_shorted_delta() -> None:
    truth = FaultTruth(4, "A", 0.3, onset_s=10.0, ramp_s=0.0, end_s=20.0, period_s=1.0,
                       duty=0.4)
    assert truth.delta_at(10.2) == pytest.approx(0.3) and truth.delta_at(10.7) == 0.0
    flagged = score_fault([rec(4, CONF, 11.7, "A", 0.28, detail="intermittent contact")], truth)
    # Scored against the shorted delta, even at an instant between contacts.
    assert flagged.ratio_error_at_alert == pytest.approx(0.02)
    assert flagged.intermittent_flagged and passed(Family.INTERMITTENT, [flagged]) is True
    plain = score_fault([rec(4, CONF, 11.2, "A", 0.3, detail="statistic 4.1")], truth)
    assert not plain.intermittent_flagged and passed(Family.INTERMITTENT, [plain]) is False


def test_two_faults_are_scored_per_wheel_and_isolate_to_either() -> None:
    a = FaultTruth(1, "A", 0.1, onset_s=10.0, ramp_s=0.0, end_s=18.0)
    b = FaultTruth(4, "B", 0.3, onset_s=13.0, ramp_s=0.0, end_s=18.0)
    alerts = [rec(1, CONF, 10.8, "A", 0.11), rec(4, CONF, 13.9, "B", 0.29)]
    scores = [score_fault(alerts, f, [1, 4]) for f in (a, b)]
    assert all(s.detected and s.isolated for s in scores)
    assert passed(Family.TWO_FAULTS, scores) is True
    assert count_false_alarms(alerts, [a, b]) == 0
    # Wheel 4 confirmed before its own onset: a false alarm, and that wheel is not detected.
    early = [rec(1, CONF, 10.8, "A", 0.11), rec(4, CONF, 12.0, "B", 0.29)]
    assert count_false_alarms(early, [a, b]) == 1
    assert passed(Family.TWO_FAULTS, [score_fault(early, f, [1, 4]) for f in (a, b)]) is False


def test_false_alarm_counting_ignores_other_kinds_and_states() -> None:
    alerts = [rec(1, SUS, 1.0), rec(1, CONF, 1.2, "A", 0.1), rec(1, CLR, 3.0),
              rec(3, CONF, 4.0, "B", 0.02), rec(2, SUS, 5.0, kind=LOST),
              rec(2, CONF, 5.7, kind=LOST)]
    assert count_false_alarms(alerts) == 2
    assert count_false_alarms(alerts, FaultTruth(3, "B", 0.02, 3.0, 0.0, 9.0)) == 1


def test_a_re_emitted_false_alarm_is_one_alarm_but_a_new_confirmation_is_another() -> None:
    alerts = [rec(1, SUS, 1.0), rec(1, CONF, 1.8, "A", 0.1), rec(1, CONF, 2.5, "A", 0.12),
              rec(1, CLR, 4.0), rec(1, SUS, 6.0), rec(1, CONF, 6.8, "A", 0.1),
              rec(2, CONF, 7.0, "B", 0.2)]
    assert count_false_alarms(alerts) == 3
    assert count_false_alarms(alerts, merge_reemitted=False) == 4


def test_healthy_exposure_counts_only_what_the_monitor_heard() -> None:
    assert healthy_exposure_h(3600.0) == pytest.approx(4.0)
    truth = FaultTruth(1, "A", 0.1, onset_s=1800.0, ramp_s=0.0, end_s=3600.0)
    assert healthy_exposure_h(3600.0, truth) == pytest.approx(3.5)
    assert healthy_exposure_h(3600.0, start_s=1800.0) == pytest.approx(2.0)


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
    assert time_bins(t, 1.0, origin_s=0.25).tolist() == [-1, 0, 0, 1, 1, 2]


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
