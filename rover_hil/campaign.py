"""The evaluation campaign's runs: what each one drives through, drawn from one seed.

A run is a :class:`RunSpec` (frozen data): mission, terrain and weather
(:class:`~emulator.rover.Environment`), the motors' manufacturing spread, sensor noise, the
telemetry rate, link nuisances (:class:`~rover_hil.wire.LinkNuisance`), when the monitor starts
listening, the injected shorts (or none) and the duration. :func:`campaign_specs` draws every
run of a campaign from one integer seed; each run owns a ``numpy.random.SeedSequence`` keyed by
what it is (family, model, ratio or rate, variant, repetition, or nuisance profile and
repetition), so a run's result does not depend on how many runs there are, on the worker count,
on the executor or on the order in which chunks finish.

Families (:class:`~rover_hil.results.Family`; scored by :mod:`rover_hil.scoring`):

* **abrupt / ramped**: Models A and B at eight deltas, onset 8-15 s, random wheel;
* **power-on**: A and B at 10, 20, 30 % present from t = 0;
* **growing**: A and B growing at 0.05-2 %/s from 0 up to 30 %;
* **intermittent**: A and B at 20 and 30 %, contact 0.2-1 s every 0.5-2 s;
* **two faults**: two wheels with their own model and delta, together or 2-6 s apart;
* **late start**: a 20 % short already present when the monitor starts, mid-drive;
* **healthy** profiles: terrain, turns, thermal, noise, link, mixed (as before), plus motor
  tolerance (+-5 % R, Ke, Kt per motor), strong heating (+40 K), stop-and-go, 50 Hz
  telemetry, and staggered monitor starts (random, mid-turn, at standstill).

Running the specs is :mod:`rover_hil.runner`'s job.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from enum import Enum

import numpy as np

from emulator.faults import FaultModel, Schedule, ShortCircuitFault
from emulator.mission import Mission, builtin_mission
from emulator.rover import ConstantGrade, Environment, GradeBand, GradeField, LoadDisturbance
from emulator.sensors import SensorNoise
from emulator.sim import MotorSpread
from protocols.motor import TABLE_I
from rover_hil.results import (
    Family,
    FaultTruth,
    MonitorStart,
    RunConditions,
    RunKind,
    Silence,
)
from rover_hil.wire import LinkNuisance, quantise, quantise_telemetry  # noqa: F401 (re-export)

#: Physics step (s) and the default telemetry period per wheel (every 10th step: 100 Hz).
DT_S = 1e-3
TELEMETRY_PERIOD_S = 0.01
#: The fault ratios of the abrupt / ramped cells (shorted fraction delta).
RATIOS = (0.02, 0.05, 0.10, 0.20, 0.30, 0.50, 0.70, 0.90)
#: Healthy-driving nuisance profiles. The first six are the original campaign's.
PROFILES = ("terrain", "turns", "thermal", "noise", "link", "mixed",
            "tolerance", "heating", "stop_and_go", "rate_50hz", "late_start")
#: Torque of the "+-26 % load" steps: 26 % of the paper's 0.05 N m nominal load.
LOAD_STEP_NM = 0.013
#: Growing shorts must be confirmed by the time delta reaches this (Model A / Model B).
GROWING_CONFIRM_BY = {"A": 0.10, "B": 0.05}
#: Power-on and late-start shorts must be confirmed this long after the first motion (s).
EARLY_CONFIRM_S = 5.0


class FaultShape(Enum):
    """How an abrupt-family short appears: at once, or growing linearly over ``ramp_s``."""

    ABRUPT = "abrupt"
    RAMPED = "ramped"


@dataclass(frozen=True)
class RunSpec:
    """One run of the campaign. ``seed_key`` identifies its random streams (module doc)."""

    kind: RunKind
    family: Family
    cell: str
    profile: str
    seed_entropy: int
    seed_key: tuple[int, ...]
    mission: Mission
    environment: Environment
    noise: SensorNoise
    noise_scale: float
    link: LinkNuisance
    duration_s: float
    faults: tuple[ShortCircuitFault, ...] = ()
    spread: MotorSpread = MotorSpread()
    telemetry_period_s: float = TELEMETRY_PERIOD_S
    start: MonitorStart = MonitorStart.AT_ZERO
    start_window_s: tuple[float, float] = (0.0, 0.0)
    #: GROWING only: how fast delta grows (per second).
    growing_rate_per_s: float = 0.0

    @property
    def run_id(self) -> str:
        return f"{self.family.value}-" + "-".join(str(k) for k in self.seed_key[1:])

    @property
    def record_every(self) -> int:
        return int(round(self.telemetry_period_s / DT_S))

    def generators(self) -> tuple[np.random.Generator, np.random.Generator,
                                  np.random.Generator, np.random.Generator]:
        """The run's (simulation, sensor noise, link, monitor start) generators."""
        ss = np.random.SeedSequence(self.seed_entropy, spawn_key=self.seed_key)
        _, sim, noise, link, start = ss.spawn(5)
        return (np.random.default_rng(sim), np.random.default_rng(noise),
                np.random.default_rng(link), np.random.default_rng(start))

    def truths(self, first_motion_s: float, monitor_start_s: float) -> tuple[FaultTruth, ...]:
        """The injected shorts as the scorer sees them, once the run's first motion and the
        monitor's start are known."""
        out = []
        for f in self.faults:
            s = f.schedule
            ref = max(s.onset_s, monitor_start_s)
            deadline: float | None = None
            checkpoints: tuple[float, ...] = ()
            if self.family in (Family.POWER_ON, Family.LATE_START):
                ref = max(ref, first_motion_s)
                deadline = ref + EARLY_CONFIRM_S
            elif self.family is Family.GROWING and self.growing_rate_per_s > 0:
                by = GROWING_CONFIRM_BY[f.model.value]
                deadline = s.onset_s + by / self.growing_rate_per_s
                marks = np.arange(by, f.ratio + 1e-9, 0.05)
                checkpoints = tuple(round(s.onset_s + float(d) / self.growing_rate_per_s, 4)
                                    for d in marks)
            out.append(FaultTruth(f.wheel, f.model.value, f.ratio, s.onset_s, s.ramp_s,
                                  self.duration_s, s.period_s, s.duty, ref, deadline,
                                  checkpoints))
        return tuple(out)

    def conditions(self, first_motion_s: float = 0.0,
                   monitor_start_s: float = 0.0) -> RunConditions:
        """The run's conditions as a typed, JSON-ready value."""
        env = self.environment
        grade = None
        if isinstance(env.grade, GradeBand):
            grade = (env.grade.x_start_m, env.grade.x_end_m, env.grade.dz_dx)
        link = self.link
        return RunConditions(
            id=self.run_id, kind=self.kind, family=self.family, cell=self.cell,
            profile=self.profile, mission=self.mission.name,
            cruise_speed_m_s=self.mission.cruise_speed_m_s, dwell_s=self.mission.dwell_s,
            ambient_c=env.ambient_c, roughness_nm=env.roughness_nm, grade=grade,
            loads=len(env.loads), noise_scale=self.noise_scale,
            telemetry_period_s=self.telemetry_period_s, drop_fraction=link.drop_fraction,
            duplicate_fraction=link.duplicate_fraction, jitter_s=link.jitter_s,
            late_fraction=link.late_fraction, stale_fraction=link.stale_fraction,
            silences=link.silences, spread_resistance=self.spread.resistance,
            spread_emf=self.spread.emf, spread_torque=self.spread.torque, start=self.start,
            duration_s=self.duration_s, faults=self.truths(first_motion_s, monitor_start_s))


