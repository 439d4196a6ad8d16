"""The pure-Python per-wheel detector, kept as the test oracle of the compiled kernel.

This is the detector as it was written first, one sample at a time in Python floats
(:mod:`ground_station.detector` explains the method). :mod:`ground_station.detector_bank`
transliterates it into one numba kernel over arrays of channels; the tests compare the two bit
for bit (``test_detector_bank.py``). It is not used by the product.
"""

from __future__ import annotations

import math
from collections import deque

from reference_model_choice import ChangeFit

from ground_station.detector import DetectorConfig, WheelStatus, WheelVerdict
from ground_station.errors import ConfigError


class ReferenceDetector:
    """Short-circuit detector of one wheel, fed one telemetry sample at a time.

    (The reference implementation of :class:`ground_station.detector.WheelDetector`.)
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
        self._fit = ChangeFit(c.max_ratio, c.max_ratio_rate)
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
        self._moving_s = 0.0
        self._q_w = math.inf
        self._w_repeated = False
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
        self._b_kw = self._b_ki = 0.0

    def _clear_sums(self) -> None:
        self._fit.clear()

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
        if self._last_frame is not None:
            d_w = abs(speed_rad_s - self._last_frame[2])
            if d_w != 0.0 and d_w < self._q_w:
                self._q_w = d_w
            elif d_w == 0.0 and abs(speed_rad_s) >= (self.config.excitation_speed_rel
                                                     * self.config.motor.no_load_speed_rad_s):
                self._w_repeated = True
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
        self._learn_noise(e, e_c, dt, xpx, noise, lim, frozen)
        # 4. Sequential tests along the two fault signatures. The signatures use the smoothed
        # regressors of the *previous* samples: the innovation carries this sample's current and
        # speed noise (-R n_I - Ke n_w), and a signature built from the same noisy values would
        # correlate with it and drift the tests upwards where the signal is small (standstill).
        i_s, w_s = self._i_smooth, self._w_smooth
        # (By that smoothed speed too: one encoder count of creep is no turning.)
        turning = abs(w_s) >= c.excitation_speed_rel * c.motor.no_load_speed_rad_s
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
                if self._fit.n:
                    self._clear_sums()
            else:
                fit = self._fit
                if fit.placed:
                    fit.accumulate(self._t_last - fit.t0, e, i_a, w)  # type: ignore[operator]
                elif stat >= c.suspect_fraction:
                    fit.place(self._history, r_b, k_b, noise)
                if fit.placed:
                    fit.classify(r_b, k_b, self._t_signal)
        # Smoothed regressors for the next sample's signatures (first order, smooth_tau_s).
        if self._i_smooth_n == 0 or dt > c.max_gap_s:
            self._i_smooth, self._w_smooth = i_a, w
        else:
            a_s = dt / (c.smooth_tau_s + dt)
            self._i_smooth += a_s * (i_a - self._i_smooth)
            self._w_smooth += a_s * (w - self._w_smooth)
        self._i_smooth_n += 1
        self._p00 = p00
        self._p11 = p11
        self._p22 = p22
        self._p01 = p01
        self._p02 = p02
        self._p12 = p12
        # 1b. Baseline measurement update (not while a test is raised), on block means.
        if not self._calibrating and (frozen or stat >= c.gate_fraction) or dt > c.max_gap_s:
            if self._b_n:
                self._clear_block()
        else:
            self._learn_baseline(voltage_v, i_a, w, r_b, k_b, noise)
        self._n += 1
        if self._calibrating and turning and dt <= c.max_gap_s:
            self._moving_s += dt
        if self._calibrating and (
            t_s - self._t_first >= c.calibration_s and self._n >= c.calibration_min_samples
            and self._moving_s >= c.calibration_s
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
            self._fit.model if suspect else None,
            self._fit.ratio if suspect else None,
            self._fit.log_odds if suspect else 0.0,
            math.sqrt(noise),
            self._theta_r,
            self._theta_k,
            self._fit.t0 if suspect else None,
            self._fit.ratio_a if suspect else None,
            self._fit.ratio_b if suspect else None,
            math.sqrt(self._noise_fast),
        )
        self._verdict = verdict
        return verdict

    def _learn_baseline(self, voltage_v: float, current_a: float, speed_rad_s: float,
                        r_b: float, k_b: float, noise: float) -> None:
        """Step 1b: add the sample to the block under way; a full block updates the baseline.

        Block means, also during the calibration: per-sample updates would read the sensors'
        own noise in the current as excitation (errors in variables), pull R towards zero and
        shrink its uncertainty, and the baseline then mispredicts when the operating point
        moves.
        """
        c = self.config
        if self._b_n == 0:
            self._b_t0 = self._t_last
        self._b_kw += self._b_n * speed_rad_s
        self._b_ki += self._b_n * current_a
        self._b_n += 1
        self._b_v += voltage_v
        self._b_i += current_a
        self._b_w += speed_rad_s
        if self._t_last - self._b_t0 < c.block_s or self._b_n < 3:
            return
        n_b = self._b_n
        bi = self._b_i / n_b
        bw = self._b_w / n_b
        be = self._b_v / n_b - r_b * bi - k_b * bw - self._theta_c
        # A quantised speed (an encoder's count difference over the last telemetry period)
        # lags by half a period, and the channels are not one instant: a block whose speed
        # or current changes reads biased by up to half a sample's change of Ke w and R I
        # (the block's least-squares slopes).
        timing = 0.0
        if (self._q_w >= c.quantised_speed_rel * c.motor.no_load_speed_rad_s
                and self._w_repeated):
            k_mid = 0.5 * (n_b - 1.0)
            k_ss = n_b * (n_b * n_b - 1.0) / 12.0
            lag_w = 0.5 * k_b * (self._b_kw - k_mid * self._b_w) / k_ss
            lag_i = 0.5 * r_b * (self._b_ki - k_mid * self._b_i) / k_ss
            timing = lag_w * lag_w + lag_i * lag_i
            # The speed's own lag is known (half a period): the block mean is corrected for it, and
            # its size, the lag's uncertainty, is kept as noise of the block. (An absurd speed
            # whose products overflow is left to the block as it was.)
            if math.isfinite(timing):
                be -= lag_w
            else:
                timing = 0.0
        self._clear_block()
        p00, p11, p22 = self._p00, self._p11, self._p22
        p01, p02, p12 = self._p01, self._p02, self._p12
        # A regressor within a sensor's offset of zero tells its parameter nothing: it still
        # predicts, but the block does not learn that parameter, and the prediction's
        # uncertainty counts as noise.
        m = c.motor
        unexcited = 0.0
        if abs(bi) < c.excitation_current_rel * m.rated_current_a:
            unexcited += bi * bi * p00
            bi = 0.0
        if abs(bw) < c.excitation_speed_rel * m.no_load_speed_rad_s:
            unexcited += bw * bw * p11
            bw = 0.0
        bx0 = p00 * bi + p01 * bw + p02
        bx1 = p01 * bi + p11 * bw + p12
        bx2 = p02 * bi + p12 * bw + p22
        b_var = noise / n_b + unexcited + timing + bi * bx0 + bw * bx1 + bx2
        b_lim = c.clip_sigma * math.sqrt(b_var)
        be = be if -b_lim < be < b_lim else (b_lim if be > 0 else -b_lim)
        k0 = bx0 / b_var
        k1 = bx1 / b_var
        k2 = bx2 / b_var
        self._theta_r = r_b + k0 * be
        self._theta_k = k_b + k1 * be
        self._theta_c += k2 * be
        self._p00 = p00 - k0 * bx0
        self._p01 = p01 - k0 * bx1
        self._p02 = p02 - k0 * bx2
        self._p11 = p11 - k1 * bx1
        self._p12 = p12 - k1 * bx2
        self._p22 = p22 - k2 * bx2

    def _learn_noise(self, e: float, e_c: float, dt: float, xpx: float, noise: float,
                     lim: float, frozen: bool) -> None:
        """Step 3: the parity noise, learnt online (never assumed).

        ``e`` the innovation, ``e_c`` it clipped at ``lim``; ``xpx`` the baseline's own share
        of its variance; ``noise`` the current noise estimate (V^2).
        """
        c = self.config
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
            if self._calibrating and self._n_noise >= 10 and level > 9.0 * self._noise_fast:
                # A short present while the baseline is learnt is a step, not noise: the
                # differences' estimate, which a step cannot inflate, bounds the level (a
                # 30 % short in the first second had made the noise 5 V and every test blind).
                level = 9.0 * self._noise_fast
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
