"""Analysis of a recorded run (rosbags only, no rclpy): the numbers behind ``eye-analyze``.

Every section reads its topics from the bag and is reported as
``{"status": "absent", "reason": ...}`` when they are missing or too short,
never estimated from something else. Times are the messages' header stamps
(the bag's reception time when a stamp is zero), in s.

Sections:
- ``saccades``: :func:`eye_controller.oculometrics.detect_saccades` on the plant's
  orientation (``/eye/orientation``), with its two velocity thresholds reported.
- Targets (``/eye/target``) split the run into trials, each from its target to the
  next, or to a second plan for the motors after it (someone else's: :func:`trials`); the
  numbers then follow ``eye-plan batch`` (:mod:`eye_controller.statistics`)
  so that a graph run and the batch agree: one saccade per trial (the largest),
  the settled orientation per trial (its last sample).
- ``main_sequence``: D = a·A + b and V = Vmax·(1 − e^(−A/C)) fits of those saccades
  (every detected one without targets), skewness by amplitude, and the human
  reference figures beside them (``../shared/reference/oculomotor.md``, relative to the repository).
- ``listing``: Listing's plane fitted to the settled orientations (the saccade end
  orientations without targets): SD, primary position, and the largest deviation
  of the trajectories' samples from it.
- ``final_error``: the settled orientation of each trial vs its target (rotation angle).
- ``torsion``: torsion (about the line of sight, relative to Listing's law,
  :func:`eye_description.frames.torsion_from_listing`) of the plant's truth vs each
  vision estimate present: the painted line's ``/eye/vision/torsion`` (paper 000's
  β = α − α0, relative to the estimator's first frame, so compared with the truth's
  change since the first recorded frame) and ``/eye/vision/orientation`` (absolute),
  over the run and at the end of each motor cycle. A motor cycle ends each time
  the motor positions (``/eye/motor_states``) come back within ``cycle_tolerance``
  (rad, on every motor) of their first sample after having left it by more than
  ``cycle_excursion``.
- ``bag``: the bag's profile and its ``custom_data``; ``pulleys`` is the plant's rectus cable routing
  (``custom_data`` ``pulleys``, written by the recorder's ``metadata``, else the simulated plant's
  own ``/diagnostics`` value; "none", paper 003's robot, when the bag says neither).
- ``tension``: cable tensions (``/eye/cable_tensions`` effort, N) against the minimum
  tension (argument, else the bag's ``custom_data`` ``min_tension_n``, else 0 N:
  slack as a pull-only cable's zero tension); slack samples and slack events
  (contiguous runs of samples with any cable below the minimum).
- ``tracking``: motor position error of ``/eye/motor_states`` against the commands
  (``/eye/motor_commands`` held until the next, or ``/eye/motor_trajectory``
  interpolated linearly, a newer trajectory replacing the rest of an older one).
- ``twin``: hardware profile's digital twin: angle between the twin's predicted
  orientation and the measured one, at the measured samples.
- ``moving_head`` (issue 13; the sim_head profile): the fused orientation's (``/eye/fused/orientation``)
  and vision's errors against the plant's truth at their own stamps (RMS, max), and the VOR: from
  the head's first turn of 0.1° on, the head's yaw (``/head/orientation``) and the eye's yaw in the
  head fitted as sinusoids at the head's dominant frequency, gain ``|eye| / |head|`` and phase
  against the perfect reflex's ``−head`` (+: the eye leads), and the line of sight's drift in the
  world; its figure draws the errors and both yaws.
- ``closed_loop`` (issue 11): the planner's landings (``/eye/planner/status`` values with ``saccade``
  ``landing``, :mod:`eye_controller.saccade_planner_node`), trial by trial: the primary saccade's miss,
  the final one (after at most one corrective saccade), the decision, and the **phase** the trial ran in,
  from the planner's own values: ``before`` (correction and adaptation off), ``correction`` (correction
  only), ``adaptation`` (adaptation on, with or without correction), each ``after calibration`` when the
  planner's ``model`` is a calibration file. Per phase: trials, primary and final miss median and max,
  the share of finals within the correction threshold, corrective saccades and the adaptation's updates;
  its figure draws each trial's primary and final miss, phase beside phase.
- ``timing``: how the run kept time, from the nodes' ``/diagnostics`` in the bag. A
  **lockstep** run (the sim profile) is on simulated time: its figures do not depend on the
  host, and the section gives the real-time factor reached and any plan that reached the driver
  late (a lockstep violation). A **real-time** run lists every periodic activity whose
  achieved rate fell below its WARN threshold (:mod:`eye_description.rate_monitor`), with how
  far and for how long, and the plant's input gaps and skipped time, over the experiment (from
  :data:`TIMING_LEAD_S` before its first command). Any of them is a **deadline miss**: the
  report gets a red banner, and the sections whose figures depend on timing (``saccades``,
  ``main_sequence``, ``listing``'s trajectory deviation, ``tension``) are marked
  ``timing_invalid``; final errors may stand.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from eye_bringup.bag import BagReader
from eye_controller import oculometrics as om
from eye_controller.statistics import skewness_table
from eye_description.frames import gaze_direction, torsion_from_listing
from eye_description.rate_monitor import parse_rate_values

#: Gaze eccentricity (rad) within which the painted line's slope is the torsion: at oblique gaze
#: the line also tilts by perspective (0.28 deg at 5 deg horizontal and 5 deg vertical, eye_vision.line).
LINE_VALID_ECCENTRICITY_RAD = float(np.deg2rad(2.0))

#: Human reference figures shown next to the robot's (oculomotor.md).
HUMAN_REFERENCE = {
    "duration_ms_per_deg": [2.0, 3.0],
    "duration_intercept_ms": [20.0, 30.0],
    "duration_typical": {"slope_ms_per_deg": 2.2, "intercept_ms": 21.0, "source": "Carpenter (1988)"},
    "peak_velocity_saturation_dps": {"mean": 502.0, "sd": 32.0, "amplitude_deg": ">= 40",
                                     "source": "Collewijn, Erkelens & Steinman, J Physiol 404 (1988)"},
    "skewness": {"small_le_10deg": 0.45, "large_ge_50deg": 0.20, "source": "Collewijn et al. (1988)"},
    "normative_peak_velocity_dps": {"horizontal": {"5": 213, "15": 352, "30": 455},
                                    "vertical": {"5": 208, "10": 303, "20": 391}, "source": "PMC6143243"},
    "listing_plane_sd_deg_primates": [0.6, 1.2],
    "thesis": {"listing_plane_sd_deg": 1.17, "max_final_error_deg": 7.0, "max_trajectory_listing_dev_deg": 4.9,
               "peak_velocity_saturation_dps": 400.0, "source": "paper 001"},
}


#: The simulated plant's /diagnostics status name (eye_plant_sim.plant_sim_node).
PLANT_STATUS = "plant_sim"

#: Diagnostics from this long before a run's first command (target or motor plan) count towards its timing, s.
TIMING_LEAD_S = 1.0
#: The sections whose figures depend on the run's timing (durations, transients, slack).
TIMING_DEPENDENT = ("saccades", "main_sequence", "listing", "tension")


@dataclass(frozen=True)
class Options:
    """Analysis settings (thresholds in SI: rad/s, rad, N, s)."""

    orientation_topic: str = "/eye/orientation"
    vision_orientation_topic: str = "/eye/vision/orientation"
    vision_torsion_topic: str = "/eye/vision/torsion"
    motor_states_topic: str = "/eye/motor_states"
    motor_commands_topic: str = "/eye/motor_commands"
    motor_trajectory_topic: str = "/eye/motor_trajectory"
    tensions_topic: str = "/eye/cable_tensions"
    twin_topic: str = "/eye/twin/orientation"
    twin_measured_topic: str = "/eye/vision/orientation"
    head_orientation_topic: str = "/head/orientation"
    fused_orientation_topic: str = "/eye/fused/orientation"
    target_topic: str = "/eye/target"
    planner_status_topic: str = "/eye/planner/status"
    diagnostics_topic: str = "/diagnostics"
    detection_threshold: float = om.DEFAULT_DETECTION_THRESHOLD
    boundary_threshold: float = om.DEFAULT_BOUNDARY_THRESHOLD
    min_tension: float | None = None
    cycle_excursion: float = 0.05
    cycle_tolerance: float = 0.005
    vision_match_s: float = 0.05


def absent(reason: str) -> dict:
    return {"status": "absent", "reason": reason}


@dataclass
class Samples:
    """Decoded messages of one topic: times (s, increasing) and the messages."""

    msgtype: str
    times: np.ndarray
    messages: list
    dropped_unordered: int = 0


def _stamp_s(message, bag_ns: int) -> float:
    header = getattr(message, "header", None)
    if header is not None and (header.stamp.sec or header.stamp.nanosec):
        return header.stamp.sec + 1e-9 * header.stamp.nanosec
    return 1e-9 * bag_ns


def load(reader: BagReader, topics: Iterable[str]) -> dict[str, Samples]:
    """Decode ``topics`` (those present) into time-ordered samples; repeated or backward stamps are dropped."""
    present = reader.topics
    wanted = [t for t in set(topics) if t in present]
    raw: dict[str, list] = {t: [] for t in wanted}
    for message in reader.messages(wanted):
        decoded = reader.deserialize(message)
        raw[message.topic].append((_stamp_s(decoded, message.timestamp_ns), decoded))
    samples = {}
    for topic, items in raw.items():
        items.sort(key=lambda item: item[0])
        times, messages, dropped, last = [], [], 0, -np.inf
        for t, m in items:
            if t <= last:
                dropped += 1
                continue
            times.append(t)
            messages.append(m)
            last = t
        samples[topic] = Samples(present[topic].msgtype, np.array(times), messages, dropped)
    return samples


def orientations(samples: Samples) -> Rotation:
    q = np.array([[m.quaternion.x, m.quaternion.y, m.quaternion.z, m.quaternion.w] for m in samples.messages])
    return Rotation.from_quat(q)


def joint_matrix(samples: Samples, field_name: str) -> tuple[list[str], np.ndarray]:
    """Names and an ``(N, k)`` array of one JointState field, columns in the first message's name order."""
    names = list(samples.messages[0].name)
    rows = []
    for m in samples.messages:
        values = dict(zip(m.name, getattr(m, field_name)))
        rows.append([values.get(n, np.nan) for n in names])
    return names, np.array(rows, dtype=float)


