"""`rover-hil evaluate --quick`, end to end, as CI runs it."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from rover_hil.cli import main


@pytest.mark.slow
def test_quick_campaign_writes_report_json_and_plots(tmp_path: Path) -> None:
    assert main(["evaluate", "--quick", "--out", str(tmp_path), "--workers", "2"]) == 0
    md = (tmp_path / "evaluation.md").read_text()
    assert "## Targets" in md and "false alarms" in md
    for cell in ("power-on A 20%", "growing B 2 %/s", "intermittent A 30%", "two wheels together",
                 "two wheels staggered", "late start B 20%", "staggered monitor starts",
                 "| tolerance |", "| heating |", "| stop_and_go |", "| rate_50hz |",
                 "| late_start |", "delay to the first alert, median"):
        assert cell in md
    data = json.loads((tmp_path / "evaluation.json").read_text())
    assert isinstance(data, dict) and data
    for name in ("delay_vs_ratio.png", "detection_vs_false_alarms.png"):
        assert (tmp_path / name).stat().st_size > 10_000
