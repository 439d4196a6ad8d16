"""Diagnosis against the nominal motor: the parameter estimate, its verdicts, and the FDI on
the closed-loop rover twin with shorts present at power-on, intermittent shorts, and monitors
started in the middle of a drive."""

from __future__ import annotations

import numpy as np
import pytest

from emulator.faults import FaultModel, Schedule, ShortCircuitFault
from ground_station.estimator import (
    Assessment,
    MotorEstimator,
    ParameterEstimate,
    ResistanceDrift,
    assess,
)
from ground_station.fdi import RoverFdi
from protocols.alerts import AlertKind, AlertRecord, AlertState
from protocols.domain import ShortModel
from protocols.motor import TABLE_I

sim = pytest.importorskip("emulator.sim")
rover = pytest.importorskip("emulator.rover")
mission = pytest.importorskip("emulator.mission")


def _feed_estimator(est: MotorEstimator, t: np.ndarray, i: np.ndarray, w: np.ndarray,
                    v: np.ndarray) -> None:
    for k in range(t.size):
        est.update(float(t[k]), float(i[k]), float(w[k]), float(v[k]), 0.02)


def test_estimate_converges_to_the_motor_when_the_drive_excites_it() -> None:
    rng = np.random.default_rng(1)
    t = np.arange(0, 30, 0.01)
    w = 12 + 4 * np.sin(0.7 * t)  # speed changes
    i = 0.4 + 0.3 * np.sin(0.23 * t + 1)  # load changes
    r, k = 3.6, 0.33
    v = r * i + k * w
    est = MotorEstimator()
    _feed_estimator(est, t, i + 0.005 * rng.standard_normal(t.size),
                    w + 0.05 * rng.standard_normal(t.size), v + 0.01 * rng.standard_normal(t.size))
    e = est.estimate
    assert abs(e.resistance_ohm - r) < max(3 * e.resistance_sigma_ohm, 0.02 * r)
    assert abs(e.emf_constant_v_s_rad - k) < max(3 * e.emf_sigma_v_s_rad, 0.02 * k)
    assert e.resistance_sigma_ohm < 0.05 * r and e.emf_sigma_v_s_rad < 0.02 * k


def test_standstill_noise_teaches_the_estimate_nothing() -> None:
    rng = np.random.default_rng(2)
    t = np.arange(0, 120, 0.01)
    est = MotorEstimator()
    _feed_estimator(est, t, 0.005 * rng.standard_normal(t.size), 0.05 * rng.standard_normal(t.size),
                    0.01 * rng.standard_normal(t.size))
    e = est.estimate
    assert e.blocks == 0  # no block had excitation
    assert e.resistance_ohm == TABLE_I.resistance_ohm
    assert e.emf_constant_v_s_rad == TABLE_I.emf_constant_v_s_rad


def _est(r: float, k: float, sr: float = 0.01, sk: float = 0.001,
         temperature_known: bool = False) -> ParameterEstimate:
    return ParameterEstimate(0.0, r, k, sr, sk, 0.0, temperature_known, 100)


def test_assessment_against_the_band() -> None:
    # Healthy at any temperature of the ambient range: no verdict.
    assert assess(_est(4.0, 0.35)).model is None
    assert assess(_est(5.4, 0.35)).model is None  # a hot winding: R up, never a short
    # Ke below its tolerance: Model B, delta from Ke alone.
    b = assess(_est(3.2, 0.35 * 0.8 ** 2))
    assert b.model is ShortModel.B and b.ratio == pytest.approx(0.2, abs=1e-9)
    # R below the coldest winding's band, Ke in band: Model A, resting on the ambient bound.
    a = assess(_est(2.8, 0.35))
    assert a.model is ShortModel.A and a.ambient_bound and a.ratio == pytest.approx(0.3)
    # A 20 % Model A short is inside the band without a temperature, outside with one.
    assert assess(_est(3.2, 0.35)).model is None
    known = assess(_est(3.2, 0.35, temperature_known=True))
    assert known.model is ShortModel.A and not known.ambient_bound
    assert known.ratio == pytest.approx(0.2)
    # An estimate that fits no motor (R <= 0, or Ke above any healthy one) gives no verdict.
    assert assess(_est(-0.5, 0.5)).model is None
    # Uncertain estimates decide nothing.
    assert assess(_est(2.8, 0.35, sr=0.5)).model is None


