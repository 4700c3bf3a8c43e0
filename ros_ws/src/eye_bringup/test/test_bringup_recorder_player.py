"""Recorder and player over real DDS: nothing lost, bags complete after SIGINT/SIGTERM, faithful replay."""

from __future__ import annotations

import re
import signal
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import QuaternionStamped
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Image, JointState

from eye_bringup.bag import BagReader, BagWriter, make_qos
from eye_description.frames import MUSCLES

pytestmark = pytest.mark.dds


def diagnostics_watcher(node):
    """Latest recorder diagnostics as a dict of key → value."""
    latest = {}

    def on_diagnostics(msg):
        for status in msg.status:
            if status.name == "eye_bringup: recorder":
                latest.clear()
                latest.update({kv.key: kv.value for kv in status.values})

    node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, 10)
    return latest


def joint_state(k: int) -> JointState:
    msg = JointState(name=list(MUSCLES), position=[k * 1e-3 + i for i in range(6)])
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * 1_000_000, 1_000_000_000)
    return msg


def camera_image(k: int, width: int = 640, height: int = 480) -> Image:
    msg = Image(height=height, width=width, encoding="rgb8", step=3 * width)
    msg.data = np.full(3 * width * height, k % 256, np.uint8).tobytes()
    msg.header.frame_id = "eye_camera_optical"
    return msg


@pytest.mark.parametrize("stop_signal, storage", [(signal.SIGINT, "mcap"), (signal.SIGTERM, "sqlite3")])
def test_recorder_bag_cut_short_by_a_signal_is_complete(ros_node, ros_run, wait_for, tmp_path, stop_signal, storage):
    bag = tmp_path / "run"
    recorder = ros_run("eye_bringup", "recorder", "--ros-args", "-p", f"output:={bag}", "-p", f"storage:={storage}",
                       "-p", "topics:=[eye/motor_states, eye/orientation, eye_camera/image_raw]",
                       "-p", "metadata:=[profile=sim, min_tension_n=0.5]")
    diagnostics = diagnostics_watcher(ros_node)
    qos = QoSProfile(depth=200)
    states = ros_node.create_publisher(JointState, "eye/motor_states", qos)
    images = ros_node.create_publisher(Image, "eye_camera/image_raw", QoSProfile(
        depth=50, reliability=ReliabilityPolicy.BEST_EFFORT))
    ros_node.create_publisher(QuaternionStamped, "eye/orientation", qos)  # present but silent: recorded as empty
    wait_for(lambda: states.get_subscription_count() and images.get_subscription_count(), 60, "recorder subscriptions")
    for k in range(300):
        states.publish(joint_state(k))
        if k % 30 == 0:
            images.publish(camera_image(k, 64, 48))
        time.sleep(0.001)
    wait_for(lambda: diagnostics.get("count /eye/motor_states") == "300", 60, "300 recorded motor states")
    assert recorder.stop(stop_signal) == 0, recorder.log_path.read_text()

    with BagReader(bag) as reader:
        assert reader.custom_data["min_tension_n"] == "0.5"
        assert reader.topics["/eye/motor_states"].count == 300
        assert reader.topics["/eye/motor_states"].qos[0].reliability.name == "RELIABLE"
        assert reader.topics["/eye_camera/image_raw"].qos[0].reliability.name == "BEST_EFFORT"
        stored = list(reader.messages(["/eye/motor_states"]))
        positions = [reader.deserialize(m).position[0] for m in stored]  # rosbags alone
        assert positions == pytest.approx([k * 1e-3 for k in range(300)])
        assert deserialize_message(stored[-1].raw, JointState) == joint_state(299)  # and rclpy
        assert np.all(np.diff([m.timestamp_ns for m in stored]) >= 0)
        assert 1 <= reader.topics["/eye_camera/image_raw"].count <= 10
        assert reader.topics["/eye/orientation"].count == 0  # subscribed, silent: in the bag, empty
    assert "/eye/motor_states: 300" in recorder.log_path.read_text()


