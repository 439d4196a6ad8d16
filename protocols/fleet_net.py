"""zenoh sessions of the fleet transport: peers, clients and routers, with checked endpoints.

The fleet's processes (``uplink``, ``emulate --uplink``, ``monitor --from zenoh``,
``router``) build their sessions here. Whatever the mode, the rules of
:mod:`protocols.zenoh_config` hold: multicast scouting and gossip off, ``scouting/delay`` 0,
explicit ``listen`` and ``connect`` endpoints only. An endpoint is ``tcp/HOST:PORT`` (or
``tls/HOST:PORT``) where HOST is ``127.0.0.1`` or an address of the benchmarking range
``198.18.0.0/15`` (RFC 2544: never routed, used by the cross-host test's network
namespaces); anything else needs ``allow_network``. A bare port means ``tcp/127.0.0.1:PORT``.

Modes: ``peer`` (default; a peer connects to and/or listens for the others), ``client``
(connects only to a router and talks to nothing else), ``router`` (:mod:`rover_hil.router`).

TLS: pass ``tls/HOST:PORT`` endpoints and ``--zenoh-tls-ca/-cert/-key`` files; they become
``transport/link/tls/root_ca_certificate``, ``listen_certificate`` / ``listen_private_key``
(listening side) and ``connect_certificate`` / ``connect_private_key`` with
``enable_mtls`` (mutual TLS, when the connecting side gives a certificate too).

:func:`fleet_settings` is pure; :func:`fleet_config` imports zenoh lazily.
"""

from __future__ import annotations

import argparse
import ipaddress
import json
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from protocols.zenoh_config import LOOPBACK_HOST, MONITOR_PORT, UserPassword, ZenohSetupError

if TYPE_CHECKING:  # pragma: no cover - typing only
    import zenoh

#: where a router of this project listens unless told otherwise
ROUTER_PORT = 7452
#: the address range endpoints may name besides loopback (RFC 2544 benchmarking)
BENCHMARK_NET = ipaddress.ip_network("198.18.0.0/15")
MODES = ("peer", "client", "router")
_PROTOCOLS = ("tcp", "tls")


def check_endpoint(text: str, *, allow_network: bool = False) -> str:
    """Return a checked ``proto/host:port`` endpoint (a bare port becomes tcp on loopback)."""
    text = str(text).strip()
    if text.isdigit():
        text = f"tcp/{LOOPBACK_HOST}:{text}"
    proto, sep, rest = text.partition("/")
    host, colon, port_text = rest.rpartition(":")
    if not sep or not colon or proto not in _PROTOCOLS:
        raise ZenohSetupError(f"endpoint must be tcp/HOST:PORT or tls/HOST:PORT, got {text!r}")
    if not port_text.isdigit() or not 1 <= int(port_text) <= 65535:
        raise ZenohSetupError(f"endpoint {text!r}: port must be 1-65535")
    try:
        address = ipaddress.ip_address(host.strip("[]"))
    except ValueError:
        raise ZenohSetupError(f"endpoint {text!r}: host must be an IP address") from None
    local = address.is_loopback or (address.version == 4 and address in BENCHMARK_NET)
    if not local and not allow_network:
        raise ZenohSetupError(f"endpoint {text!r} leaves this machine; only 127.0.0.1 and "
                              f"{BENCHMARK_NET} are allowed without --zenoh-allow-network")
    return text


@dataclass(frozen=True)
class TlsFiles:
    """PEM files for ``tls/`` endpoints (any may be ``None``)."""

    root_ca: str | None = None
    certificate: str | None = None
    private_key: str | None = None


@dataclass(frozen=True)
class FleetNet:
    """How one process joins the fleet: mode, endpoints, credentials, TLS files."""

    mode: str = "peer"
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    auth: UserPassword | None = None
    users_file: str | None = None
    tls: TlsFiles = field(default_factory=TlsFiles)
    allow_network: bool = False

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ZenohSetupError(f"zenoh mode must be one of {', '.join(MODES)}, "
                                  f"got {self.mode!r}")
        for ep in (*self.listen, *self.connect):
            check_endpoint(ep, allow_network=self.allow_network)
        if self.mode == "client" and (self.listen or not self.connect):
            raise ZenohSetupError("a zenoh client listens nowhere and needs a --zenoh-connect "
                                  "endpoint (a router)")


def fleet_settings(net: FleetNet) -> dict[str, Any]:
    """The session configuration as ``{json5 key path: value}`` (pure)."""
    settings: dict[str, Any] = {
        "mode": net.mode,
        "scouting/multicast/enabled": False,
        "scouting/gossip/enabled": False,
        "scouting/delay": 0,
        # HLC timestamps on samples: zenoh.ext AdvancedPublisher (alert history) needs them
        "timestamping/enabled": True,
        "listen/endpoints": [check_endpoint(e, allow_network=net.allow_network)
                             for e in net.listen],
        "connect/endpoints": [check_endpoint(e, allow_network=net.allow_network)
                              for e in net.connect],
    }
    if net.mode != "client":
        # keep retrying a chained router or a peer that is not up yet
        settings["connect/timeout_ms"] = -1
    if net.auth is not None:
        settings["transport/auth/usrpwd/user"] = net.auth.user
        settings["transport/auth/usrpwd/password"] = net.auth.password
    if net.users_file is not None:
        settings["transport/auth/usrpwd/dictionary_file"] = os.fspath(net.users_file)
    tls = net.tls
    if tls.root_ca is not None:
        settings["transport/link/tls/root_ca_certificate"] = tls.root_ca
    if tls.certificate is not None and tls.private_key is not None:
        settings["transport/link/tls/listen_certificate"] = tls.certificate
        settings["transport/link/tls/listen_private_key"] = tls.private_key
        settings["transport/link/tls/connect_certificate"] = tls.certificate
        settings["transport/link/tls/connect_private_key"] = tls.private_key
        settings["transport/link/tls/enable_mtls"] = True
    return settings


