"""``rover-hil uplink``: a rover's CAN bus published on zenoh in batches, and the publisher it uses.

:class:`UplinkPublisher` is the rover-side downlink adapter: frames go into a
:class:`~protocols.downlink.Batcher` (a batch closes every 20 ms of sender time or at 256
frames), through an optional :class:`~protocols.link.LinkEmulator` (``--link``), and out as
one zenoh sample per batch on ``rover/<id>/can`` (:mod:`protocols.downlink` layout), with the
liveliness token ``rover/<id>/alive/uplink``. ``emulate --uplink`` uses the same publisher
from inside the emulator; ``rover-hil uplink`` feeds it from any python-can bus.

zenoh settings of the batch publisher: reliability RELIABLE, congestion control BLOCK,
priority DATA. One rover makes about 50 samples/s, thousands of times below the ~150k
samples/s at which a DROP publisher starts losing samples, so BLOCK never waits in practice;
it makes zenoh's transport lossless, and drops happen only where they are counted: in the
link emulation's bounded backlog (oldest batch first, marked in the next batch).
"""

from __future__ import annotations

import argparse
import math
import random
import signal
import sys
import time
from dataclasses import dataclass
from types import FrameType
from typing import TYPE_CHECKING, Any

from emulator.errors import EmulatorError
from protocols.downlink import (
    DEFAULT_MAX_FRAMES,
    DEFAULT_PERIOD_S,
    Batch,
    Batcher,
    Frame,
    Uplink,
    encode_batch,
    encoded_size,
)
from protocols.keys import DEFAULT_ROVER_ID, RoverKeys, check_rover_id
from protocols.link import LinkCounts, LinkEmulator, LinkSpec
from protocols.zenoh_config import undeclare_all

if TYPE_CHECKING:  # pragma: no cover - typing only
    import zenoh


@dataclass
class UplinkCounts:
    """Frames taken, batches published, and what the link dropped or lost."""

    frames: int = 0
    batches: int = 0
    bytes: int = 0
    dropped_batches: int = 0
    dropped_frames: int = 0


class UplinkPublisher:
    """Batches one rover's frames and publishes them on ``rover/<rover_id>/can``.

    ``session``: an open zenoh session (left open by :meth:`close`). ``link``: link emulation
    (``None``: straight to zenoh). ``seed`` seeds the link's loss and jitter. Call
    :meth:`on_frame` per frame and :meth:`poll` often (it flushes a quiet batch after
    ``period_s`` and delivers what the emulated link has carried); times are monotonic
    seconds of the caller's clock. A context manager; closing twice is harmless.
    """

    def __init__(self, rover_id: str, session: zenoh.Session, *, link: LinkSpec | None = None,
                 seed: int = 0, period_s: float = DEFAULT_PERIOD_S,
                 max_frames: int = DEFAULT_MAX_FRAMES, token: bool = True) -> None:
        import zenoh

        self.keys = RoverKeys(rover_id)
        self.counts = UplinkCounts()
        self._batcher = Batcher(period_s, max_frames)
        self._uplink = Uplink()
        self._link: LinkEmulator[Batch] | None = None
        if link is not None:
            self._link = LinkEmulator(link, random.Random(seed), on_transmit=self._uplink.restamp,
                                      on_drop=self._dropped)
        self._closed = False
        self._token: Any = None
        self._pub: Any = session.declare_publisher(
            self.keys.can, encoding=zenoh.Encoding.APPLICATION_OCTET_STREAM,
            congestion_control=zenoh.CongestionControl.BLOCK,
            reliability=zenoh.Reliability.RELIABLE, priority=zenoh.Priority.DATA)
        try:
            if token:
                self._token = session.liveliness().declare_token(self.keys.alive_uplink)
        except Exception:
            self.close()
            raise

    @property
    def link_counts(self) -> LinkCounts | None:
        return None if self._link is None else self._link.counts

    def on_frame(self, frame: Frame, now_s: float) -> None:
        """Take one frame received at ``now_s``."""
        self.counts.frames += 1
        for frames in self._batcher.add(frame, now_s):
            self._offer(frames, now_s)

    def on_frames(self, frames: list[Frame], now_s: float) -> None:
        """Take several frames received at ``now_s``."""
        for frame in frames:
            self.on_frame(frame, now_s)

    def poll(self, now_s: float) -> None:
        """Flush a batch that has waited its period; deliver what the link has carried."""
        frames = self._batcher.flush_due(now_s)
        if frames is not None:
            self._offer(frames, now_s)
        self._deliver(now_s)

    def next_event_s(self) -> float:
        """When the emulated link next has something to do (inf without a link)."""
        return math.inf if self._link is None else self._link.next_event_s()

    def _offer(self, frames: list[Frame], now_s: float) -> None:
        batch = self._uplink.seal(frames)
        if self._link is None:
            self._put(batch)
            return
        self._link.offer(now_s, batch, encoded_size(batch.frames))
        self._deliver(now_s)

    def _dropped(self, batch: Batch) -> None:
        self._uplink.dropped(batch)
        self.counts.dropped_batches += 1
        self.counts.dropped_frames += len(batch.frames)

    def _deliver(self, now_s: float) -> None:
        if self._link is None:
            return
        for batch in self._link.due(now_s):
            self._put(batch)

    def _put(self, batch: Batch) -> None:
        payload = encode_batch(batch)
        self._pub.put(payload)
        self.counts.batches += 1
        self.counts.bytes += len(payload)

    def close(self, now_s: float | None = None) -> None:
        """Publish the open batch (without a link) and undeclare everything."""
        if self._closed:
            return
        self._closed = True
        try:
            frames = self._batcher.flush()
            if frames is not None and self._link is None:
                self._put(self._uplink.seal(frames))
        finally:
            undeclare_all([self._token, self._pub])

    def __enter__(self) -> UplinkPublisher:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def frame_of_message(msg: Any) -> Frame:
    """A python-can ``Message`` as a downlink :class:`Frame` (its timestamp kept)."""
    return Frame(int(round(max(0.0, float(msg.timestamp)) * 1e6)), int(msg.arbitration_id),
                 bytes(msg.data), bool(msg.is_extended_id), bool(msg.is_remote_frame),
                 bool(msg.is_error_frame), bool(msg.is_fd))


