"""MAVLink transport: a loopback-only, MAVLink 2 pymavlink connection for the reporter.

:func:`check_url` parses a ``mavutil`` URL and refuses any destination beyond this machine
unless told otherwise; :class:`MavlinkOutput` opens the connection (``mavutil`` is imported only
then), forces MAVLink 2, optionally signs every frame, and sends what
:class:`~ground_station.mavlink_reporter.MavlinkReporter` builds (the monitor's ``--mavlink``
options live with the monitor).
"""

from __future__ import annotations

from collections.abc import Iterable
from os import PathLike
from typing import Any

from pymavlink.dialects.v20.common import MAVLink
from pymavlink.dialects.v20.common import MAVLink_message as Message

from ground_station.errors import GroundStationError
from ground_station.mavlink_reporter import COMPONENT_ID
from ground_station.signing import load_key_file
from protocols.loopback import is_loopback_host

DEFAULT_URL = "udpout:127.0.0.1:14550"


class MavlinkOutputError(GroundStationError):
    """Base of the errors the MAVLink output raises on purpose."""


class LoopbackError(MavlinkOutputError, ValueError):
    """A connection URL that would send or listen beyond this machine."""


_NETWORK_SCHEMES = ("udpout", "udpin", "udp", "tcp", "tcpin")
_BROADCAST_SCHEMES = ("udpbcast", "mcast")


def check_url(url: str, *, allow_remote: bool = False) -> tuple[str, str, int]:
    """Parse a mavutil URL ``scheme:host:port`` and enforce loopback-only.

    Returns ``(scheme, host, port)``. Raises :class:`LoopbackError` for a host outside
    127.0.0.0/8 / ``localhost`` (including 0.0.0.0, which listens on every interface) and for
    broadcast/multicast, unless ``allow_remote``; :class:`MavlinkOutputError` for anything that
    is not a UDP/TCP URL (serial ports and files are not outputs here). Names other than
    ``localhost`` are refused rather than resolved.
    """
    scheme, sep, rest = url.partition(":")
    if not sep:
        raise MavlinkOutputError(f"MAVLink URL must look like udpout:127.0.0.1:14550, got {url!r}")
    if scheme in _BROADCAST_SCHEMES:
        if not allow_remote:
            raise LoopbackError(
                f"{scheme} sends beyond this machine; pass the allow-remote flag to use {url!r}"
            )
        host, _, port_text = rest.rpartition(":")
        return scheme, host, int(port_text) if port_text.isdigit() else 0
    if scheme not in _NETWORK_SCHEMES:
        raise MavlinkOutputError(
            f"unsupported MAVLink URL scheme {scheme!r}; use one of {', '.join(_NETWORK_SCHEMES)}"
        )
    host, sep, port_text = rest.rpartition(":")
    if not sep or not host or ":" in host or not port_text.isdigit():
        raise MavlinkOutputError(f"MAVLink URL must be {scheme}:HOST:PORT (IPv4), got {url!r}")
    port = int(port_text)
    listening = scheme in ("udpin", "tcpin")
    if not (0 if listening else 1) <= port <= 65535:
        raise MavlinkOutputError(f"bad port in {url!r}")
    if not allow_remote and not is_loopback_host(host):
        raise LoopbackError(
            f"{host} is not a loopback address; MAVLink output stays on this machine unless "
            "the allow-remote flag is given"
        )
    return scheme, host, port


class MavlinkOutput:
    """Send reporter messages over a pymavlink connection, MAVLink 2 only.

    Parameters
    ----------
    url
        mavutil connection string; default ``udpout:127.0.0.1:14550`` (QGC / MAVProxy).
        Non-loopback hosts are refused unless ``allow_remote`` (see :func:`check_url`).
    system_id
        MAVLink system id of the rover (1-255); the component is always 1.
    signing_key_file
        Key file (32 raw bytes or 64 hex chars); when given every outgoing frame is signed.
    link_id
        Signing link id (0-255).

    Use as a context manager; :meth:`close` may be called any number of times. Build the
    reporter on :attr:`mav`: ``MavlinkReporter(out.mav)``.
    """

    def __init__(
        self,
        url: str = DEFAULT_URL,
        system_id: int = 1,
        signing_key_file: str | PathLike[str] | None = None,
        *,
        allow_remote: bool = False,
        link_id: int = 0,
    ) -> None:
        check_url(url, allow_remote=allow_remote)
        if not 1 <= system_id <= 255:
            raise MavlinkOutputError(f"system id must be 1-255, got {system_id}")
        if not 0 <= link_id <= 255:
            raise MavlinkOutputError(f"link id must be 0-255, got {link_id}")
        key = None if signing_key_file is None else load_key_file(signing_key_file)
        from pymavlink import mavutil  # adapter-only import: keeps the core socket-free

        self.url = url
        self._conn: Any = mavutil.mavlink_connection(
            url, source_system=system_id, source_component=COMPONENT_ID
        )
        # mavutil encodes with the dialect picked at import time, MAVLink 1 unless MAVLINK20 was
        # set in the environment. Give the connection a v2 encoder of our own instead, and stop
        # mavutil from swapping it out when the first byte arrives.
        mav = MAVLink(self._conn, srcSystem=system_id, srcComponent=COMPONENT_ID)
        mav.robust_parsing = True
        self._conn.mav = mav
        self._conn.WIRE_PROTOCOL_VERSION = "2.0"
        self._conn.first_byte = False
        if key is not None:
            # initial timestamp: now, in 10 us units since 2015 (mavutil reads the clock)
            self._conn.setup_signing(key, sign_outgoing=True, link_id=link_id)
        self.mav: MAVLink = mav
        self.signed = key is not None

    @property
    def closed(self) -> bool:
        return self._conn is None

    def send(self, messages: Iterable[Message]) -> int:
        """Pack and send ``messages`` in order; return how many were sent.

        UDP send errors (nobody listening) are swallowed by mavutil, as a GCS link should.
        """
        if self._conn is None:
            raise MavlinkOutputError("MAVLink output is closed")
        n = 0
        for msg in messages:
            self.mav.send(msg)
            n += 1
        return n

    def close(self) -> None:
        """Close the connection; harmless if already closed."""
        conn, self._conn = self._conn, None
        if conn is not None:
            conn.close()

    def __enter__(self) -> MavlinkOutput:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

