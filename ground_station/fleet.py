"""``rover-hil monitor --from zenoh``: one ground station for a fleet of rovers.

Subscribes to ``rover/*/can`` (downlink batches, :mod:`protocols.downlink`) and runs
:class:`~ground_station.fleet_core.FleetCore`: one :class:`MonitorPipeline` per rover, created
when the rover is first seen. For every rover it watches it publishes, like the single-rover
monitor:

* alerts on ``rover/<id>/alert`` through a ``zenoh.ext`` AdvancedPublisher with a cache of
  the last ``--alert-history`` records and publisher detection, so a ground station or GCS
  bridge that joins late gets the current alerts with an AdvancedSubscriber and
  ``HistoryConfig(detect_late_publishers=True)`` (plain subscribers get live alerts),
* per-wheel health on ``rover/<id>/wheel/<n>/health`` every 0.5 s (congestion DROP),
* the state on ``rover/<id>/state`` (a queryable per watched rover: only the ground station
  that watches a rover answers for it; the answer adds ``sysid``, ``member``,
  ``watched_since_t`` (sender time of the first frame this member processed) and the
  rover's batch counters),
* its liveliness token ``rover/<id>/alive/monitor``,
* MAVLink, one system id per rover (:func:`~ground_station.fleet_core.assign_sysid`), each
  with its own HEARTBEAT, STATUSTEXT and ESC messages, so MAVProxy or QGroundControl list N
  vehicles on the same UDP port. ESC_STATUS and ESC_TELEMETRY_1_TO_4 come every 0.5 s, with
  the health (at the single-rover monitor's 10 Hz, 250 rovers' reports made the monitor fall
  behind); STATUSTEXT comes with each alert,
* JSON lines (``--alerts``).

The subscriber's channel is a ring of 65536 samples drained by the main loop (no project code
in zenoh's threads); if the monitor falls behind by more than that, the oldest batches are
dropped there and show up as lost batches (sequence gaps) in the rover's counters, never
silently. The loss watch of silent rovers runs only when the loop has caught up with the
channel, and as of the moment it found the channel empty, so a monitor that is behind does not
mistake queued telemetry for silence.

``--fleet-member NAME`` shares the fleet with other ground stations: the liveliness token
``rover-hil/monitor/NAME`` announces it, the member set comes from the liveliness subscriber,
and each member watches the rovers it owns by rendezvous hashing (see fleet_core). A member
that dies loses its token when its session's link closes; the others take its rovers over at
their next batch (they re-learn the motors for 2 s).
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import math
import signal
import sys
import time
from types import FrameType
from typing import IO, Any

from ground_station.errors import GroundStationError
from ground_station.fdi import FdiConfig
from ground_station.fleet_core import (
    EventKind,
    FleetCore,
    FleetEvent,
    FleetRover,
    RoverHealth,
)
from protocols.alerts import AlertRecord, AlertState, to_json
from protocols.keys import (
    FLEET_CAN,
    MONITOR_MEMBERS,
    WHEELS,
    RoverKeys,
    check_rover_id,
    monitor_member_key,
    rover_of_key,
)
from protocols.zenoh_config import drain_queries, endpoint, undeclare_all

#: samples the batch subscriber holds between two drains (about 5 s of 250 rovers: a monitor
#: that starts, or takes rovers over, while many rovers publish catches up without losses)
CHANNEL_CAPACITY = 65536
#: batches handled per loop iteration at most before the outputs get a turn. A monitor that
#: has fallen behind hands each rover's waiting batches to its pipeline together, at a lower
#: cost per frame the more there are: 250 rovers in memory, 20 ms batches, 8.0 us/frame in
#: rounds of 512, 6.2 in rounds of 2048 (a round then takes about 100 ms)
MAX_BATCHES_PER_ROUND = 2048
#: key expressions whose rover id is remembered (more are forgotten all at once)
ROVER_KEYS_KEPT = 65536
#: alert records each rover's AdvancedPublisher keeps for late joiners
DEFAULT_ALERT_HISTORY = 32
#: MAVLink ticks and view refresh (wall s); health publications
REPORT_PERIOD_S = 0.1
HEALTH_PERIOD_S = 0.5
#: the report rounds a health period is spread over
HEALTH_PHASES = round(HEALTH_PERIOD_S / REPORT_PERIOD_S)
#: the live table's refresh (wall s): it takes every rover's snapshot
LIVE_PERIOD_S = 1.0


def add_fleet_monitor_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``monitor --from zenoh`` (``--zenoh-port``/``--zenoh-users`` are the
    monitor's own: the default listen endpoint and the accepted credentials)."""
    from protocols.fleet_net import add_fleet_arguments

    parser.add_argument("--from", dest="origin", choices=("bus", "zenoh"), default="bus",
                        help="telemetry source: a CAN bus (one rover, default) or the fleet's "
                             "downlink on zenoh, rover/*/can (every rover)")
    parser.add_argument("--fleet-member", default=None, metavar="NAME",
                        help="share the fleet with other ground stations under this name "
                             "(rendezvous partition of the rovers)")
    parser.add_argument("--alert-history", type=int, default=DEFAULT_ALERT_HISTORY,
                        metavar="N", help="alerts kept per rover for late joiners "
                                          f"(default {DEFAULT_ALERT_HISTORY})")
    add_fleet_arguments(parser, users_option=False)


