"""`rover-hil report`: every figure written and readable, the summary names the alerts, the
trace holds every sample the pipeline used, bad input is one error line."""

from __future__ import annotations

from pathlib import Path

import can
import numpy as np
import pytest

from emulator.faults import FaultModel, Schedule, ShortCircuitFault
from emulator.mission import builtin_mission
from emulator.runtime import EmulatorCore, OutFrame
from emulator.sim import RoverSim
from protocols.alerts import AlertState
from protocols.domain import WHEELS
from protocols.telemetry import ROVER_POSE_ID
from rover_hil.cli import main
from rover_hil.report import FIGURES, collect

pytestmark = pytest.mark.slow  # four figures drawn once, a few seconds
T0 = 1.8e9
ONSET_S = 6.0


@pytest.fixture(scope="module")
def frames() -> list[OutFrame]:
    fault = ShortCircuitFault(2, FaultModel.B, 0.3, Schedule(onset_s=ONSET_S))
    sim = RoverSim(mission=builtin_mission("patrol"), faults=[fault],
                   rng=np.random.default_rng(11))
    return EmulatorCore(sim, "rover1", rng=np.random.default_rng(12)).advance_to(8.0)


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory, frames: list[OutFrame]) -> Path:
    path = tmp_path_factory.mktemp("report") / "run.log"
    writer = can.Logger(str(path))
    for f in frames:
        writer.on_message_received(can.Message(
            timestamp=T0 + f.t_s, arbitration_id=f.arbitration_id, data=f.data,
            is_extended_id=False))
    writer.stop()
    return path


@pytest.fixture(scope="module")
def report_dir(log: Path) -> Path:
    out = log.parent / "out"
    assert main(["report", str(log), "--out", str(out), "--onset", str(ONSET_S)]) == 0
    return out


def test_every_figure_is_a_readable_png(report_dir: Path) -> None:
    import matplotlib.image as mpimg

    for name in FIGURES:
        path = report_dir / name
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
        image = mpimg.imread(path)
        assert image.shape[0] > 300 and image.shape[1] > 500, name
        assert float(image[..., :3].std()) > 0.01, f"{name} is blank"


def test_summary_names_the_confirmed_short_and_the_figures(report_dir: Path) -> None:
    text = (report_dir / "summary.md").read_text()
    assert "wheel 2 short circuit CONFIRMED, model B" in text
    assert "known fault onset at 6.00 s" in text
    for name in FIGURES:
        assert f"]({name})" in text
    row = next(line for line in text.splitlines() if line.startswith("| 2 |"))
    assert "| B |" in row and "| fault |" in row


def test_trace_holds_every_sample_pose_and_alert(log: Path, frames: list[OutFrame]) -> None:
    trace, result = collect(log)
    snap = result.pipeline.fdi.snapshot()
    for w in WHEELS:
        # Every telemetry sample is plotted; the detector has seen all but the last of each
        # wheel (the stream check hands a sample on when the wheel's next frame arrives).
        assert len(trace.wheels[w].t_s) == sum(f.arbitration_id == 0x200 + w for f in frames)
        assert len(trace.wheels[w].d_t_s) == snap.wheel(w).frames == len(trace.wheels[w].t_s) - 1
    assert len(trace.pose) == sum(f.arbitration_id == ROVER_POSE_ID for f in frames)
    assert trace.alerts == result.alerts
    confirmed = [r for r in trace.alerts if r.state is AlertState.CONFIRMED]
    assert confirmed and confirmed[0].wheel == 2
    # the detector's onset estimate, relative to the first frame, is near the true onset
    assert abs(trace.rel(trace.onsets[2]) - ONSET_S) < 0.2


def test_missing_log_is_one_error_line(tmp_path: Path,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["report", str(tmp_path / "nope.log"), "--out", str(tmp_path / "o")]) != 0
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "Traceback" not in err


def test_log_without_telemetry_is_one_error_line(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    empty = tmp_path / "empty.log"
    empty.write_text("garbage line\n")
    assert main(["report", str(empty), "--out", str(tmp_path / "o")]) != 0
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "no wheel telemetry" in err
    assert not (tmp_path / "o").exists()