# -- the closed-loop rover ---------------------------------------------------------------

DURATION_S = 14.0
CASES: list[list[ShortCircuitFault]] = [
    [],  # healthy
    [ShortCircuitFault(3, FaultModel.B, 0.15)],  # present from power-on
    [ShortCircuitFault(1, FaultModel.A, 0.3)],  # present from power-on
    [ShortCircuitFault(2, FaultModel.A, 0.3, Schedule(onset_s=4.0, period_s=1.0, duty=0.5))],
    [ShortCircuitFault(1, FaultModel.A, 0.2, Schedule(onset_s=6.0)),  # two at once
     ShortCircuitFault(4, FaultModel.B, 0.1, Schedule(onset_s=6.0))],
    [ShortCircuitFault(2, FaultModel.A, 0.1)],  # power-on, inside the band without a temperature
    # growing at 1.5 %/s from t = 2 s (delta 10 % at t = 8.67 s)
    [ShortCircuitFault(4, FaultModel.A, 0.3, Schedule(onset_s=2.0, ramp_s=20.0))],
    [ShortCircuitFault(3, FaultModel.A, 0.2)],  # power-on, outside any pair of healthy motors
    # Model B growing at 1 %/s from t = 6 s
    [ShortCircuitFault(1, FaultModel.B, 0.3, Schedule(onset_s=6.0, ramp_s=30.0))],
]


@pytest.fixture(scope="module")
def telemetry() -> list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    batch = sim.BatchRoverSim(
        missions=[mission.builtin_mission("patrol")] * len(CASES), faults=CASES,
        environment=[rover.Environment(roughness_nm=0.005) for _ in CASES],
        rng=[np.random.default_rng(60 + k) for k in range(len(CASES))])
    tr = batch.run(DURATION_S, record_every=10)
    rng = np.random.default_rng(7)
    out = []
    for r in range(len(CASES)):
        n = tr.t_s.size
        out.append((np.asarray(tr.t_s),
                    np.round(tr.current_a[:, r] + 0.005 * rng.standard_normal((n, 4)), 3),
                    np.round(tr.speed_rad_s[:, r] + 0.05 * rng.standard_normal((n, 4)), 2),
                    np.round(tr.voltage_v[:, r] + 0.01 * rng.standard_normal((n, 4)), 3),
                    np.round(tr.temperature_c[:, r], 1)))
    return out


def _shorts(tel: tuple[np.ndarray, ...], start_s: float = 0.0,
            thermal: bool = False) -> list[AlertRecord]:
    t, i, w, v, temp = tel
    fdi = RoverFdi("r")
    out: list[AlertRecord] = []
    for k in range(int(np.searchsorted(t, start_s)), t.size):
        for j in range(4):
            if thermal and k % 10 == 0:  # MotorThermal at 10 Hz
                out += fdi.on_temperature(float(t[k]), j + 1, float(temp[k, j]))
            out += fdi.on_sample(float(t[k]), j + 1, float(i[k, j]), float(w[k, j]),
                                 float(v[k, j]))
        out += fdi.on_tick(float(t[k]))
    return [r for r in out if r.kind is AlertKind.SHORT_CIRCUIT]


@pytest.mark.parametrize("start_s", [0.0, 3.1, 6.3, 9.7])
def test_a_monitor_started_at_any_moment_raises_no_false_short(telemetry, start_s: float
                                                               ) -> None:  # type: ignore[no-untyped-def]
    assert _shorts(telemetry[0], start_s) == []


@pytest.mark.parametrize("case, wheel, model, ratio", [(1, 3, "B", 0.15), (2, 1, "A", 0.3)])
def test_a_short_present_from_power_on_is_confirmed_with_model_and_ratio(
        telemetry, case: int, wheel: int, model: str, ratio: float) -> None:  # type: ignore[no-untyped-def]
    records = _shorts(telemetry[case])
    assert {r.wheel for r in records} == {wheel}
    confirmed = [r for r in records if r.state is AlertState.CONFIRMED]
    assert confirmed and confirmed[0].t <= 5.0  # the rover moves from t = 0
    last = [r for r in records if r.state in (AlertState.CONFIRMED, AlertState.UPDATED)][-1]
    assert last.model == model and last.ratio is not None and abs(last.ratio - ratio) <= 0.05
    assert last.pattern == "steady"


