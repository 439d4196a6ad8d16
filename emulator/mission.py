"""Missions as data: a start pose, waypoints, an acceptance radius and a cruise speed.

A mission is a JSON file (the bundled ones live in ``emulator/missions/``)::

    {"name": "paper_straight",
     "start": {"x_m": 0, "y_m": 0, "heading_rad": 0},
     "waypoints": [[5, 0], [10, 0], [15, 0], [20, 0]],
     "acceptance_radius_m": 0.3,
     "cruise_speed_m_s": 0.7}

``description`` is optional, and so is ``dwell_s`` (stop-and-go: seconds standing still at
every waypoint but the last, default 0). Loading checks every field and raises
:class:`~emulator.errors.ParameterError` naming the file and the field on anything wrong.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from emulator.errors import ParameterError

#: The bundled mission files (package data).
MISSIONS_DIR = Path(__file__).resolve().parent / "missions"
#: Largest cruise speed accepted (m/s): the Table I motor at 12 V turns the wheel ~2 m/s.
MAX_CRUISE_SPEED_M_S = 1.5
_KEYS = {"name", "description", "start", "waypoints", "acceptance_radius_m", "cruise_speed_m_s",
         "dwell_s"}
_START_KEYS = {"x_m", "y_m", "heading_rad"}


@dataclass(frozen=True)
class Mission:
    """A waypoint mission. Positions in metres (world frame), heading in radians."""

    name: str
    start_x_m: float
    start_y_m: float
    start_heading_rad: float
    waypoints: tuple[tuple[float, float], ...]
    acceptance_radius_m: float
    cruise_speed_m_s: float
    description: str = ""
    #: Stop-and-go: the rover stands still (0 V) this long at every waypoint but the last (s).
    dwell_s: float = 0.0

    def __post_init__(self) -> None:
        for label, value in (("start x_m", self.start_x_m), ("start y_m", self.start_y_m),
                             ("start heading_rad", self.start_heading_rad)):
            if not math.isfinite(value):
                raise ParameterError(f"{label} must be finite, got {value!r}")
        if not self.waypoints:
            raise ParameterError("a mission needs at least one waypoint")
        for k, wp in enumerate(self.waypoints):
            if len(wp) != 2 or not all(math.isfinite(c) for c in wp):
                raise ParameterError(f"waypoint {k} must be two finite numbers, got {wp!r}")
        if not math.isfinite(self.acceptance_radius_m) or self.acceptance_radius_m <= 0:
            raise ParameterError("acceptance_radius_m must be > 0")
        if not (math.isfinite(self.cruise_speed_m_s)
                and 0 < self.cruise_speed_m_s <= MAX_CRUISE_SPEED_M_S):
            raise ParameterError(
                f"cruise_speed_m_s must be in (0, {MAX_CRUISE_SPEED_M_S}], "
                f"got {self.cruise_speed_m_s!r}")
        if not math.isfinite(self.dwell_s) or self.dwell_s < 0:
            raise ParameterError(f"dwell_s must be a finite number >= 0, got {self.dwell_s!r}")
        points = ((self.start_x_m, self.start_y_m),) + self.waypoints
        for k in range(1, len(points)):
            if math.dist(points[k - 1], points[k]) <= self.acceptance_radius_m:
                raise ParameterError(
                    f"waypoint {k - 1} lies within the acceptance radius of the point before it")

    @property
    def path_length_m(self) -> float:
        """Length of the polyline start -> waypoints (m)."""
        points = ((self.start_x_m, self.start_y_m),) + self.waypoints
        return sum(math.dist(points[k - 1], points[k]) for k in range(1, len(points)))


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(f"{where} must be a number, got {value!r}")
    return float(value)


def mission_from_mapping(data: Any, source: str = "mission") -> Mission:
    """Build a :class:`Mission` from parsed JSON (``source`` names it in error messages)."""
    if not isinstance(data, Mapping):
        raise ParameterError(f"{source}: the top level must be an object")
    unknown = set(data) - _KEYS
    if unknown:
        raise ParameterError(f"{source}: unknown field(s) {', '.join(sorted(unknown))}")
    missing = (_KEYS - {"description", "dwell_s"}) - set(data)
    if missing:
        raise ParameterError(f"{source}: missing field(s) {', '.join(sorted(missing))}")
    name = data["name"]
    if not isinstance(name, str) or not name:
        raise ParameterError(f"{source}: name must be a non-empty string")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise ParameterError(f"{source}: description must be a string")
    start = data["start"]
    if not isinstance(start, Mapping):
        raise ParameterError(f"{source}: start must be an object with x_m, y_m, heading_rad")
    if set(start) != _START_KEYS:
        raise ParameterError(f"{source}: start needs exactly the fields x_m, y_m, heading_rad")
    raw_wps = data["waypoints"]
    if not isinstance(raw_wps, list) or not raw_wps:
        raise ParameterError(f"{source}: waypoints must be a non-empty list of [x_m, y_m]")
    waypoints = []
    for k, wp in enumerate(raw_wps):
        if not isinstance(wp, list) or len(wp) != 2:
            raise ParameterError(f"{source}: waypoint {k} must be a pair [x_m, y_m]")
        waypoints.append((_number(wp[0], f"{source}: waypoint {k} x"),
                          _number(wp[1], f"{source}: waypoint {k} y")))
    try:
        return Mission(
            name=name,
            start_x_m=_number(start["x_m"], f"{source}: start x_m"),
            start_y_m=_number(start["y_m"], f"{source}: start y_m"),
            start_heading_rad=_number(start["heading_rad"], f"{source}: start heading_rad"),
            waypoints=tuple(waypoints),
            acceptance_radius_m=_number(data["acceptance_radius_m"],
                                        f"{source}: acceptance_radius_m"),
            cruise_speed_m_s=_number(data["cruise_speed_m_s"], f"{source}: cruise_speed_m_s"),
            description=description,
            dwell_s=_number(data.get("dwell_s", 0.0), f"{source}: dwell_s"),
        )
    except ParameterError as exc:
        if str(exc).startswith(source):
            raise
        raise ParameterError(f"{source}: {exc}") from None


def mission_to_mapping(mission: Mission) -> dict[str, Any]:
    """Inverse of :func:`mission_from_mapping` (JSON-ready)."""
    out: dict[str, Any] = {
        "name": mission.name,
        "start": {"x_m": mission.start_x_m, "y_m": mission.start_y_m,
                  "heading_rad": mission.start_heading_rad},
        "waypoints": [[x, y] for x, y in mission.waypoints],
        "acceptance_radius_m": mission.acceptance_radius_m,
        "cruise_speed_m_s": mission.cruise_speed_m_s,
    }
    if mission.description:
        out["description"] = mission.description
    if mission.dwell_s:
        out["dwell_s"] = mission.dwell_s
    return out


def load_mission(path: str | Path) -> Mission:
    """Read and check a mission JSON file; ParameterError on a missing or bad file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ParameterError(f"mission file not found: {p}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ParameterError(f"cannot read mission file {p}: {exc}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ParameterError(f"{p}: not valid JSON (line {exc.lineno}: {exc.msg})") from None
    return mission_from_mapping(data, source=str(p))


def builtin_missions() -> tuple[str, ...]:
    """Names of the missions bundled in ``emulator/missions/``."""
    return tuple(sorted(f.stem for f in MISSIONS_DIR.glob("*.json")))


def builtin_mission(name: str) -> Mission:
    """A bundled mission by name (e.g. ``"paper_straight"``, ``"square"``)."""
    if name not in builtin_missions():
        raise ParameterError(
            f"no bundled mission {name!r}; choose from {', '.join(builtin_missions())}")
    return load_mission(MISSIONS_DIR / f"{name}.json")


def resolve_mission(name_or_path: str | Path) -> Mission:
    """A bundled mission name, or else a path to a mission file."""
    text = str(name_or_path)
    if not text.endswith(".json") and text in builtin_missions():
        return builtin_mission(text)
    if not Path(text).exists():
        raise ParameterError(f"no mission {text!r}: not a file, and not a built-in mission "
                             f"({', '.join(builtin_missions())})")
    return load_mission(name_or_path)
