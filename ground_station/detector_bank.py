"""Many :class:`~ground_station.detector.WheelDetector` channels in numpy arrays, one kernel.

A fleet monitor watches thousands of wheels (one *channel* = one wheel of one rover). Here every
channel's detector state is a row of a few arrays with a leading channel axis, and one
numba-compiled kernel steps one sample of one channel. :meth:`DetectorBank.update` calls it for
a single sample (the live path, once per frame); :meth:`DetectorBank.run` calls it from a
compiled loop over a whole batch of operations (samples, gaps, resets of any channels, strictly
in order) in one call.

Same verdicts, bit for bit. The kernel is the pure-Python detector (:mod:`.detector`, step 1 to
5, with the change fit of step 5; kept in plain Python as the tests' oracle,
``tests/ground_station/reference_detector.py``) transliterated: every expression keeps
the original's order and association of floating-point operations, compiled without fastmath
(IEEE semantics, no reassociation, no fused multiply-add). The places that needed care:

* ``x ** 3`` and ``x ** 4`` of the model fits: CPython computes them with the C library's
  ``pow`` (with the sign of a negative base handled apart, which gives the same result), numba
  would unroll a power with a literal integer exponent into multiplications, which can differ
  in the last bit. The kernel calls ``math.pow(x, 3.0)``, which stays a call to the same ``pow``.
* ``max(a, b)`` is ``b if b > a else a`` (Python keeps the first of equal items); ``x or 0.0``
  of a float maps ``-0.0`` to ``0.0`` too; the duplicate test compares the four values with
  ``==`` as the tuple comparison does (``-0.0 == 0.0``).
* Config-derived constants (``(rel * R) ** 2``, ``margin ** 2``, the drift rates, ...) are
  computed in Python with the original's own expressions and handed to the kernel as a float64
  parameter vector, so one compilation serves every :class:`DetectorConfig`.
* Where the pure-Python detector raises in the middle of a sample (``math.sqrt`` of a negative
  number, ``math.log`` of a ratio that underflowed to zero, a division by zero, a ``**`` that
  overflows: only settings far outside the intended ranges get there, e.g. ``noise_fast_tau_s``
  shorter than a frame interval) the kernel stops at the same point with an error code, so the
  channel is left exactly as the pure-Python detector leaves itself, and
  :meth:`DetectorBank.update` raises the same exception type. (Compiled, ``math.sqrt`` and
  ``math.log`` would return NaN or -inf instead, and a division by zero inf.)

Values are taken as float64: an ``int`` argument is converted first (the pure-Python detector
would compute some products of ``int`` arguments exactly, which differs only for integers above
about 2**26).

State layout (row ``ch`` of each array is channel ``ch``):

* ``params`` (``P_*``), shape ``(N_PARAMS,)``: the configuration, shared by all channels.
* ``state`` (``S_*``), shape ``(n, N_STATE)``: every scalar of one detector, its change fit's
  18 moment sums (``S_MOM``) and its latest verdict (``S_VERDICT``, fields ``V_*``). Flags and
  counters are stored as floats (exact up to 2**53); an absent optional value (None) is NaN,
  with an ``S_HAS_*`` flag (or, for the ratios, the model code -1) where NaN could also be a
  real value.
* ``hist``, shape ``(n, history_samples, 4)``: the recent ``(t_s, e_v, current_a, speed_rad_s)``
  samples of the GLR scan, a ring buffer (``S_HIST_HEAD`` the next slot to write,
  ``S_HIST_COUNT`` how many are valid): the original's ``deque(maxlen=history_samples)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NoReturn

import numpy as np
import numpy.typing as npt
from numba import config as numba_config
from numba import njit

from ground_station.detector import DetectorConfig, WheelStatus, WheelVerdict
from ground_station.errors import ConfigError
from protocols.domain import ShortModel
from protocols.telemetry import frozen_slot_setters

FloatArray = npt.NDArray[np.float64]
Int8Array = npt.NDArray[np.int8]


def _njit(fn: Any) -> Any:
    """``numba.njit(cache=True)``: compiled once per install and loaded from numba's on-disk
    cache after that (beside this module, else the user's cache directory). Where neither is
    writable numba refuses to cache at all; the kernel is then compiled in every process (about
    5 s) instead of failing the import."""
    try:
        return njit(cache=True)(fn)
    except RuntimeError:
        return njit(fn)


# -- the parameter vector (P_*) -------------------------------------------------------------
#: nominal motor resistance (ohm) and back-EMF constant (V s/rad): the baseline's start
P_R0_OHM = 0
P_K0_V_S_RAD = 1
#: prior variances, the caps of the baseline covariance: R (ohm^2), Ke ((V s/rad)^2), c (V^2)
P_CAP_R_OHM2 = 2
P_CAP_K_V2_S2_RAD2 = 3
P_CAP_C_V2 = 4
#: bounded drift rates: R (ohm/s), Ke (V s/rad per s), c (V/s)
P_RATE_R_OHM_PER_S = 5
P_RATE_K_V_S_RAD_PER_S = 6
P_RATE_C_V_PER_S = 7
#: CUSUM threshold, and the cap of each CUSUM (cap_fraction * threshold)
P_THRESHOLD = 8
P_CUSUM_CAP = 9
#: baseline_margin squared
P_MARGIN2 = 10
#: starting noise variance (noise_init_v^2, V^2) and the floor of the slow level (V^2)
P_NOISE_INIT_V2 = 11
P_NOISE_FLOOR_V2 = 12
P_NOISE_TAU_S = 13
P_NOISE_FAST_TAU_S = 14
P_MAX_INFLATION = 15
P_CLIP_SIGMA = 16
P_BIAS_ALLOWANCE_SIGMA = 17
P_DESIGN_RATIO_A = 18
P_DESIGN_RATIO_B = 19
P_SUSPECT_FRACTION = 20
P_GATE_FRACTION = 21
P_MAX_GAP_S = 22
P_BLOCK_S = 23
P_SMOOTH_TAU_S = 24
P_CALIBRATION_S = 25
P_CALIBRATION_MIN_SAMPLES = 26
P_MAX_RATIO = 27
P_MAX_RATIO_RATE_PER_S = 28
#: the least block-mean current (A) and speed (rad/s) that excite the baseline; the speed is
#: also the least smoothed speed that counts as turning for the calibration
P_EXCITE_I_A = 29
P_EXCITE_W_RAD_S = 30
#: the least speed step (rad/s) that counts as an encoder's count (see S_Q_W_RAD_S)
P_QUANT_W_RAD_S = 31
N_PARAMS = 32

# -- the per-channel state (S_*) -------------------------------------------------------------
#: baseline theta = [R (ohm), Ke (V s/rad), c (V)]
S_THETA_R_OHM = 0
S_THETA_K_V_S_RAD = 1
S_THETA_C_V = 2
#: baseline covariance P (symmetric 3 x 3 over R, Ke, c; units the products of theta's)
S_P00 = 3
S_P11 = 4
S_P22 = 5
S_P01 = 6
S_P02 = 7
S_P12 = 8
#: slow noise level, fast (first-difference) noise estimate, lag-one covariance (all V^2)
S_NOISE_LVL_V2 = 9
S_NOISE_FAST_V2 = 10
S_COV1_V2 = 11
#: samples used (counts every processed sample since reset) and noise-level updates
S_N_SAMPLES = 12
S_N_NOISE = 13
#: clock: 1.0 once the first sample arrived, its time, the newest time (-inf before)
S_HAS_T_FIRST = 14
S_T_FIRST_S = 15
S_T_LAST_S = 16
#: the previous frame, for the duplicate test (S_HAS_LAST_FRAME 0.0 = none)
S_HAS_LAST_FRAME = 17
S_LAST_T_S = 18
S_LAST_CURRENT_A = 19
S_LAST_SPEED_RAD_S = 20
S_LAST_VOLTAGE_V = 21
#: 1.0 while the baseline is being learnt (no tests yet)
S_CALIBRATING = 22
#: newest time at which a short would have carried a signal (-inf = never since the restart)
S_T_SIGNAL_S = 23
#: smoothed current (A) and speed (rad/s) for the signatures, and how many samples went in
S_I_SMOOTH_A = 24
S_W_SMOOTH_RAD_S = 25
S_N_SMOOTH = 26
#: the two CUSUMs (Model A, Model B), dimensionless log-likelihood ratios
S_CUSUM_A = 27
S_CUSUM_B = 28
#: the previous innovation (V), valid when S_HAS_E_PREV is 1.0
S_HAS_E_PREV = 29
S_E_PREV_V = 30
#: history ring buffer: next slot to write, number of valid samples
S_HIST_HEAD = 31
S_HIST_COUNT = 32
#: baseline block under way: samples, start time (-inf = none), sums of V, I, w
S_BLOCK_N = 33
S_BLOCK_T0_S = 34
S_BLOCK_V_SUM_V = 35
S_BLOCK_I_SUM_A = 36
S_BLOCK_W_SUM_RAD_S = 37
#: change fit: samples in the sums, noise variance at placement (V^2), placed flag,
#: change point (s, NaN = none), model (-1 none, 0 A, 1 B), ratio, ratio_a, ratio_b
#: (NaN while the model is -1) and log-odds ln P(A)/P(B)
S_FIT_N = 38
S_FIT_SIGMA2_V2 = 39
S_FIT_PLACED = 40
S_FIT_T0_S = 41
S_FIT_MODEL = 42
S_FIT_RATIO = 43
S_FIT_RATIO_A = 44
S_FIT_RATIO_B = 45
S_FIT_LOG_ODDS = 46
#: 1.0 once the channel has a verdict
S_HAS_VERDICT = 47
#: telemetry seconds with the wheel turning seen while calibrating
S_MOVING_S = 48
#: the block's sums of k * speed (rad/s) and k * current (A), k its sample's index from 0
S_BLOCK_KW_SUM_RAD_S = 49
S_BLOCK_KI_SUM_A = 50
#: the smallest non-zero change of the speed between two samples seen (rad/s; inf: none),
#: and 1.0 once a turning wheel's speed has read exactly the same twice in a row (a
#: continuous reading of a fast-accelerating wheel has large steps too, but never repeats)
S_Q_W_RAD_S = 51
S_W_REPEATED = 52
#: the change fit's 18 moment sums (see ChangeFit.accumulate), S_MOM .. S_MOM + 17
S_MOM = 53
N_MOM = 18
#: the latest verdict, N_VERDICT fields V_* from S_VERDICT on
S_VERDICT = S_MOM + N_MOM

# -- a verdict row (V_*), in WheelVerdict's field order ------------------------------------------
V_T_S = 0
#: STATUS_NONE (-1: no verdict), else STATUS_CODES' index
V_STATUS = 1
V_RESIDUAL_V = 2
V_RESIDUAL_SIGMA_V = 3
V_STATISTIC = 4
#: -1 none, 0 Model A, 1 Model B; while -1, V_RATIO, V_RATIO_A and V_RATIO_B are NaN (None)
V_MODEL = 5
V_RATIO = 6
V_MODEL_LOG_ODDS = 7
V_NOISE_V = 8
V_RESISTANCE_OHM = 9
V_EMF_CONSTANT_V_S_RAD = 10
#: NaN = None
V_CHANGE_T_S = 11
V_RATIO_A = 12
V_RATIO_B = 13
V_NOISE_FAST_V = 14
N_VERDICT = 15
N_STATE = S_VERDICT + N_VERDICT

#: history ring buffer columns
H_T_S = 0
H_E_V = 1
H_CURRENT_A = 2
H_SPEED_RAD_S = 3

#: status codes (V_STATUS)
STATUS_NONE = -1
STATUS_CALIBRATING = 0
STATUS_HEALTHY = 1
STATUS_SUSPECT = 2
STATUS_FAULT = 3
STATUS_CODES = (WheelStatus.CALIBRATING, WheelStatus.HEALTHY, WheelStatus.SUSPECT,
                WheelStatus.FAULT)
MODEL_NONE = -1
MODEL_A = 0
MODEL_B = 1
MODEL_CODES = (ShortModel.A, ShortModel.B)

#: operations of :meth:`DetectorBank.run`
OP_SAMPLE = 0
OP_GAP = 1
OP_RESET = 2

#: what one operation did (the kernel's return code, VerdictArrays.outcome)
OUTCOME_NEW = 0  # a sample gave a new verdict
OUTCOME_IGNORED = 1  # duplicate or non-finite sample: the previous verdict stands
OUTCOME_NONFINITE_FIRST = 2  # non-finite sample without a verdict (WheelDetector: ConfigError)
OUTCOME_DOMAIN_ERROR = 3  # math.sqrt of a negative number (WheelDetector: ValueError)
OUTCOME_OVERFLOW = 4  # a power overflowed (WheelDetector: OverflowError)
OUTCOME_ZERO_DIVISION = 5  # a division by zero (WheelDetector: ZeroDivisionError)
OUTCOME_OP = 6  # note_gap or reset
OUTCOME_ERRORS = (OUTCOME_NONFINITE_FIRST, OUTCOME_DOMAIN_ERROR, OUTCOME_OVERFLOW,
                  OUTCOME_ZERO_DIVISION)


def params_of(config: DetectorConfig) -> FloatArray:
    """The kernel's parameter vector for ``config`` (the detector's own derived constants)."""
    c = config
    m = c.motor
    h = float(c.threshold)
    p = np.zeros(N_PARAMS)
    p[P_R0_OHM] = m.resistance_ohm
    p[P_K0_V_S_RAD] = m.emf_constant_v_s_rad
    p[P_CAP_R_OHM2] = (c.prior_resistance_rel * m.resistance_ohm) ** 2
    p[P_CAP_K_V2_S2_RAD2] = (c.prior_emf_rel * m.emf_constant_v_s_rad) ** 2
    p[P_CAP_C_V2] = c.prior_offset_v**2
    p[P_RATE_R_OHM_PER_S] = c.drift_resistance_rel_per_s * m.resistance_ohm
    p[P_RATE_K_V_S_RAD_PER_S] = c.drift_emf_rel_per_s * m.emf_constant_v_s_rad
    p[P_RATE_C_V_PER_S] = c.drift_offset_v_per_s
    p[P_THRESHOLD] = h
    p[P_CUSUM_CAP] = c.cap_fraction * h
    p[P_MARGIN2] = c.baseline_margin * c.baseline_margin
    p[P_NOISE_INIT_V2] = c.noise_init_v**2
    p[P_NOISE_FLOOR_V2] = c.noise_floor_v * c.noise_floor_v
    p[P_NOISE_TAU_S] = c.noise_tau_s
    p[P_NOISE_FAST_TAU_S] = c.noise_fast_tau_s
    p[P_MAX_INFLATION] = c.max_inflation
    p[P_CLIP_SIGMA] = c.clip_sigma
    p[P_BIAS_ALLOWANCE_SIGMA] = c.bias_allowance_sigma
    p[P_DESIGN_RATIO_A] = c.design_ratio_a
    p[P_DESIGN_RATIO_B] = c.design_ratio_b
    p[P_SUSPECT_FRACTION] = c.suspect_fraction
    p[P_GATE_FRACTION] = c.gate_fraction
    p[P_MAX_GAP_S] = c.max_gap_s
    p[P_BLOCK_S] = c.block_s
    p[P_SMOOTH_TAU_S] = c.smooth_tau_s
    p[P_CALIBRATION_S] = c.calibration_s
    p[P_CALIBRATION_MIN_SAMPLES] = c.calibration_min_samples
    p[P_MAX_RATIO] = c.max_ratio
    p[P_MAX_RATIO_RATE_PER_S] = c.max_ratio_rate
    p[P_EXCITE_I_A] = c.excitation_current_rel * m.rated_current_a
    p[P_EXCITE_W_RAD_S] = c.excitation_speed_rel * m.no_load_speed_rad_s
    p[P_QUANT_W_RAD_S] = c.quantised_speed_rel * m.no_load_speed_rad_s
    return p


# -- the compiled kernel ------------------------------------------------------------------------
# Each function takes one channel's row ``s = state[ch]`` (and ``hb = hist[ch]``); comments
# name the WheelDetector / ChangeFit code each part transliterates.

@_njit
def _clip(x: float, lim: float) -> float:
    """``x if -lim < x < lim else (lim if x > 0 else -lim)``."""
    return x if -lim < x < lim else (lim if x > 0 else -lim)


@_njit
def _clamp(d: float, d_max: float) -> float:
    """ChangeFit._clamp: ``d`` into ``[0, d_max]`` (NaN passes)."""
    return 0.0 if d < 0.0 else (d_max if d > d_max else d)


@_njit
def _fit_clear(s: FloatArray) -> None:
    """ChangeFit.clear."""
    s[S_FIT_N] = 0.0
    for k in range(N_MOM):
        s[S_MOM + k] = 0.0
    s[S_FIT_SIGMA2_V2] = 0.0
    s[S_FIT_PLACED] = 0.0
    s[S_FIT_T0_S] = np.nan
    s[S_FIT_RATIO_A] = np.nan
    s[S_FIT_RATIO_B] = np.nan
    s[S_FIT_MODEL] = MODEL_NONE
    s[S_FIT_RATIO] = np.nan
    s[S_FIT_LOG_ODDS] = 0.0


@_njit
def _restart_tests(s: FloatArray) -> None:
    """WheelDetector._restart_tests."""
    s[S_T_SIGNAL_S] = -np.inf
    s[S_I_SMOOTH_A] = 0.0
    s[S_W_SMOOTH_RAD_S] = 0.0
    s[S_N_SMOOTH] = 0.0
    s[S_CUSUM_A] = 0.0
    s[S_CUSUM_B] = 0.0
    s[S_HAS_E_PREV] = 0.0
    s[S_E_PREV_V] = np.nan
    s[S_HIST_HEAD] = 0.0
    s[S_HIST_COUNT] = 0.0
    _fit_clear(s)


@_njit
def _clear_block(s: FloatArray) -> None:
    """WheelDetector._clear_block."""
    s[S_BLOCK_N] = 0.0
    s[S_BLOCK_T0_S] = -np.inf
    s[S_BLOCK_V_SUM_V] = 0.0
    s[S_BLOCK_I_SUM_A] = 0.0
    s[S_BLOCK_W_SUM_RAD_S] = 0.0
    s[S_BLOCK_KW_SUM_RAD_S] = 0.0
    s[S_BLOCK_KI_SUM_A] = 0.0


@_njit
def _reset(p: FloatArray, s: FloatArray) -> None:
    """WheelDetector.reset: the next sample starts a new calibration."""
    s[S_THETA_R_OHM] = p[P_R0_OHM]
    s[S_THETA_K_V_S_RAD] = p[P_K0_V_S_RAD]
    s[S_THETA_C_V] = 0.0
    s[S_P00] = p[P_CAP_R_OHM2]
    s[S_P11] = p[P_CAP_K_V2_S2_RAD2]
    s[S_P22] = p[P_CAP_C_V2]
    s[S_P01] = 0.0
    s[S_P02] = 0.0
    s[S_P12] = 0.0
    s[S_NOISE_LVL_V2] = p[P_NOISE_INIT_V2]
    s[S_NOISE_FAST_V2] = p[P_NOISE_INIT_V2]
    s[S_COV1_V2] = 0.0
    s[S_N_SAMPLES] = 0.0
    s[S_N_NOISE] = 0.0
    s[S_HAS_T_FIRST] = 0.0
    s[S_T_FIRST_S] = np.nan
    s[S_T_LAST_S] = -np.inf
    s[S_HAS_LAST_FRAME] = 0.0
    s[S_LAST_T_S] = np.nan
    s[S_LAST_CURRENT_A] = np.nan
    s[S_LAST_SPEED_RAD_S] = np.nan
    s[S_LAST_VOLTAGE_V] = np.nan
    s[S_CALIBRATING] = 1.0
    s[S_MOVING_S] = 0.0
    s[S_Q_W_RAD_S] = np.inf
    s[S_W_REPEATED] = 0.0
    s[S_HAS_VERDICT] = 0.0
    for k in range(N_VERDICT):
        s[S_VERDICT + k] = np.nan
    s[S_VERDICT + V_STATUS] = STATUS_NONE
    s[S_VERDICT + V_MODEL] = MODEL_NONE
    _restart_tests(s)
    _clear_block(s)


@_njit
def _note_gap(s: FloatArray) -> None:
    """WheelDetector.note_gap."""
    _restart_tests(s)
    s[S_HAS_LAST_FRAME] = 0.0


@_njit
def _fit_accumulate(s: FloatArray, tau: float, e: float, i_a: float, w: float) -> None:
    """ChangeFit.accumulate."""
    m = S_MOM
    t2 = tau * tau
    ei = e * i_a
    ew = e * w
    ii = i_a * i_a
    iw = i_a * w
    ww = w * w
    s[m + 0] += e * e
    s[m + 1] += ei
    s[m + 2] += ei * tau
    s[m + 3] += ew
    s[m + 4] += ew * tau
    s[m + 5] += ew * t2
    s[m + 6] += ii
    s[m + 7] += ii * tau
    s[m + 8] += ii * t2
    s[m + 9] += iw
    s[m + 10] += iw * tau
    s[m + 11] += iw * t2
    s[m + 12] += iw * t2 * tau
    s[m + 13] += ww
    s[m + 14] += ww * tau
    s[m + 15] += ww * t2
    s[m + 16] += ww * t2 * tau
    s[m + 17] += ww * t2 * t2
    s[S_FIT_N] += 1.0


@_njit
def _fit_place(s: FloatArray, hb: FloatArray, r_b: float, k_b: float, noise: float) -> None:
    """ChangeFit.place over the ring buffer (scan newest first, then sum oldest to newest)."""
    cap = hb.shape[0]
    count = int(s[S_HIST_COUNT])
    first = (int(s[S_HIST_HEAD]) - count + cap) % cap
    best = -1.0
    start = count - 1
    sa_ge = 0.0
    sa_gg = 0.0
    sb_ge = 0.0
    sb_gg = 0.0
    for j in range(count - 1, -1, -1):
        r = (first + j) % cap
        e = hb[r, H_E_V]
        i_a = hb[r, H_CURRENT_A]
        w = hb[r, H_SPEED_RAD_S]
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
    s[S_FIT_N] = 0.0
    for k in range(N_MOM):
        s[S_MOM + k] = 0.0
    t0 = hb[(first + start) % cap, H_T_S]
    s[S_FIT_T0_S] = t0
    for j in range(start, count):
        r = (first + j) % cap
        _fit_accumulate(s, hb[r, H_T_S] - t0, hb[r, H_E_V], hb[r, H_CURRENT_A],
                        hb[r, H_SPEED_RAD_S])
    s[S_FIT_SIGMA2_V2] = noise
    s[S_FIT_PLACED] = 1.0


@_njit
def _ramp_fit_a(m: FloatArray, r_b: float, sigma2: float,
                occam: float) -> tuple[int, float, float, float]:
    """ChangeFit._ramp_fit_a: (code, log-evidence, d0, d1); code 0 fitted, 1 None (singular),
    else the outcome code of the error the original raises."""
    r2 = r_b * r_b
    h00 = r2 * m[6]
    h01 = r2 * m[7]
    h11 = r2 * m[8]
    b0 = r_b * m[1]
    b1 = r_b * m[2]
    det = h00 * h11 - h01 * h01
    if h00 <= 0.0 or det <= 1e-12 * h00 * h11:
        return 1, 0.0, 0.0, 0.0
    d0 = (-b0 * h11 + b1 * h01) / det
    d1 = (-b1 * h00 + b0 * h01) / det
    rss = m[0] + 2.0 * (d0 * b0 + d1 * b1) + d0 * d0 * h00 + 2.0 * d0 * d1 * h01 + d1 * d1 * h11
    if det / h00 == 0.0:  # underflow: math.log(0.0) raises
        return OUTCOME_DOMAIN_ERROR, 0.0, 0.0, 0.0
    ev = -rss / (2.0 * sigma2) - 0.5 * math.log(h00) - 0.5 * math.log(det / h00) + occam
    return 0, ev, d0, d1


# ChangeFit._ramp_fit_b's moment(mm, n, j, d0, d1), one function per n: the sum of
# delta^n tau^j x y with delta = d0 + d1 tau. math.pow as CPython's float ** int.

@_njit
def _mom1(mm: FloatArray, j: int, d0: float, d1: float) -> float:
    return d0 * mm[j] + d1 * mm[j + 1]


@_njit
def _mom2(mm: FloatArray, j: int, d0: float, d1: float) -> float:
    return d0 * d0 * mm[j] + 2.0 * d0 * d1 * mm[j + 1] + d1 * d1 * mm[j + 2]


@_njit
def _mom3(mm: FloatArray, j: int, d0: float, d1: float) -> float:
    return (math.pow(d0, 3.0) * mm[j] + 3.0 * d0 * d0 * d1 * mm[j + 1]
            + 3.0 * d0 * d1 * d1 * mm[j + 2] + math.pow(d1, 3.0) * mm[j + 3])


@_njit
def _mom4(mm: FloatArray, j: int, d0: float, d1: float) -> float:
    return (math.pow(d0, 4.0) * mm[j] + 4.0 * math.pow(d0, 3.0) * d1 * mm[j + 1]
            + 6.0 * d0 * d0 * d1 * d1 * mm[j + 2] + 4.0 * d0 * math.pow(d1, 3.0) * mm[j + 3]
            + math.pow(d1, 4.0) * mm[j + 4])


@_njit
def _ramp_rss(m0: float, mb: FloatArray, d0: float, d1: float) -> float:
    """``rss(d0, d1)`` of ChangeFit._ramp_fit_b; ``mb`` = pe(2) ce(3) pp(3) pc(4) cc(5)."""
    return (m0 + 2.0 * _mom1(mb[0:2], 0, d0, d1) - 2.0 * _mom2(mb[2:5], 0, d0, d1)
            + _mom2(mb[5:8], 0, d0, d1) - 2.0 * _mom3(mb[8:12], 0, d0, d1)
            + _mom4(mb[12:17], 0, d0, d1))


@_njit
def _ramp_normal(mb: FloatArray, d0: float,
                 d1: float) -> tuple[float, float, float, float, float]:
    """``normal(d0, d1)`` of ChangeFit._ramp_fit_b: (h00, h01, h11, g0, g1)."""
    pe = mb[0:2]
    ce = mb[2:5]
    pp = mb[5:8]
    pc = mb[8:12]
    cc = mb[12:17]
    h0 = pp[0] - 4.0 * _mom1(pc, 0, d0, d1) + 4.0 * _mom2(cc, 0, d0, d1)
    h1 = pp[1] - 4.0 * _mom1(pc, 1, d0, d1) + 4.0 * _mom2(cc, 1, d0, d1)
    h2 = pp[2] - 4.0 * _mom1(pc, 2, d0, d1) + 4.0 * _mom2(cc, 2, d0, d1)
    g0 = (pe[0] + _mom1(pp, 0, d0, d1) - 3.0 * _mom2(pc, 0, d0, d1)
          - 2.0 * _mom1(ce, 0, d0, d1) + 2.0 * _mom3(cc, 0, d0, d1))
    g1 = (pe[1] + _mom1(pp, 1, d0, d1) - 3.0 * _mom2(pc, 1, d0, d1)
          - 2.0 * _mom1(ce, 1, d0, d1) + 2.0 * _mom3(cc, 1, d0, d1))
    return h0, h1, h2, g0, g1


@_njit
def _pow_overflows(x: float) -> bool:
    """Whether CPython's ``x ** 3`` or ``x ** 4`` raises OverflowError (finite x, inf result)."""
    return math.isfinite(x) and math.isinf(math.pow(x, 4.0))


