"""eye-analyze on bags synthesised with known saccades, tensions, commands and vision errors."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import QuaternionStamped
from rclpy.serialization import serialize_message
from scipy.spatial.transform import Rotation, Slerp
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from eye_bringup import analyze_cli
from eye_bringup.analysis import Options, analyze, summary_lines
from eye_bringup.bag import BagReader, BagWriter, make_qos
from eye_bringup.report import write_report
from eye_description.frames import MUSCLES, from_gaze_angles, listing_from_gaze_angles

RATE = 1000.0
T0 = 100.0


def stamp(t: float) -> Time:
    sec = int(np.floor(t))
    return Time(sec=sec, nanosec=int(round((t - sec) * 1e9)))


def quaternion_msg(t: float, rotation: Rotation) -> QuaternionStamped:
    msg = QuaternionStamped()
    msg.header.stamp, msg.header.frame_id = stamp(t), "head"
    msg.quaternion.x, msg.quaternion.y, msg.quaternion.z, msg.quaternion.w = rotation.as_quat()
    return msg


def joints(t: float, field: str, values) -> JointState:
    msg = JointState(name=list(MUSCLES))
    msg.header.stamp = stamp(t)
    setattr(msg, field, [float(v) for v in values])
    return msg


def saccade_fraction(t, duration, accel_time):
    """Fraction of the amplitude covered: speed ∝ sin² over the acceleration phase, cos² over the deceleration."""
    decel_time = duration - accel_time
    tau = t - accel_time
    accel = (t / 2 - accel_time / (2 * np.pi) * np.sin(np.pi * t / accel_time))
    decel = accel_time / 2 + tau / 2 + decel_time / (2 * np.pi) * np.sin(np.pi * tau / decel_time)
    value = np.where(t <= 0, 0.0, np.where(t <= accel_time, accel, np.where(tau <= decel_time, decel,
                                                                              duration / 2)))
    return value / (duration / 2)


GAZES_DEG = [(10, 0), (-10, 5), (5, -15), (-20, 10), (15, 15), (0, -20), (25, 0), (-5, 5)]
TARGET_ERROR_DEG = 0.2
VISION_BIAS_DEG = 0.05
MR_OFFSET_RAD = 0.01
MIN_TENSION = 0.5


def write_run_bag(path, with_targets: bool = True):
    """A run: 8 Listing saccades (D = 2.5 ms/° · A + 25 ms), targets 0.2° off, two slack dips, two motor cycles."""
    fixation = 0.25
    ends = [listing_from_gaze_angles(*np.deg2rad(g)) for g in GAZES_DEG]
    starts = [from_gaze_angles(0.0, 0.0)] + ends[:-1]
    segments, t = [], T0 + fixation
    for start, end in zip(starts, ends):
        amplitude = np.rad2deg((end * start.inv()).magnitude())
        duration = 2.5e-3 * amplitude + 0.025
        segments.append((t, duration, start, end, amplitude))
        t += duration + fixation
    times = np.arange(T0, t, 1.0 / RATE)
    current = np.full(len(times), -1)
    for k, (t_start, duration, *_rest) in enumerate(segments):
        current[times >= t_start] = k
    with BagWriter(path, custom_data={"profile": "sim", "min_tension_n": str(MIN_TENSION)}) as bag:
        for topic, msgtype in [("/eye/orientation", "geometry_msgs/msg/QuaternionStamped"),
                               ("/eye/target", "geometry_msgs/msg/QuaternionStamped"),
                               ("/eye/vision/orientation", "geometry_msgs/msg/QuaternionStamped"),
                               ("/eye/cable_tensions", "sensor_msgs/msg/JointState"),
                               ("/eye/motor_states", "sensor_msgs/msg/JointState"),
                               ("/eye/motor_commands", "sensor_msgs/msg/JointState")]:
            bag.add_topic(topic, msgtype, [make_qos()])
        error = Rotation.from_rotvec(np.deg2rad(TARGET_ERROR_DEG) * np.array([0.0, 0.6, 0.8]))
        for t_start, duration, start, end, _ in segments if with_targets else []:
            bag.write("/eye/target", int(t_start * 1e9) - 1000, serialize_message(quaternion_msg(t_start - 1e-6,
                                                                                                  error * end)))
        bias = Rotation.from_rotvec([np.deg2rad(VISION_BIAS_DEG), 0.0, 0.0])
        for i, time in enumerate(times):
            k = current[i]
            if k < 0:
                rotation = from_gaze_angles(0.0, 0.0)
            else:
                t_start, duration, start, end, _ = segments[k]
                s = float(saccade_fraction(time - t_start, duration, 0.4 * duration - 0.002))
                rotation = Slerp([0.0, 1.0], Rotation.concatenate([start, end]))([s])[0]
            ns = int(round(time * 1e9))
            bag.write("/eye/orientation", ns, serialize_message(quaternion_msg(time, rotation)))
            if i % 33 == 0:
                bag.write("/eye/vision/orientation", ns, serialize_message(quaternion_msg(time, rotation * bias)))
            tension = np.ones(6)
            if 0.5 <= time - T0 < 0.52 or 1.0 <= time - T0 < 1.005:
                tension[3] = 0.2  # IR slack twice: 20 and 5 samples
            bag.write("/eye/cable_tensions", ns, serialize_message(joints(time, "effort", tension)))
            if i % 10 == 0:  # commands at 100 Hz: out and back once a second for 2 s, then still
                phase = (time - T0) % 1.0
                commanded = np.full(6, 0.3 * np.sin(np.pi * phase) ** 2 if time - T0 < 2.0 else 0.0)
                bag.write("/eye/motor_commands", ns, serialize_message(joints(time, "position", commanded)))
            state = commanded + np.r_[MR_OFFSET_RAD, np.zeros(5)]  # motors hold the command, MR 0.01 rad off
            bag.write("/eye/motor_states", ns, serialize_message(joints(time, "position", state)))
    return segments


@pytest.fixture(scope="module")
def run_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("analysis") / "run"
    return path, write_run_bag(path)


def test_saccades_and_main_sequence_are_found_as_synthesised(run_bag):
    path, segments = run_bag
    sections = analyze(path).sections
    assert sections["saccades"]["count"] == len(GAZES_DEG)
    for found, (t_start, duration, _, _, amplitude) in zip(sections["saccades"]["items"], segments):
        assert found["onset_s"] == pytest.approx(t_start, abs=0.004)
        assert found["duration_ms"] == pytest.approx(1e3 * duration, rel=0.12)
        assert found["amplitude_deg"] == pytest.approx(amplitude, rel=0.02)
    ms = sections["main_sequence"]
    assert ms["saccades_used"].startswith("the largest of each target") and ms["count"] == len(GAZES_DEG)
    assert ms["duration_r2"] > 0.95
    assert 2.0 < ms["duration_slope_ms_per_deg"] < 2.8
    assert ms["human_reference"]["peak_velocity_saturation_dps"]["mean"] == 502.0
    # Accelerating over 0.4·D − 2 ms: half the amplitude is covered in the longer deceleration phase,
    # after the peak and before mid-saccade.
    for row in ms["skewness_by_amplitude"]:
        assert row["skewness_mean"] < row["half_amplitude_fraction_mean"] < 0.5


def test_listing_plane_of_listing_saccade_ends_is_flat_and_straight_ahead(run_bag):
    listing = analyze(run_bag[0]).sections["listing"]
    assert listing["sd_deg"] < 1e-6
    assert listing["primary_horizontal_deg"] == pytest.approx(0.0, abs=1e-4)
    assert listing["primary_vertical_deg"] == pytest.approx(0.0, abs=1e-4)
    # slerp keeps the quaternions in the span of the two ends, whose torsional (x) parts are zero: in the plane
    assert listing["max_trajectory_deviation_deg"] < 1e-9
    assert listing["trajectory_samples"] > 100


def test_without_targets_every_saccade_and_its_end_orientation_are_used(tmp_path):
    write_run_bag(tmp_path / "untargeted", with_targets=False)
    sections = analyze(tmp_path / "untargeted").sections
    assert sections["main_sequence"]["count"] == len(GAZES_DEG)
    assert sections["main_sequence"]["saccades_used"].startswith("every detected saccade")
    assert sections["listing"]["fitted_to"].startswith("saccade end orientations")
    assert sections["listing"]["sd_deg"] < 1e-3  # ends at the 5 deg/s boundary, a hair before rest: still Listing
    assert sections["final_error"]["status"] == "absent"


def test_final_error_slack_tracking_and_vision_error_match_what_was_planted(run_bag):
    sections = analyze(run_bag[0]).sections
    final = sections["final_error"]
    assert final["targets"] == len(GAZES_DEG)
    assert final["orientation_error_deg"]["median"] == pytest.approx(TARGET_ERROR_DEG, abs=1e-3)
    tension = sections["tension"]
    assert tension["min_tension_n"] == MIN_TENSION and "custom_data" in tension["min_tension_source"]
    assert tension["slack_events"] == 2 and tension["slack_samples"] == 25
    assert [e["cables"] for e in tension["events"]] == [["IR"], ["IR"]]
    tracking = sections["tracking"]
    assert tracking["command_topic"] == "/eye/motor_commands"
    assert tracking["rms_error_deg"]["MR"] == pytest.approx(np.rad2deg(MR_OFFSET_RAD), rel=1e-6)
    assert tracking["max_abs_error_deg"]["LR"] == pytest.approx(0.0, abs=1e-9)
    torsion = sections["torsion"]
    assert torsion["vision_error_deg"]["mean"] == pytest.approx(VISION_BIAS_DEG, abs=2e-3)
    assert len(torsion["cycles"]) == 2
    assert sections["twin"]["status"] == "absent" and "hardware" in sections["twin"]["reason"]


def test_cli_writes_json_figures_and_html(run_bag, tmp_path, capsys):
    out = tmp_path / "report"
    assert analyze_cli.main([str(run_bag[0]), "--out", str(out), "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["saccades"]["count"] == len(GAZES_DEG)
    document = json.loads((out / "report.json").read_text())
    assert len(document["summary"]) == 6
    assert document["summary"][3] == "slack: 2 events, 25 samples below 0.5 N"
    assert document["summary"][2].startswith("final error: median 0.200 deg, max 0.200 deg over 8 targets")
    for figure in ("speed", "main_sequence", "listing", "torsion", "tension", "tracking"):
        assert (out / document["figures"][figure]).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f"src='{figure}.png'" in (out / "report.html").read_text()
    assert "absent: no twin prediction" in (out / "report.html").read_text()
    # the two out-and-back motor cycles (0.3 rad = 17.2 deg) vanish when a cycle must go further than that
    assert analyze_cli.main([str(run_bag[0]), "--out", str(tmp_path / "r2"), "--json",
                             "--cycle-excursion-deg", "20", "--cycle-tolerance-deg", "0.1"]) == 0
    assert json.loads(capsys.readouterr().out)["torsion"]["cycles"] == []
    assert analyze_cli.main([str(run_bag[0]), "--out", str(tmp_path / "r3"), "--cycle-tolerance-deg", "30"]) == 2


def test_sections_without_topics_are_reported_absent(tmp_path):
    path = tmp_path / "only_tensions"
    with BagWriter(path) as bag:
        bag.add_topic("/eye/cable_tensions", "sensor_msgs/msg/JointState")
        for k in range(10):
            bag.write("/eye/cable_tensions", k, serialize_message(joints(T0 + k * 1e-3, "effort", [0.0] * 6)))
    sections = analyze(path, Options(min_tension=0.1)).sections
    for name in ("saccades", "main_sequence", "listing", "final_error", "torsion", "tracking", "twin"):
        assert sections[name]["status"] == "absent", name
    assert sections["tension"]["slack_samples"] == 10 and sections["tension"]["min_tension_source"] == "argument"
    out = tmp_path / "out"
    assert analyze_cli.main([str(path), "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["report.html", "report.json", "tension.png"]
    summary = json.loads((out / "report.json").read_text())["summary"]
    assert summary[0] == "main sequence: absent (0 saccades; the fits need at least 3)"
    assert summary[4].startswith("vision torsion error: absent (no plant truth on /eye/orientation")


def test_cli_reports_a_missing_bag_and_imports_no_rclpy(tmp_path):
    assert analyze_cli.main([str(tmp_path / "nothing"), "--out", str(tmp_path / "o")]) == 1
    probe = subprocess.run([sys.executable, "-c", "import sys, eye_bringup.analysis, eye_bringup.report, "
                            "eye_bringup.analyze_cli; print('rclpy' in sys.modules)"],
                           capture_output=True, text=True, check=True)
    assert probe.stdout.strip() == "False"


def test_line_torsion_is_compared_relative_to_its_first_frame_and_orientation_absolutely(tmp_path):
    """Truth torsion 1° + 2°·sin(2πt); the line method reports β = τ − τ(first frame) + 0.02°."""
    path = tmp_path / "cyclotorsion"
    line_bias, orientation_bias = 0.02, -0.03
    with BagWriter(path) as bag:
        bag.add_topic("/eye/orientation", "geometry_msgs/msg/QuaternionStamped")
        bag.add_topic("/eye/vision/torsion", "sensor_msgs/msg/JointState")
        bag.add_topic("/eye/vision/orientation", "geometry_msgs/msg/QuaternionStamped")
        bag.add_topic("/eye/motor_states", "sensor_msgs/msg/JointState")
        t_first = None
        for i, t in enumerate(T0 + np.arange(0.0, 3.0, 1e-3)):
            tau = np.deg2rad(1.0 + 2.0 * np.sin(2 * np.pi * (t - T0)))
            truth = Rotation.from_rotvec([tau, 0.0, 0.0])
            ns = int(round(t * 1e9))
            bag.write("/eye/orientation", ns, serialize_message(quaternion_msg(t, truth)))
            bag.write("/eye/motor_states", ns, serialize_message(joints(t, "position", [0.2 * np.sin(
                np.pi * (t - T0)) ** 2] * 6)))
            if i % 33 == 5:
                if t_first is None:
                    t_first, tau_first = t, tau
                beta = JointState(name=["torsion"], position=[tau - tau_first + np.deg2rad(line_bias)])
                beta.header.stamp = stamp(t)
                bag.write("/eye/vision/torsion", ns, serialize_message(beta))
                measured = truth * Rotation.from_rotvec([np.deg2rad(orientation_bias), 0.0, 0.0])
                bag.write("/eye/vision/orientation", ns, serialize_message(quaternion_msg(t, measured)))
    torsion = analyze(path).sections["torsion"]
    assert torsion["estimate_topic"] == "/eye/vision/torsion"
    line = torsion["estimates"]["/eye/vision/torsion"]
    assert line["reference"].startswith("relative")
    assert line["vision_error_deg"]["mean"] == pytest.approx(line_bias, abs=1e-6)
    assert line["vision_error_deg"]["max_abs"] == pytest.approx(line_bias, abs=1e-3)  # interpolation of truth
    assert torsion["estimates"]["/eye/vision/orientation"]["vision_error_deg"]["mean"] == pytest.approx(
        orientation_bias, abs=1e-3)
    assert torsion["truth_range_deg"] == pytest.approx(4.0, abs=1e-3)
    assert len(torsion["cycles"]) == 3  # sin² motor path: back at zero at 1, 2 and 3 s
    for cycle in torsion["cycles"]:
        assert cycle["vision_error_deg"] == pytest.approx(line_bias, abs=1e-3)


def test_line_torsion_is_also_judged_near_primary_gaze_where_its_slope_is_the_torsion(tmp_path):
    """Primary gaze for 1 s, then 10 deg left for 1 s; the line method is off by 0.02 deg, then by 1 deg
    (perspective tilt at oblique gaze, eye_vision.line). Near primary only the first second counts."""
    path = tmp_path / "eccentric"
    with BagWriter(path) as bag:
        bag.add_topic("/eye/orientation", "geometry_msgs/msg/QuaternionStamped")
        bag.add_topic("/eye/vision/torsion", "sensor_msgs/msg/JointState")
        for i, t in enumerate(T0 + np.arange(0.0, 2.0, 1e-3)):
            eccentric = t - T0 >= 1.0
            truth = from_gaze_angles(np.deg2rad(10.0) if eccentric else 0.0, 0.0, 0.0)
            ns = int(round(t * 1e9))
            bag.write("/eye/orientation", ns, serialize_message(quaternion_msg(t, truth)))
            if i % 20 == 0:
                beta = JointState(name=["torsion"], position=[np.deg2rad(1.0 if eccentric else 0.02) * (i > 0)])
                beta.header.stamp = stamp(t)
                bag.write("/eye/vision/torsion", ns, serialize_message(beta))
    line = analyze(path).sections["torsion"]["estimates"]["/eye/vision/torsion"]
    assert line["vision_error_deg"]["max_abs"] == pytest.approx(1.0, abs=1e-6)
    near = line["near_primary"]
    assert near["samples"] == 50 and near["eccentricity_deg"] == pytest.approx(2.0)
    assert near["vision_error_deg"]["max_abs"] == pytest.approx(0.02, abs=1e-6)


def test_a_trial_ends_where_another_plan_takes_over_the_motors(tmp_path):
    """One target at 0.1 s, the planner's plan at 0.15 s; the eye rests on the target until a second
    plan (someone else's, at 1.0 s) turns it 10 deg away: the trial, and its settled orientation, end there."""
    path = tmp_path / "takeover"
    target = listing_from_gaze_angles(np.deg2rad(5.0), 0.0)
    away = listing_from_gaze_angles(np.deg2rad(15.0), 0.0)
    with BagWriter(path) as bag:
        bag.add_topic("/eye/orientation", "geometry_msgs/msg/QuaternionStamped")
        bag.add_topic("/eye/target", "geometry_msgs/msg/QuaternionStamped")
        bag.add_topic("/eye/motor_trajectory", "trajectory_msgs/msg/JointTrajectory")
        for t, topic in ((0.1, "/eye/target"), (0.15, "/eye/motor_trajectory"), (1.0, "/eye/motor_trajectory")):
            message = quaternion_msg(T0 + t, target) if topic == "/eye/target" else JointTrajectory(joint_names=MUSCLES)
            bag.write(topic, int(round((T0 + t) * 1e9)), serialize_message(message))
        for t in np.arange(0.0, 2.0, 1e-3):
            orientation = target if t < 1.0 else away
            bag.write("/eye/orientation", int(round((T0 + t) * 1e9)), serialize_message(quaternion_msg(T0 + t, orientation)))
    final = analyze(path).sections["final_error"]
    assert final["targets"] == 1
    assert final["orientation_error_deg"]["max"] == pytest.approx(0.0, abs=1e-9)


def test_twin_prediction_error_is_the_angle_between_prediction_and_measurement(tmp_path):
    path = tmp_path / "hardware"
    offset_deg = 0.5
    with BagWriter(path, custom_data={"profile": "hardware"}) as bag:
        bag.add_topic("/eye/twin/orientation", "geometry_msgs/msg/QuaternionStamped")
        bag.add_topic("/eye/vision/orientation", "geometry_msgs/msg/QuaternionStamped")
        for i, t in enumerate(T0 + np.arange(0.0, 2.0, 5e-3)):
            gaze = from_gaze_angles(np.deg2rad(10 * np.sin(t)), np.deg2rad(5 * np.cos(t)))
            bag.write("/eye/twin/orientation", int(t * 1e9), serialize_message(quaternion_msg(t, gaze)))
            if i % 7 == 3:
                measured = gaze * Rotation.from_rotvec(np.deg2rad(offset_deg) * np.array([0.0, 0.6, 0.8]))
                bag.write("/eye/vision/orientation", int(t * 1e9), serialize_message(quaternion_msg(t, measured)))
    twin = analyze(path).sections["twin"]
    assert twin["status"] == "ok" and twin["samples"] == len(range(3, 400, 7))
    assert twin["prediction_error_deg"]["median"] == pytest.approx(offset_deg, abs=1e-6)
    assert twin["prediction_error_deg"]["max"] == pytest.approx(offset_deg, abs=1e-6)


def _diagnostics(t: float, status_name: str, level: int, values: dict) -> DiagnosticArray:
    array = DiagnosticArray(status=[DiagnosticStatus(level=bytes([level]), name=status_name, message="",
                                                     values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])])
    array.header.stamp = stamp(t)
    return array


