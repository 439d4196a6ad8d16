"""The pipeline's and the lifecycle's shortcuts change nothing: timestamps, data, token bucket."""

from __future__ import annotations

import math
from decimal import Decimal

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from ground_station.lifecycle import AlertLifecycle, LifecycleConfig, Phase
from ground_station.pipeline import MonitorPipeline, PipelineEvent, canonical_time_s
from protocols.alerts import AlertKind, AlertState
from protocols.telemetry import encode_motor_telemetry


def _events(times: list[object], as_type: type = bytes) -> tuple[list[PipelineEvent], list]:
    events: list[PipelineEvent] = []
    pipeline = MonitorPipeline("rover1", observers=[events.append])
    alerts = []
    for k, t in enumerate(times):
        frame = encode_motor_telemetry(1 + k % 4, 0.5, 10.0, 6.0, (k // 4) % 16)
        alerts += pipeline.on_frame(t, 0x201 + k % 4, as_type(frame))  # type: ignore[arg-type]
    return events, alerts


def test_frames_sharing_a_timestamp_get_its_canonical_time() -> None:
    t0 = 1.8e9 + 1 / 128  # a tie of the microsecond rounding
    times: list[object] = [t0, t0, t0, t0, 0.0, -0.0, -0.0, 0.0, 3, 3.0, True, 1.0,
                           np.float64(5.0000005), 5.0000005, Decimal("1.0000001"), 1.0000001,
                           Decimal(1.0000001), 1.0000001, math.inf, math.inf]
    events, _ = _events(times)
    assert len(events) == len(times)  # every frame accepted
    for event, t in zip(events, times, strict=True):
        expected = canonical_time_s(t)  # type: ignore[arg-type]
        assert repr(event.t_s) == repr(expected) and type(event.t_s) is type(expected)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.sampled_from([0.0, -0.0, 0.01, 0.0000005, 1 / 128, 2.5e-6]), min_size=1,
                max_size=40))
def test_timestamps_are_canonical_whatever_repeats(steps: list[float]) -> None:
    times = [1.7e9 + sum(steps[:i + 1]) if s else s for i, s in enumerate(steps)]
    events, _ = _events(times)
    assert [repr(e.t_s) for e in events] == [repr(canonical_time_s(t)) for t in times]


def test_bytes_bytearray_and_memoryview_give_the_same_alerts_and_events() -> None:
    times = [100.0 + 0.0025 * k for k in range(4000)]
    results = [_events(times, as_type) for as_type in (bytes, bytearray, memoryview)]
    assert all(repr(r) == repr(results[0]) for r in results)


def test_state_follows_the_phase() -> None:
    life = AlertLifecycle("r1", 1, AlertKind.TELEMETRY_LOST)
    for phase, state in ((Phase.IDLE, None), (Phase.SUSPECTED, AlertState.SUSPECTED),
                         (Phase.CONFIRMED, AlertState.CONFIRMED)):
        life.phase = phase
        assert life.state is state


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.sampled_from([0.0, 0.01, 0.3, 1.0, 7.0, 45.0, -0.5, math.nan]),
                          st.booleans()), max_size=120),
       st.integers(min_value=1, max_value=3), st.sampled_from([0.5, 5.0, 60.0]))
def test_the_token_bucket_refills_as_min_burst_tokens_plus_time(
        steps: list[tuple[float, bool]], burst: int, refill_s: float) -> None:
    # The bucket, computed the plain way beside the lifecycle: at every update
    # min(burst, tokens + dt / refill_s) on the lifecycle's clock (which never runs
    # backwards), one token less at each new suspicion.
    cfg = LifecycleConfig(confirm_hold_s=0.0, confirm_max_s=0.0, drop_hold_s=0.0,
                          clear_hold_s=0.0, rearm_s=0.0, burst=burst, refill_s=refill_s)
    life = AlertLifecycle("r1", 1, AlertKind.TELEMETRY_CORRUPT, cfg)
    tokens, t_last, t = float(burst), -math.inf, 0.0
    for dt, active in steps:
        if math.isnan(dt):
            t_in = math.nan  # one update without a valid time
        else:
            t += dt
            t_in = t
        t_call = t_in
        if t_in < t_last:
            t_in = t_last
        if t_last > -math.inf:
            tokens = min(float(burst), tokens + (t_in - t_last) / refill_s)
        t_last = t_in
        record = life.update(t_call, active)
        if record is not None and record.state is AlertState.SUSPECTED:
            tokens -= 1.0
        assert repr(life._tokens) == repr(tokens)