@_njit
def _ramp_fit_b(m: FloatArray, r_b: float, k_b: float, d_start: float, sigma2: float,
                occam: float) -> tuple[int, float, float, float]:
    """ChangeFit._ramp_fit_b: (code, log-evidence, d0, d1); code 0 fitted, 1 None (singular),
    else the outcome code of the error the original raises."""
    rk = r_b * k_b
    k2 = k_b * k_b
    r2 = r_b * r_b
    mb = np.empty(17)
    mb[0] = r_b * m[1] + 2.0 * k_b * m[3]  # pe
    mb[1] = r_b * m[2] + 2.0 * k_b * m[4]
    mb[2] = k_b * m[3]  # ce
    mb[3] = k_b * m[4]
    mb[4] = k_b * m[5]
    for k in range(3):  # pp
        mb[5 + k] = r2 * m[6 + k] + 4.0 * rk * m[9 + k] + 4.0 * k2 * m[13 + k]
    for k in range(4):  # pc
        mb[8 + k] = rk * m[9 + k] + 2.0 * k2 * m[13 + k]
    for k in range(5):  # cc
        mb[12 + k] = k2 * m[13 + k]
    m0 = m[0]
    d0 = d_start
    d1 = 0.0
    cur = _ramp_rss(m0, mb, d0, d1)
    for _ in range(8):
        h00, h01, h11, g0, g1 = _ramp_normal(mb, d0, d1)
        det = h00 * h11 - h01 * h01
        if h00 <= 0.0 or det <= 1e-12 * h00 * h11:
            return 1, 0.0, 0.0, 0.0
        s0 = (g0 * h11 - g1 * h01) / det
        s1 = (g1 * h00 - g0 * h01) / det
        lam = 1.0
        accepted = False
        n0 = d0
        n1 = d1
        new = cur
        for _ in range(4):
            n0, n1 = d0 - lam * s0, d1 - lam * s1
            if _pow_overflows(n0) or _pow_overflows(n1):
                return OUTCOME_OVERFLOW, 0.0, 0.0, 0.0
            new = _ramp_rss(m0, mb, n0, n1)
            if new <= cur:
                accepted = True
                break
            lam *= 0.5
        if not accepted:
            break
        d0, d1, cur = n0, n1, new
        if abs(lam * s0) < 1e-7 and abs(lam * s1) < 1e-7:
            break
    h00, h01, h11, _, _ = _ramp_normal(mb, d0, d1)
    det = h00 * h11 - h01 * h01
    if h00 <= 0.0 or det <= 1e-12 * h00 * h11:
        return 1, 0.0, 0.0, 0.0
    if det / h00 == 0.0:  # underflow: math.log(0.0) raises
        return OUTCOME_DOMAIN_ERROR, 0.0, 0.0, 0.0
    ev = -cur / (2.0 * sigma2) - 0.5 * math.log(h00) - 0.5 * math.log(det / h00) + occam
    return 0, ev, d0, d1


