"""``rover-hil reproduce table2``: the paper's Table II, residual magnitude per fault ratio.

The paper's experiment (Section V): the rover drives the straight ``paper_straight`` mission;
when it reaches the first waypoint a short of delta = 10 ... 90 % (Model A or B) strikes
wheel 1 (``BatchRoverSim.arm_fault``). All 19 cases (healthy and 2 x 9 faults) run together
with the same seed, so until the fault they are identical, and each faulty run is compared
with the healthy one sample by sample.

**Magnitude** (the paper does not define it): the mean of ``|r_delta(t) - r_0(t)|`` over the
``WINDOW_S`` seconds after the onset, where ``r_0`` is the healthy run's residual at the same
instant: the part of the residual the fault adds. Computed for

* the paper-style speed filter (``ground_station.baseline``, eqs 7-13) **with the true load**:
  fed the true mean current and the true wheel load torque over each 10 ms interval,
  noise-free, so its mechanical model is exact, as in a simulation where filter and plant
  share the load. This is the paper's setting;
* the same filter **with the nominal load** (0.05 N m), fed the 100 Hz current samples, as the
  baseline runs on telemetry (:func:`~ground_station.baseline.batch_residuals`), noise-free;
* the default detector's electrical parity ``V - R0 I - Ke0 w`` with the nominal constants,
  noise-free (its shift, signed, in volts);
* the default :class:`~ground_station.detector.WheelDetector`'s own residual
  (``WheelVerdict.residual_v``, against its learned baseline) on wheel 1's telemetry with the
  default sensor noise and the CAN quantisation, mean over the window.

"In sigmas" divides a shift by the per-sample standard deviation of the same residual in the
healthy run with the default sensor noise (5 mA, 0.05 rad/s, 10 mV): the per-sample
signal-to-noise ratio a fixed threshold would face.
"""

from __future__ import annotations

import argparse
import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from emulator.faults import FaultModel, ShortCircuitFault
from emulator.mission import builtin_mission
from emulator.sensors import SensorNoise, measure
from emulator.sim import BatchRoverSim, Trace
from ground_station.baseline import BaselineConfig, batch_residuals
from ground_station.detector import WheelDetector
from protocols.motor import NominalMotor
from rover_hil.campaign import quantise_telemetry

FloatArray = npt.NDArray[np.float64]

RATIOS = tuple(round(0.1 * k, 1) for k in range(1, 10))
MODELS = ("A", "B")
#: Paper Table II, r (rad/s).
PAPER_TABLE2: dict[tuple[str, float], float] = {
    ("A", 0.1): 0.00003, ("B", 0.1): 0.0016,
    ("A", 0.2): 0.00006, ("B", 0.2): 0.004,
    ("A", 0.3): 0.00009, ("B", 0.3): 0.008,
    ("A", 0.4): 0.00012, ("B", 0.4): 0.013,
    ("A", 0.5): 0.00015, ("B", 0.5): 0.02,
    ("A", 0.6): 0.00019, ("B", 0.6): 0.04,
    ("A", 0.7): 0.00022, ("B", 0.7): 0.08,
    ("A", 0.8): 0.00025, ("B", 0.8): 0.17,
    ("A", 0.9): 0.00029, ("B", 0.9): 0.38,
}
FAULT_WHEEL = 1
SAME_SIDE_WHEEL = 3  # rear-left: rigidly coupled to wheel 1 through the ground
WINDOW_S = 5.0
TELEMETRY_EVERY = 10  # physics steps per telemetry sample (100 Hz at dt = 1 ms)
SEED = 0


@dataclass(frozen=True)
class Table2Row:
    """One (model, delta) case. Residual magnitudes as defined in the module docstring."""

    model: str
    ratio: float
    paper_rad_s: float
    known_load_rad_s: float
    nominal_load_rad_s: float
    nominal_load_sigmas: float
    parity_shift_v: float
    detector_residual_v: float
    detector_sigmas: float
    current_a: float  # wheel 1's mean current over the window (shows what the short does)
    same_side_rad_s: float  # the nominal-load filter's magnitude on wheel 3 (same side, healthy)


