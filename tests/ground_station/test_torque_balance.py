"""The rover torque balance that helps name a short's model: its spread is the one the drive
shows just before the change, never less than the configured steady-driving spread."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ground_station.fdi import RoverFdi
from protocols.motor import TABLE_I

CHANGE_S = 5.0
LOOK_S = CHANGE_S + 0.25
DELTA_B = 0.1


def _fdi_with_history(turn_before_change: bool) -> RoverFdi:
    """Four wheels at 100 Hz; from CHANGE_S wheel 2 draws the current a Model B 10 % short
    needs (Kt down by (1 - delta)^2). With ``turn_before_change`` the left and right wheels'
    currents swing against each other in the second before the change (a turn), and the
    rover's total load swings with them."""
    fdi = RoverFdi("r1")
    t = np.arange(0.0, LOOK_S + 1e-9, 0.01)
    for wheel in (1, 2, 3, 4):
        current = np.full(t.size, 0.5)
        if turn_before_change and wheel in (1, 3):
            swing = (t > CHANGE_S - 1.2) & (t < CHANGE_S)
            current[swing] += 0.25 * np.sin(2 * np.pi * (t[swing] - CHANGE_S) / 0.6)
        if wheel == 2:
            current[t >= CHANGE_S] = 0.5 / (1.0 - DELTA_B) ** 2
        recent = fdi._wheels[wheel].recent
        recent.extend(zip(t.tolist(), current.tolist(), [14.0] * t.size))
    return fdi


def _llr(fdi: RoverFdi) -> float:
    verdict = SimpleNamespace(change_t_s=CHANGE_S, ratio_b=DELTA_B)
    llr = fdi._torque_balance(fdi._wheels[2], verdict, LOOK_S)  # type: ignore[arg-type]
    assert llr is not None
    return llr


def test_steady_driving_keeps_the_configured_spread() -> None:
    fdi = _fdi_with_history(turn_before_change=False)
    cfg = fdi.config
    mu = TABLE_I.torque_constant_nm_a * (2 * DELTA_B - DELTA_B ** 2) * 0.5 / (1 - DELTA_B) ** 2
    window = LOOK_S - CHANGE_S - cfg.torque_skip_s
    sigma2 = cfg.torque_sigma_nm ** 2 * (cfg.torque_final_s - cfg.torque_skip_s) / window
    # The jump is exactly the Model B one: ln p(B)/p(A) = mu^2 / (2 sigma^2).
    assert _llr(fdi) == pytest.approx(mu * mu / (2 * sigma2), rel=1e-6)


def test_a_turn_just_before_the_change_widens_the_spread() -> None:
    steady = _llr(_fdi_with_history(turn_before_change=False))
    turning = _llr(_fdi_with_history(turn_before_change=True))
    assert steady > 3.0
    # The same jump, but the drive moved the total load by far more than that a moment
    # earlier: the balance may lean, it may not decide.
    assert 0.0 < turning < 0.2 * steady


def _late_llr(turn_s: tuple[float, float] | None, rate_hz: float, late_s: float = 0.0) -> float:
    """The balance's last look (torque_late_s after a change at 6 s) of a rover fed through
    :meth:`RoverFdi.on_sample` at ``rate_hz``: wheel 2 draws a Model B 10 % short's current
    from the change on; within ``turn_s`` the left wheels swing (a turn) several seconds
    before it, where the last look measures the drive's own spread."""
    fdi = RoverFdi("r1")
    change_s = 6.0
    look_s = change_s + fdi.config.torque_late_s + late_s
    t = np.arange(0.0, look_s + 1e-9, 1.0 / rate_hz)
    for k, t_k in enumerate(t.tolist()):
        for wheel in (1, 2, 3, 4):
            current = 0.5
            if turn_s is not None and wheel in (1, 3) and turn_s[0] < t_k < turn_s[1]:
                current += 0.25 * np.sin(2 * np.pi * (t_k - turn_s[0]) / 0.6)
            if wheel == 2 and t_k >= change_s:
                current = 0.5 / (1.0 - DELTA_B) ** 2
            fdi.on_sample(t_k, wheel, current, 14.0, 0.5 * 4.0 + 0.35 * 14.0 + 1e-4 * (k % 7))
    verdict = SimpleNamespace(change_t_s=change_s, ratio_b=DELTA_B)
    llr = fdi._torque_balance(fdi._wheels[2], verdict, look_s)  # type: ignore[arg-type]
    assert llr is not None
    return llr