@dataclass(frozen=True)
class CampaignConfig:
    """Size and shape of a campaign. :meth:`full` and :meth:`quick` are the CLI's two modes."""

    seed: int = 0
    models: tuple[str, ...] = ("A", "B")
    ratios: tuple[float, ...] = RATIOS
    shapes: tuple[FaultShape, ...] = (FaultShape.ABRUPT, FaultShape.RAMPED)
    runs_per_cell: int = 10
    #: Cells that get ``target_runs`` runs instead (the targets are checked on them).
    target_cells: tuple[tuple[str, float, FaultShape], ...] = (
        ("A", 0.10, FaultShape.ABRUPT), ("A", 0.05, FaultShape.ABRUPT))
    target_runs: int = 100
    onset_range_s: tuple[float, float] = (8.0, 15.0)
    post_onset_s: float = 5.0
    ramp_s: float = 2.0
    # -- power-on shorts
    power_on_ratios: tuple[float, ...] = (0.10, 0.20, 0.30)
    power_on_runs: int = 10
    power_on_duration_s: float = 8.0
    # -- growing shorts (rates in delta per second: 0.0005 = 0.05 %/s)
    growing_rates_per_s: tuple[float, ...] = (0.0005, 0.001, 0.005, 0.01, 0.02)
    growing_final: float = 0.30
    growing_runs: int = 2
    growing_onset_range_s: tuple[float, float] = (5.0, 10.0)
    # -- intermittent shorts
    intermittent_ratios: tuple[float, ...] = (0.20, 0.30)
    intermittent_runs: int = 10
    intermittent_post_onset_s: float = 10.0
    # -- two faulted wheels: "together" and "staggered"
    two_fault_modes: tuple[str, ...] = ("together", "staggered")
    two_fault_runs: int = 10
    # -- a short present when the monitor starts
    late_start_ratio: float = 0.20
    late_start_runs: int = 10
    #: The monitor starts this long after the short's onset (drawn in the range, s).
    late_start_delay_s: tuple[float, float] = (3.0, 20.0)
    #: ... and is scored for this long after the latest possible start (s).
    late_start_post_s: float = 8.0
    # -- healthy driving
    profiles: tuple[str, ...] = PROFILES
    healthy_runs_per_profile: int = 32
    healthy_duration_s: float = 200.0
    #: Runs of the tolerance, stop-and-go and 50 Hz profiles.
    extra_profile_runs: int = 16
    #: Strong heating runs: fewer and longer (the winding needs minutes to heat 40 K).
    heating_runs: int = 6
    heating_duration_s: float = 240.0
    #: Staggered monitor starts (healthy), each drawn at random, mid-turn or at standstill.
    staggered_starts: int = 20
    staggered_duration_s: float = 120.0
    fault_chunk: int = 32
    healthy_chunk: int = 32

    @classmethod
    def full(cls, seed: int = 0) -> CampaignConfig:
        return cls(seed=seed)

    @classmethod
    def quick(cls, seed: int = 0) -> CampaignConfig:
        """A few runs of every family (CI): 1-2 per cell, healthy runs of 20 s."""
        return cls(seed=seed, ratios=(0.05, 0.10, 0.30), runs_per_cell=1, target_runs=2,
                   power_on_ratios=(0.20,), power_on_runs=1, growing_rates_per_s=(0.02,),
                   growing_runs=1, intermittent_ratios=(0.30,), intermittent_runs=1,
                   intermittent_post_onset_s=6.0, two_fault_runs=1, late_start_runs=1,
                   healthy_runs_per_profile=1, healthy_duration_s=20.0, extra_profile_runs=1,
                   heating_runs=1,
                   heating_duration_s=20.0, staggered_starts=2, staggered_duration_s=30.0)

    def runs_for(self, model: str, ratio: float, shape: FaultShape) -> int:
        for m, r, s in self.target_cells:
            if m == model and math.isclose(r, ratio) and s is shape:
                return max(self.target_runs, self.runs_per_cell)
        return self.runs_per_cell

    def healthy_runs(self, profile: str) -> int:
        if profile == "heating":
            return self.heating_runs
        if profile == "late_start":
            return self.staggered_starts
        if profile in ("tolerance", "stop_and_go", "rate_50hz"):
            return self.extra_profile_runs
        return self.healthy_runs_per_profile

    def healthy_duration(self, profile: str) -> float:
        if profile == "heating":
            return self.heating_duration_s
        if profile == "late_start":
            return self.staggered_duration_s
        return self.healthy_duration_s

    @property
    def healthy_hours(self) -> float:
        return sum(self.healthy_runs(p) * self.healthy_duration(p) for p in self.profiles) / 3600


