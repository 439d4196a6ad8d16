"""The nominal wheel motor: what a healthy motor should be, with its tolerances.

A model-based diagnoser judges each motor against this, so it is configuration, not code: the
default is the paper's Table I (Lynxmotion-class 12 V gear-motor) and ``--motor FILE`` reads
another motor from TOML::

    [motor]
    resistance_ohm = 4.0              # armature resistance at reference_temperature_c
    inductance_h = 0.0001
    emf_constant_v_s_rad = 0.35       # at the wheel (gearbox output), as Table I
    torque_constant_nm_a = 0.35
    viscous_friction_nm_s_rad = 0.008
    inertia_kg_m2 = 0.005
    load_torque_nm = 0.05
    rated_current_a = 1.6
    supply_voltage_v = 12.0
    tolerance_rel = 0.05              # manufacturing spread of R, Ke and Kt (+-)
    reference_temperature_c = 25.0
    resistance_temp_coeff_per_k = 0.0039   # copper
    ambient_min_c = -20.0
    ambient_max_c = 50.0
    max_winding_rise_k = 60.0         # hottest winding above ambient in normal use

Every key is optional (Table I fills the rest); an unknown key is an error, so a typo is not
silently ignored. Other tables in the file (for example a ``[rover]`` table) are left to their
own readers.

The band of healthy resistance is ``R_ref (1 +- tolerance) (1 + alpha (T - T_ref))`` for a
winding temperature ``T`` between ``ambient_min_c`` and ``ambient_max_c + max_winding_rise_k``;
with a temperature reading ``T`` is known and only the manufacturing tolerance remains.

Pure: parsing takes the file's text; reading the file is the caller's job.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, fields, replace
from typing import Any

from protocols.errors import ProtocolError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib


class MotorFileError(ProtocolError, ValueError):
    """A motor file that does not parse or does not describe a motor."""


@dataclass(frozen=True)
class NominalMotor:
    """Nominal constants of one wheel motor and their tolerances (SI units in the names)."""

    resistance_ohm: float = 4.0
    inductance_h: float = 0.1e-3
    emf_constant_v_s_rad: float = 0.35
    torque_constant_nm_a: float = 0.35
    viscous_friction_nm_s_rad: float = 0.008
    inertia_kg_m2: float = 0.005
    load_torque_nm: float = 0.05
    rated_current_a: float = 1.6
    supply_voltage_v: float = 12.0
    tolerance_rel: float = 0.05
    reference_temperature_c: float = 25.0
    resistance_temp_coeff_per_k: float = 0.0039
    ambient_min_c: float = -20.0
    ambient_max_c: float = 50.0
    max_winding_rise_k: float = 60.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise MotorFileError(f"{f.name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise MotorFileError(f"{f.name} must be finite, got {value!r}")
        for name in ("resistance_ohm", "inductance_h", "emf_constant_v_s_rad",
                     "torque_constant_nm_a", "inertia_kg_m2", "rated_current_a",
                     "supply_voltage_v"):
            if getattr(self, name) <= 0.0:
                raise MotorFileError(f"{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("viscous_friction_nm_s_rad", "load_torque_nm", "resistance_temp_coeff_per_k",
                     "max_winding_rise_k"):
            if getattr(self, name) < 0.0:
                raise MotorFileError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        if not 0.0 <= self.tolerance_rel < 0.5:
            raise MotorFileError(f"tolerance_rel must be in [0, 0.5), got {self.tolerance_rel!r}")
        if self.ambient_min_c > self.ambient_max_c:
            raise MotorFileError("ambient_min_c must not exceed ambient_max_c")
        if self.resistance_factor(self.ambient_min_c) <= 0.0:
            raise MotorFileError("ambient_min_c is so cold that the resistance would be <= 0")

    # -- derived quantities ------------------------------------------------------------------

    def resistance_factor(self, temperature_c: float) -> float:
        """Copper's multiplier on ``resistance_ohm`` at winding temperature ``temperature_c``."""
        rise_k = temperature_c - self.reference_temperature_c
        return 1.0 + self.resistance_temp_coeff_per_k * rise_k

    @property
    def no_load_speed_rad_s(self) -> float:
        """Speed of the unloaded motor at the supply voltage (the fastest a healthy one turns)."""
        return self.supply_voltage_v / self.emf_constant_v_s_rad

    @property
    def winding_max_c(self) -> float:
        """The hottest winding of normal use: the warmest ambient plus the largest rise."""
        return self.ambient_max_c + self.max_winding_rise_k

    def resistance_band_ohm(self, temperature_c: float | None = None) -> tuple[float, float]:
        """Healthy ``(low, high)`` resistance: tolerance, and the temperature range if unknown."""
        lo_c, hi_c = ((self.ambient_min_c, self.winding_max_c) if temperature_c is None
                      else (temperature_c, temperature_c))
        r = self.resistance_ohm
        return (r * (1.0 - self.tolerance_rel) * self.resistance_factor(lo_c),
                r * (1.0 + self.tolerance_rel) * self.resistance_factor(hi_c))

    def emf_band_v_s_rad(self) -> tuple[float, float]:
        """Healthy ``(low, high)`` back-EMF constant (manufacturing tolerance only)."""
        k = self.emf_constant_v_s_rad
        return k * (1.0 - self.tolerance_rel), k * (1.0 + self.tolerance_rel)


#: The paper's Table I motor, the default everywhere.
TABLE_I = NominalMotor()


def motor_from_mapping(table: dict[str, Any], *, base: NominalMotor = TABLE_I) -> NominalMotor:
    """A motor from a ``[motor]`` table's keys; missing keys come from ``base``."""
    known = {f.name for f in fields(NominalMotor)}
    unknown = sorted(set(table) - known)
    if unknown:
        raise MotorFileError(
            f"unknown key(s) in [motor]: {', '.join(unknown)} (known: {', '.join(sorted(known))})")
    return replace(base, **table)


def parse_motor_toml(text: str) -> NominalMotor:
    """Parse a motor file's text (see the module docstring); raise :class:`MotorFileError`."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise MotorFileError(f"not valid TOML: {exc}") from None
    table = doc.get("motor")
    if not isinstance(table, dict):
        raise MotorFileError("a motor file needs a [motor] table")
    return motor_from_mapping(table)