def test_a_short_already_there_when_the_monitor_starts_is_reported(telemetry) -> None:  # type: ignore[no-untyped-def]
    records = _shorts(telemetry[1], start_s=6.0)
    assert any(r.state is AlertState.CONFIRMED and r.wheel == 3 and r.model == "B"
               for r in records)


def test_an_intermittent_short_is_flagged_and_sized_while_shorted(telemetry) -> None:  # type: ignore[no-untyped-def]
    records = _shorts(telemetry[3])
    assert {r.wheel for r in records} == {2}
    assert [r.state for r in records].count(AlertState.SUSPECTED) == 1  # no storm
    named = [r for r in records if r.state in (AlertState.CONFIRMED, AlertState.UPDATED)]
    last = named[-1]
    assert last.pattern == "intermittent" and last.model == "A"
    assert last.ratio is not None and abs(last.ratio - 0.3) <= 0.05
    assert last.duty is not None and 0.2 <= last.duty <= 0.8


def test_the_health_snapshot_carries_the_estimate_and_delta_with_its_uncertainty(
        telemetry) -> None:  # type: ignore[no-untyped-def]
    from ground_station.zenoh_out import wheel_health

    t, i, w, v, _ = telemetry[1]
    fdi = RoverFdi("r")
    for k in range(t.size):
        for j in range(4):
            fdi.on_sample(float(t[k]), j + 1, float(i[k, j]), float(w[k, j]), float(v[k, j]))
    faulty, healthy = wheel_health(fdi.snapshot().wheel(3)), wheel_health(fdi.snapshot().wheel(1))
    assert faulty["model"] == "B" and faulty["pattern"] == "steady"
    assert faulty["ratio_sigma"] is not None and 0 < faulty["ratio_sigma"] < 0.1
    assert faulty["emf_constant_v_s_rad"] < TABLE_I.emf_band_v_s_rad()[0]
    low, high = TABLE_I.emf_band_v_s_rad()
    assert low <= healthy["emf_constant_v_s_rad"] <= high and healthy["ratio"] is None


def test_two_shorts_at_once_are_each_reported_on_their_own_wheel(telemetry) -> None:  # type: ignore[no-untyped-def]
    records = _shorts(telemetry[4])
    assert {r.wheel for r in records} == {1, 4}
    for wheel, model, ratio in ((1, "A", 0.2), (4, "B", 0.1)):
        named = [r for r in records if r.wheel == wheel
                 and r.state in (AlertState.CONFIRMED, AlertState.UPDATED)]
        assert named and named[0].t <= 6.0 + 1.0
        assert all(r.model == model and r.pattern == "steady" for r in named)
        assert named[-1].ratio is not None and abs(named[-1].ratio - ratio) <= 0.05


def test_a_small_model_a_short_from_power_on_needs_the_winding_temperature(telemetry) -> None:  # type: ignore[no-untyped-def]
    # Without a temperature a 10 % lower R is inside the healthy band (a colder winding): no
    # verdict. With MotorThermal readings it is outside the tolerance: Model A, delta 0.1.
    assert _shorts(telemetry[5]) == []
    records = _shorts(telemetry[5], thermal=True)
    assert {r.wheel for r in records} == {2}
    confirmed = [r for r in records if r.state is AlertState.CONFIRMED]
    assert confirmed and confirmed[0].t <= 5.0 and confirmed[0].model == "A"
    assert confirmed[0].ratio is not None and abs(confirmed[0].ratio - 0.1) <= 0.05


def test_a_growing_model_a_short_is_confirmed_by_ten_percent_and_followed(telemetry) -> None:  # type: ignore[no-untyped-def]
    # No temperature: the change test's baseline may follow a slow fall of R (a cooling
    # winding), and the nominal band is wide; the wheel against its peers is not.
    records = _shorts(telemetry[6])
    assert {r.wheel for r in records} == {4}
    named = [r for r in records if r.state in (AlertState.CONFIRMED, AlertState.UPDATED)]
    assert named and named[0].state is AlertState.CONFIRMED
    assert named[0].t <= 2.0 + 0.10 / 0.015  # by the time delta reaches 10 %
    assert all(r.model == "A" for r in named)
    for r in named:  # the reported delta follows the truth
        assert r.ratio is not None and abs(r.ratio - 0.3 * (r.t - 2.0) / 20.0) <= 0.05


