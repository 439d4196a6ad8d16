"""The fleet emulator core: one rover of it is the single-rover emulator, rovers are independent."""

from __future__ import annotations

import numpy as np
import pytest

from emulator.errors import ParameterError
from emulator.fleet_runtime import FleetEmulatorCore, rover_ids, shifted_mission
from emulator.mission import resolve_mission
from emulator.runtime import EmulatorCore
from emulator.sim import RoverSim
from protocols.control import InjectRequest, ShortCircuitModel, StatusRequest


def test_a_fleet_of_one_sends_exactly_the_single_rover_frames() -> None:
    mission = resolve_mission("patrol")
    fleet = FleetEmulatorCore(["rover1"], mission, seed=3, offset_m=0.0)
    seeds = np.random.SeedSequence(3).spawn(2)
    single = EmulatorCore(RoverSim(mission=mission, rng=np.random.default_rng(seeds[0])),
                          "rover1", rng=np.random.default_rng(seeds[1]))
    assert [f for _, f in fleet.advance_to(1.0)] == single.advance_to(1.0)


def test_rovers_get_their_own_offsets_seeds_and_faults() -> None:
    fleet = FleetEmulatorCore(rover_ids(3), resolve_mission("patrol"), seed=0, offset_m=5.0)
    assert [m.start_y_m for m in fleet.sim.missions] == pytest.approx(
        [resolve_mission("patrol").start_y_m + 5.0 * k for k in range(3)])
    reply = fleet.core("rover2").handle(InjectRequest(wheel=1, model=ShortCircuitModel.B,
                                                      ratio=0.5))
    assert reply.ok
    frames = fleet.advance_to(0.5)
    assert {k for k, _ in frames} == {0, 1, 2}
    assert len(fleet.sim.faults(1)) == 1 and not fleet.sim.faults(0) and not fleet.sim.faults(2)
    status = fleet.core("rover1").handle(StatusRequest())
    assert status.status is not None and status.status.rover == "rover1"
    assert status.status.faults == ()
    # different noise per rover: the first telemetry frames differ
    ident = frames[0][1].arbitration_id
    first = {k: f.data for k, f in reversed(frames) if f.arbitration_id == ident}
    assert len(set(first.values())) == 3


def test_shifted_mission_moves_every_waypoint() -> None:
    m = resolve_mission("square")
    s = shifted_mission(m, 2.0)
    assert [y for _, y in s.waypoints] == pytest.approx([y + 2.0 for _, y in m.waypoints])


@pytest.mark.parametrize("n", [0, 1025])
def test_rover_count_is_checked(n: int) -> None:
    with pytest.raises(ParameterError):
        rover_ids(n)
