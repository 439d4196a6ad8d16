"""Fault injection over MAVLink: MAV_CMD_INJECT_FAILURE (420) for the emulator's wheel motors.

A test operator (MAVProxy, a MAVSDK Failure plugin, a script) sends COMMAND_LONG with
``command`` 420 to the emulator. Each command decodes to the same :mod:`protocols.control`
requests the zenoh channel carries and goes through the same ``handle(request) ->
ControlReply`` (:meth:`emulator.runtime.EmulatorCore.handle`):

==========  =================================================================================
param1      failure unit: must be 101 (FAILURE_UNIT_SYSTEM_MOTOR); anything else: UNSUPPORTED
param2      failure type, see the table below; the others: UNSUPPORTED
param3      instance: wheel 1-4, or 0 for all four wheels
param4      shorted fraction delta, 0 < delta < 1; 0 or NaN: :data:`DEFAULT_RATIO` (0.3)
param5      short-circuit model, 1 = Model A, 2 = Model B; 0 or NaN: :data:`DEFAULT_MODEL` (B)
param6      WRONG: ramp in seconds (0 or NaN: abrupt); INTERMITTENT: period in seconds
            (0 or NaN: :data:`DEFAULT_PERIOD_S`, 2 s)
param7      INTERMITTENT: duty fraction in (0, 1] (0 or NaN: :data:`DEFAULT_DUTY`, 0.5)
==========  =================================================================================

================  ==========================================================================
failure type      what the emulator does
================  ==========================================================================
0 OK              clear the wheel's faults (instance 0: every wheel's)
4 WRONG           a winding short: the motor runs, but consistently wrong
7 INTERMITTENT    a winding short that is on for ``duty`` of every ``period`` seconds
1, 2, 3, 5, 6     OFF, STUCK, GARBAGE, SLOW, DELAYED: not a winding short; UNSUPPORTED
================  ==========================================================================

A new short replaces the wheel's present short, as ``rover-hil inject`` does. MAVSDK's
Failure plugin leaves param4-7 unset (NaN, MAVLink's "no value"), hence the defaults.

Every command addressed to this system (target_system ours or 0, target_component ours or 0)
gets a COMMAND_ACK (ACCEPTED, DENIED when the emulator refuses, FAILED when it raised,
UNSUPPORTED, COMMAND_LONG_ONLY for COMMAND_INT) and a STATUSTEXT with the emulator's message.
The endpoint also looks like a vehicle to ground-station libraries: it sends a HEARTBEAT at
1 Hz (MAV_TYPE_GROUND_ROVER, MAV_AUTOPILOT_GENERIC, component 1) to every operator heard from
in the last :data:`PEER_TIMEOUT_S`, and answers PARAM_REQUEST_READ / PARAM_REQUEST_LIST with
its one parameter ``SYS_FAILURE_EN`` (int32 1: injection enabled), which MAVSDK reads first.

Robustness: each UDP datagram is parsed on its own by a fresh parser, so a truncated header or
garbage in one datagram cannot swallow the frames of the next. Dropped frames and garbage are
counted (:class:`InjectCounters`); warnings about them are rate-limited
(:data:`WARNING_INTERVAL_S`), with the number suppressed in between.

Authentication: commands are accepted only in MAVLink 2 frames signed with the configured key,
or, with ``allow_unsigned`` (an explicit insecure switch), unsigned too. Frames that fail are
dropped without an answer. :class:`SignatureGate` verifies the signature *before* it looks at or
stores the frame's timestamp; pymavlink's own check stores the timestamp first, so one forged
frame with a future timestamp would lock the real operator out (NOTES.md, docs/mavlink.md).
The gate's replay state (the last accepted timestamp of each link) survives restarts: the UDP
adapter keeps it in ``<key file>.links`` (0600, written atomically), so a signed command
captured before a restart is still refused after it.

:class:`InjectCore` is the sans-I/O core (datagram bytes and a time in, reply bytes out);
:class:`MavlinkInjectServer` is the UDP adapter, polled from the emulator's loop::

    with MavlinkInjectServer(key_file="gcs.key") as server:
        while running:
            step_simulation(dt_s)
            server.poll(core.handle)   # handle(ControlRequest) -> ControlReply

The key file holds 32 raw bytes or 64 hex characters, like the ground station's, and must not
be accessible by other users; key parsing and the signature check are
:mod:`protocols.mavlink_signing`, shared with the ground station.
"""

