"""The FDI's per-sample shortcuts change nothing: the quiet lifecycle, the healthy wheel's fast
path, the cached parameter estimate and the estimates and assessments built by slot setters."""

from __future__ import annotations

import math
import random
from typing import Any

import numpy as np
import pytest
import synth
from hypothesis import given, settings
from hypothesis import strategies as st

from emulator.faults import FaultModel
from ground_station import fdi as fdi_module
from ground_station.estimator import (
    Assessment,
    MotorEstimator,
    ParameterEstimate,
    _assessment,
    without_verdict,
)
from ground_station.fdi import FdiConfig, RoverFdi
from ground_station.lifecycle import AlertLifecycle, LifecycleConfig
from protocols.alerts import AlertKind
from protocols.domain import ShortModel


class _NeverQuiet(AlertLifecycle):
    """A lifecycle that never says it is quiet: its callers take no shortcut around it."""

    @property  # type: ignore[override]
    def quiet(self) -> bool:
        return False

    @quiet.setter
    def quiet(self, value: bool) -> None:
        pass


def _calls(seed: int, model: FaultModel | None, onset_s: float, ramp_s: float = 0.0,
           end_s: float = math.inf) -> list[tuple[Any, ...]]:
    """A rover's samples (a short on wheel 2 from ``onset_s`` to ``end_s``, or none) with odd
    events mixed in: late and duplicate frames, non-finite values, silences, conflicts,
    corrupt frames, temperatures, ticks between frames."""
    scs = [synth.WheelScenario(roughness_rel=0.15, load_steps=((3.0, 0.26),)) for _ in range(4)]
    healthy = synth.simulate(scs, 16.0, np.random.default_rng(seed), common_roughness=0.6)
    tel = healthy
    if model is not None:
        scs[1] = synth.WheelScenario(roughness_rel=0.15, load_steps=((3.0, 0.26),),
                                     fault_model=model, fault_ratio=0.2, fault_onset_s=onset_s,
                                     fault_ramp_s=ramp_s)
        tel = synth.simulate(scs, 16.0, np.random.default_rng(seed), common_roughness=0.6)
        after = tel.t_s >= end_s  # the short ends: the healthy run's wheel 2 from then on
        for series, healthy_series in ((tel.current_a, healthy.current_a),
                                       (tel.speed_rad_s, healthy.speed_rad_s),
                                       (tel.voltage_v, healthy.voltage_v)):
            series[after, 1] = healthy_series[after, 1]
    rng = random.Random(seed)
    calls: list[tuple[Any, ...]] = []
    for k in range(tel.t_s.size):
        t = float(tel.t_s[k])
        for j in range(4):
            w = j + 1
            i, s, v = (float(tel.current_a[k, j]), float(tel.speed_rad_s[k, j]),
                       float(tel.voltage_v[k, j]))
            if w == 3 and 7.0 <= t < 7.8:
                continue  # wheel 3 silent: lost, then resumed
            if w == 4 and 9.0 <= t < 9.6:
                calls.append(("on_integrity", t, w, False, "conflict"))
                continue
            if w == 4 and 9.6 <= t < 9.7:
                calls.append(("on_integrity", t, w, True, ""))
            u = rng.random()
            if u < 0.01:
                calls.append(("on_sample", t - rng.choice([0.05, 0.3]), w, i, s, v))
            elif u < 0.015:
                calls.append(("on_sample", t, w, math.nan, s, v))
            elif u < 0.02:
                calls.append(("on_corrupt", t, rng.choice([None, w]), rng.choice([1, 8])))
            elif u < 0.022:
                calls.append(("on_temperature", t, w, rng.choice([25.0, 60.0])))
            elif u < 0.024:
                calls.append(("on_heard", t, w))
            calls.append(("on_sample", t, w, i, s, v))
            if u > 0.99:
                calls.append(("on_sample", t, w, i, s, v))  # a duplicate
        if 11.0 <= t < 12.5:
            calls.append(("on_corrupt", t, 1, 1))  # a burst: telemetry_corrupt on wheel 1
        calls.append(("on_tick", t))
        if rng.random() < 0.2:
            calls.append(("on_tick", t + 0.005))  # a tick between frames (live silence)
    return calls


def _run(calls: list[tuple[Any, ...]], config: FdiConfig | None, shortcuts: bool) -> list[str]:
    if shortcuts:
        fdi = RoverFdi("r1", config)
    else:
        original = fdi_module.AlertLifecycle
        fdi_module.AlertLifecycle = _NeverQuiet  # type: ignore[misc]
        try:
            fdi = RoverFdi("r1", config)
        finally:
            fdi_module.AlertLifecycle = original  # type: ignore[misc]
    lifecycles = [life for ws in fdi._wheels.values() for life in (ws.short, ws.lost, ws.corrupt)]
    lifecycles += [fdi._rover_corrupt, *fdi._conflict.values()]
    plain = (int, float, str, tuple, type(None), Assessment)
    out = []
    for name, *args in calls:
        records = getattr(fdi, name)(*args)
        out.append(repr(records))
        if name == "on_sample":
            out.append(repr(fdi.diagnosis(args[1])))
        # Every lifecycle's whole state but the flag itself (its clock included), and each
        # wheel's own: its plain values, the episode tracker, the corrupt-frame rate.
        out.append(repr([{k: v for k, v in vars(life).items()
                          if k not in ("quiet", "sequence")} for life in lifecycles]))
        for ws in fdi._wheels.values():
            out.append(repr([{k: v for k, v in vars(ws).items() if isinstance(v, plain)},
                             vars(ws.tracker), vars(ws.rate)]))
    out.append(repr(fdi.snapshot()))
    return out