def test_recorder_and_player_refuse_bad_parameters_with_a_reason(ros_run, wait_for, tmp_path):
    recorder = ros_run("eye_bringup", "recorder", "--ros-args", "-p", f"output:={tmp_path / 'x'}",
                       "-p", "storage:=rosbag1")
    wait_for(lambda: recorder.process.poll() is not None, 60, "the recorder to exit")
    assert recorder.process.returncode == 2
    assert "storage must be one of" in recorder.output()
    player = ros_run("eye_bringup", "player", "--ros-args", "-p", f"bag:={tmp_path / 'no_bag'}")
    wait_for(lambda: player.process.poll() is not None, 60, "the player to exit")
    assert player.process.returncode == 2
    assert "cannot open bag" in player.output()


def synthetic_bag(path, count=200, period_ns=10_000_000):
    """A bag written directly with the core: motor states every 10 ms and an orientation every 50 ms."""
    t0 = 1_700_000_000_000_000_000
    with BagWriter(path) as writer:
        writer.add_topic("/eye/motor_states", "sensor_msgs/msg/JointState", [make_qos()])
        writer.add_topic("/eye/orientation", "geometry_msgs/msg/QuaternionStamped", [make_qos()])
        for k in range(count):
            stamp = t0 + k * period_ns
            state = joint_state(k)
            state.header.stamp.sec, state.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
            writer.write("/eye/motor_states", stamp, serialize_message(state))
            if k % 5 == 0:
                orientation = QuaternionStamped()
                orientation.header.stamp = state.header.stamp
                orientation.header.frame_id = "head"
                orientation.quaternion.z, orientation.quaternion.w = np.sin(k * 1e-3), np.cos(k * 1e-3)
                writer.write("/eye/orientation", stamp + 1_000_000, serialize_message(orientation))
    return t0


def test_player_to_recorder_round_trip_keeps_messages_order_stamps_and_timing(ros_run, wait_for, tmp_path):
    source, copy = tmp_path / "source", tmp_path / "copy"
    synthetic_bag(source)
    recorder = ros_run("eye_bringup", "recorder", "--ros-args", "-p", f"output:={copy}",
                       "-p", "topics:=[/eye/motor_states, /eye/orientation, /clock]")
    player = ros_run("eye_bringup", "player", "--ros-args", "-p", f"bag:={source}", "-p", "rate:=2.0",
                     "-p", "publish_clock:=true", "-p", "wait_for_subscribers_s:=60.0")
    wait_for(lambda: player.process.poll() is not None, 120, "the player to finish")
    assert player.process.returncode == 0, player.output()
    assert "playback finished: 240 messages published" in player.output()
    wait_for(lambda: "recording /eye/orientation" in recorder.output(), 10, "the recorder log")
    assert recorder.stop() == 0, recorder.log_path.read_text()

    with BagReader(source) as original, BagReader(copy) as replayed:
        for topic in ("/eye/motor_states", "/eye/orientation"):
            sent = list(original.messages([topic]))
            got = list(replayed.messages([topic]))
            assert [m.raw for m in got] == [m.raw for m in sent], topic  # same messages, same order, same stamps
            span_sent = (sent[-1].timestamp_ns - sent[0].timestamp_ns) / 1e9
            span_got = (got[-1].timestamp_ns - got[0].timestamp_ns) / 1e9
            assert span_got == pytest.approx(span_sent / 2.0, abs=0.25), topic  # original timing at rate 2
        clock = [replayed.deserialize(m).clock for m in replayed.messages(["/clock"])]
        clock_ns = np.array([c.sec * 1_000_000_000 + c.nanosec for c in clock])
        assert len(clock_ns) > 50 and np.all(np.diff(clock_ns) >= 0)
        t_first = next(original.messages()).timestamp_ns
        assert clock_ns[0] >= t_first and clock_ns[-1] == max(m.timestamp_ns for m in original.messages())


