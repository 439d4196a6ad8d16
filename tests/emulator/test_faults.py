"""Faults as data: eqs 4-6 multipliers, schedules, parsing and refusals."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from emulator.errors import ParameterError
from emulator.faults import (
    FaultModel,
    FrictionFault,
    Schedule,
    SensorFault,
    SensorFaultKind,
    SensorSignal,
    ShortCircuitFault,
    fault_from_mapping,
    fault_to_mapping,
    motor_scales,
    parse_fault_spec,
    short_circuit_scales,
)


@given(st.floats(min_value=0.0, max_value=0.999))
def test_model_a_scales_r_and_l_only(ratio: float) -> None:
    s = short_circuit_scales(FaultModel.A, ratio)
    assert s.resistance == pytest.approx(1 - ratio)
    assert s.inductance == pytest.approx(1 - ratio)
    assert s.flux == 1.0


@given(st.floats(min_value=0.0, max_value=0.999))
def test_model_b_also_scales_flux_by_square(ratio: float) -> None:
    s = short_circuit_scales(FaultModel.B, ratio)
    assert s.resistance == pytest.approx(1 - ratio)
    assert s.flux == pytest.approx((1 - ratio) ** 2)


@pytest.mark.parametrize("ratio", [-0.1, 1.0, 1.2, float("nan"), float("inf")])
def test_ratio_outside_unit_interval_is_refused(ratio: float) -> None:
    with pytest.raises(ParameterError, match="ratio"):
        ShortCircuitFault(1, FaultModel.A, ratio)


@pytest.mark.parametrize("wheel", [0, 5, 7, -1])
def test_wheel_outside_1_to_4_is_refused(wheel: int) -> None:
    with pytest.raises(ParameterError, match="wheel"):
        ShortCircuitFault(wheel, FaultModel.B, 0.3)


def test_abrupt_schedule() -> None:
    f = ShortCircuitFault(2, FaultModel.B, 0.3, Schedule(onset_s=5.0))
    assert f.ratio_at(4.999) == 0.0
    assert f.ratio_at(5.0) == 0.3
    assert f.ratio_at(100.0) == 0.3


def test_ramped_schedule_grows_linearly() -> None:
    f = ShortCircuitFault(1, FaultModel.A, 0.4, Schedule(onset_s=2.0, ramp_s=4.0))
    assert f.ratio_at(2.0) == 0.0
    assert f.ratio_at(3.0) == pytest.approx(0.1)
    assert f.ratio_at(4.0) == pytest.approx(0.2)
    assert f.ratio_at(6.0) == pytest.approx(0.4)
    assert f.ratio_at(60.0) == pytest.approx(0.4)


def test_intermittent_schedule_and_end() -> None:
    s = Schedule(onset_s=1.0, period_s=2.0, duty=0.25, end_s=9.0)
    assert s.severity(1.0) == 1.0
    assert s.severity(1.4) == 1.0
    assert s.severity(1.6) == 0.0
    assert s.severity(3.2) == 1.0
    assert s.severity(3.9) == 0.0
    assert s.severity(9.1) == 0.0


def test_motor_scales_combine_only_that_wheel() -> None:
    faults = [
        ShortCircuitFault(1, FaultModel.B, 0.2),
        FrictionFault(1, 0.002, Schedule(onset_s=1.0)),
        ShortCircuitFault(3, FaultModel.A, 0.5),
        SensorFault(1, SensorSignal.CURRENT, SensorFaultKind.BIAS, 0.1),
    ]
    s1 = motor_scales(faults, 1, 2.0)
    assert s1.resistance == pytest.approx(0.8)
    assert s1.flux == pytest.approx(0.64)
    assert s1.extra_friction_nm_s_rad == pytest.approx(0.002)
    assert motor_scales(faults, 1, 0.5).extra_friction_nm_s_rad == 0.0
    s2 = motor_scales(faults, 2, 2.0)
    assert (s2.resistance, s2.inductance, s2.flux) == (1.0, 1.0, 1.0)


def test_parse_cli_spec() -> None:
    f = parse_fault_spec("wheel=2,model=B,ratio=0.3,at=5,ramp=0")
    assert f == ShortCircuitFault(2, FaultModel.B, 0.3, Schedule(onset_s=5.0))


@pytest.mark.parametrize("spec,match", [
    ("wheel=7,model=A,ratio=0.1", "wheel"),
    ("wheel=1,model=C,ratio=0.1", "model"),
    ("wheel=1,model=A,ratio=1.2", "ratio"),
    ("wheel=1,model=A", "ratio"),
    ("model=A,ratio=0.1", "wheel"),
    ("wheel=1,model=A,ratio=0.1,colour=red", "unknown"),
    ("wheel=1,model=A,ratio=abc", r"ratio must be a number in \[0, 1\), got 'abc'"),
    ("wheel", "key=value"),
    ("wheel=1,model=A,ratio=0.1,ramp=-1", "ramp"),
])
def test_bad_specs_are_refused_with_a_clear_message(spec: str, match: str) -> None:
    with pytest.raises(ParameterError, match=match):
        parse_fault_spec(spec)


@given(
    wheel=st.integers(1, 4),
    model=st.sampled_from(["A", "B"]),
    ratio=st.floats(0.0, 0.99),
    at=st.floats(0.0, 1e4),
    ramp=st.floats(0.0, 100.0),
)
def test_mapping_round_trip(wheel: int, model: str, ratio: float, at: float, ramp: float) -> None:
    f = fault_from_mapping({"wheel": wheel, "model": model, "ratio": ratio, "at": at, "ramp": ramp})
    assert fault_from_mapping(fault_to_mapping(f)) == f


# -- input bounds: the options' own names, integer wheels, finite bounded times -----------------


@pytest.mark.parametrize("entry,message", [
    ({"wheel": 2.9, "model": "B", "ratio": 0.3}, "wheel must be an integer 1-4, got 2.9"),
    ({"wheel": 2.0, "model": "B", "ratio": 0.3}, "wheel must be an integer 1-4, got 2.0"),
    ({"wheel": True, "model": "B", "ratio": 0.3}, "wheel must be an integer 1-4, got True"),
    ({"wheel": "2", "model": "B", "ratio": 0.3}, None),  # text, as from --fault
    ({"wheel": 2, "model": "B", "ratio": 0.3, "at": 1e308},
     r"at must be a number in \[0, 1e\+06\], got 1e\+308"),
    ({"wheel": 2, "model": "B", "ratio": 0.3, "at": float("inf")}, "at must be a number"),
    ({"wheel": 2, "model": "B", "ratio": 0.3, "ramp": -1}, r"ramp must be a number in \[0"),
    ({"wheel": 2, "model": "B", "ratio": 0.3, "period": 1e9}, "period must be"),
    ({"wheel": 2, "model": "B", "ratio": 0.3, "duty": 0}, r"duty must be a number in \(0, 1\]"),
    ({"wheel": 2, "model": "B", "ratio": 0.3, "at": 5, "until": 4}, r"until must be .*\[5"),
    ({"wheel": 2, "model": "B", "ratio": True}, "ratio must be a number"),
    ({"wheel": 2, "model": "B", "ratio": 10**400}, "ratio must be a number"),
    ({"wheel": 2, "kind": "bearing"},
     "kind must be one of short_circuit, friction, sensor_bias, sensor_stuck, sensor_dropout"),
    ({"wheel": 2, "kind": "sensor_bias", "signal": "torque"},
     "signal must be one of current, speed, voltage, got 'torque'"),
    ({"wheel": 2, "kind": "friction", "extra": 1e6}, r"extra must be a number in \[0, 10\]"),
    ({"wheel": 2, "model": "C", "ratio": 0.3}, "model must be one of A, B, got 'C'"),
])
def test_scenario_entries_are_checked_in_the_users_words(entry, message) -> None:
    if message is None:
        assert fault_from_mapping(entry).wheel == 2
        return
    with pytest.raises(ParameterError, match=message):
        fault_from_mapping(entry)
    # and the spec-text form of the same values says the same
    if all(not isinstance(v, bool) for v in entry.values()) and isinstance(entry["wheel"], int):
        text = ",".join(f"{k}={v}" for k, v in entry.items())
        with pytest.raises(ParameterError, match=message.split(", got")[0]):
            parse_fault_spec(text)


def test_scenario_fault_count_is_capped() -> None:
    from emulator.faults import MAX_SCENARIO_FAULTS, faults_from_scenario

    one = {"wheel": 1, "model": "A", "ratio": 0.1}
    assert len(faults_from_scenario({"faults": [one] * MAX_SCENARIO_FAULTS})) == \
        MAX_SCENARIO_FAULTS
    with pytest.raises(ParameterError, match=f"at most {MAX_SCENARIO_FAULTS}"):
        faults_from_scenario({"faults": [one] * (MAX_SCENARIO_FAULTS + 1)})
    with pytest.raises(ParameterError, match="fault 1: wheel must be an integer 1-4"):
        faults_from_scenario([one, {"wheel": 9, "model": "A", "ratio": 0.1}])
