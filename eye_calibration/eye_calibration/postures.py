"""The calibration's posture set and the slow, safe schedule that visits it (no rclpy).

**Postures.** A grid of gaze directions every ``spacing_deg`` (Fick angles at Listing's law,
:func:`eye_plant_sim.statics.orientation_from_angles`) over the sampling box, every third with a
torsion of ±``torsion_deg`` so that the cables' torsional actions are seen too. The real robot
differs from the believed model (the nominal description, or an earlier calibration) by up to its
stated uncertainty, and where it differs the model's commands put the eye elsewhere, with other
tensions and another stiffness. So a posture is kept only if it is safe **for every robot the
uncertainty allows**, to ``z_safety`` standard deviations. Its equilibrium is solved with every
cable ``margin_n`` above the minimum tension; with those commands held, the forward statics of
the model with each uncertain parameter moved by one standard deviation gives, to first order,
the standard deviation of every tension and of the smallest stiffness eigenvalue there
(:class:`eye_controller.robustness.UncertaintyScreen`, the planner's own margin where its model
is uncertain), and the posture must keep ``tension − z σ ≥ minimum + floor_margin_n`` and
``stiffness − z σ ≥`` :data:`eye_plant_sim.statics.STIFFNESS_MARGIN_N_M_PER_RAD` ×
``stiffness_factor`` (a stiff posture settles fast: the slowest mode decays as ``D/K``). Without
this screen, a grid with a plain 1.5 N margin let a perturbed robot's eye escape at 6 of 99
postures near the workspace's edges.

**Co-contraction.** Each posture is held twice: with the tensions closest to the pretension (as
the planner holds it), then with them closest to ``cocontraction`` times the pretension. The eye
stays (nearly) where it was while every cable stretches further, which tells the zero offsets and
stiffnesses apart from the geometry: on simulated data this halved the absolute error of the
calibrated model's equilibria (median 0.098° → 0.055°, 71 → 141 postures).

**Schedule.** The postures are visited row by row, alternating direction (a serpentine), so each
move is one grid step. A move ramps the goal positions linearly through the model's equilibria
at most ``waypoint_deg`` apart along the rotation between the two postures, no spindle faster
than ``move_speed_rad_s`` (a fifth of the XM430's no-load speed); then the posture is held for
``hold_s``, long enough to settle (the eye's slowest mode decays by e in 25 ms, the servos' in
about 30 ms). :meth:`Schedule.goal_at` gives the goal positions at any time, and
:attr:`Schedule.duration_s` is the robot's time for the whole calibration.

**Approach.** A servo at rest holds its load with a dry friction anywhere in its band ``±τc``
(:mod:`eye_plant_sim.motor`), which the present current cannot tell from tension; it sits at the
band's limit against the last motion only if that motion was a real slide into the stop. A motor
whose goal moved by less than the band (about ±0.9 pulse of position error for the XM430 at its
default gains, :func:`approach_band_pulses`) does not move at all, and its friction stays wherever
the earlier loads left it. So every move ends with every motor sliding into its goal from one
known side: the ramp aims ``approach_pulses`` past the goal, on the side opposite to the hold's
approach, and stays there ``approach_dwell_s`` (a servo following a ramp lags its goal by
:attr:`~eye_controller.plant_models.PlantModels.servo_lag_s` times its speed, 18 pulses at
``move_speed_rad_s``, and closes that lag with the same time constant: without the dwell it never
passes the goal); then the goal returns at ``approach_speed_rad_s``. The motor slides the overshoot
less twice the band, which the encoder must see (``approach_pulses`` in
:class:`eye_calibration.recording.ExtractionConfig`): with a 4-pulse overshoot it slid 2.1 pulses
and the approach found in the data was wrong for 58 % of the motors. The posture's first hold is
approached by winding in (+, from below), its co-contracted twin by unwinding (−, from above),
so the friction changes sign between the two holds of one posture (:mod:`eye_calibration.sensors`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from eye_controller.plant_models import PlantModels
from eye_controller.robustness import UncertaintyScreen
from eye_description.calibration import Calibration, apply_calibration
from eye_description.description import EyeDescription
from eye_plant_sim.dynamics import EyeModel
from eye_plant_sim.statics import STIFFNESS_MARGIN_N_M_PER_RAD, orientation_from_angles, solve_equilibrium


@dataclass(frozen=True)
class PostureSetConfig:
    """Where and how densely the posture set samples the workspace (deg, N, s, rad/s)."""

    horizontal_deg: tuple[float, float] = (-56.0, 24.0)
    vertical_deg: tuple[float, float] = (-32.0, 56.0)
    spacing_deg: float = 8.0
    torsion_deg: float = 6.0
    margin_n: float = 1.5
    cocontraction: float = 1.5
    z_safety: float = 2.5
    floor_margin_n: float = 0.0
    stiffness_factor: float = 2.0
    waypoint_deg: float = 4.0
    move_speed_rad_s: float = 1.2
    approach_pulses: float = 6.0
    approach_dwell_s: float = 0.1
    approach_speed_rad_s: float = 0.1
    hold_s: float = 0.6
    first_hold_s: float = 1.0


@dataclass(frozen=True)
class PostureSet:
    """The postures: orientations (P, 3, 3), Fick angles (P, 3) in deg, the goal positions that hold them
    (P, 6), rad, and which hold their orientation with raised co-contraction (P,)."""

    rotations: np.ndarray
    angles_deg: np.ndarray
    commands: np.ndarray
    cocontracted: np.ndarray

    def __len__(self) -> int:
        return len(self.rotations)


def believed_plant(nominal: EyeDescription, prior: Calibration, config: PostureSetConfig = PostureSetConfig()):
    """The believed model's equilibria (``prior`` applied to ``nominal``), postures held ``margin_n`` above the minimum."""
    return PlantModels(apply_calibration(nominal, prior), equilibrium_margin_n=config.margin_n)