@pytest.mark.slow
def test_recorder_loses_nothing_at_1khz_joint_states_and_30hz_vga_images_for_60s(ros_node, ros_run, wait_for, tmp_path):
    bag = tmp_path / "long"
    recorder = ros_run("eye_bringup", "recorder", "--ros-args", "-p", f"output:={bag}",
                       "-p", "topics:=[eye/motor_states, eye_camera/image_raw]")
    diagnostics = diagnostics_watcher(ros_node)
    # Writer histories of 5 s, as a lab publishing for lossless recording would keep (a reliable
    # keep-last writer drops what a stalled reader has not acknowledged once its history wraps).
    states = ros_node.create_publisher(JointState, "eye/motor_states", QoSProfile(depth=5000))
    images = ros_node.create_publisher(Image, "eye_camera/image_raw", QoSProfile(depth=150))
    wait_for(lambda: states.get_subscription_count() and images.get_subscription_count(), 60, "recorder subscriptions")
    frames = [camera_image(k) for k in range(4)]
    sent_states = sent_images = 0
    start = time.perf_counter()
    while (now := time.perf_counter() - start) < 60.0:
        while sent_states < 1000 * now:
            states.publish(joint_state(sent_states))
            sent_states += 1
        if sent_images < 30 * now:
            images.publish(frames[sent_images % 4])
            sent_images += 1
        time.sleep(0.0005)
    wait_for(lambda: diagnostics.get("count /eye/motor_states") == str(sent_states)
             and diagnostics.get("count /eye_camera/image_raw") == str(sent_images), 120,
             f"{sent_states} states and {sent_images} images recorded (last diagnostics {diagnostics})")
    assert recorder.stop() == 0
    with BagReader(bag) as reader:
        assert reader.topics["/eye/motor_states"].count == sent_states
        assert reader.topics["/eye_camera/image_raw"].count == sent_images
    assert sent_states >= 59_000 and sent_images >= 1790
    print(f"recorded {sent_states} states and {sent_images} images; {recorder.log_path.read_text().splitlines()[-1]}")


def test_recorder_on_sim_time_stamps_replayed_messages_with_the_bags_clock(ros_run, wait_for, tmp_path):
    """player publish_clock + recorder use_sim_time: the copy's timestamps are the source's, at any rate."""
    source, copy = tmp_path / "source", tmp_path / "copy"
    synthetic_bag(source, count=100)
    recorder = ros_run("eye_bringup", "recorder", "--ros-args", "-p", f"output:={copy}", "-p", "use_sim_time:=true",
                       "-p", "topics:=[/eye/motor_states]")
    player = ros_run("eye_bringup", "player", "--ros-args", "-p", f"bag:={source}", "-p", "rate:=4.0",
                     "-p", "publish_clock:=true", "-p", "topics:=[/eye/motor_states]",
                     "-p", "wait_for_subscribers_s:=60.0")
    wait_for(lambda: player.process.poll() is not None, 120, "the player to finish")
    assert recorder.stop() == 0, recorder.log_path.read_text()
    with BagReader(source) as original, BagReader(copy) as replayed:
        sent = [m.timestamp_ns for m in original.messages(["/eye/motor_states"])]
        got = [m.timestamp_ns for m in replayed.messages(["/eye/motor_states"])]
    assert len(got) == len(sent)
    lag_ms = (np.array(got) - np.array(sent)) / 1e6
    # /clock ticks at 100 Hz wall (40 ms of bag time at rate 4) and with each message; the recorder's
    # clock may lag a message by the ticks still in flight on the other topic
    assert np.all(np.abs(lag_ms) <= 100.0), lag_ms
    assert np.median(np.abs(lag_ms)) <= 20.0


def test_recorder_without_a_topic_list_discovers_every_topic_and_its_type(ros_node, ros_run, wait_for, tmp_path):
    bag = tmp_path / "all"
    recorder = ros_run("eye_bringup", "recorder", "--ros-args", "-p", f"output:={bag}")
    diagnostics = diagnostics_watcher(ros_node)
    states = ros_node.create_publisher(JointState, "eye/motor_states", 10)
    orientation = ros_node.create_publisher(QuaternionStamped, "eye/orientation", 10)
    wait_for(lambda: states.get_subscription_count() and orientation.get_subscription_count(), 60, "subscriptions")
    for k in range(5):
        states.publish(joint_state(k))
        orientation.publish(QuaternionStamped())
    wait_for(lambda: diagnostics.get("count /eye/orientation") == "5" and diagnostics.get(
        "count /eye/motor_states") == "5", 60, "both topics recorded")
    assert recorder.stop() == 0
    with BagReader(bag) as reader:
        topics = reader.topics
    assert topics["/eye/motor_states"].msgtype == "sensor_msgs/msg/JointState"
    assert topics["/eye/orientation"].msgtype == "geometry_msgs/msg/QuaternionStamped"
    assert "/rosout" not in topics and "/parameter_events" not in topics


