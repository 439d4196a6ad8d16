"""Shorts that come and go, told apart from steady ones sample by sample, also where a single
sample lies too close to the noise to tell."""

from __future__ import annotations

import numpy as np
import pytest

from ground_station.intermittent import IntermittencyConfig, IntermittencyTracker
from protocols.domain import ShortModel

R_OHM, KE_V_S_RAD = 4.0, 0.35
RATE_HZ = 100.0
DELTA = 0.25
NOISE_V = 0.4  # a shorted sample's residual (-delta R I = -1.0 V at 1 A) lies 2.5 sigma out


def _encoder_noise(n: int, rng: np.random.Generator) -> np.ndarray:
    """A count difference's error: the difference of two uniform rounding errors (lag-one
    correlation -0.5), scaled to NOISE_V."""
    u = rng.uniform(-0.5, 0.5, n + 1)
    return (u[1:] - u[:-1]) * NOISE_V / np.sqrt(1.0 / 6.0)


def _episode(on_samples: int, period_samples: int, config: IntermittencyConfig,
             seed: int = 3, seconds: float = 6.0) -> IntermittencyTracker:
    rng = np.random.default_rng(seed)
    n = int(seconds * RATE_HZ)
    noise = _encoder_noise(n, rng)
    current = 1.0 + 0.3 * np.sin(np.arange(n) / 40.0)  # the drive moves a little
    tracker = IntermittencyTracker(config)
    for k in range(n):
        shorted = k % period_samples < on_samples
        e = (-DELTA * R_OHM * current[k] if shorted else 0.0) + noise[k]
        tracker.update(k / RATE_HZ, float(e), NOISE_V, float(current[k]), 14.0, R_OHM,
                       KE_V_S_RAD, noise_v=NOISE_V, noise_rho=-0.5)
    return tracker


def test_an_intermittent_short_below_the_per_sample_threshold_is_seen_by_its_means() -> None:
    # Contact 0.3 s in every 0.8 s. Judged sample by sample it is a flicker at the noise; the
    # mean of three encoder-noise samples errs by a third of one sample's sigma.
    seen = _episode(30, 80, IntermittencyConfig())
    assert seen.intermittent
    assert seen.duty == pytest.approx(30 / 80, abs=0.08)
    ratio = seen.ratio(ShortModel.A)
    assert ratio is not None and ratio == pytest.approx(DELTA, abs=0.05)
    alone = _episode(30, 80, IntermittencyConfig(smooth_samples=1))
    assert not alone.intermittent


def test_a_steady_short_in_the_same_noise_is_not_intermittent() -> None:
    steady = _episode(80, 80, IntermittencyConfig())
    assert not steady.intermittent
    assert steady.duty is not None and steady.duty > 0.9


def test_only_telescoping_noise_is_judged_by_means() -> None:
    # The same residuals with uncorrelated noise (rho 0) are judged one by one.
    tracker = IntermittencyTracker()
    for k, e in enumerate((-0.5, -0.5, -0.5)):
        tracker.update(k / RATE_HZ, e, NOISE_V, 1.0, 14.0, R_OHM, KE_V_S_RAD,
                       noise_v=NOISE_V, noise_rho=0.0)
    # -0.5 V against 3 sigma = 1.2 V: not shorted
    assert tracker.shorted == 0
    enc = IntermittencyTracker()
    for k, e in enumerate((-0.5, -0.5, -0.5)):
        enc.update(k / RATE_HZ, e, NOISE_V, 1.0, 14.0, R_OHM, KE_V_S_RAD,
                   noise_v=NOISE_V, noise_rho=-0.5)
    # against 3 * 0.4 / 3 = 0.4 V, and each sample a sigma of its own out: shorted
    assert enc.shorted >= 1


def test_smooth_samples_must_be_positive() -> None:
    with pytest.raises(ValueError, match="smooth_samples"):
        IntermittencyConfig(smooth_samples=0)


def test_breaks_count_by_the_means_only_while_the_baseline_is_held() -> None:
    # A contact, then residuals at the noise. With the baseline held they are a break (the
    # contact's size stands out of the means' sigma there); with the baseline learning again
    # (it may have followed a growing short) only what a single sample would show counts.
    def after_contact(frozen: bool) -> IntermittencyTracker:
        rng = np.random.default_rng(5)
        noise = _encoder_noise(240, rng)
        tracker = IntermittencyTracker()
        for k in range(240):
            e = (-DELTA * R_OHM if k < 40 else 0.0) + noise[k]
            tracker.update(k / RATE_HZ, float(e), NOISE_V, 1.0, 14.0, R_OHM, KE_V_S_RAD,
                           noise_v=NOISE_V, noise_rho=-0.5, baseline_frozen=frozen or k < 40)
        return tracker

    held = after_contact(True)
    learning = after_contact(False)
    assert held.shorted == learning.shorted > 10
    assert held.samples - held.shorted > 150  # the break is seen
    assert learning.samples - learning.shorted < 10  # the near-zero residuals tell nothing



def test_a_steady_short_whose_current_reverses_stays_steady() -> None:
    # Model A lowers the voltage by delta R I: where the current reverses (braking, the inner
    # wheels of a turn) its residual lies above zero, far out. That is no break of the short.
    # (Half the noise of the tests above: every sample stands out on its own.)
    rng = np.random.default_rng(11)
    n = 600
    noise = 0.5 * _encoder_noise(n, rng)
    tracker = IntermittencyTracker()
    for k in range(n):
        current = 1.0 if (k // 40) % 2 == 0 else -1.0
        e = -DELTA * R_OHM * current + noise[k]
        tracker.update(k / RATE_HZ, float(e), 0.5 * NOISE_V, current, 14.0, R_OHM,
                       KE_V_S_RAD, noise_v=0.5 * NOISE_V, noise_rho=-0.5)
    assert not tracker.intermittent
    assert tracker.duty is not None and tracker.duty > 0.9
    assert tracker.ratio(ShortModel.A) == pytest.approx(DELTA, abs=0.05)
