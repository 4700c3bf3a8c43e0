"""Cross-package crash recovery: kill the driver mid-run; the graph keeps running and a respawned driver resumes.

The fake bus runs in its own process (``eye-bus fake --pty``, announced to the
driver as ``${bus_port}``), as a real bus would outlive its host: the motors keep
their state while the driver is dead. The graph runner respawns the driver,
which takes torque at the present position (issue 6), so the recorded motor
positions show no jump across the crash, and the motors follow new commands.
"""

from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState

from eye_bringup.bag import BagReader
from eye_bringup.graph import GraphRunner, load_profile
from eye_description.frames import MUSCLES

pytestmark = [pytest.mark.dds, pytest.mark.slow]

#: XM430 position resolution: 4096 counts per turn.
COUNT_RAD = 2 * np.pi / 4096


def wait_for(condition, timeout: float, what: str, log: list[str] = ()) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            pytest.fail(f"timed out after {timeout} s waiting for {what}; graph log:\n" + "\n".join(log[-40:]))
        time.sleep(0.05)


def test_killed_driver_is_reported_respawned_and_resumes_without_a_motor_jump(ros_node, tmp_path):
    node = ros_node
    bag = tmp_path / "bag"
    profile = tmp_path / "crash.yaml"
    profile.write_text(yaml.safe_dump({
        "profile": "crash", "shutdown_order": ["dynamixel_driver"],
        "nodes": [
            {"name": "fake_bus", "package": "eye_dynamixel_driver", "executable": "eye-bus",
             "arguments": ["fake", "--pty", "--baud", "1000000"], "ros_args": False, "announces": "bus_port"},
            {"name": "recorder", "package": "eye_bringup", "executable": "recorder",
             "parameters": {"output": str(bag), "topics": ["eye/motor_states", "eye/motor_commands"]}},
            # eye-bus's motors start at factory settings and carry no cable
            {"name": "dynamixel_driver", "package": "eye_dynamixel_driver", "executable": "dynamixel_driver",
             "parameters": {"port": "${bus_port}", "baud": 1000000, "write_firmware_settings": True,
                            "tension_monitor": False}, "respawn": True, "respawn_delay_s": 0.5},
        ]}))
    lines: list[str] = []
    runner = GraphRunner(load_profile(profile), sink=lines.append)
    latest: dict = {}
    node.create_subscription(JointState, "eye/motor_states",
                             lambda m: latest.update(position=np.array(m.position), stamp=time.monotonic()), 10)
    commands = node.create_publisher(JointState, "eye/motor_commands", 10)
    recorded = {"count": 0}  # the recorder's own count of eye/motor_states, from its /diagnostics
    node.create_subscription(DiagnosticArray, "/diagnostics", lambda msg: recorded.update(
        {"count": int(kv.value) for st in msg.status for kv in st.values if kv.key == "count /eye/motor_states"}), 10)

    def command_until_reached(goal: float, what: str) -> None:
        def reached():
            commands.publish(JointState(name=list(MUSCLES), position=[goal] * 6))
            return "position" in latest and np.all(np.abs(latest["position"] - goal) <= 2 * COUNT_RAD)
        wait_for(reached, 120, what, lines)

    with runner:
        assert runner.variables["bus_port"].startswith("/dev/")
        wait_for(lambda: commands.get_subscription_count() >= 2, 120, "driver and recorder subscribed", lines)
        command_until_reached(0.3, "the motors at 0.3 rad")
        wait_for(lambda: recorded["count"] > 50, 120, "the recorder to record the motors at rest", lines)
        crashed = runner.running["dynamixel_driver"].process.pid
        os.kill(crashed, signal.SIGKILL)
        wait_for(lambda: (runner.poll(), runner.outcomes["dynamixel_driver"].restarts == 1)[1], 120,
                 "the driver respawned", lines)
        assert sorted(runner.alive()) == ["dynamixel_driver", "fake_bus", "recorder"]
        restarted = time.monotonic()
        wait_for(lambda: latest.get("stamp", 0) > restarted + 0.5, 120, "motor states from the new driver", lines)
        np.testing.assert_allclose(latest["position"], 0.3, atol=2 * COUNT_RAD)  # picked up where it was
        # a restarted publisher's first messages reach each subscriber only once DDS has matched them:
        # let the recorder see the new driver before anything moves
        before = recorded["count"]
        wait_for(lambda: recorded["count"] > before + 50, 120, "the recorder to receive the new driver's states",
                 lines)
        command_until_reached(-0.2, "the motors at -0.2 rad after the restart")
    assert any("dynamixel_driver exited (signal SIGKILL); the other nodes keep running; respawning" in line
               for line in lines)
    assert runner.outcomes["dynamixel_driver"].crashes == [-signal.SIGKILL]
    assert runner.outcomes["recorder"].returncode == 0

    with BagReader(bag) as reader:
        stored = [(m.timestamp_ns, reader.deserialize(m)) for m in reader.messages(["/eye/motor_states"])]
    times = np.array([m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for _, m in stored])  # the driver's clock
    positions = np.array([m.position for _, m in stored])
    gap = int(np.argmax(np.diff(times)))  # the crash: the longest silence on eye/motor_states
    assert times[gap + 1] - times[gap] > 0.3
    jump = np.abs(positions[gap + 1] - positions[gap])
    assert np.all(jump <= 2 * COUNT_RAD), jump  # no motor moved while its driver was dead and restarting
