"""``rover-hil emulate --uplink`` and ``--rovers N``: the emulator publishing on the fleet downlink.

``--uplink`` publishes the rover's frames on zenoh (``rover/<id>/can``, batches of
:mod:`protocols.downlink`) through :class:`~emulator.uplink.UplinkPublisher`, besides sending
them on the CAN bus as usual. ``--rovers N`` runs N rovers (``rover1`` ... ``roverN``) in this
process on the batch simulator (:class:`~emulator.fleet_runtime.FleetEmulatorCore`), each with
its own mission offset, seeds, uplink and control queryable; N > 1 publishes on zenoh only
(one CAN bus cannot carry N rovers with the same frame ids).

Frames on zenoh carry the **simulated** time anchored at the wall clock when the emulator
started (``t0 + t_sim``), so with ``--speed X`` the ground station still sees a rover at its
own pace. One zenoh session serves everything: by default a peer listening on
``tcp/127.0.0.1:<--zenoh-port>`` (the control queryables, as for one rover: ``rover-hil
inject --rover rover3 ...``) and connecting to the fleet monitor's ``tcp/127.0.0.1:7451``;
``--zenoh-mode client --zenoh-connect <router>`` joins a router instead.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from typing import Any

from emulator.errors import ParameterError
from emulator.fleet_runtime import DEFAULT_OFFSET_M, FleetEmulatorCore, rover_ids
from emulator.runtime import OutFrame
from protocols.downlink import Frame


def add_fleet_emulate_arguments(parser: argparse.ArgumentParser) -> None:
    from emulator.uplink import add_uplink_options
    from protocols.fleet_net import DEFAULT_MONITOR_ENDPOINT, add_fleet_arguments

    parser.add_argument("--uplink", action="store_true",
                        help="also publish the frames on zenoh, rover/<id>/can (batches)")
    parser.add_argument("--rovers", type=int, default=None, metavar="N",
                        help="simulate N rovers rover1..roverN in this process (implies "
                             "--uplink, no CAN bus)")
    parser.add_argument("--mission-offset", type=float, default=DEFAULT_OFFSET_M, metavar="M",
                        help=f"sideways offset between the rovers' missions "
                             f"(default {DEFAULT_OFFSET_M:g} m)")
    add_uplink_options(parser)
    add_fleet_arguments(parser, default_connect=(DEFAULT_MONITOR_ENDPOINT,), users_option=False)


def wants_fleet(args: argparse.Namespace) -> bool:
    """Whether ``emulate`` runs through this module."""
    return bool(getattr(args, "uplink", False) or getattr(args, "rovers", None) is not None)


def _net(args: argparse.Namespace) -> Any:
    from protocols.fleet_net import fleet_net_from_args
    from protocols.zenoh_config import endpoint

    if args.zenoh_listen is None and args.zenoh_mode != "client" and not args.no_control:
        args.zenoh_listen = [endpoint(args.zenoh_port)]
    return fleet_net_from_args(args)


def build_fleet_core(args: argparse.Namespace) -> FleetEmulatorCore:
    """The rovers of the command line (pure)."""
    from emulator.cli_emulate import _faults
    from emulator.mission import resolve_mission
    from emulator.sensors import SensorNoise

    single = args.rovers is None
    ids = [args.rover] if single else rover_ids(args.rovers, args.rover.rstrip("0123456789")
                                                or "rover")
    faults: list[list[Any]] = [[] for _ in ids]
    faults[0] = _faults(args)  # --fault/--scenario: the first rover
    return FleetEmulatorCore(ids, resolve_mission(args.mission), seed=args.seed,
                             rate_hz=args.rate,
                             noise=SensorNoise(args.noise_current, args.noise_speed,
                                               args.noise_voltage),
                             offset_m=0.0 if single else args.mission_offset, faults=faults,
                             realtime=args.speed > 0)


def run_fleet_emulate(args: argparse.Namespace) -> int:
    from emulator.cli_emulate import _check, _Outputs, _Stop
    from emulator.control_server import ControlServer
    from emulator.uplink import UplinkPublisher, check_uplink_args
    from protocols.fleet_net import open_fleet_session

    _check(args)
    check_uplink_args(args)
    if args.mavlink_inject:
        raise ParameterError("--mavlink-inject is not available with --uplink or --rovers")
    if args.rovers is not None and args.log is not None:
        raise ParameterError("--log records one CAN bus; not with --rovers")
    if not (math.isfinite(args.mission_offset) and args.mission_offset >= 0):
        raise ParameterError(f"--mission-offset must be >= 0, got {args.mission_offset}")
    core = build_fleet_core(args)
    import signal

    stop = _Stop()
    old = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    session = None
    outputs = None
    uplinks: list[UplinkPublisher] = []
    controls: list[ControlServer] = []
    try:
        session = open_fleet_session(_net(args), "the emulator's zenoh session")
        for k, rover_id in enumerate(core.ids):
            uplinks.append(UplinkPublisher(rover_id, session, link=args.link,
                                           seed=args.link_seed + k,
                                           period_s=args.batch_ms / 1e3,
                                           max_frames=args.batch_frames))
            if not args.no_control:
                controls.append(ControlServer(rover_id, session=session))
        if args.rovers is None:
            outputs = _Outputs(args)
        _loop(args, core, uplinks, controls, outputs, stop)
    finally:
        core.set_stopping(True)
        for c in controls:
            c.close()
        for u in uplinks:
            u.close()
        if outputs is not None:
            outputs.close()
        if session is not None:
            session.close()
        for s, handler in old.items():
            signal.signal(s, handler)
    if not args.quiet:
        batches = sum(u.counts.batches for u in uplinks)
        frames = sum(u.counts.frames for u in uplinks)
        dropped = sum(u.counts.dropped_batches for u in uplinks)
        print(f"\nstopped at t={core.t_s:.2f} s: {len(uplinks)} rovers, {frames} frames in "
              f"{batches} batches on zenoh" + (f", {dropped} batches dropped for the link rate"
                                               if dropped else "")
              + (f", {outputs.sent} frames on the bus" if outputs is not None else ""),
              file=sys.stderr)
    return 0


def _loop(args: argparse.Namespace, core: FleetEmulatorCore, uplinks: list[Any],
          controls: list[Any], outputs: Any, stop: Any) -> None:
    speed = float(args.speed)
    duration = args.duration if args.duration is not None else math.inf
    t0_wall = time.time()
    t0_mono = time.monotonic()
    last_status = 0.0
    while not stop.requested and core.t_s < duration - 1e-9:
        if speed > 0:
            target = min((time.monotonic() - t0_mono) * speed, duration)
            next_due = core.next_due_s()
            if target < next_due:
                time.sleep(min(0.005, max(0.0, (next_due - target) / speed)))
                target = min((time.monotonic() - t0_mono) * speed, duration)
            for c in core.cores:
                c.overrun = target - core.t_s > 0.25
        else:
            target = min(core.t_s + 0.02, duration)
        pairs = core.advance_to(target)
        now = time.monotonic()
        _publish(pairs, uplinks, t0_wall, now)
        if outputs is not None:
            outputs.send([f for _, f in pairs], t0_wall, speed)
        for u in uplinks:
            u.poll(now)
        for c, emu in zip(controls, core.cores):
            c.poll(emu.handle)
        if not args.quiet and now - last_status >= 0.5:
            last_status = now
            sent = sum(u.counts.batches for u in uplinks)
            print(f"\rt={core.t_s:7.2f} s  {len(uplinks)} rovers  batches {sent}", end="",
                  file=sys.stderr, flush=True)


def _publish(pairs: list[tuple[int, OutFrame]], uplinks: list[Any], t0_wall: float,
             now: float) -> None:
    for k, f in pairs:
        uplinks[k].on_frame(Frame(int(round((t0_wall + f.t_s) * 1e6)), f.arbitration_id,
                                  f.data), now)
