"""The control request/reply schema: round trips, strict validation, messages for people."""

from __future__ import annotations

import json
import math
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocols.control import (
    ClearRequest,
    ControlError,
    ControlReply,
    FaultSummary,
    InjectRequest,
    ShortCircuitModel,
    StatusReport,
    StatusRequest,
    describe_request,
    reply_from_json,
    reply_to_dict,
    reply_to_json,
    request_from_dict,
    request_from_json,
    request_from_parameters,
    request_to_dict,
    request_to_json,
)

wheels = st.sampled_from([1, 2, 3, 4])
models = st.sampled_from(list(ShortCircuitModel))
ratios = st.floats(min_value=0.0, max_value=1.0, exclude_max=True, allow_nan=False)
nonneg = st.floats(min_value=0.0, max_value=1e6, allow_nan=False)
finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False)

requests = st.one_of(
    st.builds(InjectRequest, wheel=wheels, model=models, ratio=ratios, ramp_s=nonneg),
    st.builds(ClearRequest, wheel=st.none() | wheels),
    st.just(StatusRequest()),
)
faults = st.builds(
    FaultSummary,
    wheel=wheels,
    kind=st.sampled_from(["short_circuit", "friction", "sensor_bias"]),
    model=st.none() | models,
    ratio=st.none() | ratios,
    onset_s=finite,
    ramp_s=nonneg,
    severity=st.none() | st.floats(min_value=0.0, max_value=1.0),
    detail=st.text(max_size=20),
)
statuses = st.builds(
    StatusReport,
    rover=st.text(min_size=1, max_size=12),
    t_s=finite,
    frames_sent=st.dictionaries(wheels, st.integers(min_value=0, max_value=2**40)),
    faults=st.lists(faults, max_size=4).map(tuple),
)
replies = st.one_of(
    st.builds(ControlReply.success, message=st.text(max_size=30), status=st.none() | statuses),
    st.builds(ControlReply.failure, error=st.text(min_size=1, max_size=30)),
)


@settings(deadline=None)
@given(requests)
def test_request_json_round_trip(request: Any) -> None:
    assert request_from_json(request_to_json(request)) == request
    assert request_from_dict(request_to_dict(request)) == request


@settings(deadline=None)
@given(replies)
def test_reply_json_round_trip(reply: ControlReply) -> None:
    assert reply_from_json(reply_to_json(reply)) == reply
    assert json.loads(reply_to_json(reply)) == reply_to_dict(reply)


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner,
                                                                 max_size=4),
    max_leaves=12,
)


@settings(max_examples=300, deadline=None)
@given(st.dictionaries(
    st.sampled_from(["op", "wheel", "model", "ratio", "ramp_s", "extra"]),
    st.one_of(json_values, st.sampled_from(["inject", "clear", "status", "A", "B"]), wheels),
))
def test_any_request_object_parses_or_raises_control_error(d: dict[str, Any]) -> None:
    try:
        request = request_from_dict(d)
    except ControlError as exc:
        assert str(exc)
    else:
        assert request_from_json(request_to_json(request)) == request


@settings(deadline=None)
@given(st.binary(max_size=64) | st.text(max_size=64))
def test_garbage_bytes_raise_control_error_only(data: bytes | str) -> None:
    for parse in (request_from_json, reply_from_json):
        try:
            parse(data)
        except ControlError:
            pass


@settings(deadline=None)
@given(json_values)
def test_any_reply_json_parses_or_raises_control_error(value: Any) -> None:
    try:
        reply_from_json(json.dumps(value))
    except ControlError:
        pass


