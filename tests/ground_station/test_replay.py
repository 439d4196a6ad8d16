"""`rover-hil replay`: same alerts as the live pipeline, and damaged logs handled."""

from __future__ import annotations

import json
from pathlib import Path

import can
import numpy as np
import pytest

from emulator.faults import FaultModel, Schedule, ShortCircuitFault
from emulator.mission import builtin_mission
from emulator.runtime import EmulatorCore, OutFrame
from emulator.sim import RoverSim
from ground_station.cli_replay import replay
from ground_station.pipeline import MonitorPipeline
from rover_hil.cli import main

T0 = 1.8e9


@pytest.fixture(scope="module")
def frames() -> list[OutFrame]:
    fault = ShortCircuitFault(2, FaultModel.B, 0.3, Schedule(onset_s=6.0))
    sim = RoverSim(mission=builtin_mission("patrol"), faults=[fault],
                   rng=np.random.default_rng(11))
    core = EmulatorCore(sim, "rover1", rng=np.random.default_rng(12))
    return core.advance_to(9.0)


def _write(path: Path, frames: list[OutFrame]) -> Path:
    writer = can.Logger(str(path))
    for f in frames:
        writer.on_message_received(can.Message(
            timestamp=T0 + f.t_s, arbitration_id=f.arbitration_id, data=f.data,
            is_extended_id=False))
    writer.stop()
    return path


def _live(frames: list[OutFrame]) -> list[dict]:
    p = MonitorPipeline("rover1")
    out = []
    for f in frames:
        out += p.on_frame(T0 + f.t_s, f.arbitration_id, f.data)
    return [r.to_dict() for r in out]


@pytest.mark.parametrize("suffix", [".log", ".csv", ".blf", ".asc", ".trc", ".mf4"])
def test_replay_finds_the_short_in_every_format(tmp_path: Path, frames: list[OutFrame],
                                                suffix: str) -> None:
    result = replay(_write(tmp_path / f"run{suffix}", frames))
    assert result.damage == []
    assert result.pipeline.counts.frames == len(frames)
    confirmed = [r for r in result.alerts if r.state.value == "confirmed"]
    assert confirmed and confirmed[0].wheel == 2 and confirmed[0].model == "B"


@pytest.mark.parametrize("suffix", [".log", ".csv"])
def test_replay_equals_the_live_pipeline_to_the_bit(tmp_path: Path, frames: list[OutFrame],
                                                    suffix: str) -> None:
    result = replay(_write(tmp_path / f"run{suffix}", frames))
    assert [r.to_dict() for r in result.alerts] == _live(frames)


def test_cli_writes_json_lines_and_summary(tmp_path: Path, frames: list[OutFrame],
                                           capsys: pytest.CaptureFixture[str]) -> None:
    log = _write(tmp_path / "run.log", frames)
    out = tmp_path / "alerts.jsonl"
    assert main(["replay", str(log), "--alerts", str(out)]) == 0
    records = [json.loads(line) for line in out.read_text().splitlines()]
    assert records == _live(frames)
    summary = capsys.readouterr().out
    assert f"{len(frames)} frames" in summary and "wheel 2 short circuit CONFIRMED" in summary


GARBAGE_LINE = bytes([0xDE, 0xAD, 0xBE, 0xEF, 0x00, 0xFF, 0x7F, 0x80]) + b" (123.4) can0 xyz#zz"


def test_garbage_in_a_log_is_reported_and_the_frames_around_it_kept(
        tmp_path: Path, frames: list[OutFrame], capsys: pytest.CaptureFixture[str]) -> None:
    log = _write(tmp_path / "run.log", frames)
    lines = log.read_bytes().splitlines(keepends=True)
    # Fixed bytes (random ones contain b"\n" about 11 % of the time): high bytes, a NUL, no
    # line break, not a frame.
    lines[100] = GARBAGE_LINE + b"\n"
    log.write_bytes(b"".join(lines))
    result = replay(log)
    assert result.pipeline.counts.frames == len(frames) - 1
    assert [d.position for d in result.damage] == ["line 101"]
    assert main(["replay", str(log)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "line 101" in err and err.count("\n") == 1


def _cut_inside_a_frame(data: bytes, suffix: str) -> bytes:
    """The bytes up to the middle of the data of a frame about 60 % into the file."""
    if suffix == ".blf":
        return data[: int(len(data) * 0.6) + 7]
    line_start = data.index(b"\n", int(len(data) * 0.6)) + 1
    marker = b"#" if suffix == ".log" else b" d 8 "
    return data[: data.index(marker, line_start) + len(marker) + 5]  # 2.5 bytes of data


@pytest.mark.parametrize("suffix,expect", [(".blf", "truncated"), (".asc", "cut short"),
                                           (".log", "cut short")])
def test_truncated_log_keeps_what_came_before(tmp_path: Path, frames: list[OutFrame],
                                              suffix: str, expect: str) -> None:
    log = _write(tmp_path / f"run{suffix}", frames)
    log.write_bytes(_cut_inside_a_frame(log.read_bytes(), suffix))
    result = replay(log)
    assert result.damage and expect in result.damage[-1].error
    assert 0.4 * len(frames) < result.pipeline.counts.frames < len(frames)
    assert result.pipeline.counts.frames == len(list(can.LogReader(str(log))))
    assert main(["replay", str(log)]) == 1


@pytest.mark.parametrize("name,content", [("missing.log", None), ("run.xyz", b"x"),
                                          ("bad.blf", b"not a blf file at all")])
def test_unreadable_inputs_are_one_line_errors(tmp_path: Path, name: str, content: bytes | None,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / name
    if content is not None:
        path.write_bytes(content)
    assert main(["replay", str(path)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "Traceback" not in err
