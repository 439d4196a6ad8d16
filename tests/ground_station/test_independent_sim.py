"""Logs from a rover simulator written apart from this project (``tools/independent_sim.py``:
its own integration, PI loops, skid-steer body, +-5 % motors and heating, from the wire
contract and the paper alone), replayed as a user would: the growing shorts that this
project's own twin did not show wrong."""

from __future__ import annotations

from pathlib import Path

import pytest
from tools_loader import load_tool

from ground_station.cli_replay import replay
from protocols.alerts import AlertKind, AlertRecord, AlertState

pytestmark = pytest.mark.slow


def _replayed(name: str, tmp_path: Path) -> tuple[list[AlertRecord], float, object]:
    sim = load_tool("independent_sim")
    scenario = next(s for s in sim.scenarios() if s.name == name)
    entry = sim.generate(scenario, tmp_path, "blf", sim.Encoder())
    result = replay(Path(entry["file"]))
    shorts = [r for r in result.alerts if r.kind is AlertKind.SHORT_CIRCUIT]
    return shorts, float(entry["epoch"]), scenario.faults[0]


def _replayed_with_motor(name: str, motor_set: str, tmp_path: Path) -> list[AlertRecord]:
    """Every alert of scenario ``name`` on the simulator's ``motor_set`` rover, replayed with
    that rover's motor file."""
    from ground_station.motor_file import fdi_config

    sim = load_tool("independent_sim")
    motor_def = sim.MOTOR_SETS[motor_set]
    scenario = next(s for s in sim.scenarios() if s.name == name)
    entry = sim.generate(scenario, tmp_path, "blf", sim.Encoder(), motor_def)
    motor = tmp_path / f"{motor_set}.toml"
    motor.write_text(motor_def.motor_toml())
    return replay(Path(entry["file"]), config=fdi_config(motor)).alerts


def test_a_slowly_growing_model_a_short_is_followed_without_clearing(tmp_path: Path) -> None:
    # Model A growing to 20 % over 100 s on wheel 4 (+-5 % motors): stretches at low current
    # tell the comparison with the wheel's start little, and once confirmed it must neither
    # clear there nor freeze.
    shorts, epoch, fault = _replayed("growing_A20_100s", tmp_path)
    assert {r.wheel for r in shorts} == {4}
    states = [r.state for r in shorts]
    assert AlertState.CLEARED not in states and states.count(AlertState.SUSPECTED) == 1
    named = [r for r in shorts if r.state in (AlertState.CONFIRMED, AlertState.UPDATED)]
    assert named and all(r.model == "A" for r in named)
    assert fault.delta_at(named[0].t - epoch) <= 0.12
    for r in named:
        assert r.ratio is not None and abs(r.ratio - fault.delta_at(r.t - epoch)) <= 0.05


def test_a_model_a_short_growing_at_half_a_percent_a_second_is_confirmed_by_ten_percent(
        tmp_path: Path) -> None:
    # Model A growing to 30 % over 60 s on wheel 3. The comparison with the wheel's start
    # counted its reference's R and Ke errors as independent; learnt at one operating point
    # they are strongly anti-correlated, and the fall's sigma came out 0.013 where 0.008 is
    # right: confirmed at 34.4 s, delta 0.12 (wanted by 30 s, delta 0.10).
    shorts, epoch, fault = _replayed("growing_A30_60s", tmp_path)
    assert {r.wheel for r in shorts} == {3}
    named = [r for r in shorts if r.state in (AlertState.CONFIRMED, AlertState.UPDATED)]
    assert named and all(r.model == "A" for r in named)
    assert fault.delta_at(named[0].t - epoch) <= 0.10
    for r in named:
        assert r.ratio is not None and abs(r.ratio - fault.delta_at(r.t - epoch)) <= 0.05


def test_a_fast_growing_model_a_short_ends_at_its_true_size(tmp_path: Path) -> None:
    # Model A growing to 30 % over 20 s: once the estimate has re-learnt the changed motor
    # the change fit (relative to a baseline that followed part of the ramp) no longer
    # inflates delta (it was reported at 0.41 after the ramp had stopped at 0.30). Right
    # when the change test fires (about 29 s) one record still reads about 0.07 high: from
    # 2 s after it on the estimate alone sizes it.
    shorts, epoch, fault = _replayed("growing_A30_20s", tmp_path)
    assert {r.wheel for r in shorts} == {2}
    named = [r for r in shorts if r.state in (AlertState.CONFIRMED, AlertState.UPDATED)]
    assert named and named[-1].model == "A"
    late = [r for r in named if r.t - epoch >= 30.5]
    assert late
    for r in late:
        assert r.model == "A"
        assert r.ratio is not None and abs(r.ratio - fault.delta_at(r.t - epoch)) <= 0.05


def test_an_intermittent_model_b_short_is_never_reported_as_model_a(tmp_path: Path) -> None:
    # Model B 25 % making contact 0.5 s in every 1 s. At the second contact the change test
    # placed its change point before the first switch-off, and its fit over shorted and
    # healthy samples said A at +20 nats: an `updated` record said A 0.67 (and, with that fit
    # set aside, the parameter estimate's average over both said A 0.13). The confirmed model
    # now stands while the short comes and goes.
    shorts, epoch, fault = _replayed("intermittent_B25", tmp_path)
    assert {r.wheel for r in shorts} == {2}
    named = [r for r in shorts if r.state in (AlertState.CONFIRMED, AlertState.UPDATED)]
    assert named and all(r.model == "B" for r in named)
    assert named[-1].pattern == "intermittent"
    assert all(r.ratio is not None and abs(r.ratio - 0.25) <= 0.05 for r in named)