def _rate(name: str, configured: float, fraction: float, gap_ms: float, late: int, level: str) -> dict:
    return {f"{name}_configured_rate_hz": configured, f"{name}_achieved_rate_hz": configured * fraction,
            f"{name}_rate_fraction": fraction, f"{name}_worst_gap_ms": gap_ms, f"{name}_late": late,
            f"{name}_rate_level": level}


def test_a_real_time_run_that_fell_behind_gets_the_banner_and_its_timing_figures_marked(run_bag, tmp_path):
    """The nodes' own rate reports in the bag's /diagnostics decide: the driver below its rate in one
    window of the experiment (not in the one before it started) and the plant's input gaps."""
    path, _ = run_bag
    late = tmp_path / "late"
    with BagReader(path) as reader, BagWriter(late, custom_data=reader.custom_data) as bag:
        for topic, info in reader.topics.items():
            bag.add_topic(topic, info.msgtype, [make_qos()])
        for message in reader.messages():
            bag.write(message.topic, message.timestamp_ns, message.raw)
        bag.add_topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", [make_qos()])
        driver = lambda t, fraction, level: _diagnostics(t, "dynamixel_driver: bus", 0, {
            "mode": "real time", **_rate("bus_cycle", 200.0, fraction, 5.0 / fraction, 0 if level == "OK" else 40,
                                         level)})
        for t, fraction, level in ((T0 - 5.0, 0.3, "ERROR"), (T0 + 0.5, 1.0, "OK"), (T0 + 1.5, 0.52, "WARN"),
                                   (T0 + 2.5, 1.0, "OK")):   # the first window is before the experiment
            bag.write("/diagnostics", int(t * 1e9), serialize_message(driver(t, fraction, level)))
        bag.write("/diagnostics", int((T0 + 2.5) * 1e9), serialize_message(_diagnostics(
            T0 + 2.5, "plant_sim", 1, {"mode": "real time", "input_gaps": 12, "worst_input_gap_ms": 31.5,
                                       "skipped_time_s": 0.0})))
    report = analyze(late)
    timing = report.sections["timing"]
    assert timing["mode"] == "real time"
    assert timing["rates"]["dynamixel_driver: bus: bus cycle"]["windows_behind"] == 1
    assert timing["deadline_misses"] == [
        "dynamixel_driver: bus: bus cycle at 52 % of 200 Hz (worst gap 10 ms, 40 late) in 1 of 3 s",
        "plant_sim: 12 ticks past the newest motor report (worst 32 ms late)"]
    for name in ("saccades", "main_sequence", "listing", "tension"):
        assert "deadline misses" in report.sections[name]["timing_invalid"]
    assert "timing_invalid" not in report.sections["final_error"]      # final errors stand
    assert summary_lines(report.sections)[-1].startswith("timing: DEADLINE MISSES (real time): dynamixel_driver")
    html = write_report(report, tmp_path / "report")["html"].read_text()
    assert "<div class='banner'>Deadline misses" in html and html.count("not trustworthy:") == 4