@_njit
def _fit_classify(p: FloatArray, s: FloatArray, r_b: float, k_b: float,
                  t_signal: float) -> int:
    """ChangeFit.classify; returns OUTCOME_NEW or the outcome code of the original's error."""
    if s[S_FIT_N] < 2.0:
        return OUTCOME_NEW
    m = s[S_MOM:S_MOM + N_MOM]
    s_rr = m[0]
    s_ra = r_b * m[1]
    s_rc = k_b * m[3]
    s_aa = r_b * r_b * m[6]
    s_ac = r_b * k_b * m[9]
    s_cc = k_b * k_b * m[13]
    if s_aa <= 0.0:
        return OUTCOME_NEW
    d_max = p[P_MAX_RATIO]
    d_a = -s_ra / s_aa
    d_a = 0.0 if d_a < 0.0 else (d_max if d_a > d_max else d_a)
    rss_a = s_rr + 2.0 * d_a * s_ra + d_a * d_a * s_aa
    s_rp = s_ra + 2.0 * s_rc
    s_pp = s_aa + 4.0 * s_ac + 4.0 * s_cc
    s_pc = s_ac + 2.0 * s_cc
    d_b = -s_rp / s_pp if s_pp > 0.0 else 0.0
    d_b = 0.0 if d_b < 0.0 else (d_max if d_b > d_max else d_b)
    q2 = s_pp - 2.0 * s_rc
    for _ in range(6):
        grad = s_rp + d_b * q2 - 3.0 * d_b * d_b * s_pc + 2.0 * math.pow(d_b, 3.0) * s_cc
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
        - 2.0 * math.pow(d_b, 3.0) * s_pc
        + math.pow(d_b, 4.0) * s_cc
    )
    curv_b = s_pp - 4.0 * d_b * s_pc + 4.0 * d_b * d_b * s_cc
    sigma2 = s[S_FIT_SIGMA2_V2]
    if 2.0 * sigma2 == 0.0:
        return OUTCOME_ZERO_DIVISION
    ev_a = -rss_a / (2.0 * sigma2) - 0.5 * math.log(s_aa)
    # (ChangeFit.classify: the ramps' priors equally wide in voltage; no falling ramp.)
    log_scale2 = math.log(s_pp) - math.log(s_aa) if s_pp > 0.0 else 0.0
    ev_b = -rss_b / (2.0 * sigma2)
    if curv_b > 0.0:
        ev_b -= 0.5 * math.log(curv_b)
    else:
        ev_b -= 0.5 * math.log(s_aa)
    ratio_a = d_a
    ratio_b = d_b
    t0 = s[S_FIT_T0_S]
    tau_now = t_signal - (t0 if t0 != 0.0 else 0.0)  # t_signal - (self.t0 or 0.0)
    rate = p[P_MAX_RATIO_RATE_PER_S]
    if rate > 0.0 and tau_now > 0.0 and s[S_FIT_N] >= 4.0:
        occam = 0.5 * math.log(2.0 * math.pi * sigma2) - math.log(2.0 * rate)
        code_a, ev_ra, d0_a, d1_a = _ramp_fit_a(m, r_b, sigma2, occam)
        if code_a > 1:
            return code_a
        if code_a == 0 and d1_a >= 0.0 and ev_ra > ev_a:
            ev_a = ev_ra
            ratio_a = _clamp(d0_a + d1_a * tau_now, d_max)
        code_b, ev_rb, d0_b, d1_b = _ramp_fit_b(m, r_b, k_b, d_b, sigma2, occam)
        if code_b > 1:
            return code_b
        ev_rb += log_scale2
        if code_b == 0 and d1_b >= 0.0 and ev_rb > ev_b:
            ev_b = ev_rb
            ratio_b = _clamp(d0_b + d1_b * tau_now, d_max)
    log_odds = ev_a - ev_b
    s[S_FIT_LOG_ODDS] = log_odds
    s[S_FIT_RATIO_A] = ratio_a
    s[S_FIT_RATIO_B] = ratio_b
    if log_odds >= 0.0:
        s[S_FIT_MODEL] = MODEL_A
        s[S_FIT_RATIO] = ratio_a
    else:
        s[S_FIT_MODEL] = MODEL_B
        s[S_FIT_RATIO] = ratio_b
    return OUTCOME_NEW