class _Stop:
    def __init__(self) -> None:
        self.requested = False

    def __call__(self, signum: int, _frame: FrameType | None) -> None:
        self.requested = True


class RoverOutputs:
    """zenoh and MAVLink outputs of one watched rover; close is idempotent."""

    def __init__(self, rover: FleetRover, session: Any, args: argparse.Namespace,
                 first_health_s: float = 0.0) -> None:
        import zenoh
        import zenoh.ext

        self.keys = RoverKeys(rover.rover_id)
        #: when its wheels' health is next published (monitor clock)
        self.next_health_s = first_health_s
        self._session = session
        self._closed = False
        self.mavlink: list[tuple[Any, Any]] = []
        self._entities: list[Any] = []
        try:
            self.alert_pub: Any = zenoh.ext.declare_advanced_publisher(
                session, self.keys.alert, encoding=zenoh.Encoding.APPLICATION_JSON,
                congestion_control=zenoh.CongestionControl.BLOCK,
                reliability=zenoh.Reliability.RELIABLE,
                priority=zenoh.Priority.INTERACTIVE_HIGH,
                cache=zenoh.ext.CacheConfig(max(1, args.alert_history)),
                publisher_detection=True)
            self._entities.append(self.alert_pub)
            self._entities.append(session.liveliness().declare_token(self.keys.alive_monitor))
            self.queryable: Any = session.declare_queryable(
                self.keys.state, zenoh.handlers.RingChannel(16))
            self._entities.append(self.queryable)
            # (Declared: a put on a publisher costs less than the session's put of a key, and
            # a key's first put, which a fleet monitor starting makes for every wheel at once,
            # far more.)
            self.health_pubs: dict[int, Any] = {
                w: session.declare_publisher(self.keys.wheel_health(w),
                                             encoding=zenoh.Encoding.APPLICATION_JSON,
                                             congestion_control=zenoh.CongestionControl.DROP)
                for w in WHEELS}
            self._entities += list(self.health_pubs.values())
            urls = args.mavlink if args.mavlink else ["udpout:127.0.0.1:14550"]
            for url in urls:
                if url in ("", "none") or rover.sysid is None:
                    continue  # (no MAVLink, or all 250 system ids taken: zenoh only)
                from ground_station.mavlink_out import (
                    MavlinkOutput,
                    MavlinkReporter,
                    reporter_config,
                )

                out = MavlinkOutput(url, system_id=rover.sysid, signing_key_file=args.mavlink_key,
                                    allow_remote=args.mavlink_allow_remote)
                motor = rover.pipeline.fdi.config.detector.motor
                config = dataclasses.replace(reporter_config(motor),
                                             esc_status_period_s=HEALTH_PERIOD_S,
                                             esc_telemetry_period_s=HEALTH_PERIOD_S)
                self.mavlink.append((out, MavlinkReporter(out.mav, config)))
        except Exception:
            self.close()
            raise

    def alert(self, record: AlertRecord) -> None:
        self.alert_pub.put(to_json(record))
        for out, rep in self.mavlink:
            out.send(rep.on_alert(record))

    def report(self, now_s: float, rover: FleetRover) -> None:
        """The wheels' health and MAVLink's periodic messages, when they are due (every
        ``HEALTH_PERIOD_S``, one snapshot for both; alerts go out as they come)."""
        if now_s < self.next_health_s:
            return
        self.next_health_s = max(self.next_health_s + HEALTH_PERIOD_S, now_s)
        snap = rover.snapshot
        from ground_station.zenoh_out import health_to_json, wheel_health

        for w in snap.wheels:
            if w.frames:
                self.health_pubs[w.wheel].put(health_to_json(w.wheel, wheel_health(w)))
        if self.mavlink:
            from ground_station.mavlink_reporter import wheel_reports

            reports = wheel_reports(snap)
            for out, rep in self.mavlink:
                out.send(rep.tick(now_s, reports))

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        undeclare_all(self._entities)
        for out, _ in self.mavlink:
            out.close()


