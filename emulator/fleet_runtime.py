"""N rovers in one process on the batch simulator (sans-I/O), for ``emulate --rovers N``.

:class:`FleetEmulatorCore` steps one :class:`~emulator.sim.BatchRoverSim` of N rovers (the
vectorised kernel) and, at every telemetry instant, turns each rover's state into exactly
the frames a single-rover :class:`~emulator.runtime.EmulatorCore` would send, through one
such core per rover built on a :class:`RoverView` of the batch. The per-rover cores also
answer that rover's control requests, so ``inject --rover ID`` takes the same path as with
one rover.

Rover k (0-based) is called ``<prefix><k+1>`` (``rover1`` ... ``roverN``), drives the mission
shifted sideways by ``k × offset_m`` (so the rovers do not drive on top of each other) and
has its own generators, spawned from ``seed``: terrain for the simulator, sensor noise for
its core. Pure: time comes in through :meth:`advance_to`.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from emulator.errors import ParameterError
from emulator.faults import Fault, SensorFault
from emulator.mission import Mission
from emulator.runtime import STATUS_PERIOD_S, EmulatorCore, OutFrame
from emulator.sensors import SensorNoise
from emulator.sim import BatchRoverSim, FloatArray, RoverSim
from protocols.keys import check_rover_id

#: largest fleet one process simulates
MAX_ROVERS = 1024
#: sideways distance between the missions of two neighbouring rovers (m)
DEFAULT_OFFSET_M = 5.0


class RoverView(RoverSim):
    """Rover ``index`` of a :class:`BatchRoverSim`, seen through the :class:`RoverSim` API.

    Reading the state and adding or clearing faults act on that rover only; stepping is the
    batch's business (:meth:`step` refuses).
    """

    def __init__(self, batch: BatchRoverSim, index: int) -> None:  # no RoverSim.__init__
        self.batch = batch
        self.params = batch.params
        self.controller = batch.controller
        self.dt_s = batch.dt_s
        self.index = index

    @property
    def mission(self) -> Mission:
        return self.batch.missions[self.index]

    @property
    def current_a(self) -> FloatArray:
        return self.batch._current[self.index].copy()

    @property
    def speed_rad_s(self) -> FloatArray:
        return self.batch._speed[self.index].copy()

    @property
    def voltage_v(self) -> FloatArray:
        return self.batch._voltage[self.index].copy()

    @property
    def x_m(self) -> float:
        return float(self.batch._x[self.index, 0])

    @property
    def y_m(self) -> float:
        return float(self.batch._y[self.index, 0])

    @property
    def heading_rad(self) -> float:
        return float(self.batch._psi[self.index, 0])

    @property
    def faults(self) -> tuple[Fault, ...]:
        return self.batch.faults(self.index)

    @property
    def sensor_faults(self) -> tuple[SensorFault, ...]:
        return self.batch.sensor_faults(self.index)

    def step(self) -> None:
        raise ParameterError("a rover of a batch is stepped by its batch")

    def add_fault(self, fault: Fault) -> None:
        self.batch.add_fault(self.index, fault)

    def clear_faults(self, wheel: int | None = None) -> None:
        self.batch.clear_faults(self.index, wheel)


def shifted_mission(mission: Mission, dy_m: float) -> Mission:
    """``mission`` moved sideways (world y) by ``dy_m``."""
    return replace(mission, start_y_m=mission.start_y_m + dy_m,
                   waypoints=tuple((x, y + dy_m) for x, y in mission.waypoints))


def rover_ids(n: int, prefix: str = "rover") -> list[str]:
    """``prefix1`` ... ``prefixN`` (checked as key chunks)."""
    if not 1 <= n <= MAX_ROVERS:
        raise ParameterError(f"--rovers must be 1-{MAX_ROVERS}, got {n}")
    return [check_rover_id(f"{prefix}{k + 1}") for k in range(n)]


class FleetEmulatorCore:
    """N rovers stepped together; :meth:`advance_to` returns ``(rover index, frame)`` pairs.

    ``faults``: one list of faults per rover (default none). ``rate_hz``: MotorTelemetry per
    wheel per second, as for one rover.
    """

    def __init__(self, ids: list[str], mission: Mission, *, seed: int = 0,
                 rate_hz: float = 100.0, noise: SensorNoise | None = None,
                 offset_m: float = DEFAULT_OFFSET_M, faults: list[list[Fault]] | None = None,
                 realtime: bool = True) -> None:
        n = len(ids)
        seeds = np.random.SeedSequence(seed).spawn(2 * n)
        self.ids = ids
        self.sim = BatchRoverSim(
            missions=[shifted_mission(mission, k * offset_m) for k in range(n)],
            faults=faults if faults is not None else [[] for _ in range(n)],
            rng=[np.random.default_rng(seeds[2 * k]) for k in range(n)])
        self.cores = [EmulatorCore(RoverView(self.sim, k), ids[k], rate_hz=rate_hz, noise=noise,
                                   rng=np.random.default_rng(seeds[2 * k + 1]),
                                   realtime=realtime)
                      for k in range(n)]
        self.period_s = self.cores[0].period_s
        self._k_motor = 1
        self._k_status = 1

    @property
    def t_s(self) -> float:
        return self.sim.t_s

    def core(self, rover_id: str) -> EmulatorCore:
        """The per-rover core of ``rover_id`` (its control handler)."""
        return self.cores[self.ids.index(rover_id)]

    def next_due_s(self) -> float:
        return min(self._k_motor * self.period_s, self._k_status * STATUS_PERIOD_S)

    def set_stopping(self, stopping: bool) -> None:
        for core in self.cores:
            core.stopping = stopping

    def advance_to(self, t_target_s: float) -> list[tuple[int, OutFrame]]:
        """Step every rover to ``t_target_s``; the frames due on the way, rover by rover."""
        out: list[tuple[int, OutFrame]] = []
        half = 0.5 * self.sim.dt_s
        while self.sim.t_s + half < t_target_s:
            self.sim.step()
            t = self.sim.t_s
            if t + half >= self._k_motor * self.period_s:
                for k, core in enumerate(self.cores):
                    out.extend((k, f) for f in core._motor_frames(t))
                while self._k_motor * self.period_s <= t + half:
                    self._k_motor += 1
            if t + half >= self._k_status * STATUS_PERIOD_S:
                for k, core in enumerate(self.cores):
                    out.extend((k, f) for f in core._status_frames(t))
                while self._k_status * STATUS_PERIOD_S <= t + half:
                    self._k_status += 1
        return out
