"""``rover-hil emulate``: the flight-side process.

Runs the rover twin (:class:`emulator.runtime.EmulatorCore`) paced against the wall clock
(``--speed X`` runs X times faster; ``--speed 0`` as fast as it can), sends every frame on a
python-can bus (default: loopback ``udp_multicast``), records them with ``--log FILE``
(:class:`protocols.recording.Recorder`: flushed every 0.5 s, so a killed emulator loses at most
that; a write error stops the recording, never the emulator), and takes fault injection
while it runs over zenoh (``rover-hil inject/clear/status``) and, when enabled, MAVLink
``MAV_CMD_INJECT_FAILURE``; both go through :meth:`EmulatorCore.handle`. SIGINT and SIGTERM
stop it cleanly: the log is flushed and closed, the exit code is 0.

The zenoh control channel is closed by default: the emulator makes a random credential for
the session (:func:`protocols.zenoh_config.create_session_credentials`), which ``rover-hil
inject/clear/status`` of the same user find on their own, and removes it on exit.
``--zenoh-users FILE`` names the accepted users instead; ``--zenoh-insecure`` opens the channel
to every local account, and says so. Key and users files others may read are refused.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import time
from pathlib import Path
from types import FrameType
from typing import Any

import numpy as np

from emulator.errors import EmulatorError, ParameterError
from emulator.faults import (
    MAX_SCENARIO_BYTES,
    MAX_SCENARIO_FAULTS,
    Fault,
    ShortCircuitFault,
    faults_from_scenario,
    parse_fault_spec,
)
from emulator.mission import resolve_mission
from emulator.runtime import EmulatorCore, OutFrame, check_rate
from emulator.sensors import SensorNoise
from emulator.sim import RoverSim
from protocols.keys import DEFAULT_ROVER_ID, check_rover_id

DEFAULT_MISSION = "patrol"


class _Stop:
    """Set by SIGINT/SIGTERM; the main loop checks it every iteration."""

    def __init__(self) -> None:
        self.requested = False
        self.signal_name = ""

    def __call__(self, signum: int, _frame: FrameType | None) -> None:
        self.requested = True
        self.signal_name = signal.Signals(signum).name


def add_arguments(parser: argparse.ArgumentParser, verb: str) -> None:
    from protocols.bus import add_bus_arguments
    from protocols.zenoh_config import EMULATOR_PORT

    add_bus_arguments(parser)
    parser.add_argument("--rover", default=DEFAULT_ROVER_ID, help="rover id (default rover1)")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="simulated seconds to run (default: until stopped)")
    parser.add_argument("--speed", type=float, default=1.0, metavar="X",
                        help="times real time (default 1; 0 = as fast as possible)")
    parser.add_argument("--rate", type=float, default=100.0, metavar="HZ",
                        help="MotorTelemetry frames per wheel per second, 10-1000 (default 100)")
    parser.add_argument("--mission", default=DEFAULT_MISSION, metavar="FILE|NAME",
                        help="waypoint mission: a JSON file or a built-in name "
                             "(patrol, paper_straight, square, zigzag; default patrol)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--noise-current", type=float, default=0.005, metavar="A",
                        help="current sensor noise, standard deviation (default 0.005 A)")
    parser.add_argument("--noise-speed", type=float, default=0.05, metavar="RAD_S",
                        help="speed sensor noise, standard deviation (default 0.05 rad/s)")
    parser.add_argument("--noise-voltage", type=float, default=0.01, metavar="V",
                        help="voltage sensor noise, standard deviation (default 0.01 V)")
    parser.add_argument("--fault", action="append", default=[], metavar="SPEC",
                        help="scheduled fault, e.g. wheel=2,model=B,ratio=0.3,at=5,ramp=0 "
                             "(repeatable)")
    parser.add_argument("--scenario", type=Path, default=None, metavar="FILE",
                        help='JSON file: {"faults": [{"wheel": 2, "model": "B", "ratio": 0.3, '
                             '"at": 5}, ...]}')
    parser.add_argument("--log", type=Path, default=None, metavar="FILE",
                        help="record every frame sent; format by extension "
                             "(.log .asc .blf .csv .trc; flushed every 0.5 s)")
    parser.add_argument("--zenoh-port", type=int, default=EMULATOR_PORT,
                        help=f"port of the zenoh control endpoint on 127.0.0.1 "
                             f"(default {EMULATOR_PORT})")
    parser.add_argument("--zenoh-users", type=Path, default=None, metavar="FILE",
                        help="accept these zenoh users: a file of user:password lines (mode "
                             "600) instead of the session credential made at start")
    parser.add_argument("--zenoh-insecure", action="store_true",
                        help="accept fault injection from every local account (no "
                             "credential; unsafe on a shared machine)")
    parser.add_argument("--no-control", action="store_true",
                        help="no zenoh control channel (scheduled faults only)")
    parser.add_argument("--mavlink-inject", default=None, metavar="URL",
                        help="also accept MAV_CMD_INJECT_FAILURE on this udpin URL, "
                             "e.g. udpin:127.0.0.1:14560 (needs --mavlink-key)")
    parser.add_argument("--mavlink-key", type=Path, default=None, metavar="FILE",
                        help="MAVLink 2 signing key file for --mavlink-inject")
    parser.add_argument("--mavlink-insecure", action="store_true",
                        help="accept unsigned MAV_CMD_INJECT_FAILURE (unsafe)")
    parser.add_argument("--dronecan", nargs="?", const="", default=None, metavar="GROUP",
                        help="also publish each wheel as DroneCAN esc.Status on a bus of its "
                             "own: udp_multicast GROUP (default ff11::726f:7665:7268:6463, "
                             "hop limit 0); needs rover-hil[dronecan]")
    parser.add_argument("--dronecan-bus-kwargs", nargs="+", default=[], metavar="K=V",
                        help="extra python-can arguments of the DroneCAN bus, e.g. port=43200")
    parser.add_argument("--rover-file", type=Path, default=None, metavar="FILE",
                        help="TOML file with a [rover] table: gear_ratio, esc_index, "
                             "esc_quantities, bus_voltage_v, node_id (DroneCAN)")
    parser.add_argument("--quiet", action="store_true", help="no status line")
    from emulator.fleet_emulate import add_fleet_emulate_arguments

    add_fleet_emulate_arguments(parser)


def read_scenario(path: Path) -> list[Fault]:
    """The faults of a scenario file, read at most :data:`MAX_SCENARIO_BYTES` of it."""
    try:
        with open(path, "rb") as f:
            raw = f.read(MAX_SCENARIO_BYTES + 1)
    except OSError as exc:
        raise EmulatorError(f"cannot read scenario {path}: {exc.strerror or exc}") from None
    if len(raw) > MAX_SCENARIO_BYTES:
        raise ParameterError(f"scenario {path} is larger than {MAX_SCENARIO_BYTES // 1024} KiB")
    try:
        data = json.loads(raw)
    except (ValueError, RecursionError) as exc:
        raise ParameterError(f"scenario {path} is not JSON: {exc}") from None
    return faults_from_scenario(data, f"scenario {path}")


def _faults(args: argparse.Namespace) -> list[Fault]:
    if len(args.fault) > MAX_SCENARIO_FAULTS:
        raise ParameterError(f"at most {MAX_SCENARIO_FAULTS} --fault options")
    faults = []
    for spec in args.fault:
        try:
            faults.append(parse_fault_spec(spec))
        except ParameterError as exc:
            raise ParameterError(f"--fault {spec}: {exc}") from None
    if args.scenario is not None:
        faults.extend(read_scenario(args.scenario))
        if len(faults) > MAX_SCENARIO_FAULTS:
            raise ParameterError(f"{len(faults)} faults in all, at most {MAX_SCENARIO_FAULTS}")
    return faults


def _check(args: argparse.Namespace) -> None:
    check_rover_id(args.rover)
    try:
        check_rate(args.rate)
    except ParameterError as exc:
        raise ParameterError(f"--{exc}") from None
    if not (math.isfinite(args.speed) and args.speed >= 0):
        raise ParameterError(f"--speed must be >= 0, got {args.speed}")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ParameterError(f"--duration must be > 0, got {args.duration}")
    if args.log is not None:
        from protocols.recording import RecordingError, check_live_suffix

        try:
            check_live_suffix(args.log)
        except RecordingError as exc:
            raise ParameterError(str(exc)) from None
    if args.mavlink_inject and args.mavlink_key is None and not args.mavlink_insecure:
        raise ParameterError("--mavlink-inject needs --mavlink-key (or --mavlink-insecure)")
    for flag in ("mavlink_key", "mavlink_insecure"):
        if getattr(args, flag) and not args.mavlink_inject:
            raise ParameterError(f"--{flag.replace('_', '-')} needs --mavlink-inject URL")
    if args.zenoh_users is not None and args.zenoh_insecure:
        raise ParameterError("give --zenoh-users or --zenoh-insecure, not both")
    if args.no_control and (args.zenoh_users is not None or args.zenoh_insecure):
        raise ParameterError("--no-control opens no zenoh channel: drop --zenoh-users and "
                             "--zenoh-insecure")
    if args.zenoh_users is not None:
        from protocols.private_files import check_private_file

        check_private_file(args.zenoh_users, "zenoh users file")


def build_core(args: argparse.Namespace) -> EmulatorCore:
    """The simulated rover described by the command line (pure: no bus, no clock)."""
    noise = SensorNoise(args.noise_current, args.noise_speed, args.noise_voltage)
    mission = resolve_mission(args.mission)
    seeds = np.random.SeedSequence(args.seed).spawn(2)
    sim = RoverSim(mission=mission, faults=_faults(args), rng=np.random.default_rng(seeds[0]))
    return EmulatorCore(sim, args.rover, rate_hz=args.rate, noise=noise,
                        rng=np.random.default_rng(seeds[1]), realtime=args.speed > 0)


class _Outputs:
    """The bus and the optional log writer, closed in the right order exactly once."""

    def __init__(self, args: argparse.Namespace) -> None:
        from protocols.bus import open_bus
        from protocols.recording import Recorder, RecordingError

        self.bus = open_bus(args)
        self.recorder: Recorder | None = None
        if args.log is not None:
            try:
                self.recorder = Recorder(args.log)
            except RecordingError as exc:
                self.bus.shutdown()
                raise EmulatorError(str(exc)) from None
        self.sent = 0
        self.send_errors = 0
        #: frames read back from the bus and discarded (our own, on udp_multicast)
        self.drained = 0
        self._drain_sock = _raw_socket(self.bus)
        self._closed = False

    def drain(self, limit: int = 100_000) -> int:
        """Discard what the bus received (the emulator reads nothing from it), so the kernel
        buffer never overflows. udp_multicast delivers every sender's frames back to it; there
        the datagrams are read raw, without decoding. Returns the number discarded."""
        import socket

        done = 0
        if self._drain_sock is not None:
            while done < limit:
                try:
                    self._drain_sock.recv(65535, socket.MSG_DONTWAIT)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    break
                done += 1
        else:
            while done < limit:
                try:
                    if self.bus.recv(timeout=0) is None:
                        break
                except Exception:  # a malformed frame: discarded as well
                    pass
                done += 1
        self.drained += done
        return done

    def send(self, frames: list[OutFrame], t0_wall: float, speed: float) -> None:
        from protocols.bus import frame_message

        for f in frames:
            stamp = t0_wall + (f.t_s / speed if speed > 0 else f.t_s)
            msg = frame_message(f.arbitration_id, f.data, timestamp_s=stamp)
            msg.is_rx = False  # logs mark the emulator's own frames as transmitted
            try:
                self.bus.send(msg)
                self.sent += 1
            except Exception:
                self.send_errors += 1
                continue
            if self.recorder is not None:
                self._warn(self.recorder.write(msg))
        if self.recorder is not None and not frames:
            self._warn(self.recorder.poll())

    @staticmethod
    def _warn(failure: Any) -> None:
        if failure is not None:
            print(f"\nwarning: {failure.message()}", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            if self.recorder is not None:
                self._warn(self.recorder.close())
        finally:
            if self._drain_sock is not None:
                self._drain_sock.close()
            self.bus.shutdown()


def _raw_socket(bus: Any) -> Any:
    """A duplicate of a udp_multicast bus's socket, for draining; ``None`` for other buses."""
    import socket

    if type(bus).__name__ != "UdpMulticastBus":
        return None
    try:
        return socket.socket(fileno=os.dup(bus.fileno()))
    except (OSError, NotImplementedError):
        return None


