"""The calibration procedure offline: the nonlinear plant, its camera and the vision pipeline stand in for the robot.

:func:`record_offline` runs a :class:`~eye_calibration.postures.Schedule` on a robot (a calibrated
description: the *true* plant, e.g. from ``eye-sim perturb``) exactly as the graph would, with
no DDS:

- the goal positions, sampled at 1 kHz and rounded to Goal Position pulses, drive the six XM430
  models and the six-cable eye (:class:`eye_controller.execution.PlantBatch`). The moves are
  simulated side by side, each from its previous posture: every segment starts with the eye at
  the robot's rest for the previous posture's command (its forward statics) and holds that command
  ``presettle_s`` before the move, so the motors are loaded and still when the move begins, as
  after the previous hold. Then the segments are laid end to end on the schedule's clock;
- the driver's view: every ``1/driver_rate_hz`` s, Present Position and Present Current as the
  registers hold them (:mod:`eye_dynamixel_driver.units`: whole pulses, whole 2.69 mA units). The
  current a motor reports is its physical current scaled by the robot's current-to-tension
  constant (a robot whose constant is ``c`` reports ``t / c`` for a held tension ``t``, before friction);
- the camera's view: at ``camera_rate_hz`` the robot's eye camera (its real mount, the real panel)
  renders the frame (:class:`eye_plant_sim.eye_camera.EyeCamera`, the plant node's noise and blur),
  and the vision pipeline, which assumes the nominal camera and panel, estimates the free pose
  (:class:`eye_vision.markers.MarkerOrientation`, ``fixed_centre=False``). Frames are rendered only
  where the fit looks: the last ``frame_window_s`` of each hold, and the motion into every
  ``transient_every``-th posture.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation
from tqdm import tqdm

from eye_controller.execution import NonlinearPlant, PlantBatch
from eye_description.calibration import nominal_calibration, nominal_current_to_tension
from eye_description.description import EyeDescription
from eye_dynamixel_driver import units
from eye_plant_sim.eye_camera import EyeCamera
from eye_plant_sim.statics import rest_orientation
from eye_vision.markers import MarkerOrientation

from .postures import Schedule
from .recording import Recording
from .sensors import VisionModel, camera_in_panel


@dataclass(frozen=True)
class OfflineConfig:
    """Rates and sensor settings of the offline robot (the plant node's camera defaults)."""

    driver_rate_hz: float = 200.0
    camera_rate_hz: float = 30.0
    camera_noise_sigma: float = 2.0
    camera_blur_px: float = 0.7
    frame_window_s: float = 0.25
    transient_frames_s: float = 0.4
    transient_every: int = 2
    presettle_s: float = 0.4
    chunk_s: float = 0.25
    seed: int = 0


def _frame_times(schedule: Schedule, config: OfflineConfig) -> np.ndarray:
    """The camera frames the fit can use: the end of every hold and every move with its settling (s)."""
    period = 1.0 / config.camera_rate_hz
    frames = np.round(np.arange(0.0, schedule.duration_s, period), 3)
    wanted = np.zeros(frames.shape, dtype=bool)
    previous_end = 0.0
    for index, (start, end) in enumerate(schedule.hold_windows_s):
        wanted |= (frames >= end - config.frame_window_s) & (frames <= end)
        if index % config.transient_every == 0:
            wanted |= (frames >= previous_end) & (frames <= start + config.transient_frames_s)
        previous_end = end
    return frames[wanted]


def record_offline(robot: EyeDescription, nominal: EyeDescription, schedule: Schedule,
                   config: OfflineConfig = OfflineConfig(), progress: bool | None = None) -> Recording:
    """Run ``schedule`` on ``robot`` and record what the driver and the vision would (module doc).

    ``nominal`` is the description the vision pipeline assumes (its camera mount and panel pose).
    """
    plant = NonlinearPlant(robot)
    dt = plant.dt_s
    bounds = np.concatenate([[0.0], schedule.hold_windows_s[:, 1]])
    starts_s, ends_s = bounds[:-1], bounds[1:]
    start_commands = schedule.goal_at(starts_s)
    # The robot at rest on each segment's first command: forward statics from the posture the model aimed at.
    first_postures = np.concatenate([schedule.postures.rotations[:1], schedule.postures.rotations[:-1]])
    rest, _ = rest_orientation(plant.model, start_commands, first_postures)
    batch = PlantBatch(plant, Rotation.from_matrix(rest), start_commands, config.presettle_s)
    count = int(round(np.max(ends_s - starts_s) / dt)) + 1
    offsets = np.arange(count) * dt
    goals = schedule.goal_at(np.minimum(starts_s[:, None] + offsets[None, :], ends_s[:, None]))
    samples = _run_chunked(batch, goals, int(round(config.chunk_s / dt)), progress)
    # Lay the segments end to end: segment k covers [start_k, end_k) of the schedule's clock.
    steps = [np.arange(int(round((end - start) / dt)) + (k == len(starts_s) - 1)) for k, (start, end)
             in enumerate(zip(starts_s, ends_s))]
    times = np.concatenate([start + offset * dt for start, offset in zip(starts_s, steps)])
    pick = {key: np.concatenate([samples[key][k, offset] for k, offset in enumerate(steps)])
            for key in ("rotations", "reached", "currents")}
    step_numbers = np.round(times / dt).astype(int)
    times = step_numbers * dt
    driver = np.flatnonzero(step_numbers % int(round(1.0 / (config.driver_rate_hz * dt))) == 0)
    sensor_gain = nominal_current_to_tension(nominal) / _robot_current_to_tension(robot, nominal)
    spindle_rad = units.position_to_rad(units.rad_to_position(pick["reached"][driver]))
    current_a = units.current_to_a(units.a_to_current(pick["currents"][driver] * sensor_gain))
    vision_times, vision_rotations, camera_positions = _camera(robot, nominal, times, pick["rotations"],
                                                               _frame_times(schedule, config), config)
    return Recording(times[driver], spindle_rad, current_a, vision_times, vision_rotations, camera_positions,
                     schedule.knot_times_s, schedule.knot_commands_rad)


def _robot_current_to_tension(robot: EyeDescription, nominal: EyeDescription) -> np.ndarray:
    constants = robot.cables.current_to_tension_n_per_a
    return np.full(6, nominal_current_to_tension(nominal)) if constants is None else np.asarray(constants)


def _run_chunked(batch: PlantBatch, goals: np.ndarray, chunk: int, progress: bool | None) -> dict:
    """:meth:`PlantBatch.run` in chunks of ``chunk`` steps (a progress bar on a terminal), samples joined."""
    show = sys.stderr.isatty() if progress is None else progress
    parts = [batch.run(goals[:, begin:begin + chunk])
             for begin in tqdm(range(0, goals.shape[1], chunk), desc="robot", unit="s", disable=not show,
                               file=sys.stderr)]
    return {key: np.concatenate([part[key] for part in parts], axis=1) for key in parts[0]}


def _robot_camera(robot: EyeDescription, config: OfflineConfig) -> EyeCamera:
    """The robot's eye camera with its real mount and panel, rendered as the plant node does (its defaults)."""
    return EyeCamera(robot.camera, robot.panel, noise_sigma=config.camera_noise_sigma,
                     blur_px=config.camera_blur_px, supersample=1, seed=config.seed)


def _free_pose(nominal: EyeDescription) -> MarkerOrientation:
    """The calibration's vision: the free marker pose, assuming ``nominal``'s camera and panel."""
    return MarkerOrientation(nominal.camera.camera_matrix, nominal.camera.distortion, nominal.panel,
                             nominal.camera.R_eye_camera, nominal.camera.t_eye_camera, fixed_centre=False)


def _camera(robot: EyeDescription, nominal: EyeDescription, times: np.ndarray, rotations: np.ndarray,
            frame_times: np.ndarray, config: OfflineConfig):
    """Render the robot's camera at ``frame_times`` and estimate the free marker pose of each frame."""
    camera, vision = _robot_camera(robot, config), _free_pose(nominal)
    found_times, found_rotations, found_positions = [], [], []
    for time_s in frame_times:
        index = int(np.searchsorted(times, time_s - 1e-9))
        if index >= len(times):
            break
        estimate = vision.estimate(camera.render(Rotation.from_matrix(rotations[index])))
        if estimate is not None:
            found_times.append(times[index])
            found_rotations.append(estimate.rotation.as_matrix())
            found_positions.append(camera_in_panel(estimate.R_camera_panel, estimate.t_camera_panel))
    return (np.array(found_times), np.array(found_rotations).reshape(-1, 3, 3),
            np.array(found_positions).reshape(-1, 3))


def vision_pose_errors(robot: EyeDescription, nominal: EyeDescription, rotations: np.ndarray, frames: int,
                       config: OfflineConfig = OfflineConfig()) -> np.ndarray:
    """The free-pose vision's error at eye orientations (P, 3, 3) of ``robot`` (its camera mount and panel as its
    calibration overlay has them; the nominal robot when it has none), the pipeline assuming ``nominal``'s. Each
    posture's is the mean of ``frames`` frames as a settled window gives: (P, 6), the rotation error about the
    eye's x, y, z (rad) and the camera centre's in the panel frame (m), against what
    :class:`~eye_calibration.sensors.VisionModel` predicts, as the fit's residuals. A posture whose frames all
    lose the markers is left out."""
    camera, vision = _robot_camera(robot, config), _free_pose(nominal)
    overlay = robot.calibration if robot.calibration is not None else nominal_calibration(nominal)
    predicted, centres = VisionModel(nominal.camera, nominal.panel).predict(
        rotations, overlay.value("camera.mount_rotation"), overlay.value("panel.rotation_correction"),
        overlay.value("panel.position_correction"))
    rows = []
    for rotation, expected, centre in zip(np.asarray(rotations, dtype=float), predicted, centres):
        estimates = [vision.estimate(camera.render(Rotation.from_matrix(rotation))) for _ in range(frames)]
        estimates = [estimate for estimate in estimates if estimate is not None]
        if not estimates:
            continue
        reported = Rotation.from_matrix([estimate.rotation.as_matrix() for estimate in estimates]).mean()
        seen = np.mean([camera_in_panel(e.R_camera_panel, e.t_camera_panel) for e in estimates], axis=0)
        rows.append(np.concatenate([(Rotation.from_matrix(expected).inv() * reported).as_rotvec(), seen - centre]))
    return np.array(rows).reshape(-1, 6)