def test_a_recorder_killed_outright_leaves_a_bag_that_recover_rebuilds(ros_node, ros_run, wait_for, tmp_path):
    from eye_bringup.bag import recover

    bag = tmp_path / "killed"
    recorder = ros_run("eye_bringup", "recorder", "--ros-args", "-p", f"output:={bag}", "-p", "flush_period_s:=0.2",
                       "-p", "topics:=[eye/motor_states]")
    diagnostics = diagnostics_watcher(ros_node)
    states = ros_node.create_publisher(JointState, "eye/motor_states", QoSProfile(depth=500))
    wait_for(lambda: states.get_subscription_count(), 60, "the recorder's subscription")
    for k in range(300):
        states.publish(joint_state(k))
    wait_for(lambda: diagnostics.get("count /eye/motor_states") == "300", 60, "300 recorded motor states")
    probes = iter(range(10**6))
    wait_for(lambda: recover(bag, tmp_path / f"probe{next(probes)}").counts.get("/eye/motor_states") == 300, 60,
             "the recorder's periodic flush to reach the disk")
    assert recorder.stop(signal.SIGKILL) == -signal.SIGKILL
    assert not (bag / "metadata.yaml").exists()
    assert recover(bag, tmp_path / "recovered").counts == {"/eye/motor_states": 300}
    with BagReader(tmp_path / "recovered") as reader:
        positions = [reader.deserialize(m).position[0] for m in reader.messages()]
    assert positions == pytest.approx([k * 1e-3 for k in range(300)])


def diagnostics_status(node):
    """The recorder's latest DiagnosticStatus (level, message and values), as a dict filled in by a subscription."""
    latest = {}

    def on_diagnostics(msg):
        for status in msg.status:
            if status.name == "eye_bringup: recorder":
                latest.update(level=status.level, message=status.message,
                              values={kv.key: kv.value for kv in status.values})

    node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, 10)
    return latest


def test_a_real_write_failure_reports_error_at_once_closes_and_exits_non_zero(ros_node, wait_for, tmp_path):
    """The recorder runs under a 256 KiB file-size limit (RLIMIT_FSIZE): the first MCAP chunk of camera images
    written to disk fails with EFBIG, a real I/O error from the kernel."""
    import os
    import resource
    import subprocess

    from eye_bringup.graph import resolve_executable

    bag = tmp_path / "full"
    limit = 256 << 10

    def limit_file_size():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))  # CPython ignores SIGXFSZ: writes fail instead

    log = open(tmp_path / "recorder.log", "w+")
    process = subprocess.Popen([str(resolve_executable("eye_bringup", "recorder")), "--ros-args", "-p", f"output:={bag}",
                                "-p", "topics:=[eye_camera/image_raw]", "-p", "flush_period_s:=0.2"],
                               stdout=log, stderr=subprocess.STDOUT, preexec_fn=limit_file_size, env=os.environ.copy())
    try:
        status = diagnostics_status(ros_node)
        images = ros_node.create_publisher(Image, "eye_camera/image_raw", QoSProfile(depth=10))
        wait_for(lambda: images.get_subscription_count(), 60, "the recorder's subscription")
        for k in range(3):
            images.publish(camera_image(k))
        wait_for(lambda: status.get("level") == DiagnosticStatus.ERROR, 60, "ERROR on /diagnostics")
        assert status["message"].startswith("STOPPED: writing") and "File too large" in status["message"]
        assert process.wait(timeout=60) == 1
    finally:
        if process.poll() is None:
            process.kill()
        log.seek(0)
        output = log.read()
        log.close()
    assert "0 dropped" not in output, output
    # At the failure, every message in hand is unsaved (how many had arrived by then depends on timing); the
    # closing summary counts all three.
    assert re.search(r"recording stopped: .*; (\d+) of \1 messages not saved", output), output
    assert "(0 durable), 3 dropped" in output, output


