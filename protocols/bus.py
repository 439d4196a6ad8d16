"""The python-can adapter of the wire contract: bus options, opening a bus, receiving safely.

Bus options follow python-can's own command-line tools (``-i/--interface``, ``-c/--channel``,
``-b/--bitrate``, ``--bus-kwargs key=value ...``). The default bus is python-can's
``udp_multicast`` interface on the interface-local IPv6 group ``ff11::726f:7665:7268:696c``
with hop limit 0, so every frame stays on this machine while crossing processes.

Loopback safety is enforced, not just defaulted: for ``udp_multicast`` a hop limit other than 0
or a group that is not an interface-local IPv6 multicast group (``ff01::/16``, ``ff11::/16``,
any ``ffX1::``) is refused, as are ``socketcand`` and URL channels (``socket://...``), unless
``--allow-network`` is given.

:func:`open_bus` also enlarges the receive buffer of a ``udp_multicast`` socket to 4 MiB
(python-can leaves the kernel default of about 256 frames; a 0.8 s pause of the receiver then
loses frames), and makes it take only datagrams sent *to the group*: python-can binds the socket
to ``[::]:port`` on every interface, so a unicast datagram to ``::1`` or ``127.0.0.1`` on that
port would be taken as a CAN frame. :func:`accept_only_group` asks the kernel for each
datagram's destination (``IPV6_RECVPKTINFO`` / ``IP_PKTINFO``) and drops, and counts, every
datagram whose destination is not the group (:func:`foreign_datagrams`). Binding to the group
address instead is not portable: Linux needs an interface (scope id) for an interface-local
group and then filters by that interface, which is not always the one the kernel routes the
group through. :func:`recv_safe` survives a malformed datagram, on which python-can's
``recv()`` raises ``CanOperationError``, and counts it instead.

This is an adapter: it uses ``can`` and touches sockets. The codec and the checker do not.
``can`` is imported only when a bus is opened or a frame made, not for the command-line
options, so ``rover-hil <verb> --help`` does not pay the ~0.5 s of CPU that ``import can``
costs (it imports every log format's writer, MF4's pandas included); an unknown ``-i`` is
therefore refused when the bus is opened, with python-can's list of interfaces.
"""

from __future__ import annotations

import argparse
import ipaddress
import logging
import os
import re
import select
import socket
import struct
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Final

from protocols.errors import ProtocolError

if TYPE_CHECKING:
    import can

log = logging.getLogger(__name__)

DEFAULT_INTERFACE: Final = "udp_multicast"
#: Interface-local (scope 1) IPv6 multicast group; the last 64 bits spell "roverhil".
DEFAULT_CHANNEL: Final = "ff11::726f:7665:7268:696c"
DEFAULT_HOP_LIMIT: Final = 0
#: Receive buffer asked for on udp_multicast sockets.
RECEIVE_BUFFER_BYTES: Final = 4 * 1024 * 1024
#: Linux's SO_RCVBUFFORCE (exceeds net.core.rmem_max; needs CAP_NET_ADMIN).
_SO_RCVBUFFORCE: Final = getattr(socket, "SO_RCVBUFFORCE", 33)
#: After the timeout, at most this many malformed datagrams are skipped in one call.
_MAX_MALFORMED_AFTER_DEADLINE: Final = 1024

BusKwarg = str | int | float | bool


class BusConfigError(ProtocolError, ValueError):
    """Bus options that are invalid or would let frames leave the machine."""