# ------------------------------------------------------------------------------ missions

def _repeat(name: str, start: tuple[float, float], lap: Sequence[tuple[float, float]],
            distance_m: float, speed_m_s: float) -> Mission:
    """A mission driving ``lap`` (which ends at ``start``) as often as ``distance_m`` needs."""
    points = [start, *lap]
    lap_m = sum(math.dist(points[k - 1], points[k]) for k in range(1, len(points)))
    laps = max(1, math.ceil(distance_m / lap_m) + 1)
    return Mission(name=name, start_x_m=start[0], start_y_m=start[1], start_heading_rad=0.0,
                   waypoints=tuple(lap) * laps, acceptance_radius_m=0.3,
                   cruise_speed_m_s=speed_m_s)


def _shuttle(points: Sequence[tuple[float, float]],
             start: tuple[float, float]) -> list[tuple[float, float]]:
    """Out along ``points`` and back to ``start``."""
    back = list(reversed(points[:-1])) + [start]
    return list(points) + back


MISSION_NAMES = ("straight", "square", "zigzag", "patrol")


def campaign_mission(name: str, duration_s: float, speed_m_s: float) -> Mission:
    """A bundled mission's shape, repeated long enough for ``duration_s`` at ``speed_m_s``.

    ``straight`` and ``zigzag`` drive the bundled ``paper_straight`` / ``zigzag`` out and back
    (a U-turn at each end); ``square`` and ``patrol`` (the octagon) lap.
    """
    distance = 1.3 * duration_s * speed_m_s + 5.0
    if name == "straight":
        m = builtin_mission("paper_straight")
        lap = _shuttle(list(m.waypoints), (m.start_x_m, m.start_y_m))
    elif name == "zigzag":
        m = builtin_mission("zigzag")
        lap = _shuttle(list(m.waypoints), (m.start_x_m, m.start_y_m))
    elif name == "square":
        m = builtin_mission("square")
        lap = list(m.waypoints)
    elif name == "patrol":
        m = builtin_mission("patrol")
        lap = list(m.waypoints[:8])
    else:
        raise ValueError(f"unknown campaign mission {name!r}")
    return _repeat(name, (m.start_x_m, m.start_y_m), lap, distance, speed_m_s)


