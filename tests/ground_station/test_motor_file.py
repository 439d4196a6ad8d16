"""``--motor FILE``: another rover's motor is a file, and a bad file is one error line."""

from __future__ import annotations

from pathlib import Path

import pytest

from ground_station.errors import ConfigError
from ground_station.motor_file import fdi_config
from protocols.motor import TABLE_I, MotorFileError, parse_motor_toml
from rover_hil.cli import main


def test_motor_file_overrides_table_i_and_keeps_the_rest(tmp_path: Path) -> None:
    path = tmp_path / "motor.toml"
    path.write_text("[motor]\nresistance_ohm = 2.5\ntolerance_rel = 0.03\n", encoding="utf-8")
    motor = fdi_config(path).detector.motor
    assert motor.resistance_ohm == 2.5 and motor.tolerance_rel == 0.03
    assert motor.emf_constant_v_s_rad == TABLE_I.emf_constant_v_s_rad
    low, high = motor.resistance_band_ohm(motor.reference_temperature_c)
    assert low == pytest.approx(2.5 * 0.97) and high == pytest.approx(2.5 * 1.03)


@pytest.mark.parametrize("text, words", [
    ("[motor]\nresistnce_ohm = 3\n", "unknown key"),
    ("[motor]\nresistance_ohm = -3\n", "must be > 0"),
    ("[motor]\nresistance_ohm = true\n", "must be a number"),
    ("[motor\n", "not valid TOML"),
    ("[rover]\nx = 1\n", "needs a [motor] table"),
])
def test_bad_motor_files_are_refused_with_the_reason(text: str, words: str) -> None:
    with pytest.raises(MotorFileError, match=words.replace("[", r"\[")):
        parse_motor_toml(text)


def test_replay_with_a_bad_motor_file_is_one_error_line(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = tmp_path / "run.log"
    log.write_text("(1.000000) vcan0 201#0000000000000000\n", encoding="ascii")
    motor = tmp_path / "motor.toml"
    motor.write_text("[motor]\nresistance_ohm = 0\n", encoding="utf-8")
    assert main(["replay", str(log), "--motor", str(motor)]) != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: --motor") and "resistance_ohm" in err[0]
    with pytest.raises(ConfigError, match="no such file"):
        fdi_config(tmp_path / "missing.toml")
