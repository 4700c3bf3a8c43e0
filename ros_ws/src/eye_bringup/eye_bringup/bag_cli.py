"""``eye-bag``: inspect a bag without ROS (``info``, ``tension``), recover one, benchmark the recorder's writer.

``eye-bag info BAG [--json]`` lists storage, duration, topics with types, counts
and offered QoS, and the bag's custom_data (like ``ros2 bag info``).
``eye-bag recover BAG [--out DIR]`` rebuilds a complete bag from one whose
recorder was killed outright (no ``metadata.yaml``), from what reached the disk of
each of its storage files (a split bag's too), skipping corrupt records and saying
which; it exits 1 if it skipped a corrupt record (the bag is rebuilt all the same).
``eye-bag bench [--storage mcap|sqlite3] [--json]`` times the recorder's write
path on the host it runs on (CDR trim of rclpy-serialized bytes + rosbags write, through
the queued writer thread): 1 kHz-style JointState and 640×480 rgb8 images, and
prints messages/s and MB/s, to show the writer is not the recorder's bottleneck.
``eye-bag tension BAG [--json]`` replays the bag's ``eye/motor_states`` through the driver's tension monitor
(:class:`eye_dynamixel_driver.safety.TensionMonitor`, the description's limits) and lists what it would have
latched; where the bag holds the plant's ``eye/cable_tensions`` (a simulated run), it gives the estimate's
error against them. It runs the monitor on the readings alone: a bag holds neither the driver's goal writes
nor their times, so the position loop's current sawtooth between readings is not rebuilt
(:class:`eye_dynamixel_driver.safety.TensionModel`), and the replay approximates what the driver judged;
a lockstep bag's readings are at least free of scheduling jitter (stamped at the plant's steps).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import yaml

from eye_bringup.bag import BagError, BagReader, BagWriter, QueuedBagWriter, make_qos, recover


def info(path: str) -> dict:
    with BagReader(path) as reader:
        metadata = yaml.safe_load((Path(path) / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        return {"path": str(path), "version": metadata["version"], "storage": metadata["storage_identifier"],
                "duration_s": metadata["duration"]["nanoseconds"] / 1e9, "message_count": reader.message_count,
                "custom_data": reader.custom_data,
                "topics": {t: {"type": i.msgtype, "count": i.count,
                               "qos": [{"reliability": q.reliability.name.lower(),
                                        "durability": q.durability.name.lower()} for q in i.qos]}
                           for t, i in sorted(reader.topics.items())}}


def bench(storage: str, states: int, images: int) -> dict:
    import numpy as np
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Image, JointState

    state = serialize_message(JointState(name=["MR", "LR", "SR", "IR", "SO", "IO"], position=[0.1] * 6,
                                         velocity=[0.0] * 6, effort=[0.2] * 6))
    image = serialize_message(Image(height=480, width=640, encoding="rgb8", step=1920,
                                    data=np.zeros(640 * 480 * 3, np.uint8).tobytes()))
    results = {"storage": storage}
    with tempfile.TemporaryDirectory() as tmp:
        for label, raw, count, msgtype in (("joint_state", state, states, "sensor_msgs/msg/JointState"),
                                           ("image_640x480_rgb8", image, images, "sensor_msgs/msg/Image")):
            writer = QueuedBagWriter(lambda: BagWriter(Path(tmp) / label, storage))
            writer.add_topic("/t", msgtype, [make_qos()])
            start = time.perf_counter()
            for k in range(count):
                writer.put("/t", msgtype, (), k, raw)
            stats = writer.close()
            elapsed = time.perf_counter() - start
            results[label] = {"messages": stats.written, "seconds": elapsed, "messages_per_s": count / elapsed,
                              "mb_per_s": count * len(raw) / elapsed / 1e6, "message_bytes": len(raw)}
    results["needed"] = {"joint_state_messages_per_s": 1000, "image_mb_per_s": 30 * len(image) / 1e6}
    return results

def tension(path: str) -> dict:
    """The tension monitor replayed on the bag's motor states (module doc), against the plant's tensions if any:
    the fault the driver would have latched first, every reading the monitor objected to (it does not latch
    here), and the estimate's error (median of three, as the monitor judges it), N."""
    import numpy as np

    from eye_description.description import load_description
    from eye_dynamixel_driver.safety import TensionLimits, TensionModel, TensionMonitor

    description = load_description(with_camera=False)
    monitor = TensionMonitor(TensionModel.from_description(description), TensionLimits.from_description(description))
    truth, errors, problems, readings = {}, [], [], 0
    with BagReader(path) as reader:
        for message in reader.messages(["/eye/cable_tensions"]):
            msg = reader.deserialize(message)
            truth[(msg.header.stamp.sec, msg.header.stamp.nanosec)] = dict(zip(msg.name, msg.effort))
        for message in reader.messages(["/eye/motor_states"]):
            msg = reader.deserialize(message)
            readings += 1
            stamp_s = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
            found = monitor.update(stamp_s, msg.effort, msg.velocity, msg.position, list(msg.name))
            problems += [{"t_s": stamp_s, "kind": kind, "message": text} for _, kind, text in found]
            plant = truth.get((msg.header.stamp.sec, msg.header.stamp.nanosec))
            if plant is not None and set(plant) >= set(msg.name):
                errors.append(np.abs(monitor.filtered_n - [plant[name] for name in msg.name]))
    result = {"bag": str(path), "readings": readings, "latched": problems[0] if problems else None,
              "problems": len(problems), "kinds": sorted({p["kind"] for p in problems})}
    compared = np.array(errors).ravel()
    compared = compared[np.isfinite(compared)]
    if compared.size:
        result["error_n"] = {"compared": int(compared.size), "median": float(np.median(compared)),
                             "p99": float(np.percentile(compared, 99)), "max": float(compared.max())}
    return result


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="eye-bag", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    info_parser = sub.add_parser("info", help="describe a bag")
    info_parser.add_argument("bag")
    info_parser.add_argument("--json", action="store_true")
    recover_parser = sub.add_parser("recover", help="rebuild a bag whose recorder was killed")
    recover_parser.add_argument("bag")
    recover_parser.add_argument("--out", default=None, help="new bag directory (default BAG_recovered)")
    recover_parser.add_argument("--json", action="store_true")
    bench_parser = sub.add_parser("bench", help="time the recorder's writer")
    bench_parser.add_argument("--storage", choices=["mcap", "sqlite3"], default="mcap")
    bench_parser.add_argument("--states", type=int, default=20000, help="JointState messages to write")
    bench_parser.add_argument("--images", type=int, default=300, help="640x480 images to write")
    bench_parser.add_argument("--json", action="store_true")
    tension_parser = sub.add_parser("tension", help="replay the motor states through the driver's tension monitor")
    tension_parser.add_argument("bag")
    tension_parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    try:
        if args.command == "info":
            result = info(args.bag)
        elif args.command == "recover":
            out = args.out or f"{str(args.bag).rstrip('/')}_recovered"
            recovery = recover(args.bag, out)
            result = {"bag": str(args.bag), "recovered": out, "files": recovery.files, "counts": recovery.counts,
                      "skipped": recovery.skipped, "corrupt": recovery.corrupt, "skipped_bytes": recovery.skipped_bytes,
                      "problems": recovery.problems}
        elif args.command == "tension":
            result = tension(args.bag)
        else:
            result = bench(args.storage, args.states, args.images)
    except (BagError, OSError, KeyError) as exc:
        print(f"eye-bag: {exc}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(result))
    elif args.command == "recover":
        total = sum(result["counts"].values())
        print(f"{result['recovered']}: {total} messages recovered from {result['bag']} ({', '.join(result['files'])})")
        for topic, count in result["counts"].items():
            print(f"  {topic}: {count}")
        if result["skipped"]:
            print(f"skipped {dict(result['skipped'])}, {result['skipped_bytes']} bytes unread:", file=sys.stderr)
            for problem in result["problems"]:
                print(f"  {problem}", file=sys.stderr)
    elif args.command == "info":
        print(f"{result['path']}: rosbag2 v{result['version']} {result['storage']}, {result['duration_s']:.3f} s, "
              f"{result['message_count']} messages")
        for topic, t in result["topics"].items():
            qos = ", ".join(f"{q['reliability']}/{q['durability']}" for q in t["qos"]) or "no QoS"
            print(f"  {topic} [{t['type']}] {t['count']} ({qos})")
        if result["custom_data"]:
            print(f"  custom_data: {result['custom_data']}")
    elif args.command == "tension":
        latched = result["latched"]
        print(f"{result['bag']}: {result['readings']} motor states; "
              + (f"the monitor would have latched {latched['kind']} at t = {latched['t_s']:.3f} s ({latched['message']}); "
                 f"{result['problems']} objections in all ({', '.join(result['kinds'])})" if latched else "no trip"))
        if "error_n" in result:
            e = result["error_n"]
            print(f"  estimate - the plant's tension: median {e['median']:.2f} N, 99th percentile {e['p99']:.2f} N, "
                  f"max {e['max']:.2f} N ({e['compared']} values)")
    else:
        for label in ("joint_state", "image_640x480_rgb8"):
            r = result[label]
            print(f"{label}: {r['messages_per_s']:.0f} msg/s, {r['mb_per_s']:.1f} MB/s ({r['messages']} messages)")
        print(f"needed: 1000 msg/s JointState + {result['needed']['image_mb_per_s']:.1f} MB/s images")
    return 1 if args.command == "recover" and result["corrupt"] else 0


if __name__ == "__main__":
    sys.exit(main())
