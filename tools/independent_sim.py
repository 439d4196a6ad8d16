#!/usr/bin/env python3
"""Independent rover telemetry simulator for testing the ground station's fault detection.

Written only from docs/wire_contract.md, protocols/rover_hil.dbc and the source paper
(DC motor eqs. 2-3, short-circuit Models A and B, Table I).  It imports nothing from the
emulator, ground station or protocols packages; the CRC is computed here and the signals
are encoded with cantools from the DBC.

Physics
-------
Per wheel k (1 FL, 2 FR, 3 RL, 4 RR; left = 1, 3; right = 2, 4):

    L_k di_k/dt = V_k - R_k i_k - Ke_k w_k
    J  dw_k/dt  = Kt_k i_k - b w_k - r F_k + tau_rr,k
    F_k = Cs (r w_k - v - s_k (W/2) wz)            (linear slip "stiffness", s = -1 left, +1 right)

Body (planar, skid steer):

    m  dv/dt  = sum F_k - m g sin(theta) (grade)
    Iz dwz/dt = sum s_k (W/2) F_k - M_turn tanh(wz / eps)   (lateral-skid moment)
    tau_rr,k  = -r Crr (m g cos theta / 4) tanh(r w_k / eps_v)

The linear part (currents, wheel speeds, body speed, yaw rate: 10 states) is integrated
exactly (zero-order hold, matrix exponential) at a 1 ms step; the small nonlinear terms
(rolling resistance, turning moment, grade) enter as inputs held over the step.  The
electrical time constant L/R = 25 us is far below the step, which the exact discretisation
handles.  The ZOH matrices are recomputed whenever a parameter (temperature, fault) has moved
by more than 1e-4 relative.

Run ``python tools/independent_sim.py --out DIR`` to write every scenario, or add ``--check``
to replay each file through ``python -m rover_hil replay`` and score the alerts.

Other rovers: ``--motor NAME`` picks a built-in motor set (``MOTOR_SETS``; ``table1``, the
paper's motor on a Lynxmotion-class body, is the default and gives the same logs as before).
Each set is a motor (R, L, Ke, Kt at the wheel, friction, inertia, supply, rated current) with a
body, PI gains, sensor noise and thermal constants that make a sensible drive for it.  With
``--check`` a set other than ``table1`` is also written as a ``[motor]`` TOML file
(``DIR/motor_NAME.toml``, see protocols/motor.py for the keys) and passed to the replay with
``--motor``, so the ground station judges the wheels against the rover's own nominal motor.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.linalg import expm

REPO = Path(__file__).resolve().parent.parent
DBC_PATH = REPO / "protocols" / "rover_hil.dbc"

# ----------------------------------------------------------------------------------------
# CRC-8/SAE-J1850 (poly 0x1D, init 0xFF, xorout 0xFF, not reflected)
# ----------------------------------------------------------------------------------------


def _crc_table() -> list[int]:
    table = []
    for byte in range(256):
        c = byte
        for _ in range(8):
            c = ((c << 1) ^ 0x1D) & 0xFF if c & 0x80 else (c << 1) & 0xFF
        table.append(c)
    return table


_CRC_TABLE = _crc_table()


def crc8_j1850(data: bytes) -> int:
    c = 0xFF
    for b in data:
        c = _CRC_TABLE[c ^ b]
    return c ^ 0xFF


def frame_crc(arbitration_id: int, data7: bytes) -> int:
    return crc8_j1850(bytes((arbitration_id & 0xFF, (arbitration_id >> 8) & 0xFF)) + bytes(data7[:7]))


# ----------------------------------------------------------------------------------------
# Encoding (cantools from the DBC, CRC computed here)
# ----------------------------------------------------------------------------------------

MOTOR_IDS = {1: 0x201, 2: 0x202, 3: 0x203, 4: 0x204}
STATUS_ID = 0x210
POSE_ID = 0x211


class Encoder:
    def __init__(self) -> None:
        import cantools

        self.db = cantools.database.load_file(str(DBC_PATH))
        self.msgs = {m.frame_id: m for m in self.db.messages}
        self.ranges = {}
        for m in self.db.messages:
            for s in m.signals:
                self.ranges[(m.frame_id, s.name)] = (s.minimum, s.maximum)

    def encode(self, frame_id: int, values: dict) -> bytes:
        msg = self.msgs[frame_id]
        vals = dict(values)
        for k, v in vals.items():
            lo, hi = self.ranges[(frame_id, k)]
            if isinstance(v, float):
                if math.isnan(v):
                    raise ValueError("NaN")
                v = min(max(v, lo), hi)  # saturate at the signal range (also +-inf)
            vals[k] = v
        vals.setdefault("Reserved", 0)
        vals["Crc"] = 0
        raw = bytearray(msg.encode(vals, scaling=True, padding=False, strict=True))
        assert len(raw) == 8
        raw[7] = frame_crc(frame_id, raw)
        return bytes(raw)

    def motor(self, wheel: int, current: float, speed: float, voltage: float, counter: int) -> bytes:
        return self.encode(MOTOR_IDS[wheel], {
            "ArmatureCurrent": float(current), "WheelSpeed": float(speed),
            "ArmatureVoltage": float(voltage), "AliveCounter": counter})

    def status(self, sim_ms: int, running: int, realtime: int, overrun: int, stopping: int,
               rate_hz: int, counter: int) -> bytes:
        return self.encode(STATUS_ID, {
            "SimTime": int(sim_ms) % (1 << 32), "Running": running, "RealTime": realtime,
            "Overrun": overrun, "Stopping": stopping, "MotorRate": min(max(int(rate_hz), 0), 4095),
            "AliveCounter": counter})

    def pose(self, x: float, y: float, heading: float, counter: int) -> bytes:
        h = (heading + math.pi) % (2 * math.pi) - math.pi  # [-pi, pi)
        return self.encode(POSE_ID, {"PositionX": float(x), "PositionY": float(y),
                                     "Heading": float(h), "AliveCounter": counter})


def self_test(enc: Encoder) -> None:
    assert crc8_j1850(b"123456789") == 0x4B
    vectors = {"00000000": 0x59, "F20183": 0x37, "0FAA0055": 0x79, "00FF5511": 0xB8,
               "332255AABBCCDDEEFF": 0xCB, "926B55": 0x8C, "FFFFFFFF": 0x74}
    for hx, want in vectors.items():
        got = crc8_j1850(bytes.fromhex(hx))
        assert got == want, (hx, hex(got), hex(want))
    ex = [
        (enc.motor(1, 1.0, 10.0, 7.0, 5), "E803E803581B0538"),
        (enc.motor(4, -0.25, -3.5, -6.0, 15), "06FFA2FE90E80FF3"),
        (enc.status(1234, 1, 1, 0, 0, 100, 0), "D2040000430600FC"),
        (enc.pose(1.5, -2.25, 0.5, 0), "96001FFF881300EA"),
        (enc.encode(0x222, {"WindingTemperature": 45.3, "Spare": 0, "AliveCounter": 7}), "C50100000000076A"),
    ]
    for got, want in ex:
        assert got == bytes.fromhex(want), (got.hex(), want)
    # saturation rule
    sat = enc.motor(1, 100.0, -1e9, float("inf"), 0)
    assert sat[0:2] == (32767).to_bytes(2, "little", signed=True)
    assert sat[2:4] == (-32768).to_bytes(2, "little", signed=True)


# ----------------------------------------------------------------------------------------
# Model parameters
# ----------------------------------------------------------------------------------------

# Table I (paper): R 4 ohm, L 0.1 mH, Kt 0.35 N m/A, Ke 0.35 V s/rad, b 0.008, J 0.005, tau_L 0.05
R_NOM, L_NOM, KT_NOM, KE_NOM, B_VISC, J_WHEEL = 4.0, 0.1e-3, 0.35, 0.35, 0.008, 0.005
V_SUPPLY = 12.0          # the Lynxmotion 12 V motor
ALPHA_CU = 0.0039        # 1/K, copper
T_REF = 20.0             # degC at which R (Table I, spread) holds
T_AMB = 20.0

# body (my own choice, Lynxmotion A4WD1 class)
MASS = 3.0               # kg with battery and payload
R_WHEEL = 0.06           # m (4.75 in wheels)
TRACK = 0.24             # m, left-right wheel distance
WHEELBASE = 0.20         # m
IZ = MASS * (TRACK ** 2 + WHEELBASE ** 2) / 12.0 * 1.3
C_SLIP = 60.0            # N per (m/s) of longitudinal slip velocity, per wheel
CRR = 0.08               # rolling resistance on loose soil
MU_LAT = 0.3             # lateral skid friction (turning moment)
G = 9.81
EPS_V = 0.02             # m/s, smoothing of the rolling-resistance sign
EPS_WZ = 0.15            # rad/s, smoothing of the turning moment sign
SIDE = np.array([-1.0, 1.0, -1.0, 1.0])   # wheel 1 FL, 2 FR, 3 RL, 4 RR

# control
KP, KI = 1.5, 7.5        # V per rad/s, V per rad
H = 1e-3                 # inner step
DISC_TOL = 1e-3          # re-discretise when a parameter moved by this much (relative)

# noise (gaussian, before quantisation)
SIG_I, SIG_W, SIG_V = 0.005, 0.02, 0.005

EPOCH = 1.8e9


@dataclass(frozen=True)
class MotorSet:
    """One rover: its wheel motor (constants at the wheel, i.e. gearbox output), body, speed
    loop, sensor noise and winding thermal constants.  ``TABLE1`` holds the module constants
    above; the others are alternative rovers for ``--motor``."""

    name: str
    note: str
    # motor (at the wheel), nominal at T_REF
    R: float                 # ohm
    L: float                 # H
    Ke: float                # V s/rad
    Kt: float                # N m/A
    b: float                 # N m s/rad, viscous friction (gearbox) at the wheel
    J: float                 # kg m^2, wheel + reflected rotor inertia
    v_supply: float          # V
    rated_current: float     # A, continuous
    # body
    mass: float              # kg
    r_wheel: float           # m
    track: float             # m
    wheelbase: float         # m
    c_slip: float            # N per (m/s) of slip, per wheel
    crr: float
    mu_lat: float
    # speed loop and sensors
    kp: float                # V per rad/s
    ki: float                # V per rad
    sig_i: float             # A
    sig_w: float             # rad/s
    sig_v: float             # V
    # winding thermal (normal, hot): (K/W, J/K)
    thermal: tuple = (8.0, 40.0)
    thermal_hot: tuple = (21.0, 1.45)
    # for the motor file the monitor is given (protocols/motor.py)
    tolerance: float = 0.05
    ambient_min_c: float = -20.0
    ambient_max_c: float = 50.0
    max_winding_rise_k: float = 60.0
    load_torque: float = 0.05

    @property
    def iz(self) -> float:
        return self.mass * (self.track ** 2 + self.wheelbase ** 2) / 12.0 * 1.3

    def motor_toml(self) -> str:
        """The rover's nominal motor as a ``[motor]`` table (protocols/motor.py keys)."""
        keys = [
            ("resistance_ohm", self.R, "at reference_temperature_c"),
            ("inductance_h", self.L, ""),
            ("emf_constant_v_s_rad", self.Ke, "at the wheel"),
            ("torque_constant_nm_a", self.Kt, "at the wheel"),
            ("viscous_friction_nm_s_rad", self.b, ""),
            ("inertia_kg_m2", self.J, "wheel + reflected rotor"),
            ("load_torque_nm", self.load_torque, ""),
            ("rated_current_a", self.rated_current, ""),
            ("supply_voltage_v", self.v_supply, ""),
            ("tolerance_rel", self.tolerance, "spread of R, Ke, Kt on every run"),
            ("reference_temperature_c", T_REF, "the simulator's reference"),
            ("resistance_temp_coeff_per_k", ALPHA_CU, "copper"),
            ("ambient_min_c", self.ambient_min_c, ""),
            ("ambient_max_c", self.ambient_max_c, ""),
            ("max_winding_rise_k", self.max_winding_rise_k, ""),
        ]
        lines = [f"# {self.name}: {self.note}", "# written by tools/independent_sim.py", "[motor]"]
        for k, v, c in keys:
            lines.append(f"{k} = {float(v)!r}" + (f"    # {c}" if c else ""))
        return "\n".join(lines) + "\n"


