"""Motor tolerance spread and stop-and-go missions in the batch simulator."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from emulator.errors import ParameterError
from emulator.mission import Mission, builtin_mission, mission_from_mapping, mission_to_mapping
from emulator.motor import MotorParams
from emulator.rover import RoverParams
from emulator.sim import BatchRoverSim, Kernel, MotorSpread


@pytest.mark.parametrize("kernel", [Kernel.SCALAR, Kernel.NUMPY])
def test_a_uniform_spread_is_the_same_as_a_scaled_nominal_motor(kernel: Kernel) -> None:
    spread = MotorSpread(resistance=(1.05,) * 4, emf=(0.96,) * 4, torque=(1.03,) * 4)
    base = MotorParams()
    scaled = replace(base, resistance_ohm=base.resistance_ohm * 1.05,
                     emf_constant_v_s_rad=base.emf_constant_v_s_rad * 0.96,
                     torque_constant_nm_a=base.torque_constant_nm_a * 1.03)
    a = BatchRoverSim(spread=spread, kernel=kernel).run(3.0)
    b = BatchRoverSim(params=RoverParams(motor=scaled), kernel=kernel).run(3.0)
    np.testing.assert_allclose(a.current_a, b.current_a, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(a.speed_rad_s, b.speed_rad_s, rtol=1e-9, atol=1e-12)


def test_a_spread_acts_on_its_own_wheel_and_rover_only() -> None:
    spread = [MotorSpread(), MotorSpread(resistance=(1.0, 1.05, 1.0, 1.0))]
    tr = BatchRoverSim(spread=spread, n_rovers=2).run(2.0)
    assert np.array_equal(tr.current_a[:, 0, 1], BatchRoverSim().run(2.0).current_a[:, 0, 1])
    # Higher resistance on wheel 2 of rover 2: less current at the same commanded start.
    assert tr.current_a[20, 1, 1] < tr.current_a[20, 0, 1]
    with pytest.raises(ParameterError):
        MotorSpread(resistance=(1.0, 1.0, 1.0))  # type: ignore[arg-type]


@pytest.mark.parametrize("kernel", [Kernel.SCALAR, Kernel.NUMPY])
def test_stop_and_go_stands_still_at_each_waypoint(kernel: Kernel) -> None:
    plain = Mission("short", 0.0, 0.0, 0.0, ((3.0, 0.0), (6.0, 0.0), (9.0, 0.0)), 0.3, 0.7)
    m = replace(plain, dwell_s=1.5)
    n_rovers = 1 if kernel is Kernel.SCALAR else 2
    tr = BatchRoverSim(missions=m, kernel=kernel, n_rovers=n_rovers).run(22.0).select(0)
    assert tr.waypoint_index[-1] == len(m.waypoints)
    still = np.all(tr.voltage_v == 0.0, axis=1) & (tr.waypoint_index < len(m.waypoints))
    # Runs of zero voltage before the mission ends: one per intermediate waypoint, ~1.5 s each.
    edges = np.flatnonzero(np.diff(still.astype(int)) == 1)
    assert len(edges) == len(m.waypoints) - 1
    assert 1.4 <= still.sum() * 0.01 / len(edges) <= 1.6
    assert np.median(np.abs(tr.speed_rad_s[still])) < 0.1  # it stands still (after braking)
    if kernel is Kernel.SCALAR:
        base = BatchRoverSim(missions=plain, kernel=kernel).run(22.0).select(0)
        assert not np.any(np.all(base.voltage_v == 0.0, axis=1)
                          & (base.waypoint_index < len(m.waypoints)) & (base.t_s > 0.5))


def test_dwell_in_the_mission_file() -> None:
    m = replace(builtin_mission("square"), dwell_s=2.0)
    assert mission_from_mapping(mission_to_mapping(m)) == m
    with pytest.raises(ParameterError):
        replace(m, dwell_s=-1.0)
