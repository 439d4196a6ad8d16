"""``rover-hil report LOG --out DIR``: the figures and a short summary of one recorded run.

Replays the CAN log through the monitor's own pipeline (exactly what ``replay`` does, so the
alerts are the live ones) while a recorder keeps what the pipeline saw, then writes:

- ``telemetry.png``: per wheel current (A), speed (rad/s) and voltage (V);
- ``diagnosis.png``: per wheel residual ``V - R I - Ke w - c`` (V) with its ±3 sigma band, and
  the CUSUM statistic against its threshold 1;
- ``delta.png``: per wheel the estimated shorted fraction delta with its band (where the
  detector gives a standard deviation) and the estimates under models A and B;
- ``path.png``: the rover's path from its RoverPose frames, with where each alert came;
- ``summary.md``: frames, duration, alerts, each wheel's final estimates and the figures.

Every time axis is seconds since the first frame. Alerts are vertical lines (orange suspected,
red confirmed, green cleared; grey for telemetry loss/corruption), the detector's estimated onset
a dashed black line, and a known onset given with ``--onset S`` a dotted blue one.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ground_station.pipeline import PipelineEvent
from protocols.alerts import AlertKind, AlertRecord, AlertState
from protocols.domain import WHEELS
from protocols.keys import DEFAULT_ROVER_ID, check_rover_id
from protocols.telemetry import MotorSample, RoverPose

#: plot at most this many points per line (every k-th sample beyond it)
MAX_POINTS = 20_000
FIGURES = ("telemetry.png", "diagnosis.png", "delta.png", "path.png")
#: alert state -> (colour, line style)
_STATE_STYLE: dict[AlertState, tuple[str, Any]] = {
    AlertState.SUSPECTED: ("#ff7f0e", ":"), AlertState.CONFIRMED: ("#d62728", "-"),
    AlertState.CLEARED: ("#2ca02c", "--")}


class ReportError(Exception):
    """A report that cannot be made (nothing decodable in the log)."""


@dataclass
class WheelTrace:
    """One wheel's samples and detector values over time (telemetry seconds, absolute)."""

    t_s: list[float] = field(default_factory=list)
    current_a: list[float] = field(default_factory=list)
    speed_rad_s: list[float] = field(default_factory=list)
    voltage_v: list[float] = field(default_factory=list)
    d_t_s: list[float] = field(default_factory=list)
    residual_v: list[float] = field(default_factory=list)
    residual_sigma_v: list[float] = field(default_factory=list)
    statistic: list[float] = field(default_factory=list)
    ratio: list[float] = field(default_factory=list)
    ratio_sigma: list[float] = field(default_factory=list)
    ratio_a: list[float] = field(default_factory=list)
    ratio_b: list[float] = field(default_factory=list)
    change_t_s: float | None = None  # the detector's latest estimated onset
    last_verdict: Any = None


@dataclass
class RunTrace:
    """What the pipeline saw over one run; filled by :meth:`__call__` as a pipeline observer."""

    rover_id: str
    wheels: dict[int, WheelTrace] = field(default_factory=lambda: {w: WheelTrace() for w in WHEELS})
    pose: list[tuple[float, float, float]] = field(default_factory=list)  # (t_s, x_m, y_m)
    alerts: list[AlertRecord] = field(default_factory=list)
    onsets: dict[int, float] = field(default_factory=dict)  # wheel -> estimated onset at confirm
    t0_s: float | None = None

    def __call__(self, event: PipelineEvent) -> None:
        t = event.t_s
        if self.t0_s is None:
            self.t0_s = t
        sample, v = event.sample, event.verdict
        if isinstance(sample, MotorSample):
            w = self.wheels[int(sample.wheel)]
            w.t_s.append(t)
            w.current_a.append(sample.current_a)
            w.speed_rad_s.append(sample.speed_rad_s)
            w.voltage_v.append(sample.voltage_v)
            if v is not None:
                w.d_t_s.append(t)
                w.residual_v.append(v.residual_v)
                w.residual_sigma_v.append(v.residual_sigma_v)
                w.statistic.append(v.statistic)
                w.ratio.append(_nan(v.ratio))
                w.ratio_sigma.append(_nan(getattr(v, "ratio_sigma", None)))
                w.ratio_a.append(_nan(getattr(v, "ratio_a", None)))
                w.ratio_b.append(_nan(getattr(v, "ratio_b", None)))
                if v.change_t_s is not None:
                    w.change_t_s = v.change_t_s
                w.last_verdict = v
        elif isinstance(sample, RoverPose):
            self.pose.append((t, sample.x_m, sample.y_m))
        for record in event.alerts:
            self.alerts.append(record)
            if (record.kind is AlertKind.SHORT_CIRCUIT and record.state is AlertState.CONFIRMED
                    and record.wheel is not None):
                onset = self.wheels[record.wheel].change_t_s
                if onset is not None:
                    self.onsets.setdefault(record.wheel, onset)

    def rel(self, t_s: float) -> float:
        """Seconds since the first frame."""
        return t_s - (self.t0_s or 0.0)