def test_a_lockstep_run_is_on_simulated_time_and_a_run_that_kept_its_rates_has_no_banner(tmp_path):
    for mode, values, expected in (
            ("lockstep", {"real_time_factor": 0.8}, "timing: lockstep (simulated time, independent of the host), "
                                                    "real-time factor 0.80"),
            ("real time", _rate("bus_cycle", 200.0, 0.99, 5.2, 0, "OK"), "timing: real time, every node kept its rate")):
        path = tmp_path / mode.replace(" ", "_")
        with BagWriter(path) as bag:
            bag.add_topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", [make_qos()])
            bag.write("/diagnostics", int(T0 * 1e9), serialize_message(_diagnostics(T0, "plant_sim", 0,
                                                                                     {"mode": mode, **values})))
        report = analyze(path)
        assert summary_lines(report.sections)[-1] == expected
        assert "class='banner'" not in write_report(report, tmp_path / f"report_{mode}")["html"].read_text()
    path = tmp_path / "no_diagnostics"
    with BagWriter(path) as bag:
        bag.add_topic("/eye/cable_tensions", "sensor_msgs/msg/JointState", [make_qos()])
        bag.write("/eye/cable_tensions", int(T0 * 1e9), serialize_message(joints(T0, "effort", np.ones(6))))
    assert analyze(path).sections["timing"]["status"] == "absent"