@dataclass
class Report:
    """The analysis result: ``sections`` (JSON-able) and the data the figures draw."""

    bag: str
    sections: dict = field(default_factory=dict)
    plots: dict = field(default_factory=dict)


def analyze(bag_path: str | Path, options: Options = Options()) -> Report:
    """Analyse the bag at ``bag_path`` (see module doc)."""
    with BagReader(bag_path) as reader:
        custom = reader.custom_data
        topics = reader.topics
        data = load(reader, [options.orientation_topic, options.vision_orientation_topic,
                             options.vision_torsion_topic, options.motor_states_topic, options.motor_commands_topic,
                             options.motor_trajectory_topic, options.tensions_topic, options.twin_topic,
                             options.twin_measured_topic, options.target_topic, options.head_orientation_topic,
                             options.fused_orientation_topic, options.planner_status_topic])
        diagnostics = [reader.deserialize(m) for m in reader.messages([options.diagnostics_topic])] \
            if options.diagnostics_topic in topics else []
    report = Report(str(bag_path))
    report.sections["bag"] = {"path": str(bag_path), "profile": custom.get("profile", "unknown"),
                              "pulleys": custom.get("pulleys") or _plant_value(diagnostics, "pulleys") or "none",
                              "custom_data": custom,
                              "topics": {t: {"type": i.msgtype, "count": i.count} for t, i in sorted(topics.items())}}
    saccades = _saccades(report, data, options)
    runs = trials(data, options)
    times = data[options.orientation_topic].times if options.orientation_topic in data else np.zeros(0)
    _main_sequence(report, main_saccades(saccades, runs, times), per_target=bool(runs),
                   samples=data.get(options.orientation_topic))
    _listing(report, data, saccades, runs, options)
    _final_error(report, data, runs, options)
    _torsion(report, data, options)
    _tension(report, data, options, custom)
    _tracking(report, data, options)
    _twin(report, data, options, custom)
    _moving_head(report, data, options)
    _closed_loop(report, data, options)
    _timing(report, diagnostics, _first_command_s(data, options))
    return report