def test_a_growing_model_b_short_is_named_b_and_followed(telemetry) -> None:  # type: ignore[no-untyped-def]
    records = _shorts(telemetry[8])
    assert {r.wheel for r in records} == {1}
    named = [r for r in records if r.state in (AlertState.CONFIRMED, AlertState.UPDATED)]
    assert named and named[0].t <= 6.0 + 5.0  # by the time delta reaches 5 %
    assert all(r.model == "B" for r in named)
    for r in named:
        assert r.ratio is not None and abs(r.ratio - 0.3 * (r.t - 6.0) / 30.0) <= 0.05


def test_a_model_a_short_outside_any_healthy_pair_is_found_without_a_temperature(
        telemetry) -> None:  # type: ignore[no-untyped-def]
    records = _shorts(telemetry[7])
    assert {r.wheel for r in records} == {3}
    confirmed = [r for r in records if r.state is AlertState.CONFIRMED]
    assert confirmed and confirmed[0].t <= 5.0 and confirmed[0].model == "A"
    assert confirmed[0].ratio is not None and abs(confirmed[0].ratio - 0.2) <= 0.05


#: Two operating points (A, rad/s): the drive moves between them in the tests that need the
#: model named (at one point only R I + Ke w is observed).
POINTS = ((0.4, 15.0), (0.8, 12.0))


def _judge_series(drift: ResistanceDrift, r_ohm: list[float], peer_ohm: float = 4.0,
                  allowance: float = 0.02, points: tuple[tuple[float, float], ...] = POINTS[:1]
                  ) -> list[object]:
    # Ke at its nominal value throughout (a Model A short leaves it alone)
    return [drift.judge(_est(r, 0.35, sr=0.01), peer_ohm, 0.01, allowance,
                        *points[k % len(points)]) for k, r in enumerate(r_ohm)]


def test_the_drift_judge_against_the_wheels_own_start_and_against_its_peers() -> None:
    # A wheel 3 % below its peers from the start (manufacturing) stays silent while steady,
    # and is a Model A short once its R falls a further 15 %.
    drift = ResistanceDrift()
    verdicts = _judge_series(drift, [3.88] * 30)
    assert drift.reference == pytest.approx(0.97) and not any(verdicts)
    # At the one operating point only R I + Ke w is observed: the fall is reported, its model
    # only as the likelier one (undecided) until the current or the speed has moved since it
    # began.
    fallen = _est(3.88 * 0.85, 0.35, sr=0.01)
    early = _judge_series(drift, [3.88 * 0.85] * 3)
    assert all(v is not None and not v.decided for v in early)  # type: ignore[attr-defined]
    late = drift.judge(fallen, 4.0, 0.01, 0.02, 0.8, 12.0)
    assert late is not None and late.model is ShortModel.A and late.decided
    assert late.ratio == pytest.approx(0.15, abs=1e-9)
    # 20 % below its peers from the first block: outside any healthy pair (+-5 % each).
    first = ResistanceDrift()
    got = _judge_series(first, [3.2])[-1]
    assert got is not None and got.ratio == pytest.approx(0.2)  # type: ignore[attr-defined]
    # 8 % below its peers is within what two healthy motors can differ by: nothing.
    assert not any(_judge_series(ResistanceDrift(), [3.68] * 30))


def test_a_reference_learnt_on_a_shorted_wheel_sizes_delta_against_the_peers() -> None:
    # A wheel 30 % below its peers from power-on learns that as its reference: a further
    # fall of 10 % against it is a Model A short of 1 - 0.7 * 0.9 = 37 % against the peers,
    # not 10 %, and a held verdict the wheel no longer falls short of (no fall against that
    # reference) still says the 30 % the peers show, not 0.
    drift = ResistanceDrift()
    _judge_series(drift, [2.8] * 30)
    assert drift.reference == pytest.approx(0.7)
    assert drift.reference_shortfall() == pytest.approx(0.3)
    _judge_series(drift, [2.8 * 0.9] * 3)
    late = drift.judge(_est(2.8 * 0.9, 0.35, sr=0.01), 4.0, 0.01, 0.02, *POINTS[1])
    assert late is not None and late.model is ShortModel.A and late.decided
    assert late.ratio == pytest.approx(1.0 - 0.7 * 0.9, abs=1e-9)
    held = drift.judge(_est(2.8 * 0.9, 0.35, sr=0.01), 4.0, 0.01, 0.02, 0.02, 14.0,
                       standing=ShortModel.A, fall=(0.0, 0.0, 5.0))
    assert held is not None and held.model is ShortModel.A
    assert held.ratio == pytest.approx(0.3, abs=1e-9)
    # A healthy reference (3 % below its peers: manufacturing) is not composed.
    assert ResistanceDrift().reference_shortfall() == 0.0
    healthy = ResistanceDrift()
    _judge_series(healthy, [3.88] * 30)
    assert healthy.reference_shortfall() == 0.0