def _x_range(mission: Mission) -> tuple[float, float]:
    xs = [mission.start_x_m, *(p[0] for p in mission.waypoints)]
    return min(xs), max(xs)


# ----------------------------------------------------------------------- drawing the runs

def _grade_band(rng: np.random.Generator, mission: Mission, lo: float, hi: float) -> GradeBand:
    x0, x1 = _x_range(mission)
    width = float(rng.uniform(1.5, 4.0))
    start = float(rng.uniform(x0 - 0.5, max(x0, x1 - width)))
    slope = float(rng.choice([-1.0, 1.0]) * rng.uniform(lo, hi))
    return GradeBand(start, start + width, slope)


_WHEEL_SETS: tuple[tuple[int, ...], ...] = ((1, 2, 3, 4), (1, 3), (2, 4), (1,), (2,), (3,), (4,))


def _load_events(rng: np.random.Generator, duration_s: float, every_s: float,
                 torque_range_nm: tuple[float, float], resistive: bool, signed: bool,
                 hold_range_s: tuple[float, float]) -> list[LoadDisturbance]:
    """Load steps at roughly ``every_s`` intervals, each on one wheel, one side or all four."""
    out: list[LoadDisturbance] = []
    t = float(rng.uniform(3.0, 3.0 + every_s))
    while t < duration_s - 1.0:
        hold = float(rng.uniform(*hold_range_s))
        torque = float(rng.uniform(*torque_range_nm))
        if signed and rng.random() < 0.5:
            torque = -torque
        wheels = _WHEEL_SETS[int(rng.integers(len(_WHEEL_SETS)))]
        sched = Schedule(onset_s=t, ramp_s=float(rng.uniform(0.0, 1.0)),
                         end_s=min(duration_s + 1.0, t + hold))
        out += [LoadDisturbance(w, torque, sched, resistive=resistive) for w in wheels]
        t += float(rng.uniform(0.5, 1.5)) * every_s
    return out


