"""The sim graph in lockstep and in real time, over real DDS (issue 16).

- **Determinism**: two lockstep runs of the same short experiment (the demo's six-cable run, two
  saccades) record the same messages, byte for byte, on every topic of the simulation. Left
  out are the topics and fields that describe the host rather than the eye: ``/diagnostics``
  (rates, CPU, wall-clock stalls), ``/rosout`` and ``/parameter_events``, and the planner's
  ``plan_time_ms`` (the wall time the solver took). The bags' own log times are the recorder's
  clock when it received a message, which is simulated time but not the stamps themselves.
- **Real time under a stall**: the same graph on the host's clock, with the driver stopped for
  1.5 s by SIGSTOP (a host stall as a starved process sees it): its diagnostics go to WARN or
  ERROR, the plant counts input gaps, and the report of the bag gets the deadline-miss banner,
  naming the driver, with the timing-dependent sections marked.
"""

from __future__ import annotations

import os
import signal
import time

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray

from eye_bringup.analysis import PLANT_STATUS, analyze, summary_lines
from eye_bringup.bag import BagReader
from eye_bringup.demo import DemoOptions, run_six_cable
from eye_bringup.graph import GraphRunner, load_profile
from eye_bringup.report import write_report
from eye_description.rate_monitor import parse_rate_values

pytestmark = [pytest.mark.dds, pytest.mark.slow]

#: Topics that describe the host, not the simulation (module doc).
HOST_TOPICS = {"/diagnostics", "/rosout", "/parameter_events"}


def _messages(bag) -> dict[str, list[bytes]]:
    """Each topic's messages in order, the host-dependent ones left out, the planner's solve time blanked."""
    out: dict[str, list[bytes]] = {}
    with BagReader(bag) as reader:
        for message in reader.messages():
            if message.topic in HOST_TOPICS:
                continue
            raw = bytes(message.raw)
            if message.topic == "/eye/planner/status":
                status = reader.deserialize(message)
                raw = repr([(kv.key, kv.value) for kv in status.values if kv.key != "plan_time_ms"]).encode()
            out.setdefault(message.topic, []).append(raw)
    return out


def test_two_lockstep_runs_record_the_same_messages(tmp_path):
    rclpy.init()
    try:
        runs = [run_six_cable(DemoOptions(out=tmp_path / f"run{k}", saccades=2, loop_cycles=0), print)
                for k in range(2)]
    finally:
        rclpy.try_shutdown()
    first, second = (_messages(run["bag"]) for run in runs)
    assert set(first) == set(second)
    for topic in ("/eye/orientation", "/eye/cable_tensions", "/eye/motor_states", "/eye/motor_trajectory",
                  "/eye/target", "/eye_camera/image_raw", "/eye/vision/orientation"):
        assert len(first[topic]) > 0, topic
    differing = {topic: (len(first[topic]), len(second[topic])) for topic in first if first[topic] != second[topic]}
    assert not differing, f"topics whose messages differ between the runs (counts): {differing}"
    report = analyze(runs[0]["bag"])
    # The planner took each saccade's landing on the plant's stamps, in both runs alike (issue 11).
    loop = report.sections["closed_loop"]
    assert loop["status"] == "ok" and loop["trials"] == 3          # two saccades, the return to primary
    assert all(row["primary_decision"] == "within_threshold" and row["primary_miss_deg"] < 0.3
               for row in loop["items"])
    assert report.sections["timing"]["mode"] == "lockstep"
    assert not any(report.sections["timing"]["lockstep_violations"].values())


def _bus_cycle_gaps_ms(diagnostics: list) -> list[float]:
    """The driver's bus-cycle worst gap, ms, in each of its /diagnostics windows received so far."""
    gaps = []
    for array in list(diagnostics):
        for status in array.status:
            entry = parse_rate_values({kv.key: kv.value for kv in status.values}).get("bus_cycle")
            if status.name.startswith("dynamixel_driver") and entry is not None:
                gaps.append(float(entry["worst_gap_ms"]))
    return gaps


def _plant_counts(diagnostics: list, key: str) -> list[float]:
    """The plant's ``key`` (a count: ``accepted`` motor reports, ``input_gaps``) in each of its /diagnostics windows
    received so far."""
    return [float(kv.value) for array in list(diagnostics) for status in array.status
            if status.name == PLANT_STATUS for kv in status.values if kv.key == key]


def test_real_time_stall_is_reported_by_the_driver_the_plant_and_the_report(tmp_path, ros_probe):
    bag = tmp_path / "bag"
    profile = (load_profile("sim").select(exclude=("torsion_estimator", "saccade_planner")).real_time()
               .with_parameter("recorder", "output", str(bag))
               .with_parameter("plant_sim", "camera_rate_hz", 0.0)
               .with_parameter("plant_sim", "pulleys", "fixed"))   # the report learns the routing from the plant
    diagnostics = ros_probe.subscribe(DiagnosticArray, "/diagnostics")
    with GraphRunner(profile, sink=lambda line: None) as runner:
        # The stall must fall while the bus cycles and be reported before the graph stops: wait for the
        # driver's own windows (two before, one with the stall after), not for fixed times.
        # The plant must have the driver's reports before the stall: one that never had one has no newest
        # report to run past (DDS may match the plant to the driver's topic late on a loaded host).
        ros_probe.wait(lambda: len(_bus_cycle_gaps_ms(diagnostics)) >= 2 and bag.exists()
                       and max(_plant_counts(diagnostics, "accepted"), default=0.0) > 0, 120.0,
                       "two bus-cycle windows and the plant's accepted motor reports on /diagnostics, and the bag")
        driver = runner.running["dynamixel_driver"].process.pid
        os.kill(driver, signal.SIGSTOP)
        time.sleep(1.5)
        os.kill(driver, signal.SIGCONT)
        ros_probe.wait(lambda: max(_bus_cycle_gaps_ms(diagnostics)) > 1000.0
                       and max(_plant_counts(diagnostics, "input_gaps"), default=0.0) > 0, 60.0,
                       "the driver's window with the 1.5 s stall and the plant's input gaps on /diagnostics")
        time.sleep(1.0)                                   # the recorder writes what it has received
    report = analyze(bag)
    assert report.sections["bag"]["pulleys"] == "fixed"
    timing = report.sections["timing"]
    assert timing["mode"] == "real time"
    driver_rate = timing["rates"]["dynamixel_driver: bus: bus cycle"]
    assert driver_rate["windows_behind"] >= 1 and driver_rate["worst_gap_ms"] > 1000.0
    assert any(miss.startswith("dynamixel_driver: bus: bus cycle") for miss in timing["deadline_misses"])
    assert timing["plant"]["input_gaps"] > 0                # the plant ran past the newest report
    assert report.sections["tension"]["timing_invalid"]
    assert "DEADLINE MISSES" in summary_lines(report.sections)[-1]
    html = write_report(report, tmp_path / "report")["html"].read_text()
    assert "class='banner'" in html and "dynamixel_driver" in html