@pytest.mark.parametrize("custom_data, plant_says, routing", [
    ({"profile": "sim"}, None, "none"),                          # a bag that says nothing
    ({"profile": "sim", "pulleys": "active"}, None, "active"),   # the recorder's metadata
    ({"profile": "sim"}, "fixed", "fixed"),                      # the plant's own diagnostics
    ({"profile": "sim", "pulleys": "active"}, "fixed", "active")])
def test_the_bag_section_reports_the_plants_cable_routing(tmp_path, custom_data, plant_says, routing):
    path = tmp_path / "routed"
    with BagWriter(path, custom_data=custom_data) as bag:
        bag.add_topic("/eye/orientation", "geometry_msgs/msg/QuaternionStamped")
        bag.write("/eye/orientation", int(T0 * 1e9), serialize_message(quaternion_msg(T0, from_gaze_angles(0.0, 0.0))))
        if plant_says:
            bag.add_topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", [make_qos()])
            bag.write("/diagnostics", int(T0 * 1e9), serialize_message(_diagnostics(
                T0, "plant_sim", 0, {"mode": "lockstep", "pulleys": plant_says})))
    assert analyze(path).sections["bag"]["pulleys"] == routing


def test_moving_head_fusion_errors_and_vor_gain_and_phase_are_what_was_planted(tmp_path):
    """A bag of the sim_head graph's topics, synthesised: the head swings 5 deg at 1.5 Hz, the eye in the head
    turns against it with a gain of 0.9 leading by 10 deg; the fused orientation is 0.02 deg off the truth,
    vision 0.1 deg. eye-analyze's moving-head section gives those back, with its figure."""
    path = tmp_path / "sim_head"
    frequency, gain, lead = 1.5, 0.9, np.deg2rad(10.0)
    with BagWriter(path, custom_data={"profile": "sim_head"}) as bag:
        for topic in ("/head/orientation", "/eye/orientation", "/eye/fused/orientation", "/eye/vision/orientation"):
            bag.add_topic(topic, "geometry_msgs/msg/QuaternionStamped")
        for i, t in enumerate(np.arange(0.0, 2.0, 1e-2)):
            moving = t >= 0.5
            head_yaw = np.deg2rad(5.0) * np.sin(2 * np.pi * frequency * (t - 0.5)) if moving else 0.0
            eye_yaw = -gain * np.deg2rad(5.0) * np.sin(2 * np.pi * frequency * (t - 0.5) + lead) if moving else 0.0
            head = Rotation.from_euler("z", head_yaw)
            eye = Rotation.from_euler("z", eye_yaw) * Rotation.from_euler("y", -0.1)
            for topic, rotation in (("/head/orientation", head), ("/eye/orientation", eye),
                                    ("/eye/fused/orientation", eye * Rotation.from_rotvec([0.0, 0.0, 3.4907e-4]))):
                bag.write(topic, int((T0 + t) * 1e9), serialize_message(quaternion_msg(T0 + t, rotation)))
            if i % 3 == 0:
                vision = eye * Rotation.from_rotvec([np.deg2rad(0.1), 0.0, 0.0])
                bag.write("/eye/vision/orientation", int((T0 + t) * 1e9),
                          serialize_message(quaternion_msg(T0 + t, vision)))
    report = analyze(path)
    section = report.sections["moving_head"]
    assert section["estimates"]["fused"]["error_deg"]["rms"] == pytest.approx(0.02, abs=1e-4)
    assert section["estimates"]["vision"]["error_deg"]["max"] == pytest.approx(0.1, abs=1e-6)
    vor = section["vor"]
    assert vor["frequency_hz"] == pytest.approx(frequency, abs=0.5 / (2.0 - 0.5))   # one bin of the spectrum
    assert vor["from_s"] == pytest.approx(T0 + 0.5, abs=0.0105)             # within one 10 ms sample
    assert vor["gain"] == pytest.approx(gain, rel=0.01) and vor["phase_deg"] == pytest.approx(10.0, abs=1.0)
    assert vor["head_amplitude_deg"] == pytest.approx(5.0, rel=0.01)
    assert summary_lines(report.sections)[-1].startswith("moving head: fused RMS 0.020 deg")
    files = write_report(report, tmp_path / "out")
    assert (tmp_path / "out" / "moving_head.png").is_file() and "Moving head" in files["html"].read_text()
