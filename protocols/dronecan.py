"""DroneCAN as both sides speak it: transfers to CAN frames and back, and the [rover] file.

Only the ``dronecan`` package's DSDL serialisation and its transfer code
(``dronecan.transport.Transfer``: tail bytes, toggle, transfer CRC) are used; never its drivers
(its python-can driver is broken with python-can 4.6, and its ``mcast:`` driver sends with TTL
1, off this machine). The frames travel on an ordinary python-can bus opened by
:mod:`protocols.bus`, by default a second interface-local ``udp_multicast`` group
(:data:`DRONECAN_CHANNEL`) with hop limit 0.

- :func:`encode` turns a DSDL object into ``(can_id, data)`` frames (29-bit IDs);
- :class:`TransferAssembler` collects frames into whole transfers (multi-frame, CRC checked)
  and counts what it had to drop, never raising on bad input; time is passed in;
- :class:`RoverDronecan` is the ``[rover]`` table of a motor file: gear ratio, which
  ``esc_index`` drives which wheel, and which quantities esc.Status carries.

Nothing here opens a socket or reads a clock (importing ``dronecan`` loads its driver modules,
which stay unused). ``dronecan`` is an optional dependency (``rover-hil[dronecan]``).
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from enum import Enum
from typing import Any, Final

from protocols.domain import WHEELS
from protocols.errors import ProtocolError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

#: Interface-local IPv6 group of the DroneCAN bus; the last 64 bits spell "roverhdc".
DRONECAN_CHANNEL: Final = "ff11::726f:7665:7268:6463"
#: DroneCAN node id of the emulated rover's ESC node.
DEFAULT_NODE_ID: Final = 42
#: A partial multi-frame transfer older than this is dropped (s).
TRANSFER_TIMEOUT_S: Final = 1.0
#: CAN ID bits of a DroneCAN frame (29-bit extended IDs only).
_EXT_MASK: Final = 0x1FFFFFFF


class DronecanError(ProtocolError):
    """DroneCAN support cannot be used (package missing) or a file is wrong."""


class RoverFileError(DronecanError, ValueError):
    """A ``[rover]`` table that does not describe the rover's DroneCAN side."""


def load_dronecan() -> Any:
    """The ``dronecan`` module, or :class:`DronecanError` saying how to install it."""
    try:
        import dronecan
    except ImportError:
        raise DronecanError("DroneCAN needs the dronecan package: "
                            "pip install 'rover-hil[dronecan]'") from None
    return dronecan


class EscQuantities(Enum):
    """What esc.Status ``voltage`` and ``current`` mean for a source.

    ``INPUT``: the ESC's input side, bus voltage and battery current (what real ESCs report);
    ``ARMATURE``: the motor's terminal voltage and armature current.
    """

    INPUT = "input"
    ARMATURE = "armature"


@dataclass(frozen=True)
class RoverDronecan:
    """The ``[rover]`` table: ``gear_ratio`` (motor turns per wheel turn), ``esc_index`` of
    wheels 1-4, ``esc_quantities`` (see :class:`EscQuantities`), ``bus_voltage_v`` (V, the
    ESC supply for :attr:`EscQuantities.INPUT`) and the emulated ESC node's ``node_id``.

    Example::

        [rover]
        gear_ratio = 1.0
        esc_index = [0, 1, 2, 3]    # wheel 1 is ESC 0, ...
        esc_quantities = "input"
        bus_voltage_v = 12.0
        node_id = 42
    """

    gear_ratio: float = 1.0
    esc_index: tuple[int, ...] = (0, 1, 2, 3)
    esc_quantities: EscQuantities = EscQuantities.INPUT
    bus_voltage_v: float = 12.0
    node_id: int = DEFAULT_NODE_ID
    wheel_of_esc: dict[int, int] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.gear_ratio) and self.gear_ratio > 0):
            raise RoverFileError(f"gear_ratio must be > 0, got {self.gear_ratio!r}")
        if (len(self.esc_index) != len(WHEELS) or len(set(self.esc_index)) != len(WHEELS)
                or not all(type(i) is int and 0 <= i <= 31 for i in self.esc_index)):
            raise RoverFileError(f"esc_index must be 4 different integers 0-31 (wheels 1-4), "
                                 f"got {list(self.esc_index)!r}")
        if not (math.isfinite(self.bus_voltage_v) and self.bus_voltage_v > 0):
            raise RoverFileError(f"bus_voltage_v must be > 0, got {self.bus_voltage_v!r}")
        if type(self.node_id) is not int or not 1 <= self.node_id <= 127:
            raise RoverFileError(f"node_id must be 1-127, got {self.node_id!r}")
        object.__setattr__(self, "wheel_of_esc",
                           {esc: wheel for esc, wheel in zip(self.esc_index, WHEELS)})

    def esc_of_wheel(self, wheel: int) -> int:
        return self.esc_index[WHEELS.index(wheel)]