TABLE1 = MotorSet(
    name="table1", note="paper Table I motor (12 V Lynxmotion-class gear motor), 3 kg rover",
    R=R_NOM, L=L_NOM, Ke=KE_NOM, Kt=KT_NOM, b=B_VISC, J=J_WHEEL, v_supply=V_SUPPLY,
    rated_current=1.6, mass=MASS, r_wheel=R_WHEEL, track=TRACK, wheelbase=WHEELBASE,
    c_slip=C_SLIP, crr=CRR, mu_lat=MU_LAT, kp=KP, ki=KI, sig_i=SIG_I, sig_w=SIG_W, sig_v=SIG_V,
    thermal=(8.0, 40.0), thermal_hot=(21.0, 1.45))

# Each set below is a drive sized for its motor; measured on this tool's own scenarios (cruise =
# 0.9 m/s straight, 5-11 s of healthy_50hz; peaks over healthy_spread_hot/_slopes_turns):
#   table1  cruise 0.44 A (28 % of rated), 7.0 V, 15 rad/s; peak 1.04 A, 10.3 V; hot +41 K
#   small   cruise 1.28 A (43 % of rated), 4.9 V, 30 rad/s; peak 2.9 A, 7.1 V; hot +40 K
#   large   cruise 1.17 A (23 % of rated), 13.4 V, 14 rad/s; peak 4.4 A, 17.6 V; hot +39 K
# Every value stays far inside the MotorTelemetry ranges (+-32.767 A at 1 mA, +-327.67 rad/s at
# 0.01 rad/s, +-32.767 V at 1 mV).  Speeds are at the wheel: a motor whose Ke/w were given at
# the motor shaft (the small one turns ~30x faster there, ~1,000 rad/s at cruise) could not be
# sent as WheelSpeed, nor could a 48 V drive or one drawing more than 32.8 A (a Model B short
# of the large motor beyond delta ~0.75-0.8, Kt down to 4-6 %, would need more on a climb).