@pytest.mark.parametrize(("seed", "model", "onset_s", "ramp_s", "end_s"), [
    (1, None, 0.0, 0.0, math.inf),
    (2, FaultModel.A, 6.0, 0.0, math.inf),
    (3, FaultModel.B, 5.0, 0.0, 8.0),
    (4, FaultModel.A, 4.0, 6.0, math.inf),
    (5, FaultModel.B, 0.0, 0.0, math.inf),
    (6, FaultModel.A, 3.0, 0.0, 6.0),
])
def test_the_shortcuts_give_what_the_full_updates_give(
        seed: int, model: FaultModel | None, onset_s: float, ramp_s: float,
        end_s: float) -> None:
    calls = _calls(seed, model, onset_s, ramp_s, end_s)
    configs: list[FdiConfig | None] = [None, FdiConfig(
        use_torque_balance=False, lost_after_s=0.05, max_late_s=0.01, intermittent_hold_s=0.5,
        short_lifecycle=LifecycleConfig(0.0, 0.0, 0.0, 0.0, 0.0, 1, 0.5, update_min_s=0.0))]
    for config in configs:
        fast = _run(calls, config, shortcuts=True)
        full = _run(calls, config, shortcuts=False)
        assert fast == full
        if model is not None:  # the judgement ran, not only the healthy wheels' shortcut
            assert any("SHORT_CIRCUIT" in line for line in fast)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.sampled_from([0.0, 0.01, 0.3, 1.0, 7.0, 45.0, -0.5, -3.0]),
                          st.booleans(), st.booleans()), max_size=80),
       st.integers(min_value=1, max_value=3), st.sampled_from([0.5, 5.0, 60.0]))
def test_a_quiet_lifecycle_changes_only_its_clock_on_an_inactive_update(
        steps: list[tuple[float, bool, bool]], burst: int, refill_s: float) -> None:
    cfg = LifecycleConfig(confirm_hold_s=0.2, confirm_max_s=0.5, drop_hold_s=0.3,
                          clear_hold_s=1.0, rearm_s=0.5, burst=burst, refill_s=refill_s)
    life = AlertLifecycle("r1", 1, AlertKind.TELEMETRY_LOST, cfg)
    t = 0.0
    for dt, active, probe in steps:
        t += dt
        if probe and life.quiet:
            before = dict(vars(life))
            assert life.update(t, False, detail=lambda: "never made") is None
            after = dict(vars(life))
            clock = before.pop("clock_s")
            assert after.pop("clock_s") == (clock if t < clock else t)
            assert after == before
        life.update(t, active)
        assert life.quiet == (life.phase.value == "idle" and life._active is False
                              and life._tokens == burst)


@settings(max_examples=200, deadline=None)
@given(st.sampled_from([None, ShortModel.A, ShortModel.B]),
       st.one_of(st.none(), st.floats(allow_nan=True)), st.one_of(st.none(), st.floats()),
       st.floats(allow_nan=True), st.floats(allow_nan=True), st.booleans(), st.booleans(),
       st.booleans())
def test_assessments_built_by_slot_setters_are_the_constructed_ones(
        model: ShortModel | None, ratio: float | None, sigma: float | None, z_r: float,
        z_k: float, ambient: bool, relative: bool, decided: bool) -> None:
    built = _assessment(model, ratio, sigma, z_r, z_k, ambient, relative=relative,
                        decided=decided)
    made = Assessment(model, ratio, sigma, z_r, z_k, ambient, relative=relative,
                      decided=decided)
    assert type(built) is Assessment and repr(built) == repr(made)
    assert repr(_assessment(model, ratio, sigma, z_r, z_k, ambient)) == repr(
        Assessment(model, ratio, sigma, z_r, z_k, ambient))
    assert repr(without_verdict(made)) == repr(
        Assessment(None, None, None, z_r, z_k, ambient))
    if not any(isinstance(x, float) and math.isnan(x) for x in (ratio, z_r, z_k)):
        assert built == made and hash(built) == hash(made)


def test_the_estimate_is_made_again_whenever_what_it_reports_moves() -> None:
    est = MotorEstimator()
    rng = np.random.default_rng(3)

    def fresh(e: MotorEstimator) -> ParameterEstimate:
        # What the property computed before it kept its object, from the filter's state.
        sr, sk = math.sqrt(max(e._prr, 0.0)), math.sqrt(max(e._pkk, 0.0))
        return ParameterEstimate(
            e._t_last if e._t_last is not None else math.nan, e._r, e._k, sr, sk,
            e._prk / (sr * sk) if sr > 0 and sk > 0 else 0.0, e._temperature_c is not None,
            e._blocks)

    assert repr(est.estimate) == repr(fresh(est))
    for k in range(3000):
        t = 0.01 * k
        i = 0.4 + 0.2 * math.sin(t) + 0.01 * rng.standard_normal()
        w = 15.0 + 3.0 * math.cos(0.7 * t)
        est.update(t, i, w, 2.3 * i + 0.42 * w + 0.01 * rng.standard_normal(), 0.01)
        if k % 97 == 0:
            est.set_temperature(None if k % 2 else 20.0 + k / 100)
        if k % 1000 == 999:
            est.widen()
        if k % 7 == 0:
            assert repr(est.estimate) == repr(fresh(est))
            assert est.estimate is est.estimate
    est.reset()
    assert repr(est.estimate) == repr(fresh(est))
