"""What the monitor and replay print for people: time since the first frame, plain words."""

from __future__ import annotations

import pytest

from ground_station.cli_monitor import _View
from ground_station.fdi import RoverFdi
from ground_station.pipeline import MonitorPipeline, plain_counts
from protocols.alerts import AlertKind, AlertRecord, AlertState


def test_checker_counts_in_plain_words() -> None:
    text = plain_counts({"repeated": 3, "ok": 4964, "initial": 1, "lost": 0})
    assert text == "1 first, 4964 good, 3 repeated (dropped), 0 lost"
    assert "=" not in text


def test_alert_lines_count_from_the_first_frame(capsys: pytest.CaptureFixture[str]) -> None:
    view = _View(quiet=False, where="udp_multicast ff11::1")
    view.live = None  # plain lines, as without a terminal
    view.t0_s = 1797308400.0
    view.alert(AlertRecord("rover1", 2, AlertKind.SHORT_CIRCUIT, AlertState.CONFIRMED, "B", 0.3,
                           1797308401.146))
    err = capsys.readouterr().err
    assert "+1.146 s  wheel 2 short circuit CONFIRMED, model B, 30 %" in err
    assert "1797308401" not in err


def test_waiting_for_telemetry_is_said_once_before_the_first_frame(
        capsys: pytest.CaptureFixture[str]) -> None:
    view = _View(quiet=False, where="udp_multicast ff11::1")
    view.live = None
    pipeline = MonitorPipeline("rover1")
    for _ in range(3):
        view.update(pipeline.fdi.snapshot(), pipeline, None)
    err = capsys.readouterr().err
    assert err.count("waiting for telemetry on udp_multicast ff11::1") == 1


def test_lost_detail_says_how_long_not_when() -> None:
    fdi = RoverFdi("r")
    fdi.on_sample(1797308400.0, 1, 0.4, 10.0, 5.0)
    records = fdi.on_tick(1797308401.0)
    lost = [r for r in records if r.kind is AlertKind.TELEMETRY_LOST]
    assert lost and lost[0].detail == "no frame for 1.00 s"
