"""The rover digital twin, advanced in fixed steps: a batch of N rovers, or one.

:class:`BatchRoverSim` holds the state of N rovers (wheel quantities as (N, 4) arrays, wheel
1 front-left, 2 front-right, 3 rear-left, 4 rear-right) and advances them together at
``dt_s`` (1 ms by default). Each step it

1. applies the faults and load disturbances whose schedules changed (``faults.motor_scales``),
2. on a control tick (every ``ControllerParams.period_s``, 10 ms) runs the LoS guidance and
   the two PIDs (``control.py``), the terrain grade and roughness, and every
   ``THERMAL_PERIOD_S`` the winding temperatures (``thermal.py``, heated by the mean I^2 R
   with R = R0 x fault scale x ``resistance_factor(T)``), and
3. advances the four motors exactly (``motor.discretize``, zero-order hold, load torque held
   over the step) and the body (eq. 1, ``rover.py``) by semi-implicit Euler with the contact
   forces of the step's start (stable at 1 ms, see ``rover.py``).

``discretize`` is only re-run for the wheels whose R, L, Ke, Kt or b changed: a fault
schedule step, a ramp, or a winding temperature that moved more than
``RETUNE_TEMPERATURE_K`` since the last time. For N = 1 the physics runs as fused scalar
Python (numpy's per-call overhead dominates tiny arrays); for N > 1 as numpy arrays. Both
kernels compute the same thing and are tested against each other.

Each motor may differ from the nominal one within its manufacturing tolerance
(:class:`MotorSpread`: multipliers on R, Ke and Kt per wheel), and a stop-and-go mission
(``Mission.dwell_s``) stands still at each waypoint, 0 V and its PIDs reset, before it drives on.

Faults can be added and cleared while running (``add_fault``, ``clear_faults``) or armed to
strike when a rover reaches a waypoint (``arm_fault``), with their schedule counted from that
moment. Randomness (terrain roughness) comes from the seeded generator(s) passed in: one child
generator per rover, drawn in blocks, so rover k of a batch evolves exactly like a single rover
given the same child generator. No I/O, no clock.

:class:`RoverSim` is the one-rover wrapper with the same names, returning (4,) arrays and floats.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from enum import Enum

import numpy as np
import numpy.typing as npt

from emulator.control import PID, ControllerParams, line_of_sight, mix_skid_steer, wrap_angle
from emulator.errors import ParameterError
from emulator.faults import (
    Fault,
    FrictionFault,
    Schedule,
    SensorFault,
    ShortCircuitFault,
    motor_scales,
)
from emulator.mission import Mission, builtin_mission
from emulator.motor import discretize
from emulator.rover import (
    SLIP_EPS2_M2_S2,
    ConstantGrade,
    Environment,
    LoadDisturbance,
    RoverParams,
    gravity_body_n,
    normal_load_n,
)
from emulator.thermal import resistance_factor, step_temperature

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

#: Re-discretise a wheel's motor when its winding temperature moved this much (K), ~0.04 % R.
RETUNE_TEMPERATURE_K = 0.1
#: Winding temperatures are advanced every this many seconds (the thermal time constant is
#: minutes; the heat is the mean I^2 R over the interval, so nothing is lost).
THERMAL_PERIOD_S = 0.1
#: Number of control ticks of roughness noise drawn at once from each rover's generator.
ROUGHNESS_BLOCK = 128
_NEVER = np.iinfo(np.int64).max


class Kernel(Enum):
    """How the physics step is computed."""

    AUTO = "auto"  # scalar for one rover, numpy otherwise
    NUMPY = "numpy"
    SCALAR = "scalar"


@dataclass(frozen=True)
class Trace:
    """Samples of a run. Shapes: ``t_s`` (n,); per-rover ``(n, N)``; per-wheel ``(n, N, 4)``.

    For :class:`RoverSim` (or after :meth:`select`) the rover axis is dropped: ``(n,)`` and
    ``(n, 4)``. ``voltage_v`` is the voltage applied over the step that ended at each sample.
    """

    t_s: FloatArray
    x_m: FloatArray
    y_m: FloatArray
    heading_rad: FloatArray
    surge_m_s: FloatArray
    yaw_rate_rad_s: FloatArray
    current_a: FloatArray
    speed_rad_s: FloatArray
    voltage_v: FloatArray
    temperature_c: FloatArray
    load_torque_nm: FloatArray
    waypoint_index: IntArray

    def select(self, rover_index: int) -> Trace:
        """The trace of one rover of a batch trace (rover axis removed)."""
        fields = {name: getattr(self, name)[:, rover_index]
                  for name in self.__dataclass_fields__ if name != "t_s"}
        return Trace(t_s=self.t_s, **fields)

    def __len__(self) -> int:
        return int(self.t_s.shape[0])


@dataclass(frozen=True)
class MotorSpread:
    """One rover's motors against the nominal ones: multipliers on R, Ke and Kt of wheels 1-4.

    A healthy motor within a +-5 % tolerance has each factor in [0.95, 1.05]. The factors
    multiply the nominal constants before faults and temperature act on them.
    """

    resistance: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    emf: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    torque: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)

    def __post_init__(self) -> None:
        for name in ("resistance", "emf", "torque"):
            values = getattr(self, name)
            if len(values) != 4 or not all(math.isfinite(v) and v > 0 for v in values):
                raise ParameterError(f"MotorSpread.{name} needs 4 positive finite factors")


def next_change_s(schedule: Schedule, t_s: float) -> float:
    """Earliest time at or after ``t_s`` at which ``schedule.severity`` may differ from now.

    ``t_s`` itself while a ramp is growing (the severity changes continuously); ``inf`` when
    nothing will ever change again.
    """
    s = schedule
    if s.end_s is not None and t_s >= s.end_s:
        return math.inf
    if t_s < s.onset_s:
        return s.onset_s
    since = t_s - s.onset_s
    nxt = math.inf if s.end_s is None else s.end_s
    if s.period_s > 0.0:
        phase = since % s.period_s
        start = t_s - phase
        if phase >= s.duty * s.period_s:
            return min(nxt, start + s.period_s)
        if s.duty < 1.0:
            nxt = min(nxt, start + s.duty * s.period_s)
    if s.ramp_s > 0.0 and since < s.ramp_s:
        return t_s
    return nxt


def _shift(schedule: Schedule, by_s: float) -> Schedule:
    return replace(schedule, onset_s=schedule.onset_s + by_s,
                   end_s=None if schedule.end_s is None else schedule.end_s + by_s)


def shift_fault(fault: Fault, by_s: float) -> Fault:
    """The same fault with its schedule (onset and end) moved ``by_s`` seconds later."""
    return replace(fault, schedule=_shift(fault.schedule, by_s))


def _as_list(value: object, n: int | None, what: str) -> list[object] | None:
    """A per-rover sequence as a list (length checked against ``n``); otherwise None."""
    if value is None:
        return None
    if isinstance(value, (list, tuple)):
        if n is not None and len(value) != n:
            raise ParameterError(f"{what}: expected {n} entries (one per rover), got {len(value)}")
        return list(value)
    return None


class BatchRoverSim:
    """N rovers advanced together; see the module docstring.

    Parameters
    ----------
    params:
        One :class:`~emulator.rover.RoverParams` for every rover (default ``RoverParams()``).
    missions:
        One mission shared by all, or a sequence with one per rover (default the bundled
        ``paper_straight``).
    faults:
        A sequence with one iterable of faults per rover (default none). Sensor faults are kept
        (see :meth:`faults`) but do not touch the physics; ``sensors.measure`` applies them.
    environment:
        One :class:`~emulator.rover.Environment` for all, or one per rover.
    controller:
        :class:`~emulator.control.ControllerParams` (gains, LoS look-ahead, control period).
    rng:
        A seeded ``numpy.random.Generator`` (spawned into one child per rover when N > 1) or a
        sequence of N generators used as they are. Default ``default_rng(0)``.
    n_rovers:
        N, needed only when no argument above is a per-rover sequence.
    dt_s:
        Physics step (s); the control period must be a whole number of steps.
    kernel:
        :class:`Kernel` choice (default AUTO).
    """

    def __init__(
        self,
        params: RoverParams | None = None,
        missions: Mission | Sequence[Mission] | None = None,
        faults: Sequence[Iterable[Fault]] | None = None,
        environment: Environment | Sequence[Environment] | None = None,
        controller: ControllerParams | None = None,
        rng: np.random.Generator | Sequence[np.random.Generator] | None = None,
        n_rovers: int | None = None,
        dt_s: float = 1e-3,
        kernel: Kernel = Kernel.AUTO,
        spread: MotorSpread | Sequence[MotorSpread] | None = None,
    ) -> None:
        self.params = params if params is not None else RoverParams()
        self.controller = controller if controller is not None else ControllerParams()
        if not isinstance(self.params, RoverParams):
            raise ParameterError("params must be a RoverParams")
        n = n_rovers
        for value in (missions, faults, environment, rng, spread):
            if isinstance(value, (list, tuple)):
                if n is not None and len(value) != n:
                    raise ParameterError(
                        f"per-rover arguments disagree on the number of rovers ({n} vs "
                        f"{len(value)})")
                n = len(value)
        n = 1 if n is None else int(n)
        if n < 1:
            raise ParameterError("need at least one rover")
        self._n = n
        if not math.isfinite(dt_s) or dt_s <= 0:
            raise ParameterError(f"dt_s must be > 0, got {dt_s!r}")
        if dt_s * self.params.fastest_mode_1_s() > 1.0:
            raise ParameterError(
                f"dt_s = {dt_s} s is too long for the traction stiffness (fastest mode "
                f"{self.params.fastest_mode_1_s():.0f} 1/s): use dt_s <= "
                f"{1.0 / self.params.fastest_mode_1_s():.2e} s or a larger slip_velocity_m_s")
        self.dt_s = float(dt_s)
        ce = self.controller.period_s / self.dt_s
        if abs(ce - round(ce)) > 1e-6 or round(ce) < 1:
            raise ParameterError("the control period must be a whole number of physics steps")
        self._control_every = int(round(ce))
        if not isinstance(kernel, Kernel):
            raise ParameterError("kernel must be a Kernel")
        self._scalar = kernel is Kernel.SCALAR or (kernel is Kernel.AUTO and n == 1)
        if self._scalar and n != 1:
            raise ParameterError("the scalar kernel runs one rover only")

        # Missions, environments, faults, generators: one per rover.
        m_list = _as_list(missions, n, "missions")
        if m_list is None:
            m_list = [missions if missions is not None else builtin_mission("paper_straight")] * n
        if not all(isinstance(m, Mission) for m in m_list):
            raise ParameterError("missions must be Mission values")
        self._missions: list[Mission] = m_list  # type: ignore[assignment]
        e_list = _as_list(environment, n, "environment")
        if e_list is None:
            e_list = [environment if environment is not None else Environment()] * n
        if not all(isinstance(e, Environment) for e in e_list):
            raise ParameterError("environment must be Environment values")
        self._envs: list[Environment] = e_list  # type: ignore[assignment]
        if faults is None:
            self._faults: list[list[Fault]] = [[] for _ in range(n)]
        else:
            if (isinstance(faults, (str, bytes)) or len(faults) != n
                    or any(isinstance(f, (ShortCircuitFault, FrictionFault, SensorFault))
                           for f in faults)):
                raise ParameterError("faults must be a sequence with one list of faults per rover")
            self._faults = [list(f) for f in faults]
            for f in (f for row in self._faults for f in row):
                if not isinstance(f, (ShortCircuitFault, FrictionFault, SensorFault)):
                    raise ParameterError(f"not a fault: {f!r}")
        s_list = _as_list(spread, n, "spread")
        if s_list is None:
            s_list = [spread if spread is not None else MotorSpread()] * n
        spreads = [s for s in s_list if isinstance(s, MotorSpread)]
        if len(spreads) != n:
            raise ParameterError("spread must be MotorSpread values")
        self._spread_r = np.array([s.resistance for s in spreads])
        self._spread_ke = np.array([s.emf for s in spreads])
        self._spread_kt = np.array([s.torque for s in spreads])
        self._loads: list[list[LoadDisturbance]] = [list(e.loads) for e in self._envs]
        self._armed: list[list[tuple[int, Fault]]] = [[] for _ in range(n)]
        if rng is None:
            rng = np.random.default_rng(0)
        if isinstance(rng, np.random.Generator):
            self._rngs = [rng] if n == 1 else list(rng.spawn(n))
        else:
            self._rngs = list(rng)
            if not all(isinstance(g, np.random.Generator) for g in self._rngs):
                raise ParameterError("rng must be a numpy Generator or a sequence of them")

        p = self.params
        self._wheel_x = p.wheel_x_m
        self._wheel_y = p.wheel_y_m
        self._k = 0
        shape = (n, 4)
        # Pose and body velocity, kept as (N, 1) to broadcast against wheels.
        self._x = np.array([[m.start_x_m] for m in self._missions])
        self._y = np.array([[m.start_y_m] for m in self._missions])
        self._psi = np.array([[m.start_heading_rad] for m in self._missions])
        self._u = np.zeros((n, 1))
        self._v = np.zeros((n, 1))
        self._r = np.zeros((n, 1))
        self._current = np.zeros(shape)
        self._speed = np.zeros(shape)
        self._voltage = np.zeros(shape)
        self._load_torque = np.zeros(shape)
        self._ambient = np.array([[e.ambient_c] for e in self._envs])
        self._temp = np.repeat(self._ambient, 4, axis=1)
        self._heat_acc = np.zeros(shape)
        self._heat_steps = 0
        self._thermal_every = max(1, int(round(THERMAL_PERIOD_S / self.dt_s)))
        # Fault scales and the parameters the cached discretisation was made for.
        self._rs = np.ones(shape)
        self._ls = np.ones(shape)
        self._ks = np.ones(shape)
        self._extra_b = np.zeros(shape)
        self._disc_temp = self._temp.copy()
        self._coef = np.zeros((8, n, 4))  # Phi00 Phi01 Phi10 Phi11 G00 G01 G10 G11
        self._dirty = np.ones(shape, dtype=bool)
        self._any_dirty = True
        # Loads: scheduled (from LoadDisturbance) plus roughness, held per control tick.
        # Load torque terms: ``resist * tanh(w / w0) + const`` on top of the traction.
        self._sched_resist = np.zeros(shape)  # resistive LoadDisturbance (oppose rolling)
        self._sched_const = np.zeros(shape)  # constant LoadDisturbance (a slope step)
        self._rough = np.zeros(shape)
        self._resist = np.zeros(shape)  # rolling resistance + resistive loads + roughness

        self._rough_std = np.array([[e.roughness_nm] for e in self._envs])
        self._rough_decay = np.exp(-self.controller.period_s
                                   / np.array([[e.roughness_time_s] for e in self._envs]))
        self._rough_gain = self._rough_std * np.sqrt(1.0 - self._rough_decay**2)
        self._rough_on = bool(np.any(self._rough_std > 0))
        self._rough_block = np.zeros((n, ROUGHNESS_BLOCK, 4))
        self._rough_pos = ROUGHNESS_BLOCK
        self._grade_groups: list[tuple[object, IntArray]] = []
        groups: dict[int, tuple[object, list[int]]] = {}
        for i, e in enumerate(self._envs):
            groups.setdefault(id(e.grade), (e.grade, []))[1].append(i)
        self._grade_groups = [(g, np.array(ix)) for g, ix in groups.values()]
        # Level ground everywhere: normal loads fixed and no g(eta), nothing to update.
        self._terrain_static = all(isinstance(e.grade, ConstantGrade) and e.grade.dz_dx == 0
                                   and e.grade.dz_dy == 0 for e in self._envs)
        self._normal = np.zeros((n, 1))
        self._grav_x = np.zeros((n, 1))
        self._grav_y = np.zeros((n, 1))
        self._update_terrain()
        # Guidance: padded polyline start -> waypoints per rover.
        kmax = max(len(m.waypoints) for m in self._missions)
        self._path_x = np.zeros((n, kmax + 1))
        self._path_y = np.zeros((n, kmax + 1))
        for i, m in enumerate(self._missions):
            pts = [(m.start_x_m, m.start_y_m), *m.waypoints]
            pts += [pts[-1]] * (kmax + 1 - len(pts))
            self._path_x[i] = [q[0] for q in pts]
            self._path_y[i] = [q[1] for q in pts]
        self._n_wp = np.array([len(m.waypoints) for m in self._missions])
        self._accept = np.array([m.acceptance_radius_m for m in self._missions])
        self._cruise = np.array([m.cruise_speed_m_s for m in self._missions])
        self._wp_index = np.zeros(n, dtype=np.int64)
        self._complete = np.zeros(n, dtype=bool)
        self._dwell = np.array([m.dwell_s for m in self._missions])
        self._hold_until = np.full(n, -math.inf)  # stop-and-go: standing still until then
        pid_shape: tuple[int, ...] = () if self._scalar else (n,)
        self._surge_pid = PID(self.controller.surge, pid_shape)
        self._heading_pid = PID(self.controller.heading, pid_shape)
        m0 = self._missions[0]
        self._path0 = [(m0.start_x_m, m0.start_y_m), *m0.waypoints]  # scalar guidance
        self._manual = np.zeros(n, dtype=bool)
        self._manual_v = np.zeros(shape)
        self._rows = np.arange(n)
        # Schedules: step index at which each rover's faults/loads must be looked at again.
        self._next_eval_k = np.zeros(n, dtype=np.int64)
        self._next_eval_min = 0
        self._evaluate_due()
        self._retune()

    # ----------------------------------------------------------------------------- properties
    @property
    def n_rovers(self) -> int:
        return self._n

    @property
    def step_index(self) -> int:
        """Number of physics steps taken."""
        return self._k

    @property
    def t_s(self) -> float:
        """Simulated time (s), ``step_index * dt_s``."""
        return self._k * self.dt_s

    @property
    def missions(self) -> tuple[Mission, ...]:
        return tuple(self._missions)

    @property
    def current_a(self) -> FloatArray:
        """True armature currents (A), (N, 4)."""
        return self._current.copy()

    @property
    def speed_rad_s(self) -> FloatArray:
        """True wheel (gear-motor output) speeds (rad/s), (N, 4)."""
        return self._speed.copy()

    @property
    def voltage_v(self) -> FloatArray:
        """Motor voltages applied over the last step (V), (N, 4)."""
        return self._voltage.copy()

    @property
    def load_torque_nm(self) -> FloatArray:
        """Load torque from the ground over the last step (N m), (N, 4)."""
        return self._load_torque.copy()

    @property
    def temperature_c(self) -> FloatArray:
        """Winding temperatures (degC), (N, 4)."""
        return self._temp.copy()

    @property
    def x_m(self) -> FloatArray:
        return self._x[:, 0].copy()

    @property
    def y_m(self) -> FloatArray:
        return self._y[:, 0].copy()

    @property
    def heading_rad(self) -> FloatArray:
        """Heading (rad), unwrapped (it counts whole turns), (N,)."""
        return self._psi[:, 0].copy()

    @property
    def surge_m_s(self) -> FloatArray:
        return self._u[:, 0].copy()

    @property
    def sway_m_s(self) -> FloatArray:
        return self._v[:, 0].copy()

    @property
    def yaw_rate_rad_s(self) -> FloatArray:
        return self._r[:, 0].copy()

    @property
    def waypoint_index(self) -> IntArray:
        """Index of the waypoint each rover is heading for; ``len(waypoints)`` once done."""
        return self._wp_index.copy()

    @property
    def mission_complete(self) -> BoolArray:
        """True for rovers that reached their last waypoint (they then stop: 0 V)."""
        return self._complete.copy()

    def faults(self, rover_index: int) -> tuple[Fault, ...]:
        """Every fault currently attached to a rover (motor and sensor)."""
        return tuple(self._faults[self._check_rover(rover_index)])

    def sensor_faults(self, rover_index: int) -> tuple[SensorFault, ...]:
        """The sensor faults of a rover, for ``sensors.measure``."""
        return tuple(f for f in self._faults[self._check_rover(rover_index)]
                     if isinstance(f, SensorFault))

    # ---------------------------------------------------------------------- live injection
    def _check_rover(self, rover_index: int) -> int:
        if not isinstance(rover_index, (int, np.integer)) or not 0 <= rover_index < self._n:
            raise ParameterError(f"rover_index must be 0..{self._n - 1}, got {rover_index!r}")
        return int(rover_index)

    def add_fault(self, rover_index: int, fault: Fault) -> None:
        """Attach ``fault`` to a rover now; its schedule is in simulation time."""
        i = self._check_rover(rover_index)
        if not isinstance(fault, (ShortCircuitFault, FrictionFault, SensorFault)):
            raise ParameterError(f"not a fault: {fault!r}")
        self._faults[i].append(fault)
        self._evaluate([i])

    def arm_fault(self, rover_index: int, fault: Fault, at_waypoint: int = 1) -> None:
        """Add ``fault`` when the rover's ``waypoint_index`` first reaches ``at_waypoint``.

        The fault's schedule is then counted from that moment (``onset_s`` 0 = at once). The
        paper's scenario is ``arm_fault(0, ShortCircuitFault(1, FaultModel.B, 0.3), 1)``.
        """
        i = self._check_rover(rover_index)
        if at_waypoint < 0:
            raise ParameterError("at_waypoint must be >= 0")
        self._armed[i].append((int(at_waypoint), fault))
        self._fire_armed()

    def clear_faults(self, rover_index: int, wheel: int | None = None) -> None:
        """Remove a rover's faults (all, or those on ``wheel``), including armed ones."""
        i = self._check_rover(rover_index)
        if wheel is None:
            self._faults[i].clear()
            self._armed[i].clear()
        else:
            self._faults[i] = [f for f in self._faults[i] if f.wheel != wheel]
            self._armed[i] = [(w, f) for w, f in self._armed[i] if f.wheel != wheel]
        self._evaluate([i])

    def remove_shorts(self, rover_index: int, wheel: int) -> int:
        """Remove the active short-circuit faults of ``wheel`` (other kinds stay); return how
        many were removed."""
        i = self._check_rover(rover_index)
        kept = [f for f in self._faults[i]
                if not (f.wheel == wheel and isinstance(f, ShortCircuitFault))]
        removed = len(self._faults[i]) - len(kept)
        self._faults[i] = kept
        self._evaluate([i])
        return removed

    def add_load(self, rover_index: int, load: LoadDisturbance) -> None:
        """Add a scheduled per-wheel load disturbance to a rover now."""
        i = self._check_rover(rover_index)
        if not isinstance(load, LoadDisturbance):
            raise ParameterError("load must be a LoadDisturbance")
        self._loads[i].append(load)
        self._evaluate([i])

    def clear_loads(self, rover_index: int) -> None:
        """Remove every scheduled load disturbance of a rover."""
        i = self._check_rover(rover_index)
        self._loads[i].clear()
        self._evaluate([i])

    def set_manual_voltage(self, rover_index: int, voltage_v: npt.ArrayLike | None) -> None:
        """Drive a rover open loop with fixed wheel voltages (4,) (V); ``None`` hands it back
        to guidance and control. Voltages are clipped to the supply."""
        i = self._check_rover(rover_index)
        if voltage_v is None:
            self._manual[i] = False
            return
        v = np.asarray(voltage_v, dtype=np.float64)
        if v.shape != (4,) or not np.all(np.isfinite(v)):
            raise ParameterError("manual voltage must be 4 finite numbers")
        vs = self.params.motor.supply_voltage_v
        self._manual[i] = True
        self._manual_v[i] = np.clip(v, -vs, vs)

    # ------------------------------------------------------------------------ schedules
    def _eval_time(self) -> float:
        # A hair past the step's instant, so an onset exactly on a step counts at that step.
        return (self._k + 1e-6) * self.dt_s

    def _evaluate(self, rovers: Iterable[int]) -> None:
        """Re-apply the faults and loads of ``rovers`` at the current time."""
        t = self._eval_time()
        for i in rovers:
            faults = self._faults[i]
            nxt = math.inf
            for w in range(4):
                s = motor_scales(faults, w + 1, t)
                new = (s.resistance, s.inductance, s.flux, s.extra_friction_nm_s_rad)
                old = (self._rs[i, w], self._ls[i, w], self._ks[i, w], self._extra_b[i, w])
                if new != old:
                    self._rs[i, w], self._ls[i, w], self._ks[i, w], self._extra_b[i, w] = new
                    self._dirty[i, w] = True
                    self._any_dirty = True
            for f in faults:
                if not isinstance(f, SensorFault):
                    nxt = min(nxt, next_change_s(f.schedule, t))
            resist = [0.0, 0.0, 0.0, 0.0]
            const = [0.0, 0.0, 0.0, 0.0]
            for d in self._loads[i]:
                torque = d.torque_nm * d.schedule.severity(t)
                (resist if d.resistive else const)[d.wheel - 1] += torque
                nxt = min(nxt, next_change_s(d.schedule, t))
            self._sched_resist[i] = resist
            self._sched_const[i] = const
            if math.isinf(nxt):
                k_next = _NEVER
            else:
                k_next = max(self._k + 1, math.ceil(nxt / self.dt_s - 1e-6))
            self._next_eval_k[i] = k_next
        self._next_eval_min = int(self._next_eval_k.min())
        self._refresh_resist()

    def _evaluate_due(self) -> None:
        due = np.flatnonzero(self._next_eval_k <= self._k)
        self._evaluate(due.tolist())

    def _fire_armed(self) -> None:
        t = self.t_s
        for i in range(self._n):
            if not self._armed[i]:
                continue
            ready = [(w, f) for w, f in self._armed[i] if self._wp_index[i] >= w]
            if ready:
                self._armed[i] = [(w, f) for w, f in self._armed[i] if self._wp_index[i] < w]
                self._faults[i].extend(shift_fault(f, t) for _, f in ready)
                self._evaluate([i])

    # -------------------------------------------------------------------------- retuning
    def _retune(self) -> None:
        """Re-discretise the motors of the dirty wheels (R, L, Ke, Kt or b changed)."""
        if not self._any_dirty:
            return
        mp = self.params.motor
        idx = np.nonzero(self._dirty)
        r_eff = (mp.resistance_ohm * self._spread_r[idx] * self._rs[idx]
                 * resistance_factor(self._temp[idx], self.params.thermal))
        k_eff = self._ks[idx]
        phi, gamma = discretize(
            r_eff, mp.inductance_h * self._ls[idx],
            mp.torque_constant_nm_a * self._spread_kt[idx] * k_eff,
            mp.emf_constant_v_s_rad * self._spread_ke[idx] * k_eff,
            mp.viscous_friction_nm_s_rad + self._extra_b[idx],
            mp.inertia_kg_m2, self.dt_s)
        c = self._coef
        c[0][idx], c[1][idx] = phi[:, 0, 0], phi[:, 0, 1]
        c[2][idx], c[3][idx] = phi[:, 1, 0], phi[:, 1, 1]
        c[4][idx], c[5][idx] = gamma[:, 0, 0], gamma[:, 0, 1]
        c[6][idx], c[7][idx] = gamma[:, 1, 0], gamma[:, 1, 1]
        self._disc_temp[idx] = self._temp[idx]
        self._dirty[...] = False
        self._any_dirty = False

    # ----------------------------------------------------------------------- control tick
    def _update_terrain(self) -> None:
        t = self.t_s
        for grade, ix in self._grade_groups:
            gx, gy = grade(t, self._x[ix, 0], self._y[ix, 0])  # type: ignore[operator]
            gx = np.asarray(gx, dtype=np.float64)
            gy = np.asarray(gy, dtype=np.float64)
            self._normal[ix, 0] = normal_load_n(self.params, gx, gy)
            fx, fy = gravity_body_n(self.params, gx, gy, self._psi[ix, 0])
            self._grav_x[ix, 0] = fx
            self._grav_y[ix, 0] = fy
        self._refresh_resist()

    def _refresh_resist(self) -> None:
        p = self.params
        self._resist = (p.rolling_resistance * p.wheel_radius_m * self._normal
                        + self._sched_resist + self._rough)

    def _control_tick(self) -> None:
        """Temperature, terrain, roughness, then guidance and control (every control period)."""
        p = self.params
        if self._heat_steps >= self._thermal_every:
            # Winding temperature from the mean I^2 R since the last update.
            r_eff = (p.motor.resistance_ohm * self._spread_r * self._rs
                     * resistance_factor(self._temp, p.thermal))
            heat_w = self._heat_acc * (r_eff / self._heat_steps)
            self._temp = step_temperature(self._temp, self._ambient, heat_w,
                                          self._heat_steps * self.dt_s, p.thermal)
            self._heat_acc[...] = 0.0
            self._heat_steps = 0
            moved = np.abs(self._temp - self._disc_temp) > RETUNE_TEMPERATURE_K
            if moved.any():
                self._dirty |= moved
                self._any_dirty = True
        if not self._terrain_static:
            self._update_terrain()
        if self._rough_on:
            if self._rough_pos == ROUGHNESS_BLOCK:
                for i, g in enumerate(self._rngs):
                    self._rough_block[i] = g.standard_normal((ROUGHNESS_BLOCK, 4))
                self._rough_pos = 0
            noise = self._rough_block[:, self._rough_pos, :]
            self._rough_pos += 1
            self._rough = self._rough_decay * self._rough + self._rough_gain * noise
            self._refresh_resist()
        if self._scalar:
            self._guide_scalar()
        else:
            self._guide_numpy()

    def _guide_numpy(self) -> None:
        """LoS guidance, the two PIDs and the skid-steer mix for all rovers (arrays)."""
        cp = self.controller
        period = cp.period_s
        x, y, psi = self._x[:, 0], self._y[:, 0], self._psi[:, 0]
        rows = self._rows
        # Acceptance radius first, then LoS on the (possibly new) segment.
        j = np.minimum(self._wp_index, self._n_wp - 1)
        dist = np.hypot(self._path_x[rows, j + 1] - x, self._path_y[rows, j + 1] - y)
        reached = ~self._complete & (dist < self._accept)
        if reached.any():
            self._wp_index = self._wp_index + reached
            done = reached & (self._wp_index >= self._n_wp)
            if done.any():
                self._complete = self._complete | done
                self._surge_pid.reset(done)
                self._heading_pid.reset(done)
            stop = reached & ~self._complete & (self._dwell > 0)
            if stop.any():
                self._hold_until = np.where(stop, self.t_s + self._dwell, self._hold_until)
                self._surge_pid.reset(stop)
                self._heading_pid.reset(stop)
            self._fire_armed()
        active = ~self._complete & (self.t_s >= self._hold_until - 1e-9)
        j = np.minimum(self._wp_index, self._n_wp - 1)
        tx, ty = self._path_x[rows, j + 1], self._path_y[rows, j + 1]
        psi_d, _, dist = line_of_sight(x, y, self._path_x[rows, j], self._path_y[rows, j],
                                       tx, ty, cp.look_ahead_m)
        err = wrap_angle(psi_d - psi)
        supply = self.params.motor.supply_voltage_v
        turn_v = self._heading_pid.update(err, period, error_rate=-self._r[:, 0], active=active)
        turn_v = np.minimum(np.maximum(turn_v, -supply), supply)
        speed_d = self._cruise
        if cp.slow_down_m > 0:
            taper = np.minimum(np.maximum(dist / cp.slow_down_m, cp.min_speed_fraction), 1.0)
            speed_d = np.where(j == self._n_wp - 1, speed_d * taper, speed_d)
        if cp.turn_slowdown:
            speed_d = speed_d * np.maximum(np.cos(err), 0.0)
        room = supply - np.abs(turn_v)
        surge_v = self._surge_pid.update(speed_d - self._u[:, 0], period, output_min=-room,
                                         output_max=room, active=active)
        left, right = mix_skid_steer(surge_v, turn_v, supply)
        left = np.where(active, left, 0.0)
        right = np.where(active, right, 0.0)
        volts = np.stack([left, right, left, right], axis=1)
        if self._manual.any():
            volts = np.where(self._manual[:, None], self._manual_v, volts)
        self._voltage = np.minimum(np.maximum(volts, -supply), supply)

    def _guide_scalar(self) -> None:
        """:meth:`_guide_numpy` for one rover in plain floats (same law, same order)."""
        cp = self.controller
        period = cp.period_s
        x, y, psi = float(self._x[0, 0]), float(self._y[0, 0]), float(self._psi[0, 0])
        path, n_wp = self._path0, int(self._n_wp[0])
        complete = bool(self._complete[0])
        wp = int(self._wp_index[0])
        j = min(wp, n_wp - 1)
        if not complete and math.hypot(path[j + 1][0] - x, path[j + 1][1] - y) \
                < float(self._accept[0]):
            wp += 1
            self._wp_index[0] = wp
            if wp >= n_wp:
                complete = True
                self._complete[0] = True
                self._surge_pid.reset()
                self._heading_pid.reset()
            elif self._dwell[0] > 0:
                self._hold_until[0] = self.t_s + float(self._dwell[0])
                self._surge_pid.reset()
                self._heading_pid.reset()
            self._fire_armed()
        active = not complete and self.t_s >= float(self._hold_until[0]) - 1e-9
        j = min(wp, n_wp - 1)
        (fx, fy), (tx, ty) = path[j], path[j + 1]
        alpha = math.atan2(ty - fy, tx - fx)
        cross = -(x - fx) * math.sin(alpha) + (y - fy) * math.cos(alpha)
        psi_d = alpha + math.atan(-cross / cp.look_ahead_m)
        err = (psi_d - psi + math.pi) % (2.0 * math.pi) - math.pi
        turn_v = float(self._heading_pid.update(err, period, error_rate=-float(self._r[0, 0]),
                                                active=active))
        speed_d = float(self._cruise[0])
        if cp.slow_down_m > 0 and j == n_wp - 1:
            dist = math.hypot(tx - x, ty - y)
            speed_d = speed_d * min(max(dist / cp.slow_down_m, cp.min_speed_fraction), 1.0)
        if cp.turn_slowdown:
            speed_d = speed_d * max(math.cos(err), 0.0)
        supply = self.params.motor.supply_voltage_v
        turn_v = min(max(turn_v, -supply), supply)
        room = supply - abs(turn_v)
        surge_v = float(self._surge_pid.update(speed_d - float(self._u[0, 0]), period,
                                               output_min=-room, output_max=room,
                                               active=active))
        surge_v = min(max(surge_v, -room), room)
        if self._manual[0]:
            self._voltage[0] = self._manual_v[0]
        elif active:
            left, right = surge_v - turn_v, surge_v + turn_v
            self._voltage[0] = (left, right, left, right)
        else:
            self._voltage[0] = 0.0

    # ---------------------------------------------------------------------------- stepping
    def step(self) -> None:
        """Advance every rover by one physics step ``dt_s``."""
        self._advance(1)

    def _advance(self, n_steps: int) -> None:
        remaining = n_steps
        ce = self._control_every
        while remaining > 0:
            if self._k >= self._next_eval_min:
                self._evaluate_due()
            if self._k % ce == 0:
                self._control_tick()
            if self._any_dirty:
                self._retune()
            chunk = min(remaining, ce - self._k % ce, max(1, self._next_eval_min - self._k))
            if self._scalar:
                self._kernel_scalar(chunk)
            else:
                self._kernel_numpy(chunk)
            self._k += chunk
            self._heat_steps += chunk
            remaining -= chunk

    def _kernel_numpy(self, n_steps: int) -> None:
        """``n_steps`` physics steps for all rovers as (N, 4) array operations."""
        p = self.params
        dt = self.dt_s
        rw = p.wheel_radius_m
        inv_s0 = 1.0 / p.slip_velocity_m_s
        inv_w0 = 1.0 / p.rolling_speed_scale_rad_s
        inv_m, inv_iz = 1.0 / p.mass_kg, 1.0 / p.yaw_inertia_kg_m2
        mu_n = p.friction_coefficient * self._normal
        xw, yw = self._wheel_x, self._wheel_y
        # Column vectors: the sums over wheels as matrix products (much faster than .sum).
        ones_col, xw_col, yw_col = np.ones((4, 1)), xw[:, None], yw[:, None]
        a00, a01, a10, a11, g00, g01, g10, g11 = self._coef
        drive_i, drive_w = g00 * self._voltage, g10 * self._voltage
        resist, const = self._resist, self._sched_const
        gx, gy = self._grav_x, self._grav_y
        du, dv, dr = p.surge_damping_n_s_m, p.sway_damping_n_s_m, p.yaw_damping_n_m_s
        x, y, psi, u, v, r = self._x, self._y, self._psi, self._u, self._v, self._r
        cur, spd, heat = self._current, self._speed, self._heat_acc
        tau = self._load_torque
        for _ in range(n_steps):
            # Contact forces (rover.contact_forces_n) and load torques (wheel_load_torque_nm).
            slip_x = spd * rw - (u - r * yw)
            slip_y = v + r * xw
            slip = np.sqrt(slip_x * slip_x + slip_y * slip_y + SLIP_EPS2_M2_S2)
            gain = mu_n * np.tanh(slip * inv_s0) / slip
            fx = gain * slip_x
            fy = -gain * slip_y
            tau = rw * fx + resist * np.tanh(spd * inv_w0) + const
            # Motors: exact ZOH with voltage and load torque held over the step.
            new_cur = a00 * cur + a01 * spd + drive_i + g01 * tau
            spd = a10 * cur + a11 * spd + drive_w + g11 * tau
            cur = new_cur
            heat = heat + cur * cur
            # Body, eq. 1 (rover.body_accelerations), then the pose with the new velocity.
            force_x = fx @ ones_col
            force_y = fy @ ones_col
            moment = fy @ xw_col - fx @ yw_col
            u_dot = (force_x - du * u - gx) * inv_m + v * r
            v_dot = (force_y - dv * v - gy) * inv_m - u * r
            r_dot = (moment - dr * r) * inv_iz
            u = u + dt * u_dot
            v = v + dt * v_dot
            r = r + dt * r_dot
            c, s = np.cos(psi), np.sin(psi)
            x = x + dt * (u * c - v * s)
            y = y + dt * (u * s + v * c)
            psi = psi + dt * r
        self._x, self._y, self._psi, self._u, self._v, self._r = x, y, psi, u, v, r
        self._current, self._speed, self._heat_acc = cur, spd, heat
        self._load_torque = tau

    def _kernel_scalar(self, n_steps: int) -> None:
        """The same physics as :meth:`_kernel_numpy` for one rover in plain floats."""
        p = self.params
        dt = self.dt_s
        rw = p.wheel_radius_m
        inv_s0 = 1.0 / p.slip_velocity_m_s
        inv_w0 = 1.0 / p.rolling_speed_scale_rad_s
        inv_m, inv_iz = 1.0 / p.mass_kg, 1.0 / p.yaw_inertia_kg_m2
        normal = float(self._normal[0, 0])
        mu_n = p.friction_coefficient * normal
        xa = float(self._wheel_x[0])  # front wheels at +xa, rear at -xa
        yc = float(self._wheel_y[0])  # left wheels at +yc, right at -yc
        gx, gy = float(self._grav_x[0, 0]), float(self._grav_y[0, 0])
        du, dv, dr = p.surge_damping_n_s_m, p.sway_damping_n_s_m, p.yaw_damping_n_m_s
        c = self._coef[:, 0, :].tolist()
        a00_1, a00_2, a00_3, a00_4 = c[0]
        a01_1, a01_2, a01_3, a01_4 = c[1]
        a10_1, a10_2, a10_3, a10_4 = c[2]
        a11_1, a11_2, a11_3, a11_4 = c[3]
        g01_1, g01_2, g01_3, g01_4 = c[5]
        g11_1, g11_2, g11_3, g11_4 = c[7]
        v_1, v_2, v_3, v_4 = self._voltage[0].tolist()
        g00_1, g00_2, g00_3, g00_4 = c[4]
        g10_1, g10_2, g10_3, g10_4 = c[6]
        di_1, di_2, di_3, di_4 = g00_1 * v_1, g00_2 * v_2, g00_3 * v_3, g00_4 * v_4
        dw_1, dw_2, dw_3, dw_4 = g10_1 * v_1, g10_2 * v_2, g10_3 * v_3, g10_4 * v_4
        rr_1, rr_2, rr_3, rr_4 = self._resist[0].tolist()
        e_1, e_2, e_3, e_4 = self._sched_const[0].tolist()
        i_1, i_2, i_3, i_4 = self._current[0].tolist()
        w_1, w_2, w_3, w_4 = self._speed[0].tolist()
        h_1, h_2, h_3, h_4 = self._heat_acc[0].tolist()
        x, y, psi = float(self._x[0, 0]), float(self._y[0, 0]), float(self._psi[0, 0])
        u, v, r = float(self._u[0, 0]), float(self._v[0, 0]), float(self._r[0, 0])
        sqrt, tanh, cos, sin = math.sqrt, math.tanh, math.cos, math.sin
        eps2 = SLIP_EPS2_M2_S2
        t_1 = t_2 = t_3 = t_4 = 0.0
        for _ in range(n_steps):
            ry = r * yc
            rx = r * xa
            vx_left = u - ry
            vx_right = u + ry
            vy_front = v + rx
            vy_rear = v - rx
            # Wheel 1, front-left.
            sx = w_1 * rw - vx_left
            s = sqrt(sx * sx + vy_front * vy_front + eps2)
            g = mu_n * tanh(s * inv_s0) / s
            fx_1 = g * sx
            fy_1 = -g * vy_front
            t_1 = rw * fx_1 + rr_1 * tanh(w_1 * inv_w0) + e_1
            i_new = a00_1 * i_1 + a01_1 * w_1 + di_1 + g01_1 * t_1
            w_1 = a10_1 * i_1 + a11_1 * w_1 + dw_1 + g11_1 * t_1
            i_1 = i_new
            h_1 += i_1 * i_1
            # Wheel 2, front-right.
            sx = w_2 * rw - vx_right
            s = sqrt(sx * sx + vy_front * vy_front + eps2)
            g = mu_n * tanh(s * inv_s0) / s
            fx_2 = g * sx
            fy_2 = -g * vy_front
            t_2 = rw * fx_2 + rr_2 * tanh(w_2 * inv_w0) + e_2
            i_new = a00_2 * i_2 + a01_2 * w_2 + di_2 + g01_2 * t_2
            w_2 = a10_2 * i_2 + a11_2 * w_2 + dw_2 + g11_2 * t_2
            i_2 = i_new
            h_2 += i_2 * i_2
            # Wheel 3, rear-left.
            sx = w_3 * rw - vx_left
            s = sqrt(sx * sx + vy_rear * vy_rear + eps2)
            g = mu_n * tanh(s * inv_s0) / s
            fx_3 = g * sx
            fy_3 = -g * vy_rear
            t_3 = rw * fx_3 + rr_3 * tanh(w_3 * inv_w0) + e_3
            i_new = a00_3 * i_3 + a01_3 * w_3 + di_3 + g01_3 * t_3
            w_3 = a10_3 * i_3 + a11_3 * w_3 + dw_3 + g11_3 * t_3
            i_3 = i_new
            h_3 += i_3 * i_3
            # Wheel 4, rear-right.
            sx = w_4 * rw - vx_right
            s = sqrt(sx * sx + vy_rear * vy_rear + eps2)
            g = mu_n * tanh(s * inv_s0) / s
            fx_4 = g * sx
            fy_4 = -g * vy_rear
            t_4 = rw * fx_4 + rr_4 * tanh(w_4 * inv_w0) + e_4
            i_new = a00_4 * i_4 + a01_4 * w_4 + di_4 + g01_4 * t_4
            w_4 = a10_4 * i_4 + a11_4 * w_4 + dw_4 + g11_4 * t_4
            i_4 = i_new
            h_4 += i_4 * i_4
            # Body, eq. 1.
            force_x = fx_1 + fx_2 + fx_3 + fx_4
            force_y = fy_1 + fy_2 + fy_3 + fy_4
            moment = (xa * fy_1 - yc * fx_1) + (xa * fy_2 + yc * fx_2) \
                + (-xa * fy_3 - yc * fx_3) + (-xa * fy_4 + yc * fx_4)
            u_dot = (force_x - du * u - gx) * inv_m + v * r
            v_dot = (force_y - dv * v - gy) * inv_m - u * r
            r_dot = (moment - dr * r) * inv_iz
            u += dt * u_dot
            v += dt * v_dot
            r += dt * r_dot
            cp, sp = cos(psi), sin(psi)
            x += dt * (u * cp - v * sp)
            y += dt * (u * sp + v * cp)
            psi += dt * r
        self._current[0] = (i_1, i_2, i_3, i_4)
        self._speed[0] = (w_1, w_2, w_3, w_4)
        self._heat_acc[0] = (h_1, h_2, h_3, h_4)
        self._load_torque[0] = (t_1, t_2, t_3, t_4)
        self._x[0, 0], self._y[0, 0], self._psi[0, 0] = x, y, psi
        self._u[0, 0], self._v[0, 0], self._r[0, 0] = u, v, r

    # ------------------------------------------------------------------------------ runs
    def _sample(self) -> tuple[npt.NDArray[np.generic], ...]:
        return (self._x[:, 0].copy(), self._y[:, 0].copy(), self._psi[:, 0].copy(),
                self._u[:, 0].copy(), self._r[:, 0].copy(), self._current.copy(),
                self._speed.copy(), self._voltage.copy(), self._temp.copy(),
                self._load_torque.copy(), self._wp_index.copy())

    def run(self, duration_s: float, record_every: int = 10,
            stop_after_complete_s: float | None = None) -> Trace:
        """Advance ``duration_s`` seconds, sampling every ``record_every`` steps.

        The first sample is the state before the first step. With ``stop_after_complete_s``
        the run ends early that long after every rover has completed its mission.
        """
        if not math.isfinite(duration_s) or duration_s < 0:
            raise ParameterError("duration_s must be a finite number >= 0")
        if record_every < 1:
            raise ParameterError("record_every must be >= 1")
        n_steps = int(round(duration_s / self.dt_s))
        n_rec = n_steps // record_every + 1
        samples = [self._sample()]
        times = [self.t_s]
        done_at: float | None = None
        for _ in range(n_rec - 1):
            self._advance(record_every)
            samples.append(self._sample())
            times.append(self.t_s)
            if stop_after_complete_s is not None:
                if done_at is None and bool(self._complete.all()):
                    done_at = self.t_s
                if done_at is not None and self.t_s >= done_at + stop_after_complete_s - 1e-9:
                    break
        cols = list(zip(*samples))
        return Trace(np.array(times), *(np.stack(c) for c in cols))  # type: ignore[arg-type]