def test_how_far_r_has_fallen_is_read_only_where_the_current_tells_it() -> None:
    # A healthy wheel learnt at 0.8 A. Its Ke estimate then wanders 0.3 % low (well inside
    # what the estimate does on a healthy drive), and it brakes at 0.03 A: in units of
    # r_h I that wander is a "fall" of 0.09, and a voltage error that does not scale with
    # the current (a brush drop, dead time) would be another. Neither is how far R fell:
    # last_ratio keeps what the last point that tells it said.
    drift = ResistanceDrift()
    _judge_series(drift, [4.0] * 30, points=POINTS[1:])
    told = drift.last_ratio
    assert told == pytest.approx(0.0, abs=1e-9)
    drift.judge(_est(4.0, 0.35 * 0.997), 4.0, 0.01, 0.02, 0.03, 10.0)
    assert drift.last_ratio == told
    drift.judge(_est(4.0, 0.35 * 0.997), 4.0, 0.01, 0.02, -0.2, 10.0)
    assert drift.last_ratio == told
    # A fall at a point with current, but within what heat allows (a winding that has been
    # 50 K hotter, cooling): R has not fallen as far as a short is concerned.
    drift.judge(_est(3.6, 0.35), 4.0, 0.01, 0.2, *POINTS[1])
    assert drift.last_ratio == 0.0
    # Beyond it: read.
    drift.judge(_est(3.4, 0.35), 4.0, 0.01, 0.02, *POINTS[1])
    assert drift.last_ratio == pytest.approx(0.15, abs=1e-9)


def test_a_fall_begins_beyond_fall_sigma_and_lasts_while_it_stays_beyond_the_slack() -> None:
    def learnt() -> ResistanceDrift:
        drift = ResistanceDrift()
        _judge_series(drift, [4.0] * 30, points=POINTS[1:])
        return drift

    def at(drift: ResistanceDrift, r_ohm: float, *point: float) -> float:
        drift.judge(_est(r_ohm, 0.35), 4.0, 0.01, 0.02, *(point or POINTS[1]))
        return drift.last_ratio

    # 4 % below its start at 0.8 A is beyond the slack (2 % heat, Ke's wander) but within 2
    # sigmas of it: no fall yet. 5 % is beyond them: the fall has begun, and 4 % then keeps
    # it; back within the slack it ends, and 4 % does not begin it again.
    drift = learnt()
    assert at(drift, 3.84) == 0.0
    assert at(drift, 3.8) == pytest.approx(0.05, abs=1e-9)
    assert at(drift, 3.84) == pytest.approx(0.04, abs=1e-9)
    assert at(drift, 3.96) == 0.0
    assert at(drift, 3.84) == 0.0
    # A point that does not tell the fall (0.03 A: Ke 2 % low reads as a fall far beyond
    # any sigma there) neither counts nor begins one.
    drift = learnt()
    told = drift.points_told
    drift.judge(_est(4.0, 0.35 * 0.98), 4.0, 0.01, 0.02, 0.03, 12.0)
    assert drift.points_told == told and drift.last_ratio == 0.0
    assert at(drift, 3.84) == 0.0 and drift.points_told == told + 1


