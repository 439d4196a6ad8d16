"""A batch of frames gives what the same frames give one by one.

``MonitorPipeline.on_batch`` judges the wheels' steady frames in a compiled loop and hands
every other frame to ``on_frame`` (``ground_station/frontend.py``). Compared here on emulator
runs with shorts, with every attack of the stream tests merged in, and on genuine streams
mutated at random (frames dropped, repeated, swapped, shifted in time, bit-flipped, forged,
foreign identifiers and flags), cut into batches of random sizes: the alert records, the
pipeline's counts, the checker's and stream judge's state and the FDI's snapshot are equal.
"""

from __future__ import annotations

import math
import random
from typing import Any

import can
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from emulator.faults import FaultModel, Schedule, ShortCircuitFault
from emulator.mission import resolve_mission
from emulator.runtime import EmulatorCore
from emulator.sim import RoverSim
from ground_station.fastlog import FrameBatch
from ground_station.pipeline import MonitorPipeline, canonical_time_s, canonical_times
from protocols.alerts import to_json
from protocols.telemetry import decode_motor_telemetry_fast, encode_motor_telemetry

Frame = tuple[float, int, bytes, dict[str, bool]]
TRACK_FIELDS = ("last_counter", "last_t", "last_frame", "pending", "pending_t", "tokens",
                "tokens_t", "expected", "received", "first_t", "lost_by_counter", "missing")


def genuine(seed: int, seconds: float, faults: list[ShortCircuitFault] | None = None,
            rate_hz: float = 100.0) -> list[Frame]:
    sim = RoverSim(mission=resolve_mission("patrol"), faults=faults or [],
                   rng=np.random.default_rng(seed))
    core = EmulatorCore(sim, "rover1", rate_hz=rate_hz, rng=np.random.default_rng(seed + 1))
    return [(1.8e9 + f.t_s, f.arbitration_id, bytes(f.data), {}) for f in core.advance_to(seconds)]


def state(p: MonitorPipeline) -> dict[str, Any]:
    streams = p.streams
    tracks = {}
    for ident, track in streams._tracks.items():
        tracks[ident] = {name: getattr(track, name) for name in TRACK_FIELDS}
        if streams._rate_hz is None:
            # (With the motor rate known the period learnt is never used, and the batch path
            # does not learn it; see ground_station/frontend.py.)
            tracks[ident]["learnt_period_s"] = track.learnt_period_s
            tracks[ident]["steps"] = list(track.steps)
    checker = {i: (s.last, s.candidate, s.run, list(s.counts), s.lost)
               for i, s in p.checker._streams.items()}
    wheels = {w: (list(ws.anomalies), ws.last_anomaly_t, ws.alarmed, ws.reason, ws.detail,
                  dict(ws.counts)) for w, ws in streams._wheels.items()}
    counts = (p.counts.frames, {w: dict(c) for w, c in p.counts.verdicts.items()},
              p.counts.alerts)
    fdi = {}
    for w, ws in p.fdi._wheels.items():
        est = ws.estimator
        fdi[w] = {
            "rate": (ws.rate.t_s, ws.rate.good, ws.rate.bad),
            "lifecycles": [(life.clock_s, life.quiet, life.phase, life._tokens)
                           for life in (ws.lost, ws.short, ws.corrupt)],
            "estimator": (est._n, est._t0, est._si, est._sw, est._sv, est._di, est._dw,
                          est._q_i, est._q_w, est._prev_i, est._prev_w, est.estimate),
            "recent": list(ws.recent),
            "wheel": (ws.t_last, ws.values, ws.frames, ws.stale, ws.silent, ws.changed,
                      ws.model, ws.ratio, ws.ratio_sigma, ws.pattern, ws.duty,
                      ws.last_nominal, ws.nominal_run, ws.held, ws.temperature_c),
            "verdict": ws.detector.verdict,
        }
    rover = (p.fdi._t, p.fdi._rover_rate.t_s, p.fdi._rover_rate.good, p.fdi._rover_rate.bad,
             p.fdi._rover_corrupt.clock_s, p.fdi._rover_corrupt.quiet)
    return {"fdi": fdi, "rover": rover, "tracks": tracks, "checker": checker,
            "unknown": list(p.checker._unknown),
            "wheels": wheels, "counts": counts, "snapshot": p.fdi.snapshot(),
            "times": (p.first_frame_t_s, p.last_frame_t_s, p._next_tick_s),
            "period": (streams._motor_period_s, streams._time_scale, streams._rate_hz),
            "diagnosis": [p.fdi.diagnosis(w) for w in (1, 2, 3, 4)]}


