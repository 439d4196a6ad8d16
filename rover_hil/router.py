"""``rover-hil router``: a zenoh router in this Python process (eclipse-zenoh ``mode "router"``).

Rovers (``uplink``, ``emulate --uplink``) and ground stations (``monitor --from zenoh``)
connect to it as clients (``--zenoh-mode client --zenoh-connect tcp/127.0.0.1:7452``) and
exchange data through it; a client talks to nothing but its router. Two routers are chained
by giving one of them ``--zenoh-connect`` to the other's listen endpoint. The router keeps
multicast scouting and gossip off and listens only where told (default
``tcp/127.0.0.1:7452``; :mod:`protocols.fleet_net` allows loopback and 198.18.0.0/15).

Authentication: ``--zenoh-users FILE`` makes it accept only clients whose ``user:password``
is in the file; ``--zenoh-user/--zenoh-password`` (or ``--zenoh-credentials``) are what it
presents to a chained router. TLS: ``tls/`` endpoints with ``--zenoh-tls-ca``,
``--zenoh-tls-cert`` and ``--zenoh-tls-key`` (docs/fleet.md).

zenoh routes samples, queries and liveliness tokens, which is what the fleet needs
(late-joiner alert history is served by the monitors' AdvancedPublisher caches through the
router). zenohd's storage plugins are not available in this form.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import time
from types import FrameType

from protocols.fleet_net import ROUTER_PORT, add_fleet_arguments, fleet_net_from_args
from protocols.zenoh_config import LOOPBACK_HOST, ZenohSetupError


class _Stop:
    def __init__(self) -> None:
        self.requested = False

    def __call__(self, signum: int, _frame: FrameType | None) -> None:
        self.requested = True


def add_arguments(parser: argparse.ArgumentParser, verb: str) -> None:
    add_fleet_arguments(parser, default_listen=(f"tcp/{LOOPBACK_HOST}:{ROUTER_PORT}",),
                        default_mode="router")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="stop after this many seconds (default: until SIGINT)")
    parser.add_argument("--quiet", action="store_true", help="no status lines")


def run(args: argparse.Namespace) -> int:
    from protocols.fleet_net import open_fleet_session

    if args.zenoh_mode != "router":
        raise ZenohSetupError("rover-hil router runs in --zenoh-mode router only")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ZenohSetupError(f"--duration must be > 0, got {args.duration}")
    net = fleet_net_from_args(args)
    stop = _Stop()
    old = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    session = None
    try:
        session = open_fleet_session(net, "the router")
        if not args.quiet:
            print(f"router {session.info.zid()} listening on {' '.join(net.listen) or 'nothing'}"
                  + (f", connecting to {' '.join(net.connect)}" if net.connect else ""),
                  file=sys.stderr, flush=True)
        t_end = math.inf if args.duration is None else time.monotonic() + args.duration
        last = 0.0
        while not stop.requested and time.monotonic() < t_end:
            time.sleep(0.05)
            now = time.monotonic()
            if not args.quiet and now - last >= 10.0:
                last = now
                info = session.info
                print(f"router: {len(list(info.routers_zid()))} routers, "
                      f"{len(list(info.peers_zid()))} peers connected", file=sys.stderr,
                      flush=True)
    finally:
        if session is not None:
            session.close()
        for s, handler in old.items():
            signal.signal(s, handler)
    return 0
