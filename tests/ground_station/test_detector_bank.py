"""DetectorBank (compiled, channels in arrays) against the pure-Python detector: the same verdicts.

Every comparison is exact: each float field of every verdict must have the same bits (``-0.0``
is not ``0.0``; any NaN equals any NaN), None where the reference has None, the same enums. The
reference is one pure-Python ``ReferenceDetector`` (``reference_detector.py``, the detector
as first written) per channel; the bank is driven both one
sample at a time (:meth:`DetectorBank.update`) and in one batch (:meth:`DetectorBank.run`).
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from collections.abc import Sequence
from typing import Any

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from reference_detector import ReferenceDetector
from reference_model_choice import ChangeFit

from emulator.faults import FaultModel, Schedule, ShortCircuitFault
from emulator.mission import builtin_mission
from ground_station import detector_bank as db
from ground_station.detector import DetectorConfig, WheelDetector, WheelStatus, WheelVerdict
from ground_station.detector_bank import (
    OP_GAP,
    OP_RESET,
    OP_SAMPLE,
    DetectorBank,
    RejectedSamples,
    VerdictArrays,
)
from ground_station.errors import ConfigError
from protocols.domain import ShortModel

sim = pytest.importorskip("emulator.sim")
rover = pytest.importorskip("emulator.rover")

#: one operation: (op, channel, t_s, current_a, speed_rad_s, voltage_v)
Op = tuple[int, int, float, float, float, float]
#: what an operation gave: (exception type or None, the channel's verdict after it)
Outcome = tuple[type[BaseException] | None, WheelVerdict | None]

ONSET_S = 4.0
DURATION_S = 9.0
#: rovers of the simulated fleet: healthy, abrupt A, abrupt B, ramped B, ramped A
FAULTS: list[list[ShortCircuitFault]] = [
    [],
    [ShortCircuitFault(2, FaultModel.A, 0.10, Schedule(ONSET_S))],
    [ShortCircuitFault(3, FaultModel.B, 0.10, Schedule(ONSET_S))],
    [ShortCircuitFault(1, FaultModel.B, 0.20, Schedule(ONSET_S, ramp_s=3.0))],
    [ShortCircuitFault(4, FaultModel.A, 0.30, Schedule(ONSET_S, ramp_s=2.0))],
]
NAN = math.nan
ERRORS = (ConfigError, ValueError, OverflowError, ZeroDivisionError)
OUTCOME_ERROR = {db.OUTCOME_NONFINITE_FIRST: ConfigError, db.OUTCOME_DOMAIN_ERROR: ValueError,
                 db.OUTCOME_OVERFLOW: OverflowError,
                 db.OUTCOME_ZERO_DIVISION: ZeroDivisionError}


# -- exact comparison -----------------------------------------------------------------------------

def _bits(x: Any) -> Any:
    if isinstance(x, float):
        return "nan" if x != x else x.hex()
    return x  # None, enums


def _key(v: WheelVerdict | None) -> tuple[Any, ...] | None:
    if v is None:
        return None
    return tuple(_bits(getattr(v, f.name)) for f in dataclasses.fields(v))


def assert_same(got: Sequence[Outcome], want: Sequence[Outcome], ops: Sequence[Op]) -> None:
    assert len(got) == len(want)
    for k, ((g_exc, g_v), (w_exc, w_v)) in enumerate(zip(got, want)):
        if g_exc is not w_exc or _key(g_v) != _key(w_v):
            raise AssertionError(f"op {k} {ops[k]}:\n got  {g_exc} {g_v}\n want {w_exc} {w_v}")
    for _, g_v in got:
        assert g_v is None or all(type(getattr(g_v, f.name)) in (float, type(None), WheelStatus,
                                                                 ShortModel)
                                  for f in dataclasses.fields(g_v))


# -- three ways to run a stream of operations ----------------------------------------------------

def run_reference(ops: Sequence[Op], config: DetectorConfig | None = None,
                  n_channels: int = 4) -> list[Outcome]:
    """One reference detector per channel."""
    dets = [ReferenceDetector(config) for _ in range(n_channels)]
    out: list[Outcome] = []
    for op, ch, t, i, w, v in ops:
        det = dets[ch]
        exc: type[BaseException] | None = None
        if op == OP_SAMPLE:
            try:
                got = det.update(t, i, w, v)
                assert got is det.verdict
            except ERRORS as e:
                exc = type(e)
        elif op == OP_GAP:
            det.note_gap()
        else:
            det.reset()
        out.append((exc, det.verdict))
    return out


def run_updates(bank: DetectorBank, ops: Sequence[Op]) -> list[Outcome]:
    """The bank, one call per operation."""
    out: list[Outcome] = []
    for op, ch, t, i, w, v in ops:
        exc: type[BaseException] | None = None
        if op == OP_SAMPLE:
            try:
                got = bank.update(ch, t, i, w, v)
                assert _key(got) == _key(bank.verdict(ch))
            except ERRORS as e:
                exc = type(e)
        elif op == OP_GAP:
            bank.note_gap(ch)
        else:
            bank.reset(ch)
        out.append((exc, bank.verdict(ch)))
    return out


def _arrays(ops: Sequence[Op]) -> tuple[np.ndarray, ...]:
    a = np.array(ops, dtype=np.float64).reshape(-1, 6)
    return (a[:, 0].astype(np.int8), a[:, 1].astype(np.int64), a[:, 2], a[:, 3], a[:, 4],
            a[:, 5])


def run_batch(bank: DetectorBank, ops: Sequence[Op]) -> list[Outcome]:
    """The bank, all operations in one run call."""
    try:
        res = bank.run(*_arrays(ops))
    except RejectedSamples as e:
        res = e.verdicts
        assert set(e.rows.tolist()) == {k for k in range(len(ops))
                                        if int(res.outcome[k]) in OUTCOME_ERROR}
    assert len(res) == len(ops)
    return [(OUTCOME_ERROR.get(int(res.outcome[k])), res.verdict(k)) for k in range(len(ops))]


def check_all_ways(ops: Sequence[Op], config: DetectorConfig | None = None,
                   n_channels: int = 4) -> list[Outcome]:
    want = run_reference(ops, config, n_channels)
    one = DetectorBank(config, n_channels)
    assert_same(run_updates(one, ops), want, ops)
    batch = DetectorBank(config, n_channels)
    assert_same(run_batch(batch, ops), want, ops)
    # The two banks end in the very same state.
    assert np.array_equal(one.state, batch.state, equal_nan=True)
    assert np.array_equal(one.history, batch.history, equal_nan=True)
    return want


# -- telemetry ------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def fleet() -> list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """20 channels (5 rovers x 4 wheels) of 100 Hz telemetry with sensor noise: (t, I, w, V)."""
    batch = sim.BatchRoverSim(
        missions=[builtin_mission("patrol")] * len(FAULTS),
        faults=FAULTS,
        environment=[rover.Environment(roughness_nm=0.005) for _ in FAULTS],
        rng=[np.random.default_rng(60 + k) for k in range(len(FAULTS))],
    )
    trace = batch.run(DURATION_S, record_every=10)
    rng = np.random.default_rng(7)
    shape = trace.current_a.shape
    cur = trace.current_a + 0.005 * rng.standard_normal(shape)
    spd = trace.speed_rad_s + 0.05 * rng.standard_normal(shape)
    vol = trace.voltage_v + 0.01 * rng.standard_normal(shape)
    return [(trace.t_s, cur[:, r, j], spd[:, r, j], vol[:, r, j])
            for r in range(len(FAULTS)) for j in range(4)]


def _samples(channel: tuple[np.ndarray, ...], ch: int) -> list[Op]:
    t, i, w, v = channel
    return [(OP_SAMPLE, ch, float(t[k]), float(i[k]), float(w[k]), float(v[k]))
            for k in range(t.size)]


def _interleave(streams: Sequence[Sequence[Op]]) -> list[Op]:
    """Round robin over the streams (a fleet's frames as they arrive)."""
    out: list[Op] = []
    for k in range(max(len(s) for s in streams)):
        out.extend(s[k] for s in streams if k < len(s))
    return out


def _statuses(outcomes: Sequence[Outcome]) -> set[tuple[WheelStatus, ShortModel | None]]:
    return {(v.status, v.model) for _, v in outcomes if v is not None}


# -- tests ----------------------------------------------------------------------------------------

def test_fleet_bit_for_bit(fleet) -> None:  # type: ignore[no-untyped-def]
    # Healthy driving, abrupt and ramped Model A and B shorts, 20 channels interleaved.
    ops = _interleave([_samples(c, ch) for ch, c in enumerate(fleet)])
    want = check_all_ways(ops, n_channels=len(fleet))
    seen = _statuses(want)
    assert {(WheelStatus.CALIBRATING, None), (WheelStatus.HEALTHY, None),
            (WheelStatus.FAULT, ShortModel.A), (WheelStatus.FAULT, ShortModel.B)} <= seen
    assert any(s is WheelStatus.SUSPECT for s, _ in seen)


def test_an_encoders_quantised_speed_bit_for_bit(fleet) -> None:  # type: ignore[no-untyped-def]
    # The speeds as a 512-count encoder's count difference at 100 Hz (1.23 rad/s a count):
    # the baseline then counts its blocks' speed and current changes as timing uncertainty.
    count = 2 * np.pi / 512 * 100
    quantised = [(t, i, count * np.round(w / count), v) for t, i, w, v in fleet[:8]]
    ops = _interleave([_samples(c, ch) for ch, c in enumerate(quantised)])
    want = check_all_ways(ops, n_channels=len(quantised))
    assert (WheelStatus.HEALTHY, None) in _statuses(want)
    bank = DetectorBank(None, len(quantised))
    run_batch(bank, ops)
    assert np.allclose(bank.state[:, db.S_Q_W_RAD_S], count, rtol=1e-9)
    assert np.all(bank.state[:, db.S_W_REPEATED] >= 1)
    # The continuous (noisy) speeds never engage it: steps far below a count.
    plain = DetectorBank(None, 8)
    run_batch(plain, _interleave([_samples(c, ch) for ch, c in enumerate(fleet[:8])]))
    assert np.all(plain.state[:, db.S_Q_W_RAD_S] < db.params_of(DetectorConfig())[
        db.P_QUANT_W_RAD_S])


def test_lossy_links_gaps_and_resets(fleet) -> None:  # type: ignore[no-untyped-def]
    a_short, b_short, b_ramp, healthy, a_ramp = (_samples(fleet[k], ch) for ch, k in
                                                  enumerate((5, 10, 12, 0, 19)))
    # 0: duplicates and late (swapped) frames, a duplicate of an older frame
    s0: list[Op] = []
    for k, f in enumerate(a_short):
        s0.append(f)
        if k % 7 == 3:
            s0.append(f)
        if k % 11 == 5 and len(s0) >= 3:
            s0[-1], s0[-2] = s0[-2], s0[-1]
        if k % 50 == 20:
            s0.append(s0[-3])
    # 1: non-finite values, silent stretches longer than max_gap_s (one during the fault)
    s1: list[Op] = []
    for k, f in enumerate(b_short):
        if 250 <= k < 290 or 450 <= k < 520:
            continue
        if k % 13 == 6:
            s1.append((OP_SAMPLE, 1, f[2], NAN, f[4], f[5]))
        if k % 29 == 9:
            s1.append((OP_SAMPLE, 1, f[2], f[3], f[4], math.inf))
        s1.append(f)
    # 2: note_gap and reset mid-stream (the reset recalibrates with the short present)
    s2: list[Op] = []
    for k, f in enumerate(b_ramp):
        if k in (150, 430, 431, 600):
            s2.append((OP_GAP, 2, 0.0, 0.0, 0.0, 0.0))
        if k in (520, 700):
            s2.append((OP_RESET, 2, 0.0, 0.0, 0.0, 0.0))
        s2.append(f)
    # 3: non-finite first sample (rejected), then a frame older than the first, jittered clock
    s3: list[Op] = [(OP_SAMPLE, 3, NAN, 0.3, 15.0, 7.0), (OP_SAMPLE, 3, 0.0, 0.3, 15.0, NAN)]
    s3 += [(OP_SAMPLE, 3, f[2] + 0.004 * math.sin(k), f[3], f[4], f[5])
           for k, f in enumerate(healthy)]
    s3.insert(40, (OP_SAMPLE, 3, -1.0, 0.3, 15.0, 7.0))
    s3.insert(300, (OP_RESET, 3, 0.0, 0.0, 0.0, 0.0))
    s3.insert(301, (OP_SAMPLE, 3, NAN, NAN, NAN, NAN))
    # 4: a frame every 0.25 s during the ramp (long but not too long gaps), then a reset + gap
    s4 = [f for k, f in enumerate(a_ramp) if k < 420 or k % 25 == 0]
    s4.insert(len(s4) - 5, (OP_GAP, 4, 0.0, 0.0, 0.0, 0.0))
    ops = _interleave([s0, s1, s2, s3, s4])
    want = check_all_ways(ops, n_channels=5)
    assert ConfigError in {e for e, _ in want}
    assert (WheelStatus.FAULT, ShortModel.A) in _statuses(want)


@pytest.mark.parametrize("config", [
    DetectorConfig(history_samples=8, max_ratio_rate=0.0),
    DetectorConfig(history_samples=2, calibration_s=1.0, calibration_min_samples=20,
                   threshold=6.0, suspect_fraction=0.3, gate_fraction=0.1, max_gap_s=0.05,
                   block_s=0.05, cap_fraction=1.0, max_inflation=1.5, design_ratio_b=0.03,
                   noise_tau_s=0.008),
], ids=["history8-no-ramp", "tight"])
def test_non_default_config(fleet, config: DetectorConfig) -> None:  # type: ignore[no-untyped-def]
    ops = _interleave([_samples(fleet[k], ch) for ch, k in enumerate((5, 10, 12, 19))])
    want = check_all_ways(ops, config)
    assert any(v is not None and v.status is WheelStatus.FAULT for _, v in want)


def test_update_then_run_then_update(fleet) -> None:  # type: ignore[no-untyped-def]
    # Mixed use of one bank: single samples, batches of any size, single samples again.
    ops = _interleave([_samples(fleet[k], ch) for ch, k in enumerate((5, 10))])[:900]
    want = run_reference(ops, n_channels=2)
    bank = DetectorBank(n_channels=2)
    got = run_updates(bank, ops[:100])
    for lo, hi in ((100, 101), (101, 400), (400, 400), (400, 700)):
        got += run_batch(bank, ops[lo:hi])
    got += run_updates(bank, ops[700:])
    assert_same(got, want, ops)


def test_channels_are_independent(fleet) -> None:  # type: ignore[no-untyped-def]
    # A channel's verdicts do not depend on which other channels share the bank or run call.
    alone = run_batch(DetectorBank(n_channels=1), _samples(fleet[10], 0))
    ops = _interleave([_samples(fleet[k], ch) for ch, k in enumerate((5, 10, 0))])
    mixed = run_batch(DetectorBank(n_channels=3), [(o[0], 2 - o[1], *o[2:]) for o in ops])
    assert [_key(v) for _, v in alone] == [_key(v) for (_, v), o in zip(mixed, ops)
                                           if o[1] == 1]


def test_nonfinite_first_sample() -> None:
    bank = DetectorBank(n_channels=2)
    with pytest.raises(ConfigError, match="first sample must be finite"):
        bank.update(0, 0.0, NAN, 15.0, 7.0)
    assert bank.verdict(0) is None
    ops: list[Op] = [(OP_SAMPLE, 1, 0.0, 0.36, 15.9, 7.0), (OP_SAMPLE, 0, 0.0, 0.36, math.inf, 7.0),
                     (OP_SAMPLE, 0, 0.01, 0.36, 15.9, 7.0), (OP_SAMPLE, 0, NAN, 0.36, 15.9, 7.0)]
    with pytest.raises(RejectedSamples) as info:
        bank.run(*_arrays(ops))
    assert isinstance(info.value, ConfigError)
    res = info.value.verdicts
    assert info.value.rows.tolist() == [1]
    assert res.outcome.tolist() == [db.OUTCOME_NEW, db.OUTCOME_NONFINITE_FIRST, db.OUTCOME_NEW,
                                    db.OUTCOME_IGNORED]
    assert res.status.tolist() == [db.STATUS_CALIBRATING, db.STATUS_NONE, db.STATUS_CALIBRATING,
                                   db.STATUS_CALIBRATING]
    assert res.verdict(1) is None and np.isnan(res.residual_v[1])
    assert _key(res.verdict(3)) == _key(res.verdict(2)) == _key(bank.verdict(0))


def test_arithmetic_errors_match() -> None:
    # noise_fast_tau_s shorter than the frame interval: the fast noise estimate overshoots to a
    # negative variance and WheelDetector raises ValueError (math.sqrt) mid-sample; the bank
    # raises the same and leaves the channel as WheelDetector leaves itself.
    config = DetectorConfig(noise_fast_tau_s=0.004, calibration_s=0.2,
                            calibration_min_samples=5)
    rng = np.random.default_rng(3)
    ops: list[Op] = []
    for k in range(400):
        i = 0.36 + 0.05 * rng.standard_normal()
        w = 15.9 + 0.5 * rng.standard_normal()
        ops.append((OP_SAMPLE, k % 2, 0.01 * (k // 2), i, w,
                    4.0 * i + 0.35 * w + 0.02 * rng.standard_normal()))
    want = check_all_ways(ops, config, n_channels=2)
    assert ValueError in {e for e, _ in want}


def test_api() -> None:
    bank = DetectorBank(n_channels=3)
    assert bank.n_channels == 3
    assert bank.state.shape == (3, db.N_STATE)
    assert bank.history.shape == (3, DetectorConfig().history_samples, 4)
    assert bank.add_channels(2) == 3 and bank.n_channels == 5
    assert bank.add_channels(0) == 5
    for ch in range(5):
        assert bank.verdict(ch) is None
    v = bank.update(4, 0.0, 0.36, 15.9, 7.0)
    assert v.status is WheelStatus.CALIBRATING and bank.verdict(4) is v
    assert bank.update(4, 0.0, 0.36, 15.9, 7.0) is v  # an exact duplicate
    assert bank.update(4, 0, 0.36, 15.9, 7) is v  # ints are floats
    bank.note_gap(4)
    assert bank.verdict(4) is v
    bank.reset(4)
    assert bank.verdict(4) is None
    for bad in (-1, 5):
        with pytest.raises(IndexError):
            bank.update(bad, 0.0, 0.36, 15.9, 7.0)
        with pytest.raises(IndexError):
            bank.verdict(bad)
    with pytest.raises(IndexError):
        bank.run([0], [5], [0.0], [0.0], [0.0], [0.0])
    with pytest.raises(ConfigError):
        bank.run([3], [0], [0.0], [0.0], [0.0], [0.0])
    with pytest.raises(ConfigError):
        bank.run([0, 0], [0], [0.0], [0.0], [0.0], [0.0])
    with pytest.raises(ConfigError):
        bank.add_channels(-1)
    empty = bank.run(np.zeros(0, np.int8), np.zeros(0, np.int64), *[np.zeros(0)] * 4)
    assert isinstance(empty, VerdictArrays) and len(empty) == 0
    res = bank.run([OP_SAMPLE, OP_GAP, OP_RESET], [1, 1, 1], [0.0, 9.0, 9.0], [0.36, 0, 0],
                   [15.9, 0, 0], [7.0, 0, 0])
    assert res.outcome.tolist() == [db.OUTCOME_NEW, db.OUTCOME_OP, db.OUTCOME_OP]
    assert res.status.dtype == np.int8 and res.model.dtype == np.int8
    assert res.status.tolist() == [db.STATUS_CALIBRATING, db.STATUS_CALIBRATING, db.STATUS_NONE]
    assert _key(res.verdict(1)) == _key(res.verdict(0)) and res.verdict(2) is None
    assert bank.verdict(1) is None
    # A duplicate right after a run returns the verdict the run left.
    res = bank.run([OP_SAMPLE], [0], [1.0], [0.36], [15.9], [7.0])
    assert _key(bank.update(0, 1.0, 0.36, 15.9, 7.0)) == _key(res.verdict(0))


def test_power_matches_python() -> None:
    # ChangeFit's d**3 and d**4 (CPython: the C library's pow) against the kernel's moments.
    rng = np.random.default_rng(5)
    mm = rng.standard_normal(5)
    m = mm.tolist()
    for d0, d1 in rng.standard_normal((3000, 2)) * 10.0 ** rng.uniform(-8, 8, (3000, 2)):
        d0, d1 = float(d0), float(d1)
        want3 = (d0**3 * m[0] + 3.0 * d0 * d0 * d1 * m[1] + 3.0 * d0 * d1 * d1 * m[2]
                 + d1**3 * m[3])
        want4 = (d0**4 * m[0] + 4.0 * d0**3 * d1 * m[1] + 6.0 * d0 * d0 * d1 * d1 * m[2]
                 + 4.0 * d0 * d1**3 * m[3] + d1**4 * m[4])
        assert db._mom3(mm, 0, d0, d1).hex() == want3.hex()
        assert db._mom4(mm, 0, d0, d1).hex() == want4.hex()


# -- random streams -------------------------------------------------------------------------------

FAST = DetectorConfig(calibration_s=0.05, calibration_min_samples=3, history_samples=4,
                      threshold=2.0, block_s=0.02, max_gap_s=0.1)

_op = st.tuples(
    st.sampled_from([OP_SAMPLE] * 12 + [OP_GAP, OP_RESET]),
    st.integers(0, 2),
    st.sampled_from([0.01] * 8 + [0.0, -0.02, 0.005, 0.15, 1.0]),  # clock step (s)
    st.floats(-1.0, 2.0),  # current (A)
    st.floats(-5.0, 25.0),  # speed (rad/s)
    st.one_of(st.floats(-0.05, 0.05), st.floats(-0.5, 0.0), st.floats(-12.0, 12.0)),  # parity
    st.sampled_from([None] * 20 + ["dup", "nan_i", "nan_v", "inf_t", "zero"]),
)


#: the default, fast calibration, and two far outside the intended ranges (the fast noise
#: estimate overshoots to negative variances, the slow level can reach exactly zero): their
#: arithmetic errors must match too
CONFIGS = [None, FAST,
           dataclasses.replace(FAST, noise_fast_tau_s=0.004, max_ratio_rate=0.0,
                               history_samples=2),
           dataclasses.replace(FAST, noise_floor_v=1e-200, noise_tau_s=0.001, noise_init_v=1e-3)]


@settings(max_examples=60)
@given(st.lists(_op, min_size=30, max_size=160), st.sampled_from(CONFIGS))
def test_random_streams(draw_ops: list[tuple[Any, ...]], config: DetectorConfig | None) -> None:
    clocks = [0.0, 0.0, 0.0]
    last: list[Op | None] = [None, None, None]
    ops: list[Op] = []
    for op, ch, dt, i, w, parity, twist in draw_ops:
        if op != OP_SAMPLE:
            ops.append((op, ch, 0.0, 0.0, 0.0, 0.0))
            continue
        prev = last[ch]
        if twist == "dup" and prev is not None:
            ops.append(prev)
            continue
        clocks[ch] += dt
        v = 4.0 * i + 0.35 * w + parity
        f: Op = (OP_SAMPLE, ch, clocks[ch], i, w, v)
        if twist == "nan_i":
            f = (OP_SAMPLE, ch, clocks[ch], NAN, w, v)
        elif twist == "nan_v":
            f = (OP_SAMPLE, ch, clocks[ch], i, w, -math.inf)
        elif twist == "inf_t":
            f = (OP_SAMPLE, ch, math.inf, i, w, v)
        elif twist == "zero":
            f = (OP_SAMPLE, ch, clocks[ch], -0.0, 0.0, 0.0)
        ops.append(f)
        last[ch] = f
    check_all_ways(ops, config, n_channels=3)


# -- the change fit alone, on arbitrary (also degenerate) inputs ----------------------------------

_num = st.one_of(st.floats(-2.0, 2.0), st.floats(-30.0, 30.0),
                 st.sampled_from([0.0, -0.0, 1e-300, -1e-300, 1e150, -1e150, 1e-160]))
_sample = st.tuples(st.sampled_from([0.0, 0.0, 0.01, 0.02, 1e-9, 0.5]), _num, _num, _num)


def _fit_fields(fit: ChangeFit) -> tuple[Any, ...]:
    model = -1 if fit.model is None else (0 if fit.model is ShortModel.A else 1)
    return tuple(_bits(x) for x in (float(fit.n), *fit.mom, fit.sigma2, float(fit.placed),
                                    NAN if fit.t0 is None else fit.t0, float(model),
                                    NAN if fit.ratio is None else fit.ratio,
                                    NAN if fit.ratio_a is None else fit.ratio_a,
                                    NAN if fit.ratio_b is None else fit.ratio_b, fit.log_odds))


def _row_fields(s: np.ndarray) -> tuple[Any, ...]:
    idx = [db.S_FIT_N, *range(db.S_MOM, db.S_MOM + db.N_MOM), db.S_FIT_SIGMA2_V2,
           db.S_FIT_PLACED, db.S_FIT_T0_S, db.S_FIT_MODEL, db.S_FIT_RATIO, db.S_FIT_RATIO_A,
           db.S_FIT_RATIO_B, db.S_FIT_LOG_ODDS]
    return tuple(_bits(float(s[k])) for k in idx)


@settings(max_examples=150)
@given(history=st.lists(_sample, min_size=1, max_size=12), extra=st.lists(_sample, max_size=8),
       cap=st.integers(2, 6), r_b=st.sampled_from([4.0, 0.5, 1e-3]),
       k_b=st.sampled_from([0.35, 0.05]), noise=st.sampled_from([2.5e-3, 1e-6, 0.0, 5e-324]),
       max_ratio=st.sampled_from([0.95, 0.3]), rate=st.sampled_from([3.0, 0.0, 50.0]),
       signal=st.sampled_from([-math.inf, 0.0, 0.015, 0.3]))
def test_change_fit_alone(history: list[tuple[float, ...]], extra: list[tuple[float, ...]],
                          cap: int, r_b: float, k_b: float, noise: float, max_ratio: float,
                          rate: float, signal: float) -> None:
    p = db.params_of(DetectorConfig(max_ratio=max_ratio, max_ratio_rate=rate))
    fit = ChangeFit(max_ratio, rate)
    ref: deque[tuple[float, float, float, float]] = deque(maxlen=cap)
    s = np.zeros(db.N_STATE)
    db._fit_clear(s)
    hb = np.zeros((cap, 4))
    t = 1.0
    for dt, e, i, w in history:  # the detector's history.append, and the ring buffer's
        t += dt
        ref.append((t, e, i, w))
        head = int(s[db.S_HIST_HEAD])
        hb[head] = (t, e, i, w)
        s[db.S_HIST_HEAD] = (head + 1) % cap
        s[db.S_HIST_COUNT] = min(s[db.S_HIST_COUNT] + 1, cap)
    fit.place(ref, r_b, k_b, noise)
    db._fit_place(s, hb, r_b, k_b, noise)
    assert _row_fields(s) == _fit_fields(fit)
    t_signal = t - signal
    for k in range(len(extra) + 1):
        if k:
            dt, e, i, w = extra[k - 1]
            t += dt
            fit.accumulate(t - fit.t0, e, i, w)  # type: ignore[operator]
            db._fit_accumulate(s, t - s[db.S_FIT_T0_S], e, i, w)
            t_signal = t if abs(i) > 0.1 else t_signal
        want: type[BaseException] | None = None
        try:
            fit.classify(r_b, k_b, t_signal)
        except ERRORS as exc:
            want = type(exc)
        got = OUTCOME_ERROR.get(db._fit_classify(p, s, r_b, k_b, t_signal))
        assert got is want
        assert _row_fields(s) == _fit_fields(fit)


_moment = st.one_of(st.floats(-50.0, 50.0), st.floats(0.0, 1e4), st.sampled_from([0.0, -0.0]),
                    st.floats(-1e-6, 1e-6))


@settings(max_examples=200)
# Model B's signature norm over Model A's underflowing to zero (the ramps' prior scale):
@example(mom=[0.3, -1.0, 0.5, 2.0, -0.7, 1.0, 1e3, 4.0, 9.0, -1e3, 1.0, 2.0, 3.0, 4e-323, 1.0,
              2.0, 3.0, 4.0], n=10, r_b=2.0, k_b=0.5, sigma2=2.5e-3, max_ratio=0.95,
         rate=3.0, t0=0.0, signal=0.2)
@given(mom=st.lists(_moment, min_size=18, max_size=18), n=st.sampled_from([1, 2, 3, 4, 10]),
       r_b=st.sampled_from([4.0, 0.5]), k_b=st.sampled_from([0.35, -0.2]),
       sigma2=st.sampled_from([2.5e-3, 1e-6, 0.0, 1e-310]),
       max_ratio=st.sampled_from([0.95, 0.3]), rate=st.sampled_from([3.0, 0.0]),
       t0=st.sampled_from([0.0, -0.0, 2.0]), signal=st.sampled_from([-math.inf, 0.0, 0.2, 5.0]))
def test_classify_on_any_moments(mom: list[float], n: int, r_b: float, k_b: float,
                                 sigma2: float, max_ratio: float, rate: float, t0: float,
                                 signal: float) -> None:
    # ChangeFit.classify is a function of the moment sums: any vector reaches every branch.
    fit = ChangeFit(max_ratio, rate)
    fit.n, fit.mom, fit.sigma2, fit.placed, fit.t0 = n, list(mom), sigma2, True, t0
    s = np.zeros(db.N_STATE)
    db._fit_clear(s)
    s[db.S_FIT_N], s[db.S_FIT_SIGMA2_V2], s[db.S_FIT_PLACED], s[db.S_FIT_T0_S] = n, sigma2, 1, t0
    s[db.S_MOM:db.S_MOM + db.N_MOM] = mom
    p = db.params_of(DetectorConfig(max_ratio=max_ratio, max_ratio_rate=rate))
    want: type[BaseException] | None = None
    try:
        fit.classify(r_b, k_b, t0 + signal)
    except ERRORS as exc:
        want = type(exc)
    assert OUTCOME_ERROR.get(db._fit_classify(p, s, r_b, k_b, t0 + signal)) is want
    assert _row_fields(s) == _fit_fields(fit)


# -- the product's WheelDetector is a view on a bank channel -----------------------------------

def test_wheel_detectors_on_one_bank_equal_the_reference(
        fleet: list[tuple[np.ndarray, ...]]) -> None:
    """Four WheelDetectors sharing one bank (as a rover's FDI holds them) and one with a bank
    of its own give the reference's verdicts, sample by sample, gaps and resets included."""
    ops = _interleave([_samples(fleet[4 + j], j) for j in range(4)])  # the abrupt A rover
    ops.insert(len(ops) // 3, (OP_GAP, 1, NAN, NAN, NAN, NAN))
    ops.insert(len(ops) // 2, (OP_RESET, 2, NAN, NAN, NAN, NAN))
    want = run_reference(ops)
    bank = DetectorBank(n_channels=0)
    shared = [WheelDetector(bank=bank) for _ in range(4)]
    alone = WheelDetector()
    assert [d.channel for d in shared] == [0, 1, 2, 3] and bank.n_channels == 4
    got: list[Outcome] = []
    alone_got: list[Outcome] = []
    for op, ch, t, i, w, v in ops:
        det = shared[ch]
        if op == OP_SAMPLE:
            det.update(t, i, w, v)
            if ch == 3:
                alone.update(t, i, w, v)
                alone_got.append((None, alone.verdict))
        elif op == OP_GAP:
            det.note_gap()
        else:
            det.reset()
        got.append((None, det.verdict))
    assert_same(got, want, ops)
    wheel3 = [k for k, o in enumerate(ops) if o[1] == 3]
    assert_same(alone_got, [want[k] for k in wheel3], [ops[k] for k in wheel3])
    assert _statuses(want) >= {(WheelStatus.FAULT, ShortModel.A)}


def test_wheel_detector_refuses_a_foreign_config_or_channel() -> None:
    bank = DetectorBank(n_channels=1)
    with pytest.raises(ConfigError):
        WheelDetector(DetectorConfig(threshold=9.0), bank=bank)
    with pytest.raises(ConfigError):
        WheelDetector(bank=bank, channel=1)
    with pytest.raises(ConfigError):
        WheelDetector(channel=0)
    assert WheelDetector(bank=bank, channel=0).channel == 0


def test_verdicts_built_by_slot_setters_equal_constructed_ones(
        fleet: list[tuple[np.ndarray, ...]]) -> None:
    """The bank builds each WheelVerdict without its __init__: the object is the same one the
    constructor makes (equal, same hash and repr), with and without a model."""
    bank = DetectorBank(n_channels=1)
    seen_model = seen_none = False
    for op in _samples(fleet[4 + 1], 0):  # wheel 2 of the abrupt A rover: healthy, then A
        v = bank.update(0, *op[2:])
        again = WheelVerdict(*(getattr(v, f.name) for f in dataclasses.fields(v)))
        assert v == again and hash(v) == hash(again) and repr(v) == repr(again)
        seen_model |= v.model is not None
        seen_none |= v.model is None
    assert seen_model and seen_none


def test_the_kernel_compiles_where_numba_cannot_cache() -> None:
    # numba refuses cache=True where it finds no writable place (here: source with no file);
    # the module's decorator then compiles without the cache instead of failing the import.
    scope: dict[str, Any] = {}
    exec("def twice(x):\n    return 2.0 * x\n", scope)  # noqa: S102
    compiled = db._njit(scope["twice"])
    assert compiled(1.5) == 3.0
    assert compiled.signatures  # really compiled, not the Python function
