"""The eye with its six XM430 servos in the loop, and paper 003's step experiment (Fig. 7).

:class:`CoupledPlant` couples :class:`~eye_plant_sim.motor.MotorBank` and the six-cable eye: the
motors see each cable's pull as their load (tension × spindle radius), and the eye sees the
motors' actual output angles. So whatever the motors cannot follow (speed, torque, current) the
eye does not follow either.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from eye_description.description import MotorSpec
from eye_description.frames import MUSCLES, as_gaze_angles

from .cables import active_pulley_points
from .dynamics import EyeModel, SingleEyeStepper
from .motor import MotorBank, OperatingMode
from .statics import solve_equilibrium

#: Agonist and antagonist cable for a positive step on each axis (frames.py signs: + = adduction / up).
STEP_PAIRS = {"horizontal": ("MR", "LR"), "vertical": ("SR", "IR")}


class CoupledPlant:
    """One eye and its six servos, stepped together at ``dt_s`` (default 1 kHz)."""

    def __init__(self, model: EyeModel, motor: MotorSpec, rotation0: np.ndarray, motor0_rad: np.ndarray):
        self.model = model
        self.motors = MotorBank(motor, model.n_cables, motor0_rad)
        self.rotation = np.array(rotation0, dtype=float)
        self.omega = np.zeros(3)
        self.tensions_n = model.tensions(self.rotation, self.motors.position_rad)
        self._stepper = SingleEyeStepper(model)

    def step(self, dt_s: float, *, mode=OperatingMode.POSITION, torque_enabled=True, **motor_commands) -> None:
        """Advance both by ``dt_s``; ``motor_commands`` are :meth:`MotorBank.step`'s goal/profile keywords."""
        self.motors.step(dt_s, mode=mode, torque_enabled=torque_enabled,
                         load_torque_nm=self.tensions_n * self.model.spindle_radius_m, **motor_commands)
        self.step_eye(dt_s)

    def step_eye(self, dt_s: float, spindle_rad: np.ndarray | None = None) -> None:
        """Advance the eye alone by ``dt_s``, the spindles held at the motors' angles (or at ``spindle_rad``)."""
        spindle = self.motors.position_rad if spindle_rad is None else np.asarray(spindle_rad, dtype=float)
        self.rotation, self.omega, _ = self._stepper.step(self.rotation, self.omega, spindle, dt_s)
        self.tensions_n = self.model.tensions(self.rotation, spindle)


@dataclass(frozen=True)
class StepResponse:
    """Eye angle (deg, frames.py Fick convention) after an agonist/antagonist motor step."""

    time_s: np.ndarray
    angle_deg: np.ndarray
    final_deg: float
    rise_time_ms: float        # 10 % → 90 % of the final change
    overshoot_pct: float       # peak beyond the final value, % of the final change
    min_tension_n: float

    def as_dict(self) -> dict:
        return {"final_deg": self.final_deg, "rise_time_ms": self.rise_time_ms,
                "overshoot_pct": self.overshoot_pct, "min_tension_n": self.min_tension_n}


def step_response(model: EyeModel, motor: MotorSpec, axis: str, motor_step_deg: float,
                  duration_s: float = 0.6, dt_s: float = 1e-3, with_motors: bool = True) -> StepResponse:
    """Paper 003 Fig. 7: from the primary-position equilibrium, agonist +A and antagonist −A.

    The XM430s run in position mode with an unlimited profile (a step goal), so the eye's motion
    includes the servos' own speed and torque limits; ``with_motors=False`` applies the step to
    the spindles instantly instead.
    """
    if axis not in STEP_PAIRS:
        raise ValueError(f"axis must be one of {sorted(STEP_PAIRS)}, got {axis!r}")
    start = solve_equilibrium(model, np.eye(3))
    if not start.feasible:
        raise RuntimeError(f"primary position is not an equilibrium: {start.reason}")
    agonist, antagonist = (MUSCLES.index(name) for name in STEP_PAIRS[axis])
    goal = start.spindle_rad.copy()
    goal[agonist] += math.radians(motor_step_deg)
    goal[antagonist] -= math.radians(motor_step_deg)
    plant = CoupledPlant(model, motor, start.rotation, start.spindle_rad)
    component = 0 if axis == "horizontal" else 1
    n_steps = int(round(duration_s / dt_s))
    angles, lowest = np.empty(n_steps + 1), np.inf
    angles[0] = as_gaze_angles(Rotation.from_matrix(plant.rotation))[component]
    for index in range(1, n_steps + 1):
        if with_motors:
            plant.step(dt_s, goal_position_rad=goal)
        else:
            plant.step_eye(dt_s, goal)
        lowest = min(lowest, float(plant.tensions_n.min()))
        angles[index] = as_gaze_angles(Rotation.from_matrix(plant.rotation))[component]
    angle_deg = np.degrees(angles - angles[0])
    time_s = np.arange(n_steps + 1) * dt_s
    final = float(angle_deg[-1])
    normalised = angle_deg / final if final != 0.0 else np.zeros_like(angle_deg)
    t10 = time_s[np.argmax(normalised >= 0.1)]
    t90 = time_s[np.argmax(normalised >= 0.9)]
    overshoot = max(0.0, float(normalised.max() - 1.0)) * 100.0
    return StepResponse(time_s, angle_deg, final, (t90 - t10) * 1e3, overshoot, lowest)


