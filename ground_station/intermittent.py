"""Shorts that come and go: which samples are shorted, how often, and delta while shorted.

A cracked turn makes and breaks contact. Averaged over time, such a short looks like a small
steady one (its delta times the fraction of the time it is shorted), and a detector that only
averages reports the wrong size. :class:`IntermittencyTracker` looks at each sample of an open
short-circuit episode against the healthy baseline the sequential test froze: a sample whose
parity residual lies ``on_sigma`` sigmas on the short's side is shorted. Runs of at least
``debounce`` samples make the on/off sequence; a short that has switched off and on again
``min_cycles`` times, with a duty cycle below ``max_duty``, is ``intermittent``, and its delta is
fitted on the shorted samples alone (Model A: residual ``-delta R I``; Model B:
``-(delta (R I + 2 Ke w) - delta^2 Ke w)``, eq. 6 expanded, a few fixed-point steps).

Pure: no I/O, telemetry time only.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from protocols.domain import ShortModel

#: A lag-one correlation of the residual's noise at or below this says its speed is an
#: encoder's count difference (about -0.5; uncorrelated noise learns a few hundredths either
#: side of zero).
_TELESCOPING_RHO = -0.25


@dataclass(frozen=True)
class IntermittencyConfig:
    """When a short counts as intermittent."""

    on_sigma: float = 3.0
    debounce: int = 2
    min_cycles: int = 2
    max_duty: float = 0.9
    min_samples: int = 20
    #: The shorted samples' mean residual must lie this many sigmas out.
    separation_sigma: float = 4.5
    #: A sample counts as "off" only where the short seen so far would lie this many sigmas
    #: beyond ``on_sigma`` (it would have been seen as shorted).
    off_margin_sigma: float = 1.5
    #: Where the noise telescopes (an encoder), each sample is judged by the mean residual of
    #: the latest this many samples of the episode (itself included), against that mean's own
    #: sigma (see :meth:`IntermittencyTracker.update`); 1 judges every sample alone.
    smooth_samples: int = 3

    def __post_init__(self) -> None:
        if self.smooth_samples < 1:
            raise ValueError("smooth_samples must be >= 1")


class IntermittencyTracker:
    """One wheel's on/off record during an open short-circuit episode; see the module docs."""

    def __init__(self, config: IntermittencyConfig | None = None) -> None:
        self.config = config or IntermittencyConfig()
        self.reset()

    def reset(self) -> None:
        self.samples = 0
        self.shorted = 0
        self.cycles = 0  # completed off -> on switches after the first contact
        self.last_on_t_s = -math.inf
        #: When the short last switched off in this episode (the first sample of that off
        #: run, debounced), or None while it has not.
        self.last_off_t_s: float | None = None
        self._run_t_s = -math.inf  # the current run's first sample
        self._state: bool | None = None  # debounced
        self._run_state: bool | None = None
        self._run = 0
        # Moment sums over shorted samples: e a, a a (a = R I); e p, p p, e c, p c, c c.
        self._ea = self._aa = self._ep = self._pp = self._ec = self._pc = self._cc = 0.0
        self._ee = self._ss = 0.0
        self._on_z = self._off_z = 0.0  # sums of the smoothed residual / its sigma
        self._recent: deque[float] = deque(maxlen=self.config.smooth_samples)
        self._recent_t_s = -math.inf  # the latest sample's time and step
        self._recent_step_s = math.inf

    def update(self, t_s: float, residual_v: float, sigma_v: float, current_a: float,
               speed_rad_s: float, resistance_ohm: float, emf_v_s_rad: float, *,
               noise_v: float | None = None, noise_rho: float = 0.0,
               baseline_frozen: bool = True) -> None:
        """One sample of the episode: residual and its sigma against the frozen baseline.

        Where the noise's lag-one correlation ``noise_rho`` is -0.25 or below (an encoder's
        count difference: its errors telescope, and the sum of ``n`` such speeds errs by two
        readings' worth), the sample is judged by the mean of the latest ``smooth_samples``
        residuals, against that mean's own sigma: the part of ``sigma_v`` that is not noise
        (the baseline's own uncertainty, common to neighbouring samples) whole, the noise part
        ``noise_v`` (without it, none of it) divided by what the correlation allows, down to
        ``n^2`` at -0.5. A 24 V motor's Model A 25 % short at 1 A lay 2.6 noise sigmas out per
        sample, and its contacts were never told from its breaks: reported as a steady 11 %
        short. Other noise gains no more than ``n`` by a mean, and each sample is judged alone:
        with that gain a growing short's samples held open by the parameter estimate, against
        a baseline that had followed the short, were counted as breaks (a growing Model B
        short was flagged intermittent at delta 0.012).

        ``baseline_frozen``: whether the sequential test holds its baseline (its statistic at
        or above the gate). Where it does not, samples judged by means are no break.
        """
        c = self.config
        recent = self._recent
        # The mean is of consecutive samples: a count difference's errors telescope only
        # between neighbours, so a step half again as long as the one before (a lost frame,
        # a gap, samples the episode did not see) starts it again.
        step = t_s - self._recent_t_s
        if not step <= 1.5 * self._recent_step_s:
            recent.clear()
        self._recent_step_s = step if step > 0.0 else self._recent_step_s
        self._recent_t_s = t_s
        recent.append(residual_v)
        n = len(recent)
        smoothed = n > 1 and noise_rho <= _TELESCOPING_RHO
        if smoothed:
            rho = max(noise_rho, -0.5)
            gain = max((1.0 + 2.0 * rho * (n - 1) / n) / n, 1.0 / (n * n))
            var = sigma_v * sigma_v
            noise2 = 0.0 if noise_v is None else min(noise_v * noise_v, var)
            judged_v = sum(recent) / n
            judged_sigma_v = math.sqrt(var - noise2 + noise2 * gain)
        else:
            judged_v, judged_sigma_v = residual_v, sigma_v
        a = resistance_ohm * current_a
        cw = emf_v_s_rad * speed_rad_s
        # (The short's side of zero is taken as below it, where a driving motor's short lies.
        # Where Model A meets a reversed current, braking or a turn's inner wheels, its
        # residual lies above; judging that side by the model the contacts fit was tried, and a
        # slowly growing Model B short that they fitted as A then had its excursions above
        # zero taken for contacts and was flagged intermittent.)
        z_sample = -residual_v / sigma_v if sigma_v > 0.0 else 0.0
        z_mean = -judged_v / judged_sigma_v if judged_sigma_v > 0.0 else 0.0
        # Shorted: the sample alone says so, or the mean says so and the sample lies a sigma of
        # its own out.
        on = z_sample > c.on_sigma or (z_mean > c.on_sigma and z_sample > 1.0)
        if not on:
            if self.shorted < 2 or self._aa <= 0.0:
                return  # before the first contacts nothing tells what "off" would look like
            if smoothed and (z_mean < -c.on_sigma or z_mean > 0.5 * c.on_sigma
                             or not baseline_frozen):
                # Judged by means, a sample is a break only where its mean lies within half the
                # threshold of zero, and while the test holds its baseline; otherwise neither:
                # - far on the other side of zero lies a Model A short meeting a reversed
                #   current (braking, a turn's inner wheels), and the means' smaller sigma
                #   counted such samples as breaks of a growing short (flagged intermittent by
                #   turns);
                # - between, the mean of a contact's last samples still says shorted a sample
                #   or two after the contact broke, and a steady short near the threshold
                #   would flicker off on every sample the noise lifts (a Model A 20 % short at
                #   0.5 A, its means at the threshold, was flagged intermittent);
                # - a growing short's bursts of the test, each against a baseline that had
                #   followed the short so far, fall back to zero between them (a Model A short
                #   growing at 0.5 %/s on an encoder rover was flagged intermittent by turns).
                # (Judged alone, such samples are counted off as they always were: the rover
                # twin's intermittent A 30 %, duty 0.5, then reads 0.2-0.8, and without those
                # of its brakings 0.84, as the duty's count of shorted samples, at 3 sigma,
                # outnumbers that of breaks, at 4.5; the separation test below tells a flicker
                # from breaks.)
                return
            # Not shorted, or shorted where the short cannot show (little current, a stop):
            # a sample counts as "off" only where the short seen so far would stand out, as the
            # model its shorted samples fit would show it here (both, while they cannot tell:
            # the smaller). Model A's size alone, for a Model B 5 % short, said it should stand
            # out at low speed where it does not, and a steady short was flagged intermittent
            # for 9 s.
            model = self.choose()
            expected: float | None = None
            if model is not ShortModel.B:
                expected = abs(self._ea / self._aa * a)  # Model A: delta R I
            if model is not ShortModel.A:
                d_b = self.ratio(ShortModel.B)
                if d_b is not None:
                    e_b = abs(d_b * (a + 2.0 * cw) - d_b * d_b * cw)
                    expected = e_b if expected is None else min(expected, e_b)
            if expected is None or expected < (c.on_sigma + c.off_margin_sigma) * judged_sigma_v:
                return
        self.samples += 1
        # (z sums with the short's side negative, as the separation test reads them)
        if not on:
            self._off_z -= z_mean
        else:
            self._on_z -= z_mean
        if on:
            self.last_on_t_s = t_s
            self.shorted += 1
            p = a + 2.0 * cw
            self._ee += residual_v * residual_v
            self._ss += sigma_v * sigma_v
            self._ea += residual_v * a
            self._aa += a * a
            self._ep += residual_v * p
            self._pp += p * p
            self._ec += residual_v * cw
            self._pc += p * cw
            self._cc += cw * cw
        if on == self._run_state:
            self._run += 1
        else:
            self._run_state, self._run, self._run_t_s = on, 1, t_s
        if self._run >= c.debounce and self._state is not on:
            if on and self._state is False:
                self.cycles += 1
            elif not on and self._state is True:
                self.last_off_t_s = self._run_t_s
            self._state = on

    @property
    def duty(self) -> float | None:
        """Fraction of the episode's samples that were shorted, or None before any."""
        return self.shorted / self.samples if self.samples else None

    @property
    def intermittent(self) -> bool:
        c = self.config
        duty = self.duty
        if not (self.samples >= c.min_samples and self.cycles >= c.min_cycles
                and duty is not None and 0.0 < duty <= c.max_duty):
            return False
        # Two clearly separate states: shorted samples far out, the others near healthy. A
        # steady or growing short near the threshold flickers across it and is not that.
        off = self.samples - self.shorted
        mean_on = self._on_z / self.shorted
        mean_off = self._off_z / off if off else 0.0
        return mean_on <= -c.separation_sigma and mean_off >= -c.on_sigma / 2.0

    def choose(self, max_ratio: float = 0.95, margin: float = 2.0) -> ShortModel | None:
        """The model the shorted samples fit better, or None while they cannot tell.

        A residual that would need ``delta > max_ratio`` under Model A (``|shift_A| <= R I``) is
        Model B whatever else; otherwise the residual sums of squares of the two fits are
        compared in units of the samples' own variance.
        """
        d_a = -self._ea / self._aa if self._aa > 0.0 else None
        d_b = self.ratio(ShortModel.B)
        if d_a is None or d_b is None or self.shorted < 2:
            return None
        if d_a > max_ratio:
            return ShortModel.B
        rss_a = self._ee + 2.0 * d_a * self._ea + d_a * d_a * self._aa
        # Model B: e ~ -(d p - d^2 c)  ->  rss = sum (e + d p - d^2 c)^2, from the moment sums
        # that the fit keeps (the quartic term needs sum c^2 only).
        rss_b = (self._ee + 2.0 * d_b * self._ep - 2.0 * d_b * d_b * self._ec
                 + d_b * d_b * self._pp - 2.0 * d_b ** 3 * self._pc + d_b ** 4 * self._cc)
        var = self._ss / self.shorted
        if var <= 0.0:
            return None
        log_odds = (rss_b - rss_a) / (2.0 * var)
        if log_odds >= margin:
            return ShortModel.A
        if log_odds <= -margin:
            return ShortModel.B
        return None

    def ratio(self, model: ShortModel) -> float | None:
        """Delta while shorted under ``model`` (least squares on the shorted samples)."""
        if model is ShortModel.A:
            return -self._ea / self._aa if self._aa > 0.0 else None
        if self._pp <= 0.0:
            return None
        d = -self._ep / self._pp
        for _ in range(4):
            den = self._pp - 2.0 * d * self._pc + d * d * self._cc
            if den <= 0.0:
                break
            d = -(self._ep - d * self._ec) / den
        return d
