"""Radio link emulation for HIL tests of a degraded downlink (pure, seeded).

``--link latency=50ms,jitter=10ms,loss=2%,rate=64kbit,queue=250ms`` describes the link:

``latency``  one-way delay added to every batch (``ms``, ``s``, ``us``; default 0)
``jitter``   each batch's delay is ``latency + U(-jitter, +jitter)``, never below 0; batches
             are still delivered in order (a later batch waits for an earlier one)
``loss``     probability that a batch is lost on the air (``%`` or a fraction; default 0)
``rate``     link capacity (``bit``, ``kbit``, ``Mbit`` per second; default unlimited):
             a batch of B bytes occupies the transmitter for 8·B/rate seconds
``queue``    the longest backlog the rover side keeps, as transmission time at ``rate``
             (default 250 ms)

The drop rule when the telemetry is faster than ``rate``: whole batches are kept and sent in
order; when the waiting backlog would exceed ``queue``, the **oldest waiting** batch is
dropped (never the one on the air, never part of a batch), counted, and handed back so the
uplink marks the next batch it transmits (:mod:`protocols.downlink` GAP flag and cumulative
drop counters). Nothing builds up silently: the backlog is bounded by ``queue``.

:class:`LinkEmulator` takes the time of every call and a seeded ``random.Random``; items are
opaque to it. ``on_drop`` is called on an item as it is dropped, ``on_transmit`` on an item
when its transmission starts (the uplink stamps the drop counters there: every batch dropped
before that moment is older).
"""

from __future__ import annotations

import math
import random
import re
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Generic, TypeVar

from protocols.errors import ProtocolError

T = TypeVar("T")

#: default backlog bound, seconds of transmission at the link rate
DEFAULT_QUEUE_S = 0.25

_TIME_UNITS = {"us": 1e-6, "ms": 1e-3, "s": 1.0}
_RATE_UNITS = {"bit": 1.0, "kbit": 1e3, "mbit": 1e6, "gbit": 1e9, "bps": 1.0,
               "kbps": 1e3, "mbps": 1e6}
_NUMBER = re.compile(r"^\s*([0-9]*\.?[0-9]+(?:e[-+]?[0-9]+)?)\s*([a-z%/]*)\s*$", re.IGNORECASE)


class LinkSpecError(ProtocolError, ValueError):
    """A link description that cannot be parsed or is out of range."""