from __future__ import annotations

import json
import logging
import math
import os
import select
import socket
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum
from os import PathLike
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2
from pymavlink.dialects.v20.common import MAVLink
from pymavlink.dialects.v20.common import MAVLink_message as Message

from emulator.errors import EmulatorError
from protocols import mavlink_signing as _signing
from protocols.control import (
    ClearRequest,
    ControlError,
    ControlReply,
    ControlRequest,
    InjectRequest,
)
from protocols.domain import WHEELS, ShortModel
from protocols.loopback import is_loopback_host
from protocols.mavlink_signing import KEY_LEN as KEY_LEN
from protocols.mavlink_signing import SIGNING_EPOCH_UNIX_S as SIGNING_EPOCH_UNIX_S
from protocols.mavlink_signing import SIGNING_TICKS_PER_S as SIGNING_TICKS_PER_S
from protocols.mavlink_signing import signing_timestamp as signing_timestamp
from protocols.private_files import PrivateFileError, check_private_file, write_private_file

log = logging.getLogger(__name__)

DEFAULT_URL = "udpin:127.0.0.1:14560"
COMPONENT_ID = 1
#: a new signing stream may start at most this far behind our clock (MAVLink spec: 1 min)
NEW_STREAM_MAX_AGE_S = 60.0
#: datagrams handled by one poll at most, so a flood cannot starve the simulation
MAX_DATAGRAMS_PER_POLL = 32
_UDP_MAX = 65535
#: one warning per kind of dropped traffic at most this often (s); the rest are counted
WARNING_INTERVAL_S = 10.0
#: HEARTBEAT period (s) and how long an operator counts as present after its last frame (s)
HEARTBEAT_PERIOD_S = 1.0
PEER_TIMEOUT_S = 10.0
#: operators that get heartbeats at most (the oldest is forgotten first)
MAX_PEERS = 8
#: defaults for the parameters a MAVSDK Failure plugin leaves at 0
DEFAULT_RATIO = 0.3
DEFAULT_MODEL = ShortModel.B
DEFAULT_PERIOD_S = 2.0
DEFAULT_DUTY = 0.5
#: the one parameter: MAVSDK's Failure plugin reads it before it injects
FAILURE_ENABLE_PARAM = "SYS_FAILURE_EN"
#: suffix of the replay-state file written next to the key file
LINK_STATE_SUFFIX = ".links"

#: param5 -> model
MODEL_CODES: dict[int, ShortModel] = {1: ShortModel.A, 2: ShortModel.B}

Handler = Callable[[ControlRequest], ControlReply]


class InjectError(EmulatorError):
    """Base of the MAVLink injection errors."""


class InjectConfigError(InjectError, ValueError):
    """A key, URL or option the injection endpoint refuses to run with."""


class SignatureVerdict(Enum):
    """What the signing gate made of one frame. Only ``OK`` changes the gate's state."""

    OK = "ok"
    UNSIGNED = "unsigned"
    BAD_SIGNATURE = "bad signature"
    REPLAYED = "replayed or out of order"
    STALE_STREAM = "new stream too old"
    NOT_V2 = "not a MAVLink 2 frame"


def parse_key(data: bytes) -> bytes:
    """32 raw bytes, or 64 hex characters (whitespace ignored) -> the key; else raise."""
    try:
        return _signing.parse_key(data)
    except _signing.MavlinkKeyError as exc:
        raise InjectConfigError(str(exc)) from None