def run(args: argparse.Namespace) -> int:
    from emulator.fleet_emulate import run_fleet_emulate, wants_fleet

    if wants_fleet(args):
        return run_fleet_emulate(args)
    _check(args)
    core = build_core(args)
    stop = _Stop()
    old = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    outputs = _Outputs(args)
    control = None
    mav_inject = None
    session_credential: Any = None
    dronecan = None
    try:
        if args.dronecan is not None:
            dronecan = _open_dronecan(args)
        if not args.no_control:
            control, session_credential = _open_control(args)
        if args.mavlink_inject:
            mav_inject = _open_mavlink_inject(args)
        _loop(args, core, outputs, control, mav_inject, stop, dronecan)
    finally:
        core.stopping = True
        if dronecan is not None:
            dronecan.close()
        if control is not None:
            control.close()
        if session_credential is not None:
            from protocols.zenoh_config import remove_session_credentials

            remove_session_credentials(*session_credential)
        if mav_inject is not None:
            mav_inject.close()
        outputs.close()
        for s, handler in old.items():
            signal.signal(s, handler)
    if not args.quiet:
        frames = sum(core.counters.motor.values())
        print(f"\nstopped{' on ' + stop.signal_name if stop.signal_name else ''} at "
              f"t={core.t_s:.2f} s: {frames} telemetry frames, {outputs.sent} frames sent"
              + (f", {outputs.send_errors} send errors" if outputs.send_errors else "")
              + (f", log {args.log}" if args.log else ""), file=sys.stderr)
        if mav_inject is not None:
            print(mavlink_summary(mav_inject.core.counters), file=sys.stderr)
    return 0