_ROVER_KEYS = {"gear_ratio", "esc_index", "esc_quantities", "bus_voltage_v", "node_id"}


def parse_rover_file(text: str) -> RoverDronecan:
    """The ``[rover]`` table of a TOML file (other tables ignored; all keys optional)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise RoverFileError(f"not TOML: {exc}") from None
    table = data.get("rover", {})
    if not isinstance(table, dict):
        raise RoverFileError("[rover] must be a table")
    unknown = set(table) - _ROVER_KEYS
    if unknown:
        raise RoverFileError(f"unknown [rover] key(s): {', '.join(sorted(unknown))}")
    kwargs: dict[str, Any] = {}
    try:
        if "gear_ratio" in table:
            kwargs["gear_ratio"] = float(table["gear_ratio"])
        if "bus_voltage_v" in table:
            kwargs["bus_voltage_v"] = float(table["bus_voltage_v"])
        if "esc_index" in table:
            kwargs["esc_index"] = tuple(table["esc_index"])
        if "esc_quantities" in table:
            kwargs["esc_quantities"] = EscQuantities(table["esc_quantities"])
        if "node_id" in table:
            kwargs["node_id"] = table["node_id"]
    except (TypeError, ValueError) as exc:
        raise RoverFileError(f"[rover]: {exc}") from None
    return RoverDronecan(**kwargs)


# --------------------------------------------------------------------------- transfers


def encode(dronecan: Any, payload: Any, *, source_node_id: int, transfer_id: int,
           priority: int = 16, dest_node_id: int | None = None, service: bool = False,
           request: bool = False) -> list[tuple[int, bytes]]:
    """``(can_id, data)`` frames of one transfer (29-bit extended IDs, classic CAN)."""
    transfer = dronecan.transport.Transfer(
        payload=payload, source_node_id=source_node_id, dest_node_id=dest_node_id,
        transfer_id=transfer_id & 0x1F, transfer_priority=priority,
        service_not_message=service, request_not_response=request)
    return [(int(f.message_id), bytes(f.bytes)) for f in transfer.to_frames()]


@dataclass(frozen=True)
class Received:
    """One whole transfer: telemetry time of its last frame (s), who sent it to whom, the
    DSDL ``type_name`` and the decoded ``payload``."""

    t_s: float
    source_node_id: int
    dest_node_id: int | None
    type_name: str
    service: bool
    request: bool
    transfer_id: int
    payload: Any


@dataclass
class AssemblerCounts:
    transfers: int = 0
    frames: int = 0
    not_dronecan: int = 0  # standard IDs, remote/error frames, empty frames
    bad: int = 0  # transfers that failed the transfer checks (tail, toggle, CRC, type)
    timed_out: int = 0
    errors: list[str] = field(default_factory=list)  # the first few, with their time


class TransferAssembler:
    """Frames in, whole transfers out (:class:`Received`), as DroneCAN receivers do.

    Frames of one transfer are keyed by CAN ID and transfer id; a start-of-transfer frame
    restarts its key; a partial transfer older than ``timeout_s`` is dropped. A frame that is
    no DroneCAN frame or a transfer that fails dronecan's checks is counted, never raised.
    """

    def __init__(self, dronecan: Any, timeout_s: float = TRANSFER_TIMEOUT_S) -> None:
        self._dc = dronecan
        self.timeout_s = timeout_s
        self.counts = AssemblerCounts()
        self._active: dict[tuple[int, int], tuple[float, list[Any]]] = {}

    def _error(self, t_s: float, text: str) -> None:
        self.counts.bad += 1
        if len(self.counts.errors) < 10:
            self.counts.errors.append(f"t={t_s:.3f}: {text}")

    def feed(self, t_s: float, can_id: int, data: bytes | bytearray | memoryview, *,
             is_extended_id: bool = True, is_remote_frame: bool = False,
             is_error_frame: bool = False) -> Received | None:
        """One received frame at telemetry time ``t_s``; the transfer it completes, if any."""
        self.counts.frames += 1
        if (not is_extended_id or is_remote_frame or is_error_frame or not data
                or len(data) > 8 or not 0 <= can_id <= _EXT_MASK):
            self.counts.not_dronecan += 1
            return None
        frame = self._dc.transport.Frame(can_id, bytes(data))
        key = frame.transfer_key
        if frame.start_of_transfer:
            self._active[key] = (t_s, [])
        elif key not in self._active:
            self.counts.not_dronecan += 1  # a continuation whose start we never saw
            return None
        started, frames = self._active[key]
        if t_s - started > self.timeout_s:
            del self._active[key]
            self.counts.timed_out += 1
            return None
        frames.append(frame)
        if not frame.end_of_transfer:
            if len(frames) > 64:  # far beyond any message this rover uses
                del self._active[key]
                self._error(t_s, f"transfer on 0x{can_id:08X} never ends")
            return None
        del self._active[key]
        transfer = self._dc.transport.Transfer()
        try:
            transfer.from_frames(frames)
        except Exception as exc:  # TransferError, and struct/bit errors on short payloads
            self._error(t_s, f"0x{can_id:08X}: {exc}")
            return None
        self.counts.transfers += 1
        return Received(
            t_s=t_s, source_node_id=int(transfer.source_node_id),
            dest_node_id=None if not transfer.service_not_message else int(transfer.dest_node_id),
            type_name=self._dc.get_dronecan_data_type(transfer.payload).full_name,
            service=bool(transfer.service_not_message),
            request=bool(transfer.request_not_response), transfer_id=int(transfer.transfer_id),
            payload=transfer.payload)

    def expire(self, t_s: float) -> None:
        """Drop partial transfers older than the timeout at ``t_s``."""
        for key in [k for k, (t0, _) in self._active.items() if t_s - t0 > self.timeout_s]:
            del self._active[key]
            self.counts.timed_out += 1


# --------------------------------------------------------------------------- esc.Status values

#: 0 degC in kelvin (esc.Status temperature is in K)
KELVIN_0C: Final = 273.15
RAD_S_TO_RPM: Final = 60.0 / (2.0 * math.pi)
#: below this duty (0-1) the input-side approximation cannot recover the armature current
MIN_DUTY: Final = 0.05


@dataclass(frozen=True)
class EscReading:
    """esc.Status turned back into the armature quantities the diagnosis needs.

    ``current_a``, ``voltage_v``: armature (A, V); ``speed_rad_s``: wheel speed; ``temperature_c``
    (None if not reported); ``approximated``: True when they come from the input side.
    """

    wheel: int
    current_a: float
    speed_rad_s: float
    voltage_v: float
    temperature_c: float | None
    approximated: bool
    error_count: int


def reading_from_status(status: Any, rover: RoverDronecan) -> EscReading | None:
    """The armature view of one esc.Status, or None (unknown ESC, unusable values).

    With :attr:`EscQuantities.INPUT`: terminal voltage ~ duty x bus voltage and armature
    current ~ input current / duty, duty = ``power_rating_pct`` / 100 (losses ignored; a
    brushed motor's ESC), the sign of the voltage from the sign of ``rpm``.
    """
    wheel = rover.wheel_of_esc.get(int(status.esc_index))
    if wheel is None:
        return None
    rpm = float(status.rpm)
    speed = rpm / RAD_S_TO_RPM / rover.gear_ratio
    voltage, current = float(status.voltage), float(status.current)
    temperature_k = float(status.temperature)
    temperature = temperature_k - KELVIN_0C if math.isfinite(temperature_k) and \
        temperature_k > 0 else None
    if not all(math.isfinite(x) for x in (voltage, current, speed)):
        return None
    approximated = rover.esc_quantities is EscQuantities.INPUT
    if approximated:
        duty = float(status.power_rating_pct) / 100.0
        if duty < MIN_DUTY:
            return None
        sign = -1.0 if rpm < 0 else 1.0
        voltage, current = sign * duty * voltage, sign * current / duty
    return EscReading(wheel, current, speed, voltage, temperature, approximated,
                      int(status.error_count))


__all__ = ["DEFAULT_NODE_ID", "DRONECAN_CHANNEL", "DronecanError", "EscQuantities", "EscReading",
           "Received", "RoverDronecan", "RoverFileError", "TransferAssembler", "encode",
           "load_dronecan", "parse_rover_file", "reading_from_status"]