def batch_of(frames: list[Frame]) -> FrameBatch:
    return FrameBatch.from_messages([can.Message(
        timestamp=t, arbitration_id=ident, data=data, is_extended_id=flags.get("ext", False),
        is_remote_frame=flags.get("remote", False), is_error_frame=flags.get("error", False),
        is_fd=flags.get("fd", False), check=False) for t, ident, data, flags in frames])


def one_by_one(frames: list[Frame]) -> tuple[list[str], dict[str, Any]]:
    p = MonitorPipeline("rover1")
    out = []
    for t, ident, data, flags in frames:
        out += p.on_frame(t, ident, data, is_extended_id=flags.get("ext", False),
                          is_remote_frame=flags.get("remote", False),
                          is_error_frame=flags.get("error", False), is_fd=flags.get("fd", False))
    return [to_json(r) for r in out], state(p)


def batched(frames: list[Frame], rng: random.Random) -> tuple[list[str], dict[str, Any]]:
    p = MonitorPipeline("rover1")
    out = []
    i = 0
    while i < len(frames):
        size = rng.choice([1, 7, 64, 500, 4096])
        how = rng.random()
        if how < 0.1:
            # frame by frame between batches: the objects are brought up to date first
            for t, ident, data, flags in frames[i:i + size]:
                out += p.on_frame(t, ident, data, is_extended_id=flags.get("ext", False),
                                  is_remote_frame=flags.get("remote", False),
                                  is_error_frame=flags.get("error", False),
                                  is_fd=flags.get("fd", False))
        else:
            out += p.on_batch(batch_of(frames[i:i + size]))
            if how < 0.3:
                # a reader between batches (a live view, a health publisher)
                p.fdi.snapshot()
                assert p.counts.frames == min(i + size, len(frames))
            elif how < 0.6:
                # the pipeline's own snapshot: the next batch goes on from the arrays
                assert p.snapshot() == p.fdi.snapshot() if how < 0.4 else p.snapshot()
        i += size
    return [to_json(r) for r in out], state(p)


def assert_same(frames: list[Frame], seed: int = 0) -> list[str]:
    alerts, expected = one_by_one(frames)
    got_alerts, got = batched(frames, random.Random(seed))
    assert got_alerts == alerts
    for key in expected:
        assert got[key] == expected[key], key
    return alerts


def mutate(frames: list[Frame], rng: random.Random, n: int) -> list[Frame]:
    out = list(frames)
    for _ in range(n):
        i = rng.randrange(len(out))
        t, ident, data, flags = out[i]
        kind = rng.randrange(9)
        if kind == 0:
            del out[i]
        elif kind == 1:
            out.insert(i, (t, ident, data, flags))  # a duplicate
        elif kind == 2 and i + 1 < len(out):
            out[i], out[i + 1] = out[i + 1], out[i]  # reordered
        elif kind == 3:
            out[i] = (t + rng.uniform(-0.05, 0.05), ident, data, flags)
        elif kind == 4 and data:
            b = bytearray(data)
            b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
            out[i] = (t, ident, bytes(b), flags)
        elif kind == 5 and ident in (0x201, 0x202, 0x203, 0x204) and len(data) == 8:
            counter = (data[6] + rng.choice([0, 1, 5])) & 0x0F
            forged = encode_motor_telemetry(ident - 0x200, rng.uniform(-40, 40), 12.0, 6.5,
                                            counter)
            out.insert(i + 1, (t + 0.001, ident, forged, {}))
        elif kind == 6:
            out.insert(i, (t, rng.choice([0x100, 0x7FF, 0x205, 0x230]), data, {}))
        elif kind == 7:
            out[i] = (t, ident, data, {rng.choice(["ext", "remote", "error", "fd"]): True})
        else:
            out[i] = (t, ident, data[:rng.randrange(8)], flags)
    return out


@pytest.fixture(scope="module")
def shorted() -> list[Frame]:
    faults = [ShortCircuitFault(2, FaultModel.B, 0.3, Schedule(onset_s=6.0)),
              ShortCircuitFault(4, FaultModel.A, 0.2, Schedule(onset_s=9.0))]
    return genuine(3, 14.0, faults)


def test_a_run_with_two_shorts_gives_the_same_in_batches(shorted: list[Frame]) -> None:
    alerts = assert_same(shorted)
    assert any('"short_circuit"' in a and '"confirmed"' in a for a in alerts)


@pytest.mark.parametrize("seed", range(4))
def test_mutated_streams_give_the_same_in_batches(shorted: list[Frame], seed: int) -> None:
    rng = random.Random(seed)
    assert_same(mutate(shorted, rng, 60), seed)