class FleetMonitor:
    """The zenoh side of a fleet ground station around a :class:`FleetCore`."""

    def __init__(self, args: argparse.Namespace, session: Any, config: FdiConfig) -> None:
        import zenoh

        self.args = args
        self.session = session
        self.core = FleetCore(args.fleet_member, sysid_base=args.mavlink_sysid, config=config)
        self.outputs: dict[str, RoverOutputs] = {}
        self.file: IO[str] | None = None
        self._own_file = False
        self._entities: list[Any] = []
        self._members: set[str] = set()
        self.events: list[FleetEvent] = []
        self._rover_of: dict[str, str | None] = {}  # key expression -> rover id (or None)
        self.drained_s: float | None = None
        self._opened = 0  # rover outputs opened so far
        self._closed = False
        try:
            if args.alerts == "-":
                self.file = sys.stdout
            elif args.alerts:
                self.file = open(args.alerts, "a", encoding="utf-8")  # noqa: SIM115
                self._own_file = True
            self.sub: Any = session.declare_subscriber(
                FLEET_CAN, zenoh.handlers.RingChannel(CHANNEL_CAPACITY))
            self._entities.append(self.sub)
            self.members_sub: Any = None
            if args.fleet_member is not None:
                self._entities.append(session.liveliness().declare_token(
                    monitor_member_key(args.fleet_member)))
                self.members_sub = session.liveliness().declare_subscriber(
                    MONITOR_MEMBERS, zenoh.handlers.FifoChannel(1024), history=True)
                self._entities.append(self.members_sub)
        except Exception:
            self.close()
            raise

    # -- inputs --------------------------------------------------------------------------

    def poll_members(self) -> None:
        """Apply liveliness changes of the member set (joins and departures)."""
        if self.members_sub is None:
            return
        import zenoh

        changed = False
        while True:
            sample = self.members_sub.try_recv()
            if sample is None:
                break
            member = str(sample.key_expr).rsplit("/", 1)[-1]
            if sample.kind == zenoh.SampleKind.PUT:
                changed |= member not in self._members
                self._members.add(member)
            else:
                changed |= member in self._members
                self._members.discard(member)
        if changed:
            for event in self.core.set_members(self._members):
                self._event(event)

    def poll_batches(self, now_s: float) -> int:
        """Feed the waiting batches to the core, each rover's together; return how many.

        If the channel was emptied, :attr:`drained_s` is when (the clock of ``now_s``, read
        before the batches are handled), else ``None``."""
        n = 0
        waiting: dict[str, list[bytes]] = {}
        self.drained_s = None
        while n < MAX_BATCHES_PER_ROUND:
            sample = self.sub.try_recv()
            if sample is None:
                self.drained_s = time.monotonic()
                break
            n += 1
            key = str(sample.key_expr)
            rover_id = self._rover_of.get(key, "")
            if rover_id == "":
                rover_id = rover_of_key(key)  # (checked once per key: rover ids repeat)
                if len(self._rover_of) >= ROVER_KEYS_KEPT:
                    self._rover_of.clear()
                self._rover_of[key] = rover_id
            if rover_id is None:
                continue
            payload = sample.payload.to_bytes()
            got = waiting.get(rover_id)
            if got is None:
                waiting[rover_id] = [payload]
            else:
                got.append(payload)
        for rover_id, payloads in waiting.items():
            records, events = self.core.on_payloads(rover_id, payloads, now_s)
            for event in events:
                self._event(event)
            for record in records:
                self.alert(record)
        return n

    def tick(self, now_s: float) -> None:
        for record in self.core.tick(now_s):
            self.alert(record)

    def poll_queries(self) -> None:
        for rover_id, out in self.outputs.items():
            drain_queries(out.queryable, functools.partial(self._answer, rover_id=rover_id), 16)

    def _answer(self, query: Any, rover_id: str) -> None:
        import zenoh

        from ground_station.zenoh_out import snapshot_to_dict

        rover = self.core.rovers.get(rover_id)
        if rover is None:
            return  # handed off since
        body = snapshot_to_dict(rover.snapshot)
        body["sysid"] = rover.sysid
        body["member"] = self.args.fleet_member
        body["watched_since_t"] = rover.first_frame_t_s
        body["batches"] = rover.receiver.batches
        body["lost_batches"] = rover.receiver.lost_batches
        body["uplink_dropped_batches"] = rover.receiver.uplink_dropped_batches
        from ground_station.zenoh_out import _plain

        query.reply(RoverKeys(rover.rover_id).state,
                    json.dumps(_plain(body), separators=(",", ":"), allow_nan=False),
                    encoding=zenoh.Encoding.APPLICATION_JSON)

    # -- outputs -------------------------------------------------------------------------

    def _event(self, event: FleetEvent) -> None:
        self.events = (self.events + [event])[-6:]
        if event.kind is EventKind.HANDED_OFF:
            out = self.outputs.pop(event.rover_id, None)
            if out is not None:
                out.close()
        else:
            rover = self.core.rovers[event.rover_id]
            # Rovers' health publications are spread over the period, a round's share at a
            # time (all at once, 250 rovers' took 175 ms, and every alert due meanwhile waited).
            self._opened += 1
            phase = (self._opened % HEALTH_PHASES) * HEALTH_PERIOD_S / HEALTH_PHASES
            self.outputs[event.rover_id] = RoverOutputs(rover, self.session, self.args,
                                                        first_health_s=time.monotonic() + phase)
        if not self.args.quiet:
            rover_now = self.core.rovers.get(event.rover_id)
            no_sysid = (event.kind is not EventKind.HANDED_OFF and rover_now is not None
                        and rover_now.sysid is None)
            print(f"fleet: rover {event.rover_id} {event.kind.value}"
                  + (f" (to {event.member})" if event.member else "")
                  + (" (no MAVLink system id left: zenoh only)" if no_sysid else ""),
                  file=sys.stderr, flush=True)

    def alert(self, record: AlertRecord) -> None:
        if self.file is not None:
            self.file.write(to_json(record) + "\n")
            self.file.flush()
        out = self.outputs.get(record.rover)
        if out is not None:
            out.alert(record)

    def report(self, now_s: float) -> None:
        for rover_id, out in self.outputs.items():
            rover = self.core.rovers.get(rover_id)
            if rover is not None:
                out.report(now_s, rover)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for out in self.outputs.values():
            out.close()
        self.outputs.clear()
        undeclare_all(self._entities)
        if self.file is not None and self._own_file:
            self.file.close()


