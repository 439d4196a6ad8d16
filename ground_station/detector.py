"""The default per-wheel short-circuit detector: electrical parity, sequential tests, model choice.

Why the electrical equation. Eq. 2, ``V = L dI/dt + R I + Ke w``, holds whatever the load, and
``L/R`` is 25 us, so at telemetry rates (~100 Hz) ``V - R I - Ke w`` is zero up to noise. Model A
(R, L scale by 1 - delta) moves it by ``-delta R I``; Model B (also Ke, Kt by (1 - delta)^2)
by ``-delta R I - (2 delta - delta^2) Ke w``. At Table I values and 0.37 A a 10 % Model A short
is about -0.15 V, several noise sigmas per sample, at any load. The paper's speed filter (see
:mod:`ground_station.baseline`) is blind to it.

Per sample, in order (all pure Python floats: no numpy on the hot path):

1. **Baseline.** A Kalman filter over ``theta = [R, Ke, c]`` (``c`` a voltage offset: brush
   drop, sensor bias) with regressor ``x = [I, w, 1]`` and measurement ``V``. It starts at the
   nominal motor with a wide prior and learns the real motor during the first
   ``calibration_s`` of data (a cold winding has a lower R, a unit from another rover other
   constants). After that its process noise allows only slow, bounded-rate drift (heating), and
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
   point, ``|d1| <= max_ratio_rate``): a constant-delta fit to a ramp leaves a misfit that
   Model A's regressor absorbs best, which called ramped Model B faults A. Each model's
   evidence is the better of its two fits, the ramp fit paying its own Occam cost, and the
   reported ratio is the winning fit's delta at the newest sample.

Deterministic: the output depends only on the samples passed in, in order. Exact duplicate
frames are ignored, a late (out-of-order) frame is used (the parity is algebraic) but does not
move the clock backwards, a gap longer than ``max_gap_s`` resets the sequential tests.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from enum import Enum

from ground_station.errors import ConfigError
from protocols.domain import ShortModel
from protocols.motor import NominalMotor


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
    #: Telemetry seconds of (assumed healthy) data used to learn the baseline before testing.
    calibration_s: float = 2.0
    calibration_min_samples: int = 50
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
    #: fits of the model choice; 0 fits a constant delta only.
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


class WheelDetector:
    """Short-circuit detector of one wheel, fed one telemetry sample at a time.

    >>> det = WheelDetector()
    >>> verdict = det.update(0.0, 0.36, 15.9, 7.0)   # t_s, current_a, speed_rad_s, voltage_v
    >>> verdict.status
    <WheelStatus.CALIBRATING: 'calibrating'>
    """

    def __init__(self, config: DetectorConfig | None = None) -> None:
        self.config = config or DetectorConfig()
        c = self.config
        m = c.motor
        self._r0 = m.resistance_ohm
        self._k0 = m.emf_constant_v_s_rad
        self._cap = (
            (c.prior_resistance_rel * m.resistance_ohm) ** 2,
            (c.prior_emf_rel * m.emf_constant_v_s_rad) ** 2,
            c.prior_offset_v**2,
        )
        self._rate = (
            c.drift_resistance_rel_per_s * m.resistance_ohm,
            c.drift_emf_rel_per_s * m.emf_constant_v_s_rad,
            c.drift_offset_v_per_s,
        )
        self._h = float(c.threshold)
        self._margin2 = c.baseline_margin * c.baseline_margin
        self.reset()

    # -- state -----------------------------------------------------------------------------

    def reset(self) -> None:
        """Forget everything: the next sample starts a new calibration."""
        c = self.config
        self._theta_r = self._r0
        self._theta_k = self._k0
        self._theta_c = 0.0
        self._p00, self._p11, self._p22 = self._cap
        self._p01 = self._p02 = self._p12 = 0.0
        self._noise_lvl = c.noise_init_v**2
        self._noise_fast = c.noise_init_v**2
        self._cov1 = 0.0
        self._n = 0
        self._n_noise = 0
        self._t_first: float | None = None
        self._t_last = -math.inf
        self._last_frame: tuple[float, float, float, float] | None = None
        self._calibrating = True
        self._verdict: WheelVerdict | None = None
        self._restart_tests()
        self._clear_block()

    def _restart_tests(self) -> None:
        self._t_signal = -math.inf
        self._i_smooth = self._w_smooth = 0.0
        self._i_smooth_n = 0
        self._s_a = 0.0
        self._s_b = 0.0
        self._e_prev: float | None = None
        self._history: deque[tuple[float, float, float, float]] = deque(
            maxlen=self.config.history_samples
        )
        self._clear_sums()

    def _clear_block(self) -> None:
        self._b_n = 0
        self._b_t0 = -math.inf
        self._b_v = self._b_i = self._b_w = 0.0

    def _clear_sums(self) -> None:
        self._m_n = 0
        self._mom = [0.0] * 18
        self._m_sigma2 = 0.0
        self._placed = False
        self._m_t0: float | None = None
        self._ratio_a: float | None = None
        self._ratio_b: float | None = None
        self._model: ShortModel | None = None
        self._ratio: float | None = None
        self._log_odds = 0.0

    @property
    def verdict(self) -> WheelVerdict | None:
        """The latest verdict, or None before the first sample."""
        return self._verdict

    def note_gap(self) -> None:
        """Tell the detector that telemetry stopped: the next sample restarts the tests."""
        self._restart_tests()
        self._last_frame = None

    # -- the hot path ----------------------------------------------------------------------

    def update(
        self, t_s: float, current_a: float, speed_rad_s: float, voltage_v: float
    ) -> WheelVerdict:
        """Process one sample (telemetry time ``t_s`` in s, A, rad/s, V); return the verdict.

        Non-finite values and exact duplicates of the previous frame change nothing and return
        the previous verdict.
        """
        frame = (t_s, current_a, speed_rad_s, voltage_v)
        if frame == self._last_frame and self._verdict is not None:
            return self._verdict
        if not (
            math.isfinite(t_s)
            and math.isfinite(current_a)
            and math.isfinite(speed_rad_s)
            and math.isfinite(voltage_v)
        ):
            if self._verdict is not None:
                return self._verdict
            raise ConfigError("the first sample must be finite")
        self._last_frame = frame
        c = self.config
        i_a = current_a
        w = speed_rad_s
        # Clock: telemetry time only, never backwards.
        if self._t_first is None:
            self._t_first = t_s
            dt = 0.0
            self._t_last = t_s
        elif t_s > self._t_last:
            dt = t_s - self._t_last
            self._t_last = t_s
        else:
            dt = 0.0
        if dt > c.max_gap_s:
            self._restart_tests()
        # 1. Baseline prediction: P grows at the bounded drift rates, capped at the prior.
        p00 = self._p00
        p11 = self._p11
        p22 = self._p22
        p01 = self._p01
        p02 = self._p02
        p12 = self._p12
        stat = (self._s_a if self._s_a > self._s_b else self._s_b) / self._h
        frozen = not self._calibrating and stat >= c.gate_fraction
        if dt > 0.0 and not frozen:
            grow = dt + dt * dt
            ra, rb, rc = self._rate
            p00 += ra * ra * grow
            p11 += rb * rb * grow
            p22 += rc * rc * grow
            cap0, cap1, cap2 = self._cap
            if p00 > cap0:
                s = math.sqrt(cap0 / p00)
                p00 = cap0
                p01 *= s
                p02 *= s
            if p11 > cap1:
                s = math.sqrt(cap1 / p11)
                p11 = cap1
                p01 *= s
                p12 *= s
            if p22 > cap2:
                s = math.sqrt(cap2 / p22)
                p22 = cap2
                p02 *= s
                p12 *= s
        # 2. Innovation and its variance.
        r_b = self._theta_r
        k_b = self._theta_k
        e = voltage_v - r_b * i_a - k_b * w - self._theta_c
        px0 = p00 * i_a + p01 * w + p02
        px1 = p01 * i_a + p11 * w + p12
        px2 = p02 * i_a + p12 * w + p22
        xpx = i_a * px0 + w * px1 + px2
        noise = self._noise_lvl if self._noise_lvl > self._noise_fast else self._noise_fast
        # 3b. Lag-one correlation inflates the effective variance (long-run variance of AR(1)).
        if self._noise_lvl > 0.0:
            rho = self._cov1 / self._noise_lvl
            if rho > 0.0:
                infl = (1.0 + rho) / (1.0 - rho) if rho < 0.99 else c.max_inflation
                noise *= infl if infl < c.max_inflation else c.max_inflation
        s_test = noise + self._margin2 * xpx
        lim = c.clip_sigma * math.sqrt(s_test)
        e_c = e if -lim < e < lim else (lim if e > 0 else -lim)
        # 3. Noise: fast estimate from first differences (always), slow level (while healthy).
        e_prev = self._e_prev
        if e_prev is not None and dt <= c.max_gap_s:
            d = e - e_prev
            d2 = 0.5 * d * d
            cap_d = 9.0 * self._noise_fast  # a step fault moves one difference only
            if d2 > cap_d:
                d2 = cap_d
            alpha = dt / c.noise_fast_tau_s if dt > 0.0 else 0.0
            if self._calibrating:
                alpha = max(alpha, 1.0 / (self._n_noise + 2))
            self._noise_fast += alpha * (d2 - self._noise_fast)
        self._e_prev = e
        # The slow level learns only where the baseline is sure of itself: where its own
        # uncertainty dominates the innovation (a rover that calibrated at standstill and
        # then drives off), the innovation says nothing about the sensors, and learning from
        # it inflated the noise estimate tenfold for tens of seconds and hid real shorts.
        if not frozen and (self._calibrating or xpx < noise):
            level = e_c * e_c - xpx
            floor = c.noise_floor_v * c.noise_floor_v
            if level < floor:
                level = floor
            if self._calibrating:
                alpha = 1.0 / (self._n_noise + 2) if self._n >= 10 else 0.0
            else:
                alpha = dt / c.noise_tau_s
                if alpha > 1.0:
                    alpha = 1.0
            if alpha > 0.0:
                self._noise_lvl += alpha * (level - self._noise_lvl)
                if e_prev is not None:
                    e_pc = e_prev if -lim < e_prev < lim else (lim if e_prev > 0 else -lim)
                    self._cov1 += alpha * (e_c * e_pc - self._cov1)
                self._n_noise += 1
        # 4. Sequential tests along the two fault signatures. The signatures use the smoothed
        # regressors of the *previous* samples: the innovation carries this sample's current and
        # speed noise (-R n_I - Ke n_w), and a signature built from the same noisy values would
        # correlate with it and drift the tests upwards where the signal is small (standstill).
        i_s, w_s = self._i_smooth, self._w_smooth
        if not self._calibrating:
            g_a = -c.design_ratio_a * r_b * i_s
            g_b = -c.design_ratio_b * (r_b * i_s + 2.0 * k_b * w_s)
            allow = c.bias_allowance_sigma * math.sqrt(noise)
            s_a = self._s_a + (g_a * e_c - 0.5 * g_a * g_a - abs(g_a) * allow) / s_test
            s_b = self._s_b + (g_b * e_c - 0.5 * g_b * g_b - abs(g_b) * allow) / s_test
            cap = c.cap_fraction * self._h
            s_a = 0.0 if s_a < 0.0 else (cap if s_a > cap else s_a)
            s_b = 0.0 if s_b < 0.0 else (cap if s_b > cap else s_b)
            self._s_a = s_a
            self._s_b = s_b
            stat = (s_a if s_a > s_b else s_b) / self._h
            self._history.append((self._t_last, e, i_a, w))
            if abs(r_b * i_a) > 3.0 * math.sqrt(noise):
                self._t_signal = self._t_last
            if stat == 0.0:
                if self._m_n:
                    self._clear_sums()
            else:
                if self._placed:
                    self._accumulate(self._t_last - self._m_t0, e, i_a, w)  # type: ignore[operator]
                elif stat >= c.suspect_fraction:
                    self._place_change(r_b, k_b, noise)
                if self._placed:
                    self._classify(r_b, k_b)
        # Smoothed regressors for the next sample's signatures (first order, smooth_tau_s).
        if self._i_smooth_n == 0 or dt > c.max_gap_s:
            self._i_smooth, self._w_smooth = i_a, w
        else:
            a_s = dt / (c.smooth_tau_s + dt)
            self._i_smooth += a_s * (i_a - self._i_smooth)
            self._w_smooth += a_s * (w - self._w_smooth)
        self._i_smooth_n += 1
        # 1b. Baseline measurement update (not while a test is raised), on block means, also
        # during the calibration: per-sample updates would read the sensors' own noise in the
        # current as excitation (errors in variables), pull R towards zero and shrink its
        # uncertainty, and the baseline then mispredicts when the operating point moves.
        if not self._calibrating and (frozen or stat >= c.gate_fraction) or dt > c.max_gap_s:
            if self._b_n:
                self._clear_block()
        else:
            if self._b_n == 0:
                self._b_t0 = self._t_last
            self._b_n += 1
            self._b_v += voltage_v
            self._b_i += i_a
            self._b_w += w
            if self._t_last - self._b_t0 >= c.block_s and self._b_n >= 3:
                n_b = self._b_n
                bi = self._b_i / n_b
                bw = self._b_w / n_b
                be = self._b_v / n_b - r_b * bi - k_b * bw - self._theta_c
                self._clear_block()
                bx0 = p00 * bi + p01 * bw + p02
                bx1 = p01 * bi + p11 * bw + p12
                bx2 = p02 * bi + p12 * bw + p22
                b_var = noise / n_b + bi * bx0 + bw * bx1 + bx2
                b_lim = c.clip_sigma * math.sqrt(b_var)
                be = be if -b_lim < be < b_lim else (b_lim if be > 0 else -b_lim)
                k0 = bx0 / b_var
                k1 = bx1 / b_var
                k2 = bx2 / b_var
                self._theta_r = r_b + k0 * be
                self._theta_k = k_b + k1 * be
                self._theta_c += k2 * be
                p00 -= k0 * bx0
                p01 -= k0 * bx1
                p02 -= k0 * bx2
                p11 -= k1 * bx1
                p12 -= k1 * bx2
                p22 -= k2 * bx2
        self._p00 = p00
        self._p11 = p11
        self._p22 = p22
        self._p01 = p01
        self._p02 = p02
        self._p12 = p12
        self._n += 1
        if self._calibrating and (
            t_s - self._t_first >= c.calibration_s and self._n >= c.calibration_min_samples
        ):
            self._calibrating = False
        # 5. Verdict.
        if self._calibrating:
            status = WheelStatus.CALIBRATING
        elif stat >= 1.0:
            status = WheelStatus.FAULT
        elif stat >= c.suspect_fraction:
            status = WheelStatus.SUSPECT
        else:
            status = WheelStatus.HEALTHY
        suspect = stat >= c.suspect_fraction and not self._calibrating
        verdict = WheelVerdict(
            self._t_last,
            status,
            e,
            math.sqrt(s_test),
            stat,
            self._model if suspect else None,
            self._ratio if suspect else None,
            self._log_odds if suspect else 0.0,
            math.sqrt(noise),
            self._theta_r,
            self._theta_k,
            self._m_t0 if suspect else None,
            self._ratio_a if suspect else None,
            self._ratio_b if suspect else None,
        )
        self._verdict = verdict
        return verdict

    # -- model choice ----------------------------------------------------------------------

    def _place_change(self, r_b: float, k_b: float, noise: float) -> None:
        """Place the change point in the recent history by a GLR scan, then seed the sums.

        For each candidate start ``j`` (newest first) and each signature ``g`` (A: ``-R I``,
        B: ``-(R I + 2 Ke w)``) the GLR of an unknown shift along ``g`` is
        ``(sum g e)^2 / sum g^2`` over the samples from ``j`` on (only shifts of a short's sign).
        The CUSUM's own estimate (its last zero) is pulled early by noise excursions, and a few
        healthy samples among the faulty ones would wreck the model comparison.
        """
        hist = list(self._history)
        best = -1.0
        start = len(hist) - 1
        sa_ge = sa_gg = sb_ge = sb_gg = 0.0
        for j in range(len(hist) - 1, -1, -1):
            _, e, i_a, w = hist[j]
            ga = -r_b * i_a
            gb = ga - 2.0 * k_b * w
            sa_ge += ga * e
            sa_gg += ga * ga
            sb_ge += gb * e
            sb_gg += gb * gb
            if sa_ge > 0.0 and sa_gg > 0.0 and sa_ge * sa_ge / sa_gg > best:
                best = sa_ge * sa_ge / sa_gg
                start = j
            if sb_ge > 0.0 and sb_gg > 0.0 and sb_ge * sb_ge / sb_gg > best:
                best = sb_ge * sb_ge / sb_gg
                start = j
        self._m_n = 0
        self._mom = [0.0] * 18
        t0 = hist[start][0]
        self._m_t0 = t0
        for t, e, i_a, w in hist[start:]:
            self._accumulate(t - t0, e, i_a, w)
        self._m_sigma2 = noise
        self._placed = True

    def _accumulate(self, tau: float, e: float, i_a: float, w: float) -> None:
        """Add one sample (``tau`` s after the change point) to the moment sums.

        ``_mom``: ``e e``; ``e I`` tau^0..1; ``e w`` tau^0..2; ``I I`` tau^0..2; ``I w``
        tau^0..3; ``w w`` tau^0..4 (what the constant and the ramp fits below need).
        """
        m = self._mom
        t2 = tau * tau
        ei = e * i_a
        ew = e * w
        ii = i_a * i_a
        iw = i_a * w
        ww = w * w
        m[0] += e * e
        m[1] += ei
        m[2] += ei * tau
        m[3] += ew
        m[4] += ew * tau
        m[5] += ew * t2
        m[6] += ii
        m[7] += ii * tau
        m[8] += ii * t2
        m[9] += iw
        m[10] += iw * tau
        m[11] += iw * t2
        m[12] += iw * t2 * tau
        m[13] += ww
        m[14] += ww * tau
        m[15] += ww * t2
        m[16] += ww * t2 * tau
        m[17] += ww * t2 * t2
        self._m_n += 1

    def _classify(self, r_b: float, k_b: float) -> None:
        """Least-squares delta under each model since the change point, and their log-odds.

        Each model is fitted twice: with a constant delta, and with a delta growing linearly
        from the change point (a short that develops). A ramp fitted with a constant delta
        leaves a residual that Model A's regressor ``R I`` absorbs better than Model B's (under
        Model B the current itself grows with delta), so without the ramp fit a developing
        Model B short reads as Model A. Each model's evidence is the better of its two fits
        (Laplace, flat priors: delta on [0, max_ratio], its rate on +-``max_ratio_rate``); the
        ratio is the chosen fit's delta at the newest sample.
        """
        c = self.config
        if self._m_n < 2:
            return
        m = self._mom
        s_rr = m[0]
        s_ra = r_b * m[1]
        s_rc = k_b * m[3]
        s_aa = r_b * r_b * m[6]
        s_ac = r_b * k_b * m[9]
        s_cc = k_b * k_b * m[13]
        if s_aa <= 0.0:
            return
        d_max = c.max_ratio
        # Model A: residual = -delta a, a = R I.
        d_a = -s_ra / s_aa
        d_a = 0.0 if d_a < 0.0 else (d_max if d_a > d_max else d_a)
        rss_a = s_rr + 2.0 * d_a * s_ra + d_a * d_a * s_aa
        # Model B: residual = -(delta p - delta^2 c), p = a + 2 c, c = Ke w (eq. 6 expanded).
        s_rp = s_ra + 2.0 * s_rc
        s_pp = s_aa + 4.0 * s_ac + 4.0 * s_cc
        s_pc = s_ac + 2.0 * s_cc
        d_b = -s_rp / s_pp if s_pp > 0.0 else 0.0
        d_b = 0.0 if d_b < 0.0 else (d_max if d_b > d_max else d_b)
        q2 = s_pp - 2.0 * s_rc
        for _ in range(6):
            grad = s_rp + d_b * q2 - 3.0 * d_b * d_b * s_pc + 2.0 * d_b**3 * s_cc
            curv = q2 - 6.0 * d_b * s_pc + 6.0 * d_b * d_b * s_cc
            if curv <= 0.0:
                break
            step = grad / curv
            d_b -= step
            d_b = 0.0 if d_b < 0.0 else (d_max if d_b > d_max else d_b)
            if abs(step) < 1e-7:
                break
        rss_b = (
            s_rr
            + 2.0 * d_b * s_rp
            + d_b * d_b * q2
            - 2.0 * d_b**3 * s_pc
            + d_b**4 * s_cc
        )
        curv_b = s_pp - 4.0 * d_b * s_pc + 4.0 * d_b * d_b * s_cc
        sigma2 = self._m_sigma2
        ev_a = -rss_a / (2.0 * sigma2) - 0.5 * math.log(s_aa)
        ev_b = -rss_b / (2.0 * sigma2)
        if curv_b > 0.0:
            ev_b -= 0.5 * math.log(curv_b)
        else:
            ev_b -= 0.5 * math.log(s_aa)
        ratio_a = d_a
        ratio_b = d_b
        # The ramp is read off at the newest sample that carried a short's signal: at a
        # standstill (no current) nothing is learnt, and extrapolating the growth would not do.
        tau_now = self._t_signal - (self._m_t0 or 0.0)
        if c.max_ratio_rate > 0.0 and tau_now > 0.0 and self._m_n >= 4:
            # Ramp term of the Laplace evidence: the rate's Gaussian width against its prior.
            occam = 0.5 * math.log(2.0 * math.pi * sigma2) - math.log(2.0 * c.max_ratio_rate)
            ramp_a = self._ramp_fit_a(r_b, sigma2, occam)
            if ramp_a is not None and ramp_a[0] > ev_a:
                ev_a = ramp_a[0]
                ratio_a = self._clamp(ramp_a[1] + ramp_a[2] * tau_now)
            ramp_b = self._ramp_fit_b(r_b, k_b, d_b, sigma2, occam)
            if ramp_b is not None and ramp_b[0] > ev_b:
                ev_b = ramp_b[0]
                ratio_b = self._clamp(ramp_b[1] + ramp_b[2] * tau_now)
        log_odds = ev_a - ev_b
        self._log_odds = log_odds
        self._ratio_a = ratio_a
        self._ratio_b = ratio_b
        if log_odds >= 0.0:
            self._model = ShortModel.A
            self._ratio = ratio_a
        else:
            self._model = ShortModel.B
            self._ratio = ratio_b

    def _clamp(self, d: float) -> float:
        d_max = self.config.max_ratio
        return 0.0 if d < 0.0 else (d_max if d > d_max else d)

    def _ramp_fit_a(
        self, r_b: float, sigma2: float, occam: float
    ) -> tuple[float, float, float] | None:
        """Model A with ``delta = d0 + d1 tau``: (log-evidence, d0, d1), or None if singular."""
        m = self._mom
        r2 = r_b * r_b
        h00 = r2 * m[6]
        h01 = r2 * m[7]
        h11 = r2 * m[8]
        b0 = r_b * m[1]
        b1 = r_b * m[2]
        det = h00 * h11 - h01 * h01
        if h00 <= 0.0 or det <= 1e-12 * h00 * h11:
            return None
        d0 = (-b0 * h11 + b1 * h01) / det
        d1 = (-b1 * h00 + b0 * h01) / det
        rss = m[0] + 2.0 * (d0 * b0 + d1 * b1) + d0 * d0 * h00 + 2.0 * d0 * d1 * h01 + d1 * d1 * h11
        ev = -rss / (2.0 * sigma2) - 0.5 * math.log(h00) - 0.5 * math.log(det / h00) + occam
        return ev, d0, d1

    def _ramp_fit_b(
        self, r_b: float, k_b: float, d_start: float, sigma2: float, occam: float
    ) -> tuple[float, float, float] | None:
        """Model B with ``delta = d0 + d1 tau`` (Gauss-Newton): (log-evidence, d0, d1)."""
        m = self._mom
        rk = r_b * k_b
        k2 = k_b * k_b
        r2 = r_b * r_b
        pe = [r_b * m[1] + 2.0 * k_b * m[3], r_b * m[2] + 2.0 * k_b * m[4]]
        ce = [k_b * m[3], k_b * m[4], k_b * m[5]]
        pp = [r2 * m[6 + k] + 4.0 * rk * m[9 + k] + 4.0 * k2 * m[13 + k] for k in range(3)]
        pc = [rk * m[9 + k] + 2.0 * k2 * m[13 + k] for k in range(4)]
        cc = [k2 * m[13 + k] for k in range(5)]

        def moment(mm: list[float], n: int, j: int, d0: float, d1: float) -> float:
            # sum of delta^n tau^j x y, delta = d0 + d1 tau (binomial expansion)
            if n == 0:
                return mm[j]
            if n == 1:
                return d0 * mm[j] + d1 * mm[j + 1]
            if n == 2:
                return d0 * d0 * mm[j] + 2.0 * d0 * d1 * mm[j + 1] + d1 * d1 * mm[j + 2]
            if n == 3:
                return (d0**3 * mm[j] + 3.0 * d0 * d0 * d1 * mm[j + 1]
                        + 3.0 * d0 * d1 * d1 * mm[j + 2] + d1**3 * mm[j + 3])
            return (d0**4 * mm[j] + 4.0 * d0**3 * d1 * mm[j + 1]
                    + 6.0 * d0 * d0 * d1 * d1 * mm[j + 2] + 4.0 * d0 * d1**3 * mm[j + 3]
                    + d1**4 * mm[j + 4])

        def rss(d0: float, d1: float) -> float:
            return (m[0] + 2.0 * moment(pe, 1, 0, d0, d1) - 2.0 * moment(ce, 2, 0, d0, d1)
                    + moment(pp, 2, 0, d0, d1) - 2.0 * moment(pc, 3, 0, d0, d1)
                    + moment(cc, 4, 0, d0, d1))

        def normal(d0: float, d1: float) -> tuple[float, float, float, float, float]:
            h = [moment(pp, 0, j, d0, d1) - 4.0 * moment(pc, 1, j, d0, d1)
                 + 4.0 * moment(cc, 2, j, d0, d1) for j in range(3)]
            g = [moment(pe, 0, j, d0, d1) + moment(pp, 1, j, d0, d1)
                 - 3.0 * moment(pc, 2, j, d0, d1) - 2.0 * moment(ce, 1, j, d0, d1)
                 + 2.0 * moment(cc, 3, j, d0, d1) for j in range(2)]
            return h[0], h[1], h[2], g[0], g[1]

        d0, d1 = d_start, 0.0
        cur = rss(d0, d1)
        for _ in range(8):
            h00, h01, h11, g0, g1 = normal(d0, d1)
            det = h00 * h11 - h01 * h01
            if h00 <= 0.0 or det <= 1e-12 * h00 * h11:
                return None
            s0 = (g0 * h11 - g1 * h01) / det
            s1 = (g1 * h00 - g0 * h01) / det
            lam = 1.0
            for _ in range(4):
                n0, n1 = d0 - lam * s0, d1 - lam * s1
                new = rss(n0, n1)
                if new <= cur:
                    break
                lam *= 0.5
            else:
                break
            d0, d1, cur = n0, n1, new
            if abs(lam * s0) < 1e-7 and abs(lam * s1) < 1e-7:
                break
        h00, h01, h11, _, _ = normal(d0, d1)
        det = h00 * h11 - h01 * h01
        if h00 <= 0.0 or det <= 1e-12 * h00 * h11:
            return None
        ev = -cur / (2.0 * sigma2) - 0.5 * math.log(h00) - 0.5 * math.log(det / h00) + occam
        return ev, d0, d1