def test_a_small_steady_model_b_short_is_not_flagged_intermittent(tmp_path: Path) -> None:
    # Model B 5 %: at low speed its residual falls below the "shorted" line. The tracker took
    # such samples for "off" where Model A's size said the short would stand out, and flagged
    # a steady short intermittent (84 % of the time) for 9 s. It now asks the model the
    # shorted samples fit.
    shorts, epoch, fault = _replayed("abrupt_B5", tmp_path)
    named = [r for r in shorts if r.state in (AlertState.CONFIRMED, AlertState.UPDATED)]
    assert named and all(r.model == "B" for r in named)
    assert all(r.pattern == "steady" for r in named)
    assert all(r.ratio is not None and abs(r.ratio - 0.05) <= 0.02 for r in named)


def test_an_abrupt_model_b_short_stays_model_b(tmp_path: Path) -> None:
    # The fall's fit (delta linear in time) read an abrupt step as the other model: with its
    # evidence allowed to rename the band's verdict, an abrupt Model B 10 % short was
    # re-reported as A 0.42-0.79. The fit starts again when the change test fires.
    shorts, epoch, fault = _replayed("abrupt_B10", tmp_path)
    named = [r for r in shorts if r.state in (AlertState.CONFIRMED, AlertState.UPDATED)]
    assert named and all(r.model == "B" for r in named)
    assert all(r.ratio is not None and abs(r.ratio - 0.1) <= 0.02 for r in named)


def test_a_24_v_rover_is_judged_against_its_own_motor(tmp_path: Path) -> None:
    # The simulator's large rover (24 V, R 0.8 ohm, Ke 0.9 V s/rad, 40 kg) with its motor
    # file: its genuine frames (13-18 V) are not withheld as corrupt, and a Model B short
    # growing to 30 % over 40 s is first confirmed as B. Its torque balance sees load changes
    # of 0.1-0.7 N m across turns: judged with Table I's 0.008 N m spread it said A, -125 nats.
    alerts = _replayed_with_motor("growing_B30_40s", "large", tmp_path)
    kinds = {r.kind for r in alerts}
    assert kinds == {AlertKind.SHORT_CIRCUIT}, kinds
    shorts = [r for r in alerts if r.kind is AlertKind.SHORT_CIRCUIT]
    assert {r.wheel for r in shorts} == {1}
    confirmed = [r for r in shorts if r.state is AlertState.CONFIRMED]
    assert confirmed and confirmed[0].model == "B"
    # After the change test fired, the parameter estimate re-learnt at one operating point put
    # the whole fall into R, and `updated` records said A 0.7-0.95 for 4 s; the fall against
    # the wheel's own start names B throughout.
    named = [r for r in shorts if r.state in (AlertState.CONFIRMED, AlertState.UPDATED)]
    assert all(r.model == "B" for r in named)
    assert abs(named[-1].ratio - 0.3) <= 0.05


def test_a_12_v_rovers_growing_model_b_short_stays_model_b(tmp_path: Path) -> None:
    # The simulator's small rover (12 V, R 1 ohm, Ke 0.12 V s/rad): after the change test
    # fired on its growing Model B short, the parameter estimate forgot its certainty and
    # re-learnt at one operating point with the whole fall in R; its band verdict said A
    # 0.24-0.38 for 5 s against the change test's B at -22 nats. Such an estimate no longer
    # overturns the change test's decided model.
    alerts = _replayed_with_motor("growing_B30_40s", "small", tmp_path)
    shorts = [r for r in alerts if r.kind is AlertKind.SHORT_CIRCUIT]
    assert {r.wheel for r in shorts} == {1}
    named = [r for r in shorts if r.state in (AlertState.CONFIRMED, AlertState.UPDATED)]
    assert named and all(r.model == "B" for r in named)
    assert abs(named[-1].ratio - 0.3) <= 0.05


def test_a_growing_model_a_short_stays_open_while_the_rover_coasts(tmp_path: Path) -> None:
    # The 24 V rover's Model A short growing to 30 % over 60 s on wheel 3: from 40.5 s the
    # rover coasts downhill with next to no current for 5 s. There a Model A short moves the
    # voltage by delta R I only, and the estimate's wander along Ke outweighed it: the
    # confirmed short was cleared at 42.5 s and raised again at 45.7 s. A point where the
    # short itself would not stand out neither confirms nor clears it.
    alerts = _replayed_with_motor("growing_A30_60s", "large", tmp_path)
    shorts = [r for r in alerts if r.kind is AlertKind.SHORT_CIRCUIT]
    assert {r.wheel for r in shorts} == {3}
    assert [r.state for r in shorts if r.state is AlertState.CLEARED] == []
    confirmed = [r for r in shorts if r.state is AlertState.CONFIRMED]
    assert len(confirmed) == 1 and confirmed[0].model == "A"
    named = [r for r in shorts if r.state in (AlertState.CONFIRMED, AlertState.UPDATED)]
    assert all(r.model == "A" for r in named)
    assert abs(named[-1].ratio - 0.3) <= 0.05