def load_key_file(path: str | PathLike[str]) -> bytes:
    """Read a key file (see :func:`parse_key`); refuse one other users may read."""
    try:
        check_private_file(path, "signing key file")
        return _signing.load_key_file(path)
    except (_signing.MavlinkKeyError, PrivateFileError) as exc:
        raise InjectConfigError(str(exc)) from None


Stream = tuple[int, int, int]


@dataclass
class SignatureGate:
    """MAVLink 2 signature check that verifies first and only then touches replay state.

    ``stream_timestamps`` maps ``(link_id, system, component)`` to the last accepted timestamp.
    A frame passes if its signature matches ``key`` and its timestamp is above its stream's
    last one (a new stream: not more than :data:`NEW_STREAM_MAX_AGE_S` behind ``now``).
    ``revision`` counts accepted frames (the adapter saves the state when it moved).
    """

    key: bytes
    stream_timestamps: dict[Stream, int] = field(default_factory=dict)
    revision: int = 0

    def check(self, frame: bytes, now_unix_s: float) -> SignatureVerdict:
        """Judge one complete frame; on ``OK`` its stream timestamp advances."""
        if not _signing.is_v2_frame(frame):
            return SignatureVerdict.NOT_V2
        if not frame[2] & _signing.IFLAG_SIGNED:
            return SignatureVerdict.UNSIGNED
        # 1. signature first (a malformed frame has no valid signature either)
        block = _signing.verified_block(frame, self.key)
        if block is None:
            return SignatureVerdict.BAD_SIGNATURE
        # 2. only an authentic frame may say anything about time
        stream, timestamp = block.stream, block.timestamp
        last = self.stream_timestamps.get(stream)
        if last is not None:
            if timestamp <= last:
                return SignatureVerdict.REPLAYED
        else:
            newest = max(self.stream_timestamps.values(), default=0)
            reference = max(signing_timestamp(now_unix_s), newest)
            if timestamp + NEW_STREAM_MAX_AGE_S * SIGNING_TICKS_PER_S < reference:
                return SignatureVerdict.STALE_STREAM
        self.stream_timestamps[stream] = timestamp
        self.revision += 1
        return SignatureVerdict.OK


def link_state_to_json(timestamps: dict[Stream, int]) -> str:
    """The replay state as JSON: ``{"links": [[link_id, system, component, timestamp], ...]}``."""
    return json.dumps({"links": [[*s, t] for s, t in sorted(timestamps.items())]})


def link_state_from_json(text: str | bytes) -> dict[Stream, int]:
    """Inverse of :func:`link_state_to_json`; raises ``ValueError`` on anything else."""
    data = json.loads(text)
    links = data.get("links") if isinstance(data, dict) else None
    if not isinstance(links, list):
        raise ValueError("expected {\"links\": [...]}")
    out: dict[Stream, int] = {}
    for row in links:
        if not (isinstance(row, list) and len(row) == 4
                and all(type(v) is int and v >= 0 for v in row)
                and row[0] < 256 and row[1] < 256 and row[2] < 256 and row[3] < 1 << 48):
            raise ValueError(f"bad link entry {row!r}")
        out[(row[0], row[1], row[2])] = max(row[3], out.get((row[0], row[1], row[2]), 0))
    return out


class _Unsupported(Exception):
    pass


class _Denied(Exception):
    pass


def _whole(value: float) -> int | None:
    return int(value) if math.isfinite(value) and value == int(value) else None


def _given(value: float) -> bool:
    """False for a parameter left unset: 0, or NaN (MAVLink's "no value")."""
    return not (math.isnan(value) or value == 0)


def _wheels(msg: Any) -> tuple[int, ...]:
    """param3: a wheel 1-4, or 0 for all four."""
    instance = _whole(msg.param3)
    if instance == 0:
        return tuple(WHEELS)
    if instance in WHEELS:
        return (int(instance),)
    raise _Denied(f"instance {msg.param3:g} is not a wheel (1-4, 0 for all)")


