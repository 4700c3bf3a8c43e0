"""eye-demo's programmes, without ROS: the closed motor path and Nori's position paths (34) and (35)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from eye_bringup.demo_programmes import closed_loop_knots, nori_cycle_knots
from eye_controller.plant_models import PlantModels
from eye_controller.targets import TorsionRule, direction_from_angles
from eye_description.description import load_description


def test_the_closed_motor_path_goes_through_the_four_gazes_holding_commands_at_the_asked_speed():
    models = PlantModels(load_description(with_camera=False))
    times, commands = closed_loop_knots(models, 15.0, 1.5)
    assert times.shape == (6,) and commands.shape == (6, 6) and times[0] == 0.0
    np.testing.assert_array_equal(commands[0], commands[-1])          # closed: back to primary position's command
    listing = TorsionRule()
    for command, (h, v) in zip(commands, [(0, 0), (15, 15), (-15, 15), (-15, -15), (15, -15), (0, 0)]):
        held = models.equilibrium(listing.target(direction_from_angles(math.radians(h), math.radians(v))))
        np.testing.assert_array_equal(command, held.command)
    speeds = np.abs(np.diff(commands, axis=0)) / np.diff(times)[:, None]
    np.testing.assert_allclose(speeds.max(axis=1), 1.5, rtol=1e-12)   # the motor that moves most, at the speed
    with pytest.raises(RuntimeError, match="no no-slack equilibrium"):
        closed_loop_knots(models, 60.0, 1.5)


@pytest.mark.parametrize("inverse, order", [(False, [(0, 1), (1, 1), (0, 0), (1, 0)]),
                                            (True, [(1, 1), (0, 1), (1, 0), (0, 0)])])
def test_nori_paths_move_one_motor_a_phase_and_come_back(inverse, order):
    """(34): θ1 → θ̄, θ2 → θ̄, θ1 → 0, θ2 → 0; (35) starts with θ2 (paper 000)."""
    amplitude = math.radians(10.0)
    times, positions = nori_cycle_knots(amplitude, inverse, 0.4)
    np.testing.assert_allclose(times, [0.0, 0.4, 0.8, 1.2, 1.6])
    np.testing.assert_array_equal(positions[0], [0.0, 0.0])
    np.testing.assert_array_equal(positions[-1], [0.0, 0.0])
    for previous, current, (motor, at_amplitude) in zip(positions[:-1], positions[1:], order):
        moved = np.flatnonzero(current != previous)
        assert moved.tolist() == [motor] and current[motor] == (amplitude if at_amplitude else 0.0)
