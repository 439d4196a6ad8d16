"""The motor's parameters, estimated continuously with their uncertainty, and judged against
the nominal motor.

Eq. 2 at telemetry rates (``L/R`` is 25 us, so ``L dI/dt`` is below the noise) is linear in
the parameters: ``V = R I + Ke w``. :class:`MotorEstimator` runs a Kalman filter over
``theta = [R_ref, Ke]`` with a random-walk process noise (a slow drift is followed) on block
means of the samples: block means keep the real, slow excitation of the drive (turns, speed
changes, stops) and average away the sensors' own noise, which in the regressors would
otherwise pull the estimates towards zero (errors in variables). With a winding temperature
``T`` the regressor is ``I (1 + alpha (T - T_ref))`` and ``R_ref`` is the resistance at the
reference temperature, so heat is compensated exactly; without one, ``R_ref`` is the resistance
at whatever temperature the winding has.

The filter starts at the nominal motor with a prior as wide as the healthy band, so before the
rover moves (no excitation) the estimate says nothing, and at one operating point only the
combination ``R I + Ke w`` is learnt: the covariance says so, and :func:`assess` then decides
nothing. L is not estimated: at 10-1000 Hz telemetry its term is a few millivolts at most.

:func:`assess` compares an estimate with the nominal band (:class:`protocols.motor.NominalMotor`):

* Model B lowers Ke by ``(2 delta - delta^2)``; Ke does not depend on temperature, so a Ke
  confidently below ``Ke0 (1 - tolerance)`` is a Model B short with
  ``delta = 1 - sqrt(Ke / Ke0)``.
* A short lowers R; heat raises it (+0.39 %/K for copper). A falling R is never heat, so only
  the low side of the band matters: with a temperature reading the band is the manufacturing
  tolerance around ``R0``; without one, its low end is the coldest winding the motor file's
  ambient range allows, and a verdict that rests on that bound says so. An R confidently below
  it, with Ke in its band, is a Model A short, ``delta = 1 - R / R0(T)``.

:class:`ResistanceDrift` compares a wheel with its own start against the rover's other wheels,
and :class:`FallFit` fits how it falls short of that start, block by block, to each model: it
names the model and sizes delta where the Kalman estimate lags a growing short and splits it
between R and Ke by its random walk's ratio.

Pure: no I/O; time is the telemetry's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ground_station.errors import ConfigError
from protocols.domain import ShortModel
from protocols.motor import TABLE_I, NominalMotor
from protocols.telemetry import frozen_slot_setters

_isfinite = math.isfinite  # a module name: MotorEstimator.update calls it 4 times a sample


@dataclass(frozen=True)
class EstimatorConfig:
    """Settings of :class:`MotorEstimator` (telemetry seconds)."""

    #: Length of the block means the filter learns from.
    block_s: float = 0.1
    block_min_samples: int = 3
    #: Random-walk rates of the parameters, relative to nominal per sqrt(s): a short growing at
    #: 0.1 %/s is followed with a lag of a few tenths of a percent.
    resistance_walk_rel: float = 0.003
    emf_walk_rel: float = 0.002
    #: Prior standard deviations relative to nominal (the healthy band is about +-2 sigma).
    prior_resistance_rel: float = 0.3
    prior_emf_rel: float = 0.15
    #: Sigmas by which an estimate must lie outside the band to count as a short.
    decide_sigma: float = 4.0
    #: A block is used only where a regressor's mean stands this many noise sigmas clear.
    excitation_sigma: float = 5.0
    #: Blocks whose innovation exceeds this many sigmas are not learnt from; this many in a
    #: row make the filter re-learn (the motor changed).
    outlier_sigma: float = 5.0
    relearn_after_outliers: int = 3
    #: Fraction of the per-sample parity variance a block mean keeps (model error).
    model_error_fraction: float = 0.02
    #: Smallest per-sample parity noise assumed (V), should the caller pass none.
    noise_floor_v: float = 0.005

    def __post_init__(self) -> None:
        for name in ("block_s", "resistance_walk_rel", "emf_walk_rel", "prior_resistance_rel",
                     "prior_emf_rel", "decide_sigma", "noise_floor_v", "model_error_fraction",
                     "excitation_sigma"):
            value = getattr(self, name)
            if not math.isfinite(value) or value <= 0:
                raise ConfigError(f"{name} must be a positive finite number, got {value!r}")
        if self.block_min_samples < 1:
            raise ConfigError("block_min_samples must be >= 1")


@dataclass(frozen=True, slots=True)
class ParameterEstimate:
    """R (at the reference temperature when ``temperature_known``) and Ke with 1-sigma and
    their correlation, as of telemetry time ``t_s``; ``blocks`` is how many block means fed it."""

    t_s: float
    resistance_ohm: float
    emf_constant_v_s_rad: float
    resistance_sigma_ohm: float
    emf_sigma_v_s_rad: float
    correlation: float
    temperature_known: bool
    blocks: int


@dataclass(frozen=True, slots=True)
class Assessment:
    """What the estimate says against the nominal motor.

    ``model`` is None while the motor is within its band or the estimate cannot tell;
    ``ratio`` / ``ratio_sigma`` the shorted fraction and its 1-sigma (tolerance included);
    ``z_resistance`` / ``z_emf``: how many sigmas the estimate lies below the band's low end
    (positive means below); ``ambient_bound``: the resistance verdict rests on the ambient
    range of the motor file (no temperature reading).
    """

    model: ShortModel | None
    ratio: float | None
    ratio_sigma: float | None
    z_resistance: float
    z_emf: float
    ambient_bound: bool
    #: The verdict compares the wheel with its own start against the rover's other wheels
    #: (:class:`ResistanceDrift`), not with the nominal band.
    relative: bool = False
    #: False when the model is only the likelier one: the data since the fall began do not
    #: yet tell A from B (one operating point). The alert is then raised but not confirmed
    #: on this verdict alone (the lifecycle's ``confirm_max_s`` still applies).
    decided: bool = True


# A ParameterEstimate and an Assessment or two are made at every block of every wheel, and a
# frozen dataclass's __init__ sets each field through object.__setattr__: built by their slot
# setters instead, the very same objects (equal, the same repr and hash) in about a third of
# the time (see protocols.telemetry.frozen_slot_setters).
_new_object = object.__new__
(_SET_EST_T, _SET_EST_R, _SET_EST_K, _SET_EST_SR, _SET_EST_SK, _SET_EST_CORR, _SET_EST_KNOWN,
 _SET_EST_BLOCKS) = frozen_slot_setters(ParameterEstimate)
(_SET_MODEL, _SET_RATIO, _SET_RATIO_SIGMA, _SET_Z_R, _SET_Z_K, _SET_AMBIENT, _SET_RELATIVE,
 _SET_DECIDED) = frozen_slot_setters(Assessment)


def _assessment(model: ShortModel | None, ratio: float | None, ratio_sigma: float | None,
                z_resistance: float, z_emf: float, ambient_bound: bool, relative: bool = False,
                decided: bool = True) -> Assessment:
    """``Assessment(...)`` with the same arguments, built by its slot setters."""
    a = _new_object(Assessment)
    _SET_MODEL(a, model)
    _SET_RATIO(a, ratio)
    _SET_RATIO_SIGMA(a, ratio_sigma)
    _SET_Z_R(a, z_resistance)
    _SET_Z_K(a, z_emf)
    _SET_AMBIENT(a, ambient_bound)
    _SET_RELATIVE(a, relative)
    _SET_DECIDED(a, decided)
    return a


def with_model_ratio(a: Assessment, model: ShortModel, ratio: float) -> Assessment:
    """``a`` with another model and shorted fraction (its sigma and the rest kept)."""
    return _assessment(model, ratio, a.ratio_sigma, a.z_resistance, a.z_emf,
                       a.ambient_bound, a.relative, a.decided)


def without_verdict(a: Assessment) -> Assessment:
    """``a`` without its model, ratio and ratio sigma: what an estimate that supports no
    verdict says (its z values and ambient bound kept)."""
    return _assessment(None, None, None, a.z_resistance, a.z_emf, a.ambient_bound)


class MotorEstimator:
    """Kalman filter over ``[R_ref, Ke]`` of one motor, fed one telemetry sample at a time."""

    def __init__(self, motor: NominalMotor = TABLE_I, config: EstimatorConfig | None = None
                 ) -> None:
        self.motor = motor
        self.config = config or EstimatorConfig()
        # The per-sample test of a block's end, from the (frozen) config once.
        self._block_end_s = self.config.block_s - 1e-9
        self._block_min_samples = self.config.block_min_samples
        self.reset()

    def reset(self) -> None:
        """Back to the prior (the nominal motor, as wide as its band)."""
        c, m = self.config, self.motor
        self._r = m.resistance_ohm
        self._k = m.emf_constant_v_s_rad
        self._cap_r = (c.prior_resistance_rel * m.resistance_ohm) ** 2
        self._cap_k = (c.prior_emf_rel * m.emf_constant_v_s_rad) ** 2
        self._prr, self._pkk, self._prk = self._cap_r, self._cap_k, 0.0
        self._t_last: float | None = None
        self._blocks = 0
        self._temperature_c: float | None = None
        self._var_i = self._var_w = 0.0  # per-sample sensor noise of I and w (running)
        # The smallest non-zero step seen between two samples of I and of w: a quantised
        # sensor's resolution (an ADC's bit, an encoder's count per telemetry period).
        self._q_i = self._q_w = math.inf
        self._outliers = 0
        self._noise_blocks = 0
        #: Blocks learnt since the last :meth:`widen` (or reset).
        self.blocks_since_widen = 0
        #: Mean current (A), speed (rad/s) and voltage (V) of the latest complete block, its
        #: mean's variance from the parity noise and model error (V^2), and the factor R has
        #: at the winding's temperature over R_ref (1.0 when no temperature is known).
        self.block_current_a = 0.0
        self.block_speed_rad_s = 0.0
        self.block_voltage_v = 0.0
        self.block_var_v2 = 0.0
        self.block_resistance_factor = 1.0
        # :attr:`estimate`, made when first asked for after the state it reports last moved
        # (at a block's end, a widen, a reset or a change of temperature knowledge).
        self._estimate: ParameterEstimate | None = None
        self._clear_block()

    def _clear_block(self) -> None:
        self._n = 0
        self._t0 = 0.0
        self._si = self._sw = self._sv = 0.0
        self._di = self._dw = 0.0  # sums of squared first differences (sensor noise)
        # The previous sample's current (None: none in this block) and speed.
        self._prev_i: float | None = None
        self._prev_w = 0.0

    def set_temperature(self, temperature_c: float | None) -> None:
        """The winding temperature (degC) from now on, or None when unknown."""
        if temperature_c is not None and not math.isfinite(temperature_c):
            return
        if (temperature_c is None) != (self._temperature_c is None):
            # R_ref changes meaning: the resistance learnt so far is at another temperature.
            self._prr = self._cap_r
            self._prk = 0.0
            self._estimate = None  # (the value itself is not in the estimate, only its presence)
        self._temperature_c = temperature_c

    def widen(self) -> None:
        """Forget the parameters' certainty (after an abrupt change): re-learn from here.

        The block under way is dropped too: a mean over samples from both sides of the change
        fits neither motor and, weighted by the wide uncertainty, would throw the estimate far
        off along the direction the drive does not excite.
        """
        self._prr, self._pkk, self._prk = self._cap_r, self._cap_k, 0.0
        self._estimate = None
        self.blocks_since_widen = 0
        self._clear_block()

    def update(self, t_s: float, current_a: float, speed_rad_s: float, voltage_v: float,
               noise_v: float | None = None) -> bool:
        """Add one sample; returns True when it completed a block and the estimate moved.

        ``noise_v`` is the parity's per-sample noise (e.g. the detector's online estimate).
        """
        if not (_isfinite(t_s) and _isfinite(current_a) and _isfinite(speed_rad_s)
                and _isfinite(voltage_v)):
            return False
        n = self._n
        if n == 0:
            self._t0 = t_s
        n += 1
        self._n = n
        self._si += current_a
        self._sw += speed_rad_s
        self._sv += voltage_v
        prev_i = self._prev_i
        if prev_i is not None:
            d_i = current_a - prev_i
            d_w = speed_rad_s - self._prev_w
            self._di += d_i * d_i
            self._dw += d_w * d_w
            if d_i != 0.0 and abs(d_i) < self._q_i:
                self._q_i = abs(d_i)
            if d_w != 0.0 and abs(d_w) < self._q_w:
                self._q_w = abs(d_w)
        self._prev_i = current_a
        self._prev_w = speed_rad_s
        if t_s - self._t0 < self._block_end_s or n < self._block_min_samples:
            return False
        c = self.config
        self._estimate = None  # the block's end moves the clock and the covariance at least
        i_m, w_m, v_m = self._si / n, self._sw / n, self._sv / n
        self.block_current_a = i_m
        self.block_speed_rad_s = w_m
        self.block_voltage_v = v_m
        # Noise variances of the block means of I and w, from first differences (a smooth
        # signal barely moves from one sample to the next; white noise doubles its variance).
        # A transient inside a block (a step of current) also moves the differences: each
        # block's reading may raise the running level by at most a factor, so a transient
        # cannot pose as noise (and over-correct below).
        if n > 1:
            blk_i = self._di / (2.0 * (n - 1))
            blk_w = self._dw / (2.0 * (n - 1))
            if self._noise_blocks == 0:
                self._var_i, self._var_w = blk_i, blk_w
            else:
                a = 1.0 / min(self._noise_blocks + 1, 50)
                self._var_i += a * (min(blk_i, 4.0 * self._var_i) - self._var_i)
                self._var_w += a * (min(blk_w, 4.0 * self._var_w) - self._var_w)
            self._noise_blocks += 1
        var_i = self._var_i / n
        var_w = self._var_w / n
        # A quantised sensor whose reading does not move (a standstill, a steady current) has
        # zero differences, yet its mean is uncertain by its resolution: the same rounding
        # on every sample, which no block length averages away (q^2 / 12).
        q_i, q_w = self._q_i, self._q_w
        if q_i < math.inf and var_i < q_i * q_i / 12.0:
            var_i = q_i * q_i / 12.0
        if q_w < math.inf and var_w < q_w * q_w / 12.0:
            var_w = q_w * q_w / 12.0
        self._clear_block()
        self._predict(t_s)
        # Errors in variables: a regressor whose mean is mostly sensor noise would only pull
        # its parameter towards zero. A block where both are is skipped (a standstill); where
        # one is, the block tells the other parameter alone, its own term counted as noise of
        # the block (a rover held on a slope draws current at zero speed, and its encoder's
        # odd count of creep had pulled Ke to half its value: a false Model B 31 %).
        z2 = c.excitation_sigma * c.excitation_sigma
        excited_i = i_m * i_m > z2 * var_i
        excited_w = w_m * w_m > z2 * var_w
        if not (excited_i or excited_w):
            return False
        sigma_v = max(noise_v if noise_v is not None and math.isfinite(noise_v) else 0.0,
                      c.noise_floor_v)
        f = 1.0 if self._temperature_c is None else self.motor.resistance_factor(
            self._temperature_c)
        # (The block's means and this variance stay as read for the fall fit, which weighs the
        # blocks against the wheel's start in its own way.)
        self.block_var_v2 = var_v = sigma_v * sigma_v * (1.0 / n + c.model_error_fraction)
        if not excited_i:
            var_v += (self._r * f) ** 2 * (i_m * i_m + var_i)
            i_m = 0.0
        if not excited_w:
            var_v += self._k * self._k * (w_m * w_m + var_w)
            w_m = 0.0
        x0, x1 = i_m * f, w_m
        self.block_resistance_factor = f
        e = v_m - self._r * x0 - self._k * x1
        px0 = self._prr * x0 + self._prk * x1
        px1 = self._prk * x0 + self._pkk * x1
        # A block mean also carries what the quasi-static relation misses (transients,
        # quantisation), which does not average away: a part of the per-sample variance is
        # kept whatever the block length (with 1/n alone the filter was over-confident).
        s = var_v + x0 * px0 + x1 * px1
        if e * e > c.outlier_sigma * c.outlier_sigma * s:
            # A block the filter cannot explain (a short that switched inside it, a step):
            # not learnt from. Several in a row mean the motor changed: re-learn it.
            self._outliers += 1
            if self._outliers >= c.relearn_after_outliers:
                self.widen()
            return False
        self._outliers = 0
        k0, k1 = px0 / s, px1 / s
        # No bias compensation from the differences' variance: in a closed loop the current
        # and speed move from sample to sample for real (speed loop, rough ground), and taking
        # that for noise over-corrected the estimates wildly. The excitation gate above keeps
        # the blocks where errors in variables would matter out instead.
        self._r += k0 * e
        self._k += k1 * e
        self._prr -= k0 * px0
        self._prk -= k0 * px1
        self._pkk -= k1 * px1
        self._blocks += 1
        self.blocks_since_widen += 1
        return True

    def _predict(self, t_s: float) -> None:
        c, m = self.config, self.motor
        if self._t_last is not None and t_s > self._t_last:
            dt = t_s - self._t_last
            self._prr += (c.resistance_walk_rel * m.resistance_ohm) ** 2 * dt
            self._pkk += (c.emf_walk_rel * m.emf_constant_v_s_rad) ** 2 * dt
            # Never more uncertain than the prior (a long standstill).
            if self._prr > self._cap_r:
                self._prk *= math.sqrt(self._cap_r / self._prr)
                self._prr = self._cap_r
            if self._pkk > self._cap_k:
                self._prk *= math.sqrt(self._cap_k / self._pkk)
                self._pkk = self._cap_k
        if self._t_last is None or t_s > self._t_last:
            self._t_last = t_s

    @property
    def estimate(self) -> ParameterEstimate:
        """The current estimate (one object until the state it reports moves)."""
        est = self._estimate
        if est is not None:
            return est
        sr = math.sqrt(max(self._prr, 0.0))
        sk = math.sqrt(max(self._pkk, 0.0))
        corr = self._prk / (sr * sk) if sr > 0 and sk > 0 else 0.0
        # ParameterEstimate(t_s, resistance_ohm, emf_constant_v_s_rad, resistance_sigma_ohm,
        # emf_sigma_v_s_rad, correlation, temperature_known, blocks), by its slot setters.
        est = self._estimate = _new_object(ParameterEstimate)
        _SET_EST_T(est, self._t_last if self._t_last is not None else math.nan)
        _SET_EST_R(est, self._r)
        _SET_EST_K(est, self._k)
        _SET_EST_SR(est, sr)
        _SET_EST_SK(est, sk)
        _SET_EST_CORR(est, corr)
        _SET_EST_KNOWN(est, self._temperature_c is not None)
        _SET_EST_BLOCKS(est, self._blocks)
        return est


def assess(est: ParameterEstimate, motor: NominalMotor = TABLE_I,
           decide_sigma: float = 4.0, max_ratio: float = 0.95,
           peer_resistance_ohm: float | None = None) -> Assessment:
    """Judge ``est`` against the nominal band of ``motor``; see the module docstring.

    ``peer_resistance_ohm``: the healthy resistance of the same rover's other motors (they
    share the ambient), used as the reference of a Model A delta when no temperature is known.
    """
    tol = motor.tolerance_rel
    k0 = motor.emf_constant_v_s_rad
    k_lo = k0 * (1.0 - tol)
    if est.temperature_known:
        r_ref = motor.resistance_ohm
        r_lo = r_ref * (1.0 - tol)
    else:
        # The winding's temperature is unknown: the other motors of the rover are the best
        # reference of a healthy R now, else the nominal R at the reference temperature.
        r_ref = peer_resistance_ohm if peer_resistance_ohm else motor.resistance_ohm
        r_lo = motor.resistance_band_ohm()[0]
    sk = max(est.emf_sigma_v_s_rad, 1e-12)
    sr = max(est.resistance_sigma_ohm, 1e-12)
    if (est.resistance_ohm <= 0.0 or est.emf_constant_v_s_rad <= 0.0
            or est.emf_constant_v_s_rad > k0 * (1.0 + tol) + decide_sigma * sk):
        # No short raises Ke, and no motor has R <= 0: the data do not fit eq. 2 with constant
        # parameters (a short that comes and goes, a sensor fault). No verdict from this.
        return _assessment(None, None, None, 0.0, 0.0, not est.temperature_known)
    z_k = (k_lo - est.emf_constant_v_s_rad) / sk
    z_r = (r_lo - est.resistance_ohm) / sr
    ambient = not est.temperature_known
    if z_k >= decide_sigma:
        ratio = 1.0 - math.sqrt(max(est.emf_constant_v_s_rad, 0.0) / k0)
        # d delta / d Ke = -1 / (2 sqrt(Ke Ke0)); the tolerance adds about tol / 2 in delta.
        s_d = math.hypot(sk / (2.0 * math.sqrt(max(est.emf_constant_v_s_rad * k0, 1e-12))),
                         0.5 * tol)
        return _assessment(ShortModel.B, min(max(ratio, 0.0), max_ratio), s_d, z_r, z_k, False)
    if z_r >= decide_sigma and z_k <= -2.0:  # R below its band, Ke confidently in it
        ratio = 1.0 - est.resistance_ohm / r_ref
        s_d = math.hypot(sr / r_ref, tol)
        return _assessment(ShortModel.A, min(max(ratio, 0.0), max_ratio), s_d, z_r, z_k,
                           ambient)
    return _assessment(None, None, None, z_r, z_k, ambient)


@dataclass(frozen=True)
class DriftConfig:
    """Settings of :class:`ResistanceDrift` (telemetry seconds)."""

    #: Blocks averaged into the wheel's reference ratio to its peers, once the ratio's own
    #: 1-sigma is below ``reference_sigma_rel``.
    reference_blocks: int = 20
    reference_sigma_rel: float = 0.01
    #: How far R may read low for reasons other than a short and heat, relative (model
    #: error; the estimates' wander with the operating point is about +-1 % on healthy
    #: drives, mostly along the R-Ke direction the test below does not look along).
    floor_rel: float = 0.01
    #: How far Ke may read low without a short, relative (the estimate's wander along the
    #: direction the drive excites; Ke itself does not move with temperature).
    emf_floor_rel: float = 0.005
    #: Time constant of the squared current whose peak bounds how hot a winding can have
    #: been (s): a first-order lag from zero, faster than a small motor's winding (tens of
    #: seconds), so its peak overstates the rise rather than misses it.
    heat_tau_s: float = 10.0
    #: How much the resistive share ``r I / (r I + 2 Ke w)`` of a Model B signature must have
    #: varied over the blocks since the wheel began to fall short of its start before the
    #: comparison names a model: at one operating point only ``R I + Ke w`` is observed, and
    #: the estimate's split of a fall between R and Ke is then its random walk's, not the
    #: data's (a Model A ramp at 1-2 %/s on a steady drive was named B with delta 0.02).
    excitation_min: float = 0.03
    #: The fall has begun once the test's z exceeds this (and ended when it drops below 0).
    fall_sigma: float = 2.0
    #: The most a point's own uncertainty may amount to, in units of delta, for its fall to
    #: count as how far R has fallen (``last_ratio``): the estimate's 1-sigma, Ke's wander and
    #: ``point_floor_rel``, in quadrature, over ``r_h I`` (so no point below
    #: ``point_floor_rel / point_sigma_max`` of the rated current tells it: 0.32 A for
    #: Table I). Near zero current that grows without bound (a braking wheel's 0.03 A read
    #: a healthy motor's Ke wander as a fall of 0.79, and an abrupt Model B 10 % short right
    #: after it was taken for a ramp and reported at 0.036).
    point_sigma_max: float = 0.05
    #: A voltage error that does not scale with the current (a brush drop, a bridge's dead
    #: time), relative to ``R * rated current``: it flips with the current's sign, so a
    #: healthy wheel braking at 0.22 A read as 9 % fallen and driving at 0.16 A as 11 % risen.
    point_floor_rel: float = 0.01


class ResistanceDrift:
    """A wheel's resistance against the rover's other wheels, against where it started.

    The absolute band cannot tell a Model A short below about 22 % from a cold winding when no
    temperature is known (the ambient range is wide). The wheels of one rover share the
    ambient, though, so ``q = R / median(R of the others)`` does not move with the weather,
    and its manufacturing spread is learnt once (``reference``, with the wheel's Ke then). What
    can still lower ``q`` without a short is this winding cooling, or the others heating, after
    the reference was learnt: by at most the copper coefficient times the largest rise the
    rover's load implies (``max_winding_rise_k * (I / I_rated)^2`` at the peak of the smoothed
    ``I^2`` of any wheel seen so far; a rover that was bogged down before the monitor started
    is not covered). With a temperature reading R is compensated and only the floor remains.
    :meth:`judge` tests the voltage the wheel falls short of its reference at the present
    operating point, and names the model from how R and Ke fell; a short already there when
    the reference was learnt is seen only if ``q`` lies below any healthy pair of motors.
    """

    def __init__(self, motor: NominalMotor = TABLE_I, config: DriftConfig | None = None) -> None:
        self.motor = motor
        self.config = config or DriftConfig()
        self.reference: float | None = None
        self.reference_sigma = 0.0
        #: How far R has fallen (Model A's delta) as the latest judgement at an operating point
        #: that tells it (``DriftConfig.point_sigma_max``) saw it: 0 until the fall has begun
        #: beyond what heat allows (z >= ``fall_sigma`` at such a point, kept while z >= 0),
        #: and before the reference or such a point. ``points_told`` counts those points.
        self.last_ratio = 0.0
        self.points_told = 0
        self._fall_begun = False
        self._ref_n = 0
        self._ref_w = self._ref_wq = self._ref_wk = self._ref_sk = self._ref_wc = 0.0
        self._emf_reference_sigma = 0.0
        #: Correlation of the reference's ratio with its Ke: at the operating point the
        #: reference was learnt at, the estimate knows ``R I + Ke w`` far better than R or Ke.
        self._reference_correlation = 0.0
        #: The wheel's Ke when the reference was learnt (V s/rad), or None before.
        self.emf_reference: float | None = None
        self._i2 = 0.0
        self.peak_i2 = 0.0
        self._t: float | None = None
        #: The range of the resistive share over the blocks since the fall began, or None.
        self._share_lo: float | None = None
        self._share_hi = 0.0
        #: The last verdict of the test against the reference, kept while it may stand.
        self._held: Assessment | None = None

    def load(self, t_s: float, current_a: float) -> None:
        """The wheel's block-mean current at ``t_s``: its smoothed square and that's peak."""
        if self._t is not None and t_s > self._t:
            a = min((t_s - self._t) / self.config.heat_tau_s, 1.0)
            self._i2 += a * (current_a * current_a - self._i2)
        if self._t is None or t_s > self._t:
            self._t = t_s
        if self._i2 > self.peak_i2:
            self.peak_i2 = self._i2

    def heat_allowance(self, peak_i2: float, temperature_known: bool) -> float:
        """Relative fall of ``q`` that heat can explain, given the rover's peak ``I^2``."""
        m, c = self.motor, self.config
        if temperature_known:
            return c.floor_rel
        rise_k = m.max_winding_rise_k * min(peak_i2 / (m.rated_current_a ** 2), 1.0)
        return c.floor_rel + m.resistance_temp_coeff_per_k * rise_k

    def healthy_reference(self) -> bool:
        """The reference was learnt from a motor within its band: Ke within the nominal
        band, and R no lower against the others than two healthy motors can differ."""
        ref, k_ref = self.reference, self.emf_reference
        if ref is None or k_ref is None:
            return False
        return k_ref >= self.motor.emf_band_v_s_rad()[0] and ref >= self._pair_spread()

    def _pair_spread(self) -> float:
        """The lowest ratio of two healthy motors' R, ``(1 - tol) / (1 + tol)``."""
        tol = self.motor.tolerance_rel
        return (1.0 - tol) / (1.0 + tol)

    def reference_shortfall(self, decide_sigma: float = 4.0) -> float:
        """The reference's shortfall against the others' median R, ``1 - q``, as a Model A
        delta, where its ``q`` lies below the widest healthy pair of motors' spread by
        ``decide_sigma`` of its own sigma (a short already there when the reference was
        learnt); else 0. (A reference just below the spread may be two motors at the ends of
        their tolerance: composing its whole shortfall there would add 0.1 to delta.)"""
        ref = self.reference
        if ref is None or self._pair_spread() - ref < decide_sigma * self.reference_sigma:
            return 0.0
        return max(1.0 - ref, 0.0)

    def _against_peers(self, a: Assessment, max_ratio: float,
                       decide_sigma: float) -> Assessment:
        """A Model A verdict of the test against the reference, with its delta composed with
        the reference's own shortfall against the others (:meth:`reference_shortfall`): a short
        present at power-on had made the reference, and a delta against it alone read 0.0
        while the wheel stayed 26 % below its peers (the held verdict kept the relative delta
        it tests with; only what is returned is composed)."""
        base = self.reference_shortfall(decide_sigma)
        if base <= 0.0 or a.model is not ShortModel.A or a.ratio is None:
            return a
        ratio = 1.0 - (1.0 - base) * (1.0 - a.ratio)
        return with_model_ratio(a, ShortModel.A, min(max(ratio, 0.0), max_ratio))

    def emf_risen(self, est: ParameterEstimate, sigmas: float = 3.0) -> bool:
        """Ke confidently above the wheel's own reference: no short raises Ke, so an estimate
        that says so (one still re-learning after a change, along the direction the drive
        does not excite) supports no verdict."""
        k_ref = self.emf_reference
        if k_ref is None:
            return False
        return (est.emf_constant_v_s_rad
                > k_ref * (1.0 + self.config.floor_rel) + sigmas * est.emf_sigma_v_s_rad)

    @staticmethod
    def _choose(dr: float, dk: float, r_h: float, k_h: float, p_rr: float, p_kk: float,
                p_rk: float, margin: float) -> tuple[ShortModel | None, float]:
        """A or B from the fall ``(dr, dk)`` of (R, Ke) with covariance ``p``: each model's
        least-squares misfit along its own direction, ``(r_h, 0)`` or ``(r_h, 2 k_h)``."""
        det = p_rr * p_kk - p_rk * p_rk
        if det <= 0.0:
            return None, math.nan
        a, b, cc = p_kk / det, -p_rk / det, p_rr / det  # inverse covariance

        def misfit(u0: float, u1: float) -> float:
            upu = a * u0 * u0 + 2.0 * b * u0 * u1 + cc * u1 * u1
            upd = a * u0 * dr + b * (u0 * dk + u1 * dr) + cc * u1 * dk
            return -upd * upd / upu if upu > 0.0 else 0.0

        log_odds = 0.5 * (misfit(r_h, 2.0 * k_h) - misfit(r_h, 0.0))
        if log_odds >= margin:
            return ShortModel.A, log_odds
        if log_odds <= -margin:
            return ShortModel.B, log_odds
        return None, log_odds

    def judge(self, est: ParameterEstimate, peer_ohm: float | None, peer_sigma_ohm: float,
              allowance: float, current_a: float, speed_rad_s: float,
              decide_sigma: float = 4.0, max_ratio: float = 0.95, model_margin: float = 2.0,
              standing: ShortModel | None = None,
              fall: tuple[float, float, float] | None = None) -> Assessment | None:
        """A Model A or B verdict, or None (no peers, nothing confident, or a fall that
        neither model fits once the drive has moved). Before the drive has moved since the
        fall began, the verdict carries the likelier model with ``decided=False``.

        Two tests. Against the wheel's own reference (once learnt): the voltage the wheel
        falls short of its healthy self at the present operating point ``(current_a,
        speed_rad_s)``, ``d = (r_h - R) I + (Ke_ref - Ke) w`` with ``r_h = reference *
        peer_ohm``, in units of ``r_h I``. At one operating point the drive excites only that
        combination of R and Ke: the estimate may put a falling R partly into Ke, and ``d``
        is what the data determine. And, for a short that was already there when the
        reference was learnt, ``q`` against the widest manufacturing spread of two motors,
        ``(1 - tol) / (1 + tol)``. ``peer_ohm`` / ``peer_sigma_ohm``: the others' median R
        and its 1-sigma. ``standing``: the model of this test's own verdict while it stands
        (held hysteresis): it is kept for as long as the wheel still falls short of its
        reference beyond the allowance at all, ``z >= 0``; an operating point that tells little
        (low current) neither confirms nor clears it, and an undecided model keeps its own.
        ``fall``: :meth:`FallFit.fitted` against this wheel's reference, when there is one: it
        names the model and sizes delta instead of the estimate's split of the fall.
        """
        if peer_ohm is None or peer_ohm <= 0.0 or est.resistance_ohm <= 0.0:
            return None
        q = est.resistance_ohm / peer_ohm
        s_q = q * math.hypot(est.resistance_sigma_ohm / est.resistance_ohm,
                             peer_sigma_ohm / peer_ohm)
        c = self.config
        if self._ref_n < c.reference_blocks and s_q < c.reference_sigma_rel * q:
            w = 1.0 / (s_q * s_q)
            self._ref_w += w
            self._ref_wq += w * q
            self._ref_wk += w * est.emf_constant_v_s_rad
            self._ref_sk += est.emf_sigma_v_s_rad
            # corr(q, Ke) = corr(R, Ke) times the share of q's variance that is this wheel's R
            # (the peers' error is independent of this wheel's Ke); within [-1, 1].
            self._ref_wc += w * est.correlation * (
                q * est.resistance_sigma_ohm / est.resistance_ohm) / s_q
            self._ref_n += 1
            if self._ref_n == c.reference_blocks:
                self.reference = self._ref_wq / self._ref_w
                self.emf_reference = self._ref_wk / self._ref_w
                # The blocks' errors are correlated (one filter): no 1/n gain.
                self.reference_sigma = math.sqrt(self._ref_n / self._ref_w)
                self._emf_reference_sigma = self._ref_sk / self._ref_n
                self._reference_correlation = min(max(self._ref_wc / self._ref_w, -1.0), 1.0)
        tol = self.motor.tolerance_rel
        ref, k_ref = self.reference, self.emf_reference
        if ref is not None and k_ref is not None and abs(current_a) > 0.0:
            r_h = ref * peer_ohm
            i, w = abs(current_a), speed_rad_s if current_a > 0 else -speed_rad_s
            dr, dk = r_h - est.resistance_ohm, k_ref - est.emf_constant_v_s_rad
            d = dr * i + dk * w
            sr, sk = est.resistance_sigma_ohm, est.emf_sigma_v_s_rad
            p_rr = sr * sr + (self.reference_sigma * peer_ohm) ** 2 + (ref * peer_sigma_ohm) ** 2
            p_kk = sk * sk + self._emf_reference_sigma ** 2
            # The reference's own R and Ke errors are correlated as the estimate's then were
            # (one operating point: strongly negative), independent of today's estimate's.
            p_rk = (est.correlation * sr * sk + self._reference_correlation
                    * self.reference_sigma * peer_ohm * self._emf_reference_sigma)
            var = i * i * p_rr + w * w * p_kk + 2.0 * i * w * p_rk
            # Heat may lower R by the allowance; Ke's estimate wanders by the floor.
            slack = allowance * r_h * i + c.emf_floor_rel * k_ref * abs(w)
            ratio = d / (r_h * i)
            z_ref = (d - slack) / math.sqrt(max(var, 1e-18))
            floor_v = c.point_floor_rel * r_h * self.motor.rated_current_a
            wander_v = c.emf_floor_rel * k_ref * w
            u_v = math.sqrt(max(var, 0.0) + wander_v * wander_v + floor_v * floor_v)
            if u_v <= c.point_sigma_max * r_h * i and math.isfinite(ratio):
                # A point that tells how far R fell: as far as it fell where that is beyond
                # what heat allows (the fall has begun, and stays begun while z >= 0, judged
                # at such points only), else not at all (a 25 Hz rover's healthy wheel read
                # 5-9 % below its start at operating points its reference was not learnt at,
                # and its abrupt Model B 20 % short was taken for a ramp and named A 0.35).
                begun = z_ref >= c.fall_sigma or (self._fall_begun and z_ref >= 0.0)
                self._fall_begun = begun
                self.last_ratio = ratio if begun else 0.0
                self.points_told += 1
            held = self._held
            if z_ref < 0.0 and standing is not None and held is not None \
                    and held.model is standing and held.ratio is not None:
                # Where the standing short itself would not stand out here, the point tells
                # little: coasting at next to no current, a Model A short moves the voltage by
                # delta R I only, and the estimate's wander along Ke outweighs it (a growing
                # Model A short was cleared while the rover coasted downhill for 5 s, and
                # raised again 3 s later). The verdict is kept; a point that would show it
                # and does not clears it.
                r_s = held.ratio
                d_s = r_s * (r_h * i if standing is ShortModel.A
                             else r_h * i + (2.0 - r_s) * k_ref * abs(w))
                if (d_s - slack) / math.sqrt(max(var, 1e-18)) < decide_sigma:
                    if fall is not None:
                        r_s = min(max(fall[0] if standing is ShortModel.A else fall[1], 0.0),
                                  max_ratio)
                        if r_s != held.ratio:
                            held = _assessment(standing, r_s, held.ratio_sigma,
                                               held.z_resistance, 0.0, held.ambient_bound,
                                               relative=True, decided=held.decided)
                            self._held = held
                    return self._against_peers(held, max_ratio, decide_sigma)
            share = r_h * i / (r_h * i + 2.0 * k_ref * abs(w))
            if z_ref < 0.0:
                self._share_lo = None
            elif self._share_lo is not None:
                self._share_lo = min(self._share_lo, share)
                self._share_hi = max(self._share_hi, share)
            elif z_ref >= c.fall_sigma:
                self._share_lo = self._share_hi = share
            excited = (self._share_lo is not None
                       and self._share_hi - self._share_lo >= c.excitation_min)
            if z_ref >= (decide_sigma if standing is None else 0.0):
                # Which model moved (R, Ke) this way: Model A lowers R alone, Model B both, Ke
                # by (2 - delta) delta. Least squares in the estimate's own metric; where the
                # drive has not yet told R from Ke both fit, and the verdict waits.
                # A standing verdict's model changes only on twice the evidence that named it.
                margin = model_margin if standing is None else 2.0 * model_margin
                if fall is not None:
                    # The raw blocks against the reference: no lag, no random-walk split.
                    log_odds = fall[2]
                    model = (ShortModel.A if log_odds >= margin
                             else ShortModel.B if log_odds <= -margin else None)
                    excited = model is not None
                else:
                    model, log_odds = self._choose(
                        dr, dk, r_h, k_ref, p_rr + (c.floor_rel * r_h) ** 2,
                        p_kk + (c.emf_floor_rel * k_ref) ** 2, p_rk, margin)
                decided = True
                if model is None or not excited:
                    model = standing
                if model is None:
                    if excited or not math.isfinite(log_odds):
                        self._held = None
                        return None  # the drive has told R from Ke, and neither model fits
                    # A fall, but no model yet: the likelier one, marked undecided.
                    model = ShortModel.A if log_odds >= 0.0 else ShortModel.B
                    decided = False
                if model is ShortModel.B:
                    if fall is not None:
                        ratio = fall[1]
                    else:
                        ratio = d / (r_h * i + 2.0 * k_ref * abs(w))
                        ratio = d / (r_h * i + (2.0 - ratio) * k_ref * abs(w))
                    scale = r_h * i + 2.0 * k_ref * abs(w)
                else:
                    if fall is not None:
                        ratio = fall[0]
                    scale = r_h * i
                s_d = math.hypot(math.sqrt(max(var, 0.0)), slack) / scale
                self._held = _assessment(model, min(max(ratio, 0.0), max_ratio), s_d, z_ref,
                                         0.0, not est.temperature_known, relative=True,
                                         decided=decided)
                return self._against_peers(self._held, max_ratio, decide_sigma)
            self._held = None
        spread = self._pair_spread() * (1.0 - allowance)
        z_spread = (spread - q) / s_q if s_q > 0.0 else 0.0
        if z_spread >= decide_sigma:
            # Outside any healthy pair: delta against the others, up to their spread.
            s_d = math.hypot(s_q, math.sqrt(2.0) * tol, allowance)
            return _assessment(ShortModel.A, min(max(1.0 - q, 0.0), max_ratio), s_d, z_spread,
                               0.0, not est.temperature_known, relative=True)
        return None


