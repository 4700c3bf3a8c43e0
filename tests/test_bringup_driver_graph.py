"""Cross-package: the graph runner runs the real driver (fake bus) with the recorder; torque goes off first.

The runner starts ``eye_bringup/recorder`` and ``eye_dynamixel_driver/dynamixel_driver``
(``port: fake``) as processes; the test commands the six motors over DDS, waits
until they reach the goal, stops the graph, and checks the shutdown order (the
driver's "torque off" before the recorder stops), the recorded bag, and
eye-analyze's tracking section computed from it.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
import yaml
from sensor_msgs.msg import JointState

from eye_bringup.analysis import analyze
from eye_bringup.bag import BagReader
from eye_bringup.graph import GraphRunner, load_profile
from eye_description.frames import MUSCLES

pytestmark = pytest.mark.dds

GOAL_RAD = 0.2
#: XM430 position resolution: 4096 counts per turn.
RESOLUTION_RAD = 2 * np.pi / 4096


def test_runner_drives_the_fake_bus_records_it_and_turns_torque_off_first(ros_node, wait_for, tmp_path):
    node = ros_node
    bag = tmp_path / "bag"
    profile_path = tmp_path / "driver.yaml"
    profile_path.write_text(yaml.safe_dump({
        "profile": "driver_and_recorder",
        "shutdown_order": ["dynamixel_driver"],
        "nodes": [
            {"name": "recorder", "package": "eye_bringup", "executable": "recorder",
             "parameters": {"output": str(bag), "topics": ["eye/motor_states", "eye/motor_commands"],
                            "metadata": ["profile=sim"]}},
            {"name": "dynamixel_driver", "package": "eye_dynamixel_driver", "executable": "dynamixel_driver",
             "parameters": {"port": "fake", "tension_monitor": False}},  # motors without cables
        ]}))
    lines: list[str] = []
    runner = GraphRunner(load_profile(profile_path), sink=lines.append)
    latest: dict[str, np.ndarray] = {}
    node.create_subscription(JointState, "eye/motor_states",
                             lambda m: latest.update(position=np.array(m.position)), 10)
    commands = node.create_publisher(JointState, "eye/motor_commands", 10)
    runner.start()
    try:
        wait_for(lambda: commands.get_subscription_count() >= 2, 90, "driver and recorder on eye/motor_commands")
        wait_for(lambda: "position" in latest, 90, "motor states")

        def reached():
            commands.publish(JointState(name=list(MUSCLES), position=[GOAL_RAD] * 6))
            return np.all(np.abs(latest["position"] - GOAL_RAD) <= 2 * RESOLUTION_RAD)
        wait_for(reached, 90, f"the six motors at {GOAL_RAD} rad")
        time.sleep(0.5)  # half a second of holding, recorded: not a pass condition
    finally:
        outcomes = runner.stop()
    assert outcomes["dynamixel_driver"].returncode == 0 and outcomes["recorder"].returncode == 0, "\n".join(lines)
    torque_off = next(i for i, l in enumerate(lines) if "torque off" in l and l.startswith("[dynamixel_driver]"))
    recorder_stopped = lines.index(next(l for l in lines if l.startswith("[eye-graph] stopped recorder")))
    assert torque_off < recorder_stopped

    with BagReader(bag) as reader:
        states = [reader.deserialize(m) for m in reader.messages(["/eye/motor_states"])]
    assert list(states[-1].name) == list(MUSCLES)
    np.testing.assert_allclose(states[-1].position, GOAL_RAD, atol=2 * RESOLUTION_RAD)
    tracking = analyze(bag).sections["tracking"]
    assert tracking["status"] == "ok" and tracking["command_topic"] == "/eye/motor_commands"
    assert set(tracking["rms_error_deg"]) == set(MUSCLES)
    assert all(np.isfinite(v) for v in tracking["max_abs_error_deg"].values())
