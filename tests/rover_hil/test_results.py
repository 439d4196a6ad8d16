"""The typed results' JSON boundary: exact inverses, NaN as null, strict types."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from protocols.alerts import AlertKind, AlertRecord, AlertState
from rover_hil.results import (
    Checkpoint,
    DetectionScore,
    Family,
    FaultTruth,
    MonitorStart,
    from_jsonable,
    to_jsonable,
)
from rover_hil.summary import ScenarioSummary


def _through_json(value: object) -> object:
    return json.loads(json.dumps(to_jsonable(value)))


def test_a_score_with_checkpoints_and_optionals_round_trips() -> None:
    s = DetectionScore(True, 0.8, 0.02, True, "B", True, True, 0.21, 0.01, 0.09, "B", 0.2,
                       0.0, False, (Checkpoint(15.0, 0.1, None), Checkpoint(20.0, 0.15, 0.16)),
                       True)
    assert from_jsonable(DetectionScore, _through_json(s)) == s
    t = FaultTruth(2, "A", 0.3, 5.0, 30.0, 36.0, checkpoints_s=(15.0, 20.0))
    assert from_jsonable(FaultTruth, _through_json(t)) == t


def test_nan_is_null_in_json_and_nan_again() -> None:
    s = ScenarioSummary("growing", "growing A 1 %/s", 0, 0, math.nan, math.nan, 0, 0, math.nan,
                        math.nan, math.nan, math.nan, math.nan, math.nan, math.nan, math.nan,
                        math.nan, math.nan, 0, math.nan, 0)
    doc = _through_json(s)
    assert isinstance(doc, dict) and doc["pass_rate"] is None
    back = from_jsonable(ScenarioSummary, doc)
    assert math.isnan(back.pass_rate) and back.cell == s.cell


def test_enums_records_and_numpy_values() -> None:
    rec = AlertRecord("r", 1, AlertKind.SHORT_CIRCUIT, AlertState.CONFIRMED, "A", 0.1, 2.5,
                      "intermittent", 3)
    assert to_jsonable((Family.GROWING, MonitorStart.MID_TURN, rec)) == [
        "growing", "mid_turn", rec.to_dict()]
    assert to_jsonable({"x": np.float64(1.5), "y": np.arange(3)}) == {"x": 1.5, "y": [0, 1, 2]}


def test_wrong_types_are_refused() -> None:
    doc = _through_json(FaultTruth(2, "A", 0.3, 5.0, 0.0, 9.0))
    assert isinstance(doc, dict)
    with pytest.raises(TypeError):
        from_jsonable(FaultTruth, {**doc, "wheel": "2"})
    with pytest.raises(TypeError):
        from_jsonable(FaultTruth, [doc])