def _saccades(report: Report, data: dict[str, Samples], options: Options) -> list[om.Saccade]:
    samples = data.get(options.orientation_topic)
    if samples is None or len(samples.times) < 3:
        report.sections["saccades"] = absent(f"no orientation series on {options.orientation_topic}")
        return []
    rotation = orientations(samples)
    found = om.detect_saccades(samples.times, rotation, detection_threshold=options.detection_threshold,
                               boundary_threshold=options.boundary_threshold)
    report.sections["saccades"] = {
        "status": "ok", "topic": options.orientation_topic, "count": len(found),
        "detection_threshold_dps": float(np.rad2deg(options.detection_threshold)),
        "boundary_threshold_dps": float(np.rad2deg(options.boundary_threshold)),
        "rule": "stretch with speed >= boundary threshold reaching the detection threshold; onset/offset at the "
                "boundary crossings (eye_controller.oculometrics)",
        "samples": len(samples.times), "unordered_samples_dropped": samples.dropped_unordered,
        "items": [s.as_dict() for s in found],
    }
    report.plots["speed"] = (samples.times, om.angular_speed(samples.times, rotation), found)
    return found


@dataclass
class Trial:
    """One target and the plant's response: the samples from the target until the next one (or the end)."""

    start_s: float
    target: Rotation
    samples: np.ndarray  # indices into the orientation series

    def settled(self, rotation: Rotation) -> Rotation:
        return rotation[int(self.samples[-1])]


def trials(data: dict[str, Samples], options: Options) -> list[Trial]:
    """Target intervals with at least one orientation sample (empty without targets or truth).

    A trial runs from its target to the next one, or to a second plan on the motor trajectory
    topic after it (the planner sends one per target: another plan is someone else's, e.g. the
    demo's closed motor path), whichever comes first; the planner's own corrective saccades
    (its statuses with ``saccade`` ``corrective``) belong to the trial.
    """
    targets, truth = data.get(options.target_topic), data.get(options.orientation_topic)
    if targets is None or truth is None or not targets.times.size or not truth.times.size:
        return []
    plans = data.get(options.motor_trajectory_topic)
    plan_times = plans.times if plans is not None else np.zeros(0)
    correctives = np.array([t for t, values in planner_values(data, options) if values.get("saccade") == "corrective"
                            and values.get("accepted") == "true"])
    ends = np.r_[targets.times[1:], np.inf]
    goals = orientations(targets)
    found = []
    for k, (start, end) in enumerate(zip(targets.times, ends)):
        later_plans = plan_times[(plan_times > start) & (plan_times < end)]
        own = 1 + int(np.count_nonzero((correctives > start) & (correctives < end)))
        if later_plans.size > own:
            end = later_plans[own]
        inside = np.flatnonzero((truth.times > start) & (truth.times < end))
        if inside.size:
            found.append(Trial(float(start), goals[k], inside))
    return found


def planner_values(data: dict[str, Samples], options: Options) -> list[tuple[float, dict[str, str]]]:
    """(time s, values) of each planner status in the bag (its reception time: statuses carry no stamp)."""
    statuses = data.get(options.planner_status_topic)
    if statuses is None:
        return []
    return [(float(t), {kv.key: kv.value for kv in m.values}) for t, m in zip(statuses.times, statuses.messages)]


def landing_phase(values: dict[str, str]) -> str:
    """The phase of a planner landing (``closed_loop`` in the module doc)."""
    phase = ("adaptation" if values.get("adaptation_enabled") == "true"
             else "correction" if values.get("correction_enabled") == "true" else "before")
    return phase if values.get("model", "nominal") == "nominal" else f"{phase}, after calibration"


def _closed_loop(report: Report, data: dict[str, Samples], options: Options) -> None:
    landings = [values for _, values in planner_values(data, options) if values.get("saccade") == "landing"]
    if not landings:
        report.sections["closed_loop"] = absent(f"no landings in the planner's statuses on "
                                                f"{options.planner_status_topic}")
        return
    trials: dict[int, dict] = {}
    for values in landings:
        trial = trials.setdefault(int(values["trial"]), {"trial": int(values["trial"]), "phase": landing_phase(values),
                                                          "corrected": False})
        miss = float(values["miss_deg"])
        if values["after"] == "primary":
            trial.update(primary_miss_deg=miss, primary_decision=values["decision"])
        else:
            trial["corrected"] = True
        trial.update(final_miss_deg=miss, decision=values["decision"],
                     threshold_deg=float(values["correction_threshold_deg"]),
                     adaptation_updates=int(values["adaptation_updates"]))
    rows = [t for t in trials.values() if "primary_miss_deg" in t]
    phases: dict[str, dict] = {}
    updates_before = 0
    for name in dict.fromkeys(t["phase"] for t in rows):
        inside = [t for t in rows if t["phase"] == name]
        primary = np.array([t["primary_miss_deg"] for t in inside])
        final = np.array([t["final_miss_deg"] for t in inside])
        phases[name] = {"trials": len(inside),
                        "primary_miss_deg": {"median": float(np.median(primary)), "max": float(primary.max())},
                        "final_miss_deg": {"median": float(np.median(final)), "max": float(final.max())},
                        "within_threshold_fraction": float(np.mean(final <= np.array([t["threshold_deg"]
                                                                                      for t in inside]) + 1e-9)),
                        "corrective_saccades": sum(t["corrected"] for t in inside),
                        "faults": sum(t["decision"] in ("fault", "unsettled", "not_held") for t in inside),
                        "adaptation_updates": inside[-1]["adaptation_updates"] - updates_before,
                        "primary_miss_per_trial_deg": primary.tolist()}
        updates_before = inside[-1]["adaptation_updates"]
    report.sections["closed_loop"] = {"status": "ok", "topic": options.planner_status_topic, "trials": len(rows),
                                      "phases": phases, "items": rows}
    report.plots["closed_loop"] = (rows,)


def main_saccades(saccades: list[om.Saccade], runs: list[Trial], times: np.ndarray) -> list[om.Saccade]:
    """The largest saccade of each trial (as ``eye-plan batch`` takes each run's), or all without targets."""
    if not runs:
        return saccades
    chosen = []
    for run in runs:
        first, last = times[run.samples[0]], times[run.samples[-1]]
        inside = [s for s in saccades if first <= s.onset_s <= last]
        if inside:
            chosen.append(max(inside, key=lambda s: s.amplitude_rad))
    return chosen


