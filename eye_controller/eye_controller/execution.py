"""Open-loop execution of plans on the nonlinear plant, one saccade or many at once (no rclpy).

The plant is the plant helper's, composed as in the running node graph (driver → motors
→ cables → eye), with nothing linearised:

- six :class:`eye_plant_sim.motor.MotorBank` XM430 servos per eye in position mode (3), whose
  goal position is the plan's command sampled every ``dt_s`` and rounded to the Goal Position
  register's pulses (4096 a turn, 0.088°, as the driver writes it), loaded by their cable's
  tension times the spindle radius (the motor model's speed–torque line, friction and PID
  are all in play);
- the six-cable eye of :mod:`eye_plant_sim.dynamics` (pull-only cables, wrapped paths,
  RKMK4 on SO(3)), driven by the spindle angles the motors actually reach.

Before the saccade the plant holds the start command for ``presettle_s`` so the run
starts at rest, in the loaded motors' own equilibrium; the recorded run then covers the
plan and ``settle_s`` more, with every sample's orientation and tensions.

**Many saccades at once.** Saccades are independent, so :class:`PlantBatch` steps B eyes and
their 6·B motors together: one :class:`~eye_plant_sim.motor.MotorBank` of 6·B motors (it is
vectorised over motors) and the batched RKMK4 :func:`eye_plant_sim.dynamics.step` over eyes.
The arithmetic per eye is the same as for one eye; only numpy's per-call cost is shared. A
batch keeps its state between segments (:meth:`PlantBatch.run`), so a corrective saccade
continues from where the primary one left the eye and the motors. One eye
(``B = 1``) uses :class:`~eye_plant_sim.dynamics.SingleEyeStepper`, the same scheme on floats.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from eye_description.description import EyeDescription
from eye_plant_sim.dynamics import EyeModel, SingleEyeStepper, step
from eye_plant_sim.motor import MotorBank, OperatingMode

#: Time the plant runs after a plan's last command before the final orientation is read (``eye-plan
#: batch``, and the rest ``eye-demo`` gives each saccade before the next target), s.
SETTLE_S = 0.3
#: The eye is at rest when its angular speed is below this, rad/s (:meth:`PlantBatch.settle`). On a robot
#: that is not the model, the plan leaves the eye off its rest and a slow mode of the eye on its cables
#: (time constants of 0.1–0.2 s) still moves it after ``SETTLE_S``; at
#: 0.1 °/s an exponential decay of such a time constant has at most 0.02° left to go.
SETTLED_SPEED_RAD_S = np.radians(0.1)
#: The longest :meth:`PlantBatch.settle` holds past ``SETTLE_S`` waiting for rest, s.
SETTLE_MAX_S = 2.0


@dataclass(frozen=True)
class ExecutedRun:
    """Samples of one open-loop run, from the command onset (t = 0)."""

    times_s: np.ndarray          # (K,)
    orientations: Rotation       # K
    angular_velocity_rad_s: np.ndarray  # (K, 3) body frame
    tensions_n: np.ndarray       # (K, 6)
    commands_rad: np.ndarray     # (K, 6) goal positions sent
    spindle_rad: np.ndarray        # (K, 6) spindle angles reached (encoder frame)
    motor_current_a: np.ndarray | None = None   # (K, 6) motor currents


class PlantBatch:
    """B eyes with their motors, at rest on their start commands after ``presettle_s`` (module doc)."""

    def __init__(self, plant: "NonlinearPlant", starts: Sequence[Rotation] | Rotation, start_commands,
                 presettle_s: float = 0.3):
        self.plant = plant
        rotations = np.asarray((starts if isinstance(starts, Rotation) else Rotation.concatenate(starts)).as_matrix())
        self.rotation = rotations.reshape(-1, 3, 3).copy()
        self.size = self.rotation.shape[0]
        start_commands = np.asarray(start_commands, dtype=float).reshape(self.size, -1)
        self.n_motors = start_commands.shape[1]
        self.omega = np.zeros((self.size, 3))
        self.motors = MotorBank(plant.description.motor, self.size * self.n_motors,
                                initial_position_rad=start_commands.ravel())
        self._single = SingleEyeStepper(plant.model) if self.size == 1 else None
        self._tensions = self._current_tensions()
        held = plant.register(start_commands)
        for _ in range(int(round(presettle_s / plant.dt_s))):
            self._advance(held)

    @property
    def spindle_rad(self) -> np.ndarray:
        """Spindle angles (B, 6), rad (encoder frame)."""
        return self.motors.position_rad.reshape(self.size, self.n_motors)

    def _current_tensions(self) -> np.ndarray:
        return self.plant.model.tensions(self.rotation, self.spindle_rad)

    def _advance(self, goal: np.ndarray) -> None:
        """One step: the motors under the cables' load, then the eye on the spindles they reach."""
        plant = self.plant
        self.motors.step(plant.dt_s, mode=OperatingMode.POSITION, torque_enabled=True, goal_position_rad=goal.ravel(),
                         load_torque_nm=self._tensions.ravel() * plant.model.spindle_radius_m)
        spindle = self.spindle_rad
        if self._single is not None:
            rotation, omega, _ = self._single.step(self.rotation[0], self.omega[0], spindle[0], plant.dt_s)
            self.rotation, self.omega = np.asarray(rotation)[None], omega[None]
        else:
            self.rotation, self.omega, _ = step(plant.model, self.rotation, self.omega, spindle, plant.dt_s)
        self._tensions = self._current_tensions()

    def run(self, goals: np.ndarray) -> dict[str, np.ndarray]:
        """Send ``goals`` (B, K, 6) (rad, one per step, registers rounded here); returns the samples.

        Keys ``rotations`` (B, K, 3, 3), ``omegas`` (B, K, 3), ``tensions`` (B, K, 6), ``commands``,
        ``reached`` and ``currents`` (B, K, 6): each sample is the state when its goal is sent.
        """
        goals = self.plant.register(np.asarray(goals, dtype=float))
        count = goals.shape[1]
        shape6 = (self.size, count, self.n_motors)
        out = {"rotations": np.empty((self.size, count, 3, 3)), "omegas": np.empty((self.size, count, 3)),
               "tensions": np.empty(shape6), "commands": goals, "reached": np.empty(shape6),
               "currents": np.empty(shape6)}
        for index in range(count):
            out["rotations"][:, index], out["omegas"][:, index] = self.rotation, self.omega
            out["tensions"][:, index], out["reached"][:, index] = self._tensions, self.spindle_rad
            out["currents"][:, index] = self.motors.current_a.reshape(self.size, self.n_motors)
            self._advance(goals[:, index])
        return out

    def settle(self, samples: dict[str, np.ndarray], speed_rad_s: float = SETTLED_SPEED_RAD_S,
               max_s: float = SETTLE_MAX_S, chunk_s: float = 0.05) -> dict[str, np.ndarray]:
        """Hold the last goals of ``samples`` (from :meth:`run`) until every eye is at rest.

        At rest: the angular speed below ``speed_rad_s``; held in chunks of ``chunk_s``, at most
        ``max_s``. Returns ``samples`` with the held samples appended.
        """
        held = samples["commands"][:, -1]
        parts, waited = [samples], 0.0
        while waited < max_s - 1e-9 and np.max(np.linalg.norm(self.omega, axis=1)) >= speed_rad_s:
            count = int(round(min(chunk_s, max_s - waited) / self.plant.dt_s))
            parts.append(self.run(np.broadcast_to(held[:, None], (self.size, count, held.shape[1]))))
            waited += count * self.plant.dt_s
        return {key: np.concatenate([part[key] for part in parts], axis=1) for key in samples}