@_njit
def _learn_noise(p: FloatArray, s: FloatArray, e: float, e_c: float, dt: float, xpx: float,
                 noise: float, lim: float, frozen: bool, calibrating: bool) -> None:
    """WheelDetector._learn_noise."""
    has_prev = s[S_HAS_E_PREV] != 0.0
    e_prev = s[S_E_PREV_V]
    if has_prev and dt <= p[P_MAX_GAP_S]:
        d = e - e_prev
        d2 = 0.5 * d * d
        cap_d = 9.0 * s[S_NOISE_FAST_V2]
        if d2 > cap_d:
            d2 = cap_d
        alpha = dt / p[P_NOISE_FAST_TAU_S] if dt > 0.0 else 0.0
        if calibrating:
            a_n = 1.0 / (s[S_N_NOISE] + 2.0)
            alpha = a_n if a_n > alpha else alpha  # max(alpha, a_n)
        s[S_NOISE_FAST_V2] += alpha * (d2 - s[S_NOISE_FAST_V2])
    s[S_HAS_E_PREV] = 1.0
    s[S_E_PREV_V] = e
    if not frozen and (calibrating or xpx < noise):
        level = e_c * e_c - xpx
        if calibrating and s[S_N_NOISE] >= 10.0 and level > 9.0 * s[S_NOISE_FAST_V2]:
            level = 9.0 * s[S_NOISE_FAST_V2]
        floor = p[P_NOISE_FLOOR_V2]
        if level < floor:
            level = floor
        if calibrating:
            alpha = 1.0 / (s[S_N_NOISE] + 2.0) if s[S_N_SAMPLES] >= 10.0 else 0.0
        else:
            alpha = dt / p[P_NOISE_TAU_S]
            if alpha > 1.0:
                alpha = 1.0
        if alpha > 0.0:
            s[S_NOISE_LVL_V2] += alpha * (level - s[S_NOISE_LVL_V2])
            if has_prev:
                e_pc = _clip(e_prev, lim)
                s[S_COV1_V2] += alpha * (e_c * e_pc - s[S_COV1_V2])
            s[S_N_NOISE] += 1.0


@_njit
def _learn_baseline(p: FloatArray, s: FloatArray, voltage_v: float, current_a: float,
                    speed_rad_s: float, r_b: float, k_b: float, noise: float) -> int:
    """WheelDetector._learn_baseline; returns OUTCOME_NEW or the original's error code."""
    if s[S_BLOCK_N] == 0.0:
        s[S_BLOCK_T0_S] = s[S_T_LAST_S]
    s[S_BLOCK_KW_SUM_RAD_S] += s[S_BLOCK_N] * speed_rad_s
    s[S_BLOCK_KI_SUM_A] += s[S_BLOCK_N] * current_a
    s[S_BLOCK_N] += 1.0
    s[S_BLOCK_V_SUM_V] += voltage_v
    s[S_BLOCK_I_SUM_A] += current_a
    s[S_BLOCK_W_SUM_RAD_S] += speed_rad_s
    if s[S_T_LAST_S] - s[S_BLOCK_T0_S] < p[P_BLOCK_S] or s[S_BLOCK_N] < 3.0:
        return OUTCOME_NEW
    n_b = s[S_BLOCK_N]
    bi = s[S_BLOCK_I_SUM_A] / n_b
    bw = s[S_BLOCK_W_SUM_RAD_S] / n_b
    be = s[S_BLOCK_V_SUM_V] / n_b - r_b * bi - k_b * bw - s[S_THETA_C_V]
    # A quantised speed (steps of at least quantised_speed_rel of the no-load speed: an
    # encoder's count difference over the last telemetry period) lags by half a period, and
    # the channels are not one instant: a block whose speed or current changes reads biased
    # by up to half a sample's change of Ke w and R I (the block's least-squares slopes,
    # which a count's noise barely moves). A 25 Hz rover's baseline had read every braking as
    # a higher R. A speed that is not quantised so (an estimate, a filtered reading: steps far
    # smaller, or never the same reading twice while turning) is taken as sampled with the
    # current and voltage: there the transients teach the baseline most.
    timing = 0.0
    if s[S_Q_W_RAD_S] >= p[P_QUANT_W_RAD_S] and s[S_W_REPEATED] != 0.0:
        k_mid = 0.5 * (n_b - 1.0)
        k_ss = n_b * (n_b * n_b - 1.0) / 12.0
        lag_w = 0.5 * k_b * (s[S_BLOCK_KW_SUM_RAD_S] - k_mid * s[S_BLOCK_W_SUM_RAD_S]) / k_ss
        lag_i = 0.5 * r_b * (s[S_BLOCK_KI_SUM_A] - k_mid * s[S_BLOCK_I_SUM_A]) / k_ss
        timing = lag_w * lag_w + lag_i * lag_i
        # The speed's own lag is known (half a period): the block mean is corrected for it, and
        # its size, the lag's uncertainty, is kept as noise of the block. (An absurd speed
        # whose products overflow is left to the block as it was.)
        if math.isfinite(timing):
            be -= lag_w
        else:
            timing = 0.0
    _clear_block(s)
    p00 = s[S_P00]
    p11 = s[S_P11]
    p22 = s[S_P22]
    p01 = s[S_P01]
    p02 = s[S_P02]
    p12 = s[S_P12]
    # A regressor within a sensor's offset of zero tells its parameter nothing: it still
    # predicts, but the block does not learn that parameter, and the prediction's uncertainty
    # counts as noise.
    unexcited = 0.0
    if abs(bi) < p[P_EXCITE_I_A]:
        unexcited += bi * bi * p00
        bi = 0.0
    if abs(bw) < p[P_EXCITE_W_RAD_S]:
        unexcited += bw * bw * p11
        bw = 0.0
    bx0 = p00 * bi + p01 * bw + p02
    bx1 = p01 * bi + p11 * bw + p12
    bx2 = p02 * bi + p12 * bw + p22
    b_var = noise / n_b + unexcited + timing + bi * bx0 + bw * bx1 + bx2
    if b_var < 0.0:
        return OUTCOME_DOMAIN_ERROR
    b_lim = p[P_CLIP_SIGMA] * math.sqrt(b_var)
    be = _clip(be, b_lim)
    if b_var == 0.0:
        return OUTCOME_ZERO_DIVISION
    k0 = bx0 / b_var
    k1 = bx1 / b_var
    k2 = bx2 / b_var
    s[S_THETA_R_OHM] = r_b + k0 * be
    s[S_THETA_K_V_S_RAD] = k_b + k1 * be
    s[S_THETA_C_V] += k2 * be
    s[S_P00] = p00 - k0 * bx0
    s[S_P01] = p01 - k0 * bx1
    s[S_P02] = p02 - k0 * bx2
    s[S_P11] = p11 - k1 * bx1
    s[S_P12] = p12 - k1 * bx2
    s[S_P22] = p22 - k2 * bx2
    return OUTCOME_NEW


