"""``rover-hil inject | clear | status``: talk to a running emulator over its zenoh control key.

::

    rover-hil inject --wheel 2 --model B --ratio 0.3 [--ramp 5] [--add]
    rover-hil clear [--wheel 2]
    rover-hil status [--json]

``inject`` replaces the wheel's present short; ``--add`` stacks the new one on top.

Common options: ``--rover ID`` (default ``rover1``), ``--zenoh-port`` (the emulator's listen
port, default 7450), ``--zenoh-user``/``--zenoh-password`` or ``--zenoh-credentials FILE``
(one ``user:password`` line, mode 600; keeps the password out of the process list),
``--timeout S`` (default 2.5: the whole exchange, connecting included, is bounded by it),
``--json``. With no credential option, the session credential of the emulator on that port
(written by ``rover-hil emulate`` for its user, see :mod:`protocols.zenoh_config`) is used
when there is one.

Exit codes: 0 done; 1 the emulator refused the request (its message is printed) or answered
something unreadable; 2 the command line is invalid (checked locally before any network
traffic: ``error: wheel must be 1-4, got 7``); 3 no emulator reachable (nothing listening,
credentials refused, or no emulator of that rover answering in time).

:func:`send_request` is the same exchange for programs (the demo, tests).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from typing import Any

from emulator.errors import EmulatorError
from protocols.control import (
    ClearRequest,
    ControlError,
    ControlReply,
    ControlRequest,
    InjectRequest,
    StatusReport,
    StatusRequest,
    describe_request,
    reply_from_json,
    reply_to_dict,
    request_from_dict,
    request_to_json,
)
from protocols.keys import DEFAULT_ROVER_ID, KeyExprError, RoverKeys
from protocols.private_files import PrivateFileError, check_private_file
from protocols.zenoh_config import (
    EMULATOR_PORT,
    UserPassword,
    ZenohSetupError,
    check_port,
    endpoint,
    find_session_credentials,
    loopback_config,
    no_peer_message,
    open_session,
    read_credentials_file,
    tcp_port_open,
    wait_for_peer,
)

#: the whole exchange, connecting included, takes at most this long by default (s)
DEFAULT_TIMEOUT_S = 2.5
#: extra time allowed after the deadline to find out why nothing answered (s)
DIAGNOSIS_S = 0.25
#: pause between two tries when no queryable matched yet (declarations still arriving)
RETRY_PAUSE_S = 0.02

EXIT_OK = 0
EXIT_REFUSED = 1
EXIT_USAGE = 2
EXIT_UNREACHABLE = 3

VERBS = ("inject", "clear", "status")


class EmulatorUnreachable(EmulatorError, ConnectionError):
    """No emulator of the rover answered (the message says what was found instead)."""


# ---------------------------------------------------------------------------------------------
# The exchange

def send_request(
    request: ControlRequest,
    *,
    rover_id: str = DEFAULT_ROVER_ID,
    port: int = EMULATOR_PORT,
    auth: UserPassword | None = None,
    timeout_s: float = DEFAULT_TIMEOUT_S,
) -> ControlReply:
    """Send ``request`` to the emulator of ``rover_id`` listening on ``127.0.0.1:port``.

    Returns the emulator's reply (which may be a refusal: check ``reply.ok``). Raises
    :class:`EmulatorUnreachable` when nothing answers within ``timeout_s`` (plus at most
    :data:`DIAGNOSIS_S` to say why), :class:`~protocols.zenoh_config.ZenohSetupError` when no
    session can be opened, :class:`~protocols.control.ControlError` on an unreadable reply.
    """
    if not (math.isfinite(timeout_s) and timeout_s > 0):
        raise ValueError(f"timeout must be a finite number > 0, got {timeout_s!r}")
    keys = RoverKeys(rover_id)
    deadline = time.monotonic() + timeout_s
    session = open_session(loopback_config(connect_ports=[port], auth=auth),
                           "a zenoh session to the emulator")
    try:
        if not wait_for_peer(session, deadline - time.monotonic()):
            raise EmulatorUnreachable(no_peer_message(
                "emulator", port, auth is not None, tcp_port_open(port), rover_id))
        payload = request_to_json(request)
        replies: list[Any] = []
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                break
            replies = [r for r in session.get(keys.control, payload=payload, timeout=remaining)
                       if not _is_timeout(r)]
            if replies:
                break
            # Nothing matched (yet): the peer's declarations may still be on their way.
            time.sleep(min(RETRY_PAUSE_S, max(0.0, deadline - time.monotonic())))
        if not replies:
            message = _why_silent(session, keys, port, timeout_s)
            if not isinstance(request, StatusRequest) and "is alive" in message:
                message += ("; it may still carry out the request when it catches up "
                            "(check rover-hil status)")
            raise EmulatorUnreachable(message)
        first = replies[0]
        if first.ok is not None:
            return reply_from_json(first.ok.payload.to_bytes())
        error = first.err
        text = error.payload.to_string() if error is not None else "unknown error"
        return ControlReply.failure(f"the emulator answered with an error: {text}")
    finally:
        session.close()


def _is_timeout(reply: Any) -> bool:
    """zenoh ends a timed-out query with an error reply ``Timeout`` of its own.

    It comes from either side (measured: sometimes with no replier, sometimes with the
    emulator's zid); the control server itself never replies with an error.
    """
    if reply.ok is not None or reply.err is None:
        return False
    try:
        return bool(reply.err.payload.to_string() == "Timeout")
    except Exception:  # not text: not zenoh's timeout
        return False


def _why_silent(session: Any, keys: RoverKeys, port: int, timeout_s: float) -> str:
    """A peer is connected but no control reply came: say what is alive there."""
    where = endpoint(port)
    try:
        found = sorted(
            str(r.ok.key_expr)
            for r in session.liveliness().get("rover/*/alive/*", timeout=DIAGNOSIS_S)
            if r.ok is not None
        )
    except Exception:  # diagnosis only
        found = []
    if keys.alive_emulator in found:
        return (f"the emulator of rover {keys.rover_id} on {where} is alive but did not "
                f"answer within {timeout_s:g} s")
    if found:
        return (f"no emulator answering on {where} (rover {keys.rover_id}); "
                f"alive there: {', '.join(found)}")
    return f"no emulator answering on {where} (rover {keys.rover_id})"


# ---------------------------------------------------------------------------------------------
# Command line

def _int_or_text(text: str) -> int | str:
    try:
        return int(text)
    except ValueError:
        return text


def _float_or_text(text: str) -> float | str:
    try:
        return float(text)
    except ValueError:
        return text


def add_arguments(parser: argparse.ArgumentParser, verb: str) -> None:
    """Add the options of ``verb`` (``inject``, ``clear`` or ``status``) to ``parser``."""
    if verb not in VERBS:
        raise ValueError(f"verb must be one of {', '.join(VERBS)}, got {verb!r}")
    if verb == "inject":
        parser.add_argument("--wheel", type=_int_or_text, required=True, metavar="N",
                            help="wheel 1-4 (1 front left, 2 front right, 3 rear left, "
                                 "4 rear right)")
        parser.add_argument("--model", required=True, metavar="A|B",
                            help="short-circuit model: A (R, L scale) or B (also Ke, Kt)")
        parser.add_argument("--ratio", type=_float_or_text, required=True, metavar="R",
                            help="shorted fraction of the turns, in [0, 1)")
        parser.add_argument("--ramp", dest="ramp_s", type=_float_or_text, default=0.0,
                            metavar="S", help="grow linearly over S s of simulated time "
                                              "(default 0: abrupt)")
        parser.add_argument("--add", action="store_true",
                            help="add this short to the wheel's present one(s) instead of "
                                 "replacing them")
    elif verb == "clear":
        parser.add_argument("--wheel", type=_int_or_text, default=None, metavar="N",
                            help="wheel 1-4 to clear (default: every wheel)")
    parser.add_argument("--rover", default=DEFAULT_ROVER_ID, metavar="ID",
                        help=f"rover id (default {DEFAULT_ROVER_ID})")
    parser.add_argument("--zenoh-port", type=int, default=EMULATOR_PORT, metavar="PORT",
                        help=f"the emulator's zenoh port on 127.0.0.1 (default {EMULATOR_PORT})")
    parser.add_argument("--zenoh-user", default=None, metavar="USER",
                        help="zenoh user name, if the emulator requires authentication")
    parser.add_argument("--zenoh-password", default=None, metavar="PASSWORD",
                        help="zenoh password (visible to other local users in the process "
                             "list: prefer --zenoh-credentials)")
    parser.add_argument("--zenoh-credentials", default=None, metavar="FILE",
                        help="file with one user:password line")
    parser.add_argument("--timeout", dest="timeout_s", type=float, default=DEFAULT_TIMEOUT_S,
                        metavar="S", help=f"give up after S seconds (default {DEFAULT_TIMEOUT_S})")
    parser.add_argument("--json", action="store_true", help="print the reply as JSON")


def request_from_args(args: argparse.Namespace) -> ControlRequest:
    """The request the parsed command line asks for (raises ``ControlError``)."""
    verb = args.verb
    if verb == "inject":
        model = args.model
        if isinstance(model, str) and model in ("a", "b"):
            model = model.upper()
        try:
            return request_from_dict({"op": "inject", "wheel": args.wheel, "model": model,
                                      "ratio": args.ratio, "ramp_s": args.ramp_s,
                                      "add": bool(getattr(args, "add", False))})
        except ControlError as exc:
            raise ControlError(_option_names(str(exc))) from None
    if verb == "clear":
        try:
            return request_from_dict({"op": "clear", "wheel": args.wheel})
        except ControlError as exc:
            raise ControlError(_option_names(str(exc))) from None
    if verb == "status":
        return StatusRequest()
    raise ControlError(f"unknown control verb {verb!r}")


#: the schema's field names -> this command line's options, for error messages
_OPTION_NAMES = {"wheel": "--wheel", "model": "--model", "ratio": "--ratio", "ramp_s": "--ramp"}


def _option_names(message: str) -> str:
    """A schema error in the words of this command line (``--ramp must ...``)."""
    head, sep, rest = message.partition(" must ")
    return f"{_OPTION_NAMES.get(head, head)}{sep}{rest}" if sep else message


def auth_from_args(args: argparse.Namespace) -> UserPassword | None:
    """Credentials from ``--zenoh-user``/``--zenoh-password`` or ``--zenoh-credentials``;
    with neither, the session credential of the emulator on ``--zenoh-port``, if any."""
    user, password, path = args.zenoh_user, args.zenoh_password, args.zenoh_credentials
    if path is not None:
        if user is not None or password is not None:
            raise ZenohSetupError("give --zenoh-credentials or --zenoh-user/--zenoh-password, "
                                  "not both")
        check_private_file(path, "credentials file")
        return read_credentials_file(path)
    if user is None and password is None:
        return find_session_credentials(args.zenoh_port)
    if user is None or password is None:
        raise ZenohSetupError("give both --zenoh-user and --zenoh-password")
    return UserPassword(user, password)


def format_status(report: StatusReport) -> list[str]:
    """Lines for people: time, frames per wheel, active faults."""
    lines = [f"rover {report.rover}, simulated time {report.t_s:.3f} s"]
    if report.frames_sent:
        per_wheel = ", ".join(f"wheel {w} {n}" for w, n in report.frames_sent.items())
        total = sum(report.frames_sent.values())
        lines.append(f"frames sent: {per_wheel} (total {total})")
    else:
        lines.append("frames sent: none")
    if report.faults:
        lines.append("active faults:")
        lines.extend(f"  {fault.describe()}" for fault in report.faults)
    else:
        lines.append("active faults: none")
    return lines


def _error(message: str) -> None:
    print(f"error: {message}", file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    """Carry out ``inject``, ``clear`` or ``status``; return the exit code."""
    try:
        request = request_from_args(args)
        check_port(args.zenoh_port)
        auth = auth_from_args(args)
        RoverKeys(args.rover)
        if not (math.isfinite(args.timeout_s) and args.timeout_s > 0):
            raise ControlError(f"timeout must be a number > 0, got {args.timeout_s!r}")
    except (ControlError, KeyExprError, ZenohSetupError, PrivateFileError) as exc:
        _error(str(exc))
        return EXIT_USAGE
    try:
        reply = send_request(request, rover_id=args.rover, port=args.zenoh_port, auth=auth,
                             timeout_s=args.timeout_s)
    except EmulatorUnreachable as exc:
        _error(str(exc))
        return EXIT_UNREACHABLE
    except (ZenohSetupError, ControlError) as exc:
        _error(str(exc))
        return EXIT_REFUSED
    if args.json:
        print(json.dumps(reply_to_dict(reply), indent=2))
    if not reply.ok:
        _error(reply.error or "the emulator refused the request")
        return EXIT_REFUSED
    if args.json:
        return EXIT_OK
    if isinstance(request, StatusRequest):
        if reply.status is None:
            _error("the emulator's status reply carries no status")
            return EXIT_REFUSED
        print("\n".join(format_status(reply.status)))
    elif isinstance(request, (InjectRequest, ClearRequest)):
        print(reply.message or f"done: {describe_request(request)}")
    return EXIT_OK
