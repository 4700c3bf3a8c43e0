"""Open-loop execution of a plan on the nonlinear plant (no rclpy).

The plant is the plant helper's, composed as in the running node graph (driver → motors
→ cables → eye), with nothing linearised:

- six :class:`eye_plant_sim.motor.MotorBank` XM430 servos in position mode (3), whose goal
  position is the plan's command sampled every ``dt_s`` and rounded to the Goal Position
  register's pulses (4096 a turn, 0.088°, as the driver writes it), loaded by their cable's
  tension times the spindle radius (the motor model's speed–torque line, friction and PID
  are all in play);
- the six-cable eye of :mod:`eye_plant_sim.dynamics` (pull-only cables, wrapped paths,
  RKMK4 on SO(3)), driven by the spindle angles the motors actually reach.

Before the saccade the plant holds the start command for ``presettle_s`` so the run
starts at rest, in the loaded motors' own equilibrium; the recorded run then covers the
plan and ``settle_s`` more, with every sample's orientation and tensions.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy.spatial.transform import Rotation

from eye_description.description import EyeDescription
from eye_plant_sim.dynamics import EyeModel, step
from eye_plant_sim.motor import MotorBank, OperatingMode

#: Time the plant runs after a plan's last command before the final orientation is read (``eye-plan
#: batch``, and the rest ``eye-demo`` gives each saccade before the next target), s.
SETTLE_S = 0.3


@dataclass(frozen=True)
class ExecutedRun:
    """Samples of one open-loop run, from the command onset (t = 0)."""

    times_s: np.ndarray          # (K,)
    orientations: Rotation       # K
    angular_velocity_rad_s: np.ndarray  # (K, 3) body frame
    tensions_n: np.ndarray       # (K, 6)
    commands_rad: np.ndarray     # (K, 6) goal positions sent
    spindle_rad: np.ndarray        # (K, 6) spindle angles reached


class NonlinearPlant:
    """The motors and the eye, stepped together at ``dt_s`` (module doc)."""

    def __init__(self, description: EyeDescription, dt_s: float = 1e-3, path: str = "wrapped"):
        self.description = description
        self.model = EyeModel.from_description(description, path=path)
        self.dt_s = float(dt_s)

    def run(self, start: Rotation, start_command: np.ndarray, command: Callable[[float], np.ndarray],
            duration_s: float, presettle_s: float = 0.3) -> ExecutedRun:
        """Hold ``start_command`` for ``presettle_s``, then send ``command(t)`` for ``duration_s``."""
        spec = self.description.motor
        start_command = np.asarray(start_command, dtype=float)
        rotation = start.as_matrix()
        omega = np.zeros(3)
        motors = MotorBank(spec, len(start_command), initial_position_rad=start_command)
        radius = self.model.spindle_radius_m
        dt = self.dt_s

        pulse = spec.rad_per_pulse

        def register(command_rad):
            return np.round(np.asarray(command_rad, dtype=float) / pulse) * pulse

        def advance(goal, rotation, omega):
            tension = self.model.tensions(rotation, motors.position_rad)
            motors.step(dt, mode=OperatingMode.POSITION, torque_enabled=True, goal_position_rad=goal,
                        load_torque_nm=tension * radius)
            return step(self.model, rotation, omega, motors.position_rad, dt)

        for _ in range(int(round(presettle_s / dt))):
            rotation, omega, _ = advance(register(start_command), rotation, omega)
        count = int(round(duration_s / dt)) + 1
        times = np.arange(count) * dt
        rotations = np.empty((count, 3, 3))
        omegas = np.empty((count, 3))
        tensions = np.empty((count, len(start_command)))
        commands = np.empty((count, len(start_command)))
        reached = np.empty((count, len(start_command)))
        for index, t in enumerate(times):
            goal = register(command(t))
            rotations[index], omegas[index], commands[index] = rotation, omega, goal
            reached[index] = motors.position_rad
            tensions[index] = self.model.tensions(rotation, motors.position_rad)
            rotation, omega, _ = advance(goal, rotation, omega)
        return ExecutedRun(times, Rotation.from_matrix(rotations), omegas, tensions, commands, reached)