def _short_parameters(msg: Any) -> tuple[ShortModel, float]:
    """param5 (model) and param4 (ratio), with the defaults for unset ones."""
    ratio = float(msg.param4) if _given(msg.param4) else DEFAULT_RATIO
    if not (math.isfinite(ratio) and 0.0 < ratio < 1.0):
        raise _Denied(f"param4 must be the shorted fraction, 0 < delta < 1, got {ratio:g}")
    code = _whole(msg.param5)
    model = DEFAULT_MODEL if not _given(msg.param5) else (
        MODEL_CODES.get(code) if code is not None else None)
    if model is None:
        raise _Denied(f"param5 must be the model, 1 (A) or 2 (B), got {msg.param5:g}")
    return model, ratio


def decode_command(msg: Any) -> tuple[ControlRequest, ...]:
    """COMMAND_LONG 420 -> the control requests it means (see the module docstring).

    Raises ``_Unsupported`` (unit or type this emulator does not model) or ``_Denied`` (bad
    parameters), with a message for the operator.
    """
    if msg.param1 != mavlink2.FAILURE_UNIT_SYSTEM_MOTOR:
        raise _Unsupported(f"failure unit {msg.param1:g} unsupported; only 101 (motor)")
    wheels = _wheels(msg)
    failure_type = _whole(msg.param2)
    if failure_type == mavlink2.FAILURE_TYPE_OK:
        return (ClearRequest(None if len(wheels) > 1 else wheels[0]),)
    if failure_type not in (mavlink2.FAILURE_TYPE_WRONG, mavlink2.FAILURE_TYPE_INTERMITTENT):
        entry = mavlink2.enums["FAILURE_TYPE"].get(failure_type if failure_type is not None
                                                   else -1)
        label = entry.name.removeprefix("FAILURE_TYPE_") if entry is not None else "?"
        raise _Unsupported(f"failure type {msg.param2:g} ({label}) unsupported; "
                           "0 clears, 4 WRONG and 7 INTERMITTENT short")
    model, ratio = _short_parameters(msg)
    try:
        if failure_type == mavlink2.FAILURE_TYPE_WRONG:
            ramp_s = float(msg.param6) if _given(msg.param6) else 0.0
            return tuple(InjectRequest(w, model, ratio, ramp_s=ramp_s) for w in wheels)
        period_s = float(msg.param6) if _given(msg.param6) else DEFAULT_PERIOD_S
        duty = float(msg.param7) if _given(msg.param7) else DEFAULT_DUTY
        if not period_s > 0:
            raise _Denied(f"param6 must be the period in s, > 0, got {msg.param6:g}")
        return tuple(InjectRequest(w, model, ratio, period_s=period_s, duty=duty)
                     for w in wheels)
    except ControlError as exc:
        raise _Denied(str(exc)) from None


class _Sink:
    """A write-only file for the encoder: collects the packed frames."""

    def __init__(self) -> None:
        self.frames: list[bytes] = []

    def write(self, data: bytes) -> None:
        self.frames.append(bytes(data))


@dataclass
class InjectCounters:
    """What happened to incoming traffic, for the emulator's status output."""

    datagrams: int = 0
    commands: int = 0
    #: datagrams holding bytes that are not MAVLink (each counted once)
    garbage_datagrams: int = 0
    dropped: dict[SignatureVerdict, int] = field(default_factory=dict)
    handler_errors: int = 0
    #: warnings not logged because one of their kind was logged recently
    warnings_suppressed: int = 0

    def drop(self, verdict: SignatureVerdict) -> None:
        self.dropped[verdict] = self.dropped.get(verdict, 0) + 1


