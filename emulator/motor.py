"""The brushed DC gear-motor of one wheel: paper eqs 2-3, discretised exactly.

State ``x = [current_a, speed_rad_s]``, inputs ``u = [voltage_v, load_torque_nm]``::

    L dI/dt = V - R I - Ke w            (eq. 2)
    J dw/dt = Kt I - b w - tau_L        (eq. 3)

The electrical time constant L/R is 25 us at every fault ratio (both scale by 1 - delta), while
the mechanical one is about 0.13 s, so explicit integration at millisecond steps is unstable.
:func:`discretize` gives the exact zero-order-hold map ``x[k+1] = Phi x[k] + Gamma u[k]`` in
closed form for 2x2 systems, vectorised over any batch shape, so the batch simulator can
recompute it every step when a fault or the winding temperature changes R, L, Ke or Kt.

Everything here is pure: no I/O, no clock, no randomness.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from emulator.errors import ParameterError
from protocols.motor import TABLE_I

FloatArray = npt.NDArray[np.float64]
ArrayLike = npt.ArrayLike


@dataclass(frozen=True)
class MotorParams:
    """Healthy motor parameters; defaults are the paper's Table I (Lynxmotion 12 V gear-motor),
    taken from :data:`protocols.motor.TABLE_I`, the one definition both sides use.

    ``speed`` is the gearbox output (wheel) speed: Table I's constants already refer to it.
    """

    resistance_ohm: float = TABLE_I.resistance_ohm
    inductance_h: float = TABLE_I.inductance_h
    torque_constant_nm_a: float = TABLE_I.torque_constant_nm_a
    emf_constant_v_s_rad: float = TABLE_I.emf_constant_v_s_rad
    viscous_friction_nm_s_rad: float = TABLE_I.viscous_friction_nm_s_rad
    inertia_kg_m2: float = TABLE_I.inertia_kg_m2
    rated_current_a: float = TABLE_I.rated_current_a
    supply_voltage_v: float = TABLE_I.supply_voltage_v

    def __post_init__(self) -> None:
        for name in (
            "resistance_ohm",
            "inductance_h",
            "torque_constant_nm_a",
            "emf_constant_v_s_rad",
            "inertia_kg_m2",
            "rated_current_a",
            "supply_voltage_v",
        ):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0.0:
                raise ParameterError(f"{name} must be a positive finite number, got {value!r}")
        if not np.isfinite(self.viscous_friction_nm_s_rad) or self.viscous_friction_nm_s_rad < 0:
            raise ParameterError("viscous_friction_nm_s_rad must be >= 0")


def state_matrices(
    resistance_ohm: ArrayLike,
    inductance_h: ArrayLike,
    torque_constant_nm_a: ArrayLike,
    emf_constant_v_s_rad: ArrayLike,
    viscous_friction_nm_s_rad: ArrayLike,
    inertia_kg_m2: ArrayLike,
) -> tuple[FloatArray, FloatArray]:
    """Continuous-time ``A`` (shape ``(..., 2, 2)``) and ``B`` (``(..., 2, 2)``) of eqs 2-3."""
    R, L, Kt, Ke, b, J = np.broadcast_arrays(
        *(
            np.asarray(v, dtype=np.float64)
            for v in (
                resistance_ohm,
                inductance_h,
                torque_constant_nm_a,
                emf_constant_v_s_rad,
                viscous_friction_nm_s_rad,
                inertia_kg_m2,
            )
        )
    )
    shape = R.shape
    A = np.empty(shape + (2, 2))
    A[..., 0, 0] = -R / L
    A[..., 0, 1] = -Ke / L
    A[..., 1, 0] = Kt / J
    A[..., 1, 1] = -b / J
    B = np.zeros(shape + (2, 2))
    B[..., 0, 0] = 1.0 / L
    B[..., 1, 1] = -1.0 / J
    return A, B


def discretize(
    resistance_ohm: ArrayLike,
    inductance_h: ArrayLike,
    torque_constant_nm_a: ArrayLike,
    emf_constant_v_s_rad: ArrayLike,
    viscous_friction_nm_s_rad: ArrayLike,
    inertia_kg_m2: ArrayLike,
    dt_s: float,
) -> tuple[FloatArray, FloatArray]:
    """Exact zero-order-hold discretisation of eqs 2-3 over a step of ``dt_s`` seconds.

    Returns ``(Phi, Gamma)``, each of shape ``(..., 2, 2)``, such that
    ``x[k+1] = Phi @ x[k] + Gamma @ [V, tau_L]`` with the inputs held over the step.

    The 2x2 matrix exponential is written through the eigenvalues ``lam = m +- s`` of ``A``
    (``m`` half the trace, ``s = sqrt(m^2 - det)``, complex when the poles are)::

        exp(A t) = (e^{lam1 t} + e^{lam2 t})/2 I + (e^{lam1 t} - e^{lam2 t})/(2 s) (A - m I)

    which never overflows for a stable motor, and falls back to its series where ``s t`` is
    tiny (repeated poles). ``Gamma = A^-1 (Phi - I) B`` since ``A`` is invertible whenever
    ``R b + Ke Kt > 0``.
    """
    if not np.isfinite(dt_s) or dt_s <= 0.0:
        raise ParameterError(f"dt_s must be a positive finite number, got {dt_s!r}")
    A, B = state_matrices(
        resistance_ohm,
        inductance_h,
        torque_constant_nm_a,
        emf_constant_v_s_rad,
        viscous_friction_nm_s_rad,
        inertia_kg_m2,
    )
    a, bb, c, d = A[..., 0, 0], A[..., 0, 1], A[..., 1, 0], A[..., 1, 1]
    m = 0.5 * (a + d)
    det = a * d - bb * c
    s = np.sqrt((m * m - det).astype(np.complex128))
    e1 = np.exp((m + s) * dt_s)
    e2 = np.exp((m - s) * dt_s)
    even = 0.5 * (e1 + e2)
    st = s * dt_s
    small = np.abs(st) < 1e-6
    safe_s = np.where(small, 1.0, s)
    odd = np.where(small, np.exp(m * dt_s) * dt_s * (1.0 + st * st / 6.0), (e1 - e2) / (2 * safe_s))
    even_r = np.real(even)
    odd_r = np.real(odd)
    Phi = np.empty_like(A)
    Phi[..., 0, 0] = even_r + odd_r * (a - m)
    Phi[..., 0, 1] = odd_r * bb
    Phi[..., 1, 0] = odd_r * c
    Phi[..., 1, 1] = even_r + odd_r * (d - m)
    # A^-1 in closed form, then Gamma = A^-1 (Phi - I) B.
    inv = np.empty_like(A)
    inv[..., 0, 0] = d / det
    inv[..., 0, 1] = -bb / det
    inv[..., 1, 0] = -c / det
    inv[..., 1, 1] = a / det
    Gamma = inv @ (Phi - np.eye(2)) @ B
    return Phi, Gamma


def steady_state(
    resistance_ohm: ArrayLike,
    torque_constant_nm_a: ArrayLike,
    emf_constant_v_s_rad: ArrayLike,
    viscous_friction_nm_s_rad: ArrayLike,
    voltage_v: ArrayLike,
    load_torque_nm: ArrayLike,
) -> tuple[FloatArray, FloatArray]:
    """Analytical steady state of eqs 2-3 for constant inputs: ``(current_a, speed_rad_s)``.

    Setting both derivatives to zero gives ``V = R I + Ke w`` and ``Kt I = b w + tau_L``, so::

        I = (b V + Ke tau_L) / (R b + Ke Kt),    w = (Kt V - R tau_L) / (R b + Ke Kt)
    """
    R = np.asarray(resistance_ohm, dtype=np.float64)
    Kt = np.asarray(torque_constant_nm_a, dtype=np.float64)
    Ke = np.asarray(emf_constant_v_s_rad, dtype=np.float64)
    b = np.asarray(viscous_friction_nm_s_rad, dtype=np.float64)
    V = np.asarray(voltage_v, dtype=np.float64)
    tau = np.asarray(load_torque_nm, dtype=np.float64)
    den = R * b + Ke * Kt
    return (b * V + Ke * tau) / den, (Kt * V - R * tau) / den


def simulate_constant_input(
    params: MotorParams,
    resistance_scale: ArrayLike,
    inductance_scale: ArrayLike,
    flux_scale: ArrayLike,
    voltage_v: ArrayLike,
    load_torque_nm: ArrayLike,
    duration_s: float,
    dt_s: float,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Step response from rest of a batch of motors with constant inputs.

    Every argument after ``params`` broadcasts to one batch shape ``S``. Returns
    ``(t_s, current_a, speed_rad_s)`` with shapes ``(n,)``, ``(n,) + S`` and ``(n,) + S``,
    ``n = round(duration_s / dt_s) + 1`` samples including t = 0.
    """
    rs, ls, ks, V, tau = np.broadcast_arrays(
        *(np.asarray(v, dtype=np.float64) for v in (resistance_scale, inductance_scale,
                                                      flux_scale, voltage_v, load_torque_nm))
    )
    Phi, Gamma = discretize(
        params.resistance_ohm * rs,
        params.inductance_h * ls,
        params.torque_constant_nm_a * ks,
        params.emf_constant_v_s_rad * ks,
        params.viscous_friction_nm_s_rad,
        params.inertia_kg_m2,
        dt_s,
    )
    n = int(round(duration_s / dt_s)) + 1
    x = np.zeros(rs.shape + (2,))
    current = np.empty((n,) + rs.shape)
    speed = np.empty((n,) + rs.shape)
    u = np.stack([V, tau], axis=-1)
    for k in range(n):
        current[k] = x[..., 0]
        speed[k] = x[..., 1]
        x = np.einsum("...ij,...j->...i", Phi, x) + np.einsum("...ij,...j->...i", Gamma, u)
    return np.arange(n, dtype=np.float64) * dt_s, current, speed