def _silences(rng: np.random.Generator, duration_s: float, every_s: float) -> tuple[Silence, ...]:
    out = []
    t = float(rng.uniform(4.0, 4.0 + every_s / 2))
    while t < duration_s - 3.0:
        out.append(Silence(int(rng.integers(1, 5)), round(t, 2),
                           round(float(rng.uniform(1.0, 1.5)), 2)))
        t += float(rng.uniform(0.7, 1.3)) * every_s
    return tuple(out)


def _link(rng: np.random.Generator, duration_s: float, strong: bool) -> LinkNuisance:
    scale = 1.0 if strong else 0.5
    return LinkNuisance(
        drop_fraction=float(rng.uniform(0.01, 0.05)) * scale,
        duplicate_fraction=float(rng.uniform(0.005, 0.02)) * scale,
        jitter_s=float(rng.uniform(0.0, 0.004)),
        late_fraction=float(rng.uniform(0.005, 0.02)) * scale,
        stale_fraction=0.001,
        silences=_silences(rng, duration_s, 40.0 if strong else 80.0),
    )


def _noise(scale: float) -> SensorNoise:
    d = SensorNoise()
    return SensorNoise(d.current_a * scale, d.speed_rad_s * scale, d.voltage_v * scale)


def _spread(rng: np.random.Generator, tolerance: float) -> MotorSpread:
    """R, Ke and Kt of each motor drawn uniformly within +-``tolerance``."""
    f = rng.uniform(1.0 - tolerance, 1.0 + tolerance, (3, 4))
    return MotorSpread(*(tuple(float(x) for x in row) for row in f))  # type: ignore[arg-type]


def _draw_rng(seed: int, key: tuple[int, ...]) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=key).spawn(5)[0])


def _fault_run(cfg: CampaignConfig, key: tuple[int, ...], family: Family, cell: str,
               duration_s: float, faults: Sequence[ShortCircuitFault],
               rng: np.random.Generator, **extra: object) -> RunSpec:
    """A fault run's common conditions: varied mission, speed, terrain and ambient; default
    sensor noise; 1 % lost frames and up to 2 ms jitter."""
    speed = float(rng.uniform(0.4, 0.9))
    mission = campaign_mission(MISSION_NAMES[int(rng.integers(len(MISSION_NAMES)))],
                               duration_s, speed)
    grade: GradeField = ConstantGrade()
    if rng.random() < 0.3:
        grade = _grade_band(rng, mission, 0.03, 0.10)
    env = Environment(ambient_c=float(rng.uniform(0.0, 40.0)), grade=grade,
                      roughness_nm=float(rng.uniform(0.0, 0.008)))
    link = LinkNuisance(drop_fraction=0.01, jitter_s=float(rng.uniform(0.0, 0.002)))
    return RunSpec(RunKind.FAULT, family, cell, "fault", cfg.seed, key, mission, env,
                   SensorNoise(), 1.0, link, duration_s, tuple(faults),
                   **extra)  # type: ignore[arg-type]


def _model_index(model: str) -> int:
    return 0 if model == "A" else 1