@dataclass(frozen=True)
class BusConfig:
    """Which python-can bus to open.

    ``interface`` a python-can interface name; ``channel`` (``None``: :data:`DEFAULT_CHANNEL`
    for udp_multicast, the interface's own default otherwise); ``bitrate`` in bit/s or
    ``None``; ``bus_kwargs`` extra keyword arguments for ``can.Bus`` as ``(key, value)`` pairs;
    ``allow_network`` lifts the loopback-only checks.
    """

    interface: str = DEFAULT_INTERFACE
    channel: str | None = None
    bitrate: int | None = None
    bus_kwargs: tuple[tuple[str, BusKwarg], ...] = ()
    allow_network: bool = False

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> BusConfig:
        """The config of a namespace parsed with :func:`add_bus_arguments`."""
        kwargs: Mapping[str, BusKwarg] = getattr(args, "bus_kwargs", None) or {}
        channel = getattr(args, "channel", None)
        return cls(
            interface=getattr(args, "interface", None) or DEFAULT_INTERFACE,
            channel=None if channel is None else str(channel),
            bitrate=getattr(args, "bitrate", None),
            bus_kwargs=tuple(kwargs.items()),
            allow_network=bool(getattr(args, "allow_network", False)),
        )

    def can_kwargs(self) -> dict[str, Any]:
        """Keyword arguments for ``can.Bus``, after the loopback checks (BusConfigError)."""
        kwargs: dict[str, Any] = dict(self.bus_kwargs)
        check_interface(self.interface)
        kwargs["interface"] = self.interface
        if self.channel is not None:
            kwargs["channel"] = self.channel
        elif self.interface == "udp_multicast":
            kwargs["channel"] = DEFAULT_CHANNEL
        if self.bitrate is not None:
            kwargs["bitrate"] = self.bitrate
        if self.interface == "udp_multicast":
            kwargs.setdefault("hop_limit", DEFAULT_HOP_LIMIT)
        if not self.allow_network:
            check_loopback(kwargs)
        return kwargs


def check_interface(interface: str) -> None:
    """Raise BusConfigError unless ``interface`` is one python-can knows."""
    import can

    if interface not in can.VALID_INTERFACES:
        raise BusConfigError(
            f"unknown interface {interface!r}; python-can knows "
            f"{', '.join(sorted(can.VALID_INTERFACES))}")


def is_interface_local_group(address: str) -> bool:
    """True for an IPv6 multicast address of interface-local scope (``ffX1::/16``)."""
    try:
        ip = ipaddress.ip_address(address.split("%", 1)[0])
    except ValueError:
        return False
    return ip.version == 6 and ip.is_multicast and (ip.packed[1] & 0x0F) == 1


def check_loopback(kwargs: Mapping[str, Any]) -> None:
    """Raise BusConfigError unless ``can.Bus(**kwargs)`` keeps every frame on this machine."""
    interface = kwargs.get("interface")
    channel = kwargs.get("channel")
    hint = "; pass --allow-network to override"
    if interface == "udp_multicast":
        hop_limit = kwargs.get("hop_limit", DEFAULT_HOP_LIMIT)
        if hop_limit != 0 or isinstance(hop_limit, bool):
            raise BusConfigError(
                f"udp_multicast hop_limit={hop_limit!r} would send frames off this machine, "
                f"only 0 keeps them local{hint}"
            )
        if not isinstance(channel, str) or not is_interface_local_group(channel):
            raise BusConfigError(
                f"udp_multicast group {channel!r} is not an interface-local IPv6 group "
                f"(ff11::/16){hint}"
            )
    elif interface == "socketcand":
        raise BusConfigError(f"socketcand talks TCP to another host{hint}")
    elif isinstance(channel, str) and "://" in channel:
        raise BusConfigError(f"channel {channel!r} is a network URL{hint}")


class _BusKwargsAction(argparse.Action):
    """``--bus-kwargs k=v [k=v ...]``, repeatable; later keys win. Values as python-can casts."""

    _PAIR = re.compile(r"^(?P<key>[_a-zA-Z][-_a-zA-Z0-9]*)=(?P<value>\S*)$")

    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        values: str | Sequence[Any] | None,
        option_string: str | None = None,
    ) -> None:
        from can.util import cast_from_string

        merged: dict[str, BusKwarg] = dict(getattr(namespace, self.dest, None) or {})
        items = [values] if isinstance(values, str) else list(values or [])
        for item in items:
            match = self._PAIR.match(str(item))
            if match is None:
                raise argparse.ArgumentError(self, f"expected key=value, got {item!r}")
            merged[match["key"].replace("-", "_")] = cast_from_string(match["value"])
        setattr(namespace, self.dest, merged)


