"""The emulator's sans-I/O core: simulated rover in, timestamped CAN frames out.

:class:`EmulatorCore` owns one :class:`~emulator.sim.RoverSim`, its sensors and the alive
counters. ``advance_to(t_s)`` steps the physics (1 kHz) up to simulated time ``t_s`` and
returns every frame that falls due on the way: the four ``MotorTelemetry`` frames at the
telemetry rate, ``EmulatorStatus``, ``RoverPose`` and the four ``MotorThermal`` frames (winding
temperatures of the thermal model) every 100 ms. ``handle(request)`` answers
the control channel's inject / clear / status requests. No bus, no clock, no threads: the
process shell (:mod:`emulator.cli_emulate`) paces it against the wall clock and sends the
frames; tests drive it directly and count.

The ground truth of injected faults never reaches a frame: only measured current, speed and
voltage (with sensor noise) and the pose go out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from emulator.errors import ParameterError
from emulator.faults import (
    Fault,
    FaultModel,
    Schedule,
    ShortCircuitFault,
    fault_to_mapping,
)
from emulator.sensors import SensorNoise, SensorSuite
from emulator.sim import RoverSim
from protocols.control import (
    ClearRequest,
    ControlReply,
    ControlRequest,
    FaultSummary,
    InjectRequest,
    StatusReport,
    StatusRequest,
)
from protocols.telemetry import (
    EMULATOR_STATUS_ID,
    ROVER_POSE_ID,
    AliveCounters,
    encode_emulator_status,
    encode_motor_telemetry,
    encode_motor_thermal,
    encode_rover_pose,
    motor_telemetry_id,
    motor_thermal_id,
)

#: telemetry rates the contract allows, per wheel
MIN_RATE_HZ = 10.0
MAX_RATE_HZ = 1000.0
#: EmulatorStatus and RoverPose period
STATUS_PERIOD_S = 0.1


@dataclass(frozen=True)
class OutFrame:
    """One CAN frame the emulator sends: simulated time (s), 11-bit ID, 8 data bytes."""

    t_s: float
    arbitration_id: int
    data: bytes


@dataclass
class Counters:
    """Frames produced so far, per wheel (1-4), and of the other frames."""

    motor: dict[int, int] = field(default_factory=lambda: {w: 0 for w in (1, 2, 3, 4)})
    suppressed: dict[int, int] = field(default_factory=lambda: {w: 0 for w in (1, 2, 3, 4)})
    status: int = 0
    pose: int = 0


def check_rate(rate_hz: float) -> float:
    """Return ``rate_hz`` if the contract allows it (10-1000 Hz), else raise."""
    if not (isinstance(rate_hz, (int, float)) and math.isfinite(rate_hz)
            and MIN_RATE_HZ <= rate_hz <= MAX_RATE_HZ):
        raise ParameterError(f"rate must be {MIN_RATE_HZ:g}-{MAX_RATE_HZ:g} Hz, got {rate_hz!r}")
    return float(rate_hz)


class EmulatorCore:
    """Steps a rover and turns its state into telemetry frames; answers control requests.

    ``rate_hz``: MotorTelemetry frames per wheel per second (10-1000). ``noise``: sensor
    noise standard deviations. ``rng``: the generator for sensor noise (the simulator has its
    own for terrain). ``realtime`` is only reported in the status frame.
    """

    def __init__(self, sim: RoverSim, rover_id: str, rate_hz: float = 100.0,
                 noise: SensorNoise | None = None, rng: np.random.Generator | None = None,
                 realtime: bool = True) -> None:
        self.sim = sim
        self.rover_id = rover_id
        self.rate_hz = check_rate(rate_hz)
        self.period_s = 1.0 / self.rate_hz
        self.sensors = SensorSuite(noise or SensorNoise(), rng or np.random.default_rng(0))
        self.realtime = realtime
        self.counters = Counters()
        self._alive = AliveCounters()
        self._k_motor = 1  # next telemetry instant is k * period_s
        self._k_status = 1
        self.stopping = False
        self.overrun = False

    # -- frames --------------------------------------------------------------------------

    @property
    def t_s(self) -> float:
        return self.sim.t_s

    def next_due_s(self) -> float:
        """Simulated time of the next frame due."""
        return min(self._k_motor * self.period_s, self._k_status * STATUS_PERIOD_S)

    def advance_to(self, t_target_s: float) -> list[OutFrame]:
        """Step the physics until simulated ``t_target_s``; return the frames due on the way."""
        out: list[OutFrame] = []
        dt = self.sim.dt_s
        half = 0.5 * dt
        while self.sim.t_s + half < t_target_s:
            self.sim.step()
            t = self.sim.t_s
            if t + half >= self._k_motor * self.period_s:
                out.extend(self._motor_frames(t))
                while self._k_motor * self.period_s <= t + half:
                    self._k_motor += 1
            if t + half >= self._k_status * STATUS_PERIOD_S:
                out.extend(self._status_frames(t))
                while self._k_status * STATUS_PERIOD_S <= t + half:
                    self._k_status += 1
        return out

    def _motor_frames(self, t: float) -> list[OutFrame]:
        sim = self.sim
        m = self.sensors.measure(sim.current_a, sim.speed_rad_s, sim.voltage_v,
                                 sim.sensor_faults, t)
        frames = []
        for k in range(4):
            wheel = k + 1
            if not bool(m.send[k]):
                self.counters.suppressed[wheel] += 1
                continue
            ident = motor_telemetry_id(wheel)
            data = encode_motor_telemetry(wheel, float(m.current_a[k]), float(m.speed_rad_s[k]),
                                          float(m.voltage_v[k]), self._alive.take(ident))
            frames.append(OutFrame(t, ident, data))
            self.counters.motor[wheel] += 1
        return frames

    def _status_frames(self, t: float) -> list[OutFrame]:
        status = encode_emulator_status(
            int(round(t * 1000.0)) % (1 << 32), running=not self.stopping,
            realtime=self.realtime, overrun=self.overrun, stopping=self.stopping,
            motor_rate_hz=int(round(self.rate_hz)), counter=self._alive.take(EMULATOR_STATUS_ID))
        pose = encode_rover_pose(self.sim.x_m, self.sim.y_m, self.sim.heading_rad,
                                 self._alive.take(ROVER_POSE_ID))
        self.counters.status += 1
        self.counters.pose += 1
        return [OutFrame(t, EMULATOR_STATUS_ID, status), OutFrame(t, ROVER_POSE_ID, pose),
                *self._thermal_frames(t)]

    def _thermal_frames(self, t: float) -> list[OutFrame]:
        temps = self.sim.temperature_c
        frames = []
        for k, temp_c in enumerate(temps.reshape(-1)[:4]):
            ident = motor_thermal_id(k + 1)
            frames.append(OutFrame(t, ident, encode_motor_thermal(
                k + 1, float(temp_c), self._alive.take(ident))))
        return frames

    # -- control -------------------------------------------------------------------------

    def add_fault(self, fault: Fault) -> None:
        """Add a fault now (its schedule counts in simulated time)."""
        self.sim.add_fault(fault)

    def inject(self, wheel: int, model: str, ratio: float, ramp_s: float = 0.0, *,
               add: bool = False, period_s: float = 0.0, duty: float = 1.0) -> Fault:
        """Start a short on ``wheel`` at the current simulated time.

        It replaces the wheel's shorts (other fault kinds stay) unless ``add``; ``period_s``
        > 0 makes it intermittent (on for ``duty`` of each period).
        """
        fault = ShortCircuitFault(wheel, FaultModel(model), ratio,
                                  Schedule(onset_s=self.sim.t_s, ramp_s=ramp_s,
                                           period_s=period_s, duty=duty))
        if not add:
            self.sim.remove_shorts(wheel)
        self.sim.add_fault(fault)
        return fault

    def status(self) -> StatusReport:
        t = self.sim.t_s
        summaries = []
        for fault in self.sim.faults:
            spec = fault_to_mapping(fault)
            summaries.append(FaultSummary.from_spec(spec, fault.schedule.severity(t)))
        return StatusReport(rover=self.rover_id, t_s=t, frames_sent=dict(self.counters.motor),
                            faults=tuple(summaries))

    def handle(self, request: ControlRequest) -> ControlReply:
        """Answer one control request (called from the process loop, never concurrently)."""
        try:
            if isinstance(request, InjectRequest):
                before = sum(isinstance(f, ShortCircuitFault) and f.wheel == request.wheel
                             for f in self.sim.faults)
                fault = self.inject(request.wheel, request.model.value, request.ratio,
                                    request.ramp_s, add=request.add,
                                    period_s=request.period_s, duty=request.duty)
                how = ("added to the present short(s)" if request.add and before
                       else "replacing the present short" if before else "")
                return ControlReply.success(
                    f"injected wheel {fault.wheel} model {request.model.value} ratio "
                    f"{request.ratio:.3f} at t={self.sim.t_s:.3f} s"
                    + (f", {how}" if how else ""), self.status())
            if isinstance(request, ClearRequest):
                before = len(self.sim.faults)
                self.sim.clear_faults(request.wheel)
                n = before - len(self.sim.faults)
                where = "all wheels" if request.wheel is None else f"wheel {request.wheel}"
                return ControlReply.success(f"cleared {n} fault(s) on {where}", self.status())
            if isinstance(request, StatusRequest):
                return ControlReply.success("", self.status())
        except ParameterError as exc:
            return ControlReply.failure(str(exc))
        return ControlReply.failure(f"unsupported request {request!r}")
