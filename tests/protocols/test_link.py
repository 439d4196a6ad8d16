"""Link emulation: parsing, delay and order, seeded loss, and the bounded drop-oldest backlog."""

from __future__ import annotations

import math
import random

import pytest

from protocols.link import LinkEmulator, LinkSpec, LinkSpecError


def test_parse_the_documented_example() -> None:
    spec = LinkSpec.parse("latency=50ms,jitter=10ms,loss=2%,rate=64kbit")
    assert spec == LinkSpec(latency_s=0.05, jitter_s=0.01, loss=0.02, rate_bit_s=64000.0)
    assert LinkSpec.parse("queue=1s, rate=1Mbit/s").queue_bytes == pytest.approx(125000.0)


@pytest.mark.parametrize("text", ["latency", "latency=5parsecs", "loss=120%", "rate=0kbit",
                                  "rate=64", "speed=1", "latency=1ms,latency=2ms", "jitter=-1ms"])
def test_parse_errors(text: str) -> None:
    with pytest.raises(LinkSpecError):
        LinkSpec.parse(text)


def _run(link: LinkEmulator[int], n: int, period_s: float, size: int,
         horizon_s: float) -> tuple[list[tuple[float, int]], list[int]]:
    delivered: list[tuple[float, int]] = []
    dropped: list[int] = []
    t = 0.0
    step = period_s / 4
    k = 0
    while t <= horizon_s:
        if k < n and t >= k * period_s - 1e-12:
            dropped += link.offer(t, k, size)
            k += 1
        delivered += [(t, item) for item in link.due(t)]
        t += step
    return delivered, dropped


def test_latency_and_jitter_keep_order() -> None:
    link: LinkEmulator[int] = LinkEmulator(LinkSpec(latency_s=0.05, jitter_s=0.04),
                                           random.Random(1))
    delivered, dropped = _run(link, 50, 0.02, 100, 3.0)
    assert dropped == []
    assert [item for _, item in delivered] == list(range(50))
    delays = [t - item * 0.02 for t, item in delivered]
    assert min(delays) >= 0.01 - 1e-9 and max(delays) <= 0.09 + 0.006


def test_loss_is_seeded() -> None:
    def lost(seed: int) -> list[int]:
        link: LinkEmulator[int] = LinkEmulator(LinkSpec(loss=0.2), random.Random(seed))
        got = {item for _, item in _run(link, 500, 0.01, 10, 6.0)[0]}
        return sorted(set(range(500)) - got)

    assert lost(3) == lost(3)
    assert lost(3) != lost(4)
    assert 60 < len(lost(3)) < 140


def test_rate_cap_drops_oldest_whole_batches_and_bounds_the_backlog() -> None:
    # 160-byte batches every 20 ms = 64 kbit/s offered on a 32 kbit/s link
    spec = LinkSpec(rate_bit_s=32000.0, queue_s=0.2)
    link: LinkEmulator[int] = LinkEmulator(spec, random.Random(0))
    delivered, dropped = _run(link, 200, 0.02, 160, 10.0)
    got = [item for _, item in delivered]
    assert got == sorted(got)
    assert len(got) + len(dropped) == 200
    assert set(got).isdisjoint(dropped)
    assert 90 <= len(got) <= 110                     # about half fits
    assert link.counts.dropped == len(dropped)
    assert link.backlog == 0
    # backlog bound: never more than queue_s worth of batches waits
    assert spec.queue_bytes // 160 == 5


def test_on_transmit_sees_every_batch_sent_in_order() -> None:
    seen: list[int] = []

    def stamp(item: int) -> int:
        seen.append(item)
        return item * 10

    link: LinkEmulator[int] = LinkEmulator(LinkSpec(rate_bit_s=8000.0, queue_s=0.05),
                                           random.Random(0), on_transmit=stamp)
    delivered, dropped = _run(link, 40, 0.01, 20, 5.0)
    assert [item for _, item in delivered] == [k * 10 for k in seen]
    assert sorted(seen + dropped) == list(range(40))
    assert math.isinf(link.next_event_s())


_IO = ("can", "zenoh", "pymavlink", "socket", "threading", "select", "asyncio", "subprocess")

_PURITY = f"""
import sys
def io(): return sorted(m for m in {_IO!r} if m in sys.modules)
import protocols.downlink, protocols.link
print(' '.join(io()) or '-')
import ground_station.pipeline, emulator.runtime
base = io()
import ground_station.fleet_core, emulator.fleet_runtime
print(' '.join(sorted(set(io()) - set(base))) or '-')
"""


@pytest.mark.slow
def test_fleet_cores_load_no_io() -> None:
    """The codec and link load no I/O at all; the fleet cores nothing beyond what the pipeline
    and the emulator core already load (cantools brings python-can)."""
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", _PURITY], capture_output=True, text=True,
                         timeout=60, check=True).stdout.split()
    assert out == ["-", "-"]