def test_disk_space_thresholds_warn_and_refuse_to_start(ros_node, ros_run, wait_for, tmp_path):
    huge = str(1 << 29)  # MiB: more than any disk has free
    status = diagnostics_status(ros_node)
    refused = ros_run("eye_bringup", "recorder", "--ros-args", "-p", f"output:={tmp_path / 'refused'}",
                      "-p", f"disk_stop_mb:={huge}", "-p", f"disk_warn_mb:={huge}")
    warned = ros_run("eye_bringup", "recorder", "--ros-args", "-p", f"output:={tmp_path / 'warned'}",
                     "-p", f"disk_warn_mb:={huge}", "-p", "topics:=[eye/motor_states]")
    assert refused.process.wait(timeout=60) == 2
    assert "MiB free on the disk" in refused.output()
    wait_for(lambda: status.get("level") == DiagnosticStatus.WARN, 60, "WARN on /diagnostics")
    assert "disk low" in status["message"] and int(status["values"]["free_mb"]) > 0
    assert warned.stop() == 0


def test_messages_lost_before_the_recorder_are_counted_from_sequence_gaps(ros_node, ros_run, wait_for, tmp_path):
    """A keep-last-1 subscription that cannot keep up with a burst loses samples; DDS does not say so, the
    publisher's sequence numbers do: recorded + lost = published."""
    recorder = ros_run("eye_bringup", "recorder", "--ros-args", "-p", f"output:={tmp_path / 'gaps'}",
                       "-p", "queue_depth:=1", "-p", "topics:=[eye/motor_states]")
    status = diagnostics_status(ros_node)
    states = ros_node.create_publisher(JointState, "eye/motor_states", QoSProfile(
        depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
    wait_for(lambda: states.get_subscription_count(), 60, "the recorder's subscription")
    states.publish(joint_state(0))
    wait_for(lambda: status.get("values", {}).get("count /eye/motor_states") == "1", 60, "the first message")
    burst = 3000
    for k in range(1, burst + 1):
        states.publish(joint_state(k))
    time.sleep(1.0)
    states.publish(joint_state(burst + 1))  # a last one after the burst, which the recorder certainly takes

    def settled():
        values = status.get("values", {})
        return int(values.get("count /eye/motor_states", 0)) + int(values.get("lost_before_recorder", 0)) == burst + 2
    wait_for(settled, 60, "recorded + lost to add up to what was published")
    values = status["values"]
    print(f"burst of {burst}: recorded {values['count /eye/motor_states']}, lost {values['lost_before_recorder']}")
    assert int(values["lost_before_recorder"]) > 0 and status["level"] == DiagnosticStatus.ERROR
    assert values["lost /eye/motor_states"] == values["lost_before_recorder"]
    assert recorder.stop() == 0


def test_a_recorder_killed_while_recording_loses_at_most_one_flush_period(ros_node, ros_run, wait_for, tmp_path):
    """Motor states at 200 Hz for 1 s (five flush periods), the recorder SIGKILLed mid-stream: `eye-bag recover`
    gives back every message received more than one flush period (0.2 s) before the kill. (A flush is fsynced, so the same holds for a
    power cut; the kill test can only show what reached the file, not the disk.)"""
    from eye_bringup.bag import recover

    flush_s = 0.2
    bag = tmp_path / "killed"
    recorder = ros_run("eye_bringup", "recorder", "--ros-args", "-p", f"output:={bag}", "-p", f"flush_period_s:={flush_s}",
                       "-p", "topics:=[eye/motor_states]")
    diagnostics = diagnostics_watcher(ros_node)
    states = ros_node.create_publisher(JointState, "eye/motor_states", QoSProfile(depth=500))
    wait_for(lambda: states.get_subscription_count(), 60, "the recorder's subscription")
    states.publish(joint_state(0))
    wait_for(lambda: diagnostics.get("count /eye/motor_states") == "1", 60, "the first message recorded")
    sent_ns = []
    start = time.monotonic()
    sent = 200
    for k in range(1, sent + 1):  # 1 s at 200 Hz
        states.publish(joint_state(k))
        sent_ns.append(time.time_ns())
        time.sleep(max(0.0, start + k / 200.0 - time.monotonic()))
    killed_ns = time.time_ns()
    assert recorder.stop(signal.SIGKILL) == -signal.SIGKILL
    recovery = recover(bag, tmp_path / "recovered")
    with BagReader(tmp_path / "recovered") as reader:
        kept = {round(reader.deserialize(m).position[0] * 1e3) for m in reader.messages()}
    must_have = [k for k, sent in enumerate(sent_ns, start=1) if sent < killed_ns - flush_s * 1e9]
    missing = [k for k in must_have if k not in kept]
    print(f"killed after {sent} messages: {len(kept)} recovered, {sent - len(kept & set(range(1, sent + 1)))} lost "
          f"(flush period {flush_s} s = {int(flush_s * 200)} messages); skipped {recovery.skipped}")
    assert missing == [] and recovery.corrupt == {}


def test_the_player_never_publishes_command_topics_unless_they_are_named(ros_node, ros_run, wait_for, tmp_path):
    """A bag with motor trajectories, motor commands and targets, replayed beside a live robot, cannot move it."""
    from trajectory_msgs.msg import JointTrajectory

    from eye_bringup.bag import is_command_topic

    assert [t for t in ("/eye/motor_trajectory", "/eye/motor_commands", "/eye/target", "/eye/target_gaze",
                        "/lab/eye/target_gaze", "/eye/motor_states", "/eye/targets_seen_by_vision_x")
            if is_command_topic(t)] == ["/eye/motor_trajectory", "/eye/motor_commands", "/eye/target",
                                       "/eye/target_gaze", "/lab/eye/target_gaze", "/eye/targets_seen_by_vision_x"]
    source = tmp_path / "commands"
    with BagWriter(source) as writer:
        for topic, msgtype, message in (("/eye/motor_commands", "sensor_msgs/msg/JointState", joint_state(0)),
                                        ("/eye/motor_trajectory", "trajectory_msgs/msg/JointTrajectory",
                                         JointTrajectory(joint_names=list(MUSCLES))),
                                        ("/eye/target", "geometry_msgs/msg/QuaternionStamped", QuaternionStamped()),
                                        ("/eye/motor_states", "sensor_msgs/msg/JointState", joint_state(1))):
            writer.add_topic(topic, msgtype, [make_qos()])
            for k in range(20):
                writer.write(topic, 1_000_000_000 + k * 10_000_000, serialize_message(message))
    heard = {topic: ros_node.create_subscription(msgtype, topic, lambda msg, t=topic: counts.__setitem__(t, counts[t] + 1), 100)
             for topic, msgtype in (("/eye/motor_commands", JointState), ("/eye/motor_trajectory", JointTrajectory),
                                    ("/eye/target", QuaternionStamped), ("/eye/motor_states", JointState))}
    counts = dict.fromkeys(heard, 0)
    # Two players at once: one with the defaults, one that names /eye/motor_commands (only it may publish that).
    player = ros_run("eye_bringup", "player", "--ros-args", "-p", f"bag:={source}", "-p", "wait_for_subscribers_s:=5.0")
    named = ros_run("eye_bringup", "player", "--ros-args", "-p", f"bag:={source}", "-p", "wait_for_subscribers_s:=30.0",
                    "-p", "topics:=[/eye/motor_commands]")
    wait_for(lambda: player.process.poll() is not None and named.process.poll() is not None, 120,
             "the players to finish")
    assert "playback finished: 20 messages published" in player.output()
    assert "not playing the command topics ['/eye/motor_commands', '/eye/motor_trajectory', '/eye/target']" in player.output()
    assert "playback finished: 20 messages published" in named.output()
    wait_for(lambda: counts["/eye/motor_states"] == 20 and counts["/eye/motor_commands"] == 20, 30,
             "the motor states and the named command topic")
    assert counts == {"/eye/motor_commands": 20, "/eye/motor_trajectory": 0, "/eye/target": 0, "/eye/motor_states": 20}
