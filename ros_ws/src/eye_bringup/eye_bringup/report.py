"""Writes an analysis :class:`~eye_bringup.analysis.Report` as ``report.json``, PNG figures and ``report.html``.

Figures are built as :class:`matplotlib.figure.Figure` objects and saved directly (no pyplot,
no global backend, no display needed). Only sections with data get a figure; absent sections
appear in the HTML with their reason.
"""

from __future__ import annotations

import html
import json
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from eye_bringup.analysis import HUMAN_REFERENCE, Report, summary_lines


def _figure(figsize: tuple[float, float], columns: int = 1):
    """A figure of ``figsize`` inches with ``columns`` axes side by side: ``(figure, axes)``."""
    figure = Figure(figsize=figsize)
    return figure, figure.subplots(1, columns)


def _save(figure: Figure, path: Path) -> None:
    figure.tight_layout()
    figure.savefig(path, dpi=100)


def _speed_figure(path: Path, times, speed, saccades) -> None:
    fig, ax = _figure((9, 3))
    t0 = times[0]
    ax.plot(times - t0, np.rad2deg(speed), lw=0.8, color="k")
    for s in saccades:
        ax.axvspan(s.onset_s - t0, s.offset_s - t0, color="tab:orange", alpha=0.3, lw=0)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("angular speed (deg/s)")
    ax.set_title(f"eye speed and {len(saccades)} detected saccades (shaded)")
    _save(fig, path)


def _main_sequence_figure(path: Path, amplitude, duration, peak, duration_fit, velocity_fit) -> None:
    a_deg = np.rad2deg(amplitude)
    grid = np.linspace(0.0, max(60.0, a_deg.max() * 1.1), 200)
    grid_rad = np.deg2rad(grid)
    fig, (left, right) = _figure((10, 4), 2)
    left.plot(a_deg, 1e3 * duration, "o", ms=4, label="robot")
    left.plot(grid, 1e3 * duration_fit.predict(grid_rad), "-", label=f"fit (R² {duration_fit.r2:.3f})")
    low = HUMAN_REFERENCE["duration_ms_per_deg"][0] * grid + HUMAN_REFERENCE["duration_intercept_ms"][0]
    high = HUMAN_REFERENCE["duration_ms_per_deg"][1] * grid + HUMAN_REFERENCE["duration_intercept_ms"][1]
    left.fill_between(grid, low, high, color="tab:green", alpha=0.2, label="human 2–3 ms/° + 20–30 ms")
    left.set_xlabel("amplitude (deg)")
    left.set_ylabel("duration (ms)")
    left.legend(fontsize=8)
    right.plot(a_deg, np.rad2deg(peak), "o", ms=4, label="robot")
    right.plot(grid, np.rad2deg(velocity_fit.predict(grid_rad)), "-", label="fit V = Vmax(1 − e^(−A/C))")
    saturation = HUMAN_REFERENCE["peak_velocity_saturation_dps"]
    right.axhspan(saturation["mean"] - saturation["sd"], saturation["mean"] + saturation["sd"], color="tab:green",
                  alpha=0.2, label="human saturation 502 ± 32 °/s")
    for axis, marker in (("horizontal", "s"), ("vertical", "^")):
        points = HUMAN_REFERENCE["normative_peak_velocity_dps"][axis]
        right.plot([float(k) for k in points], list(points.values()), marker, color="tab:green", label=f"human {axis}")
    right.set_xlabel("amplitude (deg)")
    right.set_ylabel("peak velocity (deg/s)")
    right.legend(fontsize=8)
    fig.suptitle("main sequence")
    _save(fig, path)


def _listing_figure(path: Path, ends, trajectory, fit) -> None:
    fig, (front, side) = _figure((10, 4), 2)
    ends_deg, traj_deg = np.rad2deg(ends), np.rad2deg(trajectory)
    front.plot(traj_deg[:, 1], traj_deg[:, 2], ".", ms=1, color="0.6", label="in flight")
    front.plot(ends_deg[:, 1], ends_deg[:, 2], "o", ms=3, label="saccade ends")
    front.set_xlabel("rotation vector y (deg)")
    front.set_ylabel("rotation vector z (deg)")
    front.set_title("frontal view")
    front.legend(fontsize=8)
    front.set_aspect("equal", adjustable="datalim")
    distance_traj = np.rad2deg(trajectory @ fit.plane.normal - fit.plane.offset_rad)
    distance_ends = np.rad2deg(ends @ fit.plane.normal - fit.plane.offset_rad)
    side.plot(traj_deg[:, 2], distance_traj, ".", ms=1, color="0.6")
    side.plot(ends_deg[:, 2], distance_ends, "o", ms=3)
    side.axhline(0.0, color="k", lw=0.8)
    side.set_xlabel("rotation vector z (deg)")
    side.set_ylabel("distance from plane (deg)")
    side.set_title(f"side view: SD {np.rad2deg(fit.sd_rad):.3f}°")
    _save(fig, path)