def posture_set(nominal: EyeDescription, prior: Calibration, config: PostureSetConfig = PostureSetConfig()) -> PostureSet:
    """The postures of the grid that are safe for every robot ``prior``'s uncertainty allows (module doc), in
    serpentine order, each followed by its co-contracted twin; ``prior`` (applied to ``nominal``) is the
    believed model."""
    plant = believed_plant(nominal, prior, config)
    cocontraction = EyeModel.from_description(plant.description, min_tension_n=plant.model.min_tension_n + config.margin_n,
                                              pretension_n=config.cocontraction * np.asarray(
                                                  plant.description.cables.pretension_n))
    h_values = np.arange(config.horizontal_deg[0], config.horizontal_deg[1] + 1e-9, config.spacing_deg)
    v_values = np.arange(config.vertical_deg[0], config.vertical_deg[1] + 1e-9, config.spacing_deg)
    candidates = []                                   # (rotation, angles, spindles, tensions, co-contracted)
    count = 0
    for row, v in enumerate(v_values):
        for h in (h_values if row % 2 == 0 else h_values[::-1]):
            torsion = (0.0, config.torsion_deg, -config.torsion_deg)[count % 3]
            count += 1
            rotation = orientation_from_angles(*np.radians([h, v, torsion]))
            equilibrium = plant.equilibrium(rotation)
            if not equilibrium.feasible:
                continue
            candidates.append((rotation.as_matrix(), (h, v, torsion), equilibrium.spindle_rad, equilibrium.tensions_n,
                               False))
            twin = solve_equilibrium(cocontraction, rotation)
            if twin.feasible and config.cocontraction > 1.0:
                candidates.append((rotation.as_matrix(), (h, v, torsion), twin.spindle_rad, twin.tensions_n,
                                   True))
    rotations, angles, spindles, tensions, cocontracted = (np.array(column) for column in zip(*candidates))
    safe = _safe_for_the_uncertainty(plant, rotations, spindles, tensions, config)
    commands = np.array([plant.holding_command(u, t) for u, t in zip(spindles, tensions)])
    return PostureSet(rotations[safe], angles[safe], commands[safe], cocontracted[safe])


