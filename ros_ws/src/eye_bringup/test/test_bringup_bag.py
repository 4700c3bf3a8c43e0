"""Bag I/O core: rclpy-serialized messages of every graph type, written with rosbags, read back three ways."""

from __future__ import annotations

import time

import numpy as np
import pytest
import yaml
from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import QuaternionStamped
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import Stores, get_typestore
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image, JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from eye_bringup.bag import BagError, BagReader, BagWriter, exact_cdr, make_qos
from eye_description.frames import MUSCLES


def graph_messages():
    """One message of each type the eye graph uses, with non-trivial content."""
    stamp = Time(sec=12, nanosec=345_678_901)
    states = JointState(name=list(MUSCLES), position=[0.1 * i for i in range(6)])  # velocity/effort empty: padded
    states.header.stamp = stamp
    full = JointState(name=list(MUSCLES), position=[0.1] * 6, velocity=[0.2] * 6, effort=[0.3] * 6)
    image = Image(height=4, width=6, encoding="rgb8", step=18, data=bytes(range(72)))
    image.header.frame_id = "eye_camera_optical"
    info = CameraInfo(height=480, width=640, distortion_model="plumb_bob", d=[0.01, -0.02, 0.0, 0.0, 0.0])
    info.k = [500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0]
    orientation = QuaternionStamped()
    orientation.header.frame_id = "head"
    orientation.quaternion.z, orientation.quaternion.w = np.sin(0.1), np.cos(0.1)
    trajectory = JointTrajectory(joint_names=list(MUSCLES), points=[
        JointTrajectoryPoint(positions=[0.01 * k] * 6, time_from_start=Duration(sec=0, nanosec=2_000_000 * k))
        for k in range(5)])
    diagnostics = DiagnosticArray(status=[DiagnosticStatus(level=DiagnosticStatus.WARN, name="driver", message="hot",
                                                           values=[KeyValue(key="temperature_c", value="61")])])
    return {
        "/eye/motor_states": (states, "sensor_msgs/msg/JointState"),
        "/eye/cable_tensions": (full, "sensor_msgs/msg/JointState"),
        "/eye_camera/image_raw": (image, "sensor_msgs/msg/Image"),
        "/eye_camera/camera_info": (info, "sensor_msgs/msg/CameraInfo"),
        "/eye/orientation": (orientation, "geometry_msgs/msg/QuaternionStamped"),
        "/eye/motor_trajectory": (trajectory, "trajectory_msgs/msg/JointTrajectory"),
        "/diagnostics": (diagnostics, "diagnostic_msgs/msg/DiagnosticArray"),
        "/clock": (Clock(clock=stamp), "rosgraph_msgs/msg/Clock"),
    }