def _main_sequence(report: Report, saccades: list[om.Saccade], per_target: bool, samples: Samples | None) -> None:
    if len(saccades) < 3:
        report.sections["main_sequence"] = absent(f"{len(saccades)} saccades; the fits need at least 3")
        return
    amplitude = np.array([s.amplitude_rad for s in saccades])
    duration = np.array([s.duration_s for s in saccades])
    peak = np.array([s.peak_velocity_rad_s for s in saccades])
    section = {"status": "ok", "count": len(saccades),
               "saccades_used": "the largest of each target (as eye-plan batch)" if per_target
               else "every detected saccade (no targets recorded)", "human_reference": HUMAN_REFERENCE}
    if np.ptp(amplitude) > 0:
        duration_fit = om.fit_duration(amplitude, duration)
        section.update(duration_fit.as_dict())
        velocity_fit = om.fit_peak_velocity(amplitude, peak)
        section.update(velocity_fit.as_dict())
        section["count"] = len(saccades)
        section["intervals"] = om.main_sequence_intervals(amplitude, duration, peak)
        report.plots["main_sequence"] = (amplitude, duration, peak, duration_fit, velocity_fit)
    else:
        section["fits"] = "absent: all amplitudes equal"
    rotation = orientations(samples)            # a detected saccade always has a sample inside it
    half_fractions = [om.profile_shape(samples.times, rotation, s)["half_amplitude_fraction"] for s in saccades]
    section["skewness_by_amplitude"] = skewness_table(saccades, half_amplitude_fractions=half_fractions)
    report.sections["main_sequence"] = section


def _listing(report: Report, data: dict[str, Samples], saccades: list[om.Saccade], runs: list[Trial],
             options: Options) -> None:
    """Listing's plane of the settled orientation per target (as eye-plan batch), else of the saccade ends."""
    samples = data.get(options.orientation_topic)
    if samples is None or not samples.times.size:
        report.sections["listing"] = absent(f"no orientation series on {options.orientation_topic}")
        return
    rotation = orientations(samples)
    if runs:
        finals = Rotation.concatenate([run.settled(rotation) for run in runs])
        trajectory = np.concatenate([run.samples for run in runs])
        fitted_to = "settled orientation per target (the last sample before the next target)"
    else:
        if not saccades:
            report.sections["listing"] = absent("no saccades and no targets to take orientations from")
            return
        finals = Rotation.concatenate([s.end for s in saccades])
        inside = np.zeros(len(samples.times), bool)
        for s in saccades:
            inside |= (samples.times >= s.onset_s) & (samples.times <= s.offset_s)
        trajectory = np.flatnonzero(inside)
        fitted_to = "saccade end orientations (no targets recorded)"
    if len(finals) < 3:
        report.sections["listing"] = absent(f"{len(finals)} orientations; the plane needs at least 3")
        return
    try:
        fit = om.fit_listing_plane(finals)
    except ValueError as exc:
        report.sections["listing"] = absent(str(exc))
        return
    deviation = om.plane_deviation(rotation[trajectory], fit.plane) if trajectory.size else np.zeros(0)
    report.sections["listing"] = {
        "status": "ok", "fitted_to": fitted_to, **fit.as_dict(), "intervals": om.listing_plane_intervals(finals),
        "max_trajectory_deviation_deg": float(np.rad2deg(deviation.max())) if deviation.size else None,
        "trajectory_samples": int(deviation.size)}
    report.plots["listing"] = (finals.as_rotvec(), rotation[trajectory].as_rotvec(), fit)


def _final_error(report: Report, data: dict[str, Samples], runs: list[Trial], options: Options) -> None:
    """Final error of each target: the settled orientation (just before the next target, or the end) vs it."""
    if not runs:
        targets = data.get(options.target_topic)
        report.sections["final_error"] = absent(f"no targets on {options.target_topic}" if targets is None
                                                else f"no plant orientation on {options.orientation_topic} "
                                                     "after any target")
        return
    rotation = orientations(data[options.orientation_topic])
    items = []
    for run in runs:
        final = run.settled(rotation)
        gaze = np.arccos(np.clip(gaze_direction(final) @ gaze_direction(run.target), -1.0, 1.0))
        items.append({"target_time_s": run.start_s,
                      "orientation_error_deg": float(np.rad2deg((run.target.inv() * final).magnitude())),
                      "gaze_error_deg": float(np.rad2deg(gaze))})
    error = np.array([i["orientation_error_deg"] for i in items])
    report.sections["final_error"] = {
        "status": "ok", "target_topic": options.target_topic, "targets": len(items),
        "rule": "orientation just before the next target (or at the end of the bag) vs the target",
        "orientation_error_deg": {"median": float(np.median(error)), "max": float(error.max())}, "items": items}


@dataclass
class TorsionEstimate:
    """A vision torsion series (rad) and how it is referenced."""

    topic: str
    times: np.ndarray
    torsion: np.ndarray
    relative: bool  # True: beta = alpha - alpha0, relative to its first sample (paper 000's line method)


def torsion_estimates(data: dict[str, Samples], options: Options) -> list[TorsionEstimate]:
    """The vision estimates present: the painted line's torsion first (paper 000), then the orientation's."""
    found = []
    scalar = data.get(options.vision_torsion_topic)
    if scalar is not None and scalar.times.size:
        first = scalar.messages[0]
        if hasattr(first, "data"):
            values = [float(m.data) for m in scalar.messages]
        elif hasattr(first, "position"):
            values = [float(m.position[0]) if len(m.position) else np.nan for m in scalar.messages]
        else:
            raise ValueError(f"{options.vision_torsion_topic}: unsupported type {scalar.msgtype}")
        found.append(TorsionEstimate(options.vision_torsion_topic, scalar.times, np.array(values), True))
    vision = data.get(options.vision_orientation_topic)
    if vision is not None and vision.times.size:
        found.append(TorsionEstimate(options.vision_orientation_topic, vision.times,
                                     torsion_from_listing(orientations(vision)), False))
    return found


def motor_cycle_ends(times: np.ndarray, positions: np.ndarray, excursion: float, tolerance: float) -> list[int]:
    """Sample indices where the motors come back to their first positions (module doc's cycle rule)."""
    distance = np.nanmax(np.abs(positions - positions[0]), axis=1)
    ends, away = [], False
    for k, d in enumerate(distance):
        if not away and d > excursion:
            away = True
        elif away and d < tolerance:
            ends.append(k)
            away = False
    return ends


