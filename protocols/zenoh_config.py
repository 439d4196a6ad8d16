"""Loopback-only zenoh configuration shared by every process of this project, and bounded waits.

zenoh 1.x defaults are not local: a peer listens on ``tcp/[::]:0`` (every interface) and
multicast scouting and gossip are on. Every session this project opens is therefore built by
:func:`loopback_config`, which sets exactly

* ``mode`` ``"peer"``,
* ``scouting/multicast/enabled`` ``false`` and ``scouting/gossip/enabled`` ``false``,
* ``scouting/delay`` ``0``: with nothing to scout, zenoh would still wait its default 500 ms
  in ``zenoh.open()`` whenever the peer is absent (measured); the waits that matter are ours
  (:func:`wait_for_peer`),
* ``listen/endpoints`` ``[]`` or ``["tcp/127.0.0.1:PORT"]`` (an empty list matters: left
  unset, a peer listens on every interface),
* ``connect/endpoints`` only ``tcp/127.0.0.1:PORT`` entries,
* optionally ``transport/auth/usrpwd`` (``user``, ``password``, ``dictionary_file``).

Topology: the emulator listens on :data:`EMULATOR_PORT` (control queryable, its liveliness
token), the monitor on :data:`MONITOR_PORT` (alerts, health, state queryable); clients connect
to the endpoint they need. zenoh's own default port 7447 is left alone.

Closed by default: unless told otherwise, the emulator's control endpoint accepts only
clients holding a credential it made for the session (:func:`create_session_credentials`):
a random ``user:password`` line in a 0600 file in this user's runtime directory
(``$XDG_RUNTIME_DIR``, else a 0700 directory under the temporary directory), named by the
listen port (:func:`session_credentials_path`), which serves as the emulator's zenoh
dictionary file and is removed when it exits. Clients of the same user find it by the port
(:func:`find_session_credentials`), as a notebook client finds its server's token; other
accounts cannot read it, so their sessions are refused.

Authentication pitfall (measured with eclipse-zenoh 1.10.2): with a wrong password, or with a
password when the other side has no dictionary, ``zenoh.open()`` still succeeds and the session
silently gets no data. Clients must check :func:`wait_for_peer` and report it (see
:func:`no_peer_message`).

:func:`loopback_settings` and :class:`UserPassword` are pure; :func:`loopback_config`,
:func:`open_session` and :func:`wait_for_peer` import zenoh lazily, so importing this module
does not load zenoh.
"""

from __future__ import annotations

import json
import logging
import math
import os
import secrets
import socket
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from protocols.errors import ProtocolError
from protocols.private_files import check_private_file, runtime_dir, write_private_file

if TYPE_CHECKING:  # pragma: no cover - typing only
    import zenoh

#: the only host any endpoint of this project names
LOOPBACK_HOST = "127.0.0.1"
#: the emulator's listening port (control queryable); ``--zenoh-port`` changes it
EMULATOR_PORT = 7450
#: the monitor's listening port (alerts, health, state queryable)
MONITOR_PORT = 7451
#: how long a client waits for its peer when nothing else is said, in seconds
DEFAULT_PEER_WAIT_S = 2.0


class ZenohSetupError(ProtocolError, OSError):
    """A zenoh session that cannot be configured or opened as asked."""


def check_port(port: int) -> int:
    """Return ``port`` if it is an ``int`` in 1-65535, else raise :class:`ZenohSetupError`."""
    if isinstance(port, bool) or not isinstance(port, int) or not 1 <= port <= 65535:
        raise ZenohSetupError(f"port must be an integer 1-65535, got {port!r}")
    return port


def endpoint(port: int) -> str:
    """``tcp/127.0.0.1:<port>``."""
    return f"tcp/{LOOPBACK_HOST}:{check_port(port)}"


@dataclass(frozen=True)
class UserPassword:
    """Credentials for zenoh's ``usrpwd`` authentication (the password is kept out of repr)."""

    user: str
    password: str = field(repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.user, str) or not self.user:
            raise ZenohSetupError("zenoh user must be a non-empty string")
        if ":" in self.user:
            raise ZenohSetupError("zenoh user must not contain ':' (dictionary lines are "
                                  "user:password)")
        if not isinstance(self.password, str) or not self.password:
            raise ZenohSetupError("zenoh password must be a non-empty string")
        for name, value in (("user", self.user), ("password", self.password)):
            if "\n" in value or "\r" in value:
                raise ZenohSetupError(f"zenoh {name} must be a single line")

    @classmethod
    def parse(cls, line: str) -> UserPassword:
        """Parse one ``user:password`` line (the password may itself contain ``:``)."""
        user, sep, password = line.strip().partition(":")
        if not sep:
            raise ZenohSetupError("credentials must be written user:password")
        return cls(user, password)