def test_rclpy_padding_is_what_rosbags_refuses_and_exact_cdr_removes_it():
    store = get_typestore(Stores.ROS2_JAZZY)
    raw = serialize_message(JointState(name=["MR"], position=[1.0]))
    with pytest.raises(Exception, match="size mismatch"):
        store.deserialize_cdr(raw, "sensor_msgs/msg/JointState")
    exact = exact_cdr(store, "sensor_msgs/msg/JointState", raw)
    assert len(exact) < len(raw)
    assert list(store.deserialize_cdr(exact, "sensor_msgs/msg/JointState").position) == [1.0]
    assert list(deserialize_message(bytes(exact), JointState).position) == [1.0]
    with pytest.raises(BagError, match="encapsulation"):
        exact_cdr(store, "sensor_msgs/msg/JointState", b"\x07\x07\x00\x00")
    with pytest.raises(BagError, match="does not decode"):
        exact_cdr(store, "sensor_msgs/msg/JointState", raw[:20])


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_graph_messages_round_trip_through_rosbags_and_rclpy(tmp_path, storage):
    messages = graph_messages()
    path = tmp_path / "bag"
    with BagWriter(path, storage, custom_data={"profile": "sim"}) as writer:
        for topic, (_, msgtype) in messages.items():
            writer.add_topic(topic, msgtype, [make_qos(reliable=topic != "/eye_camera/image_raw")])
        for k, (topic, (msg, _)) in enumerate(messages.items()):
            writer.write(topic, 1_000_000_000 + k, serialize_message(msg))

    with BagReader(path) as reader:
        assert reader.custom_data["profile"] == "sim"
        assert {t: i.msgtype for t, i in reader.topics.items()} == {t: m for t, (_, m) in messages.items()}
        stored = list(reader.messages())
        assert [m.topic for m in stored] == list(messages)
        assert [m.timestamp_ns for m in stored] == [1_000_000_000 + k for k in range(len(messages))]
        for message in stored:
            original, _ = messages[message.topic]
            assert deserialize_message(message.raw, type(original)) == original
            reader.deserialize(message)  # rosbags alone accepts every stored buffer
        states = reader.deserialize(stored[0])
        assert list(states.name) == list(MUSCLES) and states.header.stamp.nanosec == 345_678_901
        image = reader.deserialize(stored[2])
        assert bytes(image.data) == bytes(range(72))
        assert reader.topics["/eye_camera/image_raw"].qos[0].reliability.name == "BEST_EFFORT"

    metadata = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert metadata["version"] == 9
    assert metadata["storage_identifier"] == storage
    topic = next(t["topic_metadata"] for t in metadata["topics_with_message_count"]
                 if t["topic_metadata"]["name"] == "/eye/motor_states")
    qos = topic["offered_qos_profiles"][0]  # Jazzy (v9) form: a list of mappings, durations as sec/nsec
    assert qos["reliability"] == "reliable" and qos["durability"] == "volatile"
    assert qos["deadline"] == {"sec": 9223372036, "nsec": 854775807}
    assert topic["type_description_hash"].startswith("RIHS01_")


def test_mcap_bag_opens_with_the_independent_mcap_reader(tmp_path):
    from mcap.reader import make_reader

    messages = graph_messages()
    with BagWriter(tmp_path / "bag") as writer:
        for topic, (msg, msgtype) in messages.items():
            writer.add_topic(topic, msgtype, [make_qos()])
            writer.write(topic, 5, serialize_message(msg))
    (mcap_file,) = (tmp_path / "bag").glob("*.mcap")
    with open(mcap_file, "rb") as stream:
        reader = make_reader(stream)
        assert reader.get_header().profile == "ros2"
        seen = {channel.topic: (schema.name, channel.message_encoding) for schema, channel, _ in reader.iter_messages()}
    assert seen == {t: (m, "cdr") for t, (_, m) in messages.items()}


def test_writer_refuses_unknown_topics_and_types(tmp_path):
    with BagWriter(tmp_path / "bag") as writer:
        with pytest.raises(BagError, match="not in the Jazzy typestore"):
            writer.add_topic("/x", "eye_msgs/msg/Nothing")
        with pytest.raises(BagError, match="not added"):
            writer.write("/y", 0, serialize_message(Clock()))
        writer.add_topic("/c", "rosgraph_msgs/msg/Clock")
        with pytest.raises(BagError, match="already recorded"):
            writer.add_topic("/c", "sensor_msgs/msg/JointState")
    with pytest.raises(BagError, match="storage must be one of"):
        BagWriter(tmp_path / "other", "rosbag1")