def _torsion_figure(path: Path, t_truth, truth, estimates, cycles) -> None:
    fig, ax = _figure((9, 3.5))
    t0 = t_truth[0]
    ax.plot(t_truth - t0, np.rad2deg(truth), lw=1.0, label="plant truth")
    for topic, times, torsion in estimates:  # relative estimates shifted onto the truth's reference
        ax.plot(times - t0, np.rad2deg(torsion), ".", ms=2, label=topic)
    for c in cycles:
        ax.axvline(c["time_s"] - t0, color="0.7", lw=0.6)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("torsion (deg)")
    ax.set_title(f"torsion; {len(cycles)} motor cycles (vertical lines)")
    ax.legend(fontsize=8)
    _save(fig, path)


def _tension_figure(path: Path, times, names, tension, minimum) -> None:
    fig, ax = _figure((9, 3.5))
    for i, name in enumerate(names):
        ax.plot(times - times[0], tension[:, i], lw=0.8, label=name)
    ax.axhline(minimum, color="r", ls="--", lw=1.0, label=f"minimum {minimum:g} N")
    slack = np.any(tension < minimum, axis=1)
    if slack.any():
        ax.plot(times[slack] - times[0], np.full(slack.sum(), minimum), "rx", ms=4, label="slack")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("cable tension (N)")
    ax.legend(fontsize=7, ncol=4)
    _save(fig, path)


def _error_figure(path: Path, times, errors, labels, ylabel, title) -> None:
    fig, ax = _figure((9, 3))
    for i, label in enumerate(labels):
        ax.plot(times - times[0], np.rad2deg(errors[:, i]), lw=0.8, label=label)
    ax.set_xlabel("time (s)")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=7, ncol=6)
    _save(fig, path)


def _tracking_figure(path: Path, times, names, errors) -> None:
    _error_figure(path, times, errors, names, "position error (deg)", "motor command tracking")


def _twin_figure(path: Path, times, error) -> None:
    _error_figure(path, times, error[:, None], ["twin − measured"], "angle (deg)", "twin prediction error")


def _moving_head_figure(path: Path, series: dict) -> None:
    figure = Figure(figsize=(9, 5.5))
    errors_axis, yaw_axis = figure.subplots(2, 1)
    start = min(values[0][0] for values in series.values())
    for name in ("fused", "vision"):
        if name in series:
            times, error = series[name]
            errors_axis.plot(times - start, error, lw=0.8, marker="." if name == "vision" else None, label=name)
    errors_axis.set_ylabel("error vs plant (deg)")
    errors_axis.set_title("eye orientation in the head: estimates against the plant's truth")
    errors_axis.legend(fontsize=8)
    if "yaw" in series:
        times, head, eye = series["yaw"]
        yaw_axis.plot(times - start, head, lw=0.9, label="head in the world")
        yaw_axis.plot(times - start, -eye, lw=0.9, label="− eye in the head (on the head's for a perfect VOR)")
        yaw_axis.legend(fontsize=8)
    yaw_axis.set_xlabel("time (s)")
    yaw_axis.set_ylabel("yaw (deg)")
    _save(figure, path)


def _closed_loop_figure(path: Path, rows) -> None:
    figure, axis = _figure((8, 3.5))
    for phase in dict.fromkeys(row["phase"] for row in rows):
        inside = [(k, row) for k, row in enumerate(rows, 1) if row["phase"] == phase]
        line, = axis.plot([k for k, _ in inside], [row["primary_miss_deg"] for _, row in inside], "o-", label=
                          f"{phase}: primary")
        axis.plot([k for k, _ in inside], [row["final_miss_deg"] for _, row in inside], "x", color=line.get_color(),
                  label=f"{phase}: after correction")
    axis.axhline(rows[-1]["threshold_deg"], color="grey", linestyle=":", label="correction threshold")
    axis.set_xlabel("trial")
    axis.set_ylabel("miss, deg")
    axis.set_yscale("log")
    axis.set_title("Landing error per trial: primary saccade and after at most one corrective saccade")
    axis.legend(fontsize=7)
    _save(figure, path)