# A small, fast can motor (about 28,000 rpm no-load) behind a ~30:1 gearbox: at the wheel
# Ke = Kt = 0.12 (100 rad/s no-load at 12 V), R 1 ohm (12 A stall), L 0.15 mH (L/R 0.15 ms),
# rated 3 A continuous.  6 kg rover on 6 cm wheels: gearbox friction dominates the load,
# ~2 A on a 15 % climb.  Reflected rotor inertia N^2 J_rotor ~ 1e-3 kg m^2.  A cheaper,
# noisier current sensor (10 mA) and a 50 mrad/s speed noise at twice the speed.
# PI gains chosen for about the same speed tracking (rms error ~1.5 % of cruise) as Table I's.
SMALL = MotorSet(
    name="small", note="small high-speed motor with ~30:1 gearbox, 12 V, 6 kg rover",
    R=1.0, L=0.15e-3, Ke=0.12, Kt=0.12, b=0.004, J=0.0012, v_supply=12.0, rated_current=3.0,
    mass=6.0, r_wheel=0.03, track=0.22, wheelbase=0.20, c_slip=120.0, crr=0.08, mu_lat=0.3,
    kp=0.5, ki=3.0, sig_i=0.01, sig_w=0.05, sig_v=0.01,
    thermal=(5.0, 60.0), thermal_hot=(9.5, 3.2), load_torque=0.02)

# A larger 24 V gear motor: at the wheel Ke = Kt = 0.9 (26.7 rad/s no-load), R 0.8 ohm (30 A
# stall), L 1 mH (L/R 1.25 ms, still handled exactly by the ZOH step), rated 5 A.  40 kg rover
# on 13 cm wheels: ~2.3 A and ~16 V on a 15 % climb; its skid-steer turning moment exceeds
# the rolling load, so the inner wheels brake (negative current) in turns.  A +-30 A Hall
# current sensor (20 mA noise).  Better cooled than the small motor.  Here R I is only ~8 %
# of Ke w at cruise (Table I: ~33 %): an efficient motor, whose Model A signature is small.
LARGE = MotorSet(
    name="large", note="larger 24 V gear motor, 40 kg rover",
    R=0.8, L=1.0e-3, Ke=0.9, Kt=0.9, b=0.04, J=0.04, v_supply=24.0, rated_current=5.0,
    mass=40.0, r_wheel=0.065, track=0.50, wheelbase=0.45, c_slip=800.0, crr=0.08, mu_lat=0.3,
    kp=2.0, ki=15.0, sig_i=0.02, sig_w=0.02, sig_v=0.01,
    thermal=(3.0, 150.0), thermal_hot=(9.0, 6.7), load_torque=0.5)

MOTOR_SETS = {m.name: m for m in (TABLE1, SMALL, LARGE)}


@dataclass
class Fault:
    wheel: int
    model: str               # "A" or "B"
    delta: float             # final / shorted value
    kind: str                # abrupt, poweron, growing, intermittent
    onset: float = 0.0       # s
    rate: float = 0.0        # growing: 1/s (fraction per second)
    contact: float = 0.0     # intermittent: seconds in contact
    period: float = 0.0      # intermittent: period

    def delta_at(self, t: float) -> float:
        if self.kind == "poweron":
            return self.delta
        if t < self.onset:
            return 0.0
        if self.kind == "abrupt":
            return self.delta
        if self.kind == "growing":
            return min(self.delta, self.rate * (t - self.onset))
        if self.kind == "intermittent":
            return self.delta if ((t - self.onset) % self.period) < self.contact else 0.0
        raise ValueError(self.kind)

    def delta_array(self, t: np.ndarray) -> np.ndarray:
        if self.kind == "poweron":
            return np.full_like(t, self.delta)
        on = t >= self.onset
        if self.kind == "abrupt":
            return np.where(on, self.delta, 0.0)
        if self.kind == "growing":
            return np.where(on, np.minimum(self.delta, self.rate * (t - self.onset)), 0.0)
        if self.kind == "intermittent":
            return np.where(on & (((t - self.onset) % self.period) < self.contact), self.delta, 0.0)
        raise ValueError(self.kind)

    def time_reaching(self, d: float) -> float:
        if self.kind == "growing":
            return self.onset + d / self.rate
        return 0.0 if self.kind == "poweron" else self.onset

    def truth(self) -> dict:
        d = {"wheel": self.wheel, "model": self.model, "delta": self.delta, "kind": self.kind}
        if self.kind != "poweron":
            d["onset_s"] = self.onset
        if self.kind == "growing":
            d["rate_per_s"] = self.rate
            d["ramp_end_s"] = self.onset + self.delta / self.rate
        if self.kind == "intermittent":
            d["contact_s"] = self.contact
            d["period_s"] = self.period
        return d


@dataclass
class Scenario:
    name: str
    duration: float
    seed: int
    profile: str = "mixed"
    rate_hz: int = 100
    spread: float = 0.05
    hot: bool = False
    faults: list = field(default_factory=list)
    note: str = ""


# ----------------------------------------------------------------------------------------
# Driving schedules
# ----------------------------------------------------------------------------------------