def test_eye_bag_info_and_bench_report_what_was_written(tmp_path, capsys):
    import json

    from eye_bringup import bag_cli

    messages = graph_messages()
    with BagWriter(tmp_path / "bag", "sqlite3", custom_data={"profile": "sim"}) as writer:
        for k, (topic, (msg, msgtype)) in enumerate(messages.items()):
            writer.add_topic(topic, msgtype, [make_qos(reliable=k % 2 == 0)])
            writer.write(topic, 1_000 + k, serialize_message(msg))
    assert bag_cli.main(["info", str(tmp_path / "bag"), "--json"]) == 0
    described = json.loads(capsys.readouterr().out)
    assert described["version"] == 9 and described["storage"] == "sqlite3"
    assert described["message_count"] == len(messages) and described["custom_data"] == {"profile": "sim"}
    assert described["topics"]["/eye/cable_tensions"]["qos"] == [{"reliability": "best_effort",
                                                                  "durability": "volatile"}]
    assert bag_cli.main(["bench", "--states", "50", "--images", "3", "--json"]) == 0
    timed = json.loads(capsys.readouterr().out)
    assert timed["joint_state"]["messages"] == 50 and timed["image_640x480_rgb8"]["messages"] == 3
    assert bag_cli.main(["info", str(tmp_path / "missing")]) == 1


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_a_bag_whose_writer_died_after_a_flush_is_recovered_up_to_the_flush(tmp_path, storage):
    import shutil

    from eye_bringup.bag import recover

    messages = graph_messages()
    writer = BagWriter(tmp_path / "live", storage)
    for topic, (_, msgtype) in messages.items():
        writer.add_topic(topic, msgtype, [make_qos(reliable=topic != "/eye_camera/image_raw")])
    for k in range(50):
        for topic, (msg, _) in messages.items():
            writer.write(topic, 1_000 + k, serialize_message(msg))
    writer.flush()
    writer.write("/clock", 9_999, serialize_message(Clock()))  # after the flush: lost with the process
    shutil.copytree(tmp_path / "live", tmp_path / "killed")  # the disk as a SIGKILL leaves it: no metadata
    writer.close()
    assert not (tmp_path / "killed" / "metadata.yaml").exists()
    with pytest.raises(BagError, match="cannot open bag"):
        BagReader(tmp_path / "killed")
    counts = recover(tmp_path / "killed", tmp_path / "recovered").counts
    assert counts == {topic: 50 for topic in messages}
    from eye_bringup import bag_cli
    assert bag_cli.main(["recover", str(tmp_path / "killed"), "--out", str(tmp_path / "again")]) == 0
    with BagReader(tmp_path / "again") as again:
        assert again.message_count == 50 * len(messages)
    with BagReader(tmp_path / "recovered") as reader:
        assert reader.topics["/eye_camera/image_raw"].qos[0].reliability.name == "BEST_EFFORT"
        stored = list(reader.messages(["/eye/motor_states"]))
        assert [m.timestamp_ns for m in stored] == list(range(1_000, 1_050))
        assert deserialize_message(stored[0].raw, JointState) == messages["/eye/motor_states"][0]