class WarningLimiter:
    """At most one log line per kind and ``interval_s``; the rest are counted (time passed in)."""

    def __init__(self, interval_s: float = WARNING_INTERVAL_S) -> None:
        self.interval_s = interval_s
        self._last: dict[str, float] = {}
        self._held: dict[str, int] = {}
        self.suppressed = 0

    def warn(self, kind: str, now_s: float, text: str, *args: object) -> bool:
        """Log ``text % args`` unless ``kind`` was logged less than ``interval_s`` ago."""
        last = self._last.get(kind)
        if last is not None and now_s - last < self.interval_s:
            self._held[kind] = self._held.get(kind, 0) + 1
            self.suppressed += 1
            return False
        held = self._held.pop(kind, 0)
        self._last[kind] = now_s
        log.warning(text + (f" ({held} more like it not shown)" if held else ""), *args)
        return True


def _param_int32_bytewise(value: int) -> float:
    """An int32 parameter in PARAM_VALUE's float field, bit for bit (PX4/MAVSDK encoding)."""
    return float(struct.unpack("<f", struct.pack("<i", value))[0])


class InjectCore:
    """Sans-I/O MAVLink injection endpoint: datagrams and a time in, reply frames out.

    Parameters
    ----------
    system_id
        This emulator's MAVLink system id (commands for other systems are ignored).
    key
        32-byte signing key; replies are signed with it.
    allow_unsigned
        Insecure: accept unsigned commands too. Required if there is no key.
    link_state
        Replay state of earlier runs (:func:`link_state_from_json`).
    """

    def __init__(self, system_id: int = 1, key: bytes | None = None, *,
                 allow_unsigned: bool = False,
                 link_state: dict[Stream, int] | None = None) -> None:
        if key is None and not allow_unsigned:
            raise InjectConfigError(
                "refusing to accept fault injection without a signing key; give a key file, "
                "or the explicit insecure switch to accept unsigned commands")
        if not 1 <= system_id <= 255:
            raise InjectConfigError(f"system id must be 1-255, got {system_id}")
        self.system_id = system_id
        self.allow_unsigned = allow_unsigned
        self.gate = None if key is None else SignatureGate(key, dict(link_state or {}))
        self.counters = InjectCounters()
        self.warnings = WarningLimiter()
        #: whether the last datagram held an authenticated frame (its sender is an operator)
        self.heard_authentic = False
        self._sink = _Sink()
        self._encoder = MAVLink(self._sink, srcSystem=system_id, srcComponent=COMPONENT_ID)
        if key is not None:
            self._encoder.signing.secret_key = key
            self._encoder.signing.sign_outgoing = True

    @staticmethod
    def _parse(data: bytes) -> tuple[list[Any], bool]:
        """The messages of one datagram, parsed on their own; and whether garbage was seen."""
        parser = MAVLink(None)
        parser.robust_parsing = True
        try:
            messages = parser.parse_buffer(data) or []
        except mavlink2.MAVError:
            return [], True
        good = [m for m in messages if m.get_type() != "BAD_DATA"]
        leftover = len(parser.buf) - parser.buf_index > 0  # a frame cut short
        return good, len(good) != len(messages) or leftover

    def datagram(self, data: bytes, now_unix_s: float, handle: Handler) -> list[bytes]:
        """Handle one UDP datagram; return the frames to send back to its sender.

        A datagram that is answered or carries an authenticated frame marks its sender as
        present (:attr:`heard_authentic`).
        """
        self.counters.datagrams += 1
        self.heard_authentic = False
        replies: list[bytes] = []
        messages, garbage = self._parse(data)
        if garbage:
            self.counters.garbage_datagrams += 1
            self.warnings.warn("garbage", now_unix_s,
                               "ignored bytes that are not MAVLink (%d bytes)", len(data))
        for msg in messages:
            verdict = self._authenticate(bytes(msg.get_msgbuf()), now_unix_s)
            if verdict is not SignatureVerdict.OK:
                self.counters.drop(verdict)
                self.warnings.warn(verdict.name, now_unix_s, "dropped %s from %d/%d: %s",
                                   msg.get_type(), msg.get_srcSystem(),
                                   msg.get_srcComponent(), verdict.value)
                continue
            self.heard_authentic = True
            replies.extend(self._dispatch(msg, now_unix_s, handle))
        self.counters.warnings_suppressed = self.warnings.suppressed
        return replies

    def _authenticate(self, frame: bytes, now_unix_s: float) -> SignatureVerdict:
        signed = len(frame) > 2 and frame[0] == mavlink2.PROTOCOL_MARKER_V2 and bool(
            frame[2] & mavlink2.MAVLINK_IFLAG_SIGNED)
        if self.gate is not None and (signed or not self.allow_unsigned):
            return self.gate.check(frame, now_unix_s)
        return SignatureVerdict.OK if self.allow_unsigned else SignatureVerdict.UNSIGNED

    def _for_us(self, msg: Any) -> bool:
        return msg.target_system in (0, self.system_id) and msg.target_component in (
            0, COMPONENT_ID)

    def _dispatch(self, msg: Any, now_unix_s: float, handle: Handler) -> list[bytes]:
        kind = msg.get_type()
        if kind in ("PARAM_REQUEST_READ", "PARAM_REQUEST_LIST"):
            return self._param(msg, now_unix_s)
        if kind not in ("COMMAND_LONG", "COMMAND_INT") or not self._for_us(msg):
            return []
        if kind == "COMMAND_INT":
            if msg.command != mavlink2.MAV_CMD_INJECT_FAILURE:
                return self._ack(msg, mavlink2.MAV_RESULT_UNSUPPORTED, "", now_unix_s)
            return self._ack(msg, mavlink2.MAV_RESULT_COMMAND_LONG_ONLY,
                             "inject failure: send it as COMMAND_LONG", now_unix_s)
        if msg.command != mavlink2.MAV_CMD_INJECT_FAILURE:
            return self._ack(msg, mavlink2.MAV_RESULT_UNSUPPORTED, "", now_unix_s)
        self.counters.commands += 1
        try:
            requests = decode_command(msg)
        except _Unsupported as exc:
            return self._ack(msg, mavlink2.MAV_RESULT_UNSUPPORTED, str(exc), now_unix_s)
        except _Denied as exc:
            return self._ack(msg, mavlink2.MAV_RESULT_DENIED, str(exc), now_unix_s)
        texts = []
        for request in requests:
            try:
                reply = handle(request)
            except Exception as exc:  # a bad request must not stop the rover twin
                self.counters.handler_errors += 1
                log.exception("fault injection %r failed", request)
                return self._ack(msg, mavlink2.MAV_RESULT_FAILED,
                                 str(exc) or type(exc).__name__, now_unix_s)
            if not reply.ok:
                return self._ack(msg, mavlink2.MAV_RESULT_DENIED, reply.error or "refused",
                                 now_unix_s)
            texts.append(reply.message)
        return self._ack(msg, mavlink2.MAV_RESULT_ACCEPTED, "; ".join(t for t in texts if t),
                         now_unix_s)

    def _param(self, msg: Any, now_unix_s: float) -> list[bytes]:
        if not self._for_us(msg):
            return []
        if msg.get_type() == "PARAM_REQUEST_READ":
            name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(
                "ascii", "replace")
            if msg.param_index == -1 and name.rstrip("\x00") != FAILURE_ENABLE_PARAM:
                return []
            if msg.param_index not in (-1, 0):
                return []
        enc = self._encoder
        self._stamp(now_unix_s)
        enc.send(enc.param_value_encode(FAILURE_ENABLE_PARAM.encode("ascii"),
                                        _param_int32_bytewise(1),
                                        mavlink2.MAV_PARAM_TYPE_INT32, 1, 0))
        return self._take()

    def heartbeat(self, now_unix_s: float) -> list[bytes]:
        """One HEARTBEAT frame: a ground rover, active, component :data:`COMPONENT_ID`."""
        enc = self._encoder
        self._stamp(now_unix_s)
        enc.send(enc.heartbeat_encode(mavlink2.MAV_TYPE_GROUND_ROVER,
                                      mavlink2.MAV_AUTOPILOT_GENERIC, 0, 0,
                                      mavlink2.MAV_STATE_ACTIVE))
        return self._take()

    def _stamp(self, now_unix_s: float) -> None:
        enc = self._encoder
        if enc.signing.sign_outgoing:
            enc.signing.timestamp = max(enc.signing.timestamp, signing_timestamp(now_unix_s))

    def _take(self) -> list[bytes]:
        frames, self._sink.frames = self._sink.frames, []
        return frames

    def _ack(self, msg: Any, result: int, text: str, now_unix_s: float) -> list[bytes]:
        enc = self._encoder
        self._stamp(now_unix_s)
        out: list[Message] = [enc.command_ack_encode(
            msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())]
        if text:
            severity = (mavlink2.MAV_SEVERITY_INFO if result == mavlink2.MAV_RESULT_ACCEPTED
                        else mavlink2.MAV_SEVERITY_WARNING)
            clean = "".join(c if 32 <= ord(c) < 127 else "?" for c in text)[:50]
            out.append(enc.statustext_encode(severity, clean.encode("ascii")))
        for m in out:
            enc.send(m)
        return self._take()