def _smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def build_profile(profile: str, duration: float, t: np.ndarray):
    """Return v_ref [m/s], wz_ref [rad/s], grade [rise/run] sampled at t."""
    # segments: (duration, v, wz, grade)
    start = [(0.3, 0.0, 0.0, 0.0)]  # motion starts at 0.3 s
    if profile == "cruise":
        cycle = [(12, 0.9, 0.0, 0.0), (5, 0.8, 0.3, 0.0), (10, 0.9, 0.0, 0.0), (5, 0.8, -0.3, 0.0)]
    elif profile == "mixed":
        cycle = [(10, 0.9, 0.0, 0.0), (4, 0.6, 0.8, 0.0), (8, 0.9, 0.0, 0.06), (6, 0.8, -0.4, 0.0),
                 (8, 1.0, 0.0, -0.05), (3, 0.1, -1.2, 0.0), (6, 0.7, 0.2, 0.03)]
    elif profile == "slopes_turns":
        cycle = [(8, 0.9, 0.0, 0.0), (8, 0.8, 0.0, 0.15), (5, 0.5, 1.0, 0.0), (3, 0.05, 1.5, 0.0),
                 (8, 1.1, 0.0, -0.12), (4, 0.6, -1.0, 0.05), (3, 0.0, 0.0, 0.0), (4, -0.4, 0.0, 0.0),
                 (3, 0.0, -1.5, 0.0), (6, 0.9, 0.3, -0.08)]
    elif profile == "stopgo":
        cycle = [(5, 0.8, 0.0, 0.0), (2.5, 0.0, 0.0, 0.0), (4, 0.5, 0.0, 0.0), (2, 0.0, 0.0, 0.0),
                 (6, 1.0, 0.2, 0.0), (3, 0.0, 0.0, 0.0)]
    elif profile == "hot":  # long climbs: heavy load to heat the windings
        cycle = [(10, 1.0, 0.0, 0.12), (5, 0.7, 0.9, 0.05), (10, 1.0, 0.0, 0.15), (4, 0.1, -1.3, 0.0),
                 (8, 1.0, 0.0, 0.10)]
    else:
        raise ValueError(profile)
    segs = list(start)
    total = 0.3
    while total < duration + 5:
        for s in cycle:
            segs.append(s)
            total += s[0]
    v = np.zeros_like(t)
    wz = np.zeros_like(t)
    gr = np.zeros_like(t)
    t0 = 0.0
    pv = pw = pg = 0.0
    A_MAX, AL_MAX = 0.8, 2.5
    for dur, sv, sw, sg in segs:
        tr = max(0.4, abs(sv - pv) / A_MAX * 1.5, abs(sw - pw) / AL_MAX * 1.5)
        trg = 3.0
        m = (t >= t0) & (t < t0 + dur) if dur > 0 else np.zeros_like(t, bool)
        tt = t[m] - t0
        if tr > dur:
            tr = dur
        a = _smoothstep(tt / tr)
        v[m] = pv + (sv - pv) * a
        wz[m] = pw + (sw - pw) * a
        gr[m] = pg + (sg - pg) * _smoothstep(tt / trg)
        # end values actually reached at the end of the segment
        pv, pw = sv, sw
        pg = pg + (sg - pg) * float(_smoothstep(np.array(dur / trg)))
        t0 += dur
    return v, wz, gr


# ----------------------------------------------------------------------------------------
# Simulation
# ----------------------------------------------------------------------------------------

def discretize(R, L, Ke, Kt, ms: MotorSet = TABLE1):
    n = 10
    A = np.zeros((n, n))
    B = np.zeros((n, n))
    r, hw = ms.r_wheel, ms.track / 2
    J_WHEEL, B_VISC, C_SLIP, MASS, IZ = ms.J, ms.b, ms.c_slip, ms.mass, ms.iz
    for k in range(4):
        A[k, k] = -R[k] / L[k]
        A[k, 4 + k] = -Ke[k] / L[k]
        B[k, k] = 1.0 / L[k]
        # wheel: J dw = Kt i - b w - r Cs (r w - v - s hw wz) + tau
        A[4 + k, k] = Kt[k] / J_WHEEL
        A[4 + k, 4 + k] = (-B_VISC - r * C_SLIP * r) / J_WHEEL
        A[4 + k, 8] = r * C_SLIP / J_WHEEL
        A[4 + k, 9] = r * C_SLIP * SIDE[k] * hw / J_WHEEL
        B[4 + k, 4 + k] = 1.0 / J_WHEEL
        # body
        A[8, 4 + k] += C_SLIP * r / MASS
        A[8, 8] += -C_SLIP / MASS
        A[8, 9] += -C_SLIP * SIDE[k] * hw / MASS
        A[9, 4 + k] += SIDE[k] * hw * C_SLIP * r / IZ
        A[9, 8] += -SIDE[k] * hw * C_SLIP / IZ
        A[9, 9] += -SIDE[k] * hw * C_SLIP * SIDE[k] * hw / IZ
    B[8, 8] = 1.0 / MASS
    B[9, 9] = 1.0 / IZ
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = A * H
    M[:n, n:] = B * H
    E = expm(M)
    return E[:n, :n].copy(), E[:n, n:].copy()