def parse_bus_kwargs(items: Sequence[str]) -> dict[str, BusKwarg]:
    """``["port=43114", "fd=false"]`` -> ``{"port": 43114, "fd": False}`` (python-can casts)."""
    parser = argparse.ArgumentParser(add_help=False, exit_on_error=False)
    parser.add_argument("--bus-kwargs", action=_BusKwargsAction, nargs="+", default=None)
    try:
        args = parser.parse_args(["--bus-kwargs", *items] if items else [])
    except argparse.ArgumentError as error:
        raise BusConfigError(str(error)) from None
    return dict(args.bus_kwargs or {})


def add_bus_arguments(parser: argparse.ArgumentParser) -> None:
    """Add python-can style bus options to ``parser``.

    ``-i/--interface`` (default udp_multicast), ``-c/--channel`` (default, for udp_multicast,
    ff11::726f:7665:7268:696c), ``-b/--bitrate``, ``--bus-kwargs key=value ...`` (repeatable;
    values become int, float, bool or str as in python-can) and ``--allow-network``.
    """
    group = parser.add_argument_group("bus arguments")
    group.add_argument(
        "-i",
        "--interface",
        default=DEFAULT_INTERFACE,
        metavar="INTERFACE",
        help=f"python-can interface (default {DEFAULT_INTERFACE}; e.g. virtual, socketcan)",
    )
    group.add_argument(
        "-c",
        "--channel",
        default=None,
        help=f"channel, e.g. vcan0 for socketcan (udp_multicast default {DEFAULT_CHANNEL})",
    )
    group.add_argument(
        "-b", "--bitrate", type=int, default=None, help="bitrate in bit/s (real CAN only)"
    )
    group.add_argument(
        "--bus-kwargs",
        action=_BusKwargsAction,
        nargs="+",
        default=None,
        metavar="KEY=VALUE",
        help="extra keyword arguments for can.Bus, e.g. port=43114 (repeatable)",
    )
    group.add_argument(
        "--allow-network",
        action="store_true",
        help="allow bus settings that send frames off this machine (hop_limit > 0, ...)",
    )


def open_bus(
    config: BusConfig | argparse.Namespace | None = None,
    *,
    receive_own_messages: bool | None = None,
    receive_buffer_bytes: int = RECEIVE_BUFFER_BYTES,
) -> can.BusABC:
    """Open the python-can bus described by ``config`` (default: :class:`BusConfig()`).

    ``receive_own_messages``: ``None`` keeps the interface's behaviour. A ``udp_multicast`` bus
    always receives its own frames back (multicast loopback, which is also what lets other
    processes on this machine hear it), so ``True`` is satisfied as is and ``False`` raises
    BusConfigError; other interfaces get the flag passed on. For ``udp_multicast`` the socket's
    receive buffer is raised to ``receive_buffer_bytes`` (see :func:`receive_buffer_size`).
    Use the bus as a context manager or call ``shutdown()``.
    """
    import can

    if config is None:
        config = BusConfig()
    elif isinstance(config, argparse.Namespace):
        config = BusConfig.from_args(config)
    kwargs = config.can_kwargs()
    if config.interface == "udp_multicast":
        if receive_own_messages is False:
            raise BusConfigError(
                "udp_multicast always delivers a sender's own frames back; filter them instead"
            )
    elif receive_own_messages is not None:
        kwargs["receive_own_messages"] = receive_own_messages
    bus = can.Bus(**kwargs)
    if config.interface == "udp_multicast":
        if receive_buffer_bytes > 0:
            try:
                set_receive_buffer(bus, receive_buffer_bytes)
            except OSError as error:
                log.warning("could not enlarge the receive buffer: %s", error)
        try:
            accept_only_group(bus)
        except Exception:
            bus.shutdown()
            raise
    return bus