@_njit
def _sample(p: FloatArray, s: FloatArray, hb: FloatArray, t_s: float, current_a: float,
            speed_rad_s: float, voltage_v: float) -> int:
    """WheelDetector.update on one channel's rows; returns an OUTCOME_* code."""
    if (s[S_HAS_LAST_FRAME] != 0.0 and t_s == s[S_LAST_T_S]
            and current_a == s[S_LAST_CURRENT_A] and speed_rad_s == s[S_LAST_SPEED_RAD_S]
            and voltage_v == s[S_LAST_VOLTAGE_V] and s[S_HAS_VERDICT] != 0.0):
        return OUTCOME_IGNORED
    if not (math.isfinite(t_s) and math.isfinite(current_a) and math.isfinite(speed_rad_s)
            and math.isfinite(voltage_v)):
        if s[S_HAS_VERDICT] != 0.0:
            return OUTCOME_IGNORED
        return OUTCOME_NONFINITE_FIRST
    if s[S_HAS_LAST_FRAME] != 0.0:
        d_w = abs(speed_rad_s - s[S_LAST_SPEED_RAD_S])
        if d_w != 0.0 and d_w < s[S_Q_W_RAD_S]:
            s[S_Q_W_RAD_S] = d_w
        elif d_w == 0.0 and abs(speed_rad_s) >= p[P_EXCITE_W_RAD_S]:
            s[S_W_REPEATED] = 1.0
    s[S_HAS_LAST_FRAME] = 1.0
    s[S_LAST_T_S] = t_s
    s[S_LAST_CURRENT_A] = current_a
    s[S_LAST_SPEED_RAD_S] = speed_rad_s
    s[S_LAST_VOLTAGE_V] = voltage_v
    i_a = current_a
    w = speed_rad_s
    # Clock: telemetry time only, never backwards.
    if s[S_HAS_T_FIRST] == 0.0:
        s[S_HAS_T_FIRST] = 1.0
        s[S_T_FIRST_S] = t_s
        dt = 0.0
        s[S_T_LAST_S] = t_s
    elif t_s > s[S_T_LAST_S]:
        dt = t_s - s[S_T_LAST_S]
        s[S_T_LAST_S] = t_s
    else:
        dt = 0.0
    max_gap = p[P_MAX_GAP_S]
    if dt > max_gap:
        _restart_tests(s)
    # 1. Baseline prediction.
    p00 = s[S_P00]
    p11 = s[S_P11]
    p22 = s[S_P22]
    p01 = s[S_P01]
    p02 = s[S_P02]
    p12 = s[S_P12]
    h = p[P_THRESHOLD]
    calibrating = s[S_CALIBRATING] != 0.0
    stat = (s[S_CUSUM_A] if s[S_CUSUM_A] > s[S_CUSUM_B] else s[S_CUSUM_B]) / h
    frozen = not calibrating and stat >= p[P_GATE_FRACTION]
    if dt > 0.0 and not frozen:
        grow = dt + dt * dt
        ra = p[P_RATE_R_OHM_PER_S]
        rb = p[P_RATE_K_V_S_RAD_PER_S]
        rc = p[P_RATE_C_V_PER_S]
        p00 += ra * ra * grow
        p11 += rb * rb * grow
        p22 += rc * rc * grow
        cap0 = p[P_CAP_R_OHM2]
        cap1 = p[P_CAP_K_V2_S2_RAD2]
        cap2 = p[P_CAP_C_V2]
        if p00 > cap0:
            sc = math.sqrt(cap0 / p00)
            p00 = cap0
            p01 *= sc
            p02 *= sc
        if p11 > cap1:
            sc = math.sqrt(cap1 / p11)
            p11 = cap1
            p01 *= sc
            p12 *= sc
        if p22 > cap2:
            sc = math.sqrt(cap2 / p22)
            p22 = cap2
            p02 *= sc
            p12 *= sc
    # 2. Innovation and its variance.
    r_b = s[S_THETA_R_OHM]
    k_b = s[S_THETA_K_V_S_RAD]
    e = voltage_v - r_b * i_a - k_b * w - s[S_THETA_C_V]
    px0 = p00 * i_a + p01 * w + p02
    px1 = p01 * i_a + p11 * w + p12
    px2 = p02 * i_a + p12 * w + p22
    xpx = i_a * px0 + w * px1 + px2
    lvl = s[S_NOISE_LVL_V2]
    fast = s[S_NOISE_FAST_V2]
    noise = lvl if lvl > fast else fast
    # 3b. Lag-one correlation inflates the effective variance.
    if lvl > 0.0:
        rho = s[S_COV1_V2] / lvl
        if rho > 0.0:
            max_infl = p[P_MAX_INFLATION]
            infl = (1.0 + rho) / (1.0 - rho) if rho < 0.99 else max_infl
            noise *= infl if infl < max_infl else max_infl
    s_test = noise + p[P_MARGIN2] * xpx
    if s_test < 0.0:
        return OUTCOME_DOMAIN_ERROR
    lim = p[P_CLIP_SIGMA] * math.sqrt(s_test)
    e_c = _clip(e, lim)
    # 3. Noise.
    _learn_noise(p, s, e, e_c, dt, xpx, noise, lim, frozen, calibrating)
    # 4. Sequential tests along the two fault signatures (previous samples' smoothing).
    i_s = s[S_I_SMOOTH_A]
    w_s = s[S_W_SMOOTH_RAD_S]
    # (By that smoothed speed too: one encoder count of creep is no turning.)
    turning = abs(w_s) >= p[P_EXCITE_W_RAD_S]
    if not calibrating:
        g_a = -p[P_DESIGN_RATIO_A] * r_b * i_s
        g_b = -p[P_DESIGN_RATIO_B] * (r_b * i_s + 2.0 * k_b * w_s)
        if noise < 0.0:
            return OUTCOME_DOMAIN_ERROR
        allow = p[P_BIAS_ALLOWANCE_SIGMA] * math.sqrt(noise)
        if s_test == 0.0:
            return OUTCOME_ZERO_DIVISION
        s_a = s[S_CUSUM_A] + (g_a * e_c - 0.5 * g_a * g_a - abs(g_a) * allow) / s_test
        s_b = s[S_CUSUM_B] + (g_b * e_c - 0.5 * g_b * g_b - abs(g_b) * allow) / s_test
        cap = p[P_CUSUM_CAP]
        s_a = 0.0 if s_a < 0.0 else (cap if s_a > cap else s_a)
        s_b = 0.0 if s_b < 0.0 else (cap if s_b > cap else s_b)
        s[S_CUSUM_A] = s_a
        s[S_CUSUM_B] = s_b
        stat = (s_a if s_a > s_b else s_b) / h
        # history.append((t_last, e, i_a, w)) on the ring buffer
        n_hist = hb.shape[0]
        head = int(s[S_HIST_HEAD])
        hb[head, H_T_S] = s[S_T_LAST_S]
        hb[head, H_E_V] = e
        hb[head, H_CURRENT_A] = i_a
        hb[head, H_SPEED_RAD_S] = w
        s[S_HIST_HEAD] = (head + 1) % n_hist
        if s[S_HIST_COUNT] < n_hist:
            s[S_HIST_COUNT] += 1.0
        if abs(r_b * i_a) > 3.0 * math.sqrt(noise):
            s[S_T_SIGNAL_S] = s[S_T_LAST_S]
        if stat == 0.0:
            if s[S_FIT_N] != 0.0:
                _fit_clear(s)
        else:
            if s[S_FIT_PLACED] != 0.0:
                _fit_accumulate(s, s[S_T_LAST_S] - s[S_FIT_T0_S], e, i_a, w)
            elif stat >= p[P_SUSPECT_FRACTION]:
                _fit_place(s, hb, r_b, k_b, noise)
            if s[S_FIT_PLACED] != 0.0:
                code = _fit_classify(p, s, r_b, k_b, s[S_T_SIGNAL_S])
                if code != OUTCOME_NEW:
                    return code
    # Smoothed regressors for the next sample's signatures.
    if s[S_N_SMOOTH] == 0.0 or dt > max_gap:
        s[S_I_SMOOTH_A] = i_a
        s[S_W_SMOOTH_RAD_S] = w
    else:
        a_s = dt / (p[P_SMOOTH_TAU_S] + dt)
        s[S_I_SMOOTH_A] += a_s * (i_a - s[S_I_SMOOTH_A])
        s[S_W_SMOOTH_RAD_S] += a_s * (w - s[S_W_SMOOTH_RAD_S])
    s[S_N_SMOOTH] += 1.0
    s[S_P00] = p00
    s[S_P11] = p11
    s[S_P22] = p22
    s[S_P01] = p01
    s[S_P02] = p02
    s[S_P12] = p12
    # 1b. Baseline measurement update (not while a test is raised), on block means.
    if not calibrating and (frozen or stat >= p[P_GATE_FRACTION]) or dt > max_gap:
        if s[S_BLOCK_N] != 0.0:
            _clear_block(s)
    else:
        code = _learn_baseline(p, s, voltage_v, i_a, w, r_b, k_b, noise)
        if code != OUTCOME_NEW:
            return code
    s[S_N_SAMPLES] += 1.0
    if calibrating and turning and dt <= max_gap:
        s[S_MOVING_S] += dt
    if calibrating and (t_s - s[S_T_FIRST_S] >= p[P_CALIBRATION_S]
                        and s[S_N_SAMPLES] >= p[P_CALIBRATION_MIN_SAMPLES]
                        and s[S_MOVING_S] >= p[P_CALIBRATION_S]):
        s[S_CALIBRATING] = 0.0
        calibrating = False
    # 5. Verdict.
    suspect_fraction = p[P_SUSPECT_FRACTION]
    if calibrating:
        status = STATUS_CALIBRATING
    elif stat >= 1.0:
        status = STATUS_FAULT
    elif stat >= suspect_fraction:
        status = STATUS_SUSPECT
    else:
        status = STATUS_HEALTHY
    suspect = stat >= suspect_fraction and not calibrating
    if noise < 0.0 or s[S_NOISE_FAST_V2] < 0.0:
        return OUTCOME_DOMAIN_ERROR
    v = S_VERDICT
    s[v + V_T_S] = s[S_T_LAST_S]
    s[v + V_STATUS] = status
    s[v + V_RESIDUAL_V] = e
    s[v + V_RESIDUAL_SIGMA_V] = math.sqrt(s_test)
    s[v + V_STATISTIC] = stat
    if suspect:
        s[v + V_MODEL] = s[S_FIT_MODEL]
        s[v + V_RATIO] = s[S_FIT_RATIO]
        s[v + V_MODEL_LOG_ODDS] = s[S_FIT_LOG_ODDS]
        s[v + V_CHANGE_T_S] = s[S_FIT_T0_S]
        s[v + V_RATIO_A] = s[S_FIT_RATIO_A]
        s[v + V_RATIO_B] = s[S_FIT_RATIO_B]
    else:
        s[v + V_MODEL] = MODEL_NONE
        s[v + V_RATIO] = np.nan
        s[v + V_MODEL_LOG_ODDS] = 0.0
        s[v + V_CHANGE_T_S] = np.nan
        s[v + V_RATIO_A] = np.nan
        s[v + V_RATIO_B] = np.nan
    s[v + V_NOISE_V] = math.sqrt(noise)
    s[v + V_RESISTANCE_OHM] = s[S_THETA_R_OHM]
    s[v + V_EMF_CONSTANT_V_S_RAD] = s[S_THETA_K_V_S_RAD]
    s[v + V_NOISE_FAST_V] = math.sqrt(s[S_NOISE_FAST_V2])
    s[S_HAS_VERDICT] = 1.0
    return OUTCOME_NEW