def simulate(sc: Scenario, ms: MotorSet = TABLE1) -> dict:
    rng = np.random.default_rng(sc.seed)
    R_WHEEL, TRACK, WHEELBASE, MASS = ms.r_wheel, ms.track, ms.wheelbase, ms.mass
    CRR, MU_LAT = ms.crr, ms.mu_lat
    R_NOM, KE_NOM, KT_NOM, L_NOM = ms.R, ms.Ke, ms.Kt, ms.L
    SIG_I, SIG_W, SIG_V = ms.sig_i, ms.sig_w, ms.sig_v
    KP, KI, V_SUPPLY = ms.kp, ms.ki, ms.v_supply
    N = int(round(sc.duration / H))
    t_end = np.arange(1, N + 1) * H          # time at the end of step n
    t_mid = (np.arange(N) + 0.5) * H
    v_ref, wz_ref, grade = build_profile(sc.profile, sc.duration, t_mid)
    hw = TRACK / 2
    w_ref = np.empty((N, 4))
    for k in range(4):
        w_ref[:, k] = (v_ref + SIDE[k] * hw * wz_ref) / R_WHEEL
    theta = np.arctan(grade)
    F_grade = -MASS * G * np.sin(theta)
    rr_torque = R_WHEEL * CRR * MASS * G * np.cos(theta) / 4.0
    M_turn = MU_LAT * MASS * G * np.cos(theta) * WHEELBASE / 2.0

    # per-motor spread (uniform +-spread, independently for R, Ke, Kt)
    sp = sc.spread
    R0 = R_NOM * (1 + rng.uniform(-sp, sp, 4))
    Ke0 = KE_NOM * (1 + rng.uniform(-sp, sp, 4))
    Kt0 = KT_NOM * (1 + rng.uniform(-sp, sp, 4))
    L0 = np.full(4, L_NOM)
    # thermal model C dT/dt = i^2 R - (T - Tamb)/Rth
    if sc.hot:
        R_TH, C_TH = ms.thermal_hot  # Table I 21, 1.45: poorly cooled: tau 30 s, ~+40 K at ~2 W
    else:
        R_TH, C_TH = ms.thermal      # Table I 8, 40: tau 320 s, a few K over a run
    T = np.full(4, T_AMB)

    # fault ratio of every wheel at every step (vectorised), Model B mask
    delta = np.zeros((N, 4))
    model_b = np.zeros(4, bool)
    for f in sc.faults:
        delta[:, f.wheel - 1] = f.delta_array(t_mid)
        model_b[f.wheel - 1] = f.model == "B"
    event = np.zeros(N, bool)
    event[1:] = np.any(np.abs(np.diff(delta, axis=0)) > 1e-3, axis=1)

    def params(d, Tw):
        s = 1 - d
        Rt = R0 * (1 + ALPHA_CU * (Tw - T_REF)) * s
        kf = np.where(model_b, s * s, 1.0)
        return Rt, L0 * s, Ke0 * kf, Kt0 * kf

    nw = rng.normal(0, SIG_W, (N + 1, 4))     # speed sensor noise (controller and telemetry)
    decim = int(round(1000 / sc.rate_hz))
    n_samp = N // decim
    ni = rng.normal(0, SIG_I, (n_samp, 4))
    nv = rng.normal(0, SIG_V, (n_samp, 4))

    cache = {}

    def disc(Pn, pv):
        key = tuple(np.round(np.log(pv) / DISC_TOL).astype(int))
        m = cache.get(key)
        if m is None:
            Ad, Bd = discretize(*Pn, ms=ms)
            m = np.hstack([Ad, Bd])
            cache[key] = m
        return m

    z = np.zeros(20)             # [state (10) | input (10)]
    I_int = np.zeros(4)
    P = params(delta[0], T)
    Pvec = np.concatenate(P)
    Mab = disc(P, Pvec)
    n_disc = 1
    R_now = P[0]
    samp_t = np.empty(n_samp)
    samp_i = np.empty((n_samp, 4))
    samp_w = np.empty((n_samp, 4))
    samp_v = np.empty((n_samp, 4))
    v_hist = np.empty(N)
    wz_hist = np.empty(N)
    Tmax = T.copy()
    kih = KI * H
    rr = -rr_torque              # negative: opposes motion
    cv = R_WHEEL / EPS_V
    th_k = 10 * H / C_TH
    si = 0
    tanh = np.tanh
    mtanh = math.tanh
    vmax, vmin = V_SUPPLY, -V_SUPPLY
    for n in range(N):
        ev = event[n]
        if n % 10 == 0 or ev:
            if n % 10 == 0:
                # thermal, 10 ms explicit step (tau >= 20 s), i^2 R with the present resistance
                i = z[0:4]
                T = T + th_k * (i * i * R_now - (T - T_AMB) / R_TH)
                np.maximum(Tmax, T, out=Tmax)
            Pn = params(delta[n], T)
            pv = np.concatenate(Pn)
            R_now = Pn[0]
            if ev or np.max(np.abs(pv / Pvec - 1)) > DISC_TOL:
                Mab = disc(Pn, pv)
                Pvec = pv
                n_disc += 1
        # PI speed loop on the measured speed, conditional-integration anti-windup
        e = w_ref[n] - (z[4:8] + nw[n])
        uu = KP * e + I_int
        if (uu > vmax).any() or (uu < vmin).any():
            V = np.minimum(np.maximum(uu, vmin), vmax)
            I_int = np.where((uu != V) & (e * uu > 0), I_int, I_int + kih * e)
        else:
            V = uu
            I_int = I_int + kih * e
        z[10:14] = V
        z[14:18] = rr[n] * tanh(z[4:8] * cv)
        z[18] = F_grade[n]
        z[19] = -M_turn[n] * mtanh(z[9] / EPS_WZ)
        z[0:10] = Mab @ z
        v_hist[n] = z[8]
        wz_hist[n] = z[9]
        if (n + 1) % decim == 0 and si < n_samp:
            samp_t[si] = t_end[n]
            samp_i[si] = z[0:4] + ni[si]
            samp_w[si] = z[4:8] + nw[n + 1]
            samp_v[si] = V + nv[si]
            si += 1
    # pose (post hoc)
    psi = np.cumsum(wz_hist) * H
    px = np.cumsum(v_hist * np.cos(psi)) * H
    py = np.cumsum(v_hist * np.sin(psi)) * H
    # first motion: any wheel faster than 0.5 rad/s (measured)
    moving = np.where(np.max(np.abs(samp_w), axis=1) > 0.5)[0]
    first_motion = round(float(samp_t[moving[0]]), 4) if len(moving) else None
    return {
        "samp_t": samp_t, "i": samp_i, "w": samp_w, "v": samp_v,
        "psi": psi, "px": px, "py": py, "decim": decim,
        "R0": R0, "Ke0": Ke0, "Kt0": Kt0, "Tmax": Tmax, "T_end": T, "n_disc": n_disc,
        "first_motion": first_motion, "v_ref": v_ref, "N": N,
        "i_rms": np.sqrt(np.mean(samp_i ** 2, axis=0)),
        "i_max": np.max(np.abs(samp_i), axis=0), "V_max": np.max(np.abs(samp_v), axis=0),
        "w_max": np.max(np.abs(samp_w), axis=0),
        # mean |current| while the rover moves (any wheel above 0.5 rad/s)
        "i_mean_moving": (np.mean(np.abs(samp_i[np.max(np.abs(samp_w), axis=1) > 0.5]), axis=0)
                          if len(moving) else np.zeros(4)),
    }


# ----------------------------------------------------------------------------------------
# Frames and log
# ----------------------------------------------------------------------------------------

def write_log(sc: Scenario, res: dict, path: Path, enc: Encoder, rng: np.random.Generator) -> int:
    import can

    msgs = []
    counters = {}

    def nxt(fid):
        c = counters.get(fid, 0)
        counters[fid] = (c + 1) % 16
        return c

    st = res["samp_t"]
    n_samp = len(st)
    # bus slot per frame ~0.13 ms (1 Mbit/s, 8-byte frame) plus jitter
    jit = np.clip(rng.normal(0, 60e-6, (n_samp, 4)), -200e-6, 200e-6)
    for s in range(n_samp):
        t = st[s]
        for k in range(4):
            data = enc.motor(k + 1, res["i"][s, k], res["w"][s, k], res["v"][s, k], nxt(MOTOR_IDS[k + 1]))
            ts = EPOCH + t + 0.0002 + 0.00013 * k + jit[s, k]
            msgs.append(can.Message(timestamp=ts, arbitration_id=MOTOR_IDS[k + 1], is_extended_id=False,
                                    dlc=8, data=data))
    # status and pose at 10 Hz, t = 0.1, 0.2, ...
    n_stat = int(math.floor(sc.duration * 10 + 1e-9))
    N = res["N"]
    for j in range(1, n_stat + 1):
        t = j * 0.1
        idx = min(int(round(t / H)) - 1, N - 1)
        stopping = 1 if j > n_stat - 2 else 0
        d1 = enc.status(int(round(t * 1000)), 1, 1, 0, stopping, sc.rate_hz, nxt(STATUS_ID))
        d2 = enc.pose(res["px"][idx], res["py"][idx], res["psi"][idx], nxt(POSE_ID))
        jj = float(np.clip(rng.normal(0, 60e-6), -200e-6, 200e-6))
        msgs.append(can.Message(timestamp=EPOCH + t + 0.0008 + jj, arbitration_id=STATUS_ID,
                                is_extended_id=False, dlc=8, data=d1))
        msgs.append(can.Message(timestamp=EPOCH + t + 0.00093 + jj, arbitration_id=POSE_ID,
                                is_extended_id=False, dlc=8, data=d2))
    msgs.sort(key=lambda m: m.timestamp)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.exists():
        path.unlink()
    with can.Logger(str(path)) as w:
        for m in msgs:
            w.on_message_received(m)
    return len(msgs)