def _error_stats(error_rad: np.ndarray) -> dict:
    """RMS, largest absolute and mean of an error series, in degrees."""
    return {"rms": float(np.rad2deg(np.sqrt(np.mean(error_rad ** 2)))),
            "max_abs": float(np.rad2deg(np.abs(error_rad).max())), "mean": float(np.rad2deg(error_rad.mean()))}


def _torsion(report: Report, data: dict[str, Samples], options: Options) -> None:
    """Vision torsion vs the plant's truth, over the run and at each motor cycle's end (module doc).

    A relative estimate (the line method's ``beta = alpha - alpha0``, referenced to the
    estimator's first frame) is compared with the truth's change since the first
    recorded vision sample, so record from the start of the run.
    """
    truth = data.get(options.orientation_topic)
    if truth is None or truth.times.size < 2:
        report.sections["torsion"] = absent(f"no plant truth on {options.orientation_topic}")
        return
    try:
        estimates = torsion_estimates(data, options)
    except ValueError as exc:
        report.sections["torsion"] = absent(str(exc))
        return
    if not estimates:
        report.sections["torsion"] = absent(f"no vision estimate on {options.vision_orientation_topic} "
                                            f"or {options.vision_torsion_topic}")
        return
    truth_orientations = orientations(truth)
    t_truth, torsion_truth = truth.times, torsion_from_listing(truth_orientations)
    eccentricity = np.arccos(np.clip(gaze_direction(truth_orientations)[:, 0], -1.0, 1.0))
    compared, errors = {}, {}
    for estimate in estimates:
        overlap = (estimate.times >= t_truth[0]) & (estimate.times <= t_truth[-1]) & np.isfinite(estimate.torsion)
        if not overlap.any():
            continue
        reference = float(np.interp(estimate.times[overlap][0], t_truth, torsion_truth)) if estimate.relative else 0.0
        error = estimate.torsion[overlap] - (np.interp(estimate.times[overlap], t_truth, torsion_truth) - reference)
        errors[estimate.topic] = (estimate, reference)
        compared[estimate.topic] = {
            "reference": "relative to its first recorded sample" if estimate.relative else "absolute (Listing)",
            "samples": int(overlap.sum()), "vision_error_deg": _error_stats(error)}
        if estimate.relative:
            # The line's slope is the torsion only near primary gaze (eye_vision.line): also report there.
            nearest = np.clip(np.searchsorted(t_truth, estimate.times[overlap]), 0, len(t_truth) - 1)
            near = eccentricity[nearest] <= LINE_VALID_ECCENTRICITY_RAD
            compared[estimate.topic]["near_primary"] = {
                "eccentricity_deg": float(np.rad2deg(LINE_VALID_ECCENTRICITY_RAD)), "samples": int(near.sum()),
                "vision_error_deg": _error_stats(error[near]) if near.any() else None}
    if not compared:
        report.sections["torsion"] = absent("vision and plant truth do not overlap in time")
        return
    primary = next(iter(compared))
    section = {"status": "ok", "truth_topic": options.orientation_topic, "estimate_topic": primary,
               "vision_error_deg": compared[primary]["vision_error_deg"], "estimates": compared,
               "truth_range_deg": float(np.rad2deg(np.ptp(torsion_truth)))}
    cycles = []
    states = data.get(options.motor_states_topic)
    if states is not None and states.times.size > 2:
        cycles = _torsion_at_cycle_ends(states, t_truth, torsion_truth, errors, primary, options)
        section["cycle_rule"] = {"excursion_rad": options.cycle_excursion, "tolerance_rad": options.cycle_tolerance}
    section["cycles"] = cycles
    report.sections["torsion"] = section
    report.plots["torsion"] = (t_truth, torsion_truth, [(e.topic, e.times, e.torsion + r) for e, r in errors.values()],
                               cycles)


def _torsion_at_cycle_ends(states: Samples, t_truth, torsion_truth, errors: dict, primary: str,
                           options: Options) -> list[dict]:
    """At each motor cycle's end: the truth's torsion and each estimate's nearest sample and its error (deg).

    ``errors`` maps a topic to (its estimate, the truth's torsion it is relative to); ``primary`` is the
    topic whose error is the cycle's ``vision_error_deg``.
    """
    _, positions = joint_matrix(states, "position")
    cycles = []
    for k in motor_cycle_ends(states.times, positions, options.cycle_excursion, options.cycle_tolerance):
        t_end = states.times[k]
        truth_at = float(np.interp(t_end, t_truth, torsion_truth))
        cycle = {"cycle": len(cycles) + 1, "time_s": float(t_end), "truth_torsion_deg": float(np.rad2deg(truth_at)),
                 "estimates": {}}
        for topic, (estimate, reference) in errors.items():
            nearest = int(np.argmin(np.abs(estimate.times - t_end)))
            t_seen = estimate.times[nearest]
            if abs(t_seen - t_end) <= options.vision_match_s:  # error against the truth at the frame's time
                truth_seen = float(np.interp(t_seen, t_truth, torsion_truth)) - reference
                cycle["estimates"][topic] = {
                    "time_s": float(t_seen), "torsion_deg": float(np.rad2deg(estimate.torsion[nearest])),
                    "error_deg": float(np.rad2deg(estimate.torsion[nearest] - truth_seen))}
        primary_match = cycle["estimates"].get(primary)
        cycle["vision_error_deg"] = primary_match["error_deg"] if primary_match else None
        cycles.append(cycle)
    return cycles


def _tension(report: Report, data: dict[str, Samples], options: Options, custom: dict) -> None:
    samples = data.get(options.tensions_topic)
    if samples is None or samples.times.size == 0:
        report.sections["tension"] = absent(f"no cable tensions on {options.tensions_topic}")
        return
    if options.min_tension is not None:
        minimum, source = options.min_tension, "argument"
    elif "min_tension_n" in custom:
        minimum, source = float(custom["min_tension_n"]), "bag custom_data min_tension_n"
    else:
        minimum, source = 0.0, "default: 0 N (a pull-only cable is slack at zero tension)"
    names, tension = joint_matrix(samples, "effort")
    slack = np.any(tension < minimum, axis=1)
    edges = np.flatnonzero(np.diff(np.r_[0, slack.astype(np.int8), 0]))
    events = [{"start_s": float(samples.times[a]), "end_s": float(samples.times[b - 1]), "samples": int(b - a),
               "cables": [n for n, low in zip(names, np.any(tension[a:b] < minimum, axis=0)) if low]}
              for a, b in zip(edges[::2], edges[1::2])]
    report.sections["tension"] = {
        "status": "ok", "topic": options.tensions_topic, "min_tension_n": minimum, "min_tension_source": source,
        "samples": int(len(samples.times)), "slack_samples": int(slack.sum()), "slack_events": len(events),
        "events": events[:100], "min_observed_n": {n: float(np.nanmin(tension[:, i])) for i, n in enumerate(names)},
        "max_observed_n": {n: float(np.nanmax(tension[:, i])) for i, n in enumerate(names)}}
    report.plots["tension"] = (samples.times, names, tension, minimum)


