"""Bad fleet command lines end with one ``error:`` line and a non-zero exit, no traceback."""

from __future__ import annotations

import pytest

from rover_hil.cli import main


@pytest.mark.parametrize("argv,words", [
    (["uplink", "--zenoh-connect", "tcp/10.0.0.1:7447"], "leaves this machine"),
    (["uplink", "--rover", "a/b"], "rover id"),
    (["uplink", "--batch-ms", "0"], "--batch-ms"),
    (["router", "--zenoh-listen", "tcp/0.0.0.0:7452"], "leaves this machine"),
    (["router", "--zenoh-mode", "client", "--zenoh-connect", "7452"], "router only"),
    (["monitor", "--from", "zenoh", "--log", "x.log"], "--log"),
    (["monitor", "--from", "zenoh", "--zenoh-mode", "client"], "needs a --zenoh-connect"),
    (["emulate", "--rovers", "0"], "--rovers"),
    (["emulate", "--rovers", "2", "--log", "x.log"], "--log"),
    (["emulate", "--uplink", "--zenoh-user", "u"], "--zenoh-password"),
])
def test_bad_fleet_options(argv: list[str], words: str,
                           capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and words in err[0], err


def test_a_bad_link_spec_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["uplink", "--link", "rate=fast"]) == 2
    assert "link rate" in capsys.readouterr().err