def _check(args: argparse.Namespace) -> FdiConfig:
    """Refuse nonsense options; the FDI configuration of ``--motor`` (a bad motor file fails
    here, before the session opens)."""
    if args.log is not None:
        raise GroundStationError("--log records one CAN bus; it does not apply to --from zenoh")
    if args.fleet_member is not None:
        check_rover_id(args.fleet_member)
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise GroundStationError(f"--duration must be > 0, got {args.duration}")
    if args.alert_history < 1:
        raise GroundStationError(f"--alert-history must be >= 1, got {args.alert_history}")
    from ground_station.motor_file import fdi_config

    return fdi_config(getattr(args, "motor", None))


def fleet_net(args: argparse.Namespace) -> Any:
    """The monitor's session: by default a peer listening on ``--zenoh-port``."""
    from protocols.fleet_net import fleet_net_from_args

    if args.zenoh_listen is None and args.zenoh_mode != "client" and args.zenoh_port:
        args.zenoh_listen = [endpoint(args.zenoh_port)]
    return fleet_net_from_args(args)


def run_fleet(args: argparse.Namespace) -> int:
    from protocols.fleet_net import open_fleet_session

    config = _check(args)
    stop = _Stop()
    old = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    session = None
    monitor: FleetMonitor | None = None
    view = FleetView(args.quiet)
    try:
        from ground_station.warmup import warm_up

        warm_up(config)  # the kernels loaded before the first rover's batch, not on it
        session = open_fleet_session(fleet_net(args), "the fleet monitor's zenoh session")
        monitor = FleetMonitor(args, session, config)
        t_end = math.inf if args.duration is None else time.monotonic() + args.duration
        next_report = 0.0
        while not stop.requested and time.monotonic() < t_end:
            monitor.poll_members()
            n = monitor.poll_batches(time.monotonic())
            now = time.monotonic()
            if monitor.drained_s is not None:
                # The channel was empty then: a rover without a batch by then was silent. (Not
                # now: what arrived while the batches were handled is still waiting, and a
                # round of many rovers' first batches takes longer than the silence allowed.)
                monitor.tick(monitor.drained_s)
            if now >= next_report:
                next_report = now + REPORT_PERIOD_S
                monitor.report(now)
                monitor.poll_queries()
                view.update(monitor)
            if n == 0:
                time.sleep(0.002)
    finally:
        view.close()
        if monitor is not None:
            monitor.close()
        if session is not None:
            session.close()
        for s, handler in old.items():
            signal.signal(s, handler)
    if not args.quiet and monitor is not None:
        print(summary_line(monitor.core), file=sys.stderr)
    return 0


