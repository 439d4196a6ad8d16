"""The default per-wheel short-circuit detector: electrical parity, sequential tests, model choice.

Why the electrical equation. Eq. 2, ``V = L dI/dt + R I + Ke w``, holds whatever the load, and
``L/R`` is 25 us, so at telemetry rates (~100 Hz) ``V - R I - Ke w`` is zero up to noise. Model A
(R, L scale by 1 - delta) moves it by ``-delta R I``; Model B (also Ke, Kt by (1 - delta)^2)
by ``-delta R I - (2 delta - delta^2) Ke w``. At Table I values and 0.37 A a 10 % Model A short
is about -0.15 V, several noise sigmas per sample, at any load. The paper's speed filter (see
:mod:`ground_station.baseline`) is blind to it.

Per sample, in order (the kernel of :mod:`ground_station.detector_bank`, compiled; the same
steps in plain Python are the tests' oracle, ``tests/ground_station/reference_detector.py``):

1. **Baseline.** A Kalman filter over ``theta = [R, Ke, c]`` (``c`` a voltage offset: brush
   drop, sensor bias) with regressor ``x = [I, w, 1]`` and measurement ``V``. It starts at the
   nominal motor with a wide prior and learns the real motor during its calibration: at
   least ``calibration_s`` of data, of which ``calibration_s`` with the wheel turning (a cold
   winding has a lower R, a unit from another rover other constants; a standstill shows neither
   Ke nor a turning encoder's noise). It learns R and Ke only from block means above a sensor
   offset's reach (``excitation_current_rel``, ``excitation_speed_rel``). Where the speed is
   an encoder's count difference (``quantised_speed_rel``) it lags half a period: a block's
   mean is corrected by half a sample's change of ``Ke w`` (its least-squares slope), and
   that correction and half a sample's change of ``R I`` count as uncertainty of the block.
   Uncorrected, every braking had read as a higher R to a 25 Hz rover's baseline, and a
   climb at twice the current it had seen then alarmed as Model A. After that its
   process noise allows only slow, bounded-rate drift (heating), and
   it is frozen whenever a sequential test is above ``gate_fraction`` of its threshold, so it
   cannot learn a short. The parameter uncertainty grows with telemetry time (also across
   gaps), capped at the prior.
2. **Innovation** ``e = V - theta . x`` with variance ``S = sigma^2 + x' P x``: the baseline's
   own uncertainty in directions the data never excited widens ``S`` instead of alarming.
3. **Noise, estimated online** (never assumed): a slow level estimate of ``E[e^2] - x'Px``
   taken while healthy, and a fast one from first differences ``(e_k - e_{k-1})^2 / 2`` that a
   step fault cannot inflate; the larger of the two is used, times an inflation
   ``(1 + rho) / (1 - rho)`` for lag-one correlation ``rho`` of the innovation.
4. **CUSUM** (one-sided, Page) along each model's signature ``g`` (``-R I`` for A,
   ``-(R I + 2 Ke w)`` for B, per unit delta): the log-likelihood-ratio increment of a design
   fault ``delta_1 g`` is ``(delta_1 g e - (delta_1 g)^2 / 2) / S``, with ``e`` clipped at
   ``clip_sigma`` so a single outlier cannot alarm, less an indifference zone
   ``|delta_1 g| bias_allowance_sigma sigma`` so a small baseline bias cannot. Heating raises
   R, the opposite sign of a short, so a one-sided test ignores it. The statistic is the larger
   of the two CUSUMs divided by ``threshold``:
   HEALTHY < ``suspect_fraction`` <= SUSPECT < 1 <= FAULT.
5. **Model and ratio.** From the CUSUM's change point on, the sums of products of ``(e, I, w)``
   give the least-squares delta under each model (Model B by Newton steps on its quartic) and a
   log-odds ``(RSS_B - RSS_A) / (2 sigma^2) + ln(sigma_delta_A / sigma_delta_B)`` (a Laplace
   approximation with the same flat prior on delta for both models). At a fixed operating point
   both models explain the same shift, A with a large delta, B with one about eight times
   smaller; only variation of I against w (onset transient, speed loop, load changes) separates
   them, and the Occam term then prefers the model that needs no fine tuning. A shift that would
   need ``delta_A > max_ratio`` is B whatever else (``|shift_A| <= R I``). Each model is also
   fitted with a growing short, ``delta = d0 + d1 tau`` (``tau`` the time since the change
   point, ``0 <= d1 <= max_ratio_rate``): a constant-delta fit to a ramp leaves a misfit that
   Model A's regressor absorbs best, which called ramped Model B faults A. Each model's
   evidence is the better of its two fits, the ramp fit paying its own Occam cost, and the
   reported ratio is the winning fit's delta at the newest sample. The ramps' priors are as
   wide in the voltage they explain for either model (with priors uniform in delta, Model B's
   two ramp parameters would cost it ``ln(sum (R I + 2 Ke w)^2 / sum (R I)^2)``, about 3.5
   nats, beyond the margin: B ramps at one operating point were named A on the prior alone);
   the steps keep the prior uniform in delta. A ramp fit whose delta falls is not taken (no
   growing short shrinks; a contact that breaks does).

Deterministic: the output depends only on the samples passed in, in order. Exact duplicate
frames are ignored, a late (out-of-order) frame is used (the parity is algebraic) but does not
move the clock backwards, a gap longer than ``max_gap_s`` resets the sequential tests.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum
from typing import TYPE_CHECKING

from ground_station.errors import ConfigError
from protocols.domain import ShortModel
from protocols.motor import NominalMotor

if TYPE_CHECKING:
    from ground_station.detector_bank import DetectorBank


class WheelStatus(Enum):
    """What the detector says about one wheel after a sample."""

    CALIBRATING = "calibrating"  # learning the healthy baseline; no test yet
    HEALTHY = "healthy"
    SUSPECT = "suspect"  # statistic above suspect_fraction of the threshold
    FAULT = "fault"  # statistic at or above the threshold


@dataclass(frozen=True)
class DetectorConfig:
    """Settings of :class:`WheelDetector`; units in the names, rates per telemetry second."""

    #: The nominal motor (``protocols.motor``; Table I unless a motor file says otherwise).
    motor: NominalMotor = field(default_factory=NominalMotor)
    #: Telemetry seconds of (assumed healthy) data used to learn the baseline before testing;
    #: they must include this long with the wheel turning (smoothed speed above
    #: ``excitation_speed_rel``; a gap does not count): a motor at a standstill shows neither
    #: Ke nor the noise a turning encoder adds, and a detector that calibrated there alarmed as
    #: the rover set off (a 200 Hz rover whose encoder's count is 2.5 rad/s, a 24 V rover's
    #: breakaway current against R learnt from sensor offsets). A wheel that never turns is
    #: never change-tested (the parameter estimate still judges its R).
    calibration_s: float = 2.0
    calibration_min_samples: int = 50
    #: The least block-mean current and speed that tell the baseline R and Ke, relative to
    #: the rated current and the no-load speed (five times a sensor offset of 1 % and 0.5 %):
    #: below, the regressor counts as zero and its term as noise (sensor offsets at a
    #: standstill had taught a 5 ohm motor's baseline 7 ohm). The speed is also what counts as
    #: turning for the calibration.
    excitation_current_rel: float = 0.05
    excitation_speed_rel: float = 0.025
    #: A speed whose every change between two samples is at least this, relative to the
    #: no-load speed, and that has read the same twice in a row on a turning wheel, is an
    #: encoder's count difference over the last telemetry period (512 counts a turn: 0.9 % at
    #: 25 Hz, 3.6 % at 100 Hz on Table I). It lags the current and voltage by half a period:
    #: the baseline corrects its blocks for that and counts the correction, and half a
    #: sample's change of ``R I``, as uncertainty. A continuous speed (noise, a filter) has
    #: steps far below it, and a fast-accelerating one never repeats.
    quantised_speed_rel: float = 0.005
    #: Prior standard deviations of the baseline around the nominal motor (relative / volts).
    prior_resistance_rel: float = 0.25
    prior_emf_rel: float = 0.10
    prior_offset_v: float = 0.05
    #: Bounded drift rates the baseline may follow once calibrated. Copper heats at most about
    #: 0.13 %/s at the rated current (0.39 %/K, ~0.34 K/s); 0.3 %/s leaves a margin.
    drift_resistance_rel_per_s: float = 0.003
    drift_emf_rel_per_s: float = 0.0005
    drift_offset_v_per_s: float = 0.005
    #: After calibration the baseline learns from block means of this length: white sensor noise
    #: in the regressors (errors in variables) would otherwise pull R and Ke towards zero and
    #: make the filter over-confident; block means keep the real, slow excitation.
    block_s: float = 0.2
    #: Time constant of the smoothed current and speed the test signatures are built from.
    smooth_tau_s: float = 0.05
    #: Starting guess of the parity noise and its estimators' time constants.
    noise_init_v: float = 0.05
    noise_floor_v: float = 0.002
    noise_tau_s: float = 10.0
    noise_fast_tau_s: float = 1.0
    max_inflation: float = 4.0
    clip_sigma: float = 5.0
    #: The tests see the baseline's uncertainty widened by this factor (in sigma): the baseline
    #: can be a few sigma off where the data never excited it (Ke against the offset at one
    #: speed), and a frozen baseline cannot recover once a test has risen.
    baseline_margin: float = 2.0
    #: Indifference zone of the tests, in noise sigmas: each increment counts the innovation as
    #: this much closer to healthy. At low current the design shift (delta_1 R I) is small and
    #: a baseline bias of a fraction of it would cancel the test's negative drift.
    bias_allowance_sigma: float = 0.5
    #: Design faults of the two CUSUMs (shorted fraction) and the decision threshold.
    design_ratio_a: float = 0.05
    design_ratio_b: float = 0.01
    threshold: float = 16.0
    suspect_fraction: float = 0.5
    gate_fraction: float = 0.25
    cap_fraction: float = 4.0
    #: A gap between frames longer than this resets the sequential tests.
    max_gap_s: float = 0.3
    #: Model choice: largest plausible delta, and the log-odds margin that makes it firm.
    max_ratio: float = 0.95
    model_margin: float = 2.0
    #: Prior half-width of a developing short's growth rate (delta per second) for the ramp
    #: fits of the model choice (a fitted rate below 0 is not taken); 0 fits a constant
    #: delta only.
    max_ratio_rate: float = 3.0
    #: Samples kept to place the change point by a GLR scan when a test first rises.
    history_samples: int = 64

    def __post_init__(self) -> None:
        positive = (
            "calibration_s",
            "prior_resistance_rel",
            "prior_emf_rel",
            "prior_offset_v",
            "drift_resistance_rel_per_s",
            "drift_emf_rel_per_s",
            "drift_offset_v_per_s",
            "block_s",
            "smooth_tau_s",
            "noise_init_v",
            "noise_floor_v",
            "noise_tau_s",
            "noise_fast_tau_s",
            "clip_sigma",
            "baseline_margin",
            "bias_allowance_sigma",
            "design_ratio_a",
            "design_ratio_b",
            "threshold",
            "max_gap_s",
            "model_margin",
            "excitation_current_rel",
            "excitation_speed_rel",
            "quantised_speed_rel",
        )
        for name in positive:
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                raise ConfigError(f"{name} must be a positive finite number, got {value!r}")
        if not 0.0 < self.gate_fraction <= self.suspect_fraction < 1.0:
            raise ConfigError("need 0 < gate_fraction <= suspect_fraction < 1")
        if self.cap_fraction < 1.0:
            raise ConfigError("cap_fraction must be >= 1")
        if not 0.0 < self.max_ratio < 1.0:
            raise ConfigError("max_ratio must be in (0, 1)")
        if not (math.isfinite(self.max_ratio_rate) and self.max_ratio_rate >= 0.0):
            raise ConfigError("max_ratio_rate must be a finite number >= 0")
        if self.max_inflation < 1.0:
            raise ConfigError("max_inflation must be >= 1")
        if self.history_samples < 2:
            raise ConfigError("history_samples must be >= 2")
        if self.calibration_min_samples < 1:
            raise ConfigError("calibration_min_samples must be >= 1")


@dataclass(frozen=True, slots=True)
class WheelVerdict:
    """The detector's view of one wheel after one sample.

    ``residual_v``: innovation ``V - R I - Ke w - c`` against the healthy baseline (V);
    ``residual_sigma_v``: its predicted standard deviation (V); ``statistic``: the larger CUSUM
    over the threshold (>= 1 means FAULT); ``model`` / ``ratio``: the short's model and shorted
    fraction once a fault is suspected, else None; ``model_log_odds``: ln P(A)/P(B) (0 when no
    fault); ``noise_v``: the online noise estimate (V); ``resistance_ohm`` and
    ``emf_constant_v_s_rad``: the baseline (healthy) estimates; ``change_t_s``: the estimated
    fault onset (telemetry time) and ``ratio_a`` / ``ratio_b``: delta under each model, once
    suspected.
    """

    t_s: float
    status: WheelStatus
    residual_v: float
    residual_sigma_v: float
    statistic: float
    model: ShortModel | None
    ratio: float | None
    model_log_odds: float
    noise_v: float
    resistance_ohm: float
    emf_constant_v_s_rad: float
    change_t_s: float | None = None
    ratio_a: float | None = None
    ratio_b: float | None = None
    #: The noise estimate from first differences alone (V), which a step cannot inflate.
    noise_fast_v: float | None = None


class WheelDetector:
    """Short-circuit detector of one wheel, fed one telemetry sample at a time.

    A view on one channel of a :class:`~ground_station.detector_bank.DetectorBank`: the
    per-wheel state lives in the bank's arrays and one compiled kernel steps it, so a rover's
    four wheels (``bank=`` shared) or a fleet's thousands are one set of arrays. Without a bank
    the detector makes its own, of one channel.

    >>> det = WheelDetector()
    >>> verdict = det.update(0.0, 0.36, 15.9, 7.0)   # t_s, current_a, speed_rad_s, voltage_v
    >>> verdict.status
    <WheelStatus.CALIBRATING: 'calibrating'>
    """

    def __init__(self, config: DetectorConfig | None = None, *,
                 bank: DetectorBank | None = None, channel: int | None = None) -> None:
        from ground_station.detector_bank import DetectorBank

        if bank is None:
            if channel is not None:
                raise ConfigError("a channel needs its bank")
            bank = DetectorBank(config, 1)
            channel = 0
        else:
            if config is not None and config != bank.config:
                raise ConfigError("the detector's config differs from its bank's")
            if channel is None:
                channel = bank.add_channels(1)
            elif not 0 <= channel < bank.n_channels:
                raise ConfigError(f"channel {channel} not in the bank (0..{bank.n_channels - 1})")
        self.bank = bank
        self.channel = channel
        self.config = bank.config

    @property
    def verdict(self) -> WheelVerdict | None:
        """The latest verdict, or None before the first sample."""
        return self.bank.verdict(self.channel)

    @property
    def noise_correlation(self) -> float:
        """Lag-one correlation of the residual's noise (learnt with the noise level; about
        -0.5 where an encoder's count difference dominates it, positive for filtered
        signals), 0.0 before it is learnt."""
        return self.bank.noise_correlation(self.channel)

    def reset(self) -> None:
        """Forget everything: the next sample starts a new calibration."""
        self.bank.reset(self.channel)

    def note_gap(self) -> None:
        """Tell the detector that telemetry stopped: the next sample restarts the tests."""
        self.bank.note_gap(self.channel)

    def update(
        self, t_s: float, current_a: float, speed_rad_s: float, voltage_v: float
    ) -> WheelVerdict:
        """Process one sample (telemetry time ``t_s`` in s, A, rad/s, V); return the verdict.

        Non-finite values and exact duplicates of the previous frame change nothing and return
        the previous verdict; a non-finite first sample raises ConfigError.
        """
        return self.bank.update(self.channel, t_s, current_a, speed_rad_s, voltage_v)