#: Linux's SO_TIMESTAMPNS (python-can asks for it) and IP_PKTINFO.
_SO_TIMESTAMPNS: Final = getattr(socket, "SO_TIMESTAMPNS", 35)
_IP_PKTINFO: Final = getattr(socket, "IP_PKTINFO", 8)
_ANCILLARY_BYTES: Final = 256


class _GroupFilter:
    """Replaces python-can's ``GeneralPurposeUdpMulticastBus.recv``: group datagrams only."""

    def __init__(self, multicast: Any) -> None:
        self.multicast = multicast
        self.sock: socket.socket = multicast._socket
        self.group = ipaddress.ip_address(str(multicast.group).split("%", 1)[0])
        self.foreign = 0
        if self.sock.family == socket.AF_INET6:
            self.sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_RECVPKTINFO, 1)
        else:
            self.sock.setsockopt(socket.IPPROTO_IP, _IP_PKTINFO, 1)

    def _destination(self, ancillary: list[tuple[int, int, bytes]]
                     ) -> ipaddress.IPv4Address | ipaddress.IPv6Address | None:
        for level, kind, data in ancillary:
            if level == socket.IPPROTO_IPV6 and kind == socket.IPV6_PKTINFO and len(data) >= 16:
                address = ipaddress.IPv6Address(data[:16])
                return address.ipv4_mapped or address
            if level == socket.IPPROTO_IP and kind == _IP_PKTINFO and len(data) >= 12:
                return ipaddress.IPv4Address(data[8:12])
        return None

    @staticmethod
    def _timestamp(ancillary: list[tuple[int, int, bytes]]) -> float:
        for level, kind, data in ancillary:
            if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS and len(data) >= 16:
                seconds, nanoseconds = struct.unpack("@ll", data[:16])
                return seconds + nanoseconds * 1e-9
        return time.time()

    def recv(self, timeout: float | None = None) -> tuple[bytes, Any, float] | None:
        """``(data, sender, timestamp)`` of the next datagram sent to the group, or ``None``."""
        deadline = None if timeout is None else time.monotonic() + max(timeout, 0.0)
        while True:
            remaining = None if deadline is None else max(deadline - time.monotonic(), 0.0)
            try:
                ready, _, _ = select.select([self.sock], [], [], remaining)
                if not ready:
                    return None
                data, ancillary, _flags, sender = self.sock.recvmsg(
                    self.multicast.max_buffer, _ANCILLARY_BYTES)
            except OSError as error:
                import can

                raise can.CanOperationError(f"failed to receive: {error}") from error
            if self._destination(ancillary) == self.group:
                return data, sender, self._timestamp(ancillary)
            self.foreign += 1


def accept_only_group(bus: can.BusABC) -> None:
    """Make a python-can ``udp_multicast`` bus drop datagrams not sent to its group.

    python-can 4.6 keeps the socket private (``bus._multicast._socket``); this replaces that
    object's ``recv`` with :class:`_GroupFilter`'s, which returns what python-can's returns
    (data, sender, kernel receive timestamp). Raises BusConfigError if the bus is not shaped
    like that (another python-can version), rather than silently accepting unicast.
    """
    multicast = getattr(bus, "_multicast", None)
    if multicast is None or not hasattr(multicast, "_socket") or not hasattr(multicast, "recv"):
        raise BusConfigError("this python-can udp_multicast bus cannot be limited to its group")
    if isinstance(getattr(multicast, "_group_filter", None), _GroupFilter):
        return
    group_filter = _GroupFilter(multicast)
    multicast._group_filter = group_filter
    multicast.recv = group_filter.recv


def foreign_datagrams(bus: can.BusABC) -> int:
    """Datagrams a udp_multicast bus dropped because they were not sent to its group."""
    group_filter = getattr(getattr(bus, "_multicast", None), "_group_filter", None)
    return group_filter.foreign if isinstance(group_filter, _GroupFilter) else 0