def test_attacks_and_a_silence_give_the_same_in_batches() -> None:
    real = genuine(5, 10.0)
    rng = random.Random(1)
    # a forger one count ahead at 30 A on wheel 3 for 2 s, and 1.5 s of silence on wheel 1
    attack = []
    for t, ident, data, _ in real:
        if ident == 0x203 and 1.8e9 + 3.0 <= t < 1.8e9 + 5.0:
            attack.append((t + 0.001, ident,
                           encode_motor_telemetry(3, 30.0, 12.0, 6.5, (data[6] + 1) & 0x0F), {}))
    frames = sorted(real + attack, key=lambda f: f[0])
    frames = [f for f in frames if not (f[1] == 0x201 and 1.8e9 + 6.0 <= f[0] < 1.8e9 + 7.5)]
    alerts = assert_same(frames, rng.randrange(100))
    assert any('"telemetry_conflict"' in a for a in alerts)
    assert any('"telemetry_lost"' in a for a in alerts)


def test_a_sender_without_status_frames_gives_the_same_in_batches() -> None:
    # another simulator's stream: no EmulatorStatus, 200 Hz, the period learnt from the frames
    frames = [f for f in genuine(7, 6.0, rate_hz=200.0) if f[1] != 0x210]
    assert_same(frames, 3)


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10 ** 6), mutations=st.integers(0, 40))
def test_any_mutation_of_a_stream_without_status_frames_gives_the_same_in_batches(
        seed: int, mutations: int) -> None:
    # the period learnt (StreamMonitor._learn_period) in the kernel, step by step, and in the
    # objects at the step that completes the window; mutations that break the learning
    rng = random.Random(seed)
    frames = [f for f in genuine(seed % 5, 2.0, rate_hz=rng.choice([50.0, 100.0, 200.0]))
              if f[1] != 0x210]
    assert_same(mutate(frames, rng, mutations), seed)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10 ** 6), mutations=st.integers(0, 40))
def test_any_mutation_of_a_stream_gives_the_same_in_batches(seed: int, mutations: int) -> None:
    rng = random.Random(seed)
    frames = genuine(seed % 5, 3.0)
    assert_same(mutate(frames, rng, mutations), seed)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                          st.sampled_from([0.0, -0.0, 1.8e9 + 0.0000005, 1.8e9])),
                max_size=60))
def test_a_batch_s_canonical_times_are_each_frame_s(values: list[float]) -> None:
    got = canonical_times(np.array(values, dtype=np.float64)).tolist()
    want = [canonical_time_s(v) for v in values]
    assert [repr(x) for x in got] == [repr(x) for x in want]


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 3),
                          st.sampled_from(["append", "pop", "get", "iter", "push"]),
                          st.floats(-1e6, 1e6) | st.integers(-12, 12).map(float)
                          | st.just(math.nan)),
                max_size=300),
       st.integers(1, 8))
def test_the_recent_samples_behave_as_a_deque(ops: list[tuple[int, str, float]],
                                              capacity: int) -> None:
    from collections import deque

    from ground_station.fdi import RecentSamples, RecentStore

    store = RecentStore(4, capacity)
    rows = [RecentSamples(store, r) for r in range(4)]
    refs: list[deque[tuple[float, float, float]]] = [deque() for _ in range(4)]
    for r, op, x in ops:
        row, ref = rows[r], refs[r]
        if op == "append":
            row.append((x, -x, 2.0 * x))
            ref.append((x, -x, 2.0 * x))
        elif op == "pop" and ref:
            assert repr(row.popleft()) == repr(ref.popleft())
        elif op == "get" and ref:
            assert (repr(row[0]), repr(row[-1])) == (repr(ref[0]), repr(ref[-1]))
        elif op == "push":
            # (RoverFdi's append and trim: the oldest dropped while more than `keep` are
            # older than the horizon)
            keep = int(abs(x)) % 5 if x == x else 2
            horizon = x - (int(abs(x)) % 4 if x == x else 0)
            row.push(x, -x, 2.0 * x, horizon, keep)
            ref.append((x, -x, 2.0 * x))
            while len(ref) > keep and ref[0][0] < horizon:
                ref.popleft()
        if op == "iter" and r == 0:
            store.reserve(int(abs(x)) % 20 if x == x else 3)  # growing keeps every row's order
        assert len(row) == len(ref)
        assert [repr(s) for s in row] == [repr(s) for s in ref]  # (NaN too)



@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.integers(-6, 6).map(float) | st.just(math.nan),
                          st.integers(0, 4), st.integers(0, 3)), max_size=60),
       st.integers(1, 4))