@dataclass(frozen=True)
class Table2Result:
    rows: list[Table2Row]
    onset_s: float
    known_load_healthy_rad_s: float  # mean |r_0| of the exact-model filter (numerical floor)
    healthy_current_a: float  # wheel 1's mean current over the window, healthy run
    nominal_load_noise_rad_s: float  # per-sample std of the nominal-load innovation, healthy
    detector_noise_v: float  # per-sample std of the detector residual, healthy
    trace: Trace  # all 19 rovers, 1 kHz
    nominal_residuals: FloatArray  # (n_100Hz, 19, 4), noise-free


def known_load_residuals(speed_rad_s: FloatArray, mean_current_a: FloatArray,
                         mean_load_nm: FloatArray, cfg: BaselineConfig) -> FloatArray:
    """The paper's filter (eqs 7-13) driven by the true load instead of the nominal one.

    ``speed_rad_s`` (n, ...) at the filter's samples; ``mean_current_a`` and ``mean_load_nm``
    (n, ...): the means over the interval that *follows* each sample (row n - 1 unused).
    """
    a, g_i, g_l = cfg.transition()
    q = cfg.process_noise_rad2_s2
    r = cfg.measurement_noise_rad_s**2
    p = cfg.initial_variance_rad2_s2
    out = np.zeros_like(speed_rad_s)
    x = speed_rad_s[0].copy()
    for k in range(1, speed_rad_s.shape[0]):
        x = a * x + g_i * mean_current_a[k - 1] + g_l * mean_load_nm[k - 1]  # eq. 7
        p = a * p * a + q  # eq. 9
        resid = speed_rad_s[k] - x  # eq. 10
        gain = p / (p + r)  # eq. 11
        x = x + gain * resid  # eq. 12
        p = (1.0 - gain) * p * (1.0 - gain) + gain * r * gain  # eq. 13 (Joseph form)
        out[k] = resid
    return out


def steady_gain(cfg: BaselineConfig) -> float:
    """Steady-state Kalman gain of the paper's 1-state filter (eqs 9, 11, 13 iterated)."""
    a, _, _ = cfg.transition()
    q, r = cfg.process_noise_rad2_s2, cfg.measurement_noise_rad_s**2
    p = cfg.initial_variance_rad2_s2
    gain = 0.0
    for _ in range(10_000):
        prior = a * p * a + q
        gain = prior / (prior + r)
        p_next = (1.0 - gain) * prior
        if abs(p_next - p) <= 1e-15:
            break
        p = p_next
    return gain


def _cases() -> list[tuple[str | None, float]]:
    return [(None, 0.0)] + [(m, r) for m in MODELS for r in RATIOS]