def test_recovery_of_a_truncated_mcap_keeps_the_complete_chunks(tmp_path):
    import shutil

    from eye_bringup.bag import recover

    writer = BagWriter(tmp_path / "live")
    writer.add_topic("/eye/motor_states", "sensor_msgs/msg/JointState", [make_qos()])
    sizes = []
    for chunk in range(3):
        for k in range(20):
            writer.write("/eye/motor_states", chunk * 100 + k, serialize_message(JointState(position=[float(k)])))
        writer.flush()
        sizes.append(next((tmp_path / "live").glob("*.mcap")).stat().st_size)
    shutil.copytree(tmp_path / "live", tmp_path / "killed")
    writer.close()
    (mcap_file,) = (tmp_path / "killed").glob("*.mcap")
    mcap_file.write_bytes(mcap_file.read_bytes()[:(sizes[1] + sizes[2]) // 2])  # the third chunk cut mid-record
    recovery = recover(tmp_path / "killed", tmp_path / "recovered")
    # The two complete chunks, then the whole messages of the cut one up to the cut (it is uncompressed,
    # so each of its records stands on its own); the cut message is reported as the truncated tail.
    with BagReader(tmp_path / "recovered") as reader:
        stamps = [m.timestamp_ns for m in reader.messages()]
    assert stamps[:40] == list(range(20)) + list(range(100, 120))
    assert 0 < len(stamps) - 40 < 20 and stamps[40:] == list(range(200, 200 + len(stamps) - 40))
    assert recovery.corrupt == {} and recovery.skipped == {"truncated last record": 1}


def test_queued_writer_flushes_on_its_own_period(tmp_path):
    from eye_bringup.bag import QueuedBagWriter, recover

    live = tmp_path / "live"
    queued = QueuedBagWriter(lambda: BagWriter(live), flush_period_s=0.05)
    queued.add_topic("/clock", "rosgraph_msgs/msg/Clock", [make_qos()])
    for k in range(30):
        queued.put("/clock", "rosgraph_msgs/msg/Clock", (), k, serialize_message(Clock()))

    def recovered() -> int:
        out = tmp_path / f"probe_{time.monotonic_ns()}"
        return recover(live, out).counts.get("/clock", 0)
    deadline = time.monotonic() + 60
    while recovered() != 30:
        assert time.monotonic() < deadline, "the queued writer never flushed"
        time.sleep(0.05)
    queued.close()


def _write_bag(path: Path, storage: str, stamps, topic="/eye/motor_states") -> None:
    with BagWriter(path, storage) as writer:
        writer.add_topic(topic, "sensor_msgs/msg/JointState", [make_qos()])
        for k in stamps:
            writer.write(topic, k, serialize_message(JointState(position=[float(k)])))
            if k % 20 == 19:
                writer.flush()  # one MCAP chunk per 20 messages


@pytest.mark.parametrize("damage, lost", [("overwrite", [20]), ("length", [])])
def test_recover_skips_corrupt_records_and_messages_that_do_not_decode(tmp_path, capsys, damage, lost):
    """``overwrite``: the second chunk's head and its first message's start become 0xFF bytes (no MCAP opcode);
    ``length``: only the second chunk's length field is garbage. Both times the first message's CDR header is too."""
    from mcap.reader import make_reader

    from eye_bringup import bag_cli
    from eye_bringup.bag import recover

    _write_bag(tmp_path / "live", "mcap", range(60))
    (mcap_file,) = (tmp_path / "live").glob("*.mcap")
    with open(mcap_file, "rb") as stream:
        first, second = (c.chunk_start_offset for c in make_reader(stream).get_summary().chunk_indexes[:2])
    data = bytearray(mcap_file.read_bytes())
    if damage == "overwrite":
        data[second:second + 9 + 40 + 11] = b"\xff" * 60
    else:
        data[second + 1:second + 9] = (2**40).to_bytes(8, "little")
    record = first + 9 + 40  # the first chunk's records (uncompressed: an empty compression name)
    while data[record] != 0x05:  # skip the chunk's schema and channel records
        record += 9 + int.from_bytes(data[record + 1:record + 9], "little")
    payload = record + 9 + 22
    assert data[payload:payload + 2] == b"\x00\x01"
    data[payload:payload + 2] = b"\x07\x07"  # an encapsulation header that no CDR has
    (tmp_path / "corrupt").mkdir()
    (tmp_path / "corrupt" / mcap_file.name).write_bytes(bytes(data))
    recovery = recover(tmp_path / "corrupt", tmp_path / "recovered")
    assert recovery.corrupt == {"corrupt record": 1, "message that does not decode": 1}
    with BagReader(tmp_path / "recovered") as reader:
        positions = [reader.deserialize(m).position[0] for m in reader.messages()]
    assert positions == [float(k) for k in range(1, 60) if k not in lost]
    assert bag_cli.main(["recover", str(tmp_path / "corrupt"), "--out", str(tmp_path / "again")]) == 1
    assert "corrupt record" in capsys.readouterr().err


@pytest.mark.parametrize("storage, suffix", [("mcap", "mcap"), ("sqlite3", "db3")])
def test_recover_reads_every_storage_file_of_a_split_bag_in_order(tmp_path, storage, suffix):
    from eye_bringup.bag import recover

    split = tmp_path / "split"
    split.mkdir()
    for index in range(11):  # _10 sorts after _9, not after _1
        _write_bag(tmp_path / f"part{index}", storage, range(10 * index, 10 * index + 10))
        (source,) = (tmp_path / f"part{index}").glob(f"*.{suffix}")
        source.rename(split / f"split_{index}.{suffix}")
    recovery = recover(split, tmp_path / "recovered")
    assert recovery.files == [f"split_{index}.{suffix}" for index in range(11)]
    assert recovery.counts == {"/eye/motor_states": 110} and recovery.corrupt == {}
    with BagReader(tmp_path / "recovered") as reader:
        assert [m.timestamp_ns for m in reader.messages()] == list(range(110))


def test_a_flush_is_durable_the_file_and_its_directory_are_fsynced(tmp_path, monkeypatch):
    import os

    synced = []
    real_fsync = os.fsync

    def fsync(descriptor):
        synced.append(os.path.realpath(f"/proc/self/fd/{descriptor}"))
        real_fsync(descriptor)

    monkeypatch.setattr(os, "fsync", fsync)
    writer = BagWriter(tmp_path / "bag")
    writer.add_topic("/clock", "rosgraph_msgs/msg/Clock", [make_qos()])
    writer.write("/clock", 1, serialize_message(Clock()))
    writer.flush()
    (mcap_file,) = (tmp_path / "bag").glob("*.mcap")
    assert synced == [str(mcap_file), str(tmp_path / "bag")]
    writer.close()


def _queued(tmp_path, **options):
    from eye_bringup.bag import QueuedBagWriter

    reports = {"failure": [], "warning": []}
    writer = QueuedBagWriter(lambda: BagWriter(tmp_path / "bag"), flush_period_s=0.05,
                             on_failure=reports["failure"].append, on_warning=reports["warning"].append, **options)
    writer.add_topic("/clock", "rosgraph_msgs/msg/Clock", [make_qos()])
    return writer, reports


def _put(writer, count, start=0):
    for k in range(start, start + count):
        writer.put("/clock", "rosgraph_msgs/msg/Clock", (), k, serialize_message(Clock()))


def test_a_storage_failure_stops_the_writer_at_once_and_counts_every_unsaved_message(tmp_path, monkeypatch):
    import errno

    from eye_bringup.bag import McapWriter, recover

    writer, reports = _queued(tmp_path)
    _put(writer, 30)
    deadline = time.monotonic() + 30
    while writer.stats.durable < 30:  # flushed durably
        assert time.monotonic() < deadline
        time.sleep(0.01)

    def disk_full(self):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(McapWriter, "close_chunk", disk_full)
    _put(writer, 20, start=30)
    while not writer.failed:
        assert time.monotonic() < deadline, "the failure was not noticed"
        time.sleep(0.01)
    _put(writer, 5, start=50)  # after the failure: refused and counted
    stats = writer.close()
    assert "No space left on device" in stats.failure
    assert stats.received == 55 and stats.durable == 30 and stats.dropped == 25
    assert len(reports["failure"]) >= 1 and "20 of 50 messages not saved" in reports["failure"][0]
    # What was durable is still there for recover (the metadata could not be written: close failed too).
    assert any("eye-bag recover" in report for report in reports["failure"])
    monkeypatch.undo()  # the disk has room again
    assert recover(tmp_path / "bag", tmp_path / "recovered").counts == {"/clock": 30}


def test_low_disk_space_warns_then_stops_the_bag_cleanly(tmp_path):
    from eye_bringup.bag import BagError, DiskLimits

    free = [10 << 30]
    writer, reports = _queued(tmp_path, disk=DiskLimits(warn_bytes=5 << 30, stop_bytes=1 << 30),
                              disk_free=lambda path: free[0])
    _put(writer, 10)
    free[0] = 3 << 30
    deadline = time.monotonic() + 30
    while not reports["warning"]:
        assert time.monotonic() < deadline
        time.sleep(0.01)
    assert "3072 MiB free" in reports["warning"][0] and writer.stats.low_disk
    free[0] = 512 << 20
    while not writer.failed:
        assert time.monotonic() < deadline
        time.sleep(0.01)
    _put(writer, 3, start=10)
    stats = writer.close()
    assert "only 512 MiB free" in stats.failure and stats.dropped == 3 and stats.durable == 10
    with BagReader(tmp_path / "bag") as reader:  # closed cleanly: metadata written
        assert reader.message_count == 10
    with pytest.raises(BagError, match="only 0 MiB free"):
        _queued(tmp_path / "full", disk_free=lambda path: 0)


def test_eye_bag_tension_replays_the_driver_s_monitor_on_a_recorded_run(tmp_path, capsys):
    """A run recorded as a lockstep graph records it: the driver's readings of the fake bus coupled to the plant's
    eye, stamped with the cycle's time, and the plant's tensions at the same stamps. MR and LR wound against each
    other on cables 4x stiffer than described. Recorded with the driver on the firmware cap alone, the replay
    latches the over-tension that the driver with its monitor latches on the same run, at the same reading and
    with the same words, and compares every estimate with the plant's tension."""
    import dataclasses
    import json

    from eye_bringup import bag_cli
    from eye_description.description import load_description
    from eye_dynamixel_driver.driver import DriverConfig, DynamixelDriver
    from eye_dynamixel_driver.fake_bus import EmulatedClock, FakeBus
    from eye_dynamixel_driver.port import open_port
    from eye_plant_sim.dynamics import EyeModel, step

    description = load_description(with_camera=False)
    stiff = dataclasses.replace(description, cables=dataclasses.replace(
        description.cables, stiffness_n_per_m=4.0 * description.cables.stiffness_n_per_m))

    def run(monitored: bool, writer=None):
        """0.15 s at rest, then 0.2 s winding (the tension passes 20 N within 0.1 s); the driver's fault."""
        clock = EmulatedClock()
        bus = FakeBus(baud_bps=1_000_000, clock=clock)
        driver = DynamixelDriver(open_port("fake", 1_000_000, fake_bus=bus), DriverConfig.from_description(
            description, write_firmware_settings=True, watchdog_s=2.54,
            **({} if monitored else {"tension_limits": None})), clock=clock)
        driver.bring_up()
        eye = EyeModel.from_description(stiff)
        rotation, omega = np.eye(3), np.zeros(3)
        for k in range(70):
            if k >= 30 and driver.fault is None:
                driver.command(MUSCLES, [1.5, 1.5, 0.0, 0.0, 0.0, 0.0])
            clock.now += 0.005
            state = driver.cycle()
            for _ in range(5):
                bus.set_load_torque(eye.tensions(rotation, bus.motors.position_rad) * eye.spindle_radius_m)
                rotation, omega, _ = step(eye, rotation, omega, np.asarray(bus.motors.position_rad, float), 1e-3)
            if writer is not None:
                stamp = Time(sec=int(clock.now), nanosec=round(clock.now % 1 * 1e9))
                for topic, position, velocity, effort in (
                        ("/eye/motor_states", state.position_rad, state.velocity_rad_s, state.current_a),
                        ("/eye/cable_tensions", [], [], eye.tensions(rotation, bus.motors.position_rad))):
                    msg = JointState(name=list(MUSCLES), position=list(position), velocity=list(velocity),
                                     effort=[float(v) for v in effort])
                    msg.header.stamp = stamp
                    writer.write(topic, k * 5_000_000, serialize_message(msg))
        return driver.fault

    with BagWriter(tmp_path / "run") as writer:
        for topic in ("/eye/motor_states", "/eye/cable_tensions"):
            writer.add_topic(topic, "sensor_msgs/msg/JointState", [make_qos()])
        assert run(monitored=False, writer=writer) is None
    live = run(monitored=True)
    assert bag_cli.main(["tension", str(tmp_path / "run"), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["readings"] == 70 and live is not None and live.kind == "over_tension"
    assert result["latched"]["kind"] == "over_tension" and result["latched"]["t_s"] == pytest.approx(live.detected_s)
    assert result["latched"]["message"] in live.message
    assert result["error_n"]["compared"] == 70 * 6 and result["error_n"]["max"] < description.cables.breaking_tension_n