def fault_spec(cfg: CampaignConfig, model: str, ratio: float, shape: FaultShape,
               rep: int) -> RunSpec:
    """One abrupt or ramped run: random wheel, onset in ``onset_range_s``."""
    key = (0, _model_index(model), int(round(ratio * 1000)),
           0 if shape is FaultShape.ABRUPT else 1, rep)
    rng = _draw_rng(cfg.seed, key)
    onset = round(float(rng.uniform(*cfg.onset_range_s)), 3)
    duration = round(onset + cfg.post_onset_s, 2)
    wheel = int(rng.integers(1, 5))
    ramp = cfg.ramp_s if shape is FaultShape.RAMPED else 0.0
    fault = ShortCircuitFault(wheel, FaultModel(model), ratio, Schedule(onset_s=onset,
                                                                         ramp_s=ramp))
    family = Family.ABRUPT if shape is FaultShape.ABRUPT else Family.RAMPED
    return _fault_run(cfg, key, family, f"{model} {ratio:.0%} {shape.value}", duration,
                      [fault], rng)


def power_on_spec(cfg: CampaignConfig, model: str, ratio: float, rep: int) -> RunSpec:
    """A short present from t = 0 (the monitor never sees the healthy motor)."""
    key = (2, 0, _model_index(model), int(round(ratio * 1000)), rep)
    rng = _draw_rng(cfg.seed, key)
    wheel = int(rng.integers(1, 5))
    fault = ShortCircuitFault(wheel, FaultModel(model), ratio, Schedule(onset_s=0.0))
    return _fault_run(cfg, key, Family.POWER_ON, f"power-on {model} {ratio:.0%}",
                      cfg.power_on_duration_s, [fault], rng)


def growing_spec(cfg: CampaignConfig, model: str, rate_per_s: float, rep: int) -> RunSpec:
    """A short growing from 0 at ``rate_per_s`` (delta per second) up to ``growing_final``."""
    key = (2, 1, _model_index(model), int(round(rate_per_s * 1e5)), rep)
    rng = _draw_rng(cfg.seed, key)
    onset = round(float(rng.uniform(*cfg.growing_onset_range_s)), 3)
    ramp = cfg.growing_final / rate_per_s
    wheel = int(rng.integers(1, 5))
    fault = ShortCircuitFault(wheel, FaultModel(model), cfg.growing_final,
                              Schedule(onset_s=onset, ramp_s=ramp))
    return _fault_run(cfg, key, Family.GROWING, f"growing {model} {rate_per_s * 100:g} %/s",
                      round(onset + ramp + 1.0, 2), [fault], rng,
                      growing_rate_per_s=rate_per_s)


def intermittent_spec(cfg: CampaignConfig, model: str, ratio: float, rep: int) -> RunSpec:
    """A short that makes contact for 0.2-1 s every 0.5-2 s."""
    key = (2, 2, _model_index(model), int(round(ratio * 1000)), rep)
    rng = _draw_rng(cfg.seed, key)
    onset = round(float(rng.uniform(*cfg.onset_range_s)), 3)
    period = round(float(rng.uniform(0.5, 2.0)), 3)
    contact = round(float(rng.uniform(0.2, min(1.0, 0.8 * period))), 3)
    wheel = int(rng.integers(1, 5))
    fault = ShortCircuitFault(wheel, FaultModel(model), ratio,
                              Schedule(onset_s=onset, period_s=period, duty=contact / period))
    return _fault_run(cfg, key, Family.INTERMITTENT, f"intermittent {model} {ratio:.0%}",
                      round(onset + cfg.intermittent_post_onset_s, 2), [fault], rng)


def two_fault_spec(cfg: CampaignConfig, mode: str, rep: int) -> RunSpec:
    """Two wheels, each with its own model (A or B) and delta (10-30 %); at the same onset
    (``together``) or the second 2-6 s after the first (``staggered``)."""
    key = (2, 3, cfg.two_fault_modes.index(mode) if mode in cfg.two_fault_modes else 9, rep)
    rng = _draw_rng(cfg.seed, key)
    onset = round(float(rng.uniform(*cfg.onset_range_s)), 3)
    wheels = rng.choice(4, size=2, replace=False) + 1
    later = 0.0 if mode == "together" else round(float(rng.uniform(2.0, 6.0)), 3)
    faults = []
    for n, w in enumerate(wheels):
        model = FaultModel("A" if rng.random() < 0.5 else "B")
        ratio = float(rng.choice([0.10, 0.20, 0.30]))
        faults.append(ShortCircuitFault(int(w), model, ratio,
                                        Schedule(onset_s=onset + (later if n else 0.0))))
    return _fault_run(cfg, key, Family.TWO_FAULTS, f"two wheels {mode}",
                      round(onset + later + cfg.post_onset_s, 2), faults, rng)