class FallFit:
    """How a wheel falls short of its healthy self, fitted block by block to each model.

    The Kalman estimate splits a slow fall between R and Ke along the direction the drive
    does not excite by its random walk's ratio, and lags a growing short: at one operating
    point a Model A short growing to 10 % read as Model B with delta 0.02, and a Model B
    short's delta from Ke alone fell 0.04 behind. The raw block means have neither fault: the
    fall ``d_k = r_h f_k I_k + k_ref w_k - V_k`` against the wheel's healthy reference (``r_h``
    and ``k_ref`` from :class:`ResistanceDrift`) is ``delta r_h f I`` under Model A and
    ``delta r_h f I + (2 delta - delta^2) k_ref w`` under Model B. Each is fitted by weighted
    least squares with delta linear in time over exponentially forgotten blocks
    (``level_tau_s``, short, so a ramp that stops is followed within seconds): that sizes
    delta. The model is named by the same fit to the differences of neighbouring blocks
    (``tau_s``): a step of the operating point moves the fall by ``delta`` times the step of
    each model's signature, and slow drifts (heat, an error of the reference) cancel. The
    log-odds of A against B is half the difference of those misfits, discounted by the better
    model's scatter beyond the blocks' noise, and stays near zero wherever the blocks share
    one operating point (both fit), as it should. Model B's signature is linearised at the
    previous fit's delta. Measured on synthetic ramps (``tests/ground_station/test_fall_fit.py``)
    delta stays within 0.04 of the truth at 0.2-2 %/s, the ramp's start and end included.
    """

    __slots__ = ("tau_s", "level_tau_s", "_t", "_a", "_b", "delta_b", "_prev", "_diff", "_n_diff",
                 "_diff_dd", "blocks")

    #: Two blocks further apart than this (s) are not differenced (a gap, a standstill).
    max_step_s = 0.35
    #: The log-odds is 0 until the differences' forgotten count reaches this.
    min_differences = 10.0

    def __init__(self, tau_s: float = 10.0, level_tau_s: float = 3.0) -> None:
        self.tau_s = tau_s
        self.level_tau_s = level_tau_s
        self.reset()

    def reset(self) -> None:
        self._t: float | None = None
        # Per model: S0 = sum w u^2, S1 = sum w u^2 tau, S2 = sum w u^2 tau^2,
        # Q0 = sum w u d, Q1 = sum w u d tau, with tau = t_k - (latest t).
        self._a = [0.0, 0.0, 0.0, 0.0, 0.0]
        self._b = [0.0, 0.0, 0.0, 0.0, 0.0]
        self.delta_b = 0.0
        self.blocks = 0  # blocks added since the reset
        # The previous block's (t, d, r_h f I, k_ref w, var) and the differenced sums: per model
        # sum w du^2, sum w du dd, then sum w dd^2.
        self._prev: tuple[float, float, float, float, float] | None = None
        self._diff = ([0.0, 0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0, 0.0])
        self._n_diff = 0.0  # the differences' forgotten count
        self._diff_dd = 0.0  # and their sum w dd^2

    def add(self, t_s: float, current_a: float, speed_rad_s: float, voltage_v: float,
            var_v2: float, r_h_ohm: float, k_ref_v_s_rad: float,
            resistance_factor: float = 1.0) -> None:
        """One block mean against the healthy reference ``(r_h_ohm, k_ref_v_s_rad)``."""
        if var_v2 <= 0.0 or not math.isfinite(var_v2):
            return
        t_prev = self._t
        if t_prev is not None and t_s > t_prev:
            dt = t_s - t_prev
            lam_level = math.exp(-dt / self.level_tau_s)
            lam = math.exp(-dt / self.tau_s)
            for s in (self._a, self._b, *self._diff):
                if s is self._diff[0]:
                    lam_level = lam  # (the differences are forgotten more slowly)
                s0, s1, s2, q0, q1 = s
                s[0] = lam_level * s0
                s[1] = lam_level * (s1 - dt * s0)
                s[2] = lam_level * (s2 - 2.0 * dt * s1 + dt * dt * s0)
                s[3] = lam_level * q0
                s[4] = lam_level * (q1 - dt * q0)
            self._n_diff *= lam
            self._diff_dd *= lam
        if t_prev is None or t_s > t_prev:
            self._t = t_s
        x_r = r_h_ohm * resistance_factor * current_a
        x_k = k_ref_v_s_rad * speed_rad_s
        d = x_r + x_k - voltage_v
        w = 1.0 / var_v2
        g = 2.0 - min(max(self.delta_b, 0.0), 0.95)
        u_b = x_r + g * x_k
        for s, u in ((self._a, x_r), (self._b, u_b)):
            s[0] += w * u * u
            s[3] += w * u * d
        self.delta_b = self._fit(self._b)[0]
        self.blocks += 1
        prev = self._prev
        if prev is not None and 0.0 < t_s - prev[0] <= self.max_step_s:
            # Between two neighbouring blocks delta barely moves: the change of the fall
            # follows the change of the operating point, d(fall) = delta d(u), and no slow
            # drift (a ramp, heat, an error of the reference) enters.
            # With delta = a + b tau (tau = 0 now), d_k - d_(k-1) = a (u_k - u_(k-1))
            # + b dt u_(k-1): the level fit's two regressors, differenced.
            dd = d - prev[1]
            step = t_s - prev[0]
            ua_prev = prev[2]
            # (Both blocks linearised at the same delta: its own wander is no regressor.)
            ub_prev = prev[2] + g * prev[3]
            wd = 1.0 / (var_v2 + prev[4])
            for s, du, x2 in ((self._diff[0], x_r - ua_prev, step * ua_prev),
                              (self._diff[1], u_b - ub_prev, step * ub_prev)):
                s[0] += wd * du * du
                s[1] += wd * du * x2
                s[2] += wd * x2 * x2
                s[3] += wd * du * dd
                s[4] += wd * x2 * dd
            self._n_diff += 1.0
            self._diff_dd += wd * dd * dd
        self._prev = (t_s, d, x_r, x_k, var_v2)

    @staticmethod
    def _fit(s: list[float]) -> tuple[float, float]:
        """(delta now, weighted misfit) of ``d = (a + b tau) u``; a constant where the line
        is not determined."""
        s0, s1, s2, q0, q1 = s
        if s0 <= 0.0:
            return 0.0, 0.0
        det = s0 * s2 - s1 * s1
        if det > 1e-9 * s0 * s2 and s2 > 0.0:
            a = (q0 * s2 - q1 * s1) / det
            b = (s0 * q1 - s1 * q0) / det
            return a, -(a * q0 + b * q1)
        a = q0 / s0
        return a, -a * q0

    def fitted(self) -> tuple[float, float, float]:
        """(delta under A, delta under B (linearised), log-odds A:B from the differences)."""
        da = self._fit(self._a)[0]
        db = self._fit(self._b)[0]
        misfit_a = self._fit(self._diff[0])[1]
        misfit_b = self._fit(self._diff[1])[1]
        # The misfits are relative to sum w dd^2, common to both; the better model's own
        # misfit per degree of freedom says how far the blocks scatter beyond the noise they
        # are weighed with (model error, neighbouring differences sharing a block), and the
        # evidence is discounted by that much.
        if self._n_diff < self.min_differences:
            return da, db, 0.0  # (two lines through a handful of points fit anything)
        dof = self._n_diff - 2.0
        scatter = max((self._diff_dd + min(misfit_a, misfit_b)) / dof, 1.0)
        return da, db, 0.5 * (misfit_b - misfit_a) / scatter