def add_uplink_options(parser: argparse.ArgumentParser) -> None:
    """``--link``, ``--link-seed``, ``--batch-ms``, ``--batch-frames`` (uplink and emulate)."""
    parser.add_argument("--link", type=_link_spec, default=None, metavar="SPEC",
                        help="emulate a radio link, e.g. latency=50ms,jitter=10ms,loss=2%%,"
                             "rate=64kbit,queue=250ms")
    parser.add_argument("--link-seed", type=int, default=0, help="seed of the link's loss "
                        "and jitter (default 0)")
    parser.add_argument("--batch-ms", type=float, default=DEFAULT_PERIOD_S * 1e3, metavar="MS",
                        help=f"close a batch after this much sender time "
                             f"(default {DEFAULT_PERIOD_S * 1e3:g} ms)")
    parser.add_argument("--batch-frames", type=int, default=DEFAULT_MAX_FRAMES, metavar="N",
                        help=f"or at this many frames (default {DEFAULT_MAX_FRAMES})")


def _link_spec(text: str) -> LinkSpec:
    try:
        return LinkSpec.parse(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_arguments(parser: argparse.ArgumentParser, verb: str) -> None:
    from protocols.bus import add_bus_arguments
    from protocols.fleet_net import DEFAULT_MONITOR_ENDPOINT, add_fleet_arguments

    add_bus_arguments(parser)
    parser.add_argument("--rover", default=DEFAULT_ROVER_ID, help="rover id (default rover1)")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="stop after this many seconds (default: until SIGINT)")
    add_uplink_options(parser)
    add_fleet_arguments(parser, default_connect=(DEFAULT_MONITOR_ENDPOINT,))
    parser.add_argument("--quiet", action="store_true", help="no status line")


class _Stop:
    def __init__(self) -> None:
        self.requested = False

    def __call__(self, signum: int, _frame: FrameType | None) -> None:
        self.requested = True


def open_fleet_session(args: argparse.Namespace, what: str) -> zenoh.Session:
    """The session described by the fleet options, opened."""
    from protocols.fleet_net import fleet_net_from_args
    from protocols.fleet_net import open_fleet_session as _open

    return _open(fleet_net_from_args(args), what)


def check_uplink_args(args: argparse.Namespace) -> None:
    if not (math.isfinite(args.batch_ms) and args.batch_ms > 0):
        raise EmulatorError(f"--batch-ms must be > 0, got {args.batch_ms}")
    if not 1 <= args.batch_frames <= 0xFFFF:
        raise EmulatorError(f"--batch-frames must be 1-65535, got {args.batch_frames}")


def run(args: argparse.Namespace) -> int:
    from protocols.bus import ReceiveStats, open_bus, recv_safe

    check_rover_id(args.rover)
    check_uplink_args(args)
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise EmulatorError(f"--duration must be > 0, got {args.duration}")
    stop = _Stop()
    old = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    session = None
    bus = None
    publisher = None
    stats = ReceiveStats()
    try:
        session = open_fleet_session(args, "the uplink's zenoh session")
        publisher = UplinkPublisher(args.rover, session, link=args.link, seed=args.link_seed,
                                    period_s=args.batch_ms / 1e3, max_frames=args.batch_frames)
        bus = open_bus(args)
        t_end = math.inf if args.duration is None else time.monotonic() + args.duration
        last_line = 0.0
        while not stop.requested and time.monotonic() < t_end:
            msg = recv_safe(bus, 0.005, stats)
            now = time.monotonic()
            if msg is not None:
                publisher.on_frame(frame_of_message(msg), now)
            publisher.poll(now)
            if not args.quiet and now - last_line >= 5.0:
                last_line = now
                print(f"uplink {args.rover}: {_describe(publisher)}", file=sys.stderr,
                      flush=True)
    finally:
        if publisher is not None:
            publisher.close()
        if bus is not None:
            bus.shutdown()
        if session is not None:
            session.close()
        for s, handler in old.items():
            signal.signal(s, handler)
    if not args.quiet and publisher is not None:
        print(f"uplink {args.rover} stopped: {_describe(publisher)}"
              + (f", {stats.malformed} malformed datagrams" if stats.malformed else ""),
              file=sys.stderr)
    return 0


def _describe(publisher: UplinkPublisher) -> str:
    c = publisher.counts
    text = f"{c.frames} frames, {c.batches} batches, {c.bytes} bytes"
    link = publisher.link_counts
    if link is not None:
        text += (f"; link: {c.dropped_batches} batches ({c.dropped_frames} frames) dropped "
                 f"for rate, {link.lost} lost")
    return text
