"""Model A or B, and the shorted fraction, from the samples since a change point.

The pure-Python step 5 of the detector, the test oracle of its compiled port in
:mod:`ground_station.detector_bank` (not used by the product). Once a sequential test rises,
:meth:`ChangeFit.place` puts the change point in the recent history by a GLR scan,
:meth:`ChangeFit.accumulate` keeps the moment sums of ``(e, I, w)`` from there on, and
:meth:`ChangeFit.classify` fits delta under each model (constant and growing) and weighs them
(a Laplace approximation with flat priors; the ramps' as wide in volts for either model).
The equations are in the detector's module
docstring. Pure: no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

from protocols.domain import ShortModel


class ChangeFit:
    """The fits since one change point; :meth:`clear` forgets it."""

    def __init__(self, max_ratio: float, max_ratio_rate: float) -> None:
        self.max_ratio = max_ratio
        self.max_ratio_rate = max_ratio_rate
        self.clear()

    def clear(self) -> None:
        self.n = 0
        self.mom = [0.0] * 18
        self.sigma2 = 0.0
        self.placed = False
        self.t0: float | None = None
        self.ratio_a: float | None = None
        self.ratio_b: float | None = None
        self.model: ShortModel | None = None
        self.ratio: float | None = None
        self.log_odds = 0.0

    def place(self, history: Iterable[tuple[float, float, float, float]], r_b: float, k_b: float,
              noise: float) -> None:
        """Place the change point in the recent history by a GLR scan, then seed the sums.

        For each candidate start ``j`` (newest first) and each signature ``g`` (A: ``-R I``,
        B: ``-(R I + 2 Ke w)``) the GLR of an unknown shift along ``g`` is
        ``(sum g e)^2 / sum g^2`` over the samples from ``j`` on (only shifts of a short's sign).
        The CUSUM's own estimate (its last zero) is pulled early by noise excursions, and a few
        healthy samples among the faulty ones would wreck the model comparison.
        """
        hist = list(history)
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
        self.n = 0
        self.mom = [0.0] * 18
        t0 = hist[start][0]
        self.t0 = t0
        for t, e, i_a, w in hist[start:]:
            self.accumulate(t - t0, e, i_a, w)
        self.sigma2 = noise
        self.placed = True

    def accumulate(self, tau: float, e: float, i_a: float, w: float) -> None:
        """Add one sample (``tau`` s after the change point) to the moment sums.

        ``_mom``: ``e e``; ``e I`` tau^0..1; ``e w`` tau^0..2; ``I I`` tau^0..2; ``I w``
        tau^0..3; ``w w`` tau^0..4 (what the constant and the ramp fits below need).
        """
        m = self.mom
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
        self.n += 1

    def classify(self, r_b: float, k_b: float, t_signal: float) -> None:
        """Least-squares delta under each model since the change point, and their log-odds.

        Each model is fitted twice: with a constant delta, and with a delta growing linearly
        from the change point (a short that develops). A ramp fitted with a constant delta
        leaves a residual that Model A's regressor ``R I`` absorbs better than Model B's (under
        Model B the current itself grows with delta), so without the ramp fit a developing
        Model B short reads as Model A. Each model's evidence is the better of its two fits
        (Laplace, flat priors: delta on [0, max_ratio], its rate on +-``max_ratio_rate``, the
        ramps' scaled to be as wide in volts for either model; a ramp whose rate comes out
        negative is not taken); the ratio is the chosen fit's delta at the newest sample.
        """
        if self.n < 2:
            return
        m = self.mom
        s_rr = m[0]
        s_ra = r_b * m[1]
        s_rc = k_b * m[3]
        s_aa = r_b * r_b * m[6]
        s_ac = r_b * k_b * m[9]
        s_cc = k_b * k_b * m[13]
        if s_aa <= 0.0:
            return
        d_max = self.max_ratio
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
        sigma2 = self.sigma2
        ev_a = -rss_a / (2.0 * sigma2) - 0.5 * math.log(s_aa)
        # The ramps' priors are as wide in the voltage they explain for either model: Model B's
        # signature is larger per unit of delta (R I + 2 Ke w against R I), and with priors
        # uniform in delta its ramp's two parameters cost it ln(s_pp / s_aa), 3.5 nats at Table I's
        # usual operating points, more than the margin: at one operating point (where both fit)
        # a Model B short ramping over 2 s was named A on the prior alone. The steps keep
        # theirs (half that, below the margin; with it scaled too, an abrupt Model A 10 % short
        # waited for the torque balance: median 297 -> 812 ms). A ramp that falls is no short
        # growing (a contact that comes and goes misfits it): not taken.
        log_scale2 = math.log(s_pp) - math.log(s_aa) if s_pp > 0.0 else 0.0
        ev_b = -rss_b / (2.0 * sigma2)
        if curv_b > 0.0:
            ev_b -= 0.5 * math.log(curv_b)
        else:
            ev_b -= 0.5 * math.log(s_aa)
        ratio_a = d_a
        ratio_b = d_b
        # The ramp is read off at the newest sample that carried a short's signal: at a
        # standstill (no current) nothing is learnt, and extrapolating the growth would not do.
        tau_now = t_signal - (self.t0 or 0.0)
        if self.max_ratio_rate > 0.0 and tau_now > 0.0 and self.n >= 4:
            # Ramp term of the Laplace evidence: the rate's Gaussian width against its prior.
            occam = 0.5 * math.log(2.0 * math.pi * sigma2) - math.log(2.0 * self.max_ratio_rate)
            ramp_a = self._ramp_fit_a(r_b, sigma2, occam)
            if ramp_a is not None and ramp_a[2] >= 0.0 and ramp_a[0] > ev_a:
                ev_a = ramp_a[0]
                ratio_a = self._clamp(ramp_a[1] + ramp_a[2] * tau_now)
            ramp_b = self._ramp_fit_b(r_b, k_b, d_b, sigma2, occam)
            if (ramp_b is not None and ramp_b[2] >= 0.0
                    and ramp_b[0] + log_scale2 > ev_b):
                ev_b = ramp_b[0] + log_scale2
                ratio_b = self._clamp(ramp_b[1] + ramp_b[2] * tau_now)
        log_odds = ev_a - ev_b
        self.log_odds = log_odds
        self.ratio_a = ratio_a
        self.ratio_b = ratio_b
        if log_odds >= 0.0:
            self.model = ShortModel.A
            self.ratio = ratio_a
        else:
            self.model = ShortModel.B
            self.ratio = ratio_b

    def _clamp(self, d: float) -> float:
        d_max = self.max_ratio
        return 0.0 if d < 0.0 else (d_max if d > d_max else d)

    def _ramp_fit_a(
        self, r_b: float, sigma2: float, occam: float
    ) -> tuple[float, float, float] | None:
        """Model A with ``delta = d0 + d1 tau``: (log-evidence, d0, d1), or None if singular."""
        m = self.mom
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
        m = self.mom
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
