"""Gaze stabilisation on a moving head: the vestibulo-ocular reflex, from the head gyro (no rclpy).

:class:`GazeStabilizer` holds the eye's orientation fixed in the world while the head turns, as the
VOR does: at each control period (the driver's 5 ms cycle) it integrates the head gyro's angular
velocity (bias-corrected, :meth:`GazeStabilizer.calibrate` at rest) into the head's orientation in the
world ``ᵂRₕ``, and commands the eye in the head to ``R_des = ᵂR̂ₕᵀ ᵂR_gaze`` through the **exact
equilibrium map** (the plant's inverse statics, :meth:`~eye_controller.plant_models.PlantModels.equilibrium`:
the spindle goals that hold the eye there without slack, with the planner's tension margin, within
the motor position limits).

The goals reach the eye through the servos (a lag of ~27 ms) and the eye on its cables (a damped
second-order mode of ~10 Hz): from goal to eye, ``G(s) ≈ G₀ (1 − τ₁ s + …)``, so a reflex that
commanded the equilibrium of the head's present orientation would lag by ~2π f τ₁ (79° at 4 Hz). The
head's orientation is therefore taken ahead by the inverse of those dynamics to second order,
``ᵂR̂ₕ = ᵂRₕ exp(ω τ₁ + α τ₂)`` (ω the head's rate, α its acceleration from the gyro's difference over
``acceleration_window`` periods), with ``τ₁, τ₂`` from the controller's linear model of the plant
(:func:`lead_coefficients`, the moments of ``G``: ``U₁ = −G₀⁺G₁U₀``, ``U₂ = −G₀⁺(G₁U₁ + G₂U₀)``
along the yaw; 55 ms and 1.2e-3 s² at primary position). The commands change at most
``speed_fraction`` (the planner's, 0.85) of the no-load speed per period. A target beyond the
workspace (no equilibrium without slack) holds the last command and is counted.

**A saccade on a moving head** (:meth:`GazeStabilizer.saccade_to`): the target is a gaze direction in
the world (the frame the stabiliser started in). The held world orientation moves to the one whose
line of sight points there (the shortest rotation from the present line of sight, so no torsion is
added in the world) along a minimum-jerk profile of the human main sequence's duration
(``D = 2.2 ms/° · A + 21 ms``, Carpenter 1988: /work/shared/reference/oculomotor.md), taken ahead by
the same ``τ₁`` as the head; the reflex goes on through it, so the eye lands on the world target however
the head turns meanwhile. The commands keep the speed limit, so on this robot the eye lands later than
the human profile (:func:`world_saccade_experiment` measures it on the fused orientation).

:func:`vor_experiment` is the experiment of issue 13 (``eye-plan vor``): the head, free on its neck,
is driven by yaw torques (sinusoids, or a step) on a robot that differs from the controller's model;
it reports the reflex's gain and phase (eye-in-head against head, ``gain = 1``, ``phase = 0`` for a
perfect reflex, human values about 0.9–1.0 at 0.5–4 Hz) and the gaze's error in the world.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from eye_plant_sim import so3
from eye_plant_sim.head import line_of_sight_yaw

from .plant_models import PlantModels

#: Human horizontal VOR gain in the dark at 0.5–4 Hz (the issue's figure; e.g. Barnes 1993, Leigh & Zee).
HUMAN_GAIN_RANGE = (0.9, 1.0)
#: The human main sequence's duration, ``D = slope · A + intercept`` (Carpenter 1988; reference/oculomotor.md).
MAIN_SEQUENCE_S_PER_DEG, MAIN_SEQUENCE_INTERCEPT_S = 2.2e-3, 21e-3


@dataclass(frozen=True)
class VorConfig:
    """Stabiliser settings: control period (s), the leads (``τ₁`` s, ``τ₂`` s²; None: from the model,
    :func:`lead_coefficients`), the acceleration's difference window (periods), the speed limit."""

    control_period_s: float = 0.005
    lead_s: float | None = None
    lead2_s2: float | None = None
    acceleration_window: int = 4
    speed_fraction: float = 0.85

    def __post_init__(self):
        if not 0.0005 <= self.control_period_s <= 0.05:
            raise ValueError(f"control_period_s = {self.control_period_s} is out of [0.0005, 0.05] s")
        if self.lead_s is not None and not 0.0 <= self.lead_s <= 0.2:
            raise ValueError(f"lead_s = {self.lead_s} is out of [0, 0.2] s")
        if self.lead2_s2 is not None and not 0.0 <= self.lead2_s2 <= 0.01:
            raise ValueError(f"lead2_s2 = {self.lead2_s2} is out of [0, 0.01] s^2")
        if not 1 <= self.acceleration_window <= 50:
            raise ValueError(f"acceleration_window = {self.acceleration_window} is out of 1..50")
        if not 0.05 <= self.speed_fraction <= 1.0:
            raise ValueError(f"speed_fraction = {self.speed_fraction} is out of [0.05, 1]")