def _safe_for_the_uncertainty(plant: PlantModels, rotations, spindles, tensions, config) -> np.ndarray:
    """Which postures keep every cable taut and the eye stiff at ``z_safety`` standard deviations (module doc)."""
    screen = UncertaintyScreen(plant.description)
    floor = STIFFNESS_MARGIN_N_M_PER_RAD * config.stiffness_factor
    return np.array([screen.spread(r, u, t).passes(plant.model.min_tension_n, config.z_safety, config.floor_margin_n,
                                                   floor)[0] for r, u, t in zip(rotations, spindles, tensions)],
                    dtype=bool)


def approach_band_pulses(plant: PlantModels) -> float:
    """Half-width of the position error (encoder pulses) within which a loaded XM430 at rest does not move:
    the Coulomb friction ``τc`` over the position loop's stiffness (position mode, module doc)."""
    motor = plant.description.motor
    return motor.coulomb_friction_n_m / plant.servo_gain_n_m_per_rad / motor.rad_per_pulse


def approach_signs(postures: PostureSet) -> np.ndarray:
    """Each hold's approach (P,): +1 (every motor winding in to it) for a first hold, −1 for a co-contracted twin."""
    return np.where(postures.cocontracted, -1.0, 1.0)


@dataclass(frozen=True)
class Schedule:
    """Goal positions over time: ramps through waypoints, then holds (module doc).

    ``knot_times_s`` (K,) and ``knot_commands_rad`` (K, 6) are the piecewise-linear goal; the
    ``hold_windows_s`` (P, 2) are when each posture is held, in posture order.
    """

    knot_times_s: np.ndarray
    knot_commands_rad: np.ndarray
    hold_windows_s: np.ndarray
    postures: PostureSet

    @property
    def duration_s(self) -> float:
        return float(self.knot_times_s[-1])

    def goal_at(self, time_s) -> np.ndarray:
        """Goal positions (..., 6) at times (s), held after the end."""
        t = np.clip(np.asarray(time_s, dtype=float), self.knot_times_s[0], self.knot_times_s[-1])
        return np.stack([np.interp(t, self.knot_times_s, self.knot_commands_rad[:, m])
                         for m in range(self.knot_commands_rad.shape[1])], axis=-1)


def schedule(plant: PlantModels, postures: PostureSet, config: PostureSetConfig = PostureSetConfig()) -> Schedule:
    """The serpentine visit of ``postures`` (module doc), starting by holding the first one, every later hold
    entered from its approach side (:func:`approach_signs`)."""
    commands = postures.commands
    overshoot = config.approach_pulses * plant.description.motor.rad_per_pulse * approach_signs(postures)
    times, knots, holds = [0.0], [commands[0]], []
    t = config.first_hold_s
    times.append(t)
    knots.append(commands[0])
    holds.append((0.0, t))
    for index in range(1, len(postures)):
        start, end = Rotation.from_matrix(postures.rotations[index - 1]), Rotation.from_matrix(postures.rotations[index])
        step = (start.inv() * end).as_rotvec()
        count = max(1, int(math.ceil(np.degrees(np.linalg.norm(step)) / config.waypoint_deg)))
        previous = knots[-1]
        for k in range(1, count + 1):
            waypoint = commands[index] - overshoot[index] if k == count else None
            if waypoint is None:
                equilibrium = plant.equilibrium(start * Rotation.from_rotvec(step * k / count), check_stability=False)
                waypoint = equilibrium.command if equilibrium.feasible else None
            if waypoint is None:
                continue                              # the ramp spans to the next waypoint
            t += max(float(np.max(np.abs(waypoint - previous))) / config.move_speed_rad_s, 1e-3)
            times.append(t)
            knots.append(waypoint)
            previous = waypoint
        t += config.approach_dwell_s
        times.append(t)
        knots.append(previous)
        t += abs(overshoot[index]) / config.approach_speed_rad_s
        times.append(t)
        knots.append(commands[index])
        holds.append((t, t + config.hold_s))
        t += config.hold_s
        times.append(t)
        knots.append(commands[index])
    return Schedule(np.array(times), np.array(knots), np.array(holds), postures)