class NonlinearPlant:
    """The motors and the eye, stepped together at ``dt_s`` (module doc)."""

    def __init__(self, description: EyeDescription, dt_s: float = 1e-3, path: str = "wrapped"):
        self.description = description
        self.model = EyeModel.from_description(description, path=path)
        self.dt_s = float(dt_s)

    def register(self, command_rad: np.ndarray) -> np.ndarray:
        """Goal positions as the Goal Position register holds them: whole pulses (rad)."""
        pulse = self.description.motor.rad_per_pulse
        return np.round(np.asarray(command_rad, dtype=float) / pulse) * pulse

    def run(self, start: Rotation, start_command: np.ndarray, command: Callable[[float], np.ndarray],
            duration_s: float, presettle_s: float = 0.3) -> ExecutedRun:
        """Hold ``start_command`` for ``presettle_s``, then send ``command(t)`` for ``duration_s``."""
        return self.run_batch([start], [start_command], [command], [duration_s], presettle_s)[0]

    def run_batch(self, starts: Sequence[Rotation], start_commands, commands: Sequence[Callable],
                  durations_s: Sequence[float], presettle_s: float = 0.3) -> list[ExecutedRun]:
        """:meth:`run` for many saccades at once (one :class:`PlantBatch`); one :class:`ExecutedRun` each.

        ``commands[b](times)`` must accept an array of times (as ``SaccadePlan.command_at`` does);
        a shorter run holds its last command while the longest finishes, and is cut to its own length.
        """
        counts = [int(round(d / self.dt_s)) + 1 for d in durations_s]
        times = np.arange(max(counts)) * self.dt_s
        goals = np.stack([np.asarray(command(np.minimum(times, (count - 1) * self.dt_s)), dtype=float)
                          for command, count in zip(commands, counts)])
        batch = PlantBatch(self, starts, start_commands, presettle_s)
        return split_runs(batch.run(goals), times, counts)


def split_runs(samples: dict[str, np.ndarray], times: np.ndarray, counts: Sequence[int]) -> list[ExecutedRun]:
    """The :class:`ExecutedRun` of each eye of :meth:`PlantBatch.run`'s samples, cut to ``counts``."""
    runs = []
    for index, count in enumerate(counts):
        runs.append(ExecutedRun(times[:count], Rotation.from_matrix(samples["rotations"][index, :count]),
                                samples["omegas"][index, :count], samples["tensions"][index, :count],
                                samples["commands"][index, :count], samples["reached"][index, :count],
                                samples["currents"][index, :count]))
    return runs
