"""The plant's eye on a moving head, with its IMUs: what :class:`~eye_plant_sim.simulation.PlantSimulation`
runs when the head is free or the IMUs are on (no rclpy).

:class:`MovingHead` holds the eye–head state of :mod:`eye_plant_sim.head` and advances it by physics
steps with the spindle angles the plant gives it and the applied head torque in force at each step
(the newest one stamped at or before the step's start; a torque holds until the next). It checks
each head-torque sample (:meth:`MovingHead.apply_head_torque`): non-finite values and stamps before
the previous one are dropped, a torque whose magnitude exceeds the head's ``max_torque_n_m`` is
clamped to it, direction kept; each case is counted. The two :class:`~eye_plant_sim.imu.SimulatedImu`
sample at their own rate on the simulated clock (sample k at ``k / rate``): their truth is the state
interpolated between the physics steps around the sample's time (orientation along the geodesic,
angular velocity linearly, the angular acceleration the step's difference quotient), so the samples
do not depend on how the plant groups its steps into ticks. :class:`ServoedMovingHead` adds the
XM430s, for the experiments that run without the plant node (fusion, VOR).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from eye_description.description import MotorSpec
from eye_description.frames import HEAD_FRAME
from eye_description.head import ImuSpec

from . import so3
from .dynamics import EyeModel
from .head import CoupledStepper, EyeHeadModel, EyeHeadState, HeadModel
from .imu import SimulatedImu, body_specific_force
from .motor import MotorBank, OperatingMode

#: The plant's head: ``fixed`` to the world (today's plant) or ``free`` on its neck.
HEAD_MODES = ("fixed", "free")
#: Applied head torques kept for the steps still to integrate (a tick needs only the newest few).
TORQUE_HISTORY = 64


@dataclass
class HeadInputCounters:
    """Head-torque samples accepted, clamped (accepted at the limit) and dropped, per reason."""

    accepted: int = 0
    clamped: int = 0
    dropped: dict = field(default_factory=lambda: {"non_finite": 0, "wrong_frame": 0, "time_backwards": 0})

    @property
    def dropped_total(self) -> int:
        return sum(self.dropped.values())


@dataclass(frozen=True)
class ImuReading:
    """One IMU sample: its time (s), gyroscope (rad/s) and accelerometer (m/s²), sensor frame."""

    stamp_s: float
    angular_velocity: np.ndarray
    linear_acceleration: np.ndarray


class MovingHead:
    """The eye–head pair of the plant, its applied torques and its IMUs (module doc)."""

    def __init__(self, eye: EyeModel, eye_in_head: np.ndarray, head: HeadModel | None, imu: ImuSpec | None,
                 imu_seed: int = 0, start_time_s: float = 0.0):
        self.model = EyeHeadModel(eye, head)
        self.state = EyeHeadState.at_rest(eye_in_head)
        self._stepper = CoupledStepper(self.model)
        self.counters = HeadInputCounters()
        self._torque_stamps: list[float] = []
        self._torques: list[np.ndarray] = []
        self._last_torque_stamp_s = -math.inf
        self.imu_spec = imu
        self.eye_imu = self.head_imu = None
        self.eye_readings: list[ImuReading] = []
        self.head_readings: list[ImuReading] = []
        if imu is not None:
            # Two generators from one seed, drawn in a fixed order: the eye's unit, then the head's.
            self.eye_imu = SimulatedImu(imu, imu.eye_mount_m, imu_seed)
            self.head_imu = SimulatedImu(imu, imu.head_mount_m, imu_seed + 1)
            self._imu_period_ns = int(round(1e9 / imu.rate_hz))
            self._next_imu_ns = (int(round(start_time_s * 1e9)) // self._imu_period_ns + 1) * self._imu_period_ns

    @property
    def free(self) -> bool:
        return self.model.head is not None

    # -- input ----------------------------------------------------------------------------------------
    def apply_head_torque(self, torque, stamp_s: float, frame_id: str = HEAD_FRAME) -> str | None:
        """Take an applied head torque (N·m, in ``frame_id``, which must be the head's) from ``stamp_s`` on,
        or say why it is dropped. A torque above the head's limit is clamped (and counted) and taken; it
        returns None then too.
        """
        values = list(torque)
        reason = None
        if len(values) != 3 or not all(math.isfinite(v) for v in values):
            reason = ("non_finite", f"the torque must be three finite numbers, got {values}")
        elif frame_id != HEAD_FRAME:
            reason = ("wrong_frame", f"the torque must be in frame {HEAD_FRAME!r}, got {frame_id!r}")
        elif not math.isfinite(stamp_s) or stamp_s < self._last_torque_stamp_s:
            reason = ("time_backwards", f"stamp {stamp_s:.6f} s is before the previous torque's "
                                        f"{self._last_torque_stamp_s:.6f} s")
        if reason is not None:
            self.counters.dropped[reason[0]] += 1
            return f"{reason[0]}: {reason[1]}"
        applied = np.array(values, dtype=float)
        if self.free:
            applied, clamped = self.model.head.clamp_torque(applied)
            self.counters.clamped += int(clamped)
        if self._torque_stamps and self._torque_stamps[-1] == stamp_s:
            self._torques[-1] = applied
        else:
            self._torque_stamps.append(stamp_s)
            self._torques.append(applied)
            if len(self._torques) > TORQUE_HISTORY:
                del self._torque_stamps[0], self._torques[0]
        self._last_torque_stamp_s = stamp_s
        self.counters.accepted += 1
        return None

    def torque_at(self, time_s: float) -> np.ndarray | None:
        """The applied torque in force at ``time_s`` (None before the first)."""
        for stamp, torque in zip(reversed(self._torque_stamps), reversed(self._torques)):
            if stamp <= time_s + 1e-12:
                return torque
        return None

    # -- dynamics ---------------------------------------------------------------------------------------
    def advance(self, start_s: float, dt_s: float, motors: np.ndarray) -> None:
        """Integrate one physics step per row of ``motors`` (spindle angles, rad) from ``start_s``, and
        take the IMU samples that fall in the interval."""
        states = [self.state]
        for index, motor in enumerate(motors):
            torque = self.torque_at(start_s + index * dt_s) if self.free else None
            states.append(self._stepper.step(states[-1], motor, dt_s, torque))
        self.state = states[-1]
        if self.eye_imu is not None and len(motors):
            self._sample_imus(start_s, dt_s, states)

    def _sample_imus(self, start_s: float, dt_s: float, states: list[EyeHeadState]) -> None:
        end_ns = int(round((start_s + (len(states) - 1) * dt_s) * 1e9))
        start_ns = int(round(start_s * 1e9))
        while self._next_imu_ns <= end_ns:
            stamp_ns = self._next_imu_ns
            self._next_imu_ns += self._imu_period_ns
            if stamp_ns <= start_ns:
                continue          # before the state this advance began from (a skipped stretch)
            position = (stamp_ns - start_ns) * 1e-9 / dt_s
            index = min(int(position), len(states) - 2)
            fraction = position - index
            before, after = states[index], states[index + 1]
            for imu, readings, rotations, omegas in (
                    (self.eye_imu, self.eye_readings, (before.eye_world, after.eye_world),
                     (before.eye_omega, after.eye_omega)),
                    (self.head_imu, self.head_readings, (before.head_world, after.head_world),
                     (before.head_omega, after.head_omega))):
                rotation = rotations[0] @ so3.exp(fraction * np.array(so3.log_floats(rotations[0].T @ rotations[1])))
                omega = (1.0 - fraction) * omegas[0] + fraction * omegas[1]
                alpha = (omegas[1] - omegas[0]) / dt_s
                force = body_specific_force(rotation, omega, alpha, imu.mount_m, self.imu_spec.gravity_m_s2)
                gyro, accel = imu.measure(omega, force)
                readings.append(ImuReading(stamp_ns * 1e-9, gyro, accel))

    def take_imu_readings(self) -> tuple[list[ImuReading], list[ImuReading]]:
        """The eye's and the head's IMU samples since the last call, in time order."""
        eye, head = self.eye_readings, self.head_readings
        self.eye_readings, self.head_readings = [], []
        return eye, head


class ServoedMovingHead:
    """The experiments' robot: :class:`MovingHead` (the eye on its head, with its IMUs) and the six XM430s
    in position mode, loaded by the cables' pull (as :class:`~eye_plant_sim.head.HeadedPlant`), stepped
    one physics step at a time; the IMU samples collect in ``eye_samples`` and ``head_samples``."""

    def __init__(self, eye: EyeModel, motor: MotorSpec, eye_in_head: np.ndarray, motor0_rad: np.ndarray,
                 head: HeadModel | None, imu: ImuSpec | None, imu_seed: int = 0):
        self.eye = eye
        self.moving = MovingHead(eye, eye_in_head, head, imu, imu_seed)
        self.motors = MotorBank(motor, eye.n_cables, motor0_rad)
        self.eye_samples: list[ImuReading] = []
        self.head_samples: list[ImuReading] = []

    @property
    def state(self) -> EyeHeadState:
        return self.moving.state

    def step(self, time_s: float, dt_s: float, goal_position_rad: np.ndarray, head_torque=None) -> None:
        """Advance from ``time_s`` by ``dt_s`` with the motors toward ``goal_position_rad`` (rad) and, on a
        free head, ``head_torque`` (N·m, head frame) applied from ``time_s``."""
        tensions = self.eye.tensions(self.moving.state.eye_in_head, self.motors.position_rad)
        self.motors.step(dt_s, mode=OperatingMode.POSITION, torque_enabled=True, goal_position_rad=goal_position_rad,
                         load_torque_nm=tensions * self.eye.spindle_radius_m)
        if head_torque is not None:
            self.moving.apply_head_torque(head_torque, time_s)
        self.moving.advance(time_s, dt_s, self.motors.position_rad[None, :])
        eye, head = self.moving.take_imu_readings()
        self.eye_samples += eye
        self.head_samples += head
