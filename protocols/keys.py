"""The zenoh key expressions of one rover, built in one place so both sides spell them alike.

Low-variance parts on the left, high-variance parts on the right (zenoh routes and matches
prefix-first), so ``rover/*/alert`` or ``rover/rover1/wheel/*/health`` are cheap wildcards:

==================================  ===========================================================
``rover/<id>/control``              the emulator's queryable: inject / clear / status requests
``rover/<id>/alert``                the monitor's alert records (:mod:`protocols.alerts` JSON)
``rover/<id>/wheel/<n>/health``     the monitor's per-wheel estimates, ``n`` in 1-4
``rover/<id>/state``                the monitor's queryable: current state for late joiners
``rover/<id>/alive/emulator``       liveliness token of a running emulator
``rover/<id>/alive/monitor``        liveliness token of a running monitor
``rover/<id>/can``                  the rover's CAN frames in batches (:mod:`protocols.downlink`)
``rover/<id>/alive/uplink``         liveliness token of a running uplink
``rover-hil/monitor/<member>``      liveliness token of a fleet ground station (partitioning)
==================================  ===========================================================

A rover id is one key chunk: non-empty, no ``/`` (chunk separator), none of the zenoh wildcard
or reserved characters ``*``, ``$``, ``#``, ``?``, no whitespace or control characters, and
not starting with ``@`` (such chunks are matched only verbatim and are reserved by zenoh for
its admin space). Pure: no zenoh import.
"""

from __future__ import annotations

from dataclasses import dataclass

from protocols.errors import ProtocolError

#: rover id used when none is given
DEFAULT_ROVER_ID = "rover1"
#: first chunk of every key of this project
ROOT = "rover"
#: wheel numbers that have a health key
WHEELS = (1, 2, 3, 4)

_FORBIDDEN = frozenset("/*$#?")


class KeyExprError(ProtocolError, ValueError):
    """A rover id or wheel number that cannot be part of a key expression."""


def check_rover_id(rover_id: str) -> str:
    """Return ``rover_id`` if it is a valid single key chunk, else raise :class:`KeyExprError`."""
    if not isinstance(rover_id, str) or not rover_id:
        raise KeyExprError(f"rover id must be a non-empty string, got {rover_id!r}")
    bad = sorted({c for c in rover_id if c in _FORBIDDEN})
    if bad:
        raise KeyExprError(
            f"rover id must not contain {' '.join(repr(c) for c in bad)}, got {rover_id!r}"
        )
    if any(c.isspace() or not c.isprintable() for c in rover_id):
        raise KeyExprError(f"rover id must not contain whitespace or control characters, "
                           f"got {rover_id!r}")
    if rover_id.startswith("@"):
        raise KeyExprError(f"rover id must not start with '@', got {rover_id!r}")
    return rover_id


def check_wheel(wheel: int) -> int:
    """Return ``wheel`` if it is 1-4 (an ``int``, not a ``bool``), else raise."""
    if isinstance(wheel, bool) or not isinstance(wheel, int) or wheel not in WHEELS:
        raise KeyExprError(f"wheel must be 1-4, got {wheel!r}")
    return wheel


@dataclass(frozen=True)
class RoverKeys:
    """Every key expression of rover ``rover_id`` (validated on construction).

    >>> RoverKeys("rover1").wheel_health(2)
    'rover/rover1/wheel/2/health'
    """

    rover_id: str = DEFAULT_ROVER_ID

    def __post_init__(self) -> None:
        check_rover_id(self.rover_id)

    @property
    def prefix(self) -> str:
        """``rover/<id>``."""
        return f"{ROOT}/{self.rover_id}"

    @property
    def control(self) -> str:
        """The emulator's control queryable."""
        return f"{self.prefix}/control"

    @property
    def alert(self) -> str:
        """Alert records published by the monitor."""
        return f"{self.prefix}/alert"

    def wheel_health(self, wheel: int) -> str:
        """Per-wheel estimates of wheel ``wheel`` (1-4)."""
        return f"{self.prefix}/wheel/{check_wheel(wheel)}/health"

    @property
    def all_wheel_health(self) -> str:
        """Wildcard matching the health key of every wheel."""
        return f"{self.prefix}/wheel/*/health"

    @property
    def state(self) -> str:
        """The monitor's state queryable."""
        return f"{self.prefix}/state"

    @property
    def alive_emulator(self) -> str:
        """Liveliness token of the emulator."""
        return f"{self.prefix}/alive/emulator"

    @property
    def alive_monitor(self) -> str:
        """Liveliness token of the monitor."""
        return f"{self.prefix}/alive/monitor"

    @property
    def can(self) -> str:
        """The rover's CAN frames, in downlink batches."""
        return f"{self.prefix}/can"

    @property
    def alive_uplink(self) -> str:
        """Liveliness token of the rover's uplink."""
        return f"{self.prefix}/alive/uplink"

    @property
    def alive_all(self) -> str:
        """Wildcard matching both liveliness tokens."""
        return f"{self.prefix}/alive/*"


#: every rover's CAN batches
FLEET_CAN = f"{ROOT}/*/can"
#: every rover's uplink liveliness token
FLEET_ALIVE_UPLINK = f"{ROOT}/*/alive/uplink"
#: every rover's alerts
FLEET_ALERT = f"{ROOT}/*/alert"
#: liveliness tokens of the fleet's ground stations
MONITOR_MEMBERS = "rover-hil/monitor/*"


def monitor_member_key(member: str) -> str:
    """``rover-hil/monitor/<member>`` (``member`` checked like a rover id)."""
    return f"rover-hil/monitor/{check_rover_id(member)}"


def rover_of_key(key: str) -> str | None:
    """The rover id of any ``rover/<id>/...`` key, or ``None``."""
    parts = key.split("/")
    if len(parts) < 3 or parts[0] != ROOT:
        return None
    try:
        return check_rover_id(parts[1])
    except KeyExprError:
        return None


def wheel_of_health_key(key: str) -> int | None:
    """The wheel number in a ``rover/<id>/wheel/<n>/health`` key, or ``None`` if it is not one."""
    parts = key.split("/")
    if len(parts) != 5 or parts[0] != ROOT or parts[2] != "wheel" or parts[4] != "health":
        return None
    try:
        wheel = int(parts[3])
    except ValueError:
        return None
    return wheel if wheel in WHEELS and parts[3] == str(wheel) else None