@pytest.mark.parametrize(
    "d,message",
    [
        ({"op": "inject", "wheel": 7, "model": "A", "ratio": 0.1}, "wheel must be 1-4, got 7"),
        ({"op": "inject", "wheel": 1, "model": "A", "ratio": 1.2},
         "ratio must be in [0, 1), got 1.2"),
        ({"op": "inject", "wheel": 1, "model": "C", "ratio": 0.1},
         "model must be A or B, got 'C'"),
        ({"op": "inject", "wheel": 1, "model": "A", "ratio": 0.1, "ramp_s": -1},
         "ramp_s must be a number of seconds in [0, 1e+06], got -1"),
        ({"op": "inject", "wheel": True, "model": "A", "ratio": 0.1},
         "wheel must be 1-4, got True"),
        ({"op": "inject", "wheel": 1, "model": "A", "ratio": float("nan")},
         "ratio must be in [0, 1), got nan"),
        ({"op": "inject", "wheel": 1, "model": "A", "ratio": 10**400},
         "ratio must be in [0, 1)"),
        ({"op": "inject", "wheel": 1}, "inject request needs model, ratio"),
        ({"op": "status", "wheel": 1}, "unknown field(s) in status request: wheel"),
        ({"op": "clear", "wheel": 0}, "wheel must be 1-4, got 0"),
        ({"op": "explode"}, "op must be one of inject, clear, status, got 'explode'"),
        ({}, "op must be one of inject, clear, status, got None"),
    ],
)
def test_invalid_requests_say_why(d: dict[str, Any], message: str) -> None:
    with pytest.raises(ControlError) as info:
        request_from_dict(d)
    assert str(info.value).startswith(message)


def test_clear_without_wheel_means_all() -> None:
    assert request_from_dict({"op": "clear"}) == ClearRequest(None)
    assert request_from_dict({"op": "clear", "wheel": None}) == ClearRequest(None)
    assert describe_request(ClearRequest()) == "clear all wheels"


def test_ramp_defaults_to_abrupt_and_numbers_become_floats() -> None:
    request = request_from_dict({"op": "inject", "wheel": 2, "model": "B", "ratio": 0})
    assert isinstance(request, InjectRequest)
    assert request.ramp_s == 0.0 and isinstance(request.ratio, float)
    assert request.model is ShortCircuitModel.B


def test_parameters_form_gives_the_same_requests_and_messages() -> None:
    params = {"op": "inject", "wheel": "2", "model": "B", "ratio": "0.3", "ramp_s": "5"}
    assert request_from_parameters(params) == InjectRequest(2, ShortCircuitModel.B, 0.3, 5.0)
    assert request_from_parameters({"op": "status"}) == StatusRequest()
    with pytest.raises(ControlError, match=r"wheel must be 1-4, got '7x'"):
        request_from_parameters({"op": "clear", "wheel": "7x"})


def test_reply_consistency_is_enforced() -> None:
    with pytest.raises(ControlError):
        ControlReply(ok=True, error="but also an error")
    with pytest.raises(ControlError):
        ControlReply(ok=False)
    with pytest.raises(ControlError):
        ControlReply(ok=1)  # type: ignore[arg-type]


def test_status_frames_keyed_by_wheel_text_in_json() -> None:
    report = StatusReport("rover1", 12.5, {2: 10, 1: 11})
    d = report.to_dict()
    assert d["frames_sent"] == {"1": 11, "2": 10}
    with pytest.raises(ControlError, match="frames sent must be an integer >= 0"):
        StatusReport("rover1", 0.0, {1: -1})
    with pytest.raises(ControlError, match="wheel must be 1-4"):
        StatusReport("rover1", 0.0, {5: 1})
    with pytest.raises(ControlError, match="t_s must be a finite number"):
        StatusReport("rover1", math.inf)


def test_fault_summary_from_the_emulators_fault_mapping() -> None:
    from emulator.faults import (
        FaultModel,
        FrictionFault,
        Schedule,
        ShortCircuitFault,
        fault_to_mapping,
    )

    short = ShortCircuitFault(2, FaultModel.B, 0.3, Schedule(onset_s=5.0, ramp_s=2.0))
    summary = FaultSummary.from_spec(fault_to_mapping(short), severity=short.schedule.severity(6))
    assert (summary.wheel, summary.kind, summary.model, summary.ratio) == (
        2, "short_circuit", ShortCircuitModel.B, 0.3)
    assert (summary.onset_s, summary.ramp_s, summary.severity) == (5.0, 2.0, 0.5)
    assert "50 % now" in summary.describe()
    friction = FaultSummary.from_spec(fault_to_mapping(FrictionFault(3, 0.002)))
    assert friction.kind == "friction" and friction.model is None
    assert friction.detail == "extra=0.002"