def _command_reference(data: dict[str, Samples], options: Options):
    """(topic, names, times, positions, interpolation) of the motor commands, or None."""
    commands = data.get(options.motor_commands_topic)
    if commands is not None and commands.times.size:
        names, positions = joint_matrix(commands, "position")
        return options.motor_commands_topic, names, commands.times, positions, "hold"
    trajectories = data.get(options.motor_trajectory_topic)
    if trajectories is None or not trajectories.times.size:
        return None
    names = list(trajectories.messages[0].joint_names)
    times, rows = [], []
    starts = list(trajectories.times) + [np.inf]
    for k, msg in enumerate(trajectories.messages):
        index = [list(msg.joint_names).index(n) for n in names]
        for point in msg.points:
            t = starts[k] + point.time_from_start.sec + 1e-9 * point.time_from_start.nanosec
            if t < starts[k + 1] and (not times or t > times[-1]):
                times.append(t)
                rows.append([point.positions[i] for i in index])
    if not times:
        return None
    return options.motor_trajectory_topic, names, np.array(times), np.array(rows, dtype=float), "linear"


def _tracking(report: Report, data: dict[str, Samples], options: Options) -> None:
    states = data.get(options.motor_states_topic)
    if states is None or states.times.size == 0:
        report.sections["tracking"] = absent(f"no motor states on {options.motor_states_topic}")
        return
    reference = _command_reference(data, options)
    if reference is None:
        report.sections["tracking"] = absent(f"no commands on {options.motor_commands_topic} or "
                                             f"{options.motor_trajectory_topic}")
        return
    topic, names, t_ref, ref, mode = reference
    state_names, measured = joint_matrix(states, "position")
    common = [n for n in names if n in state_names]
    span = (states.times >= t_ref[0]) & (states.times <= (t_ref[-1] if mode == "linear" else states.times[-1]))
    if not common or not span.any():
        report.sections["tracking"] = absent("commands and motor states share no motor or no time span")
        return
    t = states.times[span]
    errors = {}
    for n in common:
        column = ref[:, names.index(n)]
        if mode == "hold":
            wanted = column[np.clip(np.searchsorted(t_ref, t, side="right") - 1, 0, len(t_ref) - 1)]
        else:
            wanted = np.interp(t, t_ref, column)
        errors[n] = measured[span, state_names.index(n)] - wanted
    stacked = np.stack([errors[n] for n in common], axis=1)
    report.sections["tracking"] = {
        "status": "ok", "command_topic": topic, "interpolation": mode, "samples": int(span.sum()),
        "rms_error_deg": {n: float(np.rad2deg(np.sqrt(np.nanmean(e ** 2)))) for n, e in errors.items()},
        "max_abs_error_deg": {n: float(np.rad2deg(np.nanmax(np.abs(e)))) for n, e in errors.items()},
        "overall_rms_error_deg": float(np.rad2deg(np.sqrt(np.nanmean(stacked ** 2))))}
    report.plots["tracking"] = (t, common, stacked)


def _twin(report: Report, data: dict[str, Samples], options: Options, custom: dict) -> None:
    twin, measured = data.get(options.twin_topic), data.get(options.twin_measured_topic)
    if twin is None or twin.times.size < 2:
        profile = custom.get("profile", "unknown")
        report.sections["twin"] = absent(f"no twin prediction on {options.twin_topic} (profile {profile}; the twin "
                                         "runs in the hardware profile)")
        return
    if measured is None or measured.times.size == 0:
        report.sections["twin"] = absent(f"no measured orientation on {options.twin_measured_topic}")
        return
    inside = (measured.times >= twin.times[0]) & (measured.times <= twin.times[-1])
    if not inside.any():
        report.sections["twin"] = absent("twin and measurement do not overlap in time")
        return
    predicted = Slerp(twin.times, orientations(twin))(measured.times[inside])
    error = (orientations(measured)[np.flatnonzero(inside)].inv() * predicted).magnitude()
    report.sections["twin"] = {"status": "ok", "twin_topic": options.twin_topic,
                               "measured_topic": options.twin_measured_topic, "samples": int(inside.sum()),
                               "prediction_error_deg": {"rms": float(np.rad2deg(np.sqrt(np.mean(error ** 2)))),
                                                        "max": float(np.rad2deg(error.max())),
                                                        "median": float(np.rad2deg(np.median(error)))}}
    report.plots["twin"] = (measured.times[inside], error)


def _dominant_frequency_hz(times: np.ndarray, signal: np.ndarray) -> float:
    """The frequency of the sinusoid that fits ``signal`` best (Hz): the spectrum's peak, refined by the
    least-squares fit's amplitude within one bin of it (:func:`eye_controller.vor.sinusoid_phasor`)."""
    from scipy.optimize import minimize_scalar

    from eye_controller.vor import sinusoid_phasor

    spectrum = np.abs(np.fft.rfft(signal - np.polyval(np.polyfit(times, signal, 1), times)))
    frequencies = np.fft.rfftfreq(times.size, float(np.median(np.diff(times))))
    peak = float(frequencies[1 + int(np.argmax(spectrum[1:]))])
    step = float(frequencies[1])
    fit = minimize_scalar(lambda f: -abs(sinusoid_phasor(times, signal, f)),
                          bounds=(max(peak - step, 0.5 * step), peak + step), method="bounded",
                          options={"xatol": 1e-4})
    return float(fit.x)


