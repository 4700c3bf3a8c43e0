"""Calibration through the running sim graph, over real DDS (issue 11 §2, the third way in): the mechanics.

A seeded perturbed robot is the plant; the conductor of ``eye-calibrate-graph`` sends a small posture
set (primary position and one gaze, so the run stays short) to the driver in lockstep. Checked: the
bag holds every topic the fit reads (and no camera images); every plan reached the driver before its
start; the commands recorded are the schedule's; every posture held is found settled in the data
alone (``eye_calibration.recording.extract``), with the fake bus's currents pulling on every cable;
and the fit runs on the first and explains the held-out second's vision better than the nominal model
(the panel, 5 mm off by the perturbation, dominates the nominal error). The figures of full runs are
in eye_bringup's README (its calibration section), not here.
"""

from __future__ import annotations

import numpy as np
import pytest
import rclpy

from eye_bringup.bag import BagReader
from eye_bringup.calibration_graph import (ACQUISITION_AFTER_HOLD_END_S, ACQUISITION_BEFORE_HOLD_END_S, TAIL_S,
                                           GraphCalibration, record_through_graph)
from eye_bringup.demo import CHUNK_S
from eye_calibration.bag import MOTOR_STATES, PANEL_POSE, TRAJECTORY, VISION_ORIENTATION, recording_from_bag
from eye_calibration.fit import calibrate
from eye_calibration.postures import PostureSetConfig
from eye_calibration.recording import extract
from eye_description.calibration import nominal_calibration, write_calibration
from eye_description.description import load_description
from eye_plant_sim.robot import perturbed_robot

pytestmark = [pytest.mark.dds, pytest.mark.slow]

#: Primary position, then a gaze at (8°, 8°) without its co-contracted twin, each held 0.6 s.
SMALL_SET = PostureSetConfig(horizontal_deg=(8.0, 8.0), vertical_deg=(8.0, 8.0), cocontraction=1.0, first_hold_s=0.6)


def _record(out, **options):
    robot, _ = perturbed_robot(3)
    write_calibration(robot, out / "robot.yaml", "test robot: perturbed_robot(3)")
    options = GraphCalibration(out=out / "calibration.yaml", bag=out / "bag", robot_file=str(out / "robot.yaml"),
                               postures=SMALL_SET, camera_rate_hz=20.0, log_dir=out / "logs", **options)
    rclpy.init()
    try:
        report = record_through_graph(options, print)
    finally:
        rclpy.try_shutdown()
    return options, report


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    return _record(tmp_path_factory.mktemp("calibration_graph"))


def test_the_bag_holds_what_the_fit_reads_and_every_plan_was_on_time(run):
    options, report = run
    with BagReader(options.bag) as reader:
        topics = set(reader.topics)
        diagnostics = [reader.deserialize(m) for m in reader.messages(["/diagnostics"])]
    assert {MOTOR_STATES, VISION_ORIENTATION, PANEL_POSE, TRAJECTORY} <= topics
    assert "/eye_camera/image_raw" not in topics
    driver = [{kv.key: kv.value for kv in s.values} for d in diagnostics for s in d.status
              if s.name == "dynamixel_driver: bus"][-1]
    assert report["plans_sent"] == len(report["holds_s"]) + 1   # hold middle to hold middle, the lead-in, the end
    assert (int(driver["plans_on_time"]), int(driver["plans_late"]), int(driver["plans_stale"])) == (
        report["plans_sent"], 0, 0)
    assert driver["fault"] == "none"


def test_every_posture_held_is_found_settled_and_the_fit_runs(run):
    options, report = run
    recording = recording_from_bag(options.bag)
    holds = np.array(report["holds_s"])
    assert recording.robot_time_s >= holds[-1, 1] - holds[0, 0]
    # The recorded commands are the schedule's: each hold's goal is constant over the hold.
    for start, end in holds:
        inside = (recording.command_times_s >= start) & (recording.command_times_s <= end)
        assert np.count_nonzero(inside) >= 2
        assert np.ptp(recording.commands_rad[inside], axis=0).max() < 1e-12
    nominal = load_description()
    postures, _ = extract(recording, nominal.motor.rad_per_pulse)
    assert len(postures) == len(holds)
    for posture, (start, end) in zip(postures, holds):
        assert start < np.mean(posture.window_s) < end + TAIL_S, (posture.window_s, start, end)
        assert np.all(posture.current_a > 0.0), posture.current_a   # every cable pulls on its motor
    held_out = np.arange(len(postures)) == len(postures) - 1
    result = calibrate(nominal, nominal_calibration(nominal), postures, [], held_out, "test", "test", min_postures=1)
    residuals = result.report["held_out_residuals"]
    assert residuals["count"] == 1
    assert residuals["calibrated"]["vision_rms_deg"] < 0.5 * residuals["nominal"]["vision_rms_deg"], residuals


def test_with_frames_only_in_the_settled_windows_every_posture_is_still_found(tmp_path):
    """``frames_in_windows_only`` (the demo's static calibration): the camera's acquisition is stopped but around
    each hold's end, where the extraction's window lies; every vision estimate is of a frame taken there (the last
    hold's window runs to the end of the run), there are fewer of them, and every posture held is still found
    settled, each with the frames the extraction asks."""
    options, report = _record(tmp_path, dynamic=False, frames_in_windows_only=True)
    recording = recording_from_bag(options.bag)
    ends = np.array(report["holds_s"])[:, 1]
    windows = np.stack([ends - ACQUISITION_BEFORE_HOLD_END_S, ends + ACQUISITION_AFTER_HOLD_END_S], axis=1)
    windows[-1, 1] = np.inf
    frames = recording.vision_times_s
    late = 2 * CHUNK_S + 0.005   # the conductor acts on its chunks' ends, one chunk may be released ahead; a tick
    inside = np.any((frames[:, None] >= windows[:, 0] - 1e-9) & (frames[:, None] <= windows[:, 1] + late), axis=1)
    assert frames.size and np.all(inside), frames[~inside]
    assert frames.size < 20.0 * recording.robot_time_s / 2      # under half a full-time camera's frames
    postures, _ = extract(recording, load_description().motor.rad_per_pulse)
    assert len(postures) == len(ends)
    assert all(posture.frames >= 3 for posture in postures)
