"""The alert lifecycle table: hysteresis, de-duplication, rate limit, timestamps."""

from __future__ import annotations

import pytest

from ground_station.errors import ConfigError
from ground_station.lifecycle import (
    TRANSITIONS,
    AlertLifecycle,
    AlertSequence,
    Event,
    LifecycleConfig,
    Phase,
)
from protocols.alerts import AlertKind, AlertRecord, AlertState

CFG = LifecycleConfig(confirm_hold_s=0.2, confirm_max_s=1.0, drop_hold_s=0.5, clear_hold_s=2.0,
                      rearm_s=2.0, burst=2, refill_s=60.0)


def _drive(life: AlertLifecycle, pattern: list[tuple[float, float, bool]],
           dt: float = 0.01, **kw: object) -> list[AlertRecord]:
    """Feed ``(t0, t1, active)`` stretches at ``dt``; collect the records."""
    out = []
    for t0, t1, active in pattern:
        n = int(round((t1 - t0) / dt))
        for k in range(n):
            rec = life.update(round(t0 + k * dt, 6), active, **kw)  # type: ignore[arg-type]
            if rec is not None:
                out.append(rec)
    return out


def test_table_is_explicit_and_closed() -> None:
    assert TRANSITIONS[(Phase.IDLE, Event.RAISE)] == (Phase.SUSPECTED, AlertState.SUSPECTED)
    assert TRANSITIONS[(Phase.SUSPECTED, Event.CONFIRM)] == (Phase.CONFIRMED,
                                                             AlertState.CONFIRMED)
    assert TRANSITIONS[(Phase.CONFIRMED, Event.CLEAR)] == (Phase.IDLE, AlertState.CLEARED)
    # Every transition changes the phase but the update of a confirmed alert, which carries a
    # new model or ratio: no identical record repeats.
    loops = [(phase, ev) for (phase, ev), (nxt, _) in TRANSITIONS.items() if phase is nxt]
    assert loops == [(Phase.CONFIRMED, Event.UPDATE)]
    assert TRANSITIONS[(Phase.CONFIRMED, Event.UPDATE)] == (Phase.CONFIRMED, AlertState.UPDATED)


def test_suspected_confirmed_cleared_with_hysteresis_and_frame_times() -> None:
    life = AlertLifecycle("r1", 2, AlertKind.SHORT_CIRCUIT, CFG)
    recs = _drive(life, [(0.0, 1.0, False), (1.0, 3.0, True), (3.0, 4.0, False),
                         (4.0, 4.5, True), (4.5, 8.0, False)], model="A", ratio=0.1)
    assert [r.state for r in recs] == [AlertState.SUSPECTED, AlertState.CONFIRMED,
                                       AlertState.CLEARED]
    assert recs[0].t == pytest.approx(1.0)
    assert recs[1].t == pytest.approx(1.2)  # held for confirm_hold_s
    assert recs[2].t == pytest.approx(6.5)  # inactive for clear_hold_s after the last activity
    assert [r.seq for r in recs] == [0, 1, 2]
    assert all(r.model == "A" and r.ratio == 0.1 and r.wheel == 2 for r in recs)


def test_flicker_does_not_confirm_and_relaxes() -> None:
    life = AlertLifecycle("r1", 1, AlertKind.SHORT_CIRCUIT, CFG)
    pattern = []
    for k in range(10):  # active 0.1 s, inactive 0.1 s: never held for 0.2 s
        pattern += [(k * 0.2, k * 0.2 + 0.1, True), (k * 0.2 + 0.1, k * 0.2 + 0.2, False)]
    pattern.append((2.0, 3.0, False))
    recs = _drive(life, pattern)
    assert [r.state for r in recs] == [AlertState.SUSPECTED, AlertState.CLEARED]
    assert recs[1].t == pytest.approx(2.4)