def run_table2(seed: int = SEED) -> Table2Result:
    """Simulate the 19 cases and compute every column of the table."""
    cases = _cases()
    n = len(cases)
    mission = builtin_mission("paper_straight")
    sim = BatchRoverSim(missions=mission, n_rovers=n,
                        rng=[np.random.default_rng(seed) for _ in range(n)])
    for i, (model, ratio) in enumerate(cases):
        if model is not None:
            sim.arm_fault(i, ShortCircuitFault(FAULT_WHEEL, FaultModel(model), ratio),
                          at_waypoint=1)
    # The first waypoint is 5 m out at 0.7 m/s: about 7 s; run past onset + window.
    trace = sim.run(8.0 + WINDOW_S + 1.0, record_every=1)
    faults = sim.faults(1)
    if not faults:
        raise RuntimeError("the rover never reached the first waypoint")
    onset = faults[0].schedule.onset_s
    j = FAULT_WHEEL - 1
    cfg = BaselineConfig()
    every = TELEMETRY_EVERY
    n_tel = (len(trace) - 1) // every
    # Telemetry samples at 100 Hz, and the true means over each following 10 ms interval.
    cur = trace.current_a[: n_tel * every + 1: every]  # (n_tel + 1, 19, 4)
    spd = trace.speed_rad_s[: n_tel * every + 1: every]
    vol = trace.voltage_v[: n_tel * every + 1: every]
    t_tel = trace.t_s[: n_tel * every + 1: every]
    mean_i = trace.current_a[1: n_tel * every + 1].reshape(n_tel, every, n, 4).mean(axis=1)
    mean_t = trace.load_torque_nm[1: n_tel * every + 1].reshape(n_tel, every, n, 4).mean(axis=1)
    pad = np.zeros((1, n, 4))
    known = known_load_residuals(spd, np.concatenate([mean_i, pad]),
                                 np.concatenate([mean_t, pad]), cfg)
    nominal = batch_residuals(cur, spd, cfg)
    k0 = int(np.ceil(onset / (every * sim.dt_s) - 1e-9))
    k1 = min(k0 + int(round(WINDOW_S / (every * sim.dt_s))), t_tel.size - 1)
    win = slice(k0, k1 + 1)
    m = NominalMotor()
    parity = vol - m.resistance_ohm * cur - m.emf_constant_v_s_rad * spd
    # With sensor noise: the same noise realisation for every case (paired comparison).
    noisy = np.zeros((3, t_tel.size, n, 4))
    for i in range(n):
        got = measure(cur[:, i], spd[:, i], vol[:, i], SensorNoise(),
                      np.random.default_rng(seed + 1), [()] * t_tel.size)
        noisy[:, :, i] = quantise_telemetry(got.current_a, got.speed_rad_s, got.voltage_v)
    nominal_noisy = batch_residuals(noisy[0], noisy[1], cfg)
    det_resid = np.zeros((t_tel.size, n))
    for i in range(n):
        det = WheelDetector()
        for k in range(t_tel.size):
            v = det.update(float(t_tel[k]), float(noisy[0, k, i, j]), float(noisy[1, k, i, j]),
                           float(noisy[2, k, i, j]))
            det_resid[k, i] = v.residual_v
    nominal_sigma = float(np.std(nominal_noisy[win, 0, j]))
    det_sigma = float(np.std(det_resid[win, 0]))
    rows = []
    for i, (model, ratio) in enumerate(cases):
        if model is None:
            continue
        nom = float(np.mean(np.abs(nominal[win, i, j] - nominal[win, 0, j])))
        det_mean = float(np.mean(det_resid[win, i]))
        rows.append(Table2Row(
            model=model, ratio=ratio, paper_rad_s=PAPER_TABLE2[(model, ratio)],
            known_load_rad_s=float(np.mean(np.abs(known[win, i, j] - known[win, 0, j]))),
            nominal_load_rad_s=nom,
            nominal_load_sigmas=nom / nominal_sigma,
            parity_shift_v=float(np.mean(parity[win, i, j] - parity[win, 0, j])),
            detector_residual_v=det_mean,
            detector_sigmas=abs(det_mean) / det_sigma,
            current_a=float(np.mean(cur[win, i, j])),
            same_side_rad_s=float(np.mean(np.abs(nominal[win, i, SAME_SIDE_WHEEL - 1]
                                                 - nominal[win, 0, SAME_SIDE_WHEEL - 1]))),
        ))
    return Table2Result(rows, onset, float(np.mean(np.abs(known[win, 0, j]))),
                        float(np.mean(cur[win, 0, j])), nominal_sigma, det_sigma, trace, nominal)


# --------------------------------------------------------------------------- outputs

CSV_COLUMNS = ("model", "ratio", "paper_rad_s", "known_load_rad_s", "nominal_load_rad_s",
               "nominal_load_sigmas", "parity_shift_v", "detector_residual_v",
               "detector_sigmas", "current_a", "nominal_load_wheel3_rad_s")


