#!/usr/bin/env python3
"""A second, independent rover telemetry simulator: a PWM-driven skid-steer rover.

Writes CAN logs (python-can, ``.blf`` by default) of a rover built unlike the project's own
emulator, plus ``manifest.json`` with the ground truth, and with ``--check`` replays each log
through the ground station (``python -m rover_hil replay``) and scores it with the scoring code
of ``tools/independent_sim.py`` (``run_replay``, ``score``, ``print_table``), so results are
judged exactly as there. It was written apart from ``emulator/`` and ``ground_station/``, from
``docs/wire_contract.md``, ``protocols/rover_hil.dbc`` (frames are encoded with cantools from
the DBC), the ``[motor]`` keys of ``protocols/motor.py`` and the source paper (DC motor eqs 2-3,
short-circuit Models A and B, Table I). It imports nothing from ``emulator``,
``ground_station`` or ``protocols``.

What is modelled (per wheel unless said otherwise; 1 ms simulation step, all scenarios of a
run integrated together as one batch of numpy arrays):

* Motor, paper eqs 2-3: ``L dI/dt = V - R I - Ke w``, ``Kt I`` drives the wheel. ``R``, ``L``,
  ``Ke = Kt`` and the motor inertia differ from motor to motor by up to +-5 % (uniform), the
  gearbox friction by up to +-15 %. The electrical step is exact (``I`` relaxes exponentially
  towards ``(V - Ke w)/R_total`` with ``w`` frozen over the step, ``L/R`` is 25 us for
  Table I, far below the step); the step-average current drives the mechanics and the heating.
  Short circuits: Model A scales ``R`` and ``L`` by ``(1 - d)``, Model B also ``Ke`` and
  ``Kt`` by ``(1 - d)^2``; abrupt, from power-on, growing (linear ramp) and intermittent.
* Drive: an H-bridge (sign-magnitude with synchronous rectification, 20 kHz, averaged model)
  whose duty comes from a PI speed loop at 1 kHz per wheel: speed estimate from the encoder
  over a 20 ms window and a 30 Hz low-pass, feed-forward ``Ke_nom w_ref``, back-calculation
  anti-windup, duty saturated at +-0.95, battery-voltage compensation with the controller's
  own filtered bus-voltage reading. The bridge drops ``R_ds,on`` (2 x 15 mOhm) and the motor
  leads (40 mOhm front, 60 mOhm rear, copper at ambient temperature) are in series with the
  armature; the armature voltage is measured at the bridge output, so the leads look like part
  of the armature resistance.
* Battery: Li-ion pack (3S2P for the 12 V set, 6S2P for the 24 V set), open-circuit voltage
  from state of charge, series resistance (rising in the cold) plus one RC polarisation branch
  (30 s), a constant avionics load with random radio bursts; the bus sags with the total
  current of the four bridges (regeneration charges it) and the pack slowly discharges.
* Mechanics: rover mass, wheel radius, track and wheelbase differ from the paper's rover
  (12 V set: 6.5 kg, r = 0.075 m; 24 V set: 10 kg, r = 0.10 m). Per wheel: motor + wheel
  inertia, gearbox Coulomb friction (constant part plus a part proportional to the transmitted
  torque, i.e. a gear efficiency), viscous friction, rolling resistance from the terrain, and a
  traction force from the longitudinal slip (``mu(s) = mu_max (1 - exp(-|s|/s0))``). Body:
  longitudinal and yaw dynamics of a skid-steer vehicle (lateral scrubbing moment), slopes
  along the path (pitch changes gravity and the front/rear load split), load transfer under
  acceleration. Rough terrain is a band-limited random rolling-resistance profile along each
  wheel's track (rear wheels follow the front tracks) plus rocks, i.e. a random band-limited
  load torque per wheel whose frequency scales with speed. The wheels are integrated linearly
  implicitly in the smooth torques (stiff slip, back-EMF damping) with the Coulomb friction as
  a backward-Euler stick/slip projection (a wheel at rest stays at rest until the drive beats
  its friction, no creep), the body linearly implicitly on its own slopes.
  Drive plans: cruise, skid-steer turns and turns on the spot, stop-and-go, reverse, operator
  wobble; accelerations limited.
* Thermal: two nodes per motor (winding -> housing -> ambient), I^2 R heating of the winding
  with ``R`` rising 0.39 %/K; the rated current gives about the motor's allowed rise in steady
  state. Ambient anywhere in -20..40 C. ``MotorThermal`` frames are NOT sent unless
  ``--thermal-frames`` (then the winding temperature with a +-0.5 K sensor offset).
* Sensors: a quadrature encoder with a few hundred counts per wheel revolution (512 / 600) with
  a small eccentricity; the telemetry speed is the count difference over the telemetry period
  divided by the nominal period, so its noise is quantisation (2 pi / 512 x 100 Hz = 1.23 rad/s
  per count at 100 Hz). Current: shunt amplifier with an offset of a few mA (per wheel), a gain
  error within +-0.5 %, noise, the residual PWM ripple of the 0.2 ms RC anti-alias filter
  sampled at the PWM centre (computed from the motor's R/L: a duty-dependent bias of up to
  -21 mA for Table I, -3 mA for the 24 V set; +12/+23 mV on the voltage), a 12-bit (12 V set) or
  10-bit (24 V set) ADC. Voltage: divider/differential amplifier with gain error +-0.3 %,
  offset, noise and a 12-bit ADC. The telemetry carries the latest conversion at the capture
  instant (no averaging). Capture instants jitter by ~15 us; frame timestamps add the firmware
  and bus latency (4 frames in a row at 1 Mbit/s); the rover clock runs 35 ppm off the
  logger's clock. Telemetry rates 100 Hz (default), 200 Hz and 25 Hz. The rover powers up
  standing (1.8-3.2 s) before it drives; at rest the sensors report their offsets.

Not modelled: PWM current ripple heating, the loss in the shorted turns, iron losses, tyre
lateral dynamics, bus errors or lost frames (these logs are complete and genuine).

Usage::

    python tools/pwm_rover_sim.py --out DIR [--only a,b] [--format blf] [--motor-set table1|v24]
                                  [--thermal-frames] [--check] [--no-generate] [--jobs 2] [--list]

With the default ``--motor-set table1`` every scenario runs on the paper's motor except the
``*_v24`` ones, whose logs are replayed with ``--motor DIR/motor_v24.toml``; ``--motor-set v24``
runs every scenario on the 24 V set (all replayed with that file). No short starts before the
rover has driven 8 s (warned otherwise). Seeded: a scenario's log is the same whichever others
are generated with it.

Times in the manifest are seconds of the logger clock after ``epoch`` (the same epoch as
``tools/independent_sim.py``, so its ``score`` reads the alert times the same way).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

import independent_sim as _indep  # noqa: E402  (scoring only: run_replay, score, print_table)
from independent_sim import print_table, run_replay, score  # noqa: E402

EPOCH = float(_indep.EPOCH)  # the scorer subtracts this from absolute alert times
DBC_PATH = REPO / "protocols" / "rover_hil.dbc"
H = 1e-3  # simulation / control step, s
G = 9.81
ALPHA_CU = 0.0039  # copper, 1/K
T_REF_C = 25.0


# ------------------------------------------------------------------------------------------
# Motor / rover sets
# ------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class MotorSet:
    name: str
    # motor (at the wheel, i.e. gearbox output, as Table I)
    R: float
    L: float
    Ke: float
    J_motor: float
    b: float  # viscous friction, N m s/rad
    tau_c: float  # gearbox Coulomb friction (constant part), N m
    k_gear: float  # gearbox Coulomb friction proportional to |motor torque| (1 - efficiency)
    rated_A: float
    supply_V: float
    tol: float = 0.05
    fric_tol: float = 0.15
    # thermal (winding -> housing -> ambient)
    rth_wh: float = 1.8
    tau_w: float = 20.0
    rth_ha: float = 3.0
    tau_h: float = 400.0
    max_rise_K: float = 60.0
    # rover
    mass: float = 6.5
    r_wheel: float = 0.075
    track: float = 0.30
    wheelbase: float = 0.26
    cog_h: float = 0.10
    J_wheel: float = 0.0025
    mu_max: float = 0.70
    s0: float = 0.10
    mu_lat: float = 0.45
    v_cruise: tuple = (0.45, 0.90)
    # power
    cells: int = 3
    cap_Ah: float = 5.0
    R0: float = 0.12
    R1: float = 0.05
    tau1: float = 30.0
    aux_A: float = 0.45
    R_bridge: float = 0.030
    R_lead_front: float = 0.040
    R_lead_rear: float = 0.060
    pwm_hz: float = 20e3
    # sensing
    cpr: int = 512
    i_fs: float = 8.0
    i_bits: int = 12
    v_fs: float = 16.0
    v_bits: int = 12
    # PI speed loop
    kp: float = 0.6
    ki: float = 6.0

    def motor_toml(self) -> str:
        """The nominal motor as the ``[motor]`` table ``rover_hil replay --motor`` reads."""
        keys = {
            "resistance_ohm": self.R, "inductance_h": self.L,
            "emf_constant_v_s_rad": self.Ke, "torque_constant_nm_a": self.Ke,
            "viscous_friction_nm_s_rad": self.b, "inertia_kg_m2": self.J_motor,
            "load_torque_nm": self.tau_c, "rated_current_a": self.rated_A,
            "supply_voltage_v": self.supply_V, "tolerance_rel": self.tol,
            "reference_temperature_c": T_REF_C, "resistance_temp_coeff_per_k": ALPHA_CU,
            "ambient_min_c": -20.0, "ambient_max_c": 50.0,
            "max_winding_rise_k": self.max_rise_K,
        }
        lines = [f"# motor set {self.name!r} of tools/pwm_rover_sim.py", "[motor]"]
        lines += [f"{k} = {float(v)!r}" for k, v in keys.items()]
        return "\n".join(lines) + "\n"


#: The paper's Table I motor (12 V Lynxmotion-class gear motor) on a 6.5 kg rover.
TABLE1 = MotorSet(name="table1", R=4.0, L=0.1e-3, Ke=0.35, J_motor=0.005, b=0.008,
                  tau_c=0.035, k_gear=0.08, rated_A=1.6, supply_V=12.0)

#: A 24 V gear motor (more turns: higher R, L and Ke) on a 10 kg rover with 0.10 m wheels.
V24 = MotorSet(name="v24", R=5.0, L=1.5e-3, Ke=0.80, J_motor=0.010, b=0.012, tau_c=0.05,
               k_gear=0.07, rated_A=1.5, supply_V=24.0, rth_wh=1.6, tau_w=30.0, rth_ha=2.7,
               tau_h=500.0, mass=10.0, r_wheel=0.10, track=0.40, wheelbase=0.36, cog_h=0.14,
               J_wheel=0.006, v_cruise=(0.6, 1.3), cells=6, cap_Ah=5.0, R0=0.20, R1=0.08,
               aux_A=0.5, R_lead_front=0.05, R_lead_rear=0.08, cpr=600, i_fs=6.0, i_bits=10,
               v_fs=32.0, v_bits=12, kp=1.2, ki=10.0)

MOTOR_SETS = {m.name: m for m in (TABLE1, V24)}


def ocv_cell(soc):
    """Open-circuit voltage of one Li-ion cell (NMC-like) from state of charge 0..1."""
    xs = np.array([0.0, 0.05, 0.10, 0.20, 0.30, 0.50, 0.70, 0.90, 1.00])
    ys = np.array([3.00, 3.30, 3.45, 3.56, 3.62, 3.70, 3.85, 4.02, 4.15])
    return np.interp(soc, xs, ys)


def ripple_tables(ms: MotorSet, tf_s: float = 2e-4, n: int = 201, K: int = 300):
    """Residual PWM ripple of the anti-alias RC filter (time constant ``tf_s``) sampled at the
    centre of the on-pulse of centre-aligned PWM, as a function of |duty|: current in units of
    ``V_bus / R_total`` and voltage in units of ``V_bus`` (Fourier series of the periodic
    steady state; the back-EMF is constant over a PWM period and drops out)."""
    T = 1.0 / ms.pwm_hz
    aT = (ms.R + ms.R_bridge + 0.5 * (ms.R_lead_front + ms.R_lead_rear)) / ms.L * T
    d = np.linspace(0.0, 1.0, n)[:, None]
    k = np.arange(1, K + 1)[None, :]
    ck = np.exp(-1j * np.pi * k) * np.sin(np.pi * k * d) / (np.pi * k)  # pulse centred at T/2
    hf = 1.0 / (1.0 + 1j * 2 * np.pi * k * tf_s / T)
    hrl = 1.0 / (1.0 + 1j * 2 * np.pi * k / aT)
    at_centre = np.exp(1j * np.pi * k)  # sample at t = T/2
    gi = 2.0 * np.real(ck * hrl * hf * at_centre).sum(axis=1)
    gv = 2.0 * np.real(ck * hf * at_centre).sum(axis=1)
    return d[:, 0], gi, gv


# ------------------------------------------------------------------------------------------
# Scenarios
# ------------------------------------------------------------------------------------------

@dataclass
class Fault:
    wheel: int
    model: str
    delta: float
    kind: str  # abrupt | poweron | growing | intermittent
    onset_s: float = 0.0
    rate_per_s: float | None = None
    period_s: float | None = None
    contact_s: float | None = None

    def truth(self) -> dict:
        return {"wheel": self.wheel, "model": self.model, "delta": self.delta, "kind": self.kind,
                "onset_s": self.onset_s, "rate_per_s": self.rate_per_s,
                "period_s": self.period_s, "contact_s": self.contact_s}


@dataclass
class Scenario:
    name: str
    duration: float
    seed: int
    faults: list = field(default_factory=list)
    rate_hz: int = 100
    motor_set: str | None = None  # None: the run's --motor-set
    terrain: str = "normal"  # smooth | normal | rough
    max_grade_deg: float = 5.0
    ambient_c: float | None = None  # None: random in -20..40
    preheat_K: float = 0.0  # winding above ambient at power-on (housing 0.8 of it)
    soc0: float = 0.85
    r0_scale: float = 1.0  # battery ageing
    stops: bool = True
    reverse: bool = True
    spins: bool = True
    climb: bool = False  # long climbs
    note: str = ""


def scenarios() -> list[Scenario]:
    A, B = "A", "B"
    s = [
        # --- healthy --------------------------------------------------------------------
        Scenario("healthy_rough", 90, 101, terrain="rough", max_grade_deg=8,
                 note="rough terrain, slopes, turns"),
        Scenario("healthy_sag_stopgo_reverse", 100, 102, soc0=0.10, r0_scale=3.0,
                 note="aged pack at 10 % charge (bus sags), stop-and-go, reverse"),
        Scenario("healthy_200hz", 60, 103, rate_hz=200, note="200 Hz telemetry"),
        Scenario("healthy_25hz", 90, 104, rate_hz=25, note="25 Hz telemetry"),
        Scenario("healthy_hot_cold_ambient", 90, 105, ambient_c=-20.0, preheat_K=40.0,
                 note="windings +40 K at power-on in -20 C ambient (cooling)"),
        Scenario("healthy_cold_climb", 100, 106, ambient_c=-15.0, max_grade_deg=12, climb=True,
                 terrain="rough", note="cold start, long steep climbs (heating), cold pack"),
        Scenario("healthy_v24", 90, 107, motor_set="v24", terrain="rough", max_grade_deg=8,
                 note="24 V set"),
        # --- faults -----------------------------------------------------------------------
        Scenario("a10_abrupt_w2", 60, 201, [Fault(2, A, 0.10, "abrupt", 25.0)]),
        Scenario("a20_abrupt_w3", 60, 202, [Fault(3, A, 0.20, "abrupt", 22.0)], terrain="rough"),
        Scenario("b05_abrupt_w1", 60, 203, [Fault(1, B, 0.05, "abrupt", 28.0)]),
        Scenario("b10_abrupt_w4", 60, 204, [Fault(4, B, 0.10, "abrupt", 20.0)], max_grade_deg=8),
        Scenario("b30_abrupt_w2", 50, 205, [Fault(2, B, 0.30, "abrupt", 24.0)]),
        Scenario("a30_poweron_w4", 50, 206, [Fault(4, A, 0.30, "poweron")]),
        Scenario("b20_poweron_w1", 50, 207, [Fault(1, B, 0.20, "poweron")]),
        Scenario("a30_growing_0p5_w3", 95, 208,
                 [Fault(3, A, 0.30, "growing", 15.0, rate_per_s=0.005)]),
        Scenario("b30_growing_1p0_w2", 70, 209,
                 [Fault(2, B, 0.30, "growing", 18.0, rate_per_s=0.010)]),
        Scenario("a_growing_0p1_w1", 120, 210,
                 [Fault(1, A, 0.105, "growing", 13.0, rate_per_s=0.001)]),
        Scenario("a25_intermittent_w3", 60, 211,
                 [Fault(3, A, 0.25, "intermittent", 20.0, period_s=0.8, contact_s=0.3)]),
        Scenario("b20_intermittent_w4", 60, 212,
                 [Fault(4, B, 0.20, "intermittent", 22.0, period_s=1.0, contact_s=0.5)]),
        Scenario("two_wheels_a20w1_b20w4", 70, 213,
                 [Fault(1, A, 0.20, "abrupt", 18.0), Fault(4, B, 0.20, "abrupt", 40.0)]),
        Scenario("a20_abrupt_200hz_w2", 50, 214, [Fault(2, A, 0.20, "abrupt", 20.0)],
                 rate_hz=200),
        Scenario("b20_abrupt_25hz_w3", 70, 215, [Fault(3, B, 0.20, "abrupt", 25.0)], rate_hz=25),
        Scenario("v24_a20_abrupt_w1", 60, 216, [Fault(1, A, 0.20, "abrupt", 20.0)],
                 motor_set="v24"),
        Scenario("v24_b15_abrupt_w3", 60, 217, [Fault(3, B, 0.15, "abrupt", 24.0)],
                 motor_set="v24", terrain="rough"),
    ]
    return s


# ------------------------------------------------------------------------------------------
# Inputs: drive plan, terrain, slopes
# ------------------------------------------------------------------------------------------

def rate_limit(x: np.ndarray, rate: float, h: float) -> np.ndarray:
    y = np.empty_like(x)
    cur = 0.0
    step = rate * h
    for i, xi in enumerate(x.tolist()):
        d = xi - cur
        if d > step:
            d = step
        elif d < -step:
            d = -step
        cur += d
        y[i] = cur
    return y


def smooth_noise(rng, n: int, corr: float, dx: float) -> np.ndarray:
    """Unit-variance band-limited noise: white noise through a Gaussian kernel (sigma corr)."""
    from scipy.ndimage import gaussian_filter1d
    w = rng.standard_normal(n)
    y = gaussian_filter1d(w, corr / dx, mode="wrap")
    return y / (y.std() + 1e-12)


def make_plan(sc: Scenario, ms: MotorSet, rng, t_idle: float):
    """Piecewise-constant (t_start, v, yaw_rate) segments."""
    protect = sorted(f.onset_s for f in sc.faults if f.kind in ("abrupt", "intermittent", "growing"))
    segs = [(0.0, 0.0, 0.0)]
    t = t_idle
    vlo, vhi = ms.v_cruise
    kinds = ["cruise", "turn", "slow"]
    w = [0.45, 0.22, 0.08]
    if sc.stops:
        kinds.append("stop"); w.append(0.12)
    if sc.reverse:
        kinds.append("reverse"); w.append(0.08)
    if sc.spins:
        kinds.append("spin"); w.append(0.05)
    w = np.array(w) / sum(w)
    first = True
    pi = 0
    while t < sc.duration:
        if pi < len(protect) and t >= protect[pi] - 6.0:
            # the rover drives forward through the fault's onset (from 1.5 s before to 4 s after)
            p = protect[pi]
            if t < p - 1.5:
                segs.append((t, float(rng.uniform(vlo, vhi)), float(rng.uniform(-0.1, 0.1))))
            segs.append((max(t, p - 1.5), float(rng.uniform(0.5 * (vlo + vhi), vhi)),
                         float(rng.uniform(-0.08, 0.08))))
            t = p + 4.0
            pi += 1
            continue
        k = "cruise" if first else str(rng.choice(kinds, p=w))
        first = False
        if k == "cruise":
            seg, dur = (float(rng.uniform(vlo, vhi)), float(rng.uniform(-0.12, 0.12))), rng.uniform(4, 10)
        elif k == "turn":
            seg, dur = (float(rng.uniform(0.2, 0.5)), float(rng.choice([-1, 1]) * rng.uniform(0.35, 0.8))), rng.uniform(2, 4)
        elif k == "slow":
            seg, dur = (float(rng.uniform(0.15, 0.3)), 0.0), rng.uniform(3, 6)
        elif k == "stop":
            seg, dur = (0.0, 0.0), rng.uniform(1.5, 4)
        elif k == "reverse":
            seg, dur = (float(-rng.uniform(0.25, 0.5)), float(rng.uniform(-0.1, 0.1))), rng.uniform(3, 6)
        else:  # spin on the spot
            seg, dur = (0.0, float(rng.choice([-1, 1]) * rng.uniform(0.6, 1.0))), rng.uniform(1.5, 3)
        if pi < len(protect):
            dur = min(dur, max(0.5, protect[pi] - 6.0 - t + 0.01)) if t + dur > protect[pi] - 6.0 else dur
        segs.append((t, seg[0], seg[1]))
        t += float(dur)
    return segs


def build_inputs(sc: Scenario, ms: MotorSet, n: int):
    """Per-step wheel-speed references, aux current, fault ratio; terrain and slope profiles."""
    rng = np.random.default_rng(sc.seed)
    t = np.arange(n) * H
    t_idle = float(rng.uniform(1.8, 3.2))
    segs = make_plan(sc, ms, rng, t_idle)
    starts = np.array([s[0] for s in segs])
    idx = np.searchsorted(starts, t, side="right") - 1
    v_cmd = np.array([s[1] for s in segs])[idx]
    r_cmd = np.array([s[2] for s in segs])[idx]
    # operator wobble on the yaw rate while moving
    wob = 0.03 * smooth_noise(rng, n, 0.6, H)
    moving = (np.abs(v_cmd) > 0.05)
    r_cmd = r_cmd + wob * moving
    v_ref = rate_limit(v_cmd, 0.6, H)
    r_ref = rate_limit(r_cmd, 1.5, H)
    b_eff = 1.6 * ms.track  # the controller's effective skid-steer track
    side = np.array([-1.0, 1.0, -1.0, 1.0])
    wref = (v_ref[:, None] + side[None, :] * r_ref[:, None] * b_eff / 2) / ms.r_wheel
    # avionics: constant load plus radio bursts (0.8 A for 0.2-0.6 s every few seconds)
    iaux = np.full(n, ms.aux_A)
    tb = float(rng.uniform(0, 3))
    while tb < sc.duration:
        a, b_ = int(tb / H), int((tb + rng.uniform(0.2, 0.6)) / H)
        iaux[a:b_] += 0.8
        tb += float(rng.exponential(4.0)) + 0.5
    # fault ratio per step and wheel, model B flag
    delta = np.zeros((n, 4))
    isb = np.zeros(4, dtype=bool)
    for f in sc.faults:
        w = f.wheel - 1
        isb[w] = f.model == "B"
        if f.kind == "poweron":
            d = np.full(n, f.delta)
        elif f.kind == "abrupt":
            d = np.where(t >= f.onset_s, f.delta, 0.0)
        elif f.kind == "growing":
            d = np.clip(f.rate_per_s * (t - f.onset_s), 0.0, f.delta)
        else:
            ph = np.mod(t - f.onset_s, f.period_s)
            d = np.where((t >= f.onset_s) & (ph < f.contact_s - 1e-9), f.delta, 0.0)
        delta[:, w] = d
    # slope along the path coordinate s (m): grade segments, smooth transitions
    ds = 0.05
    s_off = 80.0
    m_pts = int((s_off + 220.0) / ds)
    grade = np.zeros(m_pts)
    i = 0
    while i < m_pts:
        ln = int(rng.uniform(4.0, 14.0) / ds)
        if sc.climb:
            g = rng.uniform(0.4, 1.0) * sc.max_grade_deg * (1 if rng.random() < 0.75 else -0.5)
        else:
            g = rng.uniform(-1.0, 1.0) * sc.max_grade_deg
        grade[i:i + ln] = g
        i += ln
    from scipy.ndimage import gaussian_filter1d
    theta = np.radians(gaussian_filter1d(grade, 1.2 / ds))
    # terrain: rolling resistance coefficient along each wheel's track
    c0, sig = {"smooth": (0.05, 0.008), "normal": (0.07, 0.02), "rough": (0.09, 0.04)}[sc.terrain]
    dsc = 0.01
    mc = int((s_off + 220.0) / dsc)
    crr = np.empty((4, mc))
    for side_i in range(2):  # left (wheels 1, 3), right (2, 4)
        common = smooth_noise(rng, mc, 0.3, dsc)
        if sc.terrain == "rough":  # rocks: short load pulses
            nrock = rng.poisson(0.6 * mc * dsc)
            pos = rng.integers(0, mc, nrock)
            bumps = np.zeros(mc)
            bumps[pos] = rng.uniform(0.5, 2.0, nrock)
            bumps = gaussian_filter1d(bumps, 0.04 / dsc) * (0.04 / dsc) * math.sqrt(2 * math.pi)
        else:
            bumps = np.zeros(mc)
        for fr in range(2):  # front, rear: rear sees the same track one wheelbase later
            own = smooth_noise(rng, mc, 0.2, dsc)
            prof = c0 + sig * (0.85 * common + 0.53 * own) + 0.08 * bumps
            if fr == 1:
                prof = np.roll(prof, int(round(ms.wheelbase / dsc)))
            crr[side_i + 2 * fr] = np.clip(prof, 0.01, None)
    return dict(wref=wref, iaux=iaux, delta=delta, isb=isb, theta=theta, ds=ds, s_off=s_off,
                crr=crr, dsc=dsc, v_ref=v_ref, r_ref=r_ref, t_idle=t_idle, segs=segs)


# ------------------------------------------------------------------------------------------
# Batched simulation (all scenarios together; arrays (S, 4) per step)
# ------------------------------------------------------------------------------------------

def draw_hardware(sc: Scenario, ms: MotorSet):
    """Per-rover hardware draw: tolerances, sensor errors, ambient, initial state."""
    rng = np.random.default_rng(sc.seed * 7919 + 17)
    u = lambda tol, k=4: 1.0 + rng.uniform(-tol, tol, k)  # noqa: E731
    amb = sc.ambient_c if sc.ambient_c is not None else float(rng.uniform(-20.0, 40.0))
    hw = dict(
        R=ms.R * u(ms.tol), L=ms.L * u(ms.tol), Ke=ms.Ke * u(ms.tol),
        Jm=ms.J_motor * u(ms.tol), b=ms.b * u(ms.fric_tol), tau_c=ms.tau_c * u(ms.fric_tol),
        k_gear=ms.k_gear * u(ms.fric_tol),
        R_lead=np.array([ms.R_lead_front, ms.R_lead_front, ms.R_lead_rear, ms.R_lead_rear]) * u(0.1),
        ambient=amb,
        i_off=rng.choice([-1, 1], 4) * rng.uniform(2e-3, 8e-3, 4),
        i_gain=1.0 + rng.uniform(-0.005, 0.005, 4),
        v_off=rng.uniform(-5e-3, 5e-3, 4),
        v_gain=1.0 + rng.uniform(-0.003, 0.003, 4),
        enc_off=rng.uniform(0, 1, 4), ecc=rng.uniform(0.1, 0.3, 4) * 2 * math.pi / ms.cpr,
        ecc_ph=rng.uniform(0, 2 * math.pi, 4), th_off=rng.uniform(-0.5, 0.5, 4),
        rth_wh=ms.rth_wh * u(0.1), rth_ha=ms.rth_ha * u(0.1),
        ppm=35e-6, r0=ms.R0 * sc.r0_scale * math.exp(0.025 * max(0.0, 25.0 - amb)),
    )
    return hw


def simulate_batch(items: list[tuple[Scenario, MotorSet]]):
    S = len(items)
    ns = [int(round(sc.duration / H)) for sc, _ in items]
    n = max(ns)
    inp = []
    for (sc, ms), ni in zip(items, ns):  # each scenario's own length (deterministic), padded
        p_ = build_inputs(sc, ms, ni)
        for key in ("wref", "iaux", "delta"):
            a_ = p_[key]
            p_[key] = np.concatenate([a_, np.repeat(a_[-1:], n - ni, axis=0)]) if n > ni else a_
        inp.append(p_)
    hws = [draw_hardware(sc, ms) for sc, ms in items]
    f64 = lambda a: np.asarray(a, dtype=float)  # noqa: E731
    P = lambda key: f64([getattr(ms, key) for _, ms in items])[:, None]  # noqa: E731  (S,1)
    Hk = lambda key: f64([hw[key] for hw in hws])  # noqa: E731
    R_ref, L0, Ke0, Jm = Hk("R"), Hk("L"), Hk("Ke"), Hk("Jm")
    bv, tau_c, k_gear, R_lead = Hk("b"), Hk("tau_c"), Hk("k_gear"), Hk("R_lead")
    amb = Hk("ambient")[:, None]
    R_lead = R_lead * (1 + ALPHA_CU * (amb - T_REF_C))
    enc_off, ecc, ecc_ph = Hk("enc_off"), Hk("ecc"), Hk("ecc_ph")
    cpr = P("cpr")
    kp, ki, ke_nom = P("kp"), P("ki"), P("Ke")
    rw, track, wb, hcg = P("r_wheel"), P("track"), P("wheelbase"), P("cog_h")
    mass = P("mass")[:, 0]
    Jw = Jm + P("J_wheel")
    mu_max, s0, mu_lat = P("mu_max"), P("s0"), P("mu_lat")[:, 0]
    R_br = P("R_bridge")
    Iz = mass * (wb[:, 0] ** 2 + track[:, 0] ** 2) / 12.0
    Wt = mass * G
    cells, cap = P("cells")[:, 0], P("cap_Ah")[:, 0]
    r0, R1, tau1 = Hk("r0"), P("R1")[:, 0], P("tau1")[:, 0]
    rth_wh, rth_ha = Hk("rth_wh"), Hk("rth_ha")
    Cw = P("tau_w") / P("rth_wh")
    Ch = P("tau_h") / P("rth_ha")
    side = np.array([-1.0, 1.0, -1.0, 1.0])[None, :]
    front = np.array([1.0, 1.0, 0.0, 0.0])[None, :]
    isb = np.array([p["isb"] for p in inp])
    wref_all = np.stack([p["wref"] for p in inp])  # (S,n,4)
    iaux_all = np.stack([p["iaux"] for p in inp])
    delta_all = np.stack([p["delta"] for p in inp])
    theta_prof = np.stack([p["theta"] for p in inp])
    ds, s_off = inp[0]["ds"], inp[0]["s_off"]
    crr_prof = np.stack([p["crr"] for p in inp])  # (S,4,mc)
    dsc = inp[0]["dsc"]
    mc = crr_prof.shape[2]
    crr_flat = crr_prof.reshape(-1)
    crr_base = (np.arange(S)[:, None] * 4 + np.arange(4)[None, :]) * mc
    th_base = np.arange(S) * theta_prof.shape[1]
    th_flat = theta_prof.reshape(-1)
    rip = [ripple_tables(ms) for _, ms in items]
    rip_d = rip[0][0]
    rip_gi = np.stack([r[1] for r in rip])  # (S,nd)
    rip_gv = np.stack([r[2] for r in rip])
    nd = len(rip_d)

    # state
    w = np.zeros((S, 4)); phi = np.zeros((S, 4)); I = np.zeros((S, 4)); xI = np.zeros((S, 4))
    west = np.zeros((S, 4))
    WIN = 20
    ring = np.zeros((WIN, S, 4))
    v = np.zeros(S); r = np.zeros(S); psi = np.zeros(S); px = np.zeros(S); py = np.zeros(S)
    s_path = np.zeros(S); s_wh = np.zeros((S, 4)); acc = np.zeros(S)
    pre = np.array([sc.preheat_K for sc, _ in items])[:, None]
    Tw = amb + pre * np.ones((1, 4)); Th = amb + 0.8 * pre * np.ones((1, 4))
    soc = np.array([sc.soc0 for sc, _ in items]); vrc = np.zeros(S); ibat = np.zeros(S)
    vbus_c = cells * ocv_cell(soc)
    alpha_w = 1.0 - math.exp(-H * 2 * math.pi * 30.0)
    alpha_vb = 1.0 - math.exp(-H / 0.02)
    alpha_a = 1.0 - math.exp(-H / 0.02)
    t_aw = 0.1
    dmax = 0.95
    v_eps, r_c = 0.1, 0.05
    two_pi = 2 * math.pi

    rec = dict(
        phi=np.zeros((S, n + 1, 4)), imeas=np.zeros((S, n, 4), np.float32),
        vmeas=np.zeros((S, n, 4), np.float32), w=np.zeros((S, n, 4), np.float32),
        duty=np.zeros((S, n, 4), np.float32), iavg=np.zeros((S, n, 4), np.float32),
        vbus=np.zeros((S, n), np.float32), Tw=np.zeros((S, n // 10 + 1, 4), np.float32),
        pose=np.zeros((S, n // 100 + 1, 3)), slip=np.zeros((S, n, 4), np.float32),
        soc=np.zeros((S, n // 100 + 1)),
    )
    for k in range(n):
        wref = wref_all[:, k, :]
        dl = delta_all[:, k, :]
        # --- controller (encoder counts, window speed, PI) --------------------------------
        cnt = np.floor((phi + ecc * np.sin(phi + ecc_ph)) * cpr / two_pi + enc_off)
        j = k % WIN
        w_raw = (cnt - ring[j]) * (two_pi / cpr) / (WIN * H) if k >= WIN else 0.0 * cnt
        ring[j] = cnt
        west += alpha_w * (w_raw - west)
        e = wref - west
        u = ke_nom * wref + kp * e + xI
        vb = vbus_c[:, None]
        duty = np.clip(u / vb, -dmax, dmax)
        xI += H * (ki * e + (duty * vb - u) / t_aw)
        # --- battery ------------------------------------------------------------------------
        vbus = cells * ocv_cell(soc) - r0 * ibat - vrc
        # --- motor electrical (exact over the step, w frozen) -------------------------------
        onem = 1.0 - dl
        Rw = R_ref * (1 + ALPHA_CU * (Tw - T_REF_C)) * onem
        Lw = L0 * onem
        Kw = Ke0 * np.where(isb, onem * onem, 1.0)
        Rt = Rw + R_br + R_lead
        vin = duty * vbus[:, None]
        iss = (vin - Kw * w) / Rt
        te = Lw / Rt
        ex = np.exp(-H / te)
        di = I - iss
        imid = iss + di * np.exp(-0.5 * H / te)
        iavg = iss + di * (te / H) * (1.0 - ex)
        I = iss + di * ex
        # ADC conversion at mid-step, PWM centre: value + residual ripple of the RC filter
        ad = np.abs(duty) * (nd - 1)
        i0 = np.minimum(ad.astype(int), nd - 2)
        fr = ad - i0
        rows = np.arange(S)[:, None]
        gi = rip_gi[rows, i0] * (1 - fr) + rip_gi[rows, i0 + 1] * fr
        gv = rip_gv[rows, i0] * (1 - fr) + rip_gv[rows, i0 + 1] * fr
        sgn_d = np.sign(duty)
        imeas = imid + sgn_d * gi * vbus[:, None] / Rt
        vmeas = vin - R_br * imid + sgn_d * gv * vbus[:, None]
        # --- mechanics ---------------------------------------------------------------------
        th = th_flat[th_base + np.clip(((s_path + s_off) / ds).astype(int), 0, theta_prof.shape[1] - 1)]
        cth, sth = np.cos(th), np.sin(th)
        lf = 0.5 * wb[:, 0]
        shift = (Wt * sth + mass * acc) * hcg[:, 0] / wb[:, 0]
        Nf = 0.5 * (Wt * cth * lf / wb[:, 0] - shift)
        Nr = 0.5 * (Wt * cth * lf / wb[:, 0] + shift)
        N = np.clip(front * Nf[:, None] + (1 - front) * Nr[:, None], 0.5, None)
        uc = v[:, None] + side * r[:, None] * track / 2
        wr = w * rw
        D = np.sqrt(np.maximum(np.abs(wr), np.abs(uc)) ** 2 + v_eps ** 2)
        sl = (wr - uc) / D
        exs = np.exp(-np.abs(sl) / s0)
        F = mu_max * np.sign(sl) * (1 - exs) * N
        dmu = mu_max / s0 * exs
        dF_dw = dmu * N * rw / D
        dF_du = -dmu * N / D
        ci = np.clip(((s_wh + s_off) / dsc).astype(int), 0, mc - 1)
        crr = crr_flat[crr_base + ci]
        Tm = Kw * iavg  # Kt = Ke (SI), scaled by the short like Ke
        tres = crr * N * rw + tau_c + k_gear * np.abs(Tm)
        # linearly implicit in the smooth torques, Coulomb friction (gearbox + rolling
        # resistance) as the backward-Euler projection: stick when its impulse can stop the
        # wheel, else slip against the new direction of rotation (no creep at standstill)
        Toth = Tm - F * rw - bv * w
        Jeff = Jw - H * (-dF_dw * rw - bv - Kw * Kw / Rt)
        w_pred = w + H * Toth / Jeff
        w_new = np.sign(w_pred) * np.maximum(np.abs(w_pred) - H * tres / Jeff, 0.0)
        Fc = F + dF_dw * (w_new - w)
        Fx = Fc.sum(1) - Wt * sth
        v_new = v + H * Fx / (mass - H * dF_du.sum(1))
        tr = np.tanh(r / r_c)
        Mz = (track[:, 0] / 2) * (Fc * side).sum(1) - mu_lat * Wt * cth * (wb[:, 0] / 4) * tr
        dMz = (track[:, 0] / 2) ** 2 * dF_du.sum(1) - mu_lat * Wt * cth * (wb[:, 0] / 4) * (1 - tr * tr) / r_c
        r_new = r + H * Mz / (Iz - H * dMz)
        acc += alpha_a * ((v_new - v) / H - acc)
        phi = phi + 0.5 * H * (w + w_new)
        s_wh += H * uc
        s_path += H * v_new
        psi += H * r_new
        px += H * v_new * np.cos(psi)
        py += H * v_new * np.sin(psi)
        w, v, r = w_new, v_new, r_new
        # --- thermal ------------------------------------------------------------------------
        q = iavg * iavg * Rw
        qwh = (Tw - Th) / rth_wh
        Tw += H * (q - qwh) / Cw
        Th += H * (qwh - (Th - amb) / rth_ha) / Ch
        # --- battery state ------------------------------------------------------------------
        ibat = (duty * iavg).sum(1) + iaux_all[:, k]
        soc -= H * ibat / (3600.0 * cap)
        vrc += H * (ibat * R1 - vrc) / tau1
        vbus_c += alpha_vb * (vbus - vbus_c)
        # --- record -------------------------------------------------------------------------
        rec["phi"][:, k + 1] = phi
        rec["imeas"][:, k] = imeas
        rec["vmeas"][:, k] = vmeas
        rec["w"][:, k] = w
        rec["duty"][:, k] = duty
        rec["iavg"][:, k] = iavg
        rec["vbus"][:, k] = vbus
        rec["slip"][:, k] = sl
        if k % 10 == 0:
            rec["Tw"][:, k // 10] = Tw
        if k % 100 == 0:
            rec["pose"][:, k // 100] = np.stack([px, py, psi], 1)
            rec["soc"][:, k // 100] = soc
    out = []
    for i in range(len(items)):
        ni = ns[i]
        out.append({
            "n": ni, "inp": inp[i], "hw": hws[i],
            **{kk: (vv[i, :ni + 1] if kk == "phi" else vv[i]) for kk, vv in rec.items()},
        })
    return out


# ------------------------------------------------------------------------------------------
# Telemetry, frames, log
# ------------------------------------------------------------------------------------------

def crc8_table() -> np.ndarray:
    tab = np.zeros(256, dtype=np.uint8)
    for i in range(256):
        c = i
        for _ in range(8):
            c = ((c << 1) ^ 0x1D) & 0xFF if c & 0x80 else (c << 1) & 0xFF
        tab[i] = c
    return tab


CRC_TAB = crc8_table()


def crc8_rows(arb_id: int, rows: np.ndarray) -> np.ndarray:
    """CRC-8/SAE-J1850 over ID low, ID high, data bytes 0-6, for every row of ``rows``."""
    crc = np.full(rows.shape[0], 0xFF, dtype=np.uint8)
    for byte in (arb_id & 0xFF, (arb_id >> 8) & 0xFF):
        crc = CRC_TAB[crc ^ np.uint8(byte)]
    for c in range(7):
        crc = CRC_TAB[crc ^ rows[:, c]]
    return crc ^ np.uint8(0xFF)


def _crc_plain(data: bytes) -> int:
    c = 0xFF
    for b_ in data:
        c = int(CRC_TAB[c ^ b_])
    return c ^ 0xFF


class Encoder:
    def __init__(self):
        import cantools
        self.db = cantools.database.load_file(str(DBC_PATH))
        self.msgs = {m.frame_id: m for m in self.db.messages}
        self.ranges = {}
        for m in self.db.messages:
            for s in m.signals:
                self.ranges[(m.frame_id, s.name)] = (s.minimum, s.maximum)

    def clip(self, fid, name, x):
        lo, hi = self.ranges[(fid, name)]
        return np.clip(x, lo, hi)

    def encode_rows(self, fid: int, cols: dict, counters: np.ndarray) -> np.ndarray:
        """Encode with cantools (CRC 0), then put the CRC in byte 7. Returns (K, 8) uint8."""
        m = self.msgs[fid]
        names = list(cols)
        vals = [self.clip(fid, nm, np.asarray(cols[nm], dtype=float)).tolist() for nm in names]
        enc = m.encode
        out = bytearray()
        extra = {"Reserved": 0, "Crc": 0}
        if fid in (0x221, 0x222, 0x223, 0x224):
            extra["Spare"] = 0
        for j, c in enumerate(counters.tolist()):
            d = {nm: vals[i][j] for i, nm in enumerate(names)}
            d["AliveCounter"] = c
            d.update(extra)
            out += enc(d, scaling=True, strict=True)
        rows = np.frombuffer(bytes(out), dtype=np.uint8).reshape(-1, 8).copy()
        rows[:, 7] = crc8_rows(fid, rows)
        return rows


def self_test(enc: Encoder) -> None:
    assert _crc_plain(b"123456789") == 0x4B
    for hx, want in (("00000000", 0x59), ("F20183", 0x37), ("0FAA0055", 0x79),
                     ("00FF5511", 0xB8), ("332255AABBCCDDEEFF", 0xCB),
                     ("926B55", 0x8C), ("FFFFFFFF", 0x74)):
        assert _crc_plain(bytes.fromhex(hx)) == want, hx
    ex = [
        (0x201, {"ArmatureCurrent": 1.0, "WheelSpeed": 10.0, "ArmatureVoltage": 7.0}, 5, "E803E803581B0538"),
        (0x204, {"ArmatureCurrent": -0.25, "WheelSpeed": -3.5, "ArmatureVoltage": -6.0}, 15, "06FFA2FE90E80FF3"),
        (0x210, {"SimTime": 1234, "Running": 1, "RealTime": 1, "Overrun": 0, "Stopping": 0,
                 "MotorRate": 100}, 0, "D2040000430600FC"),
        (0x211, {"PositionX": 1.5, "PositionY": -2.25, "Heading": 0.5}, 0, "96001FFF881300EA"),
        (0x222, {"WindingTemperature": 45.3}, 7, "C50100000000076A"),
    ]
    for fid, cols, cnt, want in ex:
        rows = enc.encode_rows(fid, {k: [v] for k, v in cols.items()}, np.array([cnt]))
        got = bytes(rows[0]).hex().upper()
        assert got == want, (hex(fid), got, want)


def quantize(x, fs, bits):
    lsb = 2.0 * fs / (1 << bits)
    return np.clip(np.round(x / lsb) * lsb, -fs, fs - lsb)


def make_frames(sc: Scenario, ms: MotorSet, res: dict, enc: Encoder, thermal_frames: bool):
    """Telemetry sampling and all frames: returns (timestamps, ids, rows) sorted, plus stats."""
    rng = np.random.default_rng(sc.seed * 104729 + 3)
    hw = res["hw"]
    n = res["n"]
    T = 1.0 / sc.rate_hz
    K = int(math.floor((sc.duration - 2e-3) / T))
    kk = np.arange(0, K + 1)
    tcap = kk * T + np.clip(rng.normal(0, 15e-6, K + 1), -50e-6, 50e-6)
    tcap[0] = max(tcap[0], 0.0)
    tcap = np.clip(tcap, 0.0, (n - 1) * H)
    # encoder counts at the capture instants (angle interpolated between steps)
    x = tcap / H
    i0 = np.minimum(x.astype(int), n - 1)
    fr = (x - i0)[:, None]
    ph = res["phi"][i0] * (1 - fr) + res["phi"][i0 + 1] * fr
    cnt = np.floor((ph + hw["ecc"] * np.sin(ph + hw["ecc_ph"])) * ms.cpr / (2 * math.pi) + hw["enc_off"])
    speed = np.diff(cnt, axis=0) * (2 * math.pi / ms.cpr) / T  # frames k = 1..K
    # latest ADC conversion (mid-step) before the capture instant; RC leak from the previous one
    m = np.clip(np.floor(tcap[1:] / H - 0.5).astype(int), 1, n - 1)
    leak = math.exp(-0.5 * H / 2e-4)
    i_an = res["imeas"][m] + leak * (res["imeas"][m - 1] - res["imeas"][m])
    v_an = res["vmeas"][m] + leak * (res["vmeas"][m - 1] - res["vmeas"][m])
    i_lsb = 2 * ms.i_fs / (1 << ms.i_bits)
    v_lsb = 2 * ms.v_fs / (1 << ms.v_bits)
    cur = quantize(i_an * hw["i_gain"] + hw["i_off"] + rng.normal(0, 3e-3, i_an.shape), ms.i_fs, ms.i_bits)
    vol = quantize(v_an * hw["v_gain"] + hw["v_off"] + rng.normal(0, 4e-3, v_an.shape), ms.v_fs, ms.v_bits)
    # logger clock: rover time * (1 + ppm) + latency
    ppm = hw["ppm"]
    tc = tcap[1:]
    ts_list, id_list, row_list = [], [], []
    counters = {}

    def nxt(fid, k):
        c0 = counters.get(fid, 0)
        counters[fid] = c0 + k
        return (c0 + np.arange(k)) % 16

    for wi in range(4):
        fid = 0x201 + wi
        lat = 0.18e-3 + 0.125e-3 * wi + rng.uniform(0, 40e-6, len(tc))
        ts = tc * (1 + ppm) + lat
        rows = enc.encode_rows(fid, {"ArmatureCurrent": cur[:, wi], "WheelSpeed": speed[:, wi],
                                     "ArmatureVoltage": vol[:, wi]}, nxt(fid, len(tc)))
        ts_list.append(ts); id_list.append(np.full(len(tc), fid)); row_list.append(rows)
    # 10 Hz status, pose (and thermal) frames
    nt = int(math.floor((sc.duration - 1e-3) / 0.1)) + 1
    tt = np.arange(nt) * 0.1
    ts0 = tt * (1 + ppm) + 0.75e-3
    simms = np.round(tt * 1000.0)
    rows = enc.encode_rows(0x210, {"SimTime": simms, "Running": np.ones(nt), "RealTime": np.ones(nt),
                                   "Overrun": np.zeros(nt), "Stopping": np.zeros(nt),
                                   "MotorRate": np.full(nt, sc.rate_hz)}, nxt(0x210, nt))
    ts_list.append(ts0); id_list.append(np.full(nt, 0x210)); row_list.append(rows)
    pose = res["pose"][:nt]
    hd = (pose[:, 2] + math.pi) % (2 * math.pi) - math.pi
    rows = enc.encode_rows(0x211, {"PositionX": pose[:, 0], "PositionY": pose[:, 1], "Heading": hd},
                           nxt(0x211, nt))
    ts_list.append(ts0 + 0.13e-3); id_list.append(np.full(nt, 0x211)); row_list.append(rows)
    tw = res["Tw"][np.minimum(np.round(tt / (10 * H)).astype(int), len(res["Tw"]) - 1)]
    if thermal_frames:
        for wi in range(4):
            fid = 0x221 + wi
            temp = tw[:, wi] + hw["th_off"][wi] + rng.normal(0, 0.1, nt)
            rows = enc.encode_rows(fid, {"WindingTemperature": temp}, nxt(fid, nt))
            ts_list.append(ts0 + (0.26 + 0.125 * wi) * 1e-3)
            id_list.append(np.full(nt, fid)); row_list.append(rows)
    ts = np.concatenate(ts_list)
    ids = np.concatenate(id_list)
    rows = np.concatenate(row_list)
    order = np.argsort(ts, kind="stable")
    # --- stats ----------------------------------------------------------------------------
    w_true = res["w"][:n]
    wref = res["inp"]["wref"][:n]
    mov = np.abs(wref).max(1) > 1.0
    moving_any = np.abs(w_true).max(1) > 0.5
    fm_idx = int(np.argmax(moving_any)) if moving_any.any() else 0
    iavg = res["iavg"][:n]
    err = (w_true - wref)[mov]
    lim = {k: enc.ranges[(0x201, k)] for k in ("ArmatureCurrent", "WheelSpeed", "ArmatureVoltage")}
    out_of_range = int(sum(((a < lim[k][0]) | (a > lim[k][1])).sum() for k, a in
                           (("ArmatureCurrent", cur), ("WheelSpeed", speed), ("ArmatureVoltage", vol))))
    Tw0 = res["Tw"][0]
    stats = {
        "frames": int(len(ts)),
        "first_motion_s": fm_idx * H * (1 + ppm),
        "current_max_A": np.abs(cur).max(0).round(3).tolist(),
        "current_mean_moving_A": np.abs(iavg[mov]).mean(0).round(3).tolist() if mov.any() else [0] * 4,
        "current_frac_above_rated": float((np.abs(iavg[mov]) > ms.rated_A).mean()) if mov.any() else 0.0,
        "voltage_max_V": np.abs(vol).max(0).round(3).tolist(),
        "speed_max_rad_s": np.abs(speed).max(0).round(2).tolist(),
        "speed_track_rms_rad_s": float(np.sqrt((err ** 2).mean())) if err.size else 0.0,
        "duty_sat_frac": float((np.abs(res["duty"][:n]) > 0.949).mean()),
        "vbus_min_max_V": [round(float(res["vbus"][:n].min()), 3), round(float(res["vbus"][:n].max()), 3)],
        "soc_drop": round(float(res["soc"][0] - res["soc"][n // 100 - 1]), 4),
        "winding_start_C": Tw0.round(2).tolist(),
        "winding_rise_max_K": (res["Tw"][: n // 10].max(0) - Tw0).round(2).tolist(),
        "winding_fall_max_K": (Tw0 - res["Tw"][: n // 10].min(0)).round(2).tolist(),
        "ambient_C": round(float(hw["ambient"]), 2),
        "slip_p99": float(np.percentile(np.abs(res["slip"][:n][mov]), 99)) if mov.any() else 0.0,
        "distance_m": round(float(np.hypot(*res["pose"][n // 100 - 1, :2])), 2),
        "out_of_range_values": out_of_range,
        "adc_lsb": {"current_A": i_lsb, "voltage_V": v_lsb},
        "speed_quantum_rad_s": round(2 * math.pi / ms.cpr / T, 4),
    }
    return ts[order], ids[order], rows[order], stats


def write_log(path: Path, ts, ids, rows) -> None:
    import can
    with can.Logger(str(path)) as lg:
        data = rows.tobytes()
        for i, (t, fid) in enumerate(zip(ts.tolist(), ids.tolist())):
            lg.on_message_received(can.Message(timestamp=EPOCH + t, arbitration_id=int(fid),
                                               is_extended_id=False, dlc=8,
                                               data=data[8 * i:8 * i + 8], channel=0))


def entry_for(sc: Scenario, ms: MotorSet, path: Path, stats: dict, ppm: float) -> dict:
    faults = []
    for f in sc.faults:
        d = f.truth()
        d["onset_s"] = round(f.onset_s * (1 + ppm), 6)
        faults.append(d)
    return {
        "name": sc.name, "file": str(path), "faults": faults, "healthy": not sc.faults,
        "first_motion_s": round(stats["first_motion_s"], 4), "epoch": EPOCH,
        "motor_set": ms.name, "rate_hz": sc.rate_hz, "duration_s": sc.duration,
        "terrain": sc.terrain, "note": sc.note, "seed": sc.seed, **stats,
    }


# ------------------------------------------------------------------------------------------
# CLI
# ------------------------------------------------------------------------------------------

def generate(scs: list[Scenario], run_set: str, out: Path, fmt: str, thermal_frames: bool,
             enc: Encoder) -> list[dict]:
    return generate_jobs([(sc, run_set, out) for sc in scs], fmt, thermal_frames, enc)


def generate_jobs(jobs: list[tuple[Scenario, str, Path]], fmt: str, thermal_frames: bool,
                  enc: Encoder) -> list[dict]:
    """``generate`` of each ``(scenario, motor set, directory)``, every one in a single batch
    of the simulator (its steps cost the same for one scenario as for several; each
    scenario's inputs, hardware and noise are its own)."""
    items = [(sc, MOTOR_SETS[sc.motor_set or run_set] if run_set == "table1" else MOTOR_SETS[run_set])
             for sc, run_set, _ in jobs]
    scs = [sc for sc, _, _ in jobs]
    outs = [out for _, _, out in jobs]
    for sc, _ms in items:
        if sc.duration < 40 or sc.duration > 120:
            print(f"warning: {sc.name} lasts {sc.duration} s (40-120 s wanted)", file=sys.stderr)
    t0 = time.perf_counter()
    res = simulate_batch(items)
    t_sim = time.perf_counter() - t0
    print(f"simulated {len(items)} scenarios ({sum(sc.duration for sc in scs):.0f} s of rover time) "
          f"in {t_sim:.1f} s", flush=True)
    manifest = []
    for (sc, ms), r, out in zip(items, res, outs):
        tw = time.perf_counter()
        ts, ids, rows, st = make_frames(sc, ms, r, enc, thermal_frames)
        path = out / f"{sc.name}.{fmt}"
        write_log(path, ts, ids, rows)
        e = entry_for(sc, ms, path, st, r["hw"]["ppm"])
        e["write_s"] = round(time.perf_counter() - tw, 2)
        for f in e["faults"]:
            if f["kind"] != "poweron" and f["onset_s"] - e["first_motion_s"] < 8.0:
                print(f"warning: {sc.name}: short on wheel {f['wheel']} starts "
                      f"{f['onset_s'] - e['first_motion_s']:.1f} s after first motion (< 8 s)",
                      file=sys.stderr)
        manifest.append(e)
        print(f"wrote {path.name}: {ms.name}, {sc.rate_hz} Hz, {st['frames']} frames, "
              f"first motion {st['first_motion_s']:.2f} s, "
              f"I max {max(st['current_max_A']):.2f} A (mean moving {max(st['current_mean_moving_A']):.2f} A, "
              f">rated {100 * st['current_frac_above_rated']:.1f} %), "
              f"V max {max(st['voltage_max_V']):.2f} V, bus {st['vbus_min_max_V'][0]:.2f}-{st['vbus_min_max_V'][1]:.2f} V, "
              f"w max {max(st['speed_max_rad_s']):.1f} rad/s, track rms {st['speed_track_rms_rad_s']:.2f} rad/s, "
              f"duty sat {100 * st['duty_sat_frac']:.2f} %, "
              f"amb {st['ambient_C']:.1f} C, dT +{max(st['winding_rise_max_K']):.1f}/-{max(st['winding_fall_max_K']):.1f} K, "
              f"slip p99 {st['slip_p99']:.2f}, dist {st['distance_m']:.0f} m, "
              f"out of range {st['out_of_range_values']}, write {e['write_s']:.1f} s", flush=True)
    return manifest


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="pwm_out", help="output directory")
    ap.add_argument("--only", default="", help="comma-separated scenario names")
    ap.add_argument("--format", default="blf", help="log extension: blf (default), log, asc, csv, trc")
    ap.add_argument("--motor-set", default="table1", choices=sorted(MOTOR_SETS),
                    help="table1 (default): the paper's motor, and the 24 V set only where a "
                         "scenario names it; v24: every scenario on the 24 V set")
    ap.add_argument("--thermal-frames", action="store_true", help="also send MotorThermal frames")
    ap.add_argument("--check", action="store_true", help="replay each log through rover_hil and score")
    ap.add_argument("--no-generate", action="store_true", help="with --check: reuse existing logs")
    ap.add_argument("--jobs", type=int, default=2, help="parallel replays with --check")
    ap.add_argument("--list", action="store_true")
    a = ap.parse_args(argv)
    scs = scenarios()
    if a.list:
        for sc in scs:
            print(sc.name, sc.motor_set or "-", sc.rate_hz, [f.truth() for f in sc.faults])
        return 0
    if a.only:
        want = set(a.only.split(","))
        unknown = want - {sc.name for sc in scs}
        if unknown:
            print(f"unknown scenario(s): {sorted(unknown)}", file=sys.stderr)
            return 2
        scs = [sc for sc in scs if sc.name in want]
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    man_path = out / "manifest.json"
    t_gen = 0.0
    if a.no_generate:
        if not man_path.exists():
            print(f"no {man_path}", file=sys.stderr)
            return 2
        old = {e["name"]: e for e in json.loads(man_path.read_text())["scenarios"]}
        manifest = [old[sc.name] for sc in scs if sc.name in old]
    else:
        enc = Encoder()
        self_test(enc)
        tg = time.perf_counter()
        manifest = generate(scs, a.motor_set, out, a.format, a.thermal_frames, enc)
        t_gen = time.perf_counter() - tg
        sets = sorted({e["motor_set"] for e in manifest})
        head = {"generator": "tools/pwm_rover_sim.py", "epoch": EPOCH, "run_motor_set": a.motor_set,
                "thermal_frames": a.thermal_frames,
                "motor_sets": {s: {k: v for k, v in MOTOR_SETS[s].__dict__.items()} for s in sets}}
        man_path.write_text(json.dumps({**head, "scenarios": manifest}, indent=1))
        print(f"generation {t_gen:.1f} s; manifest {man_path}")
    for s in sorted({e["motor_set"] for e in manifest} - {"table1"}):
        (out / f"motor_{s}.toml").write_text(MOTOR_SETS[s].motor_toml())
    if not a.check:
        return 0
    tc = time.perf_counter()

    def one(e):
        mf = None if e["motor_set"] == "table1" else out / f"motor_{e['motor_set']}.toml"
        rr = run_replay(Path(e["file"]), mf)
        if rr["rc"] != 0:  # keep the evidence (a failed replay is scored as it is)
            Path(str(e["file"]) + ".replay_error.txt").write_text(rr["stderr"])
            print(f"  replay of {e['name']} failed (rc {rr['rc']}: {rr['last_stderr'][:120]!r}); "
                  f"stderr kept in {e['file']}.replay_error.txt", flush=True)
        return e, rr

    results = []
    with ThreadPoolExecutor(max_workers=max(1, a.jobs)) as ex:
        for e, rr in ex.map(one, manifest):
            sc_ = score(e, rr)
            results.append({"name": e["name"], "rc": rr["rc"], "wall_s": rr["wall_s"], "score": sc_,
                            "retried_after": rr.get("retried_after"),
                            "last_stderr": rr["last_stderr"], "n_alerts": len(rr["alerts"]),
                            "kinds": sc_["other_kinds"], "motor_set": e["motor_set"]})
            print(f"  replayed {e['name']} ({e['motor_set']}): rc {rr['rc']}, {rr['wall_s']:.1f} s, "
                  f"{len(rr['alerts'])} alerts, other kinds {sc_['other_kinds']}, "
                  f"last stderr: {rr['last_stderr'][:160]!r}", flush=True)
    t_chk = time.perf_counter() - tc
    print()
    print_table(results)
    n_pass = sum(1 for r in results for row in r["score"]["rows"] if row["verdict"] == "PASS")
    n_all = sum(len(r["score"]["rows"]) for r in results)
    total = f"TOTAL {n_pass}/{n_all} PASS (generation {t_gen:.0f} s, check {t_chk:.0f} s)"
    print("\n" + total)
    with open(out / "check_table.txt", "w") as fh:
        print_table(results, file=fh)
        print("\n" + total, file=fh)
    (out / "check_results.json").write_text(json.dumps(results, indent=1, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
