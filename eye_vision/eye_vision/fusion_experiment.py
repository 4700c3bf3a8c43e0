"""The fusion benchmark: gyro-only, vision-only and fused orientation against the plant's truth.

The robot (eye_plant_sim, not the filter's model): the six-cable eye with its XM430s in the loop
makes saccades between equilibria of a few gaze targets, with fixations between; its eye IMU is a
:class:`~eye_plant_sim.imu.SimulatedImu` whose turn-on bias, scale factor and misalignment are drawn
from the data sheet's tolerances (unknown to the filter), optionally with a noisier unit than the data
sheet's (``imu_noise_factor``); the camera renders 640×480 frames at 30 Hz (noise σ = 5 grey levels,
1 px blur) and the marker estimator (:mod:`eye_vision.markers`) measures each; each measurement
arrives ``vision_latency_s`` plus a uniform jitter of up to ``vision_jitter_s`` after its exposure
(a chosen camera readout and processing delay). With ``head_torque_n_m`` the head is free and driven
by a yaw torque sinusoid, and the filter uses the head gyro.

Inputs reach the estimators in arrival order, as on the graph: an IMU sample at its stamp, a vision
orientation at its arrival. Each estimator's published value is scored at every IMU sample time
against the truth there (the angle of ``R_estᵀ R_true``):

- **fused**: :class:`~eye_vision.fusion.OrientationFilter`'s output for that sample (only the vision
  that had arrived by then);
- **vision only**: the newest vision orientation that had arrived (held);
- **gyro only**: the eye gyro (on a free head, less the head gyro's integral) integrated from the truth
  at the start, each gyro's bias calibrated over the
  first fixation (``rest_s``) at rest, as a lab would.

Phases by the truth's eye speed in the head: **fixation** below 5 °/s, **saccade** above 30 °/s (the
usual detection threshold); the first ``rest_s`` (the filter's convergence and the calibration) is not
scored. Latency: vision's is its arrival minus its exposure; the fused output's is the filter's
processing time per IMU sample, with the re-run of the history for any vision orientation that arrived
just before it, since it is published for the sample it has just taken: ``fused_latency_ms`` in the
thread's CPU time (what the filter costs), ``fused_latency_wall_ms`` by the wall clock (with whatever
else the machine ran meanwhile).
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
from scipy.spatial.transform import Rotation

from .fusion import FusionNoise, OrientationFilter

FIXATION_SPEED_DEG_S = 5.0
SACCADE_SPEED_DEG_S = 30.0
#: Gaze targets (horizontal, vertical) in deg visited in turn, from primary position.
DEFAULT_TARGETS_DEG = ((10.0, 0.0), (-10.0, 5.0), (0.0, -8.0), (15.0, 5.0), (0.0, 0.0))


def _interpolated(times: np.ndarray, rotations: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Rotations (N, 3, 3) sampled at ``times`` taken along the geodesic at the times ``at``."""
    from eye_plant_sim import so3

    index = np.clip(np.searchsorted(times, at, side="right") - 1, 0, len(times) - 2)
    fraction = np.clip((at - times[index]) / (times[index + 1] - times[index]), 0.0, 1.0)
    before, after = rotations[index], rotations[index + 1]
    delta = so3.log(np.swapaxes(before, 1, 2) @ after)
    return before @ so3.exp(fraction[:, None] * delta)


def _angle_deg(estimate: np.ndarray, truth: np.ndarray) -> np.ndarray:
    from eye_plant_sim import so3

    return np.degrees(np.linalg.norm(so3.log(np.swapaxes(estimate, 1, 2) @ truth), axis=-1))


def _scores(errors: np.ndarray, fixation: np.ndarray, saccade: np.ndarray) -> dict:
    def rms(mask):
        return float(np.sqrt(np.mean(errors[mask] ** 2))) if mask.any() else math.nan

    def peak(mask):
        return float(np.max(errors[mask])) if mask.any() else math.nan

    everywhere = np.ones_like(fixation)
    return {"rms_fixation_deg": rms(fixation), "max_fixation_deg": peak(fixation),
            "rms_saccade_deg": rms(saccade), "max_saccade_deg": peak(saccade),
            "rms_deg": rms(everywhere), "max_deg": peak(everywhere)}


def _spread_ms(seconds) -> dict:
    seconds = np.asarray(seconds)
    return {"median": 1e3 * float(np.median(seconds)), "p99": 1e3 * float(np.percentile(seconds, 99)),
            "max": 1e3 * float(seconds.max())}


