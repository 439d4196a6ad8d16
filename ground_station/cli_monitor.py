"""``rover-hil monitor``: the ground-station process.

Reads MotorTelemetry from any python-can bus (same options and loopback default as
``emulate``), runs :class:`~ground_station.pipeline.MonitorPipeline` on every frame, and
raises the alerts it produces on MAVLink (default ``udpout:127.0.0.1:14550``; ``--mavlink``
repeatable), on zenoh (``rover/<id>/alert``, per-wheel health, liveliness, state queryable)
and as JSON lines (``--alerts FILE``). It shows what it sees while it runs and never raises
on a bad frame: the checker counts it. ``--log FILE`` records every frame through
:class:`protocols.recording.Recorder` (flushed every 0.5 s; a write error such as a full disk
stops the recording, not the monitor, and raises a ``recording_failed`` alert). SIGINT/SIGTERM
or ``--duration`` end it with exit 0.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import time
from collections.abc import Callable
from pathlib import Path
from types import FrameType
from typing import IO, Any

from ground_station.errors import GroundStationError
from ground_station.fdi import RoverSnapshot, WheelSnapshot
from ground_station.pipeline import MonitorPipeline, plain_counts
from ground_station.zenoh_out import snapshot_to_dict, state_word, wheel_health
from protocols.alerts import AlertKind, AlertRecord, AlertState, to_json
from protocols.keys import DEFAULT_ROVER_ID, check_rover_id
from protocols.motor import TABLE_I, NominalMotor

DEFAULT_MAVLINK = "udpout:127.0.0.1:14550"
#: publish health / MAVLink ticks / view refresh this often (wall seconds)
REPORT_PERIOD_S = 0.1
#: with no frame for this long, tick the loss watch from the receive clock
SILENCE_TICK_S = 0.1


class _Stop:
    def __init__(self) -> None:
        self.requested = False

    def __call__(self, signum: int, _frame: FrameType | None) -> None:
        self.requested = True


def add_arguments(parser: argparse.ArgumentParser, verb: str) -> None:
    from ground_station.motor_file import add_motor_argument
    from protocols.bus import add_bus_arguments
    from protocols.zenoh_config import MONITOR_PORT

    add_bus_arguments(parser)
    parser.add_argument("--rover", default=DEFAULT_ROVER_ID, help="rover id (default rover1)")
    add_motor_argument(parser)
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="stop after this many seconds (default: until SIGINT)")
    parser.add_argument("--alerts", default=None, metavar="FILE",
                        help="append one JSON line per alert transition ('-' for stdout)")
    parser.add_argument("--log", type=Path, default=None, metavar="FILE",
                        help="record every received frame (python-can format by extension: "
                             ".log .asc .blf .csv .trc; flushed every 0.5 s); "
                             "replaying it gives the same alerts")
    parser.add_argument("--mavlink", action="append", default=None, metavar="URL",
                        help=f"MAVLink 2 output (repeatable; default {DEFAULT_MAVLINK}; "
                             "'none' for no MAVLink)")
    parser.add_argument("--mavlink-sysid", type=int, default=1, metavar="ID",
                        help="MAVLink system id of the rover (default 1)")
    parser.add_argument("--mavlink-key", default=None, metavar="FILE",
                        help="sign MAVLink 2 frames with this key (32 raw bytes or 64 hex)")
    parser.add_argument("--mavlink-allow-remote", action="store_true",
                        help="allow a non-loopback MAVLink destination")
    parser.add_argument("--zenoh-port", type=int, default=MONITOR_PORT,
                        help=f"zenoh listen port on 127.0.0.1 for subscribers "
                             f"(default {MONITOR_PORT}); 0 for no zenoh")
    parser.add_argument("--zenoh-users", type=Path, default=None, metavar="FILE",
                        help="require zenoh user/password authentication: a file of "
                             "user:password lines that may connect")
    parser.add_argument("--foxglove", type=int, nargs="?", const=8765, default=None,
                        metavar="PORT", help="serve the decoded signals, detector internals "
                        "and alerts to Foxglove on ws://127.0.0.1:PORT (default 8765)")
    parser.add_argument("--mcap", type=Path, default=None, metavar="FILE",
                        help="record the same Foxglove channels to an MCAP file")
    parser.add_argument("--source", choices=("rover", "dronecan"), default="rover",
                        help="rover: the rover's own MotorTelemetry frames (default); dronecan: "
                             "DroneCAN esc.Status (default bus ff11::726f:7665:7268:6463; needs "
                             "rover-hil[dronecan])")
    parser.add_argument("--rover-file", type=Path, default=None, metavar="FILE",
                        help="TOML file with a [rover] table: gear_ratio, esc_index, "
                             "esc_quantities (DroneCAN)")
    parser.add_argument("--quiet", action="store_true", help="no live view or status line")
    from ground_station.fleet import add_fleet_monitor_arguments

    add_fleet_monitor_arguments(parser)


def _pm(value: float | None, sigma: float | None, spec: str) -> str:
    """``value +- sigma`` for the live view, ``-`` when unknown."""
    if value is None:
        return "-"
    return f"{value:{spec}}" if sigma is None else f"{value:{spec}}+-{sigma:{spec}}"


def _delta_cell(w: WheelSnapshot) -> str:
    """The short's delta as it moves, with its uncertainty and pattern."""
    text = _pm(w.ratio, w.ratio_sigma, ".2f")
    if w.pattern == "intermittent" and w.duty is not None:
        text += f" (intermittent {w.duty:.0%})"
    return text