def mavlink_summary(counters: Any) -> str:
    """One line on the MAVLink injection endpoint's traffic (``InjectCounters``)."""
    dropped = ", ".join(f"{n} {v.value}" for v, n in sorted(counters.dropped.items(),
                                                           key=lambda kv: kv[0].name))
    return (f"MAVLink injection: {counters.datagrams} datagrams, {counters.commands} commands"
            f", {counters.garbage_datagrams} with garbage"
            + (f", dropped {dropped}" if dropped else "")
            + (f", {counters.handler_errors} handler errors" if counters.handler_errors else "")
            + (f" ({counters.warnings_suppressed} warnings not shown)"
               if counters.warnings_suppressed else ""))


def _open_control(args: argparse.Namespace) -> tuple[Any, Any]:
    """The zenoh control server and, unless told otherwise, its session credential."""
    from emulator.control_server import ControlServer
    from protocols.zenoh_config import (
        check_port,
        create_session_credentials,
        loopback_config,
        remove_session_credentials,
        remove_stale_session_credentials,
    )

    port = check_port(args.zenoh_port)
    credential = None
    dictionary = args.zenoh_users
    if args.zenoh_users is None and not args.zenoh_insecure:
        credential = create_session_credentials(port)
        dictionary = credential[0]
    try:
        control = ControlServer(args.rover, loopback_config(listen_port=port,
                                                            usrpwd_dictionary_file=dictionary))
    except BaseException:
        if credential is not None:
            remove_session_credentials(*credential)
        raise
    if credential is None:  # we hold the port: a credential file for it is a dead one's
        remove_stale_session_credentials(port)
    if args.zenoh_insecure:
        print(f"warning: --zenoh-insecure: any local account can inject faults on "
              f"tcp/127.0.0.1:{port}", file=sys.stderr)
    elif credential is not None and not args.quiet:
        print(f"control: tcp/127.0.0.1:{port}, session credential {credential[0]}",
              file=sys.stderr)
    return control, credential