def _socket_of(bus: can.BusABC) -> socket.socket:
    """A duplicate of the bus's socket (same kernel socket); the caller closes it."""
    # socket(fileno=...) detects family and type from the descriptor itself.
    return socket.socket(fileno=os.dup(bus.fileno()))


def receive_buffer_size(bus: can.BusABC) -> int:
    """SO_RCVBUF of a socket-based bus in bytes, as getsockopt reports it (Linux: 2x the set).

    Raises NotImplementedError for a bus without a file descriptor (e.g. ``virtual``).
    """
    with _socket_of(bus) as sock:
        return int(sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF))


def set_receive_buffer(bus: can.BusABC, size_bytes: int = RECEIVE_BUFFER_BYTES) -> int:
    """Ask for a receive buffer of ``size_bytes`` on a udp_multicast bus; return what was got.

    python-can 4.6.1 keeps the socket private (``bus._multicast._socket``) but exposes its
    descriptor through the public ``bus.fileno()``; a duplicate of that descriptor refers to
    the same socket, so setting the option on it enlarges the bus's buffer. SO_RCVBUF is
    capped by ``net.core.rmem_max``; if the result is short, SO_RCVBUFFORCE (root) is tried.
    Returns getsockopt(SO_RCVBUF) afterwards (Linux doubles the requested value for its own
    bookkeeping). A result below ``size_bytes`` is logged as a warning, not raised.
    """
    with _socket_of(bus) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, size_bytes)
        got = int(sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF))
        if got < size_bytes and sys.platform.startswith("linux"):
            try:
                sock.setsockopt(socket.SOL_SOCKET, _SO_RCVBUFFORCE, size_bytes)
            except OSError:
                pass
            got = int(sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF))
    if got < size_bytes:
        log.warning("receive buffer is %d bytes, asked for %d", got, size_bytes)
    return got


@dataclass
class ReceiveStats:
    """Counts kept by :func:`recv_safe`: frames returned, malformed datagrams skipped."""

    frames: int = 0
    malformed: int = 0
    last_error: str = ""


def _is_malformed_datagram(error: can.CanOperationError) -> bool:
    """True if python-can failed on the content of one datagram, not on the socket itself."""
    return not isinstance(error.__cause__, OSError)


def recv_safe(
    bus: can.BusABC, timeout: float | None, stats: ReceiveStats | None = None
) -> can.Message | None:
    """``bus.recv(timeout)`` that skips malformed datagrams instead of raising.

    Returns the next frame (its timestamp is python-can's receive timestamp) or ``None`` once
    ``timeout`` seconds have passed without one (``None`` waits for ever). A datagram python-can
    cannot unpack is counted in ``stats.malformed`` and receiving goes on within the same
    timeout. Errors of the socket or interface itself (an ``OSError`` underneath) still raise.
    """
    import can

    deadline = None if timeout is None else time.monotonic() + max(timeout, 0.0)
    remaining = timeout
    skipped_after_deadline = 0
    while True:
        try:
            message = bus.recv(remaining)
        except can.CanOperationError as error:
            if not _is_malformed_datagram(error):
                raise
            if stats is not None:
                stats.malformed += 1
                stats.last_error = str(error.__cause__ or error)
            log.debug("skipped a malformed datagram: %s", error)
            if deadline is not None:
                remaining = max(deadline - time.monotonic(), 0.0)
                if remaining == 0.0:
                    skipped_after_deadline += 1
                    if skipped_after_deadline > _MAX_MALFORMED_AFTER_DEADLINE:
                        return None
            continue
        if message is not None and stats is not None:
            stats.frames += 1
        return message


def frame_message(
    arbitration_id: int, data: bytes, timestamp_s: float = 0.0, channel: str | None = None
) -> can.Message:
    """A classical CAN data frame (11-bit ID) carrying ``data``, validated by python-can."""
    import can

    return can.Message(
        arbitration_id=arbitration_id,
        data=data,
        is_extended_id=False,
        timestamp=timestamp_s,
        channel=channel,
        check=True,
    )