@dataclass
class VorCounters:
    updates: int = 0
    outside_workspace: int = 0
    speed_limited: int = 0


@dataclass
class GazeStabilizer:
    """The VOR (module doc): ``start`` it at the eye's orientation, then ``update`` every control period."""

    plant: PlantModels
    config: VorConfig = field(default_factory=VorConfig)
    counters: VorCounters = field(default_factory=VorCounters)

    def __post_init__(self):
        modelled = None
        if self.config.lead_s is None or self.config.lead2_s2 is None:
            modelled = lead_coefficients(self.plant)
        self.lead_s = modelled[0] if self.config.lead_s is None else self.config.lead_s
        self.lead2_s2 = modelled[1] if self.config.lead2_s2 is None else self.config.lead2_s2
        self.max_step_rad = (self.config.speed_fraction * self.plant.motor_limits.speed_max_rad_s
                             * self.config.control_period_s)
        self.head_bias = np.zeros(3)
        self.head_world = np.eye(3)
        self.gaze_world: np.ndarray | None = None
        self.command: np.ndarray | None = None
        self._rates: list[np.ndarray] = []
        self._saccade: tuple[np.ndarray, np.ndarray, float] | None = None   # (from, rotation vector, duration s)
        self._saccade_elapsed_s = 0.0

    def calibrate(self, head_gyro_at_rest: np.ndarray) -> np.ndarray:
        """The head gyro's bias (rad/s) from samples (N, 3) taken with the head still; kept and returned."""
        self.head_bias = np.mean(np.asarray(head_gyro_at_rest, dtype=float).reshape(-1, 3), axis=0)
        return self.head_bias

    def start(self, eye_in_head: np.ndarray, command: np.ndarray) -> None:
        """Hold the gaze where it is now: the eye in the head ``eye_in_head`` (3×3) with the head taken as
        the world's reference (``ᵂRₕ = I``), from the spindle goals ``command`` (rad) in force."""
        self.head_world = np.eye(3)
        self.gaze_world = np.asarray(eye_in_head, dtype=float).copy()
        self.command = np.asarray(command, dtype=float).copy()
        self._rates = []
        self._saccade = None

    def saccade_to(self, direction_world) -> float:
        """Move the held gaze to the world direction ``direction_world`` (3,) (module doc); the saccade's
        amplitude, rad. Its duration is the main sequence's; it starts at the next :meth:`update`."""
        if self.gaze_world is None:
            raise RuntimeError("start() the stabiliser first")
        target = np.asarray(direction_world, dtype=float)
        norm = float(np.linalg.norm(target))
        if not (math.isfinite(norm) and norm > 0.0):
            raise ValueError(f"a gaze direction must be a finite non-zero vector, got {target.tolist()}")
        sight = self.gaze_world[:, 0]
        target = target / norm
        axis = np.cross(sight, target)
        amplitude = math.atan2(float(np.linalg.norm(axis)), float(sight @ target))
        turn = np.zeros(3) if amplitude == 0.0 else amplitude * axis / np.linalg.norm(axis)
        duration = MAIN_SEQUENCE_S_PER_DEG * math.degrees(amplitude) + MAIN_SEQUENCE_INTERCEPT_S
        # The turn in the world, as a rotation vector in the gaze's own frame: gaze(s) = from · exp(s · turn_eye).
        self._saccade = (self.gaze_world.copy(), self.gaze_world.T @ turn, duration)
        self._saccade_elapsed_s = 0.0
        return amplitude

    def _held_gaze(self, dt_s: float) -> np.ndarray:
        """The world orientation to hold this period (``dt_s`` after the last), ``τ₁`` ahead along a saccade in
        progress."""
        if self._saccade is None:
            return self.gaze_world
        start, turn, duration = self._saccade
        self._saccade_elapsed_s += dt_s
        f = min(1.0, (self._saccade_elapsed_s + self.lead_s) / duration)
        self.gaze_world = start @ so3.exp((10 * f ** 3 - 15 * f ** 4 + 6 * f ** 5) * turn)
        if f >= 1.0:
            self._saccade = None
        return self.gaze_world

    def update(self, head_gyro_rad_s: np.ndarray, dt_s: float | None = None) -> np.ndarray:
        """One control period with the head gyro's newest rate (rad/s, head frame), ``dt_s`` after the last
        update (the configured period when None): the spindle goals (rad)."""
        if self.gaze_world is None:
            raise RuntimeError("start() the stabiliser first")
        rate = np.asarray(head_gyro_rad_s, dtype=float) - self.head_bias
        dt = self.config.control_period_s if dt_s is None else dt_s
        mean = 0.5 * (rate + self._rates[-1]) if self._rates else rate
        self._rates = (self._rates + [rate])[-(self.config.acceleration_window + 1):]
        acceleration = (rate - self._rates[0]) / (dt * (len(self._rates) - 1)) if len(self._rates) > 1 else 0.0 * rate
        self.head_world = self.head_world @ so3.exp(mean * dt)
        predicted = self.head_world @ so3.exp(rate * self.lead_s + acceleration * self.lead2_s2)
        desired = predicted.T @ self._held_gaze(dt)
        self.counters.updates += 1
        equilibrium = self.plant.equilibrium(Rotation.from_matrix(desired), check_stability=False)
        if not equilibrium.feasible:
            self.counters.outside_workspace += 1
            return self.command
        step = equilibrium.command - self.command
        if np.any(np.abs(step) > self.max_step_rad):
            self.counters.speed_limited += 1
            step = np.clip(step, -self.max_step_rad, self.max_step_rad)
        self.command = self.command + step
        return self.command