@dataclass(frozen=True)
class LinkSpec:
    """A link: delay ``latency_s`` ± ``jitter_s``, batch loss probability ``loss`` (0-1),
    capacity ``rate_bit_s`` (``None``: unlimited), backlog bound ``queue_s``."""

    latency_s: float = 0.0
    jitter_s: float = 0.0
    loss: float = 0.0
    rate_bit_s: float | None = None
    queue_s: float = DEFAULT_QUEUE_S

    def __post_init__(self) -> None:
        for name in ("latency_s", "jitter_s", "queue_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise LinkSpecError(f"link {name[:-2]} must be >= 0, got {value!r}")
        if not (math.isfinite(self.loss) and 0 <= self.loss < 1):
            raise LinkSpecError(f"link loss must be 0-100 %, got {self.loss!r}")
        if self.rate_bit_s is not None and not (math.isfinite(self.rate_bit_s)
                                                and self.rate_bit_s > 0):
            raise LinkSpecError(f"link rate must be > 0, got {self.rate_bit_s!r}")

    @classmethod
    def parse(cls, text: str) -> LinkSpec:
        """Parse ``key=value,...`` (see the module docstring); raise :class:`LinkSpecError`."""
        values: dict[str, float | None] = {}
        seen: set[str] = set()
        for part in filter(None, (p.strip() for p in text.split(","))):
            key, sep, raw = part.partition("=")
            key = key.strip().lower()
            if not sep:
                raise LinkSpecError(f"link: expected key=value, got {part!r}")
            if key in seen:
                raise LinkSpecError(f"link: {key} given twice")
            seen.add(key)
            if key in ("latency", "jitter", "queue"):
                values[key + "_s"] = _quantity(raw, _TIME_UNITS, "s", key)
            elif key == "loss":
                values["loss"] = _loss(raw)
            elif key == "rate":
                values["rate_bit_s"] = _quantity(raw, _RATE_UNITS, None, key)
            else:
                raise LinkSpecError(f"link: unknown key {key!r} "
                                    "(latency, jitter, loss, rate, queue)")
        return cls(**values)  # type: ignore[arg-type]

    def transmit_s(self, size_bytes: int) -> float:
        """Seconds the transmitter is busy with ``size_bytes`` (0 without a rate)."""
        return 0.0 if self.rate_bit_s is None else 8.0 * size_bytes / self.rate_bit_s

    @property
    def queue_bytes(self) -> float:
        """Backlog bound in bytes (infinite without a rate)."""
        return math.inf if self.rate_bit_s is None else self.queue_s * self.rate_bit_s / 8.0


def _quantity(raw: str, units: dict[str, float], default: str | None, key: str) -> float:
    m = _NUMBER.match(raw)
    if m is None:
        raise LinkSpecError(f"link {key}: cannot read {raw!r}")
    unit = m.group(2).lower().removesuffix("/s")
    if not unit:
        if default is None:
            raise LinkSpecError(f"link {key}: give a unit ({', '.join(units)})")
        unit = default
    if unit not in units:
        raise LinkSpecError(f"link {key}: unknown unit {m.group(2)!r} ({', '.join(units)})")
    return float(m.group(1)) * units[unit]


def _loss(raw: str) -> float:
    text = raw.strip()
    percent = text.endswith("%")
    try:
        value = float(text.rstrip("%"))
    except ValueError:
        raise LinkSpecError(f"link loss: cannot read {raw!r}") from None
    return value / 100.0 if percent else value


@dataclass
class LinkCounts:
    """Items offered, dropped from the backlog, lost on the air, delivered."""

    offered: int = 0
    dropped: int = 0
    lost: int = 0
    delivered: int = 0


@dataclass
class LinkEmulator(Generic[T]):
    """The link of :class:`LinkSpec` ``spec`` with randomness from ``rng`` (see module doc)."""

    spec: LinkSpec
    rng: random.Random
    on_transmit: Callable[[T], T] | None = None
    on_drop: Callable[[T], None] | None = None
    counts: LinkCounts = field(default_factory=LinkCounts)
    _waiting: deque[tuple[float, int, T]] = field(default_factory=deque)
    _waiting_bytes: int = 0
    _busy_until_s: float = -math.inf
    _in_flight: deque[tuple[float, T]] = field(default_factory=deque)
    _last_delivery_s: float = -math.inf

    def offer(self, now_s: float, item: T, size_bytes: int) -> list[T]:
        """Queue ``item`` (``size_bytes`` on the air) at ``now_s``; return the items dropped
        to keep the backlog within ``spec.queue_s`` (oldest first)."""
        self._pump(now_s)
        self.counts.offered += 1
        self._waiting.append((now_s, size_bytes, item))
        self._waiting_bytes += size_bytes
        dropped: list[T] = []
        while len(self._waiting) > 1 and self._waiting_bytes > self.spec.queue_bytes:
            _, size, old = self._waiting.popleft()
            self._waiting_bytes -= size
            dropped.append(old)
            if self.on_drop is not None:
                self.on_drop(old)
        self.counts.dropped += len(dropped)
        self._pump(now_s)
        return dropped

    def due(self, now_s: float) -> list[T]:
        """The items whose delivery time is ``now_s`` or earlier, in order."""
        self._pump(now_s)
        out: list[T] = []
        while self._in_flight and self._in_flight[0][0] <= now_s:
            out.append(self._in_flight.popleft()[1])
        self.counts.delivered += len(out)
        return out

    def next_event_s(self) -> float:
        """When something next changes (a transmission starts or an item is due); inf if idle."""
        times = [math.inf]
        if self._in_flight:
            times.append(self._in_flight[0][0])
        if self._waiting:
            times.append(max(self._busy_until_s, self._waiting[0][0]))
        return min(times)

    @property
    def backlog(self) -> int:
        """Items waiting for the transmitter."""
        return len(self._waiting)

    def _pump(self, now_s: float) -> None:
        while self._waiting:
            arrived_s, size, item = self._waiting[0]
            start_s = max(self._busy_until_s, arrived_s)
            if start_s > now_s:
                break
            self._waiting.popleft()
            self._waiting_bytes -= size
            if self.on_transmit is not None:
                item = self.on_transmit(item)
            self._busy_until_s = start_s + self.spec.transmit_s(size)
            if self.spec.loss > 0 and self.rng.random() < self.spec.loss:
                self.counts.lost += 1
                continue
            delay_s = self.spec.latency_s
            if self.spec.jitter_s > 0:
                delay_s += self.rng.uniform(-self.spec.jitter_s, self.spec.jitter_s)
            deliver_s = max(self._last_delivery_s, self._busy_until_s + max(0.0, delay_s))
            self._last_delivery_s = deliver_s
            self._in_flight.append((deliver_s, item))