def _moving_head(report: Report, data: dict[str, Samples], options: Options) -> None:
    """The eye on a moving head (issue 13): the fused orientation's and vision's errors against the plant's
    truth, and the VOR's gain and phase at the head's own frequency."""
    from eye_controller.vor import sinusoid_phasor
    from eye_plant_sim.head import line_of_sight_yaw

    head, truth = data.get(options.head_orientation_topic), data.get(options.orientation_topic)
    if head is None or head.times.size < 2:
        report.sections["moving_head"] = absent(f"no head orientation on {options.head_orientation_topic} "
                                                "(the head is fixed; the sim_head profile moves it)")
        return
    if truth is None or truth.times.size < 2:
        report.sections["moving_head"] = absent(f"no plant truth on {options.orientation_topic}")
        return
    section = {"status": "ok", "head_topic": options.head_orientation_topic, "estimates": {}}
    truth_at = Slerp(truth.times, orientations(truth))
    series = {}
    for name, topic in (("fused", options.fused_orientation_topic), ("vision", options.vision_orientation_topic)):
        estimate = data.get(topic)
        inside = (estimate.times >= truth.times[0]) & (estimate.times <= truth.times[-1]) if estimate else None
        if estimate is None or not inside.any():
            section["estimates"][name] = absent(f"no {name} orientation on {topic} within the truth's span")
            continue
        times = estimate.times[inside]
        error = (orientations(estimate)[np.flatnonzero(inside)].inv() * truth_at(times)).magnitude()
        section["estimates"][name] = {"topic": topic, "samples": int(inside.sum()),
                                      "error_deg": {"rms": float(np.rad2deg(np.sqrt(np.mean(error ** 2)))),
                                                    "max": float(np.rad2deg(error.max()))}}
        series[name] = (times, np.rad2deg(error))
    # The VOR: the head's yaw and the eye's yaw in the head over their common span, at the head's frequency.
    start, stop = max(head.times[0], truth.times[0]), min(head.times[-1], truth.times[-1])
    times = head.times[(head.times >= start) & (head.times <= stop)]
    head_rotations = orientations(head)[np.flatnonzero((head.times >= start) & (head.times <= stop))]
    head_yaw = line_of_sight_yaw(head_rotations.as_matrix())
    moving = np.flatnonzero(np.abs(head_yaw - head_yaw[0]) > np.deg2rad(0.1)) if times.size else np.zeros(0, int)
    vor = absent("the head did not turn by 0.1 deg")
    if moving.size and times[-1] - times[moving[0]] > 0.2:
        times, head_rotations, head_yaw = times[moving[0]:], head_rotations[moving[0]:], head_yaw[moving[0]:]
        eye_in_head = truth_at(times)
        eye_yaw = line_of_sight_yaw(eye_in_head.as_matrix())
        frequency = _dominant_frequency_hz(times, head_yaw)
        head_phasor = sinusoid_phasor(times, head_yaw, frequency)
        ratio = sinusoid_phasor(times, eye_yaw, frequency) / -head_phasor
        sight = (head_rotations * eye_in_head).as_matrix()[:, :, 0]
        gaze_error = np.degrees(np.arccos(np.clip(sight @ sight[0], -1.0, 1.0)))
        vor = {"status": "ok", "from_s": float(times[0]), "duration_s": float(times[-1] - times[0]),
               "frequency_hz": frequency, "head_amplitude_deg": float(np.rad2deg(abs(head_phasor))),
               "gain": float(abs(ratio)), "phase_deg": float(np.degrees(np.angle(ratio))),
               "gaze_error_deg": {"rms": float(np.sqrt(np.mean(gaze_error ** 2))), "max": float(gaze_error.max())}}
        series["yaw"] = (times, np.rad2deg(head_yaw), np.rad2deg(eye_yaw))
    section["vor"] = vor
    report.sections["moving_head"] = section
    report.plots["moving_head"] = (series,)


def _first_command_s(data: dict[str, Samples], options: Options) -> float | None:
    times = [data[t].times[0] for t in (options.target_topic, options.motor_trajectory_topic, options.motor_commands_topic)
             if t in data and data[t].times.size]
    return min(times) if times else None


def _plant_value(diagnostics: list, key: str) -> str | None:
    """The simulated plant's last ``key`` in the bag's ``/diagnostics``, if it reported one."""
    values = [kv.value for array in diagnostics for s in array.status if s.name == PLANT_STATUS
              for kv in s.values if kv.key == key]
    return values[-1] if values else None


def _timing(report: Report, diagnostics: list, first_command_s: float | None) -> None:
    """The ``timing`` section (module doc), and the ``timing_invalid`` marks of a real-time run with deadline misses."""
    if not diagnostics:
        report.sections["timing"] = absent("no /diagnostics in the bag: how the run kept time is unknown")
        return
    since = -np.inf if first_command_s is None else first_command_s - TIMING_LEAD_S
    modes, rates, plant, lockstep = set(), {}, {}, {}
    for array in diagnostics:
        stamp = array.header.stamp.sec + 1e-9 * array.header.stamp.nanosec
        for status in array.status:
            values = {kv.key: kv.value for kv in status.values}
            if "mode" in values:
                modes.add(values["mode"])
            if stamp < since:
                continue
            for activity, entry in parse_rate_values(values).items():
                key = f"{status.name}: {activity.replace('_', ' ')}"
                seen = rates.setdefault(key, {"configured_rate_hz": float(entry["configured_rate_hz"]), "windows": 0,
                                              "windows_behind": 0, "lowest_fraction": 1.0, "worst_gap_ms": 0.0,
                                              "late": 0})
                seen["windows"] += 1
                seen["worst_gap_ms"] = max(seen["worst_gap_ms"], float(entry["worst_gap_ms"]))
                seen["late"] += int(entry["late"])
                if entry["rate_level"] != "OK":
                    seen["windows_behind"] += 1
                    seen["lowest_fraction"] = min(seen["lowest_fraction"], float(entry["rate_fraction"]))
            if status.name == PLANT_STATUS:
                for key in ("input_gaps", "worst_input_gap_ms", "skipped_time_s"):
                    if key in values:
                        plant[key] = max(plant.get(key, 0.0), float(values[key]))
                if "real_time_factor" in values:
                    lockstep.setdefault("real_time_factor", []).append(float(values["real_time_factor"]))
            for key in ("plans_late", "plans_unstamped"):
                if key in values:
                    lockstep[key] = max(lockstep.get(key, 0), int(values[key]))
    mode = "lockstep" if "lockstep" in modes else "real time" if modes else "unknown"
    section = {"status": "ok", "mode": mode, "rates": rates}
    if mode == "lockstep":
        factors = np.array(lockstep.pop("real_time_factor", []))
        section.update({"real_time_factor": {"mean": float(factors.mean()), "min": float(factors.min())}
                        if factors.size else None, "lockstep_violations": lockstep,
                        "deadline_misses": [],
                        "meaning": "simulated time: the figures do not depend on the host's speed or load"})
    else:
        misses = [f"{name} at {100 * r['lowest_fraction']:.0f} % of {r['configured_rate_hz']:g} Hz (worst gap "
                  f"{r['worst_gap_ms']:.0f} ms, {r['late']} late) in {r['windows_behind']} of {r['windows']} s"
                  for name, r in rates.items() if r["windows_behind"]]
        if plant.get("input_gaps"):
            misses.append(f"plant_sim: {plant['input_gaps']:.0f} ticks past the newest motor report (worst "
                          f"{plant['worst_input_gap_ms']:.0f} ms late)")
        if plant.get("skipped_time_s"):
            misses.append(f"plant_sim: {plant['skipped_time_s']:.3f} s of simulated time skipped")
        section.update({"plant": plant, "deadline_misses": misses})
        if misses:
            for name in TIMING_DEPENDENT:
                if report.sections.get(name, {}).get("status") == "ok":
                    report.sections[name]["timing_invalid"] = (
                        "deadline misses in this real-time run (section timing): durations, transients and slack "
                        "reflect the host's scheduling as well as the eye")
    report.sections["timing"] = section