def lead_coefficients(plant: PlantModels, rotation: Rotation | None = None, axis=(0.0, 0.0, 1.0),
                      step_rad: float = 0.01) -> tuple[float, float]:
    """``(τ₁ s, τ₂ s²)``: the lead that inverts the goal-to-eye dynamics to second order (module doc).

    From the continuous linear model at the equilibrium of ``rotation`` (primary position by default),
    goals → eye rotation ``G(s) = C(sI − A)⁻¹B = G₀ + G₁ s + G₂ s² + …`` (``G_k = −C A^{−k−1} B``); for the
    goal change ``U₀`` that turns the eye statically by ``step_rad`` about ``axis``, the command
    ``U₀ + s U₁ + s² U₂`` with ``U₁ = τ₁ U₀``, ``U₂ = τ₂ U₀`` that makes ``G U = G₀ U₀`` to second order,
    projected on the static response ``y₀ = G₀ U₀``.
    """
    rotation = Rotation.identity() if rotation is None else rotation
    here = plant.equilibrium(rotation)
    there = plant.equilibrium(rotation * Rotation.from_rotvec(step_rad * np.asarray(axis, dtype=float)))
    if not (here.feasible and there.feasible):
        raise ValueError(f"no equilibrium to take the lead at: {here.reason or there.reason}")
    point = plant.operating_point(here)
    inverse = np.linalg.inv(point.a)
    rows = inverse[0:3]                      # C A⁻¹ (η is the model's first three states)
    step = there.command - here.command
    g0, g1, g2 = (-rows @ np.linalg.matrix_power(inverse, k) @ point.b @ step for k in range(3))
    first = -float(g0 @ g1) / float(g0 @ g0)
    second = -float(g0 @ (first * g1 + g2)) / float(g0 @ g0)
    return first, second


def sinusoid_phasor(time_s: np.ndarray, signal: np.ndarray, frequency_hz: float) -> complex:
    """Least-squares phasor ``A e^{iφ}`` of ``signal ≈ A sin(2πft + φ) + c + d t`` (a drift absorbed)."""
    w = 2.0 * math.pi * frequency_hz
    basis = np.column_stack([np.sin(w * time_s), np.cos(w * time_s), np.ones_like(time_s), time_s])
    (s, c, *_), *_ = np.linalg.lstsq(basis, signal, rcond=None)
    return complex(s, c)


def robot_description(description, stiffness_factor: float = 1.1, inertia_factor: float = 1.2):
    """The robot the experiments run: the controller's description with stiffer cables and a heavier globe
    (the unknowns of a built eye: cable stiffness ±10 %, the camera's mass in the globe), chosen values."""
    return dataclasses.replace(
        description,
        cables=dataclasses.replace(description.cables,
                                   stiffness_n_per_m=stiffness_factor * description.cables.stiffness_n_per_m),
        eyeball=dataclasses.replace(description.eyeball,
                                    inertia_kg_m2=inertia_factor * np.asarray(description.eyeball.inertia_kg_m2)))