class AlertSinks:
    """Where alert records go: JSON lines, zenoh, MAVLink. Close is idempotent."""

    def __init__(self, args: argparse.Namespace, state: Callable[[], dict[str, Any]],
                 motor: NominalMotor = TABLE_I) -> None:
        self._closed = False
        self.file: IO[str] | None = None
        self._own_file = False
        self.zenoh: Any = None
        self.mavlink: list[tuple[Any, Any]] = []
        try:
            if args.alerts == "-":
                self.file = sys.stdout
            elif args.alerts:
                self.file = open(args.alerts, "a", encoding="utf-8")  # noqa: SIM115
                self._own_file = True
            if args.zenoh_port:
                from ground_station.zenoh_out import ZenohPublisher
                from protocols.zenoh_config import loopback_config

                self.zenoh = ZenohPublisher(
                    args.rover,
                    loopback_config(listen_port=args.zenoh_port,
                                    usrpwd_dictionary_file=args.zenoh_users),
                    state_provider=state)
            urls = args.mavlink if args.mavlink else [DEFAULT_MAVLINK]
            for url in urls:
                if url in ("", "none"):
                    continue
                from ground_station.mavlink_out import (
                    MavlinkOutput,
                    MavlinkReporter,
                    reporter_config,
                )

                out = MavlinkOutput(url, system_id=args.mavlink_sysid,
                                    signing_key_file=args.mavlink_key,
                                    allow_remote=args.mavlink_allow_remote)
                self.mavlink.append((out, MavlinkReporter(out.mav, reporter_config(motor))))
        except Exception:
            self.close()
            raise

    def alert(self, record: AlertRecord) -> None:
        if self.file is not None:
            try:
                self.file.write(to_json(record) + "\n")
                self.file.flush()
            except OSError as exc:  # e.g. a full disk: the other sinks and detection go on
                print(f"warning: --alerts file stopped: {exc.strerror or exc}", file=sys.stderr)
                broken, self.file = self.file, None
                if self._own_file:
                    try:
                        broken.close()
                    except OSError:
                        pass
        if self.zenoh is not None:
            self.zenoh.publish_alert(record)
        for out, rep in self.mavlink:
            out.send(rep.on_alert(record))

    def report(self, now_mono_s: float, snap: RoverSnapshot) -> None:
        if self.zenoh is not None:
            for w in snap.wheels:
                if w.frames:
                    self.zenoh.publish_health(w.wheel, wheel_health(w))
            self.zenoh.poll()
        if self.mavlink:
            from ground_station.mavlink_reporter import wheel_reports

            reports = wheel_reports(snap)
            for out, rep in self.mavlink:
                out.send(rep.tick(now_mono_s, reports))

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self.file is not None and self._own_file:
            self.file.close()
        if self.zenoh is not None:
            self.zenoh.close()
        for out, _ in self.mavlink:
            out.close()


def _check(args: argparse.Namespace) -> None:
    from protocols.recording import RecordingError, check_live_suffix

    check_rover_id(args.rover)
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise GroundStationError(f"--duration must be > 0, got {args.duration}")
    if args.log is not None:
        try:
            check_live_suffix(args.log)
        except RecordingError as exc:
            raise GroundStationError(str(exc)) from None


