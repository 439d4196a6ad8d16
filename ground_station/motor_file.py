"""``--motor FILE``: the nominal motor the ground station judges every wheel against.

The file format is :mod:`protocols.motor` (TOML, a ``[motor]`` table; Table I without one).
This adapter reads the file and turns it into the FDI's configuration; errors become one
:class:`~ground_station.errors.ConfigError` line naming the file.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from ground_station.errors import ConfigError
from ground_station.fdi import FdiConfig

#: Motor files are small; anything larger is not one.
MAX_MOTOR_FILE_BYTES = 64 * 1024


def add_motor_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--motor", type=Path, default=None, metavar="FILE",
                        help="nominal motor as TOML ([motor] table: resistance_ohm, "
                             "emf_constant_v_s_rad, tolerance_rel, ambient_min_c, ...; "
                             "default: the paper's Table I)")


def fdi_config(path: Path | None, base: FdiConfig | None = None) -> FdiConfig:
    """The FDI configuration with the motor of ``path`` (None: ``base`` or the defaults)."""
    from protocols.motor import MotorFileError, parse_motor_toml

    config = base or FdiConfig()
    if path is None:
        return config
    try:
        if path.is_dir():
            raise ConfigError(f"--motor {path}: is a directory, not a motor file")
        if path.stat().st_size > MAX_MOTOR_FILE_BYTES:
            raise ConfigError(f"--motor {path}: larger than {MAX_MOTOR_FILE_BYTES} bytes")
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"--motor {path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"--motor {path}: {exc}") from None
    try:
        motor = parse_motor_toml(text)
    except MotorFileError as exc:
        raise ConfigError(f"--motor {path}: {exc}") from None
    return dataclasses.replace(
        config, detector=dataclasses.replace(config.detector, motor=motor))
