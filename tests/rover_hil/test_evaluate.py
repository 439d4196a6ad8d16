"""The evaluation campaign: its runs are drawn as defined, a tiny campaign end to end (files,
numbers consistent with the records, typed results through JSON and back), and its results do
not depend on the worker count or on running on Dask."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from protocols.alerts import AlertKind, AlertState
from rover_hil.campaign import (
    PROFILES,
    CampaignConfig,
    FaultShape,
    campaign_specs,
)
from rover_hil.cli import build_parser
from rover_hil.evaluate import Evaluation, evaluate, read_json, score_all
from rover_hil.results import Family, MonitorStart, RunResult, from_jsonable, to_jsonable
from rover_hil.runner import LOCAL_DASK, run_campaign
from rover_hil.scoring import score_run


def test_specs_are_drawn_from_the_seed() -> None:
    cfg = CampaignConfig.quick(seed=5)
    a, b = campaign_specs(cfg), campaign_specs(cfg)
    assert [s.conditions() for s in a[0] + a[1]] == [s.conditions() for s in b[0] + b[1]]
    other = campaign_specs(CampaignConfig.quick(seed=6))
    assert [s.conditions() for s in a[0]] != [s.conditions() for s in other[0]]
    assert CampaignConfig.full().healthy_hours >= 10.0


def test_every_family_and_profile_is_in_the_campaign() -> None:
    for cfg in (CampaignConfig.quick(), CampaignConfig.full()):
        faults, healthy = campaign_specs(cfg)
        assert {s.family for s in faults} == set(Family) - {Family.HEALTHY}
        assert {s.profile for s in healthy} == set(PROFILES)
    faults, healthy = campaign_specs(CampaignConfig.full())
    assert sum(s.profile == "late_start" for s in healthy) == 20
    cells = {s.cell for s in faults}
    for m in ("A", "B"):
        assert {f"power-on {m} {r}%" for r in (10, 20, 30)} <= cells
        assert {f"growing {m} {r:g} %/s" for r in (0.05, 0.1, 0.5, 1, 2)} <= cells
        assert {f"intermittent {m} {r}%" for r in (20, 30)} <= cells
        assert {f"{m} 10% abrupt", f"{m} 90% ramped"} <= cells  # the original cells stay
    assert {"two wheels together", "two wheels staggered"} <= cells


def test_the_new_cells_are_what_they_say() -> None:
    cfg = CampaignConfig.full()
    faults, healthy = campaign_specs(cfg)
    for s in faults:
        sched = [f.schedule for f in s.faults]
        if s.family is Family.POWER_ON:
            assert sched[0].onset_s == 0.0 and sched[0].ramp_s == 0.0
        elif s.family is Family.GROWING:
            f = s.faults[0]
            assert f.ratio == pytest.approx(0.30)
            assert f.ratio / f.schedule.ramp_s == pytest.approx(s.growing_rate_per_s)
            assert s.duration_s >= f.schedule.onset_s + f.schedule.ramp_s
            truth = s.truths(0.0, 0.0)[0]
            by = 0.10 if f.model.value == "A" else 0.05
            assert truth.shorted_at(truth.deadline_s or 0.0) == pytest.approx(by)
            assert truth.shorted_at(truth.checkpoints_s[-1]) == pytest.approx(0.30)
        elif s.family is Family.INTERMITTENT:
            p = sched[0]
            assert 0.5 <= p.period_s <= 2.0 and 0.2 <= p.duty * p.period_s <= 1.0 + 1e-9
            assert p.duty < 1.0 and s.faults[0].ratio in (0.2, 0.3)
        elif s.family is Family.TWO_FAULTS:
            assert len({f.wheel for f in s.faults}) == 2
            gap = sched[1].onset_s - sched[0].onset_s
            assert gap == 0.0 if s.cell.endswith("together") else 2.0 <= gap <= 6.0
        elif s.family is Family.LATE_START:
            assert s.start is not MonitorStart.AT_ZERO
            assert s.start_window_s[0] >= sched[0].onset_s + 3.0
    by_profile = {s.profile: s for s in healthy}
    spread = by_profile["tolerance"].spread
    for factors in (spread.resistance, spread.emf, spread.torque):
        assert all(0.95 <= x <= 1.05 for x in factors) and len(set(factors)) == 4
    assert by_profile["rate_50hz"].telemetry_period_s == 0.02
    assert by_profile["stop_and_go"].mission.dwell_s >= 1.0
    starts = {s.start for s in healthy if s.profile == "late_start"}
    assert starts == {MonitorStart.RANDOM, MonitorStart.MID_TURN, MonitorStart.STANDSTILL}


def test_cli_options() -> None:
    args = build_parser(["evaluate"]).parse_args(
        ["evaluate", "--out", "x", "--quick", "--workers", "3", "--seed", "7"])
    assert (args.quick, args.workers, args.seed, str(args.out), args.dask) == (
        True, 3, 7, "x", None)
    assert build_parser(["evaluate"]).parse_args(["evaluate", "--dask"]).dask == LOCAL_DASK
    addr = build_parser(["evaluate"]).parse_args(["evaluate", "--dask", "tcp://127.0.0.1:1"])
    assert addr.dask == "tcp://127.0.0.1:1"


# ------------------------------------------------------------------ a tiny campaign

TINY = CampaignConfig(
    seed=11, models=("A", "B"), ratios=(0.3,), shapes=(FaultShape.ABRUPT,), runs_per_cell=1,
    target_cells=(), onset_range_s=(3.0, 3.5), post_onset_s=1.5,
    power_on_ratios=(0.3,), power_on_runs=1, power_on_duration_s=3.0,
    growing_rates_per_s=(0.2,), growing_runs=1, growing_onset_range_s=(3.0, 3.2),
    intermittent_ratios=(0.3,), intermittent_runs=1, intermittent_post_onset_s=2.0,
    two_fault_modes=("together",), two_fault_runs=1, late_start_runs=1,
    late_start_delay_s=(0.5, 1.0), late_start_post_s=2.0, profiles=("link", "late_start"),
    healthy_runs_per_profile=1, healthy_duration_s=6.0, staggered_starts=1,
    staggered_duration_s=7.0, fault_chunk=2, healthy_chunk=1)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Evaluation]:
    out = tmp_path_factory.mktemp("eval")
    return out, evaluate(TINY, out, mode="test", workers=1, plots=False)


def test_tiny_campaign_writes_its_files(tiny: tuple[Path, Evaluation]) -> None:
    out, ev = tiny
    for name in ("evaluation.md", "evaluation.json"):
        assert (out / name).stat().st_size > 0
    assert ev.meta.fault_runs == 2 + 2 + 2 + 2 + 1 + 2 and ev.meta.healthy_runs == 2
    text = (out / "evaluation.md").read_text()
    assert "| A | 30% | abrupt | 1 |" in text and "| B | 30% | abrupt | 1 |" in text
    assert "| power-on B 30% | 1 |" in text and "| two wheels together | 1 |" in text
    assert "## Targets" in text and "per wheel-h" in text


def test_typed_results_round_trip_through_json(tiny: tuple[Path, Evaluation]) -> None:
    out, ev = tiny
    back = read_json(out / "evaluation.json")
    assert back.runs == ev.runs  # every run, record and score, exactly
    assert back.meta == ev.meta
    assert to_jsonable(back) == json.loads((out / "evaluation.json").read_text())
    one = ev.runs[0].result
    assert from_jsonable(RunResult, json.loads(json.dumps(to_jsonable(one)))) == one


def test_tiny_campaign_numbers_are_consistent(tiny: tuple[Path, Evaluation]) -> None:
    _, ev = tiny
    for run in ev.runs:
        assert run.score == score_run(run.result)  # re-scored from the raw result
        r = run.result
        assert r.alerts == tuple(sorted(r.alerts, key=lambda a: a.seq))
        assert all(a.t >= r.monitor_start_s for a in r.alerts)
        for truth, score in zip(r.conditions.faults, run.score.detector):
            confirmed = [a for a in r.alerts if a.kind is AlertKind.SHORT_CIRCUIT
                         and a.state is AlertState.CONFIRMED and a.wheel == truth.wheel
                         and truth.onset_s <= a.t <= truth.end_s]
            assert bool(confirmed) == score.detected
            if confirmed:
                assert score.delay_s == pytest.approx(max(0.0, confirmed[0].t - truth.ref_s))
    cells = {(c.model, c.ratio): c for c in ev.summary.cells}
    assert all(c.runs == 1 for c in cells.values())
    # A 30 % abrupt short is large: the default detector must catch both models.
    assert all(c.detected == 1 for c in cells.values())
    late = [r for r in ev.runs if r.result.conditions.family is Family.LATE_START]
    assert all(r.result.monitor_start_s >= r.result.conditions.faults[0].onset_s + 0.5
               for r in late)
    healthy = next(f for f in ev.summary.false_alarms if f.group == "all healthy")
    h_runs = [r for r in ev.runs if r.result.conditions.family is Family.HEALTHY]
    assert healthy.false_alarms == sum(r.score.false_alarms for r in h_runs)
    listened = sum(r.result.conditions.duration_s - r.result.monitor_start_s for r in h_runs)
    assert healthy.wheel_hours == pytest.approx(4 * listened / 3600)
    assert healthy.shorts_near_silence == 0
    scen = {s.cell: s for s in ev.summary.scenarios}
    for s in scen.values():
        runs = [r for r in ev.runs if r.result.conditions.cell == s.cell]
        assert s.passed == sum(bool(r.score.passed) for r in runs)
    targets = {t.name: t for t in ev.summary.targets}
    assert targets["power-on A 30%"].met == (scen["power-on A 30%"].passed == 1)
    rates = [p.per_wheel_h for p in ev.summary.sweep]
    assert all(a >= b for a, b in zip(rates, rates[1:]))  # thresholds ascend


@pytest.mark.slow
def test_results_do_not_depend_on_the_worker_count(tiny: tuple[Path, Evaluation]) -> None:
    _, ev = tiny
    assert score_all(run_campaign(TINY, workers=2)) == ev.runs


@pytest.mark.slow
def test_results_on_a_dask_cluster_are_the_local_results(
        tiny: tuple[Path, Evaluation]) -> None:
    distributed = pytest.importorskip("distributed")
    _, ev = tiny
    with distributed.LocalCluster(host="127.0.0.1", protocol="tcp://", processes=False,
                                  n_workers=1, threads_per_worker=1,
                                  dashboard_address=None) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        got = run_campaign(TINY, dask_address=cluster.scheduler_address)
    assert score_all(got) == ev.runs


@pytest.mark.slow
def test_dask_without_an_address_starts_a_loopback_cluster() -> None:
    pytest.importorskip("distributed")
    from rover_hil.runner import dask_client, simulate_chunk, work

    faults, _ = campaign_specs(TINY)
    power_on = [s for s in faults if s.family is Family.POWER_ON][:1]
    with dask_client(LOCAL_DASK, 1) as client:
        info = client.scheduler_info()  # type: ignore[attr-defined]
        addresses = [info["address"], *info["workers"]]
        assert all(a.startswith("tcp://127.0.0.1:") for a in addresses)
        future = client.submit(work, (0, power_on))  # type: ignore[attr-defined]
        index, results, _ = future.result()
    assert index == 0 and results == simulate_chunk(power_on)


def test_the_monitor_starts_mid_turn_or_at_standstill_inside_its_window() -> None:
    from dataclasses import replace

    import numpy as np

    from rover_hil.runner import _monitor_start

    t = np.arange(0.0, 30.0, 0.01)
    speed = np.tile(np.where((t > 12.0) & (t < 14.0), 0.0, 8.0)[:, None], (1, 4))
    yaw = np.where((t > 20.0) & (t < 21.0), 0.8, 0.0)
    _, healthy = campaign_specs(CampaignConfig.quick())
    spec = next(s for s in healthy if s.profile == "late_start")
    spec = replace(spec, start_window_s=(5.0, 25.0), duration_s=30.0)
    for kind, inside in ((MonitorStart.MID_TURN, (20.0, 21.0)),
                         (MonitorStart.STANDSTILL, (12.0, 14.0)),
                         (MonitorStart.RANDOM, (5.0, 25.0))):
        for seed in range(5):
            got = _monitor_start(replace(spec, start=kind), t, speed, yaw,
                                 np.random.default_rng(seed))
            assert inside[0] <= got <= inside[1]
    assert _monitor_start(replace(spec, start=MonitorStart.AT_ZERO), t, speed, yaw,
                          np.random.default_rng(0)) == 0.0