def vor_experiment(frequencies_hz=(0.5, 1.0, 2.0, 4.0), head_amplitude_deg: float = 5.0, cycles: float = 2.0,
                   settle_cycles: float = 0.5, step_deg: float | None = None, step_duration_s: float = 1.0,
                   config: VorConfig | None = None, seed: int = 0, physics_dt_s: float = 1e-3,
                   rest_s: float = 0.5, progress=None) -> dict:
    """Drive the free head with yaw torques and stabilise the gaze (module doc); the JSON-ready report.

    Per frequency the torque is sized by the neck's impedance
    (:func:`eye_plant_sim.head_motion.torque_for_amplitude`: the head turns by about ``head_amplitude_deg``
    at every frequency); after ``rest_s`` at rest (the head gyro's
    bias calibration) the reflex starts with the torque, and gain and phase are fitted over ``cycles``
    after ``settle_cycles``: ``gain = |eye in head| / |head|``, ``phase_deg`` of the eye-in-head's
    phasor against the perfect reflex's ``−head`` (positive: the eye leads). The gaze error is the angle
    between the line of sight in the world and where it was at the start, over the fitted cycles. With
    ``step_deg`` also a torque step that holds the head ``step_deg`` over, for ``step_duration_s``.
    """
    from eye_description.description import load_description
    from eye_description.head import load_head
    from eye_plant_sim.dynamics import EyeModel
    from eye_plant_sim.head import HeadModel
    from eye_plant_sim.head_motion import HeadTorqueProfile, torque_for_amplitude
    from eye_plant_sim.moving_head import ServoedMovingHead

    description = load_description(with_camera=False)
    plant = PlantModels(description)
    robot_eye = EyeModel.from_description(robot_description(description))
    head_description = load_head()
    head = HeadModel.from_spec(head_description.head)
    start = plant.equilibrium(Rotation.identity())
    config = config or VorConfig()
    control_steps = int(round(config.control_period_s / physics_dt_s))

    def run(torque_of, duration_s: float):
        stabilizer = GazeStabilizer(plant, config)
        # The robot starts where its own statics hold the controller's command (its cables differ).
        robot = ServoedMovingHead(robot_eye, description.motor, start.rotation.as_matrix(), start.command, head,
                                  head_description.imu, seed)
        command = start.command
        steps_rest = int(round(rest_s / physics_dt_s))
        steps = steps_rest + int(round(duration_s / physics_dt_s))
        times = np.arange(steps + 1) * physics_dt_s
        head_world, eye_world = np.empty((steps + 1, 3, 3)), np.empty((steps + 1, 3, 3))
        head_world[0], eye_world[0] = robot.state.head_world, robot.state.eye_world
        gaze_start = None
        for index in range(steps):
            now = times[index]
            if index == steps_rest:
                stabilizer.calibrate([s.angular_velocity for s in robot.head_samples])
                stabilizer.start(robot.state.eye_in_head, command)
                gaze_start = robot.state.eye_world.copy()
            if index >= steps_rest and (index - steps_rest) % control_steps == 0:
                command = stabilizer.update(robot.head_samples[-1].angular_velocity)
            torque = torque_of(now - rest_s)
            robot.step(now, physics_dt_s, command, torque)
            head_world[index + 1], eye_world[index + 1] = robot.state.head_world, robot.state.eye_world
        if progress is not None:
            progress()
        return times - rest_s, head_world, eye_world, gaze_start, stabilizer

    def gaze_error_deg(eye_world, gaze_start):
        sight = eye_world[:, :, 0]
        return np.degrees(np.arccos(np.clip(sight @ gaze_start[:, 0], -1.0, 1.0)))

    leads = GazeStabilizer(plant, config)
    report = {"head_amplitude_deg": head_amplitude_deg, "lead_ms": 1e3 * leads.lead_s, "lead2_s2": leads.lead2_s2,
              "control_period_ms": 1e3 * config.control_period_s, "human_gain_range": list(HUMAN_GAIN_RANGE),
              "robot": "cable stiffness x1.1, globe inertia x1.2 of the controller's description; "
                       f"head IMU {head_description.imu.part} with its data sheet's errors (seed {seed})",
              "frequencies": []}
    for frequency in frequencies_hz:
        amplitude = torque_for_amplitude(head, math.radians(head_amplitude_deg), frequency)
        duration = (settle_cycles + cycles) / frequency
        times, head_world, eye_world, gaze_start, stabilizer = run(
            HeadTorqueProfile("sine", amplitude, frequency).torque_at, duration)
        fitted = times >= settle_cycles / frequency
        head_phasor = sinusoid_phasor(times[fitted], line_of_sight_yaw(head_world[fitted]), frequency)
        in_head = line_of_sight_yaw(np.swapaxes(head_world, 1, 2) @ eye_world)
        eye_phasor = sinusoid_phasor(times[fitted], in_head[fitted], frequency)
        ratio = eye_phasor / -head_phasor
        error = gaze_error_deg(eye_world[fitted], gaze_start)
        report["frequencies"].append({
            "freq_hz": frequency, "gain": abs(ratio), "phase_deg": math.degrees(math.atan2(ratio.imag, ratio.real)),
            "head_amplitude_deg": math.degrees(abs(head_phasor)), "torque_amplitude_n_m": amplitude,
            "gaze_error_rms_deg": float(np.sqrt(np.mean(error ** 2))), "gaze_error_max_deg": float(error.max()),
            "outside_workspace": stabilizer.counters.outside_workspace,
            "speed_limited": stabilizer.counters.speed_limited})
    if step_deg is not None:
        step = HeadTorqueProfile("step", torque_for_amplitude(head, math.radians(step_deg), 0.0))
        times, head_world, eye_world, gaze_start, stabilizer = run(step.torque_at, step_duration_s)
        after = times >= 0.0
        error = gaze_error_deg(eye_world[after], gaze_start)
        head_deg = np.degrees(line_of_sight_yaw(head_world[after]))
        in_head_deg = np.degrees(line_of_sight_yaw(np.swapaxes(head_world, 1, 2) @ eye_world)[after])
        report["step"] = {"step_deg": step_deg, "final_head_deg": float(head_deg[-1]),
                          "gain": float(-(in_head_deg[-1] - in_head_deg[0]) / (head_deg[-1] - head_deg[0])),
                          "gaze_error_rms_deg": float(np.sqrt(np.mean(error ** 2))),
                          "gaze_error_max_deg": float(error.max()), "gaze_error_final_deg": float(error[-1]),
                          "outside_workspace": stabilizer.counters.outside_workspace,
                          "speed_limited": stabilizer.counters.speed_limited}
    return report


