"""Foxglove output: the pure adapter, `replay --mcap` read back with `mcap`, the shipped layout."""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import can
import numpy as np
import pytest

from emulator.faults import FaultModel, Schedule, ShortCircuitFault
from emulator.mission import builtin_mission
from emulator.runtime import EmulatorCore, OutFrame
from emulator.sim import RoverSim
from ground_station.cli_replay import replay
from ground_station.detector import WheelStatus
from ground_station.foxglove_out import (
    FoxgloveAdapter,
    alert_payload,
    channel_specs,
    diagnosis_payload,
    layout,
    layout_paths,
)
from ground_station.pipeline import MonitorPipeline, PipelineEvent
from protocols.alerts import AlertKind, AlertRecord, AlertState
from protocols.domain import WHEELS, ShortModel
from protocols.telemetry import ROVER_POSE_ID
from rover_hil.cli import main

pytest.importorskip("foxglove")
mcap_reader = pytest.importorskip("mcap.reader")

T0 = 1.8e9
LAYOUT = Path(__file__).resolve().parents[2] / "docs" / "foxglove" / "rover-hil-layout.json"


@pytest.fixture(scope="module")
def frames() -> list[OutFrame]:
    fault = ShortCircuitFault(2, FaultModel.B, 0.3, Schedule(onset_s=6.0))
    sim = RoverSim(mission=builtin_mission("patrol"), faults=[fault],
                   rng=np.random.default_rng(11))
    return EmulatorCore(sim, "rover1", rng=np.random.default_rng(12)).advance_to(8.0)


def _write(path: Path, frames: list[OutFrame]) -> Path:
    writer = can.Logger(str(path))
    for f in frames:
        writer.on_message_received(can.Message(
            timestamp=T0 + f.t_s, arbitration_id=f.arbitration_id, data=f.data,
            is_extended_id=False))
    writer.stop()
    return path


@dataclass(frozen=True)
class _NewVerdict:
    """A verdict as the detector with uncertainty fields gives it."""

    t_s: float = 1.0
    status: WheelStatus = WheelStatus.FAULT
    residual_v: float = -0.2
    residual_sigma_v: float = 0.01
    statistic: float = 1.5
    model: ShortModel | None = ShortModel.B
    ratio: float | None = 0.3
    model_log_odds: float = -4.0
    noise_v: float = 0.01
    resistance_ohm: float = 4.0
    emf_constant_v_s_rad: float = 0.35
    ratio_sigma: float = 0.1
    resistance_sigma_ohm: float = 0.05
    emf_sigma_v_s_rad: float = float("nan")


def test_diagnosis_bands_from_the_sigmas_the_detector_gives() -> None:
    d = diagnosis_payload(1.0, 2, _NewVerdict())
    assert d["residual_low_v"] == pytest.approx(-0.23) and d["residual_high_v"] == \
        pytest.approx(-0.17)
    assert d["ratio_low"] == pytest.approx(0.3 - 0.196) and d["ratio_high"] == \
        pytest.approx(0.496)
    assert d["resistance_low_ohm"] == pytest.approx(4.0 - 0.098)
    # a NaN sigma is no band, and JSON never sees NaN
    assert d["emf_low_v_s_rad"] is None and d["emf_high_v_s_rad"] is None
    assert d["model"] == "B" and d["status"] == "fault"
    json.dumps(d, allow_nan=False)


def test_delta_band_is_clipped_to_zero_one() -> None:
    d = diagnosis_payload(1.0, 2, _NewVerdict(ratio=0.05, ratio_sigma=0.2))
    assert d["ratio_low"] == 0.0 and d["ratio_high"] == pytest.approx(0.442)


def test_the_diagnosis_carries_the_estimates_with_their_bands(
        frames: list[OutFrame]) -> None:
    events: list[PipelineEvent] = []
    p = MonitorPipeline("rover1", observers=[events.append])
    for f in frames[:600]:  # 1.5 s of driving: the estimate has learnt from block means
        p.on_frame(T0 + f.t_s, f.arbitration_id, f.data)
    verdict = [e.verdict for e in events if e.verdict is not None][-1]
    d = diagnosis_payload(1.0, 1, verdict)
    assert d["resistance_low_ohm"] < d["resistance_ohm"] < d["resistance_high_ohm"]
    assert d["emf_low_v_s_rad"] < d["emf_constant_v_s_rad"] < d["emf_high_v_s_rad"]
    assert d["ratio"] is None and d["ratio_low"] is None  # healthy so far: no delta


