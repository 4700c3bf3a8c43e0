"""The head-motion source: its torque profiles against the neck's physics, and the node's lockstep handshake."""

from __future__ import annotations

import math

import numpy as np
import pytest
from geometry_msgs.msg import WrenchStamped
from rclpy.time import Time
from rosgraph_msgs.msg import Clock as ClockMessage

from eye_description.head import load_head
from eye_plant_sim.head import HeadModel
from eye_plant_sim.head_motion import HeadTorqueProfile, torque_for_amplitude


def test_a_sinusoid_sized_by_the_neck_swings_the_head_by_the_amplitude_asked():
    """Paper 001 eq. 6 for the head alone, ``I θ̈ + D θ̇ + K θ = τ``, integrated under the sized torque:
    after the transient the head's yaw swings by the amplitude asked, at 1 and 3 Hz; a step holds K θ."""
    head = HeadModel.from_spec(load_head().head)
    k, inertia, damping = head.neck_stiffness[2, 2], head.inertia[2, 2], head.neck_damping_n_m_s
    for frequency in (1.0, 3.0):
        profile = HeadTorqueProfile("sine", torque_for_amplitude(head, math.radians(5.0), frequency), frequency)
        dt, angle, rate, swing = 5e-4, 0.0, 0.0, []
        for index in range(int(4.0 / dt)):
            acceleration = (profile.torque_at(index * dt)[2] - damping * rate - k * angle) / inertia
            rate += acceleration * dt
            angle += rate * dt
            if index * dt > 3.0:
                swing.append(angle)
        assert math.degrees(max(swing)) == pytest.approx(5.0, rel=0.02)
    assert torque_for_amplitude(head, 0.1, 0.0) == pytest.approx(0.1 * k)
    step = HeadTorqueProfile("step", 2.0, start_s=0.5)
    np.testing.assert_array_equal(step.torque_at(0.4), np.zeros(3))
    np.testing.assert_array_equal(step.torque_at(0.6), [0.0, 0.0, 2.0])
    with pytest.raises(ValueError, match="profile"):
        HeadTorqueProfile("square")


@pytest.mark.dds
def test_in_lockstep_the_node_sends_one_torque_per_tick_ahead_of_the_clock(ros_run, ros_probe):
    """The plant's tick from t waits for a torque stamped t, and /clock comes every few ticks: the node
    sends each tick's torque, stamped with its start, up to ahead_s beyond the newest /clock."""
    torques = ros_probe.subscribe(WrenchStamped, "head/torque", qos=100)
    clock = ros_probe.publisher(ClockMessage, "/clock")
    ros_run("eye_plant_sim", "head_motion", "--ros-args", "-p", "lockstep:=true", "-p", "profile:=sine",
            "-p", "amplitude_n_m:=2.0", "-p", "amplitude_deg:=0.0", "-p", "frequency_hz:=10.0",
            "-p", "ahead_s:=0.02", "-p", "plant_node:=test_probe")
    ros_probe.wait(lambda: len(torques) == 5, 60.0, "the torques up to 20 ms (once the plant listens)")
    ros_probe.wait(lambda: clock.get_subscription_count(), 60.0, "the node's /clock subscription")
    for clock_ms in (20, 40):                      # the plant's /clock every 4 ticks
        clock.publish(ClockMessage(clock=Time(nanoseconds=clock_ms * 1_000_000).to_msg()))
    ros_probe.wait(lambda: len(torques) == 13, 60.0, "a torque per tick up to 60 ms")
    stamps = [Time.from_msg(m.header.stamp).nanoseconds for m in torques]
    assert stamps == [k * 5_000_000 for k in range(13)]
    for message, stamp in zip(torques, stamps):
        assert message.header.frame_id == "head"
        assert message.wrench.torque.z == pytest.approx(2.0 * math.sin(2 * math.pi * 10.0 * stamp * 1e-9))