def test_confirmation_waits_for_ready_until_the_maximum() -> None:
    life = AlertLifecycle("r1", 1, AlertKind.SHORT_CIRCUIT, CFG)
    recs = _drive(life, [(0.0, 2.0, True)], ready=False)
    assert [(r.state, round(r.t, 3)) for r in recs] == [(AlertState.SUSPECTED, 0.0),
                                                       (AlertState.CONFIRMED, 1.0)]


def test_rate_limit_bounds_episodes() -> None:
    life = AlertLifecycle("r1", 1, AlertKind.SHORT_CIRCUIT, CFG)
    pattern = []
    for k in range(20):  # an episode every 3 s: rearm allows, the bucket (2) does not
        pattern += [(k * 3.0, k * 3.0 + 0.05, True), (k * 3.0 + 0.05, k * 3.0 + 3.0, False)]
    pattern += [(60.0, 64.0, False), (64.0, 64.1, True)]  # a token is back after a minute
    recs = _drive(life, pattern)
    suspected = [r for r in recs if r.state is AlertState.SUSPECTED]
    assert [r.t for r in suspected] == [0.0, 3.0, 64.0]
    # Records alternate: never two identical transitions in a row.
    assert all(a.state is not b.state for a, b in zip(recs, recs[1:]))


def test_late_timestamps_never_move_time_backwards_and_sequence_is_shared() -> None:
    seq = AlertSequence()
    a = AlertLifecycle("r1", 1, AlertKind.TELEMETRY_LOST, CFG, seq)
    b = AlertLifecycle("r1", 2, AlertKind.TELEMETRY_LOST, CFG, seq)
    r1 = a.update(5.0, True)
    r2 = b.update(5.0, True)
    assert r1 is not None and r2 is not None and (r1.seq, r2.seq) == (0, 1)
    assert a.update(5.1, True) is None
    rec = a.update(4.0, True)  # late: counts as 5.1, not yet held 0.2 s
    assert rec is None
    rec = a.update(5.2, True)
    assert rec is not None and rec.state is AlertState.CONFIRMED and rec.t == 5.2
    assert a.state is AlertState.CONFIRMED and a.last_record == rec


def test_bad_config() -> None:
    with pytest.raises(ConfigError):
        LifecycleConfig(confirm_hold_s=2.0, confirm_max_s=1.0)
    with pytest.raises(ConfigError):
        LifecycleConfig(burst=0)


def test_wait_holds_a_suspicion_past_confirm_max_until_lifted() -> None:
    """``wait`` (conflicting evidence, more to come) suspends ``confirm_max_s``: an unready
    verdict stays suspected for as long as it is set and is confirmed once it is lifted;
    a ready verdict is confirmed whatever ``wait`` says."""
    life = AlertLifecycle("r1", 1, AlertKind.SHORT_CIRCUIT, CFG)
    held = _drive(life, [(0.0, 3.0, True)], ready=False, wait=True, model="A", ratio=0.2)
    assert [r.state for r in held] == [AlertState.SUSPECTED]
    lifted = _drive(life, [(3.0, 3.1, True)], ready=False, wait=False, model="B", ratio=0.1)
    assert [r.state for r in lifted] == [AlertState.CONFIRMED]
    assert lifted[0].t == pytest.approx(3.0) and lifted[0].model == "B"
    other = AlertLifecycle("r1", 2, AlertKind.SHORT_CIRCUIT, CFG)
    ready = _drive(other, [(0.0, 0.5, True)], ready=True, wait=True, model="A", ratio=0.2)
    assert [r.state for r in ready] == [AlertState.SUSPECTED, AlertState.CONFIRMED]
    assert ready[1].t == pytest.approx(0.2)
    plain = AlertLifecycle("r1", 3, AlertKind.SHORT_CIRCUIT, CFG)
    unready = _drive(plain, [(0.0, 1.5, True)], ready=False, model="A", ratio=0.2)
    assert [r.state for r in unready] == [AlertState.SUSPECTED, AlertState.CONFIRMED]
    assert unready[1].t == pytest.approx(1.0)  # confirm_max_s