# ----------------------------------------------------------------------------------------
# Scenarios
# ----------------------------------------------------------------------------------------

def scenarios() -> list[Scenario]:
    F = Fault
    S = Scenario
    return [
        S("healthy_spread_hot", 100, 101, profile="hot", hot=True, note="+-5 % spread, hot (~+40 K)"),
        S("healthy_stopgo", 80, 102, profile="stopgo"),
        S("healthy_50hz", 60, 103, profile="cruise", rate_hz=50),
        S("healthy_slopes_turns", 100, 104, profile="slopes_turns"),
        S("poweron_A30", 40, 201, faults=[F(2, "A", 0.30, "poweron")]),
        S("poweron_B30", 40, 202, faults=[F(3, "B", 0.30, "poweron")]),
        S("poweron_B15", 40, 203, faults=[F(4, "B", 0.15, "poweron")]),
        S("poweron_A20", 40, 204, faults=[F(1, "A", 0.20, "poweron")]),
        S("growing_A30_60s", 90, 301, faults=[F(3, "A", 0.30, "growing", onset=10, rate=0.30 / 60)]),
        S("growing_A20_100s", 120, 302, faults=[F(4, "A", 0.20, "growing", onset=8, rate=0.20 / 100)]),
        S("growing_B30_40s", 70, 303, faults=[F(1, "B", 0.30, "growing", onset=12, rate=0.30 / 40)]),
        S("growing_A30_20s", 60, 304, faults=[F(2, "A", 0.30, "growing", onset=15, rate=0.30 / 20)]),
        S("intermittent_A20", 60, 401, faults=[F(4, "A", 0.20, "intermittent", onset=15, contact=0.2, period=0.5)]),
        S("intermittent_B25", 60, 402, faults=[F(2, "B", 0.25, "intermittent", onset=20, contact=0.5, period=1.0)]),
        S("abrupt_A20", 60, 501, faults=[F(1, "A", 0.20, "abrupt", onset=25)]),
        S("abrupt_A10", 60, 502, faults=[F(3, "A", 0.10, "abrupt", onset=30)]),
        S("abrupt_B10", 60, 503, faults=[F(2, "B", 0.10, "abrupt", onset=20)]),
        S("abrupt_B5", 60, 504, faults=[F(4, "B", 0.05, "abrupt", onset=25)]),
        S("two_wheels_A20_B20", 80, 601, faults=[F(1, "A", 0.20, "abrupt", onset=20),
                                                  F(4, "B", 0.20, "abrupt", onset=45)]),
    ]


def generate(sc: Scenario, out: Path, ext: str, enc: Encoder, ms: MotorSet = TABLE1) -> dict:
    t0 = time.perf_counter()
    res = simulate(sc, ms)
    t1 = time.perf_counter()
    path = out / f"{sc.name}.{ext}"
    nfr = write_log(sc, res, path, enc, np.random.default_rng(sc.seed + 7919))
    t2 = time.perf_counter()
    # truth entry
    moving_at = {}
    for f in sc.faults:
        if f.kind != "poweron":
            idx = min(int(f.onset / H), len(res["v_ref"]) - 1)
            moving_at[str(f.wheel)] = float(res["v_ref"][idx])
    entry = {
        "name": sc.name, "file": str(path), "duration_s": sc.duration, "seed": sc.seed,
        "profile": sc.profile, "motor_rate_hz": sc.rate_hz, "spread": sc.spread, "hot": sc.hot,
        "faults": [f.truth() for f in sc.faults], "healthy": not sc.faults,
        "first_motion_s": res["first_motion"], "epoch": EPOCH,
        "time_base": "seconds since the first frame epoch (timestamp - epoch)",
        "motor_R_ohm_20C": [round(float(v), 4) for v in res["R0"]],
        "motor_Ke": [round(float(v), 4) for v in res["Ke0"]],
        "motor_Kt": [round(float(v), 4) for v in res["Kt0"]],
        "winding_rise_max_K": [round(float(v - T_AMB), 2) for v in res["Tmax"]],
        "current_rms_A": [round(float(v), 3) for v in res["i_rms"]],
        "current_max_A": [round(float(v), 3) for v in res["i_max"]],
        "voltage_max_V": [round(float(v), 3) for v in res["V_max"]],
        "v_ref_at_onset_m_s": moving_at,
        "frames": nfr, "discretisations": res["n_disc"],
        "sim_s": round(t1 - t0, 2), "write_s": round(t2 - t1, 2), "note": sc.note,
    }
    if ms is not TABLE1:  # (the Table I manifest stays as it was)
        entry["motor_set"] = ms.name
        entry["current_mean_A"] = [round(float(v), 3) for v in res["i_mean_moving"]]
        entry["speed_max_rad_s"] = [round(float(v), 2) for v in res["w_max"]]
    return entry


# ----------------------------------------------------------------------------------------
# Check: replay through the ground station and score
# ----------------------------------------------------------------------------------------

TIME_KEYS = ("t_s", "time_s", "t", "time", "sim_time_s", "timestamp")
DELTA_KEYS = ("ratio", "delta", "severity", "fault_ratio", "ratio_estimate", "delta_estimate")


def _get(rec, keys):
    for k in keys:
        if k in rec and rec[k] is not None:
            return rec[k], k
    return None, None


def run_replay(path: Path, motor_file: Path | None = None) -> dict:
    alerts = Path(str(path) + ".alerts.jsonl")
    if alerts.exists():
        alerts.unlink()
    cmd = [sys.executable, "-m", "rover_hil", "replay", str(path), "--alerts", str(alerts), "--no-progress"]
    if motor_file is not None:
        cmd += ["--motor", str(motor_file)]
    t0 = time.perf_counter()
    p = subprocess.run(cmd, cwd=str(REPO), capture_output=True, text=True)
    wall = time.perf_counter() - t0
    err_lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    recs = []
    if alerts.exists():
        for ln in alerts.read_text().splitlines():
            ln = ln.strip()
            if ln:
                try:
                    recs.append(json.loads(ln))
                except json.JSONDecodeError:
                    recs.append({"_unparsed": ln})
    return {"rc": p.returncode, "last_stderr": err_lines[-1] if err_lines else "", "wall_s": wall,
            "alerts": recs, "stderr": p.stderr, "stdout": p.stdout, "alerts_file": str(alerts)}


def _rel_time(rec) -> float | None:
    v, _ = _get(rec, TIME_KEYS)
    if v is None:
        return None
    try:
        v = float(v)
    except (TypeError, ValueError):
        return None
    if v > 1e8:
        v -= EPOCH
    return v


def _delta(rec):
    v, _ = _get(rec, DELTA_KEYS)
    try:
        v = float(v)
    except (TypeError, ValueError):
        return None
    if v > 1.0:  # percent
        v /= 100.0
    return v


