"""The fleet's live view: counts per state and the worst rovers first."""

from __future__ import annotations

from types import SimpleNamespace

from rich.console import Console

from emulator.fleet_runtime import FleetEmulatorCore, rover_ids
from emulator.mission import resolve_mission
from ground_station.fleet import FleetView, summary_line
from ground_station.fleet_core import FleetCore
from protocols.downlink import Uplink
from tests.ground_station.test_fleet_core import _drive


def test_the_view_puts_the_shorted_rover_first() -> None:
    fleet = FleetEmulatorCore(rover_ids(3), resolve_mission("patrol"), seed=1)
    core = FleetCore()
    ups = [Uplink() for _ in range(3)]
    _drive(fleet, core, ups, 2.5)
    fleet.core("rover3").inject(1, "B", 0.4)
    _drive(fleet, core, ups, 4.0)
    line = summary_line(core)
    assert line.startswith("fleet: 3 rovers (1 short confirmed, 2 ok);")
    assert "0 lost on the way" in line
    view = FleetView(quiet=True)
    console = Console(record=True, width=160)
    console.print(view._table(SimpleNamespace(core=core, events=[])))  # type: ignore[arg-type]
    rows = [ln for ln in console.export_text().splitlines() if "rover" in ln and "│" in ln]
    assert "rover3" in rows[0] and "short confirmed" in rows[0] and "W1:B0.4" in rows[0]
    assert [r.split("│")[1].strip() for r in rows] == ["rover3", "rover1", "rover2"]