def recording_failed(pipeline: MonitorPipeline, failure: Any, t_s: float) -> AlertRecord:
    """The ``recording_failed`` alert of a recording that stopped (detection goes on)."""
    return AlertRecord(rover=pipeline.rover_id, wheel=None, kind=AlertKind.RECORDING_FAILED,
                       state=AlertState.CONFIRMED, model=None, ratio=None, t=t_s,
                       detail=failure.message(), seq=pipeline.fdi.sequence.take())


def run(args: argparse.Namespace) -> int:
    if args.origin == "zenoh":
        from ground_station.fleet import run_fleet

        return run_fleet(args)
    from protocols.bus import ReceiveStats, open_bus, recv_safe
    from protocols.recording import Recorder

    _check(args)
    from ground_station.motor_file import fdi_config

    pipeline = MonitorPipeline(args.rover, fdi_config(args.motor))
    foxglove: Any = None
    if args.foxglove is not None or args.mcap is not None:
        from ground_station.foxglove_out import FoxgloveSink

        foxglove = FoxgloveSink(args.rover, mcap_path=args.mcap, port=args.foxglove)
        pipeline.observers.append(foxglove)
    dronecan = _dronecan_source(args, pipeline) if args.source == "dronecan" else None
    if dronecan is not None and foxglove is not None:
        foxglove.adapter.temperature_c = dronecan.temperature_c  # esc.Status carries it
    stop = _Stop()
    old = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    bus = None
    recorder: Recorder | None = None
    sinks: AlertSinks | None = None
    where = " ".join(str(x) for x in (args.interface, args.channel) if x) or "the bus"
    view = _View(args.quiet, where)
    stats = ReceiveStats()
    try:
        sinks = AlertSinks(args, lambda: snapshot_to_dict(pipeline.fdi.snapshot()),
                           pipeline.fdi.config.detector.motor)
        bus = open_bus(args)
        if args.log is not None:
            recorder = Recorder(args.log)
        t_end = math.inf if args.duration is None else time.monotonic() + args.duration
        next_report = 0.0
        last_rx = time.time()
        last_stamp = -math.inf
        while not stop.requested and time.monotonic() < t_end:
            msg = recv_safe(bus, 0.02, stats)
            records: list[AlertRecord] = []
            if msg is not None:
                last_rx = time.time()
                # Never backwards (a .log writer would clamp it so): the recording then
                # holds exactly the timestamps the pipeline used.
                if msg.timestamp < last_stamp:
                    msg.timestamp = last_stamp
                last_stamp = msg.timestamp
                failure = recorder.write(msg) if recorder is not None else None
                if dronecan is not None:
                    records = dronecan.on_frame(
                        msg.timestamp, msg.arbitration_id, msg.data,
                        is_extended_id=msg.is_extended_id, is_remote_frame=msg.is_remote_frame,
                        is_error_frame=msg.is_error_frame)
                else:
                    records = pipeline.on_message(msg)
            else:
                failure = recorder.poll() if recorder is not None else None
                if time.time() - last_rx > SILENCE_TICK_S:
                    records = pipeline.tick(time.time())
            if failure is not None:
                print(f"warning: {failure.message()}", file=sys.stderr, flush=True)
                t_fail = pipeline.last_frame_t_s
                records.append(recording_failed(
                    pipeline, failure, t_fail if t_fail is not None else time.time()))
            for record in records:
                sinks.alert(record)
                if view.t0_s is None:
                    view.t0_s = pipeline.first_frame_t_s
                view.alert(record)
            now = time.monotonic()
            if now >= next_report:
                next_report = now + REPORT_PERIOD_S
                snap = pipeline.fdi.snapshot()
                sinks.report(now, snap)
                view.update(snap, pipeline, stats)
    finally:
        view.close()
        if recorder is not None:
            failure = recorder.close()
            if failure is not None:
                print(f"warning: {failure.message()}", file=sys.stderr)
        if bus is not None:
            bus.shutdown()
        if sinks is not None:
            sinks.close()
        if foxglove is not None:
            foxglove.close()
        for s, handler in old.items():
            signal.signal(s, handler)
    if not args.quiet:
        print(_summary(pipeline, stats), file=sys.stderr)
        if dronecan is not None:
            for name, counts in dronecan.summary_rows():
                print(f"  {name}: " + " ".join(f"{k}={v}" for k, v in counts.items()),
                      file=sys.stderr)
    return 0


