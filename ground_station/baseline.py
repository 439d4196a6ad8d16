"""The paper's detector, kept for comparison: a speed Kalman filter and a fixed threshold.

Section IV of the paper: a linear Kalman filter per wheel on the mechanical equation (eq. 3),
``J dw/dt = Kt I - b w - tau_L``, with the speed as the state, the *measured* current as the
input and the load at its nominal value; the residual is the innovation ``r(k) = y(k) -
y_hat(k)`` (eq. 10) of the measured speed, compared with a fixed threshold. Discretised exactly
over the sample period ``dt``::

    w(k+1) = a w(k) + (1 - a) / b (Kt I(k) - tau_L),   a = exp(-b dt / J)        (eqs 7-9)

Model A changes only R and L, which are not in this equation, so this residual cannot see it;
Model B lowers Kt and shows up as a speed shortfall. Load changes move the residual as a fault
would. :class:`PaperSpeedFilter` runs filterpy's ``KalmanFilter`` one sample at a time (as the
live monitor would); :func:`batch_residuals` is the same filter in numpy over many streams at
once (the covariance and gain do not depend on the data, so they are computed once per step
for all streams), for the evaluation campaign.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from filterpy.kalman import KalmanFilter

from ground_station.errors import ConfigError
from protocols.motor import NominalMotor

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class BaselineConfig:
    """The paper's filter. ``threshold_rad_s`` is the fixed residual threshold.

    The paper gives neither noise levels nor a threshold usable with noisy sensors (its 0.008
    rad/s is below any real speed noise). The default, 0.25 rad/s, is about 4.7 standard
    deviations of the innovation with 0.05 rad/s speed noise: one false alarm an hour at
    100 Hz on Gaussian noise (a per-sample test needs 4.7 sigma for that).
    """

    motor: NominalMotor = field(default_factory=NominalMotor)
    dt_s: float = 0.01
    process_noise_rad2_s2: float = 1e-4  # per step: ~5 mN m of torque uncertainty over 10 ms
    measurement_noise_rad_s: float = 0.05
    initial_variance_rad2_s2: float = 1.0
    threshold_rad_s: float = 0.25

    def __post_init__(self) -> None:
        for name in (
            "dt_s",
            "process_noise_rad2_s2",
            "measurement_noise_rad_s",
            "initial_variance_rad2_s2",
            "threshold_rad_s",
        ):
            value = getattr(self, name)
            if not math.isfinite(value) or value <= 0:
                raise ConfigError(f"{name} must be a positive finite number, got {value!r}")

    def transition(self) -> tuple[float, float, float]:
        """``(a, g_i, g_l)``: ``w(k+1) = a w(k) + g_i I(k) + g_l tau_L`` (exact ZOH of eq. 3)."""
        m = self.motor
        b = m.viscous_friction_nm_s_rad
        a = math.exp(-b * self.dt_s / m.inertia_kg_m2)
        gain = (1.0 - a) / b if b > 0 else self.dt_s / m.inertia_kg_m2
        return a, gain * m.torque_constant_nm_a, -gain


@dataclass(frozen=True, slots=True)
class BaselineVerdict:
    """Residual (eq. 10, rad/s) of one sample and whether it crosses the fixed threshold."""

    t_s: float
    residual_rad_s: float
    alarm: bool


class PaperSpeedFilter:
    """The paper's per-wheel filter, built on ``filterpy.kalman.KalmanFilter``.

    The first sample sets the state to the measured speed; each later one predicts with the
    previous sample's current (eq. 7) and updates with the measured speed (eqs 11-13).
    """

    def __init__(self, config: BaselineConfig | None = None) -> None:
        self.config = config or BaselineConfig()
        a, g_i, g_l = self.config.transition()
        kf = KalmanFilter(dim_x=1, dim_z=1, dim_u=2)
        kf.F = np.array([[a]])
        kf.B = np.array([[g_i, g_l]])
        kf.H = np.array([[1.0]])
        kf.Q = np.array([[self.config.process_noise_rad2_s2]])
        kf.R = np.array([[self.config.measurement_noise_rad_s**2]])
        kf.P = np.array([[self.config.initial_variance_rad2_s2]])
        self._kf = kf
        self._u = np.array([0.0, self.config.motor.load_torque_nm])
        self._started = False

    def update(
        self, t_s: float, current_a: float, speed_rad_s: float, voltage_v: float = 0.0
    ) -> BaselineVerdict:
        """One sample (s, A, rad/s; the voltage is unused by this filter)."""
        kf = self._kf
        if not self._started:
            kf.x = np.array([[speed_rad_s]])
            self._started = True
            residual = 0.0
        else:
            kf.predict(u=self._u.reshape(2, 1))
            kf.update(np.array([[speed_rad_s]]))
            residual = float(kf.y[0, 0])
        self._u[0] = current_a
        return BaselineVerdict(t_s, residual, abs(residual) > self.config.threshold_rad_s)


def batch_residuals(
    current_a: npt.ArrayLike, speed_rad_s: npt.ArrayLike, config: BaselineConfig | None = None
) -> FloatArray:
    """Residuals of :class:`PaperSpeedFilter` for many streams at once.

    ``current_a`` and ``speed_rad_s`` have shape ``(n_samples, ...)`` (any trailing batch
    shape); the result has the same shape, 0 at the first sample. Equal to running
    ``PaperSpeedFilter`` on each stream (filterpy ``predict`` + ``update``), to rounding.
    """
    cfg = config or BaselineConfig()
    cur = np.asarray(current_a, dtype=np.float64)
    spd = np.asarray(speed_rad_s, dtype=np.float64)
    if cur.shape != spd.shape or cur.ndim < 1:
        raise ConfigError("current_a and speed_rad_s need the same shape (n_samples, ...)")
    a, g_i, g_l = cfg.transition()
    drive = g_l * cfg.motor.load_torque_nm
    q = cfg.process_noise_rad2_s2
    r = cfg.measurement_noise_rad_s**2
    p = cfg.initial_variance_rad2_s2
    out = np.zeros_like(spd)
    x = spd[0].copy()
    for k in range(1, spd.shape[0]):
        # Eqs 7-9: predict; the covariance is data-independent, so scalar for every stream.
        x = a * x + g_i * cur[k - 1] + drive
        p = a * p * a + q
        # Eqs 10-13: innovation, gain, correction (filterpy's Joseph form equals this in 1-D).
        resid = spd[k] - x
        s = p + r
        gain = p / s
        x = x + gain * resid
        p = (1.0 - gain) * p * (1.0 - gain) + gain * r * gain
        out[k] = resid
    return out


def batch_alarms(
    residual_rad_s: npt.ArrayLike, config: BaselineConfig | None = None
) -> npt.NDArray[np.bool_]:
    """The fixed-threshold decision of the paper on residuals from :func:`batch_residuals`."""
    cfg = config or BaselineConfig()
    return np.abs(np.asarray(residual_rad_s)) > cfg.threshold_rad_s