def _nan(value: float | None) -> float:
    return math.nan if value is None else float(value)


def collect(log: Path, rover_id: str = DEFAULT_ROVER_ID) -> tuple[RunTrace, Any]:
    """Replay ``log`` with a recorder attached; return the trace and the replay result."""
    from ground_station.cli_replay import replay

    trace = RunTrace(rover_id)
    result = replay(log, rover_id, observers=[trace])
    return trace, result


# --------------------------------------------------------------------------- figures


def _thin(*columns: Sequence[float]) -> list[Any]:
    import numpy as np

    arrays = [np.asarray(c, dtype=float) for c in columns]
    n = len(arrays[0]) if arrays else 0
    step = max(1, math.ceil(n / MAX_POINTS))
    return [a[::step] for a in arrays]


def _marks(ax: Any, trace: RunTrace, wheel: int | None, onset_s: float | None) -> None:
    """Alert lines (this wheel's and the rover's) and onset lines on one axis."""
    for r in trace.alerts:
        if r.wheel not in (wheel, None):
            continue
        color, style = _STATE_STYLE[r.state]
        if r.kind is not AlertKind.SHORT_CIRCUIT:
            color = "#7f7f7f"
        ax.axvline(trace.rel(r.t), color=color, linestyle=style, linewidth=1.2)
    if wheel is not None and wheel in trace.onsets:
        ax.axvline(trace.rel(trace.onsets[wheel]), color="black", linestyle="--", linewidth=1.0)
    if onset_s is not None:
        ax.axvline(onset_s, color="#1f77b4", linestyle=":", linewidth=1.5)


def _legend_handles(onset_s: float | None) -> list[Any]:
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], color=c, linestyle=s, label=f"alert {state.value}")
               for state, (c, s) in _STATE_STYLE.items()]
    handles.append(Line2D([], [], color="#7f7f7f", label="telemetry alert"))
    handles.append(Line2D([], [], color="black", linestyle="--", label="estimated onset"))
    if onset_s is not None:
        handles.append(Line2D([], [], color="#1f77b4", linestyle=":", label="known onset"))
    return handles


def _figure(trace: RunTrace, rows: int, title: str) -> tuple[Any, Any]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(rows, len(WHEELS), figsize=(16, 2.6 * rows + 1.6), sharex=True,
                             squeeze=False)
    fig.suptitle(title)
    ends = [wt.t_s[-1] for wt in trace.wheels.values() if wt.t_s]
    if ends:
        axes[0][0].set_xlim(0.0, max(trace.rel(max(ends)), 1e-3))  # shared: the whole run
    return fig, axes