def _model(rec):
    m = rec.get("model")
    if m is None:
        return None
    m = str(m).upper()
    for c in ("A", "B"):
        if m == c or m.endswith("_" + c) or m.endswith(" " + c) or m == "MODEL" + c:
            return c
    return m


def _pattern(rec):
    for k in ("pattern", "temporal", "behaviour", "behavior", "shape", "kind_detail", "onset_kind"):
        if k in rec and rec[k] is not None:
            return str(rec[k])
    d = rec.get("detail")
    if isinstance(d, dict):
        for k in ("pattern", "temporal"):
            if k in d:
                return str(d[k])
    return None


def _fault_delta_at(f: dict, t: float) -> float:
    kind = f["kind"]
    if kind == "poweron":
        return f["delta"]
    if t < f["onset_s"]:
        return 0.0
    if kind == "abrupt":
        return f["delta"]
    if kind == "growing":
        return min(f["delta"], f["rate_per_s"] * (t - f["onset_s"]))
    return f["delta"] if ((t - f["onset_s"]) % f["period_s"]) < f["contact_s"] else 0.0


def score(entry: dict, rr: dict) -> dict:
    shorts = [a for a in rr["alerts"] if a.get("kind") == "short_circuit"]
    truth = entry["faults"]
    fm = entry["first_motion_s"] or 0.0
    twheels = {f["wheel"] for f in truth}
    false_sus = sum(1 for a in shorts if a.get("wheel") not in twheels)
    false_conf = sum(1 for a in shorts if a.get("wheel") not in twheels and a.get("state") == "confirmed")
    other_kinds = sorted({str(a.get("kind")) for a in rr["alerts"] if a.get("kind") != "short_circuit"})
    # These logs are genuine and complete: any telemetry_* alert on them is false.
    integ = {}
    for a in rr["alerts"]:
        k = str(a.get("kind"))
        if k.startswith("telemetry_"):
            n, nc, wh = integ.get(k, (0, 0, set()))
            integ[k] = (n + (a.get("state") == "suspected"), nc + (a.get("state") == "confirmed"),
                        wh | {a.get("wheel")})
    integ_note = ("false integrity alerts: " + ", ".join(
        f"{k} {n} raised/{nc} confirmed on wheels {sorted(w for w in wh if w is not None)}"
        for k, (n, nc, wh) in sorted(integ.items()))) if integ else ""
    rows = []
    if not truth:
        ok = len(shorts) == 0 and rr["rc"] == 0 and not integ
        why = ([f"{len(shorts)} short alerts"] if shorts
               else ([] if rr["rc"] == 0 else [f"rc={rr['rc']}"]))
        if integ_note:
            why.append(integ_note)
        rows.append({"truth": "healthy", "first": "-", "last": "-", "pattern": "-",
                     "false": f"{len(shorts)} alerts" if shorts else "0",
                     "verdict": "PASS" if ok else "FAIL",
                     "why": "; ".join(why)})
        return {"rows": rows, "other_kinds": other_kinds}
    for f in truth:
        w = f["wheel"]
        mine = [a for a in shorts if a.get("wheel") == w]
        conf = [a for a in mine if a.get("state") == "confirmed"]
        upd = [a for a in mine if a.get("state") in ("confirmed", "updated")]
        first = conf[0] if conf else None
        last = upd[-1] if upd else None
        ft = _rel_time(first) if first else None
        fmod = _model(first) if first else None
        fd = _delta(first) if first else None
        lmod = _model(last) if last else None
        ld = _delta(last) if last else None
        pats = []
        for p_ in (_pattern(a) for a in mine):
            if p_ and (not pats or pats[-1] != p_):
                pats.append(p_)
        pat = ">".join(pats) if pats else "-"
        kind = f["kind"]
        why = []
        verdict = "PASS"
        tag = f"w{w} {f['model']} {f['delta']*100:.0f}% {kind}"
        if kind == "growing":
            tag += f" {f['rate_per_s']*100:.2f}%/s@{f['onset_s']:.0f}s"
        elif kind in ("abrupt", "intermittent"):
            tag += f"@{f['onset_s']:.0f}s"
        if kind == "intermittent":
            tag += f" {f['contact_s']}/{f['period_s']}s"
        odd = []
        if first is None:
            why.append("never confirmed")
        elif fmod != f["model"]:
            if kind == "growing":
                odd.append(f"first confirmed as model {fmod}")
            else:
                why.append(f"model {fmod}")
        # odd transitions: a model or delta far off the truth, 'intermittent' on a steady
        # fault, a clear while the short is still there
        for a_ in mine:
            ta = _rel_time(a_)
            dtrue = None if ta is None else _fault_delta_at(f, ta)
            st = a_.get("state")
            if st in ("confirmed", "updated"):
                m_, d_ = _model(a_), _delta(a_)
                if m_ is not None and m_ != f["model"]:
                    odd.append(f"{st} {m_} {d_ if d_ is None else round(d_, 3)} at {ta:.1f}s")
                elif d_ is not None and dtrue is not None and kind != "intermittent" and abs(d_ - dtrue) > 0.08:
                    odd.append(f"{st} delta {d_:.3f} at {ta:.1f}s (true {dtrue:.3f})")
                if kind != "intermittent" and "intermittent" in str(_pattern(a_)).lower():
                    odd.append(f"pattern intermittent at {ta:.1f}s")
            if st == "cleared" and dtrue is not None and (dtrue > 0 or kind == "intermittent"):
                odd.append(f"cleared at {ta:.1f}s (true delta {dtrue:.3f})")
        if kind == "abrupt" and f["delta"] >= 0.10:
            if first is not None:
                if fd is None or abs(fd - f["delta"]) > 0.05:
                    why.append(f"delta {fd}")
                if ft is None or ft - f["onset_s"] > 1.0 or ft < f["onset_s"] - 0.05:
                    why.append(f"latency {None if ft is None else round(ft - f['onset_s'], 2)} s")
        elif kind == "abrupt":  # B 5 %: right model only
            if first is not None and fmod == f["model"]:
                why = [x for x in why if not x.startswith("delta")]
        elif kind == "poweron":
            if first is not None:
                if fd is None or abs(fd - f["delta"]) > 0.05:
                    why.append(f"delta {fd}")
                if ft is None or ft - fm > 5.0:
                    why.append(f"latency {None if ft is None else round(ft - fm, 2)} s after motion")
        elif kind == "growing":
            thr = 0.10 if f["model"] == "A" else 0.05
            t_thr = f["onset_s"] + thr / f["rate_per_s"]
            if first is not None and (ft is None or ft > t_thr):
                why.append(f"late: {ft:.2f}s > {t_thr:.2f}s (delta {thr:.2f}); true delta then "
                           f"{_fault_delta_at(f, ft):.3f}")
            if first is not None and ft is not None and ft < f["onset_s"]:
                why.append("before onset")
            if ld is None or abs(ld - f["delta"]) > 0.05:
                why.append(f"last delta {ld if ld is None else round(ld, 3)}")
            if lmod is not None and lmod != f["model"]:
                why.append(f"last model {lmod}")
            if mine and mine[-1].get("state") == "cleared":
                why.append("ends cleared")
        elif kind == "intermittent":
            if "intermittent" not in str(pat).lower():
                why.append(f"pattern {pat}")
            if ld is None or abs(ld - f["delta"]) > 0.05:
                why.append(f"delta {ld if ld is None else round(ld, 3)}")
        if false_conf:
            why.append(f"{false_conf} false confirmed")
        if why:
            verdict = "FAIL"
        if odd:
            why.append("odd: " + ", ".join(odd[:4]) + (f" (+{len(odd) - 4})" if len(odd) > 4 else ""))
        if kind == "poweron" and f["model"] == "A" and f["delta"] <= 0.20 and verdict == "FAIL":
            verdict = "UNDECIDABLE?"
            why.append("A-poweron, may be undecidable")
        rows.append({
            "truth": tag,
            "first": "-" if first is None else f"{ft:.2f}s w{first.get('wheel')} {fmod} {fd if fd is None else round(fd, 3)}",
            "last": "-" if last is None else f"{lmod} {ld if ld is None else round(ld, 3)}",
            "pattern": pat,
            "false": f"{false_sus}/{false_conf}",
            "verdict": verdict, "why": "; ".join(why),
        })
    if integ_note:  # noted on the scenario's first row; the short's verdict stands on its own
        rows[0]["why"] = "; ".join(x for x in (rows[0]["why"], integ_note) if x)
    return {"rows": rows, "other_kinds": other_kinds}


