"""FallFit: the fall against a wheel's healthy reference, fitted block by block to each model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ground_station.estimator import FallFit

R_H_OHM = 4.2
K_REF_V_S_RAD = 0.35
VAR_V2 = 0.02 ** 2


def drive(t_s: np.ndarray, steady: bool) -> tuple[np.ndarray, np.ndarray]:
    """Block-mean current and speed of a drive: turns and speed changes, or one point."""
    if steady:
        return np.full_like(t_s, 0.45), np.full_like(t_s, 11.0)
    current_a = 0.45 + 0.35 * np.sin(2 * math.pi * t_s / 7.0) * (np.sin(t_s) > 0.3)
    speed_rad_s = 11.0 + 3.0 * np.sin(2 * math.pi * t_s / 11.0)
    return current_a, speed_rad_s


def voltage(model: str, delta: np.ndarray, current_a: np.ndarray,
            speed_rad_s: np.ndarray) -> np.ndarray:
    k = K_REF_V_S_RAD * ((1 - delta) ** 2 if model == "B" else 1.0)
    return (1 - delta) * R_H_OHM * current_a + k * speed_rad_s


def run(model: str, rate_per_s: float, steady: bool = False, seed: int = 1
        ) -> list[tuple[float, float, float, float]]:
    """Feed 40 s of blocks (0.1 s) with a short growing from 5 s; (t, truth, fitted...)."""
    rng = np.random.default_rng(seed)
    t_s = np.arange(0.0, 40.0, 0.1)
    delta = np.clip((t_s - 5.0) * rate_per_s, 0.0, 0.3)
    current_a, speed_rad_s = drive(t_s, steady)
    v = voltage(model, delta, current_a, speed_rad_s) + rng.normal(0, 0.02, t_s.size)
    fit = FallFit()
    out = []
    for k in range(t_s.size):
        fit.add(float(t_s[k]), float(current_a[k]), float(speed_rad_s[k]), float(v[k]),
                VAR_V2, R_H_OHM, K_REF_V_S_RAD)
        out.append((float(t_s[k]), float(delta[k]), *fit.fitted()))
    return out


@pytest.mark.parametrize("rate_per_s", [0.002, 0.01, 0.02])
def test_a_growing_model_a_short_is_named_a_and_sized_without_lag(rate_per_s: float) -> None:
    """delta within 0.04 all along (the ramp's start and end included), never named B, and
    named A once the drive has moved through the grown short for a while."""
    rows = run("A", rate_per_s)
    assert max(abs(r[2] - r[1]) for r in rows) < 0.04
    assert min(r[4] for r in rows) > -2.0
    if rate_per_s >= 0.01:
        assert all(r[4] > 2.0 for r in rows if r[0] >= 30.0)


@pytest.mark.parametrize("rate_per_s", [0.002, 0.01, 0.02])
def test_a_growing_model_b_short_is_named_b_and_sized_without_lag(rate_per_s: float) -> None:
    rows = run("B", rate_per_s)
    assert max(abs(r[3] - r[1]) for r in rows) < 0.04
    assert max(r[4] for r in rows) < 2.0
    if rate_per_s >= 0.01:
        assert all(r[4] < -2.0 for r in rows if r[0] >= 30.0)


@pytest.mark.parametrize("model", ["A", "B"])
def test_one_operating_point_names_no_model(model: str) -> None:
    """Where every block shares one operating point both models fit: no evidence either way."""
    rows = run(model, 0.01, steady=True)
    assert max(abs(r[4]) for r in rows) < 2.0


def test_the_recursive_sums_are_the_weighted_least_squares_of_the_blocks() -> None:
    """delta(now) = a of d = (a + b tau) u, blocks weighted 1/var and forgotten by exp(-age/3 s)."""
    rng = np.random.default_rng(3)
    t_s = np.cumsum(rng.uniform(0.05, 0.2, 150))
    current_a = rng.uniform(-0.5, 1.2, t_s.size)
    speed_rad_s = rng.uniform(2.0, 14.0, t_s.size)
    var_v2 = rng.uniform(0.5, 2.0, t_s.size) * VAR_V2
    v = voltage("A", np.full_like(t_s, 0.1), current_a, speed_rad_s) + rng.normal(0, 0.02, t_s.size)
    fit = FallFit(tau_s=10.0, level_tau_s=3.0)
    for k in range(t_s.size):
        fit.add(float(t_s[k]), float(current_a[k]), float(speed_rad_s[k]), float(v[k]),
                float(var_v2[k]), R_H_OHM, K_REF_V_S_RAD)
    d = R_H_OHM * current_a + K_REF_V_S_RAD * speed_rad_s - v
    u = R_H_OHM * current_a
    w = np.exp(-(t_s[-1] - t_s) / 3.0) / var_v2
    tau = t_s - t_s[-1]
    x = np.stack([u, u * tau], axis=1) * np.sqrt(w)[:, None]
    coef, *_ = np.linalg.lstsq(x, d * np.sqrt(w), rcond=None)
    assert fit.fitted()[0] == pytest.approx(coef[0], rel=1e-9)


def test_bad_variance_is_ignored() -> None:
    fit = FallFit()
    fit.add(0.0, 0.5, 10.0, 5.0, 0.0, R_H_OHM, K_REF_V_S_RAD)
    fit.add(0.1, 0.5, 10.0, 5.0, math.nan, R_H_OHM, K_REF_V_S_RAD)
    assert fit.fitted() == (0.0, 0.0, 0.0)