# The entry points, each compiled for exactly one signature (on first use; cached on disk).
_STEP_SIG = ("int64(float64[::1], float64[:, ::1], float64[:, :, ::1], int64, "
             "float64, float64, float64, float64)")
_RUN_SIG = ("void(float64[::1], float64[:, ::1], float64[:, :, ::1], int8[::1], int64[::1], "
            "float64[::1], float64[::1], float64[::1], float64[::1], float64[:, ::1], int8[::1])")
_RESET_SIG = "void(float64[::1], float64[:, ::1], int64, int64)"
_GAP_SIG = "void(float64[:, ::1], int64)"


@_njit
def _step_kernel(p: FloatArray, state: FloatArray, hist: FloatArray, ch: int, t_s: float,
                 current_a: float, speed_rad_s: float, voltage_v: float) -> int:
    """One sample of channel ``ch``; returns an OUTCOME_* code."""
    return _sample(p, state[ch], hist[ch], t_s, current_a, speed_rad_s, voltage_v)


@_njit
def _run_kernel(p: FloatArray, state: FloatArray, hist: FloatArray, op: Int8Array,
                chan: npt.NDArray[np.int64], t_s: FloatArray, current_a: FloatArray,
                speed_rad_s: FloatArray, voltage_v: FloatArray, out: FloatArray,
                outcome: Int8Array) -> None:
    """All operations in order; ``out[:, k]`` the channel's verdict row after operation k."""
    for k in range(op.shape[0]):
        ch = chan[k]
        s = state[ch]
        code = op[k]
        if code == OP_SAMPLE:
            outcome[k] = _sample(p, s, hist[ch], t_s[k], current_a[k], speed_rad_s[k],
                                 voltage_v[k])
        elif code == OP_GAP:
            _note_gap(s)
            outcome[k] = OUTCOME_OP
        else:
            _reset(p, s)
            outcome[k] = OUTCOME_OP
        for f in range(N_VERDICT):
            out[f, k] = s[S_VERDICT + f]


@_njit
def _reset_kernel(p: FloatArray, state: FloatArray, lo: int, hi: int) -> None:
    """Reset channels ``lo`` to ``hi - 1``."""
    for ch in range(lo, hi):
        _reset(p, state[ch])


@_njit
def _gap_kernel(state: FloatArray, ch: int) -> None:
    """note_gap of channel ``ch``."""
    _note_gap(state[ch])


# -- the FDI's quiet path (ground_station/fdi_batch.py) ----------------------------------------
# Here, beside _sample, which it calls: numba's disk cache is keyed on this file.

# event kinds (as ground_station.frontend writes them)
EV_MOTOR = 1
EV_THERMAL = 2
EV_TICK = 3

# what stopped the kernel
STOP_END = 0  # every event done
STOP_SAMPLE = 1  # on_sample takes the event whole
STOP_AFTER_DETECTOR = 2  # _after_detector goes on from the detector's verdict
STOP_ERROR = 3  # the detector's arithmetic failed (WheelDetector.update raises)
STOP_TICK = 4  # on_tick takes the event
STOP_THERMAL = 5  # on_temperature takes a wheel's first temperature
STOP_BLOCK = 6  # the sample ends an estimator block: _from_estimator goes on from there
STOP_FULL = 7  # the wheel's ring of recent samples is full: RecentStore.reserve, then go on

# global floats
G_T = 0  # RoverFdi._t, nan for None
G_ROVER_RATE_T = 1
G_ROVER_GOOD = 2
G_ROVER_BAD = 3
G_ROVER_CLOCK = 4
G_ROVER_OK = 5
G_MAX_LATE = 6
G_LOST_AFTER = 7
G_TAU = 8
G_CORRUPT_HZ = 9
G_CORRUPT_FRACTION = 10
G_HORIZON = 11
G_RECENT_MIN = 12
G_DEFERRED = 13  # block ends the kernel left for later (rows of the deferred array)
N_FDI_G = 14

# per-wheel floats
W_T_LAST = 0
W_RATE_T = 1
W_GOOD = 2
W_BAD = 3
W_LOST_CLOCK = 4
W_SHORT_CLOCK = 5
W_CORRUPT_CLOCK = 6
W_I = 7
W_W = 8
W_V = 9
W_T0 = 10
W_SI = 11
W_SW = 12
W_SV = 13
W_DI = 14
W_DW = 15
W_QI = 16
W_QW = 17
W_PREV_I = 18
W_PREV_W = 19
W_BLOCK_END = 20
W_TEMP = 21  # the newest winding temperature the kernel took (degC; I_TEMP_SET)
N_FDI_W = 22

# per-wheel integers
I_STEADY = 0
I_TICK_OK = 1
I_FRAMES = 2
I_N = 3
I_HAS_PREV = 4
I_QUIET = 5
I_DIRTY = 6
I_HAS_T_LAST = 7
I_BLOCK_MIN = 8
I_CHANNEL = 9
I_MOVED = 10  # the wheel's newest time and values moved (a sample got past the detector)
I_TEMP_KNOWN = 11  # the wheel has a temperature (a new one changes no meaning: the kernel's)
I_TEMP_SET = 12  # the kernel took a temperature (W_TEMP)
I_DEFER_LEFT = 13  # the wheel's block ends the kernel may still leave for later
N_FDI_I = 14

# A deferred block end (a row of the deferred array): the event, the estimator's block as it
# was before the event's sample (the state RoverFdi._from_estimator starts from: its count,
# whether it has a previous sample, and W_T0..W_PREV_W in their order), the temperature the
# kernel had taken then, and the detector's verdict after the sample.
D_EVENT = 0
D_N = 1
D_HAS_PREV = 2
D_TEMP_SET = 3
D_TEMP = 4
D_BLOCK = 5
N_BLOCK = W_PREV_W + 1 - W_T0
D_VERDICT = D_BLOCK + N_BLOCK
N_DEFERRED = D_VERDICT + N_VERDICT


@_njit
def _decayed(t, rate_t, good, bad, tau):
    """A corrupt-frame rate's counts decayed from ``rate_t`` to ``t`` (``_Rate.advance``)."""
    if t > rate_t:
        decay = math.exp(-(t - rate_t) / tau)
        return good * decay, bad * decay
    return good, bad


@_njit
def _corrupt_active(good, bad, g):
    """``RoverFdi._corrupt_update``'s test: corrupt frames fast enough and a large enough
    share of the frames."""
    total = good + bad
    return (bad / g[G_TAU] >= g[G_CORRUPT_HZ] and total > 0
            and bad / total >= g[G_CORRUPT_FRACTION])


