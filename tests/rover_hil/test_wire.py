"""The link and the frames the campaign feeds the monitor: codec, counters, frame effects."""

from __future__ import annotations

import numpy as np
import pytest

from ground_station.pipeline import MonitorPipeline
from protocols.checker import FrameChecker, Verdict
from protocols.telemetry import EMULATOR_STATUS_ID, ROVER_POSE_ID, decode_motor_telemetry
from rover_hil.results import Silence
from rover_hil.wire import (
    LinkNuisance,
    encode_frames,
    feed_pipeline,
    held,
    link_frames,
    quantise,
)


def _stream(link: LinkNuisance, n: int = 400, seed: int = 3):  # type: ignore[no-untyped-def]
    t = np.arange(n) * 0.01
    cur = np.tile(0.3 + 0.001 * (np.arange(n) % 50)[:, None], (1, 4))
    spd = np.tile(np.linspace(0.0, 12.0, n)[:, None], (1, 4))
    vol = np.full((n, 4), 5.0)
    return t, link_frames(t, cur, spd, vol, link, np.random.default_rng(seed), 0.01)


def test_quantise_to_the_frame_steps_and_range() -> None:
    got = quantise([0.12344, -0.0006, 1e9], 0.001)
    assert got[0] == pytest.approx(0.123)
    assert got[1] == pytest.approx(-0.001)
    assert got[2] == pytest.approx(32.767)


def test_link_frames_drop_silence_duplicate_and_order() -> None:
    n = 2000
    t = np.arange(n) * 0.01
    vals = np.tile(np.arange(n, dtype=float)[:, None], (1, 4))
    link = LinkNuisance(drop_fraction=0.03, duplicate_fraction=0.02, jitter_s=0.003,
                        late_fraction=0.02, silences=(Silence(2, 5.0, 1.0),))
    fr = link_frames(t, vals, vals, vals, link, np.random.default_rng(3), 0.01)
    assert np.all(np.diff(fr.arrival_s) >= 0)
    silent = (fr.wheel == 2) & (fr.index >= 500) & (fr.index < 600)
    assert not silent.any()
    lost = 1.0 - fr.sent.mean()
    assert 0.03 < lost < 0.05  # 3 % random plus 100 of 8000 samples silenced
    assert fr.duplicated > 0 and fr.late > 0
    assert fr.arrival_s.size == fr.sent.sum() + fr.duplicated
    # Late frames arrive behind a newer frame of the same wheel.
    assert np.any(np.diff(fr.index[fr.wheel == 1]) < 0)
    same = link_frames(t, vals, vals, vals, link, np.random.default_rng(3), 0.01)
    assert np.array_equal(same.arrival_s, fr.arrival_s)


def test_frames_carry_the_values_the_senders_counter_and_a_valid_crc() -> None:
    t, fr = _stream(LinkNuisance(drop_fraction=0.05))
    frames = encode_frames(fr, [0.0, 0.1], [(0.0, 0.0, 0.0), (0.05, 0.0, 0.01)], 100.0)
    motor = [f for f in frames if f.arbitration_id not in (EMULATOR_STATUS_ID, ROVER_POSE_ID)]
    assert len(motor) == fr.arrival_s.size
    assert sum(f.arbitration_id == ROVER_POSE_ID for f in frames) == 2
    assert all(a.t_s <= b.t_s for a, b in zip(frames, frames[1:]))
    for f, k, w, i in zip(motor, fr.index, fr.wheel, fr.current_a):
        s = decode_motor_telemetry(f.arbitration_id, f.data)  # checks CRC and layout
        assert s.wheel == w and s.counter == k % 16
        assert s.current_a == pytest.approx(i, abs=5e-4)
    # A lost frame still used up its counter: the checker reports the gap.
    checker = FrameChecker()
    verdicts = {checker.check(f.arbitration_id, f.data).verdict for f in frames}
    assert Verdict.OK_SOME_LOST in verdicts and Verdict.REPEATED not in verdicts


def test_duplicates_and_late_frames_are_rejected_by_the_pipelines_checker() -> None:
    _, fr = _stream(LinkNuisance(duplicate_fraction=0.05, late_fraction=0.05))
    frames = encode_frames(fr, [], [], 100.0)
    pipeline = MonitorPipeline("r")
    feed_pipeline(pipeline, frames, 0.0, 10.0)
    counts: dict[str, int] = {}
    for c in pipeline.counts.verdicts.values():
        for k, v in c.items():
            counts[k] = counts.get(k, 0) + v
    assert counts["repeated"] >= fr.duplicated // 2
    assert counts["wrong_sequence"] > 0
    assert pipeline.counts.frames == len(frames)


def test_feeding_starts_and_ends_where_asked() -> None:
    _, fr = _stream(LinkNuisance())
    frames = encode_frames(fr, [], [], 100.0)
    pipeline = MonitorPipeline("r")
    feed_pipeline(pipeline, frames, 1.0, 2.0)
    assert pipeline.counts.frames == sum(1.0 <= f.t_s <= 2.0 for f in frames)
    assert sum(pipeline.counts.verdicts[w]["initial"] for w in (1, 2, 3, 4)) == 4


def test_held_repeats_the_last_delivered_sample() -> None:
    v = np.arange(5, dtype=float)[:, None] * np.ones((1, 4))
    sent = np.ones((5, 4), dtype=bool)
    sent[2:4, 1] = False
    h = held(v, sent)
    assert h[:, 1].tolist() == [0.0, 1.0, 1.0, 1.0, 4.0]
    assert h[:, 0].tolist() == [0.0, 1.0, 2.0, 3.0, 4.0]