class RoverSim:
    """One rover: :class:`BatchRoverSim` with N = 1, returning (4,) arrays and floats.

    ``faults`` is one iterable of faults; ``rng`` one generator (used directly, so this rover
    matches rover k of a batch that was given the same generator as its k-th).
    """

    def __init__(
        self,
        params: RoverParams | None = None,
        mission: Mission | None = None,
        faults: Iterable[Fault] = (),
        environment: Environment | None = None,
        controller: ControllerParams | None = None,
        rng: np.random.Generator | None = None,
        dt_s: float = 1e-3,
        kernel: Kernel = Kernel.AUTO,
    ) -> None:
        self.batch = BatchRoverSim(
            params=params, missions=mission, faults=[list(faults)], environment=environment,
            controller=controller, rng=None if rng is None else [rng], dt_s=dt_s, kernel=kernel)
        self.params = self.batch.params
        self.controller = self.batch.controller
        self.dt_s = self.batch.dt_s

    @property
    def t_s(self) -> float:
        return self.batch.t_s

    @property
    def step_index(self) -> int:
        return self.batch.step_index

    @property
    def mission(self) -> Mission:
        return self.batch.missions[0]

    @property
    def current_a(self) -> FloatArray:
        return self.batch._current[0].copy()

    @property
    def speed_rad_s(self) -> FloatArray:
        return self.batch._speed[0].copy()

    @property
    def voltage_v(self) -> FloatArray:
        return self.batch._voltage[0].copy()

    @property
    def load_torque_nm(self) -> FloatArray:
        return self.batch._load_torque[0].copy()

    @property
    def temperature_c(self) -> FloatArray:
        return self.batch._temp[0].copy()

    @property
    def x_m(self) -> float:
        return float(self.batch._x[0, 0])

    @property
    def y_m(self) -> float:
        return float(self.batch._y[0, 0])

    @property
    def heading_rad(self) -> float:
        return float(self.batch._psi[0, 0])

    @property
    def surge_m_s(self) -> float:
        return float(self.batch._u[0, 0])

    @property
    def sway_m_s(self) -> float:
        return float(self.batch._v[0, 0])

    @property
    def yaw_rate_rad_s(self) -> float:
        return float(self.batch._r[0, 0])

    @property
    def waypoint_index(self) -> int:
        return int(self.batch._wp_index[0])

    @property
    def mission_complete(self) -> bool:
        return bool(self.batch._complete[0])

    @property
    def faults(self) -> tuple[Fault, ...]:
        """Every fault attached to the rover (motor and sensor)."""
        return self.batch.faults(0)

    @property
    def sensor_faults(self) -> tuple[SensorFault, ...]:
        """The rover's sensor faults, for ``sensors.measure``."""
        return self.batch.sensor_faults(0)

    def step(self) -> None:
        """Advance one physics step ``dt_s``."""
        self.batch.step()

    def run(self, duration_s: float, record_every: int = 10,
            stop_after_complete_s: float | None = None) -> Trace:
        """As :meth:`BatchRoverSim.run`, with the rover axis dropped from the trace."""
        return self.batch.run(duration_s, record_every, stop_after_complete_s).select(0)

    def add_fault(self, fault: Fault) -> None:
        self.batch.add_fault(0, fault)

    def arm_fault(self, fault: Fault, at_waypoint: int = 1) -> None:
        self.batch.arm_fault(0, fault, at_waypoint)

    def clear_faults(self, wheel: int | None = None) -> None:
        self.batch.clear_faults(0, wheel)

    def remove_shorts(self, wheel: int) -> int:
        return self.batch.remove_shorts(0, wheel)

    def add_load(self, load: LoadDisturbance) -> None:
        self.batch.add_load(0, load)

    def clear_loads(self) -> None:
        self.batch.clear_loads(0)

    def set_manual_voltage(self, voltage_v: npt.ArrayLike | None) -> None:
        self.batch.set_manual_voltage(0, voltage_v)