def _dronecan_source(args: argparse.Namespace, pipeline: MonitorPipeline) -> Any:
    """The DroneCAN adapter; its bus defaults to the DroneCAN group, not the rover's."""
    from ground_station.dronecan_in import DronecanSource
    from protocols.dronecan import DRONECAN_CHANNEL, RoverDronecan, parse_rover_file

    if args.channel is None and args.interface == "udp_multicast":
        args.channel = DRONECAN_CHANNEL
    rover = RoverDronecan()
    if args.rover_file is not None:
        try:
            rover = parse_rover_file(args.rover_file.read_text(encoding="utf-8"))
        except OSError as exc:
            raise GroundStationError(f"cannot read {args.rover_file}: {exc.strerror}") from None
    return DronecanSource(pipeline, rover)


def _summary(pipeline: MonitorPipeline, stats: Any) -> str:
    parts = [f"{pipeline.counts.frames} frames, {pipeline.counts.alerts} alert transitions"]
    malformed = getattr(stats, "malformed", 0)
    if malformed:
        parts.append(f"{malformed} malformed datagrams")
    for name, counts in pipeline.summary_rows():
        parts.append(f"{name}: " + plain_counts(counts))
    return "; ".join(parts)


class _View:
    """The live view: a rich table on a terminal, a line every few seconds otherwise."""

    def __init__(self, quiet: bool, where: str = "the bus") -> None:
        self.quiet = quiet
        self.where = where
        self.live: Any = None
        self._last_line = 0.0
        self._recent: list[str] = []
        self._said_waiting = False
        #: Human output counts time from the first frame; JSON keeps the frames' own times.
        self.t0_s: float | None = None
        if quiet:
            return
        from ground_station.live_view import start_live

        self.console, self.live = start_live(8)

    def alert(self, record: AlertRecord) -> None:
        if self.quiet:
            return
        t0 = self.t0_s if self.t0_s is not None else record.t
        line = f"+{record.t - t0:.3f} s  {record.headline()}"
        self._recent = (self._recent + [line])[-6:]
        if self.live is None:
            print(f"alert: {line}", file=sys.stderr, flush=True)

    def update(self, snap: RoverSnapshot, pipeline: MonitorPipeline, stats: Any) -> None:
        if self.quiet:
            return
        if pipeline.counts.frames == 0 and not self._said_waiting:
            self._said_waiting = True
            print(f"monitor: waiting for telemetry on {self.where} ...", file=sys.stderr,
                  flush=True)
        if self.live is not None:
            self.live.update(self._table(snap, pipeline))
            return
        now = time.monotonic()
        if now - self._last_line >= 5.0:
            self._last_line = now
            cells = "  ".join(f"W{w.wheel} {_fmt(w.current_a, '.3f')}A {state_word(w)}"
                              for w in snap.wheels)
            print(f"monitor: {pipeline.counts.frames} frames | {cells}", file=sys.stderr,
                  flush=True)

    def _table(self, snap: RoverSnapshot, pipeline: MonitorPipeline) -> Any:
        from rich.console import Group
        from rich.table import Table

        title = (f"rover-hil monitor: {snap.rover}, {pipeline.counts.frames} frames"
                 if pipeline.counts.frames else
                 f"rover-hil monitor: {snap.rover}, waiting for telemetry on {self.where}")
        table = Table(title=title)
        for col in ("wheel", "current A", "speed rad/s", "voltage V", "residual V",
                    "statistic", "R ohm", "Ke V s/rad", "state", "model", "delta"):
            table.add_column(col, justify="right")
        for w in snap.wheels:
            table.add_row(str(w.wheel), _fmt(w.current_a, ".3f"), _fmt(w.speed_rad_s, ".2f"),
                          _fmt(w.voltage_v, ".2f"), _fmt(w.residual_v, "+.3f"),
                          _fmt(w.statistic, ".1f"),
                          _pm(w.resistance_ohm, w.resistance_sigma_ohm, ".2f"),
                          _pm(w.emf_constant_v_s_rad, w.emf_sigma_v_s_rad, ".3f"),
                          state_word(w), "-" if w.model is None else w.model.value,
                          _delta_cell(w))
        return Group(table, *self._recent)

    def close(self) -> None:
        if self.live is not None:
            self.live.stop()
            self.live = None


def _fmt(value: float | None, spec: str) -> str:
    return "-" if value is None else format(value, spec)


__all__ = ["add_arguments", "recording_failed", "run", "snapshot_to_dict", "wheel_health"]
