"""The change fit's model choice between growing shorts rests on the data, not on its priors.

At one operating point ``R I`` and ``Ke w`` are collinear and a Model A ramp and a Model B ramp
fit equally well. With priors uniform in delta, Model B's larger signature per unit of delta
(``R I + 2 Ke w`` against ``R I``) cost its two ramp parameters about 3.5 nats, more than the
decision margin: a Model B short ramping over 2 s was named A on the prior alone (the
campaign's B 10 % and 20 % ramped cells: 0 of 10 right). The compiled kernel is driven
directly here (its Python oracle is held equal to it bit for bit elsewhere).
"""

from __future__ import annotations

import numpy as np

from ground_station import detector_bank as db
from ground_station.detector import DetectorConfig

R_OHM, K_V_S_RAD = 4.0, 0.35
NOISE_V = 0.01


def _fit(delta_of_tau, seed: int = 0) -> np.ndarray:  # type: ignore[no-untyped-def]
    """The channel state after 0.5 s at 100 Hz of residuals of a short with delta(tau) at
    (nearly) one operating point: 0.5 A, 14 rad/s."""
    config = DetectorConfig()
    p = db.params_of(config)
    s = np.zeros(db.N_STATE)
    s[db.S_FIT_SIGMA2_V2] = NOISE_V ** 2
    s[db.S_FIT_T0_S] = 10.0
    rng = np.random.default_rng(seed)
    t = 10.0
    for k in range(50):
        t = 10.0 + 0.01 * k
        tau = t - 10.0
        i_a = 0.5 + 0.002 * np.sin(7.0 * tau)
        w = 14.0 + 0.05 * np.sin(7.0 * tau)
        d = delta_of_tau(tau)
        # V - R_b I - K_b w under the model of the short (Model B here unless said)
        e = -d * R_OHM * i_a - (2.0 - d) * d * K_V_S_RAD * w + rng.normal(0.0, NOISE_V)
        db._fit_accumulate(s, tau, float(e), float(i_a), float(w))
    assert db._fit_classify(p, s, R_OHM, K_V_S_RAD, t) == db.OUTCOME_NEW
    return s


def test_a_model_b_ramp_at_one_operating_point_is_not_named_a_on_the_prior() -> None:
    margin = DetectorConfig().model_margin
    for seed in range(5):
        s = _fit(lambda tau: 0.1 * tau, seed)
        # Both ramps fit: undecided, or B; never A beyond the margin.
        assert s[db.S_FIT_LOG_ODDS] < margin, (seed, s[db.S_FIT_LOG_ODDS])


def test_a_falling_ramp_is_no_growing_short() -> None:
    # A contact breaking (delta falling through the window): the ramp fits would name a
    # shrinking short, at its end 0 (a short "confirmed at 0.0"); each model's step stands
    # instead, its delta the window's mean shift. (Which model, at one operating point, rests
    # on the steps' own priors: A here, the known limit of the steps.)
    s = _fit(lambda tau: max(0.2 - 0.6 * tau, 0.0))
    assert 0.0 < s[db.S_FIT_RATIO_B] < 0.2
    ramp_end = max(0.2 - 0.6 * 0.49, 0.0)
    assert s[db.S_FIT_RATIO_B] > ramp_end + 0.02
    m = s[db.S_MOM:db.S_MOM + db.N_MOM]
    step_a = -(R_OHM * m[1]) / (R_OHM * R_OHM * m[6])
    assert s[db.S_FIT_RATIO_A] == step_a