def summary_line(core: FleetCore) -> str:
    """One line: rovers per state, frames, batches, what was lost."""
    counts = core.summary()
    states = ", ".join(f"{n} {h.value}" for h, n in counts.items() if n)
    lost = sum(r.receiver.lost_batches for r in core.rovers.values())
    dropped = sum(r.receiver.uplink_dropped_batches for r in core.rovers.values())
    return (f"fleet: {len(core.rovers)} rovers ({states or 'none'}); {core.frames()} frames, "
            f"{core.counts.batches} batches, {lost} lost on the way, {dropped} dropped by "
            f"uplinks, {core.counts.undecodable} undecodable")


class FleetView:
    """Live view: rovers per state and the worst rovers first (rich table on a terminal,
    a line every 5 s otherwise)."""

    ROWS = 12

    def __init__(self, quiet: bool) -> None:
        self.quiet = quiet
        self.live: Any = None
        self._last_line = 0.0
        self._last_table = -math.inf
        if quiet:
            return
        from ground_station.live_view import start_live

        self.console, self.live = start_live(4)

    def update(self, monitor: FleetMonitor) -> None:
        if self.quiet:
            return
        core = monitor.core
        now = time.monotonic()
        if self.live is not None:
            # (Every rover's snapshot per refresh: at most LIVE_PERIOD_S, not at every report.)
            if now - self._last_table >= LIVE_PERIOD_S:
                self._last_table = now
                self.live.update(self._table(monitor))
            return
        if now - self._last_line >= 5.0:
            self._last_line = now
            print(summary_line(core), file=sys.stderr, flush=True)

    def _table(self, monitor: FleetMonitor) -> Any:
        from rich.console import Group
        from rich.table import Table

        core = monitor.core
        now = time.monotonic()
        table = Table(title=summary_line(core))
        for col in ("rover", "sysid", "state", "wheels", "silent s", "batches", "lost",
                    "dropped"):
            table.add_column(col, justify="right")
        for rover, health, snap in core.worst_first()[:self.ROWS]:
            wheels = " ".join(
                f"W{w.wheel}:{w.model.value if w.model else ''}"
                f"{'' if w.ratio is None else format(w.ratio, '.2f')}"
                for w in snap.wheels if w.short_state in (AlertState.SUSPECTED,
                                                          AlertState.CONFIRMED)) or "-"
            table.add_row(rover.rover_id, "-" if rover.sysid is None else str(rover.sysid),
                          health.value, wheels,
                          f"{rover.silent_s(now):.1f}", str(rover.receiver.batches),
                          str(rover.receiver.lost_batches),
                          str(rover.receiver.uplink_dropped_batches))
        lines = [f"{e.rover_id} {e.kind.value}" for e in monitor.events]
        return Group(table, *lines)

    def close(self) -> None:
        if self.live is not None:
            self.live.stop()
            self.live = None


__all__ = ["FleetMonitor", "RoverHealth", "add_fleet_monitor_arguments", "run_fleet"]