def world_saccade_experiment(target_deg=(10.0, 5.0), head_frequency_hz: float = 1.0,
                             head_amplitude_deg: float = 5.0, saccade_after_s: float = 0.3, hold_s: float = 0.6,
                             config: VorConfig | None = None, seed: int = 0, physics_dt_s: float = 1e-3,
                             rest_s: float = 0.5, vision_latency_s: float = 0.040,
                             vision_jitter_s: float = 0.010) -> dict:
    """A saccade to a world gaze direction while the head turns, on the fused orientation (module doc).

    The robot of :func:`vor_experiment` (stiffer cables, heavier globe, the simulated BMI088s); its eye
    orientation is what the robot would know: the eye and head gyros fused with vision
    (:class:`eye_vision.fusion.OrientationFilter`, the head gyro's mode; vision the true orientation with
    the filter's σ_v of noise, at 30 Hz, each ``vision_latency_s`` + U(0, ``vision_jitter_s``) late). After
    ``rest_s`` at rest (the biases) the reflex starts on the fused orientation with the head driven by a
    yaw sinusoid; ``saccade_after_s`` later the gaze is sent to ``target_deg`` = (horizontal, vertical)
    in the world (the head's frame at the start; + left, + up). Reported: the landing time (the true line of
    sight within 0.5° of the target for good), and over the last ``hold_s / 2`` the world error of the true
    line of sight and of the fused one (the stabiliser's head orientation times the fused eye in the head),
    RMS and max, deg.
    """
    from eye_description.description import load_description
    from eye_description.head import load_head
    from eye_plant_sim.dynamics import EyeModel
    from eye_plant_sim.head import HeadModel
    from eye_plant_sim.head_motion import HeadTorqueProfile, torque_for_amplitude
    from eye_plant_sim.moving_head import ServoedMovingHead
    from eye_vision.fusion import FusionNoise, OrientationFilter

    description = load_description(with_camera=False)
    plant = PlantModels(description)
    head_description = load_head()
    head = HeadModel.from_spec(head_description.head)
    start = plant.equilibrium(Rotation.identity())
    config = config or VorConfig()
    control_steps = int(round(config.control_period_s / physics_dt_s))
    robot = ServoedMovingHead(EyeModel.from_description(robot_description(description)), description.motor,
                              start.rotation.as_matrix(), start.command, head, head_description.imu, seed)
    noise = FusionNoise.from_imu_spec(head_description.imu)
    fusion = OrientationFilter(noise, head_gyro=True)
    rng = np.random.default_rng(seed + 700)
    stabilizer = GazeStabilizer(plant, config)
    torque = HeadTorqueProfile("sine", torque_for_amplitude(head, math.radians(head_amplitude_deg), head_frequency_hz),
                               head_frequency_hz)
    horizontal, vertical = np.radians(target_deg)
    target = np.array([math.cos(vertical) * math.cos(horizontal), math.cos(vertical) * math.sin(horizontal),
                       math.sin(vertical)])
    steps_rest = int(round(rest_s / physics_dt_s))
    steps_saccade = steps_rest + int(round(saccade_after_s / physics_dt_s))
    steps = steps_saccade + int(round(hold_s / physics_dt_s))
    command, fused, taken, vision, next_frame_s = start.command, None, 0, [], 0.0
    head_at_start = None
    true_error, fused_error, times = [], [], []
    for index in range(steps):
        now = index * physics_dt_s
        if now >= next_frame_s:
            next_frame_s += 1.0 / 30.0
            seen = robot.state.eye_in_head @ so3.exp(rng.normal(0.0, noise.vision_sigma_rad, 3))
            vision.append((now + vision_latency_s + rng.uniform(0.0, vision_jitter_s), now, seen))
        for arrived in [v for v in vision if v[0] <= now]:
            vision.remove(arrived)
            fusion.add_vision(arrived[1], arrived[2])
        for eye_sample, head_sample in zip(robot.eye_samples[taken:], robot.head_samples[taken:]):
            fused = fusion.add_imu(eye_sample.stamp_s, eye_sample.angular_velocity, head_sample.angular_velocity) or fused
        taken = len(robot.eye_samples)
        if index == steps_rest:
            stabilizer.calibrate([s.angular_velocity for s in robot.head_samples])
            stabilizer.start(fused.rotation, command)
            head_at_start = robot.state.head_world.copy()
        if index == steps_saccade:
            amplitude = stabilizer.saccade_to(target)
        if index >= steps_rest and (index - steps_rest) % control_steps == 0:
            command = stabilizer.update(robot.head_samples[-1].angular_velocity)
        robot.step(now, physics_dt_s, command, torque.torque_at(now - rest_s) if index >= steps_rest else None)
        if index >= steps_saccade:
            sight = (head_at_start.T @ robot.state.eye_world)[:, 0]
            fused_sight = (stabilizer.head_world @ fused.rotation)[:, 0]
            times.append(now + physics_dt_s - steps_saccade * physics_dt_s)
            true_error.append(math.degrees(math.acos(min(1.0, float(sight @ target)))))
            fused_error.append(math.degrees(math.acos(min(1.0, float(fused_sight @ target)))))
    times, true_error, fused_error = np.array(times), np.array(true_error), np.array(fused_error)
    outside = np.nonzero(true_error > 0.5)[0]
    landed = outside[-1] + 1 if outside.size else 0
    held = times >= times[-1] - 0.5 * hold_s
    return {"target_deg": list(target_deg), "amplitude_deg": math.degrees(amplitude),
            "head_frequency_hz": head_frequency_hz, "head_amplitude_deg": head_amplitude_deg,
            "main_sequence_duration_ms": 1e3 * (MAIN_SEQUENCE_S_PER_DEG * math.degrees(amplitude)
                                                + MAIN_SEQUENCE_INTERCEPT_S),
            "landing_time_ms": 1e3 * float(times[landed]) if landed < times.size else None,
            "world_error_true_rms_deg": float(np.sqrt(np.mean(true_error[held] ** 2))),
            "world_error_true_max_deg": float(true_error[held].max()),
            "world_error_fused_rms_deg": float(np.sqrt(np.mean(fused_error[held] ** 2))),
            "world_error_fused_max_deg": float(fused_error[held].max()),
            "speed_limited": stabilizer.counters.speed_limited,
            "outside_workspace": stabilizer.counters.outside_workspace,
            "series": {"time_ms": (1e3 * times).tolist(), "true_error_deg": true_error.tolist(),
                       "fused_error_deg": fused_error.tolist()}}