@_njit
def _fdi_kernel(e, n_ev, ev_kind, ev_slot, ev_t, ev_v, g, fw, iw, p, state, hist, rbuf, rhc,
                deferred):
    """Events ``e..n_ev-1`` while they are quiet (module docstring); return ``(the first event
    that is not, why: STOP_*, the detector's outcome code)``. A quiet block end of a wheel with
    ``I_DEFER_LEFT`` goes into ``deferred`` (``G_DEFERRED`` rows) and the kernel goes on."""
    never = -math.inf
    while e < n_ev:
        kind = ev_kind[e]
        t = ev_t[e]
        if kind == EV_TICK:
            # checks first, nothing changed until every wheel is known quiet
            for w in range(4):
                if iw[w, I_TICK_OK] == 0:
                    return e, STOP_TICK, 0
                if iw[w, I_HAS_T_LAST] != 0 and t - fw[w, W_T_LAST] > g[G_LOST_AFTER]:
                    return e, STOP_TICK, 0
                rate_t = fw[w, W_RATE_T]
                if rate_t != never:
                    good, bad = _decayed(t, rate_t, fw[w, W_GOOD], fw[w, W_BAD], g[G_TAU])
                    if _corrupt_active(good, bad, g):
                        return e, STOP_TICK, 0
            if g[G_ROVER_OK] == 0.0:
                return e, STOP_TICK, 0
            rate_t = g[G_ROVER_RATE_T]
            if rate_t != never:
                good, bad = _decayed(t, rate_t, g[G_ROVER_GOOD], g[G_ROVER_BAD], g[G_TAU])
                if _corrupt_active(good, bad, g):
                    return e, STOP_TICK, 0
            # quiet: on_tick's clocks and decays
            if math.isnan(g[G_T]) or t > g[G_T]:
                g[G_T] = t
            for w in range(4):
                if iw[w, I_HAS_T_LAST] != 0 and not t < fw[w, W_LOST_CLOCK]:
                    fw[w, W_LOST_CLOCK] = t
                rate_t = fw[w, W_RATE_T]
                if rate_t != never:
                    fw[w, W_GOOD], fw[w, W_BAD] = _decayed(t, rate_t, fw[w, W_GOOD],
                                                           fw[w, W_BAD], g[G_TAU])
                    if t > rate_t:
                        fw[w, W_RATE_T] = t
                    if not t < fw[w, W_CORRUPT_CLOCK]:
                        fw[w, W_CORRUPT_CLOCK] = t
                iw[w, I_DIRTY] = 1
            rate_t = g[G_ROVER_RATE_T]
            if rate_t != never:
                g[G_ROVER_GOOD], g[G_ROVER_BAD] = _decayed(t, rate_t, g[G_ROVER_GOOD],
                                                           g[G_ROVER_BAD], g[G_TAU])
                if t > rate_t:
                    g[G_ROVER_RATE_T] = t
                if not t < g[G_ROVER_CLOCK]:
                    g[G_ROVER_CLOCK] = t
            e += 1
            continue
        if kind == EV_THERMAL:
            # RoverFdi.on_temperature of a wheel whose temperature is known already: the value
            # alone changes (a first one changes what the estimate's R means: Python's)
            w = ev_slot[e] - 4
            if iw[w, I_TEMP_KNOWN] == 0:
                return e, STOP_THERMAL, 0
            v = ev_v[e, 0]
            if math.isfinite(t) and math.isfinite(v):
                fw[w, W_TEMP] = v
                iw[w, I_TEMP_SET] = 1
                iw[w, I_DIRTY] = 1
            e += 1
            continue
        if kind != EV_MOTOR:
            return e, STOP_THERMAL, 0
        w = ev_slot[e]
        if iw[w, I_STEADY] == 0:
            return e, STOP_SAMPLE, 0
        t_last = fw[w, W_T_LAST]
        if t < t_last - g[G_MAX_LATE]:
            return e, STOP_SAMPLE, 0
        if rhc[w, 1] >= rbuf.shape[1]:
            return e, STOP_FULL, 0
        n = iw[w, I_N]
        t0 = t if n == 0 else fw[w, W_T0]
        block_end = not (t - t0 < fw[w, W_BLOCK_END] or n + 1 < iw[w, I_BLOCK_MIN])
        current = ev_v[e, 0]
        speed = ev_v[e, 1]
        voltage = ev_v[e, 2]
        # on_sample up to the detector
        if math.isnan(g[G_T]) or t > g[G_T]:
            g[G_T] = t
        iw[w, I_FRAMES] += 1
        iw[w, I_DIRTY] = 1
        rate_t = fw[w, W_RATE_T]
        if rate_t == never:
            fw[w, W_RATE_T] = t
        elif t > rate_t:
            fw[w, W_GOOD], fw[w, W_BAD] = _decayed(t, rate_t, fw[w, W_GOOD], fw[w, W_BAD],
                                                   g[G_TAU])
            fw[w, W_RATE_T] = t
        fw[w, W_GOOD] += 1.0
        if not t < fw[w, W_LOST_CLOCK]:
            fw[w, W_LOST_CLOCK] = t
        ch = iw[w, I_CHANNEL]
        outcome = _sample(p, state[ch], hist[ch], t, current, speed, voltage)
        if outcome > OUTCOME_IGNORED:
            return e, STOP_ERROR, outcome
        if (state[ch, S_VERDICT + V_STATUS] == STATUS_FAULT
                or state[ch, S_VERDICT + V_MODEL] != MODEL_NONE):
            return e, STOP_AFTER_DETECTOR, outcome
        # the quiet rest: recent samples, newest time and values, the estimator's block
        cap = rbuf.shape[1]
        head = rhc[w, 0]
        count = rhc[w, 1]
        k = (head + count) % cap
        rbuf[w, k, 0] = t
        rbuf[w, k, 1] = current
        rbuf[w, k, 2] = speed
        count += 1
        recent_min = np.int64(g[G_RECENT_MIN])
        if count > recent_min:
            horizon = t - g[G_HORIZON]
            while count > recent_min and rbuf[w, head, 0] < horizon:
                head = (head + 1) % cap
                count -= 1
        rhc[w, 0] = head
        rhc[w, 1] = count
        if t > t_last:
            fw[w, W_T_LAST] = t
        fw[w, W_I] = current
        fw[w, W_W] = speed
        fw[w, W_V] = voltage
        iw[w, I_MOVED] = 1
        if block_end:
            # The estimator's block and what follows it are RoverFdi._from_estimator's. While
            # the wheel cannot reach its nominal hold by these blocks (I_DEFER_LEFT, whatever
            # they conclude) they end in its quiet path, and nothing the kernel does reads
            # what they conclude: they are left for later, in order, and the kernel goes on
            # with the block the estimator starts after this sample.
            k = np.int64(g[G_DEFERRED])
            if (iw[w, I_DEFER_LEFT] <= 0 or k >= deferred.shape[0]
                    or not (math.isfinite(t) and math.isfinite(current)
                            and math.isfinite(speed) and math.isfinite(voltage))):
                # (MotorEstimator.update takes no non-finite sample: Python's, as before)
                return e, STOP_BLOCK, outcome
            deferred[k, D_EVENT] = e
            deferred[k, D_N] = n
            deferred[k, D_HAS_PREV] = iw[w, I_HAS_PREV]
            deferred[k, D_TEMP_SET] = iw[w, I_TEMP_SET]
            deferred[k, D_TEMP] = fw[w, W_TEMP]
            for j in range(N_BLOCK):
                deferred[k, D_BLOCK + j] = fw[w, W_T0 + j]
            for j in range(N_VERDICT):
                deferred[k, D_VERDICT + j] = state[ch, S_VERDICT + j]
            g[G_DEFERRED] = k + 1
            iw[w, I_DEFER_LEFT] -= 1
        if n == 0:
            fw[w, W_T0] = t
        iw[w, I_N] = n + 1
        fw[w, W_SI] += current
        fw[w, W_SW] += speed
        fw[w, W_SV] += voltage
        if iw[w, I_HAS_PREV] != 0:
            d_i = current - fw[w, W_PREV_I]
            d_w = speed - fw[w, W_PREV_W]
            fw[w, W_DI] += d_i * d_i
            fw[w, W_DW] += d_w * d_w
            if d_i != 0.0 and abs(d_i) < fw[w, W_QI]:
                fw[w, W_QI] = abs(d_i)
            if d_w != 0.0 and abs(d_w) < fw[w, W_QW]:
                fw[w, W_QW] = abs(d_w)
        fw[w, W_PREV_I] = current
        fw[w, W_PREV_W] = speed
        iw[w, I_HAS_PREV] = 1
        if block_end:
            # (a deferred block end: MotorEstimator.update's _clear_block; the resolutions stay)
            iw[w, I_N] = 0
            fw[w, W_T0] = 0.0
            fw[w, W_SI] = fw[w, W_SW] = fw[w, W_SV] = 0.0
            fw[w, W_DI] = fw[w, W_DW] = 0.0
            iw[w, I_HAS_PREV] = 0
            fw[w, W_PREV_I] = 0.0
            fw[w, W_PREV_W] = 0.0
        if not t < fw[w, W_SHORT_CLOCK]:
            fw[w, W_SHORT_CLOCK] = t
        iw[w, I_QUIET] += 1
        e += 1
    return e, STOP_END, 0



_compiled_once: list[bool] = []


def _compile() -> None:
    """Compile the entry points for their one signature each (or load them from the cache).

    With ``NUMBA_DISABLE_JIT=1`` the kernel runs as plain Python (slow; for debugging).
    """
    if not _compiled_once and not getattr(numba_config, "DISABLE_JIT", 0):
        _step_kernel.compile(_STEP_SIG)
        _run_kernel.compile(_RUN_SIG)
        _reset_kernel.compile(_RESET_SIG)
        _gap_kernel.compile(_GAP_SIG)
        _compiled_once.append(True)


# -- Python side ----------------------------------------------------------------------------------

_STATUS_OF = {float(k): status for k, status in enumerate(STATUS_CODES)}
_MODEL_OF = {float(k): model for k, model in enumerate(MODEL_CODES)}


# WheelVerdict is built once per sample on the live path: its frozen __init__ sets each of the
# 15 fields through object.__setattr__ (~1.7 us in all); the slot setters build the very same
# object (equal, same repr and hash) in about half that (protocols.telemetry.frozen_slot_setters).
(_SET_T, _SET_STATUS, _SET_RESIDUAL, _SET_SIGMA, _SET_STAT, _SET_MODEL, _SET_RATIO, _SET_ODDS,
 _SET_NOISE, _SET_R, _SET_K, _SET_CHANGE, _SET_RATIO_A, _SET_RATIO_B,
 _SET_NOISE_FAST) = frozen_slot_setters(WheelVerdict)
_new_object = object.__new__


def _make_verdict(row: list[float]) -> WheelVerdict:
    """The WheelVerdict of a verdict row (N_VERDICT Python floats) that holds a verdict."""
    (t_s, status, residual_v, sigma_v, stat, model, ratio, log_odds, noise_v, r_ohm, k_v_s_rad,
     change_t_s, ratio_a, ratio_b, noise_fast_v) = row
    short = _MODEL_OF.get(model)
    v = _new_object(WheelVerdict)
    _SET_T(v, t_s)
    _SET_STATUS(v, _STATUS_OF[status])
    _SET_RESIDUAL(v, residual_v)
    _SET_SIGMA(v, sigma_v)
    _SET_STAT(v, stat)
    _SET_ODDS(v, log_odds)
    _SET_NOISE(v, noise_v)
    _SET_R(v, r_ohm)
    _SET_K(v, k_v_s_rad)
    _SET_CHANGE(v, None if change_t_s != change_t_s else change_t_s)
    _SET_NOISE_FAST(v, noise_fast_v)
    if short is None:
        _SET_MODEL(v, None)
        _SET_RATIO(v, None)
        _SET_RATIO_A(v, None)
        _SET_RATIO_B(v, None)
    else:
        _SET_MODEL(v, short)
        _SET_RATIO(v, ratio)
        _SET_RATIO_A(v, ratio_a)
        _SET_RATIO_B(v, ratio_b)
    return v


def _verdict_of(row: list[float]) -> WheelVerdict | None:
    """The WheelVerdict of a verdict row, None for no verdict (status STATUS_NONE)."""
    return None if row[V_STATUS] < 0.0 else _make_verdict(row)


def _raise_for(outcome: int) -> NoReturn:
    """Raise what WheelDetector.update raises for an error outcome."""
    if outcome == OUTCOME_NONFINITE_FIRST:
        raise ConfigError("the first sample must be finite")
    if outcome == OUTCOME_DOMAIN_ERROR:
        raise ValueError("math domain error")
    if outcome == OUTCOME_OVERFLOW:
        raise OverflowError(34, "Numerical result out of range")
    if outcome == OUTCOME_ZERO_DIVISION:
        raise ZeroDivisionError("float division by zero")
    raise AssertionError(f"unexpected outcome {outcome}")