@pytest.mark.parametrize("rate_hz", [100.0, 200.0])
def test_the_last_look_measures_the_drives_spread_at_any_rate(rate_hz: float) -> None:
    # The last look's earlier moments lie up to 6 s back: a fixed 512 samples (5.1 s at
    # 100 Hz, 2.6 s at 200 Hz) held none of them, and the look fell back to the steady
    # spread however the drive had moved its load (a climb that began 2 s after a growing
    # Model A short's change point read as Model B at 258 nats).
    steady = _late_llr(None, rate_hz)
    turning = _late_llr((2.6, 4.0), rate_hz)
    assert steady > 3.0
    assert 0.0 < turning < 0.2 * steady
    # A look taken half a second after its time (the next sample the judgement sees) too.
    assert 0.0 < _late_llr((2.1, 4.0), rate_hz, late_s=0.5) < 0.2 * _late_llr(None, rate_hz, 0.5)


@pytest.mark.parametrize(("model", "ratio", "rep"), [("A", 0.3, 0), ("A", 0.3, 4),
                                                     ("B", 0.1, 3)])
def test_campaign_shorts_at_a_turn_get_the_right_model(model: str, ratio: float,
                                                       rep: int) -> None:
    """Campaign runs whose short began as the rover came out of a turn: the turn's load change
    read as the torque balance of the other model (at up to 29 nats) and overturned the
    electrical evidence. (The Model A 70 % run whose short turned the rover is not here: the
    cap on the balance makes it a tie, which the ">= 0 is A" rule happens to get right.)"""
    from rover_hil.campaign import CampaignConfig, FaultShape, fault_spec
    from rover_hil.runner import simulate_chunk
    from rover_hil.scoring import score_run

    spec = fault_spec(CampaignConfig.full(), model, ratio, FaultShape.ABRUPT, rep)
    score = score_run(simulate_chunk([spec])[0]).detector[0]
    assert score.detected and score.isolated
    assert score.model == model


def test_a_conflict_of_both_capped_sources_waits_for_the_estimate() -> None:
    """Campaign run late start B 20 %, rep 4: the monitor starts while the short is on, and at
    the change the test places the electrical fits and the torque balance both saturate, for A
    and for B. Their capped sum is 0, and the lifecycle used to confirm that tie as A 0.48 at
    its 0.9 s. Now the suspicion waits for more evidence and is confirmed as B; and not by the
    change fit's 0.099 against its own baseline while the estimate's B 0.19 is a few blocks
    from standing: it waits for that too, and the run passes its family's definition."""
    from rover_hil.campaign import CampaignConfig, late_start_spec
    from rover_hil.runner import simulate_chunk
    from rover_hil.scoring import score_run

    spec = late_start_spec(CampaignConfig.full(), "B", 4)
    result = simulate_chunk([spec])[0]
    wheel = spec.faults[0].wheel
    confirmed = [a for a in result.alerts
                 if a.wheel == wheel and a.state.value in ("confirmed", "updated")]
    assert confirmed, "the short is confirmed"
    assert confirmed[0].model == "B"
    assert all(a.model == "B" for a in confirmed)
    assert all(a.wheel == wheel for a in result.alerts if a.kind.value == "short_circuit")
    assert confirmed[0].ratio is not None and abs(confirmed[0].ratio - 0.2) <= 0.05
    assert score_run(result).passed


_TIMES = st.one_of(st.floats(-1.0, 1.0, allow_nan=False), st.sampled_from(
    [0.0, -0.0, 0.5, float("nan"), float("inf"), -float("inf")]))


@settings(max_examples=300, deadline=None)
@given(steps=st.lists(st.one_of(st.floats(0.0, 0.05), st.floats(-0.05, 0.0),
                                st.just(float("nan"))), max_size=40),
       bounds=st.lists(st.tuples(_TIMES, _TIMES, st.booleans()), min_size=1, max_size=6))
def test_a_window_of_recent_samples_is_what_filtering_them_gives(
        steps: list[float], bounds: list[tuple[float, float, bool]]) -> None:
    """The torque balance's windows (bisected where the times never decrease): the samples
    a filter on the time keeps, in their order, for times that step back, repeat or are NaN."""
    from ground_station.fdi import _TimeRows

    t, rows = 0.0, []
    for k, step in enumerate(steps):
        if step == step:
            t += step
        rows.append((t if step == step else step, float(k), -float(k)))  # (NaN: a NaN time)
    recent = _TimeRows(rows)
    for lo, hi, closed in bounds:
        want = ([s for s in rows if lo <= s[0] <= hi] if closed
                else [s for s in rows if lo <= s[0] < hi])
        assert repr(recent.within(lo, hi, closed)) == repr(want)
