"""What the link does to a run's telemetry, and the CAN frames the monitor receives.

:func:`link_frames` applies a run's :class:`LinkNuisance` (lost, duplicated, late, stale
frames, timestamp jitter, silent wheels) to telemetry sampled on a regular grid and returns the
frames in arrival order. :func:`encode_frames` turns them into MotorTelemetry frames with the
contract's codec (:func:`protocols.telemetry.encode_motor_telemetry`: scaling, saturation, the
per-identifier alive counter of the *sender*, which advances for every sample whether or not
the link delivers it, and the CRC), plus the 10 Hz EmulatorStatus and RoverPose frames.
:func:`feed_pipeline` hands them to :class:`~ground_station.pipeline.MonitorPipeline`, the
same object ``monitor`` and ``replay`` use, with the arrival time as the frame timestamp (what
python-can gives the live monitor). A duplicated frame then repeats its counter (REPEATED), a
late one arrives behind newer ones (WRONG_SEQUENCE), a stale one lands on whatever the 4-bit
counter makes of it: frame-level effects, judged by the checker and the detector as they are.

Pure: no I/O.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from ground_station.fastlog import FrameBatch
from ground_station.pipeline import MonitorPipeline
from protocols.alerts import AlertRecord
from protocols.telemetry import (
    COUNTER_MODULUS,
    CURRENT_A_PER_BIT,
    EMULATOR_STATUS_ID,
    ROVER_POSE_ID,
    SPEED_RAD_S_PER_BIT,
    VOLTAGE_V_PER_BIT,
    encode_emulator_status,
    encode_motor_telemetry,
    encode_rover_pose,
    motor_telemetry_id,
)
from rover_hil.results import Silence

#: frames per MonitorPipeline.on_batch call of feed_pipeline
_BATCH_FRAMES = 8192

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

#: A frame delayed this long arrives behind the FDI's ``max_late_s``.
STALE_DELAY_S = 0.25
#: EmulatorStatus and RoverPose are sent every this many seconds (their DBC cycle time).
STATUS_PERIOD_S = 0.1
#: The int16 range of the MotorTelemetry signals.
_RAW_MIN, _RAW_MAX = -32768, 32767


@dataclass(frozen=True)
class LinkNuisance:
    """What the link does to the frames of one run (fractions per frame, seconds).

    ``drop_fraction``: frames lost at random; ``duplicate_fraction``: frames delivered twice
    (half of them as an exact copy, half re-sent 1-5 ms later); ``jitter_s``: arrival late by a
    uniform 0..jitter_s; ``late_fraction``: frames that arrive 1-3 periods after later frames
    (out of order); ``stale_fraction``: frames that arrive ``STALE_DELAY_S`` late;
    ``silences``: a wheel whose frames are all lost for a while.
    """

    drop_fraction: float = 0.0
    duplicate_fraction: float = 0.0
    jitter_s: float = 0.0
    late_fraction: float = 0.0
    stale_fraction: float = 0.0
    silences: tuple[Silence, ...] = ()


def quantise(values: npt.ArrayLike, step: float) -> FloatArray:
    """What the CAN frame carries: the nearest multiple of ``step`` in the int16 range."""
    raw = np.clip(np.round(np.asarray(values, dtype=np.float64) / step), _RAW_MIN, _RAW_MAX)
    return raw * step


def quantise_telemetry(current_a: npt.ArrayLike, speed_rad_s: npt.ArrayLike,
                       voltage_v: npt.ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Current, speed, voltage rounded to 0.001 A, 0.01 rad/s, 0.001 V per bit."""
    return (quantise(current_a, CURRENT_A_PER_BIT), quantise(speed_rad_s, SPEED_RAD_S_PER_BIT),
            quantise(voltage_v, VOLTAGE_V_PER_BIT))


@dataclass(frozen=True)
class FrameStream:
    """One rover's wheel frames in arrival order, and which grid samples arrived at all.

    Frame arrays have shape ``(F,)``: ``arrival_s`` (the receive timestamp), ``index`` (the
    sample's grid index, so the sender's alive counter is ``index mod 16``), ``wheel`` and the
    values; ``sent`` has shape ``(n, 4)`` (sample k of wheel j + 1 arrived at least once).
    """

    arrival_s: FloatArray
    index: IntArray
    wheel: IntArray
    current_a: FloatArray
    speed_rad_s: FloatArray
    voltage_v: FloatArray
    sent: BoolArray
    lost: int
    duplicated: int
    late: int
    stale: int