#: The figure of each plot in :attr:`Report.plots`, drawn into ``<name>.png``.
_FIGURES = {"speed": _speed_figure, "main_sequence": _main_sequence_figure, "listing": _listing_figure,
            "torsion": _torsion_figure, "tension": _tension_figure, "tracking": _tracking_figure,
            "twin": _twin_figure, "moving_head": _moving_head_figure, "closed_loop": _closed_loop_figure}


def _figures(report: Report, out: Path) -> dict[str, str]:
    written = {}
    for name, draw in _FIGURES.items():
        if name in report.plots:
            written[name] = f"{name}.png"
            draw(out / written[name], *report.plots[name])
    return written


_TITLES = {"bag": "Bag", "saccades": "Saccades", "main_sequence": "Main sequence", "listing": "Listing's plane",
           "final_error": "Final error", "torsion": "Torsion: plant truth vs vision",
           "tension": "Tension and slack", "tracking": "Command tracking", "twin": "Digital twin",
           "moving_head": "Moving head: fused orientation and VOR",
           "closed_loop": "Closed loop: corrective saccades and adaptation, phase by phase",
           "timing": "Timing"}
_SECTION_FIGURES = {"saccades": "speed"}


def _html(report: Report, figures: dict[str, str]) -> str:
    parts = ["<!DOCTYPE html><html><head><meta charset='utf-8'><title>eye run report</title>",
             "<style>body{font-family:sans-serif;max-width:1000px;margin:auto}pre{background:#f4f4f4;"
             "padding:6px;overflow-x:auto;font-size:11px;max-height:240px}.absent{color:#a00}"
             ".banner{background:#c00;color:#fff;padding:10px;font-weight:bold}.invalid{color:#c00;font-weight:bold}"
             "</style></head><body>", f"<h1>Run report</h1><p>{html.escape(report.bag)}</p>"]
    misses = report.sections.get("timing", {}).get("deadline_misses")
    if misses:
        parts.append("<div class='banner'>Deadline misses in this real-time run: "
                     + html.escape("; ".join(misses)) + ". The figures marked below depend on timing and are not "
                     "trustworthy (durations, transients, slack); final errors may stand.</div>")
    parts.append("<h2>Summary</h2><ul>")
    parts += [f"<li>{html.escape(line)}</li>" for line in summary_lines(report.sections)]
    parts.append("</ul>")
    for name, section in report.sections.items():
        parts.append(f"<h2>{_TITLES.get(name, name)}</h2>")
        if section.get("status") == "absent":
            parts.append(f"<p class='absent'>absent: {html.escape(section['reason'])}</p>")
            continue
        if section.get("timing_invalid"):
            parts.append(f"<p class='invalid'>not trustworthy: {html.escape(section['timing_invalid'])}</p>")
        figure = figures.get(_SECTION_FIGURES.get(name, name))
        if figure:
            parts.append(f"<img src='{figure}' alt='{name}' style='max-width:100%'>")
        shown = {k: v for k, v in section.items() if k not in ("items", "events", "human_reference", "custom_data")}
        parts.append(f"<pre>{html.escape(json.dumps(jsonable(shown), indent=1))}</pre>")
    parts.append("</body></html>")
    return "\n".join(parts)


def jsonable(value):
    """``value`` with numpy scalars as Python numbers and NaN/inf as None (JSON has no NaN)."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return float(value) if np.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def write_report(report: Report, out_dir: str | Path) -> dict[str, Path]:
    """Write ``report.json``, the figures and ``report.html`` into ``out_dir``; returns their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    figures = _figures(report, out)
    document = jsonable({"summary": summary_lines(report.sections), **report.sections, "figures": figures})
    (out / "report.json").write_text(json.dumps(document, indent=1, allow_nan=False))
    (out / "report.html").write_text(_html(report, figures))
    return {"json": out / "report.json", "html": out / "report.html", **{k: out / v for k, v in figures.items()}}