def fleet_config(net: FleetNet) -> zenoh.Config:
    """A ``zenoh.Config`` holding exactly :func:`fleet_settings`."""
    import zenoh

    for path in (net.users_file, net.tls.root_ca, net.tls.certificate, net.tls.private_key):
        if path is not None and not os.path.isfile(path):
            raise ZenohSetupError(f"file {os.fspath(path)!r} does not exist")
    config = zenoh.Config()
    for key, value in fleet_settings(net).items():
        config.insert_json5(key, json.dumps(value))
    return config


def add_fleet_arguments(parser: argparse.ArgumentParser, *, default_connect: Sequence[str] = (),
                        default_listen: Sequence[str] = (), default_mode: str = "peer",
                        users_option: bool = True) -> None:
    """``--zenoh-mode``, ``--zenoh-listen``/``--zenoh-connect`` (repeatable), credentials, TLS.

    ``users_option``: also add ``--zenoh-users FILE`` (off where the parser has it already).
    """
    g = parser.add_argument_group("fleet zenoh")
    g.add_argument("--zenoh-mode", choices=MODES, default=default_mode,
                   help=f"zenoh session mode (default {default_mode})")
    g.add_argument("--zenoh-listen", action="append", default=None, metavar="ENDPOINT",
                   help="listen endpoint, tcp/127.0.0.1:PORT or a bare PORT (repeatable; "
                        f"default {' '.join(default_listen) or 'none'})")
    g.add_argument("--zenoh-connect", action="append", default=None, metavar="ENDPOINT",
                   help="endpoint to connect to (repeatable; default "
                        f"{' '.join(default_connect) or 'none'})")
    g.add_argument("--zenoh-user", default=None, metavar="USER", help="zenoh user name")
    g.add_argument("--zenoh-password", default=None, metavar="PASSWORD",
                   help="zenoh password (or --zenoh-credentials)")
    g.add_argument("--zenoh-credentials", default=None, metavar="FILE",
                   help="file with one user:password line")
    if users_option:
        g.add_argument("--zenoh-users", default=None, metavar="FILE",
                       help="accept only these user:password lines on listen endpoints")
    g.add_argument("--zenoh-tls-ca", default=None, metavar="PEM", help="TLS root CA")
    g.add_argument("--zenoh-tls-cert", default=None, metavar="PEM", help="TLS certificate")
    g.add_argument("--zenoh-tls-key", default=None, metavar="PEM", help="TLS private key")
    g.add_argument("--zenoh-allow-network", action="store_true",
                   help="allow endpoints outside 127.0.0.1 and 198.18.0.0/15")
    parser.set_defaults(_fleet_default_connect=tuple(default_connect),
                        _fleet_default_listen=tuple(default_listen))


def fleet_net_from_args(args: argparse.Namespace) -> FleetNet:
    """The :class:`FleetNet` of :func:`add_fleet_arguments`' options."""
    from protocols.zenoh_config import read_credentials_file

    auth = None
    if args.zenoh_credentials is not None:
        auth = read_credentials_file(args.zenoh_credentials)
    elif args.zenoh_user is not None or args.zenoh_password is not None:
        if args.zenoh_user is None or args.zenoh_password is None:
            raise ZenohSetupError("give both --zenoh-user and --zenoh-password")
        auth = UserPassword(args.zenoh_user, args.zenoh_password)
    listen = args.zenoh_listen if args.zenoh_listen is not None else args._fleet_default_listen
    connect = (args.zenoh_connect if args.zenoh_connect is not None
               else args._fleet_default_connect)
    if args.zenoh_mode == "client":
        listen = args.zenoh_listen or ()
    return FleetNet(mode=args.zenoh_mode, listen=tuple(listen), connect=tuple(connect),
                    auth=auth,
                    users_file=None if args.zenoh_users is None else os.fspath(args.zenoh_users),
                    tls=TlsFiles(args.zenoh_tls_ca, args.zenoh_tls_cert, args.zenoh_tls_key),
                    allow_network=args.zenoh_allow_network)


#: the endpoint uplinks connect to by default: the fleet monitor's listen port
DEFAULT_MONITOR_ENDPOINT = f"tcp/{LOOPBACK_HOST}:{MONITOR_PORT}"


def open_fleet_session(net: FleetNet, what: str, wait_s: float = 10.0) -> zenoh.Session:
    """Open the session of ``net``. A client whose router is not up yet is retried for up to
    ``wait_s`` seconds (zenoh refuses to open a client without one); peers and routers open
    at once and keep connecting in the background."""
    import time

    from protocols.zenoh_config import open_session

    deadline = time.monotonic() + max(0.0, wait_s)
    while True:
        try:
            return open_session(fleet_config(net), what)
        except ZenohSetupError as exc:
            if net.mode != "client" or "Unable to connect" not in str(exc) \
                    or time.monotonic() >= deadline:
                raise
        time.sleep(0.1)