def link_frames(t_s: npt.ArrayLike, current_a: npt.ArrayLike, speed_rad_s: npt.ArrayLike,
                voltage_v: npt.ArrayLike, link: LinkNuisance, rng: np.random.Generator,
                period_s: float) -> FrameStream:
    """Apply ``link`` to telemetry sampled every ``period_s`` at ``t_s`` (n,), values (n, 4).

    The generator is asked for the same draws whatever the nuisance sizes.
    """
    t = np.asarray(t_s, dtype=np.float64)
    cur = np.asarray(current_a, dtype=np.float64)
    spd = np.asarray(speed_rad_s, dtype=np.float64)
    vol = np.asarray(voltage_v, dtype=np.float64)
    n = t.shape[0]
    shape = (n, 4)
    u = rng.random((5,) + shape)
    jitter = rng.random(shape) * link.jitter_s
    late_steps = rng.integers(1, 4, shape)
    resend_s = rng.uniform(0.001, 0.005, shape)
    sent = u[0] >= link.drop_fraction
    for s in link.silences:
        sent[(t >= s.start_s) & (t < s.end_s), s.wheel - 1] = False
    arrival = t[:, None] + jitter
    late = sent & (u[2] < link.late_fraction)
    arrival = np.where(late, arrival + late_steps * period_s, arrival)
    stale = sent & (u[3] < link.stale_fraction)
    arrival = np.where(stale, arrival + STALE_DELAY_S, arrival)
    dup = sent & (u[1] < link.duplicate_fraction)
    exact = dup & (u[4] < 0.5)
    resent = dup & ~exact
    wheels = np.broadcast_to(np.arange(1, 5), shape)
    index = np.broadcast_to(np.arange(n)[:, None], shape)
    parts = [(sent, arrival), (exact, arrival + 1e-6), (resent, arrival + resend_s)]
    arr = np.concatenate([a[m] for m, a in parts])
    wh = np.concatenate([wheels[m] for m, _ in parts])
    order = np.lexsort((wh, arr))

    def pick(values: npt.NDArray[np.generic]) -> npt.NDArray[np.generic]:
        return np.concatenate([values[m] for m, _ in parts])[order]

    return FrameStream(arr[order], pick(index).astype(np.int64), wh[order].astype(np.int64),
                       pick(cur).astype(np.float64), pick(spd).astype(np.float64),
                       pick(vol).astype(np.float64), sent, int(n * 4 - sent.sum()),
                       int(dup.sum()), int(late.sum()), int(stale.sum()))


@dataclass(frozen=True)
class Frame:
    """One received CAN frame: receive time (s), identifier, 8 data bytes."""

    t_s: float
    arbitration_id: int
    data: bytes


def encode_frames(stream: FrameStream, status_t_s: Sequence[float],
                  pose: Sequence[tuple[float, float, float]], motor_rate_hz: float) -> list[Frame]:
    """The stream's MotorTelemetry frames plus EmulatorStatus and RoverPose at ``status_t_s``
    (``pose`` = (x_m, y_m, heading_rad) at each), all in receive order."""
    ids = {w: motor_telemetry_id(w) for w in (1, 2, 3, 4)}
    out = [Frame(a, ids[w], encode_motor_telemetry(w, i, s, v, k % COUNTER_MODULUS))
           for a, k, w, i, s, v in zip(stream.arrival_s.tolist(), stream.index.tolist(),
                                       stream.wheel.tolist(), stream.current_a.tolist(),
                                       stream.speed_rad_s.tolist(), stream.voltage_v.tolist())]
    extra: list[Frame] = []
    for k, (t, (x, y, psi)) in enumerate(zip(status_t_s, pose)):
        c = k % COUNTER_MODULUS
        extra.append(Frame(t, EMULATOR_STATUS_ID, encode_emulator_status(
            int(round(t * 1000.0)), running=True, realtime=False, motor_rate_hz=motor_rate_hz,
            counter=c)))
        extra.append(Frame(t + 1e-6, ROVER_POSE_ID, encode_rover_pose(x, y, psi, c)))
    if not extra:
        return out
    merged = out + extra
    merged.sort(key=lambda f: f.t_s)  # stable: equal times keep wheel order
    return merged


def feed_pipeline(pipeline: MonitorPipeline, frames: Sequence[Frame], start_s: float,
                  end_s: float) -> list[AlertRecord]:
    """Feed the frames received in ``[start_s, end_s]`` to ``pipeline``; return every record."""
    chosen: list[Frame] = []
    for f in frames:
        if f.t_s < start_s:
            continue
        if f.t_s > end_s:
            break
        chosen.append(f)
    # In batches (MonitorPipeline.on_batch: the same records as frame by frame).
    out: list[AlertRecord] = []
    for k in range(0, len(chosen), _BATCH_FRAMES):
        part = chosen[k:k + _BATCH_FRAMES]
        out += pipeline.on_batch(FrameBatch.from_frames(
            [f.t_s for f in part], [f.arbitration_id for f in part], [f.data for f in part]))
    return out


def held(values: FloatArray, sent: BoolArray) -> FloatArray:
    """``values`` (n, 4) with every sample that did not arrive replaced by the last one that
    did (what a fixed-rate filter sees when frames go missing)."""
    n = values.shape[0]
    idx = np.where(sent, np.arange(n)[:, None], 0)
    idx = np.maximum.accumulate(idx, axis=0)
    return np.take_along_axis(values, idx, axis=0)