def test_a_push_is_an_append_then_dropping_the_old(pushes: list[tuple[float, int, int]],
                                                    capacity: int) -> None:
    from collections import deque

    from ground_station.fdi import RecentSamples, RecentStore

    row = RecentSamples(RecentStore(1, capacity), 0)
    ref: deque[tuple[float, float, float]] = deque()
    for t, keep, back in pushes:
        horizon = t - back
        row.push(t, -t, 2.0 * t, horizon, keep)
        ref.append((t, -t, 2.0 * t))
        while len(ref) > keep and ref[0][0] < horizon:
            ref.popleft()
        assert [repr(s) for s in row] == [repr(s) for s in ref]

def test_observers_see_a_batch_of_empty_frames_as_frame_by_frame() -> None:
    frames: list[Frame] = [(1.0, 0x201, b"", {}), (1.1, 0x7FF, b"", {}),
                           (1.2, 0x201, b"", {"remote": True})]
    seen: list[list[Any]] = [[], []]
    p = MonitorPipeline("rover1", observers=[seen[0].append])
    for t, ident, data, flags in frames:
        p.on_frame(t, ident, data, is_remote_frame=flags.get("remote", False))
    q = MonitorPipeline("rover1", observers=[seen[1].append])
    q.on_batch(batch_of(frames))
    assert seen[0] == seen[1] and p.summary_rows() == q.summary_rows()


def test_rings_that_fill_up_grow_in_batches_as_frame_by_frame(
        shorted: list[Frame], monkeypatch: pytest.MonkeyPatch) -> None:
    """Rings of recent samples far smaller than a wheel keeps: the kernel stops where one is
    full (STOP_FULL), the ring grows, and it goes on with the same event."""
    import ground_station.fdi as fdi_module

    monkeypatch.setattr(fdi_module, "RECENT_CAPACITY", 16)
    assert_same(shorted, seed=3)


def test_frames_fed_one_by_one_after_a_snapshot_are_read_by_the_next_batch(
        shorted: list[Frame]) -> None:
    """A snapshot leaves the kernels' arrays as they are; frames the objects take after it
    (on_frame, a silence tick) must be read back before the next batch."""
    alerts, expected = one_by_one(shorted)
    p = MonitorPipeline("rover1")
    out = []
    step = 700
    for i in range(0, len(shorted), step):
        part = shorted[i:i + step]
        if (i // step) % 2:
            p.snapshot()
            # 16 telemetry frames of each wheel: each counter comes round to where the
            # arrays left it, so only reading the objects again tells the batch they moved
            seen = {ident: 0 for ident in range(0x201, 0x205)}
            k = 0
            while k < len(part) and min(seen.values()) < 16:
                t, ident, data, _ = part[k]
                if ident in seen:
                    seen[ident] += 1
                out += p.on_frame(t, ident, data)
                k += 1
            part = part[k:]
        out += p.on_batch(batch_of(part))
    got = state(p)
    assert [to_json(r) for r in out] == alerts
    for key in expected:
        assert got[key] == expected[key], key


def test_a_short_present_at_power_on_gives_the_same_in_batches() -> None:
    # The estimate lies outside the nominal band block after block while the change test is
    # quiet (it learnt the shorted motor): the blocks that build the nominal hold up to the
    # verdict, which the kernel may leave for later only while they cannot reach it.
    frames = genuine(7, 12.0, [ShortCircuitFault(3, FaultModel.B, 0.3, Schedule(onset_s=0.0))])
    alerts = assert_same(frames, 2)
    assert any('"short_circuit"' in a and '"confirmed"' in a and '"wheel":3' in a.replace(" ", "")
               for a in alerts)


def quantised(frames: list[Frame], count_rad_s: float, adc_a: float) -> list[Frame]:
    """The motor frames as an encoder and an ADC read them: speed in counts, current in bits
    (each re-encoded with its own counter)."""
    out = []
    for t, ident, data, flags in frames:
        if ident in (0x201, 0x202, 0x203, 0x204) and len(data) == 8:
            s = decode_motor_telemetry_fast(ident, data)
            data = encode_motor_telemetry(
                ident - 0x200, adc_a * round(s.current_a / adc_a),
                count_rad_s * round(s.speed_rad_s / count_rad_s), s.voltage_v, data[6] & 0x0F)
        out.append((t, ident, data, flags))
    return out


@pytest.mark.parametrize("seed", range(2))
def test_quantised_sensors_give_the_same_in_batches(shorted: list[Frame], seed: int) -> None:
    # The sensors' resolutions (the smallest step between two samples) are kept by the
    # estimator across its blocks, the sample that ends a block included.
    frames = quantised(shorted, 2 * np.pi / 512 * 100, 12.0 / 1024)
    assert_same(frames, seed)
