"""Another rover's motor reaches every part of the ground station that judges against a motor.

A 24 V rover (``tests/data/motors/large_24v.toml``: R 0.8 ohm, Ke 0.9 V s/rad) drives at 13-18 V,
beyond Table I's plausible 13.7 V: the stream judge must take its bounds from the motor file
too, or every genuine frame is withheld as corrupt. The fleet monitor's pipelines and the
MAVLink over-current flag take the same file.
"""

from __future__ import annotations

from pathlib import Path

from ground_station.fleet_core import FleetCore
from ground_station.mavlink_reporter import reporter_config
from ground_station.motor_file import fdi_config
from ground_station.pipeline import MonitorPipeline
from protocols.alerts import AlertKind
from protocols.telemetry import encode_motor_telemetry, motor_telemetry_id

LARGE = Path(__file__).resolve().parents[1] / "data" / "motors" / "large_24v.toml"


def _drive(pipeline: MonitorPipeline, seconds: float = 3.0) -> set[AlertKind]:
    """A 24 V wheel at cruise on all four wheels: 1.2 A, 17 rad/s, 0.8*1.2 + 0.9*17 = 16.3 V."""
    kinds: set[AlertKind] = set()
    for k in range(int(seconds * 100)):
        t = 1_000.0 + k * 0.01
        for wheel in (1, 2, 3, 4):
            data = encode_motor_telemetry(wheel, 1.2, 17.0, 16.26, k % 16)
            kinds |= {a.kind for a in pipeline.on_frame(t, motor_telemetry_id(wheel), data)}
    return kinds


def test_the_stream_judge_takes_its_bounds_from_the_motor_file() -> None:
    config = fdi_config(LARGE)
    pipeline = MonitorPipeline("rover1", config)
    assert pipeline.streams.config.plausibility.motor == config.detector.motor
    assert pipeline.streams.config.plausibility.voltage_max_v > 24.0
    assert AlertKind.TELEMETRY_CORRUPT not in _drive(pipeline)
    # The same frames against Table I are beyond any voltage its motor can see.
    assert AlertKind.TELEMETRY_CORRUPT in _drive(MonitorPipeline("rover1"))


def test_the_fleet_monitor_judges_every_rover_against_the_motor_file() -> None:
    config = fdi_config(LARGE)
    core = FleetCore(config=config)
    rover = core._add("rover7")
    assert rover.pipeline.fdi.config.detector.motor.supply_voltage_v == 24.0
    assert rover.pipeline.streams.config.plausibility.motor == config.detector.motor


def test_the_over_current_flag_uses_the_motor_files_rated_current() -> None:
    assert reporter_config(fdi_config(LARGE).detector.motor).rated_current_a == 5.0
    assert reporter_config(fdi_config(None).detector.motor).rated_current_a == 1.6
