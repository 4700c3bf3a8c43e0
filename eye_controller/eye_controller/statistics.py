"""Batch statistics of executed saccades: the thesis's experiment (paper 001 §IV.C–E) as numbers.

Everything is computed from the **simulated** orientations and tensions of each run
with :mod:`eye_controller.oculometrics` (saccade detection, main-sequence fits,
Listing's plane); nothing here re-derives those. No rclpy.

The keys of :func:`batch_statistics` are those of ``eye-plan batch --json``:

- ``final_error_deg`` {median, max}: the rotation angle between the settled orientation
  and the target orientation (torsion included);
- ``slack_events``: samples, over all runs, with any cable below the minimum tension;
- ``listing_plane_sd_deg``: the SD of the settled orientations about their best-fit
  plane in rotation-vector space (Listing's plane), and ``listing_plane`` its
  orientation (normal, primary direction) for the free-torsion study, with 95 % bootstrap
  ``intervals`` of the SD and the primary position;
- ``max_trajectory_listing_dev_deg``: the largest distance of any sample of any
  trajectory from that plane;
- ``main_sequence``: ``D = a·A + b`` and ``V = Vmax·(1 − e^(−A/C))`` over the detected saccades,
  with their 95 % bootstrap ``intervals`` (:func:`~eye_controller.oculometrics.main_sequence_intervals`);
- ``skewness_by_amplitude``: mean acceleration time / duration per amplitude bin, with both
  phases and the profile's half-amplitude fraction (:func:`~eye_controller.oculometrics.profile_shape`);
- ``plan_time_ms`` {median, p95}: planning latency, duration search included.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.spatial.transform import Rotation

from eye_controller.oculometrics import (Saccade, detect_saccades, fit_duration, fit_listing_plane, fit_peak_velocity,
                                         listing_plane_intervals, main_sequence_intervals, plane_deviation,
                                         profile_shape)

#: Amplitude bins (deg) for the skewness table.
SKEWNESS_BINS_DEG: tuple[float, ...] = (5.0, 10.0, 20.0, 30.0, 40.0)


@dataclass(frozen=True)
class SaccadeRun:
    """One executed saccade on the nonlinear plant: samples from the command onset through settling."""

    times_s: np.ndarray          # (K,)
    orientations: Rotation       # K samples, eye in head
    tensions_n: np.ndarray       # (K, 6)
    target: Rotation
    plan_time_s: float
    planned_duration_s: float
    min_tension_n: float         # the floor that counts as slack
    peak_spindle_speed_rad_s: float = float("nan")   # fastest spindle during the run
    speed_limited_fraction: float = float("nan")     # share of knot intervals at the planned speed limit

    @property
    def settled(self) -> Rotation:
        return self.orientations[-1]

    @property
    def final_error_rad(self) -> float:
        return float((self.target.inv() * self.settled).magnitude())

    @property
    def slack_samples(self) -> int:
        return int(np.count_nonzero(np.any(self.tensions_n < self.min_tension_n, axis=1)))

    def main_saccade(self) -> Saccade | None:
        """The largest saccade detected in the run (oculometrics' velocity criterion)."""
        return self._main_saccade

    @cached_property
    def _main_saccade(self) -> Saccade | None:
        saccades = detect_saccades(self.times_s, self.orientations)
        return max(saccades, key=lambda s: s.amplitude_rad) if saccades else None

    def peak_velocity_rad_s(self) -> float:
        saccade = self.main_saccade()
        return saccade.peak_velocity_rad_s if saccade else 0.0


def _percentiles(values, keys=("median", "p95")) -> dict[str, float]:
    values = np.asarray(values, dtype=float)
    quantile = {"median": 50.0, "p95": 95.0, "max": 100.0}
    return {key: float(np.percentile(values, quantile[key])) for key in keys}


def skewness_table(saccades: list[Saccade], bins_deg=SKEWNESS_BINS_DEG,
                   half_amplitude_fractions=None) -> list[dict]:
    """Per amplitude bin: the skewness (acceleration time / duration) mean and SD, the mean
    acceleration (onset to peak) and deceleration (peak to offset) times in ms, and the count;
    with ``half_amplitude_fractions`` (one per saccade) also their mean.

    The two phases say which one a longer saccade spends its extra time in: in humans the
    acceleration phase stays about the same and the deceleration phase lengthens (paper 001).
    The half-amplitude fraction says whether the profile is skewed at all where its top is flat.
    """
    amplitudes = np.rad2deg([s.amplitude_rad for s in saccades])
    skewness = np.array([s.skewness for s in saccades])
    acceleration_ms = 1e3 * np.array([s.acceleration_s for s in saccades])
    deceleration_ms = 1e3 * np.array([s.deceleration_s for s in saccades])
    if half_amplitude_fractions is not None:
        half_amplitude_fractions = np.asarray(half_amplitude_fractions, dtype=float)
    table = []
    for low, high in zip(bins_deg[:-1], bins_deg[1:]):
        inside = (amplitudes >= low) & (amplitudes < high if high != bins_deg[-1] else amplitudes <= high + 1.0)
        if inside.any():
            table.append({"amplitude_deg": [low, high], "skewness_mean": float(skewness[inside].mean()),
                          "skewness_sd": float(skewness[inside].std()),
                          "acceleration_ms_mean": float(acceleration_ms[inside].mean()),
                          "deceleration_ms_mean": float(deceleration_ms[inside].mean()),
                          "count": int(inside.sum())})
            if half_amplitude_fractions is not None:
                table[-1]["half_amplitude_fraction_mean"] = float(half_amplitude_fractions[inside].mean())
    return table


def batch_statistics(runs: list[SaccadeRun]) -> dict:
    """The ``eye-plan batch`` statistics (module doc) from executed runs (at least three)."""
    if len(runs) < 3:
        raise ValueError("batch statistics need at least three executed saccades")
    errors = np.rad2deg([run.final_error_rad for run in runs])
    finals = Rotation.concatenate([run.settled for run in runs])
    listing = fit_listing_plane(finals)
    deviation = max(float(np.max(plane_deviation(run.orientations, listing.plane))) for run in runs)
    detected = [(run, s) for run, s in ((run, run.main_saccade()) for run in runs) if s is not None]
    saccades = [s for _, s in detected]
    half_fractions = [profile_shape(run.times_s, run.orientations, s)["half_amplitude_fraction"] for run, s in detected]
    amplitudes = np.array([s.amplitude_rad for s in saccades])
    durations = np.array([s.duration_s for s in saccades])
    peaks = np.array([s.peak_velocity_rad_s for s in saccades])
    duration, velocity = fit_duration(amplitudes, durations), fit_peak_velocity(amplitudes, peaks)
    duration_fit, velocity_fit = duration.as_dict(), velocity.as_dict()
    return {
        "final_error_deg": {"median": float(np.median(errors)), "max": float(np.max(errors))},
        "slack_events": int(sum(run.slack_samples for run in runs)),
        "listing_plane_sd_deg": float(np.rad2deg(listing.sd_rad)),
        "listing_plane": {**listing.as_dict(), "intervals": listing_plane_intervals(finals)},
        "max_trajectory_listing_dev_deg": float(np.rad2deg(deviation)),
        "main_sequence": {
            "duration_slope_ms_per_deg": duration_fit["duration_slope_ms_per_deg"],
            "duration_intercept_ms": duration_fit["duration_intercept_ms"],
            "duration_r2": duration_fit["duration_r2"],
            "vmax_dps": velocity_fit["vmax_dps"],
            "amp_constant_deg": velocity_fit["amp_constant_deg"],
            "velocity_r2": velocity_fit["velocity_r2"],
            "count": len(saccades),
            "intervals": main_sequence_intervals(amplitudes, durations, peaks),
        },
        "skewness_by_amplitude": skewness_table(saccades, half_amplitude_fractions=half_fractions),
        "plan_time_ms": _percentiles(1e3 * np.array([run.plan_time_s for run in runs])),
        "min_tension_n": float(min(np.min(run.tensions_n) for run in runs)),
        "motor_speed": {
            "peak_spindle_rad_s": _percentiles([run.peak_spindle_speed_rad_s for run in runs], ("median", "max")),
            "speed_limited_interval_fraction": _percentiles([run.speed_limited_fraction for run in runs],
                                                            ("median", "p95")),
        },
        "count": len(runs),
    }
