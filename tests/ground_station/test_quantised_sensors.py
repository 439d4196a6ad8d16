"""A standing rover's sensors read offsets and quantisation steps, not a motor: neither the
detector's baseline nor the parameter estimate may learn R or Ke from them.

Numbers from ``tools/pwm_rover_sim.py`` (see ``test_pwm_sim.py``): a 512-count wheel encoder
reads 1.23 rad/s per count at 100 Hz, a 10-bit current ADC 11.7 mA per bit. Its speed, a
count difference over the telemetry period, is also half a period late: the baseline must not
learn that lag as R either."""

from __future__ import annotations

import numpy as np

from ground_station.detector import DetectorConfig, WheelDetector, WheelStatus
from ground_station.estimator import MotorEstimator
from protocols.motor import TABLE_I, NominalMotor

COUNT_RAD_S = 2 * np.pi / 512 * 100  # one encoder count per 10 ms
ADC_A = 12.0 / 1024


def test_an_encoder_count_of_creep_on_a_slope_does_not_pull_ke_down() -> None:
    # Held on a slope: the speed loop draws 86 mA at zero speed (V = R I), and the wheel
    # creeps back by one encoder count every 0.37 s.
    est = MotorEstimator(TABLE_I)
    rng = np.random.default_rng(3)
    r_ohm = 3.5  # a cold winding
    for k in range(2000):
        t = 0.01 * k
        current = 0.086 + rng.normal(0.0, 0.002)
        speed = -COUNT_RAD_S if k % 37 == 36 else 0.0
        est.update(t, current, speed, r_ohm * current + rng.normal(0.0, 0.02), 0.03)
    e = est.estimate
    assert abs(e.resistance_ohm - r_ohm) < 0.05 * r_ohm
    # Ke is not seen at zero speed: it keeps its prior (a count every 0.37 s read as motion
    # had pulled it to 0.17, a Model B 31 % on a healthy wheel).
    assert abs(e.emf_constant_v_s_rad - TABLE_I.emf_constant_v_s_rad) < 0.02


def _standing_then_driving(det: WheelDetector, motor: NominalMotor) -> list[WheelStatus]:
    """3 s standing (a 10-bit current offset of one or two bits, 0.109 V of voltage offset),
    0.4 s of breakaway current at zero speed, then driving at 12 rad/s."""
    rng = np.random.default_rng(5)
    statuses = []
    r, ke = motor.resistance_ohm * 1.03, motor.emf_constant_v_s_rad
    for k in range(1000):
        t = 0.01 * k
        if t < 3.0:
            current, speed, voltage = ADC_A * (1 + (k % 3 == 0)), 0.0, 0.109
        elif t < 3.4:
            current = ADC_A * round(1.5 * (t - 3.0) / 0.4 / ADC_A)
            speed, voltage = 0.0, r * current
        else:
            current = ADC_A * round((0.4 + rng.normal(0.0, 0.02)) / ADC_A)
            speed = COUNT_RAD_S * round(12.0 / COUNT_RAD_S + rng.uniform(-0.5, 0.5))
            voltage = r * current + ke * 12.0 + rng.normal(0.0, 0.01)
        statuses.append(det.update(t, current, speed, voltage).status)
    return statuses


def test_a_baseline_learnt_standing_does_not_alarm_as_the_rover_sets_off() -> None:
    motor = NominalMotor(resistance_ohm=5.0, emf_constant_v_s_rad=0.8,
                         torque_constant_nm_a=0.8, rated_current_a=1.5, supply_voltage_v=24.0)
    det = WheelDetector(DetectorConfig(motor=motor))
    statuses = _standing_then_driving(det, motor)
    assert WheelStatus.FAULT not in statuses
    assert WheelStatus.SUSPECT not in statuses
    # It calibrates on 2 s of turning, not on the standstill: still calibrating 1.5 s after
    # the rover set off, testing 2.5 s after.
    assert statuses[int(4.9 / 0.01)] is WheelStatus.CALIBRATING
    assert statuses[int(5.9 / 0.01)] is not WheelStatus.CALIBRATING


def _drive(det: WheelDetector, t0: float, seconds: float, rng: np.random.Generator,
           statuses: list[WheelStatus]) -> float:
    """Healthy driving at about 12 rad/s on Table I from ``t0``; returns the end time."""
    n = int(seconds / 0.01)
    for k in range(n):
        t = t0 + 0.01 * k
        current = 0.4 + 0.1 * np.sin(0.5 * t) + rng.normal(0.0, 0.005)
        speed = 12.0 + rng.normal(0.0, 0.05)
        voltage = 4.0 * current + 0.35 * speed + rng.normal(0.0, 0.01)
        statuses.append(det.update(t, current, speed, voltage).status)
    return t0 + 0.01 * n


