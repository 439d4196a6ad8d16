"""The batch simulator: kernels agree, batch = singles, determinism, guidance reaches its
waypoints, live and event-triggered fault injection, schedules, caching of the motor
discretisation, temperature."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import emulator.sim as sim_module
from emulator.errors import ParameterError
from emulator.faults import (
    FaultModel,
    FrictionFault,
    Schedule,
    SensorFault,
    SensorFaultKind,
    SensorSignal,
    ShortCircuitFault,
)
from emulator.mission import Mission, builtin_mission
from emulator.rover import ConstantGrade, Environment, LoadDisturbance, RoverParams
from emulator.sim import BatchRoverSim, Kernel, RoverSim, Trace, next_change_s
from emulator.thermal import ThermalParams

SHORT = Mission("short", 0.0, 0.0, 0.0, ((1.5, 0.0), (3.0, 0.0)), 0.3, 0.7)
TURN = Mission("turn", 0.0, 0.0, 0.0, ((2.0, 0.0), (2.0, 2.0)), 0.3, 0.6)
FIELDS = ("x_m", "y_m", "heading_rad", "surge_m_s", "yaw_rate_rad_s", "current_a",
          "speed_rad_s", "voltage_v", "temperature_c", "load_torque_nm", "waypoint_index")


def _assert_traces_close(a: Trace, b: Trace, tol: float = 1e-9) -> None:
    np.testing.assert_array_equal(a.t_s, b.t_s)
    for name in FIELDS:
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=tol, atol=tol,
                                   err_msg=name)


def _cases() -> list[dict[str, object]]:
    """Three differently configured rovers (faults, loads, roughness, ambient, missions)."""
    return [
        dict(mission=SHORT, faults=[], environment=Environment(roughness_nm=0.01)),
        dict(mission=TURN, faults=[ShortCircuitFault(1, FaultModel.B, 0.3, Schedule(1.0))],
             environment=Environment(ambient_c=5.0, loads=(
                 LoadDisturbance(3, 0.05, Schedule(1.5, period_s=0.6, duty=0.5)),))),
        dict(mission=SHORT, faults=[ShortCircuitFault(2, FaultModel.A, 0.4,
                                                      Schedule(0.5, ramp_s=1.5)),
                                    FrictionFault(4, 0.004, Schedule(2.2))],
             environment=Environment(roughness_nm=0.02, grade=ConstantGrade(0.05, -0.02))),
    ]


def test_batch_of_n_equals_n_single_runs() -> None:
    cases = _cases()
    batch = BatchRoverSim(missions=[c["mission"] for c in cases],  # type: ignore[misc]
                          faults=[c["faults"] for c in cases],  # type: ignore[misc]
                          environment=[c["environment"] for c in cases],  # type: ignore[misc]
                          rng=np.random.default_rng(11).spawn(3))
    trace = batch.run(3.0, record_every=5)
    children = np.random.default_rng(11).spawn(3)
    for k, c in enumerate(cases):
        single = RoverSim(mission=c["mission"], faults=c["faults"],  # type: ignore[arg-type]
                          environment=c["environment"], rng=children[k])  # type: ignore[arg-type]
        _assert_traces_close(trace.select(k), single.run(3.0, record_every=5))


@pytest.mark.parametrize("k", [0, 1, 2])
def test_scalar_and_numpy_kernels_agree(k: int) -> None:
    c = _cases()[k]
    traces = []
    for kernel in (Kernel.SCALAR, Kernel.NUMPY):
        sim = RoverSim(mission=c["mission"], faults=c["faults"],  # type: ignore[arg-type]
                       environment=c["environment"], rng=np.random.default_rng(5),  # type: ignore[arg-type]
                       kernel=kernel)
        traces.append(sim.run(3.0, record_every=5))
    _assert_traces_close(*traces)


def test_deterministic_for_a_seed_and_different_for_another() -> None:
    env = Environment(roughness_nm=0.01)

    def go(seed: int) -> Trace:
        return RoverSim(mission=SHORT, environment=env, rng=np.random.default_rng(seed)).run(3.0)

    a, b, c = go(1), go(1), go(2)
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert not np.array_equal(a.current_a, c.current_a)


def test_batch_with_one_generator_spawns_one_child_per_rover() -> None:
    env = Environment(roughness_nm=0.01)
    batch = BatchRoverSim(missions=SHORT, environment=env, n_rovers=2,
                          rng=np.random.default_rng(4))
    tr = batch.run(1.0)
    assert not np.array_equal(tr.current_a[:, 0], tr.current_a[:, 1])
    again = BatchRoverSim(missions=SHORT, environment=env, n_rovers=2,
                          rng=np.random.default_rng(4)).run(1.0)
    np.testing.assert_array_equal(tr.current_a, again.current_a)


def test_step_by_step_equals_run() -> None:
    a = RoverSim(mission=SHORT, faults=[ShortCircuitFault(1, FaultModel.B, 0.2, Schedule(0.25))])
    b = RoverSim(mission=SHORT, faults=[ShortCircuitFault(1, FaultModel.B, 0.2, Schedule(0.25))])
    a.run(1.0)
    for _ in range(1000):
        b.step()
    assert b.t_s == pytest.approx(1.0) and b.step_index == 1000
    np.testing.assert_array_equal(a.current_a, b.current_a)
    assert a.x_m == b.x_m


def test_shapes_and_names() -> None:
    batch = BatchRoverSim(n_rovers=5, missions=SHORT)
    batch.step()
    for name in ("current_a", "speed_rad_s", "voltage_v", "temperature_c", "load_torque_nm"):
        assert getattr(batch, name).shape == (5, 4)
    for name in ("x_m", "y_m", "heading_rad", "waypoint_index", "mission_complete"):
        assert getattr(batch, name).shape == (5,)
    one = RoverSim(mission=SHORT)
    one.step()
    assert one.current_a.shape == (4,)
    assert isinstance(one.x_m, float) and isinstance(one.waypoint_index, int)
    assert isinstance(one.mission_complete, bool)
    tr = one.run(0.1, record_every=10)
    assert tr.current_a.shape == (11, 4) and tr.x_m.shape == (11,)


def test_constructor_validation() -> None:
    with pytest.raises(ParameterError):
        BatchRoverSim(missions=[SHORT, SHORT], faults=[[], [], []])
    with pytest.raises(ParameterError):
        BatchRoverSim(n_rovers=2, kernel=Kernel.SCALAR)
    with pytest.raises(ParameterError):
        BatchRoverSim(n_rovers=0)
    with pytest.raises(ParameterError):
        BatchRoverSim(n_rovers=1, dt_s=3e-3)  # the 10 ms control period is not whole steps
    with pytest.raises(ParameterError):
        BatchRoverSim(n_rovers=2).add_fault(2, ShortCircuitFault(1, FaultModel.A, 0.1))
    with pytest.raises(ParameterError, match="one list of faults per rover"):
        BatchRoverSim(n_rovers=1, faults=[ShortCircuitFault(1, FaultModel.A, 0.1)])  # type: ignore[list-item]
    with pytest.raises(ParameterError, match="not a fault"):
        RoverSim().add_fault("wheel=1")  # type: ignore[arg-type]


@pytest.mark.parametrize("name", ["square", "zigzag"])
def test_line_of_sight_guidance_reaches_every_waypoint_in_order(name: str) -> None:
    mission = builtin_mission(name)
    sim = RoverSim(mission=mission)
    tr = sim.run(90.0, record_every=10, stop_after_complete_s=1.0)
    assert sim.mission_complete
    assert sim.waypoint_index == len(mission.waypoints)
    steps = np.diff(tr.waypoint_index)
    assert set(np.unique(steps)) <= {0, 1}  # one at a time, in order
    for k, (wx, wy) in enumerate(mission.waypoints):
        first = int(np.argmax(tr.waypoint_index > k))
        assert math.hypot(tr.x_m[first] - wx, tr.y_m[first] - wy) < mission.acceptance_radius_m
    last = mission.waypoints[-1]
    assert math.hypot(sim.x_m - last[0], sim.y_m - last[1]) < mission.acceptance_radius_m
    assert np.all(np.abs(tr.voltage_v) <= 12.0 + 1e-12)


def test_guidance_from_an_offset_start_converges_onto_the_path() -> None:
    # Facing 90 degrees off the path: turn on the spot, then track y = 0.
    m = Mission("offset", 0.0, 0.0, math.pi / 2, ((8.0, 0.0),), 0.3, 0.6)
    sim = RoverSim(mission=m)
    tr = sim.run(30.0, stop_after_complete_s=0.5)
    assert sim.mission_complete
    assert np.max(np.abs(tr.y_m)) < 0.3
    late = tr.x_m > 3.0
    assert np.max(np.abs(tr.y_m[late])) < 0.02


def test_healthy_cruise_voltage_leaves_headroom() -> None:
    tr = RoverSim(mission=builtin_mission("paper_straight")).run(12.0)
    volts = tr.voltage_v[-300:]
    assert np.all((volts > 5.0) & (volts < 9.0))
    assert np.mean(tr.surge_m_s[-300:]) == pytest.approx(0.7, rel=0.01)


#: a rover that has not reached its first waypoint within this much simulated time never will
FIRST_WAYPOINT_LIMIT_S = 120.0


def test_fault_armed_at_the_first_waypoint_strikes_when_it_is_reached() -> None:
    sim = RoverSim(mission=SHORT)
    sim.arm_fault(ShortCircuitFault(1, FaultModel.B, 0.3), at_waypoint=1)
    assert sim.faults == ()
    while sim.waypoint_index < 1:
        assert sim.t_s < FIRST_WAYPOINT_LIMIT_S, "the first waypoint was never reached"
        current_before = sim.current_a[0]
        sim.step()
    reached_at = sim.t_s
    (fault,) = sim.faults
    assert fault.schedule.onset_s == pytest.approx(reached_at - sim.dt_s, abs=sim.dt_s)
    for _ in range(50):
        sim.step()
    assert sim.current_a[0] > current_before + 0.2


def test_armed_fault_keeps_its_relative_schedule() -> None:
    sim = RoverSim(mission=SHORT)
    sim.arm_fault(ShortCircuitFault(2, FaultModel.A, 0.2, Schedule(onset_s=0.5, end_s=1.0)), 1)
    while sim.waypoint_index < 1:
        assert sim.t_s < FIRST_WAYPOINT_LIMIT_S, "the first waypoint was never reached"
        sim.step()
    (fault,) = sim.faults
    t0 = sim.t_s - sim.dt_s
    assert fault.schedule.onset_s == pytest.approx(t0 + 0.5, abs=sim.dt_s)
    assert fault.schedule.end_s == pytest.approx(t0 + 1.0, abs=sim.dt_s)


def test_live_add_and_clear_faults() -> None:
    sim = RoverSim(mission=builtin_mission("paper_straight"))
    sim.run(4.0)
    healthy = sim.current_a
    sim.add_fault(ShortCircuitFault(1, FaultModel.B, 0.3, Schedule(onset_s=sim.t_s)))
    sim.add_fault(SensorFault(2, SensorSignal.SPEED, SensorFaultKind.BIAS, 0.5))
    sim.run(2.0)
    assert sim.current_a[0] > healthy[0] + 0.4
    assert len(sim.sensor_faults) == 1
    sim.clear_faults(wheel=1)
    assert len(sim.faults) == 1  # the sensor fault on wheel 2 stays
    sim.run(3.0)
    np.testing.assert_allclose(sim.current_a, healthy, atol=0.02)
    sim.clear_faults()
    assert sim.faults == ()


def test_sensor_faults_do_not_touch_the_physics() -> None:
    base = RoverSim(mission=SHORT).run(2.0)
    f = SensorFault(1, SensorSignal.CURRENT, SensorFaultKind.STUCK)
    other = RoverSim(mission=SHORT, faults=[f]).run(2.0)
    np.testing.assert_array_equal(base.current_a, other.current_a)


def test_fault_onset_on_a_step_takes_effect_at_that_step() -> None:
    onset = 0.7  # not exactly representable; k * dt must still count it at k = 700
    sim = RoverSim(mission=SHORT, faults=[ShortCircuitFault(1, FaultModel.B, 0.5,
                                                            Schedule(onset_s=onset))])
    ref = RoverSim(mission=SHORT)
    for _ in range(700):
        sim.step()
        ref.step()
    np.testing.assert_array_equal(sim.current_a, ref.current_a)
    sim.step()
    ref.step()
    assert sim.current_a[0] > ref.current_a[0] + 0.01


def test_discretisation_is_recomputed_only_when_parameters_change(
        monkeypatch: pytest.MonkeyPatch) -> None:
    sizes: list[int] = []
    real = sim_module.discretize

    def counting(*args, **kwargs):  # type: ignore[no-untyped-def]
        sizes.append(int(np.size(args[0])))
        return real(*args, **kwargs)

    monkeypatch.setattr(sim_module, "discretize", counting)
    cold = RoverParams(thermal=ThermalParams(heat_capacity_j_k=1e12))
    RoverSim(params=cold, mission=SHORT).run(2.0)
    assert sizes == [4]  # once, at construction
    sizes.clear()
    faults = [ShortCircuitFault(1, FaultModel.B, 0.3, Schedule(onset_s=1.0))]
    BatchRoverSim(params=cold, missions=SHORT, faults=[faults, []]).run(2.0)
    assert sizes == [8, 1]  # construction, then only the faulty wheel at its onset
    sizes.clear()
    ramp = [ShortCircuitFault(1, FaultModel.A, 0.3, Schedule(onset_s=0.5, ramp_s=0.1))]
    RoverSim(params=cold, mission=SHORT, faults=ramp).run(1.0)
    assert len(sizes) == 1 + 101  # every step of the ramp, both ends included, then no more
    sizes.clear()
    # Heating: re-discretised each time a winding moved more than RETUNE_TEMPERATURE_K.
    hot = RoverParams(thermal=ThermalParams(heat_capacity_j_k=0.5))
    sim = RoverSim(params=hot, mission=SHORT)
    sim.run(2.0)
    rise = float(np.max(sim.temperature_c - 25.0))
    assert 1 < len(sizes) <= 2 + rise / sim_module.RETUNE_TEMPERATURE_K * 4


def test_winding_heats_with_i2r_and_settles_where_the_thermal_model_says() -> None:
    thermal = ThermalParams(heat_capacity_j_k=0.5)  # 4 s time constant
    params = RoverParams(thermal=thermal)
    sim = RoverSim(params=params, mission=Mission("long", 0, 0, 0, ((60.0, 0.0),), 0.3, 0.7),
                   environment=Environment(ambient_c=10.0),
                   faults=[ShortCircuitFault(1, FaultModel.B, 0.3)])
    assert np.all(sim.temperature_c == 10.0)
    sim.run(40.0)
    temp = sim.temperature_c
    r_hot = params.motor.resistance_ohm * 0.7 * (1 + thermal.alpha_per_k * (temp[0] - 25.0))
    expected = 10.0 + sim.current_a[0] ** 2 * r_hot * thermal.thermal_resistance_k_w
    assert temp[0] == pytest.approx(expected, rel=0.02)
    assert temp[0] > temp[1] + 5.0  # the shorted wheel runs hot


def test_loads_and_roughness_do_not_move_a_parked_rover_but_a_slope_load_does() -> None:
    env = Environment(roughness_nm=0.02, loads=(LoadDisturbance(1, 0.2),))
    sim = RoverSim(mission=SHORT, environment=env, rng=np.random.default_rng(0))
    sim.set_manual_voltage([0.0] * 4)
    sim.run(3.0)
    assert np.max(np.abs(sim.speed_rad_s)) < 1e-6
    sim.add_load(LoadDisturbance(1, 0.2, resistive=False))
    sim.run(1.0)
    assert sim.speed_rad_s[0] < -0.05  # a constant torque turns the wheel backwards
    sim.clear_loads()
    sim.set_manual_voltage(None)
    sim.run(3.0)
    assert sim.surge_m_s > 0.3  # handed back to guidance and control


def test_roughness_makes_the_currents_fluctuate() -> None:
    calm = RoverSim(mission=builtin_mission("paper_straight")).run(10.0)
    rough = RoverSim(mission=builtin_mission("paper_straight"),
                     environment=Environment(roughness_nm=0.02),
                     rng=np.random.default_rng(9)).run(10.0)
    late = slice(-400, None)
    assert np.std(calm.current_a[late, 0]) < 1e-4
    assert np.std(rough.current_a[late, 0]) > 0.01


@settings(max_examples=200, deadline=None)
@given(onset=st.floats(0, 5), ramp=st.sampled_from([0.0, 0.3, 2.0]),
       period=st.sampled_from([0.0, 0.7, 1.3]), duty=st.sampled_from([0.3, 0.5, 1.0]),
       end=st.sampled_from([None, 3.0, 8.0]), t=st.floats(0, 10))
def test_next_change_is_never_late(onset: float, ramp: float, period: float, duty: float,
                                   end: float | None, t: float) -> None:
    if end is not None and end < onset:
        end = None
    s = Schedule(onset_s=onset, ramp_s=ramp, period_s=period, duty=duty, end_s=end)
    nxt = next_change_s(s, t)
    assert nxt >= t
    if nxt == t:
        return  # ramping: evaluated every step
    # The severity is constant from t up to (not including) the announced change.
    horizon = min(nxt, t + 10.0)
    probes = np.linspace(t, horizon, 60, endpoint=False)
    level = s.severity(t)
    assert all(s.severity(float(p)) == level for p in probes)