@dataclass(frozen=True)
class VerdictArrays:
    """The verdicts of :meth:`DetectorBank.run`, one row per operation, as arrays.

    Row ``k`` holds the verdict of operation ``k``'s channel *after* the operation: for a sample
    the verdict :meth:`DetectorBank.update` would have returned (the previous one for a
    duplicate or non-finite sample); after ``note_gap`` the channel's unchanged verdict; after a
    reset, or while a channel has none, no verdict: ``status`` ``STATUS_NONE`` (-1), ``model``
    -1 and every float NaN. ``status``: -1 none, 0 calibrating, 1 healthy, 2 suspect, 3 fault;
    ``model``: -1 none, 0 A, 1 B. ``ratio``, ``ratio_a``, ``ratio_b`` are None (stored NaN)
    exactly when ``model`` is -1; ``change_t_s`` NaN means None. ``outcome`` says what the
    operation did (``OUTCOME_*``: 0 new verdict, 1 sample ignored, 2-5 the sample raised in
    WheelDetector, 6 note_gap or reset).
    """

    t_s: FloatArray
    status: Int8Array
    residual_v: FloatArray
    residual_sigma_v: FloatArray
    statistic: FloatArray
    model: Int8Array
    ratio: FloatArray
    model_log_odds: FloatArray
    noise_v: FloatArray
    resistance_ohm: FloatArray
    emf_constant_v_s_rad: FloatArray
    change_t_s: FloatArray
    ratio_a: FloatArray
    ratio_b: FloatArray
    noise_fast_v: FloatArray
    outcome: Int8Array

    @classmethod
    def _of(cls, out: FloatArray, outcome: Int8Array) -> VerdictArrays:
        return cls(out[V_T_S], out[V_STATUS].astype(np.int8), out[V_RESIDUAL_V],
                   out[V_RESIDUAL_SIGMA_V], out[V_STATISTIC], out[V_MODEL].astype(np.int8),
                   out[V_RATIO], out[V_MODEL_LOG_ODDS], out[V_NOISE_V], out[V_RESISTANCE_OHM],
                   out[V_EMF_CONSTANT_V_S_RAD], out[V_CHANGE_T_S], out[V_RATIO_A],
                   out[V_RATIO_B], out[V_NOISE_FAST_V], outcome)

    def __len__(self) -> int:
        return int(self.t_s.shape[0])

    def verdict(self, k: int) -> WheelVerdict | None:
        """Row ``k`` as a WheelVerdict (None where the channel had no verdict)."""
        return _verdict_of([
            float(self.t_s[k]), float(self.status[k]), float(self.residual_v[k]),
            float(self.residual_sigma_v[k]), float(self.statistic[k]), float(self.model[k]),
            float(self.ratio[k]), float(self.model_log_odds[k]), float(self.noise_v[k]),
            float(self.resistance_ohm[k]), float(self.emf_constant_v_s_rad[k]),
            float(self.change_t_s[k]), float(self.ratio_a[k]), float(self.ratio_b[k]),
            float(self.noise_fast_v[k])])


class RejectedSamples(ConfigError):
    """:meth:`DetectorBank.run` met samples that WheelDetector.update would have raised on.

    Every operation was still processed, in order: a rejected non-finite first sample changed
    nothing (as the ConfigError of WheelDetector), an arithmetic error (only settings far
    outside the intended ranges get there) left the channel as WheelDetector leaves itself
    when it raises. ``verdicts`` holds the whole result, ``rows`` the rejected rows (their
    ``verdicts.outcome`` says why).
    """

    def __init__(self, verdicts: VerdictArrays, rows: npt.NDArray[np.intp]) -> None:
        k = int(rows[0])
        super().__init__(f"{rows.size} sample(s) rejected, the first at row {k} "
                         f"(outcome {int(verdicts.outcome[k])})")
        self.verdicts = verdicts
        self.rows = rows


class DetectorBank:
    """``n_channels`` independent WheelDetectors (one per wheel of each rover), in arrays.

    Channel ``ch`` behaves exactly as its own :class:`~ground_station.detector.WheelDetector`
    with the same config: :meth:`update`, :meth:`reset`, :meth:`note_gap` and :meth:`verdict`
    mirror its methods, :meth:`run` processes a whole batch in one compiled call.

    >>> bank = DetectorBank(n_channels=2)
    >>> bank.update(1, 0.0, 0.36, 15.9, 7.0).status   # ch, t_s, current_a, speed_rad_s, voltage_v
    <WheelStatus.CALIBRATING: 'calibrating'>
    >>> bank.verdict(0) is None
    True
    """

    def __init__(self, config: DetectorConfig | None = None, n_channels: int = 4) -> None:
        self.config = config or DetectorConfig()
        self._params = params_of(self.config)
        _compile()
        self.n_channels = 0
        self._state = np.zeros((0, N_STATE))
        self._hist = np.zeros((0, self.config.history_samples, 4))
        self._cache: list[WheelVerdict | None] = []
        self.add_channels(n_channels)

    @property
    def state(self) -> FloatArray:
        """The per-channel state, ``(n_channels, N_STATE)`` (``S_*`` columns); do not resize."""
        return self._state

    @property
    def history(self) -> FloatArray:
        """The history ring buffers, ``(n_channels, history_samples, 4)`` (``H_*`` columns)."""
        return self._hist

    def add_channels(self, n: int) -> int:
        """Add ``n`` fresh channels (each as a new WheelDetector); return the first new index."""
        if n < 0:
            raise ConfigError(f"cannot add {n} channels")
        first = self.n_channels
        state = np.zeros((first + n, N_STATE))
        state[:first] = self._state
        hist = np.zeros((first + n,) + self._hist.shape[1:])
        hist[:first] = self._hist
        _reset_kernel(self._params, state, first, first + n)
        self._state = state
        self._hist = hist
        self._cache.extend([None] * n)
        self.n_channels = first + n
        return first

    def _check(self, ch: int) -> None:
        if not 0 <= ch < self.n_channels:
            raise IndexError(f"channel {ch} not in 0..{self.n_channels - 1}")

    def reset(self, ch: int) -> None:
        """WheelDetector.reset of channel ``ch``: its next sample starts a new calibration."""
        self._check(ch)
        _reset_kernel(self._params, self._state, ch, ch + 1)
        self._cache[ch] = None

    def note_gap(self, ch: int) -> None:
        """WheelDetector.note_gap of channel ``ch``: its next sample restarts the tests."""
        self._check(ch)
        _gap_kernel(self._state, ch)

    def noise_correlation(self, ch: int) -> float:
        """Lag-one correlation of channel ``ch``'s residual noise as the detector has learnt
        it (its lag-one covariance over its noise level; frozen with the baseline while a
        fault is open), 0.0 before it is learnt."""
        self._check(ch)
        lvl = float(self._state[ch, S_NOISE_LVL_V2])
        if not lvl > 0.0:
            return 0.0
        rho = float(self._state[ch, S_COV1_V2]) / lvl
        return min(max(rho, -1.0), 1.0) if math.isfinite(rho) else 0.0

    def verdict(self, ch: int) -> WheelVerdict | None:
        """The latest verdict of channel ``ch``, or None before its first sample."""
        self._check(ch)
        v = self._cache[ch]
        if v is None:
            v = _verdict_of(self._state[ch, S_VERDICT:N_STATE].tolist())
            self._cache[ch] = v
        return v

    def update(self, ch: int, t_s: float, current_a: float, speed_rad_s: float,
               voltage_v: float) -> WheelVerdict:
        """WheelDetector.update of channel ``ch`` (t_s in s, A, rad/s, V): one sample.

        Raises what WheelDetector raises: ConfigError for a non-finite first sample, and (only
        with settings far outside the intended ranges) the same arithmetic errors.
        """
        if not 0 <= ch < self.n_channels:
            raise IndexError(f"channel {ch} not in 0..{self.n_channels - 1}")
        outcome = _step_kernel(self._params, self._state, self._hist, ch, float(t_s),
                               float(current_a), float(speed_rad_s), float(voltage_v))
        if outcome == OUTCOME_NEW:
            v = _make_verdict(self._state[ch, S_VERDICT:N_STATE].tolist())
            self._cache[ch] = v
            return v
        if outcome == OUTCOME_IGNORED:
            cached = self._cache[ch]
            if cached is None:
                cached = _make_verdict(self._state[ch, S_VERDICT:N_STATE].tolist())
                self._cache[ch] = cached
            return cached
        _raise_for(outcome)

    def run(self, op: npt.ArrayLike, ch: npt.ArrayLike, t_s: npt.ArrayLike,
            current_a: npt.ArrayLike, speed_rad_s: npt.ArrayLike,
            voltage_v: npt.ArrayLike) -> VerdictArrays:
        """Process a batch of operations strictly in order, in one compiled call.

        ``op[k]``: OP_SAMPLE (0, the sample ``t_s[k], current_a[k], speed_rad_s[k],
        voltage_v[k]``), OP_GAP (1, note_gap) or OP_RESET (2, reset; the floats of these rows
        are not read) on channel ``ch[k]``. Row ``k`` of the result is the channel's verdict
        after operation ``k`` (see :class:`VerdictArrays`). Raises :class:`RejectedSamples` (a
        ConfigError) after processing everything if a sample was one WheelDetector.update
        would have raised on.
        """
        op_in = np.asarray(op)
        ch_in = np.asarray(ch)
        t_a, i_a, w_a, v_a = (np.ascontiguousarray(x, dtype=np.float64)
                              for x in (t_s, current_a, speed_rad_s, voltage_v))
        n = op_in.shape[0] if op_in.ndim == 1 else -1
        if any(a.ndim != 1 or a.shape[0] != n for a in (op_in, ch_in, t_a, i_a, w_a, v_a)):
            raise ConfigError("op, ch, t_s, current_a, speed_rad_s and voltage_v must be "
                              "1-D arrays of one length")
        if op_in.dtype.kind not in "iub" or ch_in.dtype.kind not in "iu":
            raise ConfigError("op and ch must be integer arrays")
        if n and (op_in.min() < OP_SAMPLE or op_in.max() > OP_RESET):
            raise ConfigError("op must be 0 (sample), 1 (note_gap) or 2 (reset)")
        if n and (ch_in.min() < 0 or ch_in.max() >= self.n_channels):
            raise IndexError(f"channels must be in 0..{self.n_channels - 1}")
        out = np.empty((N_VERDICT, n))
        outcome = np.empty(n, dtype=np.int8)
        _run_kernel(self._params, self._state, self._hist,
                    np.ascontiguousarray(op_in, dtype=np.int8),
                    np.ascontiguousarray(ch_in, dtype=np.int64), t_a, i_a, w_a, v_a, out, outcome)
        self._cache = [None] * self.n_channels
        result = VerdictArrays._of(out, outcome)
        rejected = np.flatnonzero((outcome >= OUTCOME_NONFINITE_FIRST)
                                  & (outcome <= OUTCOME_ZERO_DIVISION))
        if rejected.size:
            raise RejectedSamples(result, rejected)
        return result
