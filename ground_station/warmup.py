"""Loading the batch path's compiled kernels before live telemetry arrives.

numba loads a kernel from its disk cache the first time it is called, about a second for all
of them. A live monitor that does that on its first batch falls behind by a second of
telemetry at once (a fleet's: tens of thousands of frames, more than its receive ring holds).
:func:`warm_up` calls them first, on a short synthetic drive of the configured motor that
reaches each kernel (steady frames, released samples, estimator blocks, a tick), through a
throwaway :class:`~ground_station.pipeline.MonitorPipeline`. Nothing of it is kept.
"""

from __future__ import annotations

import math

import numpy as np

from ground_station.fastlog import FrameBatch
from ground_station.fdi import FdiConfig
from ground_station.pipeline import MonitorPipeline
from protocols.telemetry import (
    encode_motor_telemetry,
    encode_motor_thermal,
    motor_telemetry_id,
    motor_thermal_id,
)

#: seconds of synthetic telemetry (past the detector's learning, so its test runs too)
WARM_UP_S = 3.0
_RATE_HZ = 100.0


def synthetic_drive(config: FdiConfig | None = None, seconds: float = WARM_UP_S,
                    t0_s: float = 1000.0) -> FrameBatch:
    """A healthy four-wheel drive of the configured motor: MotorTelemetry at 100 Hz and
    MotorThermal at 10 Hz, speed and current varying smoothly."""
    motor = (config or FdiConfig()).detector.motor
    t_s: list[float] = []
    ids: list[int] = []
    payloads: list[bytes] = []
    n = int(seconds * _RATE_HZ)
    for k in range(n):
        t = t0_s + k / _RATE_HZ
        for wheel in (1, 2, 3, 4):
            speed = 5.0 + 2.0 * math.sin(0.7 * t + wheel)
            current = 0.3 + 0.2 * math.sin(1.3 * t + 2 * wheel)
            voltage = motor.resistance_ohm * current + motor.emf_constant_v_s_rad * speed
            t_s.append(t)
            ids.append(motor_telemetry_id(wheel))
            payloads.append(encode_motor_telemetry(wheel, current, speed, voltage, k % 16))
            if k % 10 == 0:
                t_s.append(t)
                ids.append(motor_thermal_id(wheel))
                payloads.append(encode_motor_thermal(wheel, 25.0, (k // 10) % 16))
    return FrameBatch.from_frames(t_s, ids, payloads)


def warm_up(config: FdiConfig | None = None) -> int:
    """Run the batch path once on :func:`synthetic_drive`; return the frames it took."""
    batch = synthetic_drive(config)
    pipeline = MonitorPipeline("warm-up", config)
    half = len(batch) // 2
    pipeline.on_batch(batch.rows(0, half))
    pipeline.on_batch(batch.rows(half, len(batch)))
    pipeline.fdi.snapshot()
    return int(np.int64(pipeline.counts.frames))