def _park(det: WheelDetector, seconds: float) -> None:
    """Standing from t = 0: a steady one-bit current reading, 4 mV of voltage offset."""
    for k in range(int(seconds / 0.01)):
        det.update(0.01 * k, ADC_A, 0.0, 0.004)


def test_minutes_of_standing_before_the_first_motion_teach_no_noise() -> None:
    # 300 s parked with a steady one-bit current reading, then a healthy drive: the detector
    # calibrates through the whole standstill, and its noise level, averaged over 30,000 still
    # samples and capped by the differences' estimate, must not fall below the sensors' floor
    # (the floor now comes after that cap).
    det = WheelDetector()
    _park(det, 300.0)
    statuses: list[WheelStatus] = []
    _drive(det, 300.0, 30.0, np.random.default_rng(7), statuses)
    assert WheelStatus.FAULT not in statuses and WheelStatus.SUSPECT not in statuses
    assert statuses[-1] is WheelStatus.HEALTHY


def test_a_telemetry_gap_does_not_count_as_turning() -> None:
    # 10 s standing, 3 s without telemetry, then the wheel turns: the gap's 3 s are no
    # calibration on a turning wheel.
    det = WheelDetector()
    _park(det, 10.0)
    statuses: list[WheelStatus] = []
    _drive(det, 13.0, 1.0, np.random.default_rng(8), statuses)
    assert statuses[-1] is WheelStatus.CALIBRATING
    _drive(det, 14.0, 2.0, np.random.default_rng(9), statuses)
    assert statuses[-1] is WheelStatus.HEALTHY


def test_a_steady_one_bit_current_at_a_standstill_does_not_teach_r() -> None:
    # After 10 s of driving, 120 s parked: the current ADC reads one bit (11.7 mA) throughout,
    # the voltage its sensor's 0.109 V offset. A steady reading is as uncertain as its bit on
    # every sample (q^2 / 12, not q^2 / 12 n); taken for a measured current, it pulled R from
    # 4.0 to 9.3 ohm.
    est = MotorEstimator(TABLE_I)
    rng = np.random.default_rng(11)
    for k in range(1000):
        t = 0.01 * k
        current = ADC_A * round((0.4 + 0.1 * np.sin(0.5 * t) + rng.normal(0.0, 0.005)) / ADC_A)
        speed = 12.0 + rng.normal(0.0, 0.05)
        est.update(t, current, speed, 4.0 * current + 0.35 * speed + rng.normal(0.0, 0.01), 0.02)
    for k in range(12000):
        est.update(10.0 + 0.01 * k, ADC_A, 0.0, 0.109, 0.02)
    assert abs(est.estimate.resistance_ohm - 4.0) < 0.2



def _stop_and_go_then_climb(det: WheelDetector, seed: int) -> list[WheelStatus]:
    """Table I at 25 Hz, the speed a 512-count encoder's count difference over each 40 ms
    (the mean over the period: half a period behind the current and voltage, sampled at its
    end). 40 s of stop-and-go between 3 and 10 rad/s at low current (braking draws -0.4 A),
    then a climb at 7 rad/s and 1.5 A, more than it has seen."""
    rng = np.random.default_rng(seed)
    r_ohm, ke = TABLE_I.resistance_ohm, TABLE_I.emf_constant_v_s_rad
    step_s, sub = 0.04, 40
    angle, last_count, speed = 0.0, 0, 0.0
    statuses = []
    for k in range(int(46.0 / step_s)):
        t = k * step_s
        for _ in range(sub):  # the wheel between two samples, 1 ms at a time
            if t < 40.0:
                target = 10.0 if (t % 4.0) < 2.0 else 3.0
            else:
                target = 7.0
            speed += max(-15e-3, min(15e-3, target - speed))
            angle += speed * step_s / sub
        count = int(np.floor(angle / (2 * np.pi / 512)))
        measured = (count - last_count) * 2 * np.pi / 512 / step_s
        last_count = count
        if t < 40.0:
            current = 0.3 if abs(speed - target) > 0.1 and target > speed else (
                -0.4 if abs(speed - target) > 0.1 else 0.1)
        else:
            current = 1.5
        voltage = r_ohm * current + ke * speed + rng.normal(0.0, 0.01)
        statuses.append(det.update(t, current + rng.normal(0.0, 0.005), measured,
                                   voltage).status)
    return statuses


def test_a_lagging_encoder_speed_teaches_the_baseline_no_r() -> None:
    # Every braking reads V - R I - Ke w < 0 at I < 0 (the encoder's mean speed is higher
    # than the speed at the sample): taken for data, the baseline's R rose, and the climb's
    # residual at 1.5 A alarmed as a Model A short.
    for seed in (1, 2, 3):
        statuses = _stop_and_go_then_climb(WheelDetector(), seed)
        assert WheelStatus.FAULT not in statuses and WheelStatus.SUSPECT not in statuses
