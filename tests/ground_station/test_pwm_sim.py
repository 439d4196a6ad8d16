"""Logs from a second simulator written apart from this project (``tools/pwm_rover_sim.py``: a
PWM H-bridge on a sagging battery, a quantised encoder of 512 counts per wheel turn, current
sensors with offsets and a 10-12-bit ADC, gearbox Coulomb friction), replayed as a user would.

These are the sensors of a real rover. Standing still, they read offsets and single encoder
counts; the detector and the estimate learnt from that (R from the offsets, Ke pulled down by
the odd count of creep on a slope) and alarmed as the rover stood or set off. At 25 Hz the
encoder's count difference is the mean speed over the last 40 ms: in every braking it lagged,
both baselines read that as a higher R, and the first climb at twice the current it had seen
confirmed a healthy wheel as a Model A short."""

from __future__ import annotations

from pathlib import Path

import pytest
from tools_loader import load_tool

from ground_station.cli_replay import replay
from ground_station.motor_file import fdi_config
from protocols.alerts import AlertKind, AlertRecord, AlertState

pytestmark = pytest.mark.slow


#: The scenarios the tests replay, per motor set; all are simulated in one batch (the same
#: logs, to the byte, as each set's own batch: each scenario's inputs and noise are its own).
SCENARIOS = {"table1": ("healthy_cold_climb", "healthy_200hz", "healthy_25hz",
                        "b20_poweron_w1", "b20_abrupt_25hz_w3"),
             "v24": ("healthy_rough",)}
Logs = dict[tuple[str, str], tuple[dict, Path | None]]


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> Logs:
    """(scenario, motor set) -> (its manifest entry, the rover's motor file or None)."""
    sim = load_tool("pwm_rover_sim")
    jobs = []
    motors: dict[str, Path | None] = {}
    for motor_set, names in SCENARIOS.items():
        where = tmp_path_factory.mktemp(motor_set)
        motors[motor_set] = None
        if motor_set != "table1":
            motors[motor_set] = where / "motor.toml"
            motors[motor_set].write_text(sim.MOTOR_SETS[motor_set].motor_toml())
        jobs += [(s, motor_set, where) for s in sim.scenarios() if s.name in names]
    entries = sim.generate_jobs(jobs, "blf", False, sim.Encoder())
    return {(entry["name"], motor_set): (entry, motors[motor_set])
            for entry, (_, motor_set, _) in zip(entries, jobs, strict=True)}


def _replayed(logs: Logs, name: str,
              motor_set: str) -> tuple[list[AlertRecord], dict]:
    """The short-circuit alerts of scenario ``name`` on ``motor_set``, replayed with that
    rover's motor file (none for Table I), and the scenario's manifest entry."""
    entry, motor = logs[name, motor_set]
    result = replay(Path(entry["file"]), config=fdi_config(motor) if motor else None)
    return [r for r in result.alerts if r.kind is AlertKind.SHORT_CIRCUIT], entry


@pytest.mark.parametrize(("name", "motor_set"), [
    ("healthy_cold_climb", "table1"),  # held on a slope at -11 C: current at zero speed
    ("healthy_rough", "v24"),  # 10-bit current ADC: the offset reads as a steady 12-23 mA
    ("healthy_200hz", "table1"),  # one encoder count is 2.45 rad/s at 200 Hz
    ("healthy_25hz", "table1"),  # the count difference lags by half a period
])
def test_a_healthy_rover_with_real_sensors_raises_no_short(
        logs: Logs, name: str, motor_set: str) -> None:
    shorts, _ = _replayed(logs, name, motor_set)
    assert shorts == []


def test_a_model_b_short_from_power_on_is_sized_and_the_other_wheels_stay_quiet(
        logs: Logs) -> None:
    # Wheel 1 with a Model B 20 % short from power-on; the rover stops for 5 s and turns
    # again, where wheels 2 and 4 had been confirmed B 0.02 after the stop.
    shorts, entry = _replayed(logs, "b20_poweron_w1", "table1")
    assert {r.wheel for r in shorts} == {1}
    confirmed = [r for r in shorts if r.state is AlertState.CONFIRMED]
    assert confirmed
    first = confirmed[0]
    assert first.model == "B"
    assert first.ratio is not None and abs(first.ratio - 0.2) <= 0.05
    assert first.t - entry["epoch"] - entry["first_motion_s"] <= 5.0


def test_an_abrupt_short_after_a_healthy_drive_that_read_low_is_no_ramp(logs: Logs) -> None:
    # At 25 Hz a healthy wheel reads 5-9 % below its own start at operating points its
    # reference was not learnt at (the lagging count difference), all within what heat
    # allows. That is no fall under way: the Model B 20 % short at 25 s is a step for the
    # change test to name. Taken for a ramp, the fall's fit named it A 0.35, then A 0.60.
    shorts, entry = _replayed(logs, "b20_abrupt_25hz_w3", "table1")
    assert {r.wheel for r in shorts} == {3}
    fault = entry["faults"][0]
    named = [r for r in shorts if r.state in (AlertState.CONFIRMED, AlertState.UPDATED)]
    assert named and named[0].state is AlertState.CONFIRMED
    assert named[0].t - entry["epoch"] - fault["onset_s"] <= 1.0
    assert all(r.model == "B" for r in named)
    assert all(r.ratio is not None and abs(r.ratio - 0.2) <= 0.05 for r in named)
