"""`make demo`'s job, shortened: both graph runs, recorded, analysed, over real DDS (issue 7).

The demo runs in lockstep (its default), so what it checks does not depend on the machine's speed
or load. Checks what the demo promises: the saccades commanded through the planner node end within
0.5 deg of their targets, with no cable slack on the way; the vision estimate tracks the plant's torsion within 0.1 deg on both eyes
(after each motor cycle, and the markers over the whole six-cable run); the six-cable eye comes back
to its orientation after a closed motor path with every cable taut (elasticity); the bags open
with rosbags and with the independent MCAP reader; and the report files exist.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from eye_bringup.bag import BagReader

pytestmark = [pytest.mark.dds, pytest.mark.slow]


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    import subprocess
    import sys

    out = tmp_path_factory.mktemp("demo")
    run = subprocess.run([str(Path(sys.executable).parent / "eye-demo"), "--out", str(out), "--saccades", "6",
                          "--cycles", "2", "--inverse-cycles", "2", "--loop-cycles", "2",
                          "--mismatch-rounds", "0",   # the mismatched robot's graph: eye-demo's own (issue 11)
                          "--head-nice", "0"],   # its graphs are shorter than the moving-head segment
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stdout + run.stderr
    return out, run.stdout, json.loads((out / "demo.json").read_text())


def test_demo_prints_where_things_are_and_eight_summary_lines(demo):
    out, stdout, document = demo
    assert str(out / "demo.json") in stdout
    assert len(document["summary"]) == 8
    assert document["summary"][5].startswith("timing: six-cable lockstep") and "Nori lockstep" in document["summary"][5]
    assert document["summary"][6].startswith("moving head (5 deg at 1 Hz, 2 s) orientation RMS deg")
    assert document["summary"][7].startswith("VOR at 1 Hz: gain")
    for line in document["summary"]:
        assert line in stdout
    for report in ("report_six_cable", "report_nori"):
        for name in ("report.json", "report.html"):
            assert (out / report / name).is_file()
        assert list((out / report).glob("*.png")), f"{report} has no figures"


def test_saccades_through_the_planner_node_reach_their_targets(demo):
    _, _, document = demo
    final = document["six_cable"]["analysis"]["sections"]["final_error"]
    assert final["status"] == "ok" and final["targets"] >= 6
    assert final["orientation_error_deg"]["max"] < 0.5
    tension = document["six_cable"]["analysis"]["sections"]["tension"]
    assert tension["status"] == "ok" and tension["slack_events"] == 0, tension["events"]


def test_vision_tracks_the_plants_torsion_on_both_eyes(demo):
    _, _, document = demo
    nori = document["nori"]
    errors = np.subtract(nori["torsion_vision_deg"], nori["torsion_truth_deg"])
    assert len(errors) == 4 and np.all(np.abs(errors) < 0.1), errors
    # Pull-only model (22) on the shipped geometry: the cycles produce torsion, and the inverse path reverses it.
    truth = np.array(nori["torsion_truth_deg"])
    assert abs(truth[1]) > 0.1 and np.sign(truth[3] - truth[1]) == -np.sign(truth[1])
    assert np.all(np.abs(document["six_cable"]["loop_vision_torsion_error_deg"]) < 0.1)
    markers = document["six_cable"]["analysis"]["sections"]["torsion"]["estimates"]["/eye/vision/orientation"]
    assert markers["vision_error_deg"]["rms"] < 0.1


def test_six_cable_eye_returns_after_a_closed_motor_path(demo):
    _, _, document = demo
    assert np.all(np.array(document["six_cable"]["loop_return_error_deg"]) < 0.5)


def test_bags_open_with_rosbags_and_with_the_mcap_reader(demo):
    _, _, document = demo
    for run in ("six_cable", "nori"):
        bag = Path(document[run]["bag"])
        with BagReader(bag) as reader:
            counts = {topic: info.count for topic, info in reader.topics.items()}
        assert counts["/eye/orientation"] > 0 and counts["/eye_camera/image_raw"] > 0
        (mcap_file,) = bag.glob("*.mcap")
        with open(mcap_file, "rb") as stream:
            summary = make_reader(stream).get_summary()
        channels = {channel.topic for channel in summary.channels.values()}
        assert "/eye/motor_states" in channels and "/eye/vision/orientation" in channels


def test_the_moving_head_segment_fuses_better_than_either_sensor_and_the_vor_holds_the_gaze(demo):
    """The demo's moving-head segment (issue 13), the orientation benchmark (eye-torsion fusion) on the
    six-cable eye with its XM430s on a head swinging 5 deg at 1 Hz, its simulated BMI088s and its rendered
    camera measured by the markers 40-50 ms late: the fused estimate meets the issue's targets (RMS <= 0.05
    deg in fixation, <= 0.5 deg in saccades) and is below both gyro-only and vision-only in fixation, in
    saccades and at its worst; the VOR's gain at 1 Hz within the human 0.9-1.0 widened by 0.05 (one fitted
    cycle of a driven, noisy robot), as eye-plan vor's test holds it at 4 Hz."""
    _, _, document = demo
    fusion, vor = document["moving_head"]["fusion"], document["moving_head"]["vor"]
    fused, gyro, vision = fusion["fused"], fusion["gyro_only"], fusion["vision_only"]
    assert fusion["head_free"] and fusion["peak_speed_deg_s"] > 150.0
    assert fusion["samples_saccade"] > 50 and fusion["samples_fixation"] > 50
    assert fused["rms_fixation_deg"] <= 0.05 and fused["rms_saccade_deg"] <= 0.5
    for phase in ("rms_fixation_deg", "rms_saccade_deg", "max_deg"):
        assert fused[phase] < gyro[phase] and fused[phase] < vision[phase], phase
    assert fusion["vision_latency_ms"]["mean"] >= 40.0
    assert fusion["counters"]["vision_outliers"] == 0 and fusion["frames_with_markers"] == fusion["frames"]
    assert 0.85 < vor["gain"] < 1.05 and abs(vor["phase_deg"]) < 10.0
