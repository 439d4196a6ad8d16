"""``tools/rescore.py``: cached campaign runs re-scored on the detector on disk give exactly the
campaign's own scores of the same runs."""

from __future__ import annotations

import importlib.util
import pickle
from pathlib import Path
from types import ModuleType

import pytest

from rover_hil.campaign import CampaignConfig
from rover_hil.scoring import score_run

TOOL = Path(__file__).resolve().parents[2] / "tools" / "rescore.py"


def _tool() -> ModuleType:
    spec = importlib.util.spec_from_file_location("rescore", TOOL)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_a_cached_run_rescores_to_the_campaigns_own_score() -> None:
    tool = _tool()
    chunks = tool.select(CampaignConfig.quick(), ["A 30% abrupt"])
    assert chunks
    cached = tool.record_chunk(chunks[0])
    assert cached and all(frames for _, _, (frames, _, _) in cached)
    for spec, _result, _ in cached:
        assert spec.cell == "A 30% abrupt"
    for item in cached:
        cell, run_id, score = tool.rescore(item)
        assert (cell, run_id) == (item[0].cell, item[0].run_id)
        assert score == score_run(item[1])
        assert score.detector[0].detected


def test_score_reports_an_unreadable_cache(tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.pkl"
    bad.write_bytes(b"not a pickle")
    assert _tool().main(["score", str(bad)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: cannot read")


def test_cache_round_trips_through_pickle(tmp_path: Path) -> None:
    tool = _tool()
    cached = tool.record_chunk(tool.select(CampaignConfig.quick(), ["B 10% abrupt"])[0])
    path = tmp_path / "c.pkl"
    path.write_bytes(pickle.dumps(cached))
    again = pickle.loads(path.read_bytes())
    assert [tool.rescore(i)[2] for i in again] == [tool.rescore(i)[2] for i in cached]