def summary_lines(sections: dict) -> list[str]:
    """Six lines: main sequence fit, Listing's plane, final error (and tracking), slack events, vision error, timing;
    a seventh for a bag of a moving head: the fused orientation's and vision's errors, the VOR."""
    def line(label: str, name: str, text) -> str:
        section = sections.get(name, {})
        if section.get("status") != "ok":
            return f"{label}: absent ({section.get('reason', 'not analysed')})"
        return f"{label}: {text(section)}"

    def main_sequence(ms):
        if "duration_slope_ms_per_deg" not in ms:
            return f"{ms['count']} saccades, {ms.get('fits', 'no fits')}"
        return (f"D = {ms['duration_slope_ms_per_deg']:.2f} ms/deg * A + {ms['duration_intercept_ms']:.1f} ms "
                f"(R2 {ms['duration_r2']:.3f}); Vmax {ms['vmax_dps']:.0f} deg/s, C {ms['amp_constant_deg']:.1f} deg "
                f"({ms['count']} saccades)")

    def listing(section):
        deviation = section["max_trajectory_deviation_deg"]
        return (f"SD {section['sd_deg']:.3f} deg, primary ({section['primary_horizontal_deg']:.1f}, "
                f"{section['primary_vertical_deg']:.1f}) deg, max trajectory deviation "
                + ("n/a" if deviation is None else f"{deviation:.2f} deg"))

    def final(section):
        error = section["orientation_error_deg"]
        tracking = sections.get("tracking", {})
        extra = (f"; motor tracking RMS {tracking['overall_rms_error_deg']:.3f} deg"
                 if tracking.get("status") == "ok" else "")
        return f"median {error['median']:.3f} deg, max {error['max']:.3f} deg over {section['targets']} targets{extra}"

    def slack(section):
        return (f"{section['slack_events']} events, {section['slack_samples']} samples below "
                f"{section['min_tension_n']:g} N")

    def vision(section):
        def one(estimate):
            if not estimate["reference"].startswith("relative"):
                error = estimate["vision_error_deg"]
                return f"markers RMS {error['rms']:.3f} deg, max {error['max_abs']:.3f} deg"
            near = estimate.get("near_primary", {})
            if not near.get("vision_error_deg"):
                return f"line: no sample within {near.get('eccentricity_deg', 0):g} deg of primary gaze"
            error = near["vision_error_deg"]
            return (f"line RMS {error['rms']:.3f} deg, max {error['max_abs']:.3f} deg "
                    f"(within {near['eccentricity_deg']:g} deg of primary gaze)")
        return f"{'; '.join(one(e) for e in section['estimates'].values())} ({len(section['cycles'])} motor cycles)"

    def moving_head(section):
        def one(name):
            estimate = section["estimates"][name]
            if estimate.get("status") == "absent":
                return f"{name} absent"
            return f"{name} RMS {estimate['error_deg']['rms']:.3f} deg, max {estimate['error_deg']['max']:.3f} deg"
        vor = section["vor"]
        reflex = (f"VOR at {vor['frequency_hz']:.2f} Hz: gain {vor['gain']:.3f}, phase {vor['phase_deg']:+.1f} deg"
                  if vor.get("status") == "ok" else f"VOR absent ({vor['reason']})")
        return f"{one('fused')}; {one('vision')}; {reflex}"

    def closed_loop(section):
        def one(name, phase):
            return (f"{name} primary miss median {phase['primary_miss_deg']['median']:.3f} deg, final "
                    f"{phase['final_miss_deg']['median']:.3f} / max {phase['final_miss_deg']['max']:.3f} deg, "
                    f"{phase['corrective_saccades']} corrective saccades over {phase['trials']} trials")
        return "; ".join(one(name, phase) for name, phase in section["phases"].items())

    def timing(section):
        if section["mode"] == "lockstep":
            factor = section["real_time_factor"]
            violations = {k: v for k, v in section["lockstep_violations"].items() if v}
            return ("lockstep (simulated time, independent of the host)"
                    + (f", real-time factor {factor['mean']:.2f}" if factor else "")
                    + (f"; LOCKSTEP VIOLATED: {violations}" if violations else ""))
        if section["deadline_misses"]:
            return ("DEADLINE MISSES (real time): " + "; ".join(section["deadline_misses"])
                    + ". Durations, transients and slack are not trustworthy; final errors stand")
        return f"{section['mode']}, every node kept its rate"

    return [line("main sequence", "main_sequence", main_sequence),
            line("Listing's plane", "listing", listing),
            line("final error", "final_error", final),
            line("slack", "tension", slack),
            line("vision torsion error", "torsion", vision),
            line("timing", "timing", timing)] + (
        [line("moving head", "moving_head", moving_head)] if sections.get("moving_head", {}).get("status") == "ok"
        else []) + ([line("closed loop", "closed_loop", closed_loop)] if len(sections.get("closed_loop", {}).get(
            "phases", {})) > 1 else [])