def test_heat_widens_what_the_drift_judge_accepts() -> None:
    drift = ResistanceDrift()
    _judge_series(drift, [4.0] * 30)
    # A winding of a rover that has carried about the rated current may have been 60 K hotter:
    # R 15 % lower than at the start is then no evidence of a short.
    hot = drift.heat_allowance(TABLE_I.rated_current_a ** 2, temperature_known=False)
    assert hot > 0.2
    assert _judge_series(drift, [3.4] * 3, allowance=hot, points=POINTS)[-1] is None
    # Light driving (0.4 A) allows little; a known temperature allows only the floor.
    light = drift.heat_allowance(0.4 ** 2, temperature_known=False)
    assert light < 0.04
    assert _judge_series(drift, [3.4] * 3, allowance=light, points=POINTS)[-1] is not None
    assert drift.heat_allowance(1.0, temperature_known=True) == drift.config.floor_rel


def _fallen(est: ParameterEstimate) -> Assessment | None:
    # a wheel learnt healthy, whose estimate then moves to ``est`` while the drive moves from
    # one operating point to the other
    drift = ResistanceDrift()
    _judge_series(drift, [4.0] * 30)
    drift.judge(est, 4.0, 0.01, 0.02, *POINTS[0])
    return drift.judge(est, 4.0, 0.01, 0.02, *POINTS[1])


def test_the_drift_judge_names_the_model_by_how_r_and_ke_fell() -> None:
    # R 5 % and Ke 9.75 % lower: Model B's signature, (1 - delta) and (1 - delta)^2.
    b = _fallen(_est(3.8, 0.35 * 0.95 ** 2, sr=0.01))
    assert b is not None and b.model is ShortModel.B
    assert b.ratio == pytest.approx(0.05, abs=0.005)
    # R 15 % lower, Ke where it was: Model A.
    a = _fallen(_est(3.4, 0.35, sr=0.01))
    assert a is not None and a.model is ShortModel.A
    assert a.ratio == pytest.approx(0.15)
    # A fall the estimate cannot place between R and Ke (wide, correlated) names no model.
    vague = _fallen(ParameterEstimate(0.0, 3.7, 0.343, 0.3, 0.02, -0.99, False, 100))
    assert vague is None or not vague.decided
    # A clear fall at one operating point is only the likelier model: the estimate's split
    # between R and Ke there is its random walk's.
    drift = ResistanceDrift()
    _judge_series(drift, [4.0] * 30)
    one = drift.judge(_est(3.4, 0.35, sr=0.01), 4.0, 0.01, 0.02, *POINTS[0])
    assert one is not None and not one.decided


def test_a_growing_short_on_a_motor_whose_ke_sits_at_its_band_edge_is_followed() -> None:
    # Wheel 4's motor is a healthy one at the low end of the tolerance (Ke, Kt 4.5 % under
    # nominal): its Ke estimate is not "confidently inside" the band, and the comparison
    # with the wheel's own start must judge it all the same, and keep judging it, instead of
    # confirming only from the absolute band and clearing between its steps.
    spread = sim.MotorSpread(resistance=(1.02, 0.98, 1.01, 1.0), emf=(1.01, 0.99, 1.02, 0.955),
                             torque=(1.01, 0.99, 1.02, 0.955))
    fault = ShortCircuitFault(4, FaultModel.A, 0.3, Schedule(onset_s=2.0, ramp_s=20.0))
    batch = sim.BatchRoverSim(missions=[mission.builtin_mission("patrol")], faults=[[fault]],
                              environment=[rover.Environment(roughness_nm=0.005)],
                              rng=[np.random.default_rng(66)], spread=[spread])
    tr = batch.run(20.0, record_every=10)
    rng = np.random.default_rng(8)
    n = tr.t_s.size
    tel = (np.asarray(tr.t_s),
           np.round(tr.current_a[:, 0] + 0.005 * rng.standard_normal((n, 4)), 3),
           np.round(tr.speed_rad_s[:, 0] + 0.05 * rng.standard_normal((n, 4)), 2),
           np.round(tr.voltage_v[:, 0] + 0.01 * rng.standard_normal((n, 4)), 3),
           np.round(tr.temperature_c[:, 0], 1))
    records = _shorts(tel)
    assert {r.wheel for r in records} == {4}
    assert [r.state for r in records].count(AlertState.CLEARED) == 0
    named = [r for r in records if r.state in (AlertState.CONFIRMED, AlertState.UPDATED)]
    assert named and named[0].t <= 2.0 + 0.12 / 0.015
    assert all(r.model == "A" for r in named)
    for r in named:
        assert r.ratio is not None and abs(r.ratio - 0.3 * (r.t - 2.0) / 20.0) <= 0.05