def _open_mavlink_inject(args: argparse.Namespace) -> Any:
    from emulator.mavlink_inject import MavlinkInjectServer

    return MavlinkInjectServer(args.mavlink_inject, key_file=args.mavlink_key,
                               allow_unsigned=args.mavlink_insecure)


def _open_dronecan(args: argparse.Namespace) -> Any:
    from emulator.dronecan_out import DronecanPublisher
    from protocols.bus import BusConfig, parse_bus_kwargs
    from protocols.dronecan import DRONECAN_CHANNEL, RoverDronecan, parse_rover_file

    rover = RoverDronecan()
    if args.rover_file is not None:
        try:
            rover = parse_rover_file(args.rover_file.read_text(encoding="utf-8"))
        except OSError as exc:
            raise EmulatorError(f"cannot read {args.rover_file}: {exc.strerror}") from None
    config = BusConfig(channel=args.dronecan or DRONECAN_CHANNEL,
                       bus_kwargs=tuple(parse_bus_kwargs(args.dronecan_bus_kwargs).items()))
    return DronecanPublisher(rover, config)


def _loop(args: argparse.Namespace, core: EmulatorCore, outputs: _Outputs, control: Any,
          mav_inject: Any, stop: _Stop, dronecan: Any = None) -> None:
    speed = float(args.speed)
    duration = args.duration if args.duration is not None else math.inf
    t0_wall = time.time()
    t0_mono = time.monotonic()
    last_status = 0.0
    printer = StatusPrinter(sys.stderr)
    chunk_s = 0.02  # as fast as possible: simulate this much per iteration
    while not stop.requested and core.t_s < duration - 1e-9:
        if speed > 0:
            target = min((time.monotonic() - t0_mono) * speed, duration)
            next_due = core.next_due_s()
            if target < next_due:
                time.sleep(min(0.01, max(0.0, (next_due - target) / speed)))
                target = min((time.monotonic() - t0_mono) * speed, duration)
            core.overrun = target - core.t_s > 0.25
        else:
            target = min(core.t_s + chunk_s, duration)
        frames = core.advance_to(target)
        outputs.send(frames, t0_wall, speed)
        outputs.drain()
        if dronecan is not None:
            dronecan.publish(core, frames, time.time())
        if control is not None:
            control.poll(core.handle)
        if mav_inject is not None:
            mav_inject.poll(core.handle)
        now = time.monotonic()
        if not args.quiet and now - last_status >= 0.5:
            last_status = now
            printer(status_line(core, outputs.sent))