def read_credentials_file(path: str | os.PathLike[str]) -> UserPassword:
    """Read the first non-empty, non-``#`` line of ``path`` as ``user:password``."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ZenohSetupError(f"cannot read credentials file {os.fspath(path)!r}: "
                              f"{exc.strerror or exc}") from None
    for line in text.splitlines():
        if line.strip() and not line.lstrip().startswith("#"):
            return UserPassword.parse(line)
    raise ZenohSetupError(f"credentials file {os.fspath(path)!r} has no user:password line")


def session_credentials_path(port: int, environ: dict[str, str] | None = None) -> Path:
    """Where the emulator listening on ``port`` keeps its session credential."""
    return runtime_dir(environ) / f"rover-hil-emulator-{check_port(port)}.users"


def create_session_credentials(port: int, environ: dict[str, str] | None = None
                               ) -> tuple[Path, UserPassword]:
    """Make a random credential for this session and write it (0600) for ``port``.

    The file holds one ``user:password`` line (user ``emulator-<pid>``): the listening side
    uses it as its dictionary file, clients as their credentials. Returns the path and the
    credential; the caller removes the file when it stops (:func:`remove_session_credentials`).
    """
    auth = UserPassword(f"emulator-{os.getpid()}", secrets.token_urlsafe(24))
    path = session_credentials_path(port, environ)
    write_private_file(path, f"{auth.user}:{auth.password}\n".encode())
    return path, auth


def remove_session_credentials(path: Path, auth: UserPassword) -> None:
    """Remove the credential file at ``path`` if it still holds ``auth`` (not a successor's)."""
    try:
        if read_credentials_file(path) == auth:
            path.unlink()
    except (OSError, ZenohSetupError):
        pass


def _writer_alive(auth: UserPassword) -> bool:
    """Whether the process that wrote a session credential (user ``emulator-<pid>``) runs."""
    _, _, pid_text = auth.user.rpartition("-")
    if not pid_text.isdigit():
        return False
    try:
        os.kill(int(pid_text), 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return True
    return True


def find_session_credentials(port: int, environ: dict[str, str] | None = None
                             ) -> UserPassword | None:
    """The session credential of the emulator on ``port``, if this user can read one and the
    emulator that wrote it still runs (a killed one leaves its file behind)."""
    try:
        path = session_credentials_path(port, environ)
        if not path.is_file():
            return None
        check_private_file(path, "session credential file")
        auth = read_credentials_file(path)
    except (OSError, ZenohSetupError):
        return None
    return auth if _writer_alive(auth) else None


def remove_stale_session_credentials(port: int, environ: dict[str, str] | None = None
                                     ) -> bool:
    """Remove the credential file of ``port`` left by an emulator that no longer runs (call it
    once this process holds the port); return whether one was removed."""
    try:
        path = session_credentials_path(port, environ)
        if path.is_file() and not _writer_alive(read_credentials_file(path)):
            path.unlink()
            return True
    except (OSError, ZenohSetupError):
        pass
    return False


def loopback_settings(
    listen_port: int | None = None,
    connect_ports: Iterable[int] = (),
    auth: UserPassword | None = None,
    usrpwd_dictionary_file: str | os.PathLike[str] | None = None,
) -> dict[str, Any]:
    """The configuration of a loopback-only peer as ``{json5 key path: value}`` (pure).

    ``listen_port``: port to listen on (``None``: listen nowhere). ``connect_ports``: ports
    of peers on this machine to connect to. ``auth``: this side's credentials, sent when it
    opens a link. ``usrpwd_dictionary_file``: the listening side's file of ``user:password``
    lines it accepts. Raises :class:`ZenohSetupError` on a bad port.
    """
    ports = [check_port(p) for p in connect_ports]
    settings: dict[str, Any] = {
        "mode": "peer",
        "scouting/multicast/enabled": False,
        "scouting/gossip/enabled": False,
        "scouting/delay": 0,
        "listen/endpoints": [] if listen_port is None else [endpoint(listen_port)],
        "connect/endpoints": [endpoint(p) for p in ports],
    }
    if auth is not None:
        settings["transport/auth/usrpwd/user"] = auth.user
        settings["transport/auth/usrpwd/password"] = auth.password
    if usrpwd_dictionary_file is not None:
        settings["transport/auth/usrpwd/dictionary_file"] = os.fspath(usrpwd_dictionary_file)
    return settings


def loopback_config(
    listen_port: int | None = None,
    connect_ports: Iterable[int] = (),
    auth: UserPassword | None = None,
    usrpwd_dictionary_file: str | os.PathLike[str] | None = None,
) -> zenoh.Config:
    """A ``zenoh.Config`` holding exactly :func:`loopback_settings` (same arguments).

    The dictionary file must exist (zenoh would refuse to open otherwise; this says so first).
    """
    import zenoh

    if usrpwd_dictionary_file is not None and not os.path.isfile(usrpwd_dictionary_file):
        raise ZenohSetupError(
            f"zenoh dictionary file {os.fspath(usrpwd_dictionary_file)!r} does not exist"
        )
    config = zenoh.Config()
    for key, value in loopback_settings(
        listen_port, connect_ports, auth, usrpwd_dictionary_file
    ).items():
        config.insert_json5(key, json.dumps(value))
    return config


def open_session(config: zenoh.Config, what: str = "zenoh session") -> zenoh.Session:
    """``zenoh.open(config)``, turning zenoh's errors into one clear :class:`ZenohSetupError`.

    Bounded: with ``scouting/delay`` 0 (:func:`loopback_settings`) it returns in about 2 ms
    whether or not the peer is there (zenoh keeps connecting in the background; use
    :func:`wait_for_peer`). A listen port already in use raises here.
    """
    import zenoh

    try:
        return zenoh.open(config)
    except zenoh.ZError as exc:
        text = str(exc)
        if "Address already in use" in text or "address in use" in text.lower():
            listen = config.get_json("listen/endpoints")
            raise ZenohSetupError(f"cannot open {what}: {listen} is already in use "
                                  "(another process listens there; choose --zenoh-port)"
                                  ) from None
        first = text.split(" at /")[0]
        raise ZenohSetupError(f"cannot open {what}: {first}") from None


def wait_for_peer(
    session: zenoh.Session, timeout_s: float, poll_s: float = 0.002
) -> bool:
    """Wait at most ``timeout_s`` for ``session`` to have a zenoh peer; return whether it has.

    A session whose credentials were refused never gets one.
    """
    if not math.isfinite(timeout_s):
        raise ValueError(f"timeout_s must be finite, got {timeout_s!r}")
    deadline = time.monotonic() + max(0.0, timeout_s)
    while True:
        if session.info.peers_zid():
            return True
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            return False
        time.sleep(min(poll_s, remaining))


def tcp_port_open(port: int, timeout_s: float = 0.2) -> bool:
    """Whether something accepts TCP connections on ``127.0.0.1:port`` (for diagnostics)."""
    try:
        with socket.create_connection((LOOPBACK_HOST, check_port(port)), timeout=timeout_s):
            return True
    except OSError:
        return False


def no_peer_message(
    what: str, port: int, auth_given: bool, port_open: bool, rover_id: str | None = None
) -> str:
    """One line explaining why no ``what`` (e.g. ``"emulator"``) is reachable on ``port``.

    ``port_open``: result of :func:`tcp_port_open`. Something that accepts TCP but gives no
    zenoh peer almost always refused our credentials (or wanted some we did not give).
    """
    where = endpoint(port) + (f" (rover {rover_id})" if rover_id is not None else "")
    if not port_open:
        return f"no {what} answering on {where}"
    if auth_given:
        return (f"authentication failed or no {what} on {where}: the port accepts "
                "connections but refused the session; check --zenoh-user/--zenoh-password")
    return (f"authentication failed or no {what} on {where}: the port accepts connections "
            "but refused the session; it may require --zenoh-user/--zenoh-password")


def drain_queries(queryable: Any, answer: Callable[[Any], None], limit: int) -> int:
    """Answer the queries waiting in ``queryable``'s channel now, at most ``limit``; never blocks.

    The pattern both sides use so that no project code runs in zenoh's threads: a queryable
    declared with a ``RingChannel`` handler, drained from the process's own loop. Each query
    is dropped (its reply stream finished) after ``answer`` ran, even if it raised. Returns
    the number answered.
    """
    done = 0
    while done < limit:
        query = queryable.try_recv()
        if query is None:
            break
        try:
            answer(query)
        finally:
            query.drop()
        done += 1
    return done


def undeclare_all(entities: Iterable[Any]) -> None:
    """Undeclare every zenoh entity given (``None`` skipped); one that fails is only logged
    (it is already gone with its session), so closing twice or after a failure is harmless."""
    for entity in entities:
        if entity is None:
            continue
        try:
            entity.undeclare()
        except Exception:
            logging.getLogger(__name__).debug("undeclare failed", exc_info=True)