_STARTS = (MonitorStart.RANDOM, MonitorStart.MID_TURN, MonitorStart.STANDSTILL)


def late_start_spec(cfg: CampaignConfig, model: str, rep: int) -> RunSpec:
    """A short already present when the monitor starts listening, 3-20 s after its onset (at a
    random moment, mid-turn or at standstill of a stop-and-go drive)."""
    key = (2, 4, _model_index(model), rep)
    rng = _draw_rng(cfg.seed, key)
    onset = round(float(rng.uniform(2.0, 6.0)), 3)
    wheel = int(rng.integers(1, 5))
    fault = ShortCircuitFault(wheel, FaultModel(model), cfg.late_start_ratio,
                              Schedule(onset_s=onset))
    start = _STARTS[rep % len(_STARTS)]
    window = (onset + cfg.late_start_delay_s[0], onset + cfg.late_start_delay_s[1])
    spec = _fault_run(cfg, key, Family.LATE_START,
                      f"late start {model} {cfg.late_start_ratio:.0%}",
                      round(window[1] + cfg.late_start_post_s, 2), [fault], rng, start=start,
                      start_window_s=window)
    return replace(spec, mission=replace(spec.mission, dwell_s=3.0))


def healthy_spec(cfg: CampaignConfig, profile: str, rep: int) -> RunSpec:
    """One healthy run of a nuisance profile (see the evaluation report for each profile)."""
    key = (1, PROFILES.index(profile), rep)
    rng = _draw_rng(cfg.seed, key)
    dur = cfg.healthy_duration(profile)
    name = MISSION_NAMES[int(rng.integers(len(MISSION_NAMES)))]
    speed = float(rng.uniform(0.4, 0.9))
    ambient = 25.0
    roughness = float(rng.uniform(0.0, 0.004))
    grade: GradeField = ConstantGrade()
    loads: list[LoadDisturbance] = []
    noise_scale = 1.0
    link = LinkNuisance()
    spread = MotorSpread()
    period = TELEMETRY_PERIOD_S
    start = MonitorStart.AT_ZERO
    window = (0.0, 0.0)
    dwell = 0.0
    if profile in ("turns", "late_start"):
        name = ("square", "zigzag", "patrol")[int(rng.integers(3))]
        speed = float(rng.uniform(0.3, 1.2))
    if profile == "tolerance":
        spread = _spread(rng, TABLE_I.tolerance_rel)
    if profile in ("stop_and_go", "late_start"):
        dwell = float(rng.uniform(1.0, 5.0))
    if profile == "rate_50hz":
        period = 0.02
    if profile == "late_start":
        start = _STARTS[rep % len(_STARTS)]
        window = (5.0, max(5.0, dur - 20.0))
    mission = replace(campaign_mission(name, dur, speed), dwell_s=dwell)
    if profile in ("terrain", "mixed"):
        roughness = float(rng.uniform(0.002, 0.01))
        if profile == "terrain" or rng.random() < 0.5:
            grade = _grade_band(rng, mission, 0.05, 0.20)
        # Slope steps under wheels: +-26 % of the nominal load and up to twice that.
        loads += _load_events(rng, dur, 12.0, (LOAD_STEP_NM, 2 * LOAD_STEP_NM), False, True,
                              (2.0, 10.0))
        # Soft ground: extra rolling resistance on some wheels.
        loads += _load_events(rng, dur, 25.0, (0.02, 0.05), True, False, (5.0, 15.0))
    if profile in ("thermal", "mixed"):
        cold = rng.random() < 0.5
        ambient = float(rng.uniform(-20.0, 0.0) if cold else rng.uniform(35.0, 45.0))
        if profile == "thermal":
            # A heavy drag on every wheel for the first part of the run heats the windings;
            # when it ends they cool again (R falls, like a short, but slowly).
            until = float(rng.uniform(0.4, 0.7)) * dur
            torque = float(rng.uniform(0.03, 0.07))
            loads += [LoadDisturbance(w, torque, Schedule(onset_s=1.0, ramp_s=2.0,
                                                          end_s=until)) for w in (1, 2, 3, 4)]
    if profile == "heating":
        # Bogged down: 0.35-0.38 N m of drag on every wheel (about 1.35 A) heats the windings
        # by 40 K or more in 200 s, then the drag ends and they cool (R falls, like a short).
        until = 0.85 * dur
        torque = float(rng.uniform(0.35, 0.38))
        loads += [LoadDisturbance(w, torque, Schedule(onset_s=1.0, ramp_s=5.0, end_s=until),
                                  resistive=True) for w in (1, 2, 3, 4)]
    if profile in ("noise", "mixed"):
        noise_scale = float(rng.uniform(0.5, 3.0))
    if profile in ("link", "mixed"):
        link = _link(rng, dur, strong=profile == "link")
    env = Environment(ambient_c=ambient, grade=grade, roughness_nm=roughness,
                      loads=tuple(loads))
    return RunSpec(RunKind.HEALTHY, Family.HEALTHY, profile, profile, cfg.seed, key, mission,
                   env, _noise(noise_scale), noise_scale, link, dur, spread=spread,
                   telemetry_period_s=period, start=start, start_window_s=window)