def test_alert_levels_and_log_fields() -> None:
    levels = {}
    for state in AlertState:
        rec = AlertRecord("rover1", 3, AlertKind.SHORT_CIRCUIT, state, "A", 0.2, 12.5,
                          "statistic 1.2", seq=7)
        levels[state] = alert_payload(rec)
    # WARNING, ERROR (confirmed and updated), INFO
    assert [levels[s]["level"] for s in AlertState] == [3, 4, 4, 2]
    log = levels[AlertState.CONFIRMED]
    assert log["timestamp"] == {"sec": 12, "nsec": 500_000_000}
    assert log["name"] == "rover1/wheel3" and log["line"] == 7
    assert log["message"].startswith("wheel 3 short circuit CONFIRMED")


def test_adapter_payloads_carry_every_field_of_their_schema(frames: list[OutFrame]) -> None:
    adapter = FoxgloveAdapter("rover1")
    specs = {s.topic: s for s in channel_specs("rover1")}
    seen: set[str] = set()

    def observe(event: PipelineEvent) -> None:
        for m in adapter.messages(event):
            assert set(m.payload) == set(specs[m.topic].schema["properties"]), m.topic
            seen.add(m.topic)

    p = MonitorPipeline("rover1", observers=[observe])
    for f in frames:
        p.on_frame(T0 + f.t_s, f.arbitration_id, f.data)
    assert seen == set(specs)


def test_replay_mcap_holds_every_frame_and_alert(tmp_path: Path,
                                                 frames: list[OutFrame]) -> None:
    log = _write(tmp_path / "run.log", frames)
    out = tmp_path / "run.mcap"
    assert main(["replay", str(log), "--mcap", str(out), "--no-progress"]) == 0
    expected = replay(log)  # the same pipeline without Foxglove
    assert any(r.state is AlertState.CONFIRMED for r in expected.alerts)

    with out.open("rb") as fh:
        reader = mcap_reader.make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None
        channels = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        counts: Counter[str] = Counter()
        alert_texts = []
        for _schema, channel, message in reader.iter_messages(log_time_order=False):
            counts[channel.topic] += 1
            if channel.topic.endswith("/alerts"):
                alert_texts.append(json.loads(message.data)["message"])
    assert channels == {s.topic: s.schema_name for s in channel_specs("rover1")}
    snap = expected.pipeline.fdi.snapshot()
    for w in WHEELS:
        # Every MotorTelemetry frame of the wheel (its MotorThermal frames count as the wheel's
        # too in the checker's verdicts, but are no telemetry samples).
        accepted = sum(f.arbitration_id == 0x200 + w for f in frames)
        assert counts[f"/rover/rover1/wheel/{w}/telemetry"] == accepted
        # The stream check hands each sample on when the next frame of its wheel arrives (a
        # second frame with the same counter and other content must not have been used), so
        # the last sample of the log has not reached the detector.
        assert counts[f"/rover/rover1/wheel/{w}/diagnosis"] == snap.wheel(w).frames \
            == accepted - 1
    assert counts["/rover/rover1/pose"] == sum(f.arbitration_id == ROVER_POSE_ID for f in frames)
    assert len(alert_texts) == len(expected.alerts)
    assert [t.split(":")[0] for t in alert_texts] == [r.headline() for r in expected.alerts]


def test_replay_mcap_to_an_unwritable_place_is_one_error_line(
        tmp_path: Path, frames: list[OutFrame], capsys: pytest.CaptureFixture[str]) -> None:
    log = _write(tmp_path / "run.log", frames[:50])
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["replay", str(log), "--mcap", str(blocker / "run.mcap")]) != 0
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "Traceback" not in err


def test_shipped_layout_is_the_generated_one_and_names_only_real_channels() -> None:
    shipped = json.loads(LAYOUT.read_text())
    assert shipped == layout("rover1")
    specs = {s.topic: s for s in channel_specs("rover1")}
    paths = layout_paths(shipped)
    assert len(paths) > 4 * 5
    for path in paths:
        topic, _, field = path.partition(".")
        assert topic in specs, path
        if field:
            assert field in specs[topic].schema["properties"], path
    panels = shipped["configById"]
    assert any(k.startswith("RosOut!") for k in panels)  # the alert log
    assert panels["Plot!path"]["xAxisVal"] == "custom"  # y against x: the path
    for w in WHEELS:
        assert any(p.startswith(f"/rover/rover1/wheel/{w}/telemetry.") for p in paths)

    def leaves(node: object) -> list[str]:
        if isinstance(node, str):
            return [node]
        assert isinstance(node, dict)
        return leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(shipped["layout"])) == sorted(panels)  # every panel placed once