def check_bind_url(url: str, *, allow_remote: bool = False) -> tuple[str, int]:
    """``udpin:HOST:PORT`` -> ``(host, port)``; a non-loopback host needs ``allow_remote``."""
    scheme, _, rest = url.partition(":")
    host, sep, port_text = rest.rpartition(":")
    if scheme != "udpin" or not sep or not host or not port_text.isdigit():
        raise InjectConfigError(f"injection endpoint must be udpin:HOST:PORT, got {url!r}")
    port = int(port_text)
    if port > 65535:
        raise InjectConfigError(f"bad port in {url!r}")
    if not is_loopback_host(host) and not allow_remote:
        raise InjectConfigError(
            f"{host} is not a loopback address; the injection endpoint stays on this machine "
            "unless the allow-remote flag is given")
    return ("127.0.0.1" if host.lower() == "localhost" else host), port


def link_state_path(key_file: str | PathLike[str]) -> Path:
    """The replay-state file kept beside ``key_file``."""
    p = Path(key_file)
    return p.with_name(p.name + LINK_STATE_SUFFIX)


def load_link_state(path: Path) -> dict[Stream, int]:
    """Read a replay-state file (none yet: empty); refuse a shared or unreadable one."""
    if not path.exists():
        return {}
    try:
        check_private_file(path, "signing link state file")
        return link_state_from_json(path.read_bytes())
    except PrivateFileError as exc:
        raise InjectConfigError(str(exc)) from None
    except (OSError, ValueError) as exc:
        raise InjectConfigError(
            f"signing link state file {os.fspath(path)!r} is unreadable ({exc}); remove it to "
            "start afresh (signed commands up to a minute old are then accepted once more)"
        ) from None