def _save(fig: Any, path: Path, onset_s: float | None, extra: Sequence[Any] = ()) -> Path:
    import matplotlib.pyplot as plt

    handles = [*extra, *_legend_handles(onset_s)]
    fig.legend(handles=handles, loc="lower center", ncol=min(len(handles), 6), fontsize=9,
               frameon=False)
    fig.tight_layout(rect=(0, 0.06 * (1 + len(handles) // 7), 1, 0.97))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_telemetry(trace: RunTrace, path: Path, onset_s: float | None = None) -> Path:
    fig, axes = _figure(trace, 3, f"{trace.rover_id}: wheel telemetry")
    for col, w in enumerate(WHEELS):
        wt = trace.wheels[w]
        t, i, s, v = _thin([trace.rel(x) for x in wt.t_s], wt.current_a, wt.speed_rad_s,
                           wt.voltage_v)
        for row, (y, label) in enumerate(((i, "current (A)"), (s, "speed (rad/s)"),
                                          (v, "voltage (V)"))):
            ax = axes[row][col]
            ax.plot(t, y, linewidth=0.6, color="#1f77b4")
            _marks(ax, trace, w, onset_s)
            if col == 0:
                ax.set_ylabel(label)
            if row == 0:
                ax.set_title(f"wheel {w}")
        axes[2][col].set_xlabel("time (s)")
    return _save(fig, path, onset_s)


def plot_diagnosis(trace: RunTrace, path: Path, onset_s: float | None = None) -> Path:
    import numpy as np

    fig, axes = _figure(trace, 2, f"{trace.rover_id}: detector residual and statistic")
    for col, w in enumerate(WHEELS):
        wt = trace.wheels[w]
        t, r, sig, stat = _thin([trace.rel(x) for x in wt.d_t_s], wt.residual_v,
                                wt.residual_sigma_v, wt.statistic)
        ax = axes[0][col]
        ax.fill_between(t, r - 3 * sig, r + 3 * sig, color="#1f77b4", alpha=0.2, linewidth=0,
                        label="±3 sigma")
        ax.plot(t, r, linewidth=0.6, color="#1f77b4", label="residual")
        ax.axhline(0.0, color="black", linewidth=0.5)
        if np.isfinite(r).any():
            # scale to the residual itself: the band is wide while the baseline calibrates
            lo, hi = np.nanpercentile(r, [0.2, 99.8])
            pad = 0.3 * max(hi - lo, 0.05)
            ax.set_ylim(lo - pad, hi + pad)
        _marks(ax, trace, w, onset_s)
        ax.set_title(f"wheel {w}")
        ax = axes[1][col]
        ax.plot(t, stat, linewidth=0.8, color="#9467bd")
        ax.axhline(1.0, color="#d62728", linewidth=0.8, linestyle="--")
        if len(stat) and np.nanmax(stat) > 20:
            ax.set_yscale("symlog", linthresh=1.0)
        _marks(ax, trace, w, onset_s)
        ax.set_xlabel("time (s)")
        if col == 0:
            axes[0][col].set_ylabel("residual (V)")
            ax.set_ylabel("statistic (threshold 1)")
    return _save(fig, path, onset_s)


def plot_delta(trace: RunTrace, path: Path, onset_s: float | None = None) -> Path:
    import numpy as np

    fig, axes = _figure(trace, 1, f"{trace.rover_id}: estimated shorted fraction delta")
    fig.set_size_inches(16, 5.0)
    for col, w in enumerate(WHEELS):
        wt = trace.wheels[w]
        t, d, sd, da, db = _thin([trace.rel(x) for x in wt.d_t_s], wt.ratio, wt.ratio_sigma,
                                 wt.ratio_a, wt.ratio_b)
        ax = axes[0][col]
        if np.isfinite(sd).any():
            ax.fill_between(t, np.clip(d - 1.96 * sd, 0, 1), np.clip(d + 1.96 * sd, 0, 1),
                            color="#d62728", alpha=0.2, linewidth=0)
        ax.plot(t, d, linewidth=2.5, color="#d62728", alpha=0.6)
        ax.plot(t, da, linewidth=0.8, color="#2ca02c")
        ax.plot(t, db, linewidth=0.8, color="#8c564b")
        _marks(ax, trace, w, onset_s)
        ax.set_ylim(0, 1)
        ax.set_title(f"wheel {w}" + ("" if np.isfinite(d).any() else " (no fault suspected)"))
        ax.set_xlabel("time (s)")
        if col == 0:
            ax.set_ylabel("delta")
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    extra: list[Any] = [Line2D([], [], color="#d62728", linewidth=2.5, alpha=0.6,
                    label="delta (chosen model)"),
             Line2D([], [], color="#2ca02c", label="delta if model A"),
             Line2D([], [], color="#8c564b", label="delta if model B")]
    if any(np.isfinite(trace.wheels[w].ratio_sigma).any() for w in WHEELS):
        extra.insert(1, Patch(color="#d62728", alpha=0.2, label="95 % band"))
    return _save(fig, path, onset_s, extra)


def plot_path(trace: RunTrace, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(figsize=(7, 7))
    if trace.pose:
        t, x, y = (np.asarray(c) for c in zip(*trace.pose))
        ax.plot(x, y, color="#1f77b4", linewidth=1.2, label="path")
        ax.plot(x[0], y[0], "o", color="black", label="start")
        for r in trace.alerts:
            k = max(0, int(np.searchsorted(t, r.t, side="right")) - 1)
            color, _ = _STATE_STYLE[r.state]
            if r.kind is not AlertKind.SHORT_CIRCUIT:
                color = "#7f7f7f"
            where = f"W{r.wheel}" if r.wheel else "rover"
            ax.plot(x[k], y[k], "X", color=color, markersize=10)
            ax.annotate(f"{where} {r.state.value}", (x[k], y[k]), textcoords="offset points",
                        xytext=(6, 6), fontsize=8, color=color)
        ax.set_aspect("equal", adjustable="datalim")
        ax.legend(loc="best", fontsize=9)
    else:
        ax.text(0.5, 0.5, "no RoverPose frames in this log", ha="center", transform=ax.transAxes)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{trace.rover_id}: path, alerts marked")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# --------------------------------------------------------------------------- summary


def summary_markdown(trace: RunTrace, result: Any, log: Path, figures: Sequence[str],
                     onset_s: float | None = None) -> str:
    """The run in a few lines of markdown (frames, alerts, final estimates, figures)."""
    counts = result.pipeline.counts
    ends = [wt.t_s[-1] for wt in trace.wheels.values() if wt.t_s]
    duration = trace.rel(max(ends)) if ends else 0.0
    lines = [f"# Run report: {log.name}", "",
             f"- rover `{trace.rover_id}`, {counts.frames} frames, {duration:.1f} s of telemetry, "
             f"{len(trace.pose)} pose frames",
             f"- {len(trace.alerts)} alert transitions"
             + ("" if onset_s is None else f"; known fault onset at {onset_s:.2f} s")]
    if result.damage:
        lines.append(f"- the log is damaged in {len(result.damage)} place(s), first at "
                     f"{result.damage[0].position}: {result.damage[0].error}")
    lines += ["", "## Alerts", ""]
    if trace.alerts:
        lines += ["| t (s) | alert | detail |", "|---|---|---|"]
        lines += [f"| {trace.rel(r.t):.3f} | {r.headline()} | {r.detail or '-'} |"
                  for r in trace.alerts]
    else:
        lines.append("None.")
    lines += ["", "## Wheels at the end", "",
              "| wheel | samples | status | residual (V) | statistic | R (ohm) | Ke (V s/rad) "
              "| model | delta | estimated onset (s) |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    for w in WHEELS:
        wt = trace.wheels[w]
        v = wt.last_verdict
        if v is None:
            lines.append(f"| {w} | {len(wt.t_s)} | - | - | - | - | - | - | - | - |")
            continue
        onset = trace.onsets.get(w)
        lines.append(
            f"| {w} | {len(wt.t_s)} | {v.status.value} | {v.residual_v:+.3f} | "
            f"{v.statistic:.2f} | {v.resistance_ohm:.3f} | {v.emf_constant_v_s_rad:.4f} | "
            f"{'-' if v.model is None else v.model.value} | "
            f"{'-' if v.ratio is None else format(v.ratio, '.2f')} | "
            f"{'-' if onset is None else format(trace.rel(onset), '.2f')} |")
    lines += ["", "## Figures", ""] + [f"![{name}]({name})" for name in figures] + [""]
    return "\n".join(lines)


def write_report(log: Path, out_dir: Path, rover_id: str = DEFAULT_ROVER_ID,
                 onset_s: float | None = None) -> tuple[list[Path], Any]:
    """Make every figure and ``summary.md`` in ``out_dir``; return the paths and the replay."""
    trace, result = collect(log, rover_id)
    if not any(wt.t_s for wt in trace.wheels.values()):
        detail = f" ({result.damage[0].error})" if result.damage else ""
        raise ReportError(f"{log}: no wheel telemetry decoded{detail}")
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [plot_telemetry(trace, out_dir / FIGURES[0], onset_s),
             plot_diagnosis(trace, out_dir / FIGURES[1], onset_s),
             plot_delta(trace, out_dir / FIGURES[2], onset_s),
             plot_path(trace, out_dir / FIGURES[3])]
    summary = out_dir / "summary.md"
    summary.write_text(summary_markdown(trace, result, log, FIGURES, onset_s), encoding="utf-8")
    return [*paths, summary], result


# --------------------------------------------------------------------------- CLI


def add_arguments(parser: argparse.ArgumentParser, verb: str) -> None:
    parser.add_argument("log", type=Path, help="recorded CAN log (python-can format)")
    parser.add_argument("--out", type=Path, required=True, metavar="DIR",
                        help="directory for the PNGs and summary.md")
    parser.add_argument("--rover", default=DEFAULT_ROVER_ID, help="rover id (default rover1)")
    parser.add_argument("--onset", type=float, default=None, metavar="S",
                        help="mark a known fault onset, seconds after the first frame")


def run(args: argparse.Namespace) -> int:
    check_rover_id(args.rover)
    if args.onset is not None and not math.isfinite(args.onset):
        raise ReportError(f"--onset must be a number of seconds, got {args.onset}")
    paths, result = write_report(args.log, args.out, args.rover, args.onset)
    for p in paths:
        print(p)
    if result.damage:
        first = result.damage[0]
        print(f"error: {args.log} is damaged in {len(result.damage)} place(s), first at "
              f"{first.position} ({first.error}); the report covers the good frames",
              file=sys.stderr)
        return 1
    return 0
