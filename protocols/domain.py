"""The rover's domain, defined once for both sides: wheel numbering and the short-circuit models.

The emulator, the ground station, the control channel and the alert record all use these;
``emulator`` and ``ground_station`` never import each other, so the one definition lives here.
Pure: no I/O, nothing but the standard library.
"""

from __future__ import annotations

from enum import Enum, IntEnum
from typing import Final


class Wheel(IntEnum):
    """Wheel numbers as they appear on the bus (MotorTelemetry ID = 0x200 + wheel)."""

    FRONT_LEFT = 1
    FRONT_RIGHT = 2
    REAR_LEFT = 3
    REAR_RIGHT = 4


#: Every wheel number, in bus order.
WHEELS: Final[tuple[int, ...]] = tuple(int(w) for w in Wheel)
#: Wheels on the rover's left side (skid steer: one side turns together).
LEFT_WHEELS: Final[tuple[int, ...]] = (1, 3)
RIGHT_WHEELS: Final[tuple[int, ...]] = (2, 4)


class ShortModel(Enum):
    """The paper's two winding short-circuit models (eqs 4-6)."""

    A = "A"  # R and L scale by (1 - delta)
    B = "B"  # also Ke and Kt by (1 - delta)^2


def is_wheel(value: object) -> bool:
    """True for an ``int`` 1-4 (never a ``bool`` or a float, however whole)."""
    return type(value) is int and value in WHEELS or isinstance(value, Wheel)
