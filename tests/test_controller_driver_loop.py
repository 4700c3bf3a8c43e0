"""saccade_planner → dynamixel_driver (fake bus) over real DDS: the motors follow the plan to its end.

The planner knows the motors' positions from eye/motor_states, so its trajectory starts with a
speed-limited transfer from them; the fake XM430s (the plant's motor model) then follow the
knots. Checked: the final spindle angles are the plan's last command (within the servo's
static error), and no spindle ever moves faster than the XM430's no-load speed.
"""

from __future__ import annotations

import math
import re
import time

import numpy as np
import pytest

from eye_description.description import load_description
from eye_description.frames import MUSCLES

pytestmark = pytest.mark.dds

TIMEOUT_S = 90.0




@pytest.fixture
def probe(ros_node):
    from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory

    node = ros_node
    node.states, node.trajectories = [], []
    node.create_subscription(JointState, "eye/motor_states",
                             lambda m: node.states.append((time.monotonic(), np.array(m.position),
                                                           np.array(m.velocity))), 50)
    node.create_subscription(JointTrajectory, "eye/motor_trajectory", node.trajectories.append, 10)
    node.orientation_pub = node.create_publisher(QuaternionStamped, "eye/orientation", 10)
    node.gaze_pub = node.create_publisher(Vector3Stamped, "eye/target_gaze", 10)
    return node


def test_fake_motors_follow_the_planned_saccade(ros_run, probe, wait_for):
    from geometry_msgs.msg import QuaternionStamped, Vector3Stamped

    driver = ros_run("eye_dynamixel_driver", "dynamixel_driver", "--ros-args", "-p", "port:=fake",
                     "-p", "cycle_rate_hz:=100.0", "-p", "tension_monitor:=false")  # motors without cables
    # The plan starts 0.8 s after it is sent, so the planner's burst of CPU is over before the bus runs it. The
    # probe's orientation is a fixed stand-in at primary position, not the eye: the closed loop would take the
    # landing from it as a miss of the whole saccade and send a corrective plan 0.3 s after this one's end, which
    # moves the motors off its last command (it did, under load, before the check below).
    planner = ros_run("eye_controller", "saccade_planner", "--ros-args", "-p", "start_delay_s:=0.8",
                      "-p", "correction_enabled:=false", "-p", "adaptation_enabled:=false")
    wait_for(lambda: len(probe.states) > 20, TIMEOUT_S, "motor states from the fake bus")
    wait_for(lambda: probe.count_subscribers("eye/target_gaze") > 0, TIMEOUT_S, "the planner")
    orientation = QuaternionStamped()
    orientation.header.frame_id = "head"
    orientation.quaternion.w = 1.0
    gaze = Vector3Stamped()
    gaze.header.frame_id = "head"
    h, v = math.radians(-15.0), math.radians(8.0)
    gaze.vector.x, gaze.vector.y, gaze.vector.z = math.cos(v) * math.cos(h), math.cos(v) * math.sin(h), math.sin(v)

    def send():
        probe.orientation_pub.publish(orientation)
        time.sleep(0.3)
        probe.gaze_pub.publish(gaze)

    send()
    wait_for(lambda: probe.trajectories or (send() or False), 120.0, "a trajectory")
    trajectory = probe.trajectories[0]
    assert list(trajectory.joint_names) == list(MUSCLES)
    final = np.array(trajectory.points[-1].positions)
    duration = trajectory.points[-1].time_from_start.sec + 1e-9 * trajectory.points[-1].time_from_start.nanosec
    start_wall = trajectory.header.stamp.sec + 1e-9 * trajectory.header.stamp.nanosec
    assert abs(start_wall - time.time()) < 5.0            # stamped now + start_delay_s, in wall-clock time
    received = time.monotonic() + max(0.0, start_wall - time.time())
    wait_for(lambda: probe.states[-1][0] > received + duration + 1.0, TIMEOUT_S, "the plan's end and one second of holding")
    # The fake bus's watchdog is its longest (2.54 s): a trip means the driver stalled that long, a failure.
    trips = [float(match) for match in re.findall(r"\[(\d+\.\d+)\] \[dynamixel_driver\]: .*watchdog tripped",
                                                  driver.output())]
    assert not any(trip > start_wall - 0.1 for trip in trips), \
        f"the driver's bus watchdog tripped during the plan, so the motors dropped it:\n{driver.output()}"
    # The fake motors hold the last command, up to the servo's static error under the cable load.
    assert np.max(np.abs(probe.states[-1][1] - final)) < 0.01
    during = [(p, v) for t, p, v in probe.states if t >= received - 0.1]
    positions = np.array([p for p, _ in during])
    velocities = np.array([v for _, v in during])
    no_load = load_description().motor.no_load_speed_rad_s
    assert np.max(np.abs(positions[-1] - positions[0])) > 0.05       # the motors really moved
    assert np.max(np.abs(velocities)) <= no_load                      # the motors' own reported speed
    assert planner.stop() == 0, planner.output()
    assert driver.stop() == 0, driver.output()
