"""Cross-package: the driver's fake XM430 bus and plant_sim close the loop over DDS.

The driver (``port: fake``) runs the plant's motor model and reads the plant's cable tensions as
the motors' load; the plant follows the driver's motor states. A command computed by inverse
statics for a 12° leftward gaze brings the simulated eye there.
"""

import math
import time

import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState

from eye_description.description import load_description
from eye_description.frames import MUSCLES
from eye_plant_sim.dynamics import EyeModel
from eye_plant_sim.statics import orientation_from_angles, solve_equilibrium

pytestmark = pytest.mark.dds


def test_driver_fake_bus_and_plant_follow_an_inverse_statics_command(ros_run):
    model = EyeModel.from_description(load_description(with_camera=False))
    target = solve_equilibrium(model, orientation_from_angles(math.radians(12.0), math.radians(4.0)))
    assert target.feasible
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("plant_driver_loop_test", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    angles, states = [], []
    node.create_subscription(JointState, "eye/angles", angles.append, 50)
    node.create_subscription(JointState, "eye/motor_states", states.append, 50)
    commands = node.create_publisher(JointState, "eye/motor_commands", 10)
    # Without the tension monitor: it assumes the bus cycles at its rate, and this real-time graph starves on a
    # loaded machine (a CI run: 28 Hz of 200 Hz, and a latched over-tension on MR at startup). The monitor is
    # tested in test_dynamixel_safety; this test is about the loop.
    driver = ros_run("eye_dynamixel_driver", "dynamixel_driver", "--ros-args", "-p", "tension_monitor:=false")
    plant = ros_run("eye_plant_sim", "plant_sim")
    try:
        deadline = time.monotonic() + 90.0
        reached = False
        while time.monotonic() < deadline and not reached:
            commands.publish(JointState(name=list(MUSCLES), position=target.spindle_rad.tolist()))
            end = time.monotonic() + 0.2
            while time.monotonic() < end:
                executor.spin_once(timeout_sec=0.02)
            if angles and states:
                horizontal, vertical = np.degrees(angles[-1].position[:2])
                reached = abs(horizontal - 12.0) < 0.3 and abs(vertical - 4.0) < 0.3
        assert reached, f"eye at {np.degrees(angles[-1].position[:2]) if angles else None} deg, not (12, 4)"
        by_name = dict(zip(states[-1].name, states[-1].position))
        motors = np.array([by_name[m] for m in MUSCLES])
        # The fake servos hold the command to within their P-loop droop under the cables' load.
        assert np.abs(motors - target.spindle_rad).max() < 0.01
    finally:
        node.destroy_node()
        context.try_shutdown()
    assert plant.stop() == 0, plant.output()
    driver.stop()