def fusion_experiment(duration_s: float = 4.0, targets_deg=DEFAULT_TARGETS_DEG, fixation_s: float = 0.5,
                      rest_s: float = 1.0, seed: int = 0, vision_latency_s: float = 0.040,
                      vision_jitter_s: float = 0.010, imu_noise_factor: float = 1.0,
                      head_torque_n_m: float = 0.0, head_frequency_hz: float = 1.0,
                      camera_rate_hz: float = 30.0, physics_dt_s: float = 1e-3,
                      noise: FusionNoise | None = None, progress=None) -> dict:
    """Run the benchmark (module doc) and return its JSON-ready report (angles in deg, times in ms)."""
    import cv2
    from eye_description.camera import load_camera_and_panel
    from eye_description.description import load_description
    from eye_description.head import load_head
    from eye_plant_sim import so3
    from eye_plant_sim.dynamics import EyeModel
    from eye_plant_sim.eye_camera import EyeCamera
    from eye_plant_sim.head import HeadModel
    from eye_plant_sim.moving_head import ServoedMovingHead
    from eye_plant_sim.statics import orientation_from_angles, solve_equilibrium

    from .markers import MarkerOrientation

    cv2.setNumThreads(1)
    description = load_description(with_camera=False)
    head_description = load_head()
    spec = head_description.imu
    robot_imu = dataclasses.replace(
        spec, gyro_noise_density_rad_s_rt_hz=imu_noise_factor * spec.gyro_noise_density_rad_s_rt_hz,
        gyro_bias_instability_rad_s=imu_noise_factor * spec.gyro_bias_instability_rad_s)
    noise = noise or FusionNoise.from_imu_spec(spec)
    eye = EyeModel.from_description(description)
    free = head_torque_n_m != 0.0
    head = HeadModel.from_spec(head_description.head) if free else None

    goals = []
    for horizontal, vertical in targets_deg:
        equilibrium = solve_equilibrium(eye, orientation_from_angles(math.radians(horizontal), math.radians(vertical)))
        if not equilibrium.feasible:
            raise RuntimeError(f"no no-slack equilibrium for the target ({horizontal}, {vertical}) deg")
        goals.append(equilibrium.spindle_rad)
    start = solve_equilibrium(eye, np.eye(3))
    robot = ServoedMovingHead(eye, description.motor, start.rotation, start.spindle_rad, head, robot_imu, seed)
    moving = robot.moving
    camera, panel = load_camera_and_panel()
    eye_camera = EyeCamera(camera, panel, noise_sigma=5.0, blur_px=1.0, seed=seed)
    markers = MarkerOrientation(camera.camera_matrix, camera.distortion, panel, camera.R_eye_camera,
                                camera.t_eye_camera)
    rng = np.random.default_rng(seed + 1000)

    steps = int(round(duration_s / physics_dt_s))
    frame_every = 1.0 / camera_rate_hz
    next_frame_s = 0.0
    times = np.arange(steps + 1) * physics_dt_s
    truth = np.empty((steps + 1, 3, 3))
    speed = np.empty(steps + 1)
    truth[0], speed[0] = moving.state.eye_in_head, 0.0
    vision = []   # (arrival_s, stamp_s, rotation or None)
    goal = start.spindle_rad
    for index in range(steps + 1):
        now = times[index]
        if now >= next_frame_s - 1e-9:
            next_frame_s += frame_every
            grey = eye_camera.render(Rotation.from_matrix(moving.state.eye_in_head))
            estimate = markers.estimate(grey)
            arrival = now + vision_latency_s + rng.uniform(0.0, vision_jitter_s)
            vision.append((arrival, now, None if estimate is None else estimate.rotation.as_matrix()))
            if progress is not None:
                progress()
        if index == steps:
            break
        if now >= rest_s:
            goal = goals[int((now - rest_s) // fixation_s) % len(goals)]
        torque = ([0.0, 0.0, head_torque_n_m * math.sin(2.0 * math.pi * head_frequency_hz * now)] if free
                  else None)
        robot.step(now, physics_dt_s, goal, torque)
        truth[index + 1] = moving.state.eye_in_head
        speed[index + 1] = math.degrees(float(np.linalg.norm(moving.state.relative_omega)))
    eye_samples, head_samples = robot.eye_samples, robot.head_samples

    stamps = np.array([s.stamp_s for s in eye_samples])
    eye_gyro = np.array([s.angular_velocity for s in eye_samples])
    head_gyro = np.array([s.angular_velocity for s in head_samples])
    true_at = _interpolated(times, truth, stamps)
    speed_at = np.interp(stamps, times, speed)
    scored = stamps >= rest_s
    fixation = scored & (speed_at < FIXATION_SPEED_DEG_S)
    saccade = scored & (speed_at > SACCADE_SPEED_DEG_S)

    # Fused and vision-only, in arrival order.
    fusion = OrientationFilter(noise, head_gyro=free)
    fused = np.tile(np.eye(3), (len(stamps), 1, 1))
    held = np.tile(np.eye(3), (len(stamps), 1, 1))
    have_fused = np.zeros(len(stamps), dtype=bool)
    have_vision = np.zeros(len(stamps), dtype=bool)
    arrivals = sorted((v for v in vision if v[2] is not None), key=lambda v: v[0])
    latest_vision = None
    next_arrival = 0
    imu_wall, imu_cpu = [], []
    for k, stamp in enumerate(stamps):
        began, began_cpu = time.perf_counter(), time.thread_time()   # a vision arrived first delays the output
        while next_arrival < len(arrivals) and arrivals[next_arrival][0] <= stamp:
            _, image_stamp, rotation = arrivals[next_arrival]
            fusion.add_vision(image_stamp, rotation)
            latest_vision = rotation
            next_arrival += 1
        estimate = fusion.add_imu(float(stamp), eye_gyro[k], head_gyro[k] if free else None)
        imu_wall.append(time.perf_counter() - began)
        imu_cpu.append(time.thread_time() - began_cpu)
        if estimate is not None:
            fused[k], have_fused[k] = estimate.rotation, True
        if latest_vision is not None:
            held[k], have_vision[k] = latest_vision, True
    if not (have_fused[scored].all() and have_vision[scored].all()):
        raise RuntimeError("no vision orientation before the scored part of the run: lengthen rest_s")

    # Gyro only: from the truth, bias from the rest period, the same integration as the IMU's doc; on a
    # free head the eye in the world and the head (from the head gyro, its bias the same way), then the
    # eye in the head between them.
    period = 1.0 / spec.rate_hz
    at_rest = stamps < rest_s
    bias, head_bias = eye_gyro[at_rest].mean(axis=0), head_gyro[at_rest].mean(axis=0)
    gyro_only = np.empty_like(fused)
    rotation, head_rotation = true_at[0], np.eye(3)
    for k in range(len(stamps)):
        if k:
            rotation = rotation @ so3.exp((eye_gyro[k] - bias) * period)
            if free:
                head_rotation = head_rotation @ so3.exp((head_gyro[k] - head_bias) * period)
        gyro_only[k] = head_rotation.T @ rotation

    latencies = np.array([arrival - stamp for arrival, stamp, rotation in vision if rotation is not None])
    counters = dataclasses.asdict(fusion.counters)
    return {
        "duration_s": duration_s, "seed": seed, "head_free": free, "head_torque_n_m": head_torque_n_m,
        "imu_part": spec.part, "imu_rate_hz": spec.rate_hz, "imu_noise_factor": imu_noise_factor,
        "camera_rate_hz": camera_rate_hz, "frames": len(vision),
        "frames_with_markers": int(sum(v[2] is not None for v in vision)),
        "samples_fixation": int(fixation.sum()), "samples_saccade": int(saccade.sum()),
        "peak_speed_deg_s": float(speed.max()),
        "fused": _scores(_angle_deg(fused[scored], true_at[scored]), fixation[scored], saccade[scored]),
        "vision_only": _scores(_angle_deg(held[scored], true_at[scored]), fixation[scored], saccade[scored]),
        "gyro_only": _scores(_angle_deg(gyro_only[scored], true_at[scored]), fixation[scored], saccade[scored]),
        "vision_latency_ms": {"mean": 1e3 * float(latencies.mean()), "max": 1e3 * float(latencies.max())},
        "fused_latency_ms": _spread_ms(imu_cpu), "fused_latency_wall_ms": _spread_ms(imu_wall),
        "final_bias_error_deg_s": float(np.degrees(np.linalg.norm(
            fusion.latest.eye_gyro_bias - (moving.eye_imu.gyro_bias_rad_s)))),
        "counters": counters,
    }
