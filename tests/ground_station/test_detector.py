"""The default detector on seeded synthetic telemetry: detection, isolation, model, ratio."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import synth

from emulator.faults import FaultModel
from ground_station.detector import (
    DetectorConfig,
    NominalMotor,
    ShortModel,
    WheelDetector,
    WheelStatus,
)
from ground_station.errors import ConfigError
from protocols.motor import MotorFileError

ONSET_S = 5.0
N_WHEELS = 6


def _faulty(model: FaultModel, ratio: float, closed_loop: bool = True) -> list[synth.Telemetry]:
    sc = synth.WheelScenario(
        closed_loop=closed_loop,
        roughness_rel=0.1,
        fault_model=model,
        fault_ratio=ratio,
        fault_onset_s=ONSET_S,
    )
    return [synth.simulate([sc] * N_WHEELS, ONSET_S + 1.5, np.random.default_rng(seed))
            for seed in (21,)]


@pytest.mark.parametrize(
    ("model", "ratio", "max_delay_s", "closed_loop"),
    [
        (FaultModel.A, 0.10, 0.05, True),
        (FaultModel.A, 0.10, 0.05, False),
        (FaultModel.B, 0.10, 0.05, True),
        (FaultModel.B, 0.10, 0.05, False),
        (FaultModel.A, 0.05, 0.15, True),
        (FaultModel.A, 0.05, 0.15, False),
        (FaultModel.B, 0.03, 0.05, True),  # open loop at 3 %: see the benchmark's numbers
    ],
)
def test_short_detected_classified_and_sized(
    model: FaultModel, ratio: float, max_delay_s: float, closed_loop: bool
) -> None:
    for tel in _faulty(model, ratio, closed_loop):
        for j in range(N_WHEELS):
            verdicts = synth.run_detector(synth.frames(tel, j))
            t_fault = synth.first_fault_s(verdicts)
            assert t_fault is not None and ONSET_S <= t_fault <= ONSET_S + max_delay_s
            late = synth.verdict_at(verdicts, ONSET_S + 1.0)
            assert late.status is WheelStatus.FAULT
            assert late.model is ShortModel(model.value)
            assert late.ratio is not None and abs(late.ratio - ratio) < 0.05
            assert late.residual_v < 0  # a short lowers R (and Ke): negative parity


def test_no_verdict_before_calibration_and_heating_has_the_other_sign() -> None:
    det = WheelDetector()
    v = det.update(0.0, 0.36, 15.9, 7.0)
    assert v.status is WheelStatus.CALIBRATING and v.model is None and v.ratio is None
    # Healthy steady data, then R up by 8 % (a warm winding): residual positive, no alarm.
    rng = np.random.default_rng(3)
    t = 0.0
    for k in range(600):
        t = k * 0.01
        r = 4.0 * (1.08 if k >= 400 else 1.0)
        i_a = 0.45 + 0.02 * rng.standard_normal()
        w = 14.0 + 0.05 * rng.standard_normal()
        v = det.update(t, i_a + 0.005 * rng.standard_normal(), w, r * i_a + 0.35 * w)
        if k == 405:
            assert v.residual_v > 0.05
    assert v.status is WheelStatus.HEALTHY


def test_same_samples_give_the_same_verdicts() -> None:
    sc = synth.WheelScenario(fault_model=FaultModel.B, fault_ratio=0.2, fault_onset_s=3.0)
    tel = synth.simulate([sc], 4.0, np.random.default_rng(5))
    stream = synth.frames(tel, 0)
    assert synth.run_detector(stream) == synth.run_detector(stream)


def test_duplicates_and_non_finite_frames_change_nothing() -> None:
    sc = synth.WheelScenario(fault_model=FaultModel.A, fault_ratio=0.1, fault_onset_s=3.0)
    tel = synth.simulate([sc], 4.0, np.random.default_rng(6))
    stream = synth.frames(tel, 0)
    clean = synth.run_detector(stream)
    noisy: list[synth.Frame] = []
    for k, frame in enumerate(stream):
        noisy.append(frame)
        if k % 7 == 0:
            noisy.append(frame)  # duplicate
        if k % 11 == 0:
            noisy.append((frame[0], float("nan"), frame[2], frame[3]))
    det = WheelDetector()
    dirty = [det.update(*f) for f in noisy]
    assert dirty[-1] == clean[-1]


def test_reset_restarts_calibration() -> None:
    det = WheelDetector()
    for k in range(300):
        det.update(k * 0.01, 0.4, 14.0, 4.0 * 0.4 + 0.35 * 14.0)
    assert det.verdict is not None and det.verdict.status is WheelStatus.HEALTHY
    det.reset()
    assert det.verdict is None
    assert det.update(10.0, 0.4, 14.0, 6.5).status is WheelStatus.CALIBRATING


@pytest.mark.parametrize(
    "change",
    [{"threshold": 0.0}, {"gate_fraction": 0.9, "suspect_fraction": 0.5}, {"max_ratio": 1.0},
     {"noise_tau_s": float("nan")}, {"history_samples": 1}],
)
def test_bad_config_is_refused(change: dict[str, float]) -> None:
    with pytest.raises(ConfigError):
        dataclasses.replace(DetectorConfig(), **change)
    with pytest.raises(MotorFileError):
        NominalMotor(resistance_ohm=-1.0)
    with pytest.raises(ValueError):
        NominalMotor(inertia_kg_m2=0.0)


@pytest.mark.parametrize("model", [FaultModel.A, FaultModel.B])
def test_ramped_short_is_classified_and_sized_at_its_current_ratio(model: FaultModel) -> None:
    """A short growing linearly over 2 s: the ramp fit names the model, and the ratio is the
    one acting now, not the average since the change point."""
    sc = synth.WheelScenario(closed_loop=True, roughness_rel=0.1, fault_model=model,
                             fault_ratio=0.3, fault_onset_s=ONSET_S, fault_ramp_s=2.0)
    tel = synth.simulate([sc] * N_WHEELS, ONSET_S + 2.0, np.random.default_rng(31))
    right = 0
    for j in range(N_WHEELS):
        verdicts = synth.run_detector(synth.frames(tel, j))
        late = synth.verdict_at(verdicts, ONSET_S + 1.5)  # delta acting: 0.225
        assert late.status is WheelStatus.FAULT
        if late.model is ShortModel(model.value):
            right += 1
            assert late.ratio is not None and abs(late.ratio - 0.225) < 0.06
    assert right >= N_WHEELS - 1


def test_ramp_fit_can_be_turned_off() -> None:
    assert DetectorConfig(max_ratio_rate=0.0).max_ratio_rate == 0.0
    with pytest.raises(ConfigError):
        DetectorConfig(max_ratio_rate=-1.0)


def test_short_found_after_a_start_from_standstill() -> None:
    """Calibrated at rest (nothing excites Ke), then drives off: the start-up transient must
    not inflate the noise estimate and hide a 10 % Model A short 3 s later."""
    sc = synth.WheelScenario(closed_loop=True, roughness_rel=0.15, fault_model=FaultModel.A,
                             fault_ratio=0.1, fault_onset_s=6.0, speed_ref_rad_s=0.0,
                             speed_ref_steps=((3.0, 14.0),))
    healthy = dataclasses.replace(sc, fault_model=None, fault_ratio=0.0)
    tel = synth.simulate([sc, healthy], 8.0, np.random.default_rng(3))
    faulty = synth.run_detector(synth.frames(tel, 0))
    t_fault = synth.first_fault_s(faulty)
    assert t_fault is not None and 6.0 <= t_fault <= 6.1
    assert synth.first_fault_s(synth.run_detector(synth.frames(tel, 1))) is None