def print_table(results: list[dict], file=None) -> None:
    hdr = ["scenario", "truth", "first confirmed (t, wheel, model, delta)", "last update", "pattern",
           "false sus/conf", "rc", "wall s", "verdict", "notes"]
    lines = []
    for r in results:
        for j, row in enumerate(r["score"]["rows"]):
            lines.append([r["name"] if j == 0 else "", row["truth"], row["first"], row["last"], row["pattern"],
                          row["false"], str(r["rc"]) if j == 0 else "", f"{r['wall_s']:.1f}" if j == 0 else "",
                          row["verdict"], row["why"]])
    widths = [max(len(hdr[c]), *(len(l[c]) for l in lines)) for c in range(len(hdr))]
    fmt = " | ".join("{:<%d}" % w for w in widths)
    print(fmt.format(*hdr), file=file)
    print("-+-".join("-" * w for w in widths), file=file)
    for l in lines:
        print(fmt.format(*l), file=file)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="indep_out", help="output directory")
    ap.add_argument("--format", default="blf", help="log extension: blf (default), log, asc, ...")
    ap.add_argument("--only", default="", help="comma-separated scenario names")
    ap.add_argument("--check", action="store_true", help="replay each file through rover_hil and score")
    ap.add_argument("--no-generate", action="store_true", help="with --check: reuse existing files")
    ap.add_argument("--list", action="store_true")
    ap.add_argument("--motor", default="table1", choices=sorted(MOTOR_SETS),
                    help="built-in rover/motor set (default table1, the paper's motor); with "
                         "--check any other is passed to the replay as DIR/motor_NAME.toml")
    ap.add_argument("--motor-file-always", action="store_true",
                    help="with --check: pass the motor file to the replay for table1 too")
    a = ap.parse_args(argv)
    ms = MOTOR_SETS[a.motor]
    scs = scenarios()
    if a.list:
        for s in scs:
            print(s.name, [f.truth() for f in s.faults])
        return 0
    if a.only:
        want = set(a.only.split(","))
        scs = [s for s in scs if s.name in want]
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    enc = Encoder()
    self_test(enc)
    man_path = out / "manifest.json"
    manifest = []
    if a.no_generate and man_path.exists():
        old = {e["name"]: e for e in json.loads(man_path.read_text())["scenarios"]}
        manifest = [old[s.name] for s in scs if s.name in old]
        made = {e.get("motor_set", "table1") for e in manifest}
        if made - {ms.name}:
            print(f"{man_path} holds logs of motor set(s) {sorted(made)}, not {ms.name}",
                  file=sys.stderr)
            return 2
    else:
        tg = time.perf_counter()
        for sc in scs:
            e = generate(sc, out, a.format, enc, ms)
            manifest.append(e)
            print(f"wrote {e['file']}: {e['frames']} frames, sim {e['sim_s']} s, write {e['write_s']} s, "
                  f"first motion {e['first_motion_s']:.3f} s, dT max {max(e['winding_rise_max_K']):.1f} K, "
                  f"I max {max(e['current_max_A']):.2f} A, V max {max(e['voltage_max_V']):.2f} V"
                  + (f", I mean moving {max(e['current_mean_A']):.2f} A, w max "
                     f"{max(e['speed_max_rad_s']):.1f} rad/s" if ms is not TABLE1 else ""),
                  flush=True)
        head = {"generator": "tools/independent_sim.py", "epoch": EPOCH}
        if ms is not TABLE1:
            head["motor_set"] = {k: v for k, v in ms.__dict__.items()}
        man_path.write_text(json.dumps({**head, "scenarios": manifest}, indent=1))
        print(f"generation {time.perf_counter() - tg:.1f} s; manifest {man_path}")
    if not a.check:
        return 0
    motor_file = None
    if ms is not TABLE1 or a.motor_file_always:
        motor_file = out / f"motor_{ms.name}.toml"
        motor_file.write_text(ms.motor_toml())
        print(f"motor file {motor_file} passed to the replay (--motor)")
    results = []
    shown = False
    for e in manifest:
        rr = run_replay(Path(e["file"]), motor_file)
        if not shown and rr["alerts"]:
            print("example alert record:", json.dumps(rr["alerts"][0]))
            shown = True
        sc = score(e, rr)
        results.append({"name": e["name"], "rc": rr["rc"], "wall_s": rr["wall_s"], "score": sc,
                        "last_stderr": rr["last_stderr"], "n_alerts": len(rr["alerts"]),
                        "kinds": sc["other_kinds"]})
        print(f"  replayed {e['name']}: rc {rr['rc']}, {rr['wall_s']:.1f} s, {len(rr['alerts'])} alerts, "
              f"other kinds {sc['other_kinds']}, last stderr: {rr['last_stderr'][:160]!r}", flush=True)
    print()
    print_table(results)
    n_pass = sum(1 for r in results for row in r["score"]["rows"] if row["verdict"] == "PASS")
    n_all = sum(len(r["score"]["rows"]) for r in results)
    print(f"\n{n_pass}/{n_all} PASS")
    with open(out / "check_table.txt", "w") as fh:
        print_table(results, file=fh)
        print(f"\n{n_pass}/{n_all} PASS", file=fh)
    (out / "check_results.json").write_text(json.dumps(results, indent=1, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