class MavlinkInjectServer:
    """UDP adapter around :class:`InjectCore`: replies go to each datagram's sender.

    Parameters mirror :class:`InjectCore`, plus ``url`` (``udpin:127.0.0.1:14560``; loopback
    only unless ``allow_remote``), ``key_file`` (its replay state is kept beside it, see
    :func:`link_state_path`) and ``clock`` (Unix seconds, for the signing clock and the
    heartbeat; the adapter is the only place that reads it).
    """

    def __init__(self, url: str = DEFAULT_URL, system_id: int = 1,
                 key_file: str | PathLike[str] | None = None, *, allow_unsigned: bool = False,
                 allow_remote: bool = False, clock: Callable[[], float] = time.time) -> None:
        host, port = check_bind_url(url, allow_remote=allow_remote)
        key = None if key_file is None else load_key_file(key_file)
        self._state_path = None if key_file is None else link_state_path(key_file)
        state = {} if self._state_path is None else load_link_state(self._state_path)
        self.core = InjectCore(system_id, key, allow_unsigned=allow_unsigned, link_state=state)
        self._saved_revision = 0
        self._saved_at = -math.inf
        self._clock = clock
        self._peers: dict[tuple[str, int], float] = {}
        self._next_heartbeat = -math.inf
        self._sock: socket.socket | None = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.bind((host, port))
            self._sock.setblocking(False)
        except OSError:
            self.close()
            raise

    @property
    def address(self) -> tuple[str, int]:
        """The bound ``(host, port)`` (useful with port 0)."""
        if self._sock is None:
            raise InjectError("the injection endpoint is closed")
        host, port = self._sock.getsockname()[:2]
        return str(host), int(port)

    @property
    def closed(self) -> bool:
        return self._sock is None

    @property
    def peers(self) -> tuple[tuple[str, int], ...]:
        """Operators heard from recently (they get heartbeats)."""
        return tuple(self._peers)

    def poll(self, handle: Handler, timeout_s: float = 0.0) -> int:
        """Handle the datagrams waiting now (waiting up to ``timeout_s`` for the first one),
        send the heartbeat when due and save the replay state when it moved.

        Calls ``handle`` in the calling thread; returns the number of datagrams handled.
        """
        if self._sock is None:
            raise InjectError("the injection endpoint is closed")
        if timeout_s > 0:
            select.select([self._sock], [], [], timeout_s)
        done = 0
        commands = self.core.counters.commands
        while done < MAX_DATAGRAMS_PER_POLL:
            try:
                data, sender = self._sock.recvfrom(_UDP_MAX)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # e.g. ICMP port unreachable from an earlier reply
                done += 1
                continue
            done += 1
            now = self._clock()
            replies = self.core.datagram(data, now, handle)
            if self.core.heard_authentic:
                self._peers.pop(sender, None)
                self._peers[sender] = now
                while len(self._peers) > MAX_PEERS:
                    self._peers.pop(next(iter(self._peers)))
            self._send(replies, sender)
        now = self._clock()
        self._save_state(now, force=self.core.counters.commands != commands)
        self._heartbeat(now)
        return done

    def _send(self, frames: list[bytes], to: tuple[str, int]) -> None:
        assert self._sock is not None
        for frame in frames:
            try:
                self._sock.sendto(frame, to)
            except OSError:
                self.core.warnings.warn("send", self._clock(), "could not answer %s", to)

    def _heartbeat(self, now: float) -> None:
        for peer, seen in list(self._peers.items()):
            if now - seen > PEER_TIMEOUT_S:
                del self._peers[peer]
        if now < self._next_heartbeat or not self._peers:
            return
        self._next_heartbeat = now + HEARTBEAT_PERIOD_S
        frames = self.core.heartbeat(now)
        for peer in self._peers:
            self._send(frames, peer)

    def _save_state(self, now: float, force: bool = False) -> None:
        """Write the replay state if it moved: at once after a command, else once a second."""
        gate = self.core.gate
        if self._state_path is None or gate is None or gate.revision == self._saved_revision:
            return
        if not force and now - self._saved_at < 1.0:
            return
        try:
            write_private_file(self._state_path,
                               link_state_to_json(gate.stream_timestamps).encode())
        except OSError as exc:
            self.core.warnings.warn("state", now, "could not save %s: %s", self._state_path,
                                    exc)
            return
        self._saved_revision, self._saved_at = gate.revision, now

    def close(self) -> None:
        """Save the replay state and close the socket; harmless if already closed."""
        sock, self._sock = self._sock, None
        if sock is not None:
            if hasattr(self, "core"):
                self._save_state(self._clock(), force=True)
            sock.close()

    def __enter__(self) -> MavlinkInjectServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
