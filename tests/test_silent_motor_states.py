"""Cross-package: a silent motor's NaN in ``eye/motor_states`` (the driver's flag, issue 12) against the two nodes
that read the topic, in process over real rclpy topics: the saccade planner and the plant in real time drop the
sample with an error naming the cable, count it and keep running; no plan starts from it, and the plant's eye
stays driven by the last finite sample."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import Vector3Stamped
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from eye_controller.saccade_planner_node import SaccadePlannerNode
from eye_description.description import load_description
from eye_description.frames import MUSCLES
from eye_dynamixel_driver.driver import DriverConfig, DynamixelDriver
from eye_dynamixel_driver.fake_bus import EmulatedClock, FakeBus
from eye_dynamixel_driver.port import open_port
from eye_plant_sim.plant_sim_node import PlantSimNode

pytestmark = pytest.mark.dds
SR = MUSCLES.index("SR")  # ID 3


def reading_with_sr_silent():
    """What the driver reads with SR (ID 3) not answering: its core on the fake bus, until a cycle flags it."""
    clock = EmulatedClock()
    bus = FakeBus(baud_bps=1_000_000, clock=clock)
    driver = DynamixelDriver(open_port("fake", 1_000_000, fake_bus=bus), DriverConfig.from_description(
        load_description(with_camera=False), write_firmware_settings=True, tension_limits=None), clock=clock)
    driver.bring_up()
    bus.faults.mute_ids = frozenset({3})
    state = None
    while state is None or not state.silent_ids:
        clock.now += 0.005
        state = driver.cycle()
    driver.shutdown()
    return state


def test_a_silent_motors_nan_is_refused_by_the_planner_and_the_plant_which_keep_running(capfd):
    silent = reading_with_sr_silent()
    assert silent.silent_ids == (3,) and math.isnan(silent.position_rad[SR]) and math.isnan(silent.velocity_rad_s[SR])
    context = rclpy.Context()
    rclpy.init(context=context)
    nodes = []
    try:
        plant = PlantSimNode(context=context)  # real time, the hardware profile's digital twin
        planner = SaccadePlannerNode(context=context)
        probe = rclpy.create_node("probe", context=context)
        nodes += [plant, planner, probe]
        states = probe.create_publisher(JointState, "eye/motor_states", 10)
        gaze = probe.create_publisher(Vector3Stamped, "eye/target_gaze", 10)
        trajectories: list[JointTrajectory] = []
        probe.create_subscription(JointTrajectory, "eye/motor_trajectory", trajectories.append, 10)
        executor = SingleThreadedExecutor(context=context)
        for node in nodes:
            executor.add_node(node)

        def spin_until(condition, what: str, timeout_s: float = 30.0) -> None:
            deadline = time.monotonic() + timeout_s
            while not condition():
                assert time.monotonic() < deadline, f"timed out waiting for {what}"
                executor.spin_once(timeout_sec=0.01)

        def send(positions, velocities) -> None:
            msg = JointState(name=list(MUSCLES), position=[float(p) for p in positions],
                             velocity=[float(v) for v in velocities], effort=[0.0] * 6)
            msg.header.stamp = probe.get_clock().now().to_msg()
            states.publish(msg)

        finite = np.array(silent.position_rad)
        finite[SR] = 0.0  # the reading as it was the cycle before SR fell silent
        spin_until(lambda: states.get_subscription_count() >= 2, "the planner's and the plant's subscriptions")
        send(finite, [0.0] * 6)
        spin_until(lambda: planner._spindle_rad is not None and plant.simulation.counters.accepted >= 1,
                   "the finite reading taken by both")
        send(silent.position_rad, silent.velocity_rad_s)
        spin_until(lambda: planner.counts["bad_input"] == 1 and plant.simulation.counters.dropped["non_finite"] == 1,
                   "the NaN reading dropped and counted by both")
        np.testing.assert_array_equal(planner._spindle_rad, finite)  # the plans' start: the last finite angles
        np.testing.assert_array_equal(plant.simulation.spindle_rad, finite)  # the eye: driven by the last finite ones
        logged = capfd.readouterr().err
        assert "dropped eye/motor_states: position not finite for SR nan" in logged, logged
        assert "dropped eye/motor_states sample (non_finite: not finite: SR (position nan, velocity nan)" in logged

        # Both keep running: the plant publishes the eye from which the planner plans a target, from finite angles.
        spin_until(lambda: planner._orientation is not None, "the plant's eye orientation at the planner")
        target = Vector3Stamped()
        target.header.frame_id = "head"
        target.vector.x, target.vector.y, target.vector.z = 1.0, 0.15, 0.05
        gaze.publish(target)
        spin_until(lambda: trajectories, "a trajectory")
        assert planner.counts["accepted"] == 1
        assert np.all(np.isfinite([p.positions for p in trajectories[0].points]))
        accepted = plant.simulation.counters.accepted
        send(finite, [0.0] * 6)
        spin_until(lambda: plant.simulation.counters.accepted > accepted, "a later finite reading taken")
        assert planner.counts["bad_input"] == 1
    finally:
        if nodes:
            nodes[0].close()  # the plant's camera thread
        for node in nodes:
            node.destroy_node()
        context.try_shutdown()
