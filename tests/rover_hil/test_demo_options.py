"""``rover-hil demo`` refuses options that cannot work before starting anything, and measures
alert latencies from the acknowledgement on one clock (never negative)."""

from __future__ import annotations

import pytest

from rover_hil import demo
from rover_hil.cli import main


@pytest.mark.parametrize("argv,message", [
    (["--timeout", "0"], "--timeout must be a number of seconds > 0, got 0"),
    (["--timeout", "-3"], "--timeout must be a number of seconds > 0, got -3"),
    (["--timeout", "nan"], "--timeout must be a number of seconds > 0"),
    (["--inject-at", "-1"], "--inject-at must be a number of seconds >= 0"),
    (["--ratio", "1.5"], "--ratio must be in [0, 1), got 1.5"),
])
def test_demo_refuses_impossible_options_before_starting(
        argv: list[str], message: str, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    def no_process(*_a: object, **_k: object) -> None:
        raise AssertionError("the demo must not start a process with these options")

    monkeypatch.setattr(demo.subprocess, "Popen", no_process)
    assert main(["demo", *argv]) == 1
    err = capsys.readouterr().err
    assert err.startswith(f"error: {message}") and err.count("\n") == 1


def test_alerts_before_the_ack_are_not_taken_for_the_detection() -> None:
    events = [(9.990, "early"), (10.000, "at the ack"), (10.250, "later")]
    assert demo.first_after(events, 10.0, lambda e: True) == (10.0, "at the ack")
    assert demo.first_after(events, 10.1, lambda e: True) == (10.25, "later")
    assert demo.first_after(events, 10.0, lambda e: e == "early") is None
    found = demo.first_after(events, 9.995, lambda e: True)
    assert found is not None and found[0] - 9.995 >= 0