def campaign_specs(cfg: CampaignConfig) -> tuple[list[RunSpec], list[RunSpec]]:
    """All fault runs (family by family, cell by cell) and all healthy runs (by profile)."""
    faults = [fault_spec(cfg, model, ratio, shape, rep)
              for model in cfg.models for ratio in cfg.ratios for shape in cfg.shapes
              for rep in range(cfg.runs_for(model, ratio, shape))]
    faults += [power_on_spec(cfg, m, r, rep) for m in cfg.models for r in cfg.power_on_ratios
               for rep in range(cfg.power_on_runs)]
    faults += [growing_spec(cfg, m, rate, rep) for m in cfg.models
               for rate in cfg.growing_rates_per_s for rep in range(cfg.growing_runs)]
    faults += [intermittent_spec(cfg, m, r, rep) for m in cfg.models
               for r in cfg.intermittent_ratios for rep in range(cfg.intermittent_runs)]
    faults += [two_fault_spec(cfg, mode, rep) for mode in cfg.two_fault_modes
               for rep in range(cfg.two_fault_runs)]
    faults += [late_start_spec(cfg, m, rep) for m in cfg.models
               for rep in range(cfg.late_start_runs)]
    healthy = [healthy_spec(cfg, profile, rep) for profile in cfg.profiles
               for rep in range(cfg.healthy_runs(profile))]
    return faults, healthy


#: A cell with fewer runs than this is simulated one rover per chunk: the one-rover kernel is
#: faster than the batch kernel below about this many rovers.
BATCH_FROM = 16


def chunked(specs: Sequence[RunSpec], size: int) -> list[list[RunSpec]]:
    """Groups of at most ``size`` specs of one cell and telemetry rate, in spec order; a cell
    of fewer than :data:`BATCH_FROM` runs goes one run per group. A fixed grouping: results
    do not depend on the number of workers or the executor."""
    cells: list[list[RunSpec]] = []
    for spec in specs:
        if cells and cells[-1][0].cell == spec.cell and (
                cells[-1][0].telemetry_period_s == spec.telemetry_period_s):
            cells[-1].append(spec)
        else:
            cells.append([spec])
    out: list[list[RunSpec]] = []
    for cell in cells:
        step = max(1, size) if len(cell) >= BATCH_FROM else 1
        out += [cell[k:k + step] for k in range(0, len(cell), step)]
    return out