#: For the half-angle test: each rectus, and the gaze axis orthogonal to its own action along which
#: its pulling direction should turn by half the eye's rotation (frames.py signs: + = left / up).
HALF_ANGLE_GAZE = {"MR": "vertical", "LR": "vertical", "SR": "horizontal", "IR": "horizontal"}


def _pulling_axis(model: EyeModel, index: int, rotation: np.ndarray, part: str) -> np.ndarray:
    """Head-frame torque axis per newton of cable ``index``: the whole torque, or only its wrap's."""
    if part == "total":
        return -rotation @ model.path_lengths(rotation)[1][index]
    point = model.head_points_in_eye(np.eye(3))[index]
    if model.pulley_models and model.pulley_models[index] == "active":
        point = active_pulley_points(rotation, model.pulley_point_m[[index]], model.pulley_fraction)[0]
    return np.cross(rotation @ model.insertion_eye_m[index], point)


def pulling_axis_turn(model: EyeModel, muscle: str, gaze_axis: str, angle_rad: float, part: str = "total") -> float:
    """Fraction of the eye's rotation by which ``muscle``'s pulling axis turns (0: head-fixed, 1: eye-fixed).

    The eye turns from primary position by ``angle_rad`` along ``gaze_axis`` ("horizontal" or
    "vertical", at Listing's law, so a single rotation about the head's z or y axis). The pulling
    axis is the head-frame direction of the torque per newton of tension, ``−R g`` (for active
    pulleys it includes the pulley's reaction, :func:`eye_plant_sim.cables.active_pulley_paths`). Its
    turn is the signed angle about the eye's rotation axis between its projections, at primary and
    at the eccentric gaze, onto the plane normal to that axis, divided by the eye's rotation. The
    half-angle rule of Listing's law asks for ½ (Demer's active-pulley hypothesis; Raphan 1998).
    ``part="wrap"`` takes instead the axis of the force the cable puts on the globe along its wrap,
    ``R p × P`` (P the point the cable leaves for the globe), without an active pulley's reaction:
    the pulling direction in the sense of a pulley held by the orbit.
    """
    from .statics import orientation_from_angles

    index = model.muscles.index(muscle)
    horizontal, vertical = (angle_rad, 0.0) if gaze_axis == "horizontal" else (0.0, angle_rad)
    rotation = orientation_from_angles(horizontal, vertical)
    axis = rotation.as_rotvec() / np.linalg.norm(rotation.as_rotvec())
    primary = _pulling_axis(model, index, np.eye(3), part)
    eccentric = _pulling_axis(model, index, rotation.as_matrix(), part)

    def projected(vector):
        flat = vector - np.dot(vector, axis) * axis
        return flat / np.linalg.norm(flat)

    before, after = projected(primary), projected(eccentric)
    turn = math.atan2(float(np.dot(np.cross(before, after), axis)), float(np.dot(before, after)))
    return turn / abs(float(np.linalg.norm(rotation.as_rotvec())))


def half_angle_table(model: EyeModel, angles_deg=(20.0, 40.0), part: str = "total") -> dict:
    """:func:`pulling_axis_turn` for each rectus, both directions, at each angle: ``{muscle: {"+20": f, ...}}``."""
    return {muscle: {f"{sign * angle:+g}": pulling_axis_turn(model, muscle, gaze, math.radians(sign * angle), part)
                     for angle in angles_deg for sign in (-1.0, 1.0)}
            for muscle, gaze in HALF_ANGLE_GAZE.items()}