def status_line(core: EmulatorCore, sent: int) -> str:
    """The one-line live status: time, position, currents, faults, frames sent."""
    sim = core.sim
    faults = ", ".join(f"W{f.wheel} {f.model.value} {f.ratio_at(core.t_s):.2f}"
                       if isinstance(f, ShortCircuitFault) else f"W{f.wheel} other"
                       for f in sim.faults) or "none"
    currents = " ".join(f"{i:5.3f}" for i in sim.current_a)
    return (f"t={core.t_s:7.2f} s  x={sim.x_m:6.2f} y={sim.y_m:5.2f}  I[A]={currents}  "
            f"faults: {faults}  sent {sent}")


class StatusPrinter:
    """Rewrites one terminal line in place: ``\\r`` + text + erase-to-end-of-line on a tty, or
    spaces over what is left of a longer previous line elsewhere (no stale characters)."""

    def __init__(self, stream: Any, is_tty: bool | None = None) -> None:
        self.stream = stream
        self.is_tty = bool(stream.isatty()) if is_tty is None else is_tty
        self._last_len = 0

    def __call__(self, text: str) -> None:
        if self.is_tty:
            out = f"\r{text}\x1b[K"
        else:
            out = "\r" + text.ljust(self._last_len)
        self._last_len = len(text)
        self.stream.write(out)
        self.stream.flush()

