"""``rover-hil emulate``: the flight-side process.

Runs the rover twin (:class:`emulator.runtime.EmulatorCore`) paced against the wall clock
(``--speed X`` runs X times faster; ``--speed 0`` as fast as it can), sends every frame on a
python-can bus (default: loopback ``udp_multicast``), records them with ``--log FILE`` in any
python-can format chosen by extension, and takes fault injection while it runs over zenoh
(``rover-hil inject/clear/status``) and, when enabled, MAVLink ``MAV_CMD_INJECT_FAILURE``.
SIGINT and SIGTERM stop it cleanly: the log is flushed and closed, the exit code is 0.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import time
from pathlib import Path
from types import FrameType
from typing import Any

import numpy as np

from emulator.errors import EmulatorError, ParameterError
from emulator.faults import Fault, ShortCircuitFault, fault_from_mapping, parse_fault_spec
from emulator.mission import resolve_mission
from emulator.runtime import EmulatorCore, OutFrame, check_rate
from emulator.sensors import SensorNoise
from emulator.sim import RoverSim
from protocols.keys import DEFAULT_ROVER_ID, check_rover_id

DEFAULT_MISSION = "patrol"
LOG_SUFFIXES = (".log", ".asc", ".blf", ".csv", ".mf4", ".trc", ".txt")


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
                             "(.log .asc .blf .csv .mf4 .trc)")
    parser.add_argument("--zenoh-port", type=int, default=EMULATOR_PORT,
                        help=f"port of the zenoh control endpoint on 127.0.0.1 "
                             f"(default {EMULATOR_PORT})")
    parser.add_argument("--zenoh-users", type=Path, default=None, metavar="FILE",
                        help="require zenoh user/password authentication: a file of "
                             "user:password lines that may connect")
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


def _faults(args: argparse.Namespace) -> list[Fault]:
    faults = [parse_fault_spec(spec) for spec in args.fault]
    if args.scenario is not None:
        try:
            data = json.loads(args.scenario.read_text())
        except OSError as exc:
            raise EmulatorError(f"cannot read scenario {args.scenario}: {exc.strerror}") from None
        except ValueError as exc:
            raise ParameterError(f"scenario {args.scenario} is not JSON: {exc}") from None
        entries = data.get("faults") if isinstance(data, dict) else data
        if not isinstance(entries, list):
            raise ParameterError(f"scenario {args.scenario}: expected a list of faults")
        for k, entry in enumerate(entries):
            if not isinstance(entry, dict):
                raise ParameterError(f"scenario {args.scenario}: fault {k} is not an object")
            try:
                faults.append(fault_from_mapping(entry))
            except ParameterError as exc:
                raise ParameterError(f"scenario {args.scenario}: fault {k}: {exc}") from None
    return faults


def _check(args: argparse.Namespace) -> None:
    check_rover_id(args.rover)
    check_rate(args.rate)
    if not (math.isfinite(args.speed) and args.speed >= 0):
        raise ParameterError(f"--speed must be >= 0, got {args.speed}")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ParameterError(f"--duration must be > 0, got {args.duration}")
    if args.log is not None and args.log.suffix.lower() not in LOG_SUFFIXES:
        raise ParameterError(f"--log: unknown format {args.log.suffix!r}; "
                             f"use one of {' '.join(LOG_SUFFIXES)}")
    if args.mavlink_inject and args.mavlink_key is None and not args.mavlink_insecure:
        raise ParameterError("--mavlink-inject needs --mavlink-key (or --mavlink-insecure)")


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
        import can

        from protocols.bus import open_bus

        self.bus = open_bus(args)
        self.writer: Any = None
        if args.log is not None:
            args.log.parent.mkdir(parents=True, exist_ok=True)
            try:
                self.writer = can.Logger(str(args.log))
            except Exception as exc:
                self.bus.shutdown()
                raise EmulatorError(f"cannot record to {args.log}: {exc}") from None
        self.sent = 0
        self.send_errors = 0
        self._closed = False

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
            if self.writer is not None:
                self.writer.on_message_received(msg)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            if self.writer is not None:
                self.writer.stop()
        finally:
            self.bus.shutdown()


def run(args: argparse.Namespace) -> int:
    _check(args)
    core = build_core(args)
    stop = _Stop()
    old = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    outputs = _Outputs(args)
    control = None
    mav_inject = None
    dronecan = None
    try:
        if args.dronecan is not None:
            dronecan = _open_dronecan(args)
        if not args.no_control:
            from emulator.control_server import ControlServer
            from protocols.zenoh_config import loopback_config

            config = loopback_config(listen_port=args.zenoh_port,
                                     usrpwd_dictionary_file=args.zenoh_users)
            control = ControlServer(args.rover, config)
        if args.mavlink_inject:
            mav_inject = _open_mavlink_inject(args)
        _loop(args, core, outputs, control, mav_inject, stop, dronecan)
    finally:
        core.stopping = True
        if dronecan is not None:
            dronecan.close()
        if control is not None:
            control.close()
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
    return 0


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
        if dronecan is not None:
            dronecan.publish(core, frames, time.time())
        if control is not None:
            control.poll(core.handle)
        if mav_inject is not None:
            mav_inject.poll(lambda w, m, r: _mav_handle(core, w, m, r))
        now = time.monotonic()
        if not args.quiet and now - last_status >= 0.5:
            last_status = now
            _status_line(core, outputs)


def _mav_handle(core: EmulatorCore, wheel: int, model: Any, ratio: float | None
                ) -> tuple[bool, str]:
    try:
        if model is None:
            core.sim.clear_faults(None if wheel == 0 else wheel)
            return True, f"cleared {'all wheels' if wheel == 0 else f'wheel {wheel}'}"
        wheels = (1, 2, 3, 4) if wheel == 0 else (wheel,)
        for w in wheels:
            core.inject(w, str(getattr(model, "value", model)), float(ratio or 0.0))
        return True, f"injected model {getattr(model, 'value', model)} ratio {ratio or 0.0:.3f}"
    except ParameterError as exc:
        return False, str(exc)


def _status_line(core: EmulatorCore, outputs: _Outputs) -> None:
    sim = core.sim
    faults = ", ".join(f"W{f.wheel} {f.model.value} {f.ratio_at(core.t_s):.2f}"
                       if isinstance(f, ShortCircuitFault) else f"W{f.wheel} other"
                       for f in sim.faults) or "none"
    currents = " ".join(f"{i:5.3f}" for i in sim.current_a)
    line = (f"\rt={core.t_s:7.2f} s  x={sim.x_m:6.2f} y={sim.y_m:5.2f}  I[A]={currents}  "
            f"faults: {faults}  sent {outputs.sent}")
    print(line, end="", file=sys.stderr, flush=True)
