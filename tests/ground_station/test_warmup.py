"""The warm-up drive reaches the batch path's kernels and leaves no trace."""

from __future__ import annotations

from ground_station.pipeline import MonitorPipeline
from ground_station.warmup import WARM_UP_S, synthetic_drive, warm_up
from protocols.motor import TABLE_I


def test_the_synthetic_drive_is_a_healthy_motor_that_ends_estimator_blocks() -> None:
    batch = synthetic_drive()
    pipeline = MonitorPipeline("warm-up")
    assert pipeline.on_batch(batch) == []
    snap = pipeline.fdi.snapshot()
    for w in snap.wheels:
        # every wheel's samples reached the detector and the estimator, which found Table I
        assert w.frames >= WARM_UP_S * 100 - 2
        assert w.status.value == "healthy"
        assert w.resistance_ohm is not None
        assert abs(w.resistance_ohm - TABLE_I.resistance_ohm) < 0.05 * TABLE_I.resistance_ohm
        assert w.temperature_c == 25.0
    assert dict(pipeline.counts.verdicts[1])["ok"] > 0


def test_warm_up_takes_every_frame() -> None:
    assert warm_up() == len(synthetic_drive())
