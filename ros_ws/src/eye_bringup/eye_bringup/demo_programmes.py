"""The experiment programmes of ``eye-demo`` (pure: no ROS), beside ``eye_controller.targets.saccade_walk``.

- :func:`closed_loop_knots`: the six-cable eye's closed motor path through the holding commands of
  four gazes and back (an elastic plant with every cable taut returns to its orientation);
- :func:`nori_cycle_knots`: one position path of paper 000's two-tendon eye, the cyclic path (34)
  or its inverse (35), on the motors.

Times in s from the path's start, motor positions (spindle angles) in rad.
"""

from __future__ import annotations

import math

import numpy as np

from eye_controller.plant_models import PlantModels
from eye_controller.targets import TorsionRule, direction_from_angles
from eye_plant_sim.nori import CYCLIC_PATH, INVERSE_PATH


def closed_loop_knots(models: PlantModels, loop_deg: float, speed_rad_s: float) -> tuple[np.ndarray, np.ndarray]:
    """One closed motor path through the commands of the gazes (±loop, ±loop): times (s) and positions (rad).

    Starts and ends at the primary position's command; legs are straight lines in motor space at
    ``speed_rad_s`` on the motor that moves most.
    """
    corners = [(0.0, 0.0), (loop_deg, loop_deg), (-loop_deg, loop_deg), (-loop_deg, -loop_deg),
               (loop_deg, -loop_deg), (0.0, 0.0)]
    listing = TorsionRule()
    commands = []
    for horizontal, vertical in corners:
        equilibrium = models.equilibrium(listing.target(direction_from_angles(math.radians(horizontal),
                                                                               math.radians(vertical))))
        if not equilibrium.feasible:
            raise RuntimeError(f"gaze ({horizontal}, {vertical}) deg has no no-slack equilibrium: {equilibrium.reason}")
        commands.append(equilibrium.command)
    commands = np.array(commands)
    legs = np.max(np.abs(np.diff(commands, axis=0)), axis=1) / speed_rad_s
    return np.concatenate([[0.0], np.cumsum(legs)]), commands


def nori_cycle_knots(amplitude_rad: float, inverse: bool, phase_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Motor knots of one position path of paper 000 from θ = 0 back to θ = 0: times (s), positions (rad, (5, 2)).

    Each phase moves one motor to θ̄ or back to 0 at constant speed: the cyclic path (34), from the
    velocities of (30–31), is θ1 → θ̄, θ2 → θ̄, θ1 → 0, θ2 → 0; the inverse path (35), from (32–33),
    starts with θ2.
    """
    positions = [np.zeros(2)]
    for motor, sign in (INVERSE_PATH if inverse else CYCLIC_PATH):
        step = positions[-1].copy()
        step[motor] = amplitude_rad if sign > 0 else 0.0
        positions.append(step)
    return phase_s * np.arange(len(positions)), np.array(positions)