def write_csv(result: Table2Result, path: Path) -> None:
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(CSV_COLUMNS)
        for r in result.rows:
            w.writerow([r.model, f"{r.ratio:.1f}", f"{r.paper_rad_s:g}",
                        f"{r.known_load_rad_s:.6g}", f"{r.nominal_load_rad_s:.6g}",
                        f"{r.nominal_load_sigmas:.4g}", f"{r.parity_shift_v:.6g}",
                        f"{r.detector_residual_v:.6g}", f"{r.detector_sigmas:.4g}",
                        f"{r.current_a:.4f}", f"{r.same_side_rad_s:.6g}"])


def _row(result: Table2Result, model: str, ratio: float) -> Table2Row:
    return next(r for r in result.rows if r.model == model and r.ratio == ratio)


def write_markdown(result: Table2Result, path: Path) -> None:
    cfg = BaselineConfig()
    lines = [
        "# Table II reproduced: residual magnitude per fault ratio",
        "",
        f"The paper's straight mission (`paper_straight`), the short on wheel {FAULT_WHEEL} from "
        f"the first waypoint (reached at t = {result.onset_s:.2f} s), closed loop, flat ground, "
        f"no roughness. Magnitude = mean over the {WINDOW_S:g} s after the onset of |r_delta - "
        "r_0|, the faulty run's residual minus the healthy run's at the same instant (same "
        "seed): the part of the residual the fault adds. Columns:",
        "",
        "- **paper**: Table II of the paper (rad/s).",
        "- **known load**: the paper's speed filter (eqs 7-13, `ground_station.baseline` "
        f"tuning: dt {cfg.dt_s:g} s, Q {cfg.process_noise_rad2_s2:g}, R "
        f"{cfg.measurement_noise_rad_s:g}^2) given the true wheel load torque and the true mean "
        "current over each 10 ms interval, noise-free: its mechanical model is exact, the "
        "paper's setting. (Healthy run's own mean |r|: "
        f"{result.known_load_healthy_rad_s:.1e} rad/s, the numerical floor.)",
        "- **nominal load**: the same filter as the baseline runs on telemetry "
        "(`batch_residuals`: 100 Hz current samples, nominal 0.05 N m load), noise-free; "
        f"'sigmas' divides by its per-sample innovation std with default sensor noise "
        f"({result.nominal_load_noise_rad_s:.3f} rad/s).",
        "- **parity shift**: mean of (V - R0 I - Ke0 w)_delta - (...)_0 with Table I's R0, Ke0, "
        "noise-free (V, signed).",
        "- **detector residual**: the default `WheelDetector`'s `residual_v` on wheel 1's "
        "telemetry with default noise and CAN quantisation, mean over the window (V); "
        f"'sigmas' divides by its per-sample std in the healthy run "
        f"({result.detector_noise_v:.4f} V).",
        "",
        "- **wheel 3**: the nominal-load filter's magnitude on the healthy rear-left wheel, "
        "on the same side as the faulty one.",
        "",
        "| delta | model | paper r rad/s | known load rad/s | nominal load rad/s | nominal, "
        "sigmas | wheel 3 rad/s | parity shift V | detector residual V | detector, sigmas "
        "| current A |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for ratio in RATIOS:
        for model in MODELS:
            r = _row(result, model, ratio)
            lines.append(
                f"| {ratio:.0%} | {model} | {r.paper_rad_s:g} | {r.known_load_rad_s:.2e} "
                f"| {r.nominal_load_rad_s:.3g} | {r.nominal_load_sigmas:.2f} "
                f"| {r.same_side_rad_s:.3g} | {r.parity_shift_v:+.3f} "
                f"| {r.detector_residual_v:+.3f} | {r.detector_sigmas:.1f} "
                f"| {r.current_a:.3f} |")
    a10, b10 = _row(result, "A", 0.1), _row(result, "B", 0.1)
    a90, b90 = _row(result, "A", 0.9), _row(result, "B", 0.9)
    lines += [
        "",
        "## What it shows",
        "",
        f"- **With the true load the speed filter is blind to Model A**, as the paper found: "
        f"{a10.known_load_rad_s:.1e} rad/s at 10 % and {a90.known_load_rad_s:.1e} rad/s at 90 "
        "%, the discretisation floor of a 10 ms filter against the 1 kHz plant. Model A "
        "changes only R and L, which are not in the mechanical equation "
        "(J dw/dt = Kt I - b w - tau_L): given the measured current, the speed follows "
        "exactly as predicted. Model B lowers Kt, so "
        f"the same current makes less torque: {b10.known_load_rad_s:.3g} rad/s at 10 %, "
        f"{b90.known_load_rad_s:.3g} rad/s at 90 %, growing by "
        f"{b90.known_load_rad_s / b10.known_load_rad_s:.0f}x (paper: "
        f"{b90.paper_rad_s / b10.paper_rad_s:.0f}x).",
        f"- **With the nominal load, as on real telemetry, the filter does see Model A, but "
        f"only as a load change**: {a10.nominal_load_rad_s:.3g} rad/s at 10 % "
        f"({a10.nominal_load_sigmas:.1f} sigma per sample). The short draws more current "
        f"({a10.current_a:.3f} A against {result.healthy_current_a:.3f} A healthy), the extra "
        "torque goes into the ground through the wheel's traction (the other wheels, above all "
        "the rear wheel on the same side, carry less), and a filter that assumes the nominal "
        "load reads the extra current as an unexplained acceleration. The healthy wheel 3 "
        f"shows a residual of similar size and opposite sign ({a10.same_side_rad_s:.3g} "
        "rad/s), so this residual cannot tell front from rear, and the same residual comes "
        "from any load change (a slope, a turn, soft ground), which is why the campaign's "
        "baseline false-alarm rate is high (`rover-hil evaluate`).",
        f"- **The electrical parity sees Model A directly and at any load**: "
        f"{a10.parity_shift_v:+.3f} V at 10 % (the NOTES' estimate: about -0.15 V), "
        f"{a10.detector_sigmas:.1f} sigma per sample in the detector's own residual, growing "
        f"to {a90.detector_sigmas:.0f} sigma at 90 %. Model A moves V - R I - Ke w by "
        "-delta R I; Model B adds -(2 delta - delta^2) Ke w.",
        "",
        "## Why the absolute numbers differ from the paper's",
        "",
        "The paper gives neither its filter's Q and R, nor its sample time, nor sensor noise, "
        "nor how 'magnitude' is taken (peak, mean, steady value), nor its rover's mass, wheel "
        "radius, gains or load model. The innovation of a Kalman filter scales with its gain "
        "and its sample time: a model error of dT N m in torque gives a one-step prediction "
        "error of dt dT / J, and a steady innovation of about that over the gain. Our filter "
        f"(dt {cfg.dt_s:g} s, steady gain {steady_gain(cfg):.2f}) turns the Model B torque "
        f"loss into residuals {b10.known_load_rad_s / b10.paper_rad_s:.0f}x "
        f"({b90.known_load_rad_s / b90.paper_rad_s:.0f}x at 90 %) larger than the paper's; a "
        "higher gain or a shorter sample time would shrink them. Our Model B at 90 % also draws "
        f"{b90.current_a:.1f} A in the closed loop (the speed loop pushes against the lost "
        "torque), which a lighter or open-loop setting would not. The paper's Model A values "
        "(3e-5 to 2.9e-4, linear in delta) are, like ours, far below any sensor noise; theirs "
        "are presumably the numerical floor of its own simulation. What carries over is the "
        "ordering: B far above A at every delta, B growing by two orders of magnitude from 10 "
        "% to 90 %, and A invisible to a speed filter whose mechanical model is right.",
        "",
        "Files: `table2.csv` (all columns), `table2.png` (left: rad/s, log scale, the paper "
        "against both filter variants; right: per-sample signal-to-noise in sigmas, the "
        "nominal-load filter against the detector's parity residual), `table2_residuals.png` "
        "(like the paper's Figs 11 and 13: the nominal-load filter's residual on all four "
        "wheels, 30 % Model A and B, noise-free).",
    ]
    path.write_text("\n".join(lines) + "\n")


def write_plots(result: Table2Result, out_dir: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    x = np.array(RATIOS) * 100
    colors = {"A": "tab:blue", "B": "tab:red"}
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.6))
    ax = axes[0]
    for model in MODELS:
        rs = [_row(result, model, q) for q in RATIOS]
        c = colors[model]
        ax.plot(x, [r.paper_rad_s for r in rs], "o", color=c, ms=7, label=f"paper, Model {model}")
        ax.plot(x, [max(r.known_load_rad_s, 1e-9) for r in rs], "-", color=c,
                label=f"ours, known load, Model {model}")
        ax.plot(x, [r.nominal_load_rad_s for r in rs], "--", color=c,
                label=f"ours, nominal load, Model {model}")
    ax.set_yscale("log")
    ax.set_ylim(1e-6, 1e5)
    ax.set_xlabel("shorted fraction delta (%)")
    ax.set_ylabel("residual magnitude (rad/s)")
    ax.set_title("Speed-filter residual (Table II)", fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", ncol=2)
    ax = axes[1]
    for model in MODELS:
        rs = [_row(result, model, q) for q in RATIOS]
        c = colors[model]
        ax.plot(x, [r.nominal_load_sigmas for r in rs], "--", color=c,
                label=f"speed filter, nominal load, Model {model}")
        ax.plot(x, [r.detector_sigmas for r in rs], "-", marker="s", color=c,
                label=f"detector parity residual, Model {model}")
    ax.axhline(1.0, color="grey", lw=1)
    ax.axhline(4.7, color="grey", lw=1, ls=":")
    ax.text(40, 5.3, "4.7 sigma: one false alarm an hour per sample test at 100 Hz",
            fontsize=7, color="grey")
    ax.set_yscale("log")
    ax.set_xlabel("shorted fraction delta (%)")
    ax.set_ylabel("shift / per-sample noise std (sigmas)")
    ax.set_title("Per-sample signal-to-noise with default sensor noise", fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    path = out_dir / "table2.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    written.append(path)

    t = result.trace.t_s[::TELEMETRY_EVERY][: result.nominal_residuals.shape[0]]
    cases = _cases()
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2), sharey=True)
    for ax, model in zip(axes, MODELS):
        i = cases.index((model, 0.3))
        for w in range(4):
            ax.plot(t, result.nominal_residuals[:, i, w], lw=1, label=f"wheel {w + 1}")
        ax.axvline(result.onset_s, color="k", ls=":", lw=1)
        ax.set_xlim(result.onset_s - 3.0, result.onset_s + WINDOW_S)
        ax.set_title(f"30 % Model {model} on wheel 1 (paper Fig. {11 if model == 'A' else 13})",
                     fontsize=10)
        ax.set_xlabel("time (s)")
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel("innovation, nominal load (rad/s)")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    path = out_dir / "table2_residuals.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    written.append(path)
    return written


def reproduce(out_dir: Path, plots: bool = True, seed: int = SEED) -> Table2Result:
    """Run the experiment and write ``table2.md``, ``table2.csv`` and (optionally) the plots."""
    out_dir.mkdir(parents=True, exist_ok=True)
    result = run_table2(seed)
    write_csv(result, out_dir / "table2.csv")
    write_markdown(result, out_dir / "table2.md")
    if plots:
        write_plots(result, out_dir)
    return result


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, default=Path("out/table2"), help="output folder")
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG plots")


def run(args: argparse.Namespace) -> int:
    reproduce(args.out, plots=not args.no_plots)
    print(f"wrote {args.out / 'table2.csv'}, {args.out / 'table2.md'}"
          + ("" if args.no_plots else " and 2 plots"))
    return 0
