"""Dynamixel XM430-W210-R servos as the plant sees them: vectorised over n motors, pure numpy.

One model serves the simulator and the driver's fake Dynamixel bus, so the motor limits are part
of the plant everywhere: a command the real motors could not follow does not look followable.

Model (all at the output shaft, SI; parameters in :class:`eye_description.description.MotorSpec`)
---------------------------------------------------------------------------------------------
- **DC motor behind a 212.6:1 gearbox**, electrical time constant neglected:
  ``i = (V_applied − Ke·ω) / R`` with ``Kt = Ke = τ_stall / i_stall`` and ``R = V / i_stall``.
  So the torque the motor can give at speed ω lies on the datasheet's speed–torque line
  ``|τ| ≤ τ_stall·(1 − ω/ω_ideal)`` for full PWM, and the current is always ``τ_motor / Kt``.
- **Friction** at the output: Coulomb ``τc`` with stiction, plus viscous ``b`` chosen so that the
  free shaft at full PWM runs at exactly the datasheet no-load speed (77 rpm at 12 V).
- **Mechanics**: ``J·ω̇ = Kt·i − τ_load − b·ω − τc·sign(ω)``, with ``τ_load`` the cable's pull
  (tension × spindle radius) acting against winding (positive rotation).
- **Operating modes** as the control table's Operating Mode (11):
  position (3) and extended position (4): a trapezoidal profile (Profile Velocity 112 and
  Profile Acceleration 108; 0 = unlimited) generates the reference that the position PID
  (Position P/I/D gains, defaults 800/0/0, KPP = P/128 PWM units per pulse) tracks with PWM;
  current-based position (5): the same PID, its output read as a current and capped by Goal
  Current (102); current (0): Goal Current; velocity (1): a velocity PI (KVP = P/128,
  KVI = I/65536 per 1 ms control period, the assumed XM430 control period) on a reference ramped
  by the profile acceleration; PWM (16): Goal PWM as a fraction of the supply.
  Every current is clipped to what the supply voltage can drive against the back-EMF, and in
  the current (0) and current-based position (5) modes also to Current Limit (38): the e-manual's
  control table says Current Limit "is used in Torque Control Mode and Current-based Position
  Control Mode", so a low Current Limit does not slow a motor in position mode (3). The position
  goal is clipped to the Min/Max Position Limits in mode 3 and to ±256 rev in modes 4 and 5, as
  the firmware does.
- **Torque disabled**: no current; the shaft is back-driven by the load through the friction.

Integration: semi-implicit Euler with sub-steps of at most 0.25 ms (stable for the servo's
~73 rad/s natural frequency and the 50 /s electrical damping of the reflected inertia).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from eye_description.description import MotorSpec

_MAX_SUBSTEP_S = 2.5e-4
_EXTENDED_LIMIT_RAD = 256 * 2.0 * math.pi
CONTROL_PERIOD_S = 1e-3
"""The XM430's control period assumed by the model, s: the firmware's loops update their output once per period
(the e-manual's gains are per period: KPD = D/16, KPI = I/65536, KVI = I/65536), held in between."""


class OperatingMode(enum.IntEnum):
    """Operating Mode (address 11) of the XM430."""

    CURRENT = 0
    VELOCITY = 1
    POSITION = 3
    EXTENDED_POSITION = 4
    CURRENT_BASED_POSITION = 5
    PWM = 16


_MODE_VALUES = frozenset(int(m) for m in OperatingMode)


def _as_array(value, n: int, dtype=float) -> np.ndarray:
    return np.broadcast_to(np.asarray(value, dtype=dtype), (n,))


def back_emf_matching_d_gain(spec: MotorSpec) -> float:
    """The Position D Gain (register units) that gives current-based position mode (5) the damping mode 3 has.

    In mode 3 the PID's output is a PWM, and the motor's back-EMF damps the shaft: ``i = (Kp V e − Kt ω)/R``.
    In mode 5 the output is a current set by the firmware's current loop, which cancels the back-EMF:
    ``i = (Kp e + Kd (ω_ref − ω)) V/R``. With ``Kd = Kt / V`` (PWM fraction per rad/s, here converted to
    the register: KPD = D/16 per 1 ms control period, as ``MotorBank`` reads it) the two are equal wherever
    neither saturates, so mode 5 below its current cap is the mode-3 servo the planner's linear model assumes.
    """
    return spec.torque_constant_n_m_per_a / spec.supply_voltage_v / _position_d_gain_pwm_s_per_rad(spec, 1.0)


def _position_d_gain_pwm_s_per_rad(spec: MotorSpec, d_gain):
    """Position D Gain (register units) as PWM fraction per rad/s of velocity error (e-manual: KPD = D/16)."""
    return d_gain / 16.0 * (spec.pulses_per_revolution / (2.0 * math.pi)) * CONTROL_PERIOD_S / float(spec.pwm_limit)


def position_gain_pwm_per_rad(spec: MotorSpec) -> float:
    """The position loop's proportional gain as PWM fraction per rad of error (e-manual: KPP = P/128 per pulse)."""
    return spec.position_p_gain / 128.0 * spec.pulses_per_revolution / (2.0 * math.pi) / float(spec.pwm_limit)


def position_loop_current_gains(spec: MotorSpec, mode: int, position_d_gain=None) -> tuple[float, float]:
    """The motor current the position loop draws, unsaturated: A per rad of position error, A per rad/s of speed.

    ``i = kp (reference − position) − kd ω`` (the profile off, so the reference is the goal at rest; no I gain,
    the XM430's default). Current-based position (5): the PID output read as a fraction of the stall current,
    ``kp = KPP V/R``, ``kd = KPD V/R``. Position (3, 4): the output is a PWM and the back-EMF adds its own damping,
    ``i = (PWM V − Kt ω) / R``: ``kd = KPD V/R + Kt/R``. ``position_d_gain``: register value (default the spec's).
    """
    if mode not in (OperatingMode.POSITION, OperatingMode.EXTENDED_POSITION, OperatingMode.CURRENT_BASED_POSITION):
        raise ValueError(f"Operating Mode {mode} has no position loop")
    stall_current_a = spec.supply_voltage_v / spec.winding_resistance_ohm
    d_gain = spec.position_d_gain if position_d_gain is None else position_d_gain
    kd = _position_d_gain_pwm_s_per_rad(spec, d_gain) * stall_current_a
    if mode != OperatingMode.CURRENT_BASED_POSITION:
        kd += spec.torque_constant_n_m_per_a / spec.winding_resistance_ohm
    return position_gain_pwm_per_rad(spec) * stall_current_a, kd


@dataclass(frozen=True)
class _Drive:
    """What :meth:`MotorBank.step` holds fixed over its substeps: the clipped goals and the per-motor
    mode masks, with flags that let a substep skip the loops no motor runs in."""

    position_mode: np.ndarray
    velocity_mode: np.ndarray
    pwm_mode: np.ndarray
    current_mode: np.ndarray
    current_controlled: np.ndarray
    pwm_from_position: np.ndarray
    torque: np.ndarray
    goal: np.ndarray
    goal_velocity: np.ndarray
    goal_current: np.ndarray
    goal_current_magnitude: np.ndarray
    goal_pwm: np.ndarray
    current_limit: np.ndarray
    v_max: np.ndarray
    limited_a: np.ndarray
    acceleration: np.ndarray
    load: np.ndarray
    kpd: np.ndarray
    any_position: bool
    any_velocity: bool
    any_pwm: bool
    any_current_controlled: bool
    all_torque: bool
    all_jump_to_goal: bool

    @classmethod
    def of(cls, mode, torque, position_mode, goal, goal_velocity, goal_current, goal_pwm, current_limit,
           v_max, a_max, load, kpd) -> _Drive:
        velocity_mode = mode == OperatingMode.VELOCITY
        pwm_mode = mode == OperatingMode.PWM
        current_mode = mode == OperatingMode.CURRENT
        current_controlled = current_mode | (mode == OperatingMode.CURRENT_BASED_POSITION)
        limited_a = np.isfinite(a_max)
        return cls(position_mode=position_mode, velocity_mode=velocity_mode, pwm_mode=pwm_mode,
                   current_mode=current_mode, current_controlled=current_controlled,
                   pwm_from_position=position_mode & ~current_controlled, torque=torque, goal=goal,
                   goal_velocity=goal_velocity, goal_current=goal_current,
                   goal_current_magnitude=np.abs(goal_current), goal_pwm=goal_pwm, current_limit=current_limit,
                   v_max=v_max, limited_a=limited_a, acceleration=np.where(limited_a, a_max, 0.0), load=load,
                   kpd=kpd,
                   any_position=bool(position_mode.any()), any_velocity=bool(velocity_mode.any()),
                   any_pwm=bool(pwm_mode.any()), any_current_controlled=bool(current_controlled.any()),
                   all_torque=bool(torque.all()),
                   all_jump_to_goal=bool(np.all(position_mode & ~np.isfinite(v_max) & ~limited_a)))


class MotorBank:
    """n XM430-W210-R servos, state at the output shaft (the spindle), SI units.

    ``position_rad`` is the multi-turn continuous output angle, ``velocity_rad_s`` its rate and
    ``current_a`` the motor current (what Present Current reports). ``reference_position_rad`` and
    ``reference_velocity_rad_s`` are the profile generator's state (the firmware's desired
    trajectory); ``is_moving`` is true while the profile has not reached the goal.
    """

    def __init__(self, spec: MotorSpec, n: int, initial_position_rad=0.0, max_substep_s: float = _MAX_SUBSTEP_S):
        if not 0.0 < max_substep_s <= CONTROL_PERIOD_S:
            raise ValueError(f"max_substep_s must be in (0, {CONTROL_PERIOD_S}] s, got {max_substep_s!r}")
        self.spec = spec
        self.n = int(n)
        #: Longest integration substep, s: 0.25 ms by default; at most the firmware's 1 ms control period.
        self.max_substep_s = float(max_substep_s)
        self.position_rad = np.array(_as_array(initial_position_rad, self.n), dtype=float)
        self.velocity_rad_s = np.zeros(self.n)
        self.current_a = np.zeros(self.n)
        self.reference_position_rad = self.position_rad.copy()
        self.reference_velocity_rad_s = np.zeros(self.n)
        self._position_error_integral = np.zeros(self.n)
        self._velocity_error_integral = np.zeros(self.n)
        self._previous_mode = np.full(self.n, -1)
        self._previous_torque = np.zeros(self.n, dtype=bool)
        kt, r = spec.torque_constant_n_m_per_a, spec.winding_resistance_ohm
        self._kt, self._r, self._v = kt, r, spec.supply_voltage_v
        self._viscous, self._coulomb = spec.viscous_friction_n_m_s, spec.coulomb_friction_n_m
        self._inertia = spec.output_inertia_kg_m2
        pulses_per_rad = spec.pulses_per_revolution / (2.0 * math.pi)
        pwm_full = float(spec.pwm_limit)
        # PID gains in "PWM fraction per SI error" (e-manual: KPP = P/128, KPI = P/65536, KPD = P/16).
        self._kpp = position_gain_pwm_per_rad(spec)
        self._kpi = spec.position_i_gain / 65536.0 * pulses_per_rad / pwm_full / CONTROL_PERIOD_S
        self._kvp = spec.velocity_p_gain / 128.0 / spec.velocity_unit_rad_s / pwm_full
        self._kvi = spec.velocity_i_gain / 65536.0 / spec.velocity_unit_rad_s / pwm_full / CONTROL_PERIOD_S

    @property
    def torque_n_m(self) -> np.ndarray:
        """Motor torque at the output shaft, ``Kt · current`` (N·m)."""
        return self._kt * self.current_a

    @property
    def is_moving(self) -> np.ndarray:
        return (np.abs(self.reference_velocity_rad_s) > 0.0) | (np.abs(self.velocity_rad_s) > 1e-3)

    def step(self, dt_s: float, *, mode, torque_enabled, goal_position_rad=0.0, goal_velocity_rad_s=0.0,
             goal_current_a=0.0, goal_pwm=0.0, profile_velocity_rad_s=0.0, profile_acceleration_rad_s2=0.0,
             current_limit_a=None, load_torque_nm=0.0, position_d_gain=None, trace: list | None = None) -> None:
        """Advance by dt_s. All keyword arrays are (n,) (broadcastable).

        ``profile_*`` = 0 means unlimited (as the XM430 registers do). ``goal_pwm`` is a fraction in
        [-1, 1]. ``load_torque_nm`` is the external torque on the output shaft (cable tension ×
        spindle radius, pulling against winding); with torque disabled the shaft is back-driven by the
        load (free, with friction). ``current_limit_a`` (Current Limit (38), modes 0 and 5 only)
        defaults to the spec's, and ``position_d_gain`` (Position D Gain (80), register units) too.
        ``trace``, when given, gets ``(position_rad, velocity_rad_s)`` copies
        appended after each substep (the spindles' motion within the step).
        """
        if not (dt_s > 0.0 and math.isfinite(dt_s)):
            raise ValueError(f"dt_s must be a positive finite number of seconds, got {dt_s!r}")
        n, spec = self.n, self.spec
        mode = _as_array(mode, n, int)
        torque = _as_array(torque_enabled, n, bool)
        inputs = dict(goal_position=goal_position_rad, goal_velocity=goal_velocity_rad_s,
                      goal_current=goal_current_a, goal_pwm=goal_pwm, profile_velocity=profile_velocity_rad_s,
                      profile_acceleration=profile_acceleration_rad_s2, load=load_torque_nm,
                      current_limit=spec.current_limit_a if current_limit_a is None else current_limit_a,
                      position_d_gain=spec.position_d_gain if position_d_gain is None else position_d_gain)
        values = {key: _as_array(value, n) for key, value in inputs.items()}
        if not np.all(np.isfinite(np.concatenate(list(values.values())))):
            for key, value in values.items():
                if not np.all(np.isfinite(value)):
                    raise ValueError(f"{key} must be finite, got {value.tolist()}")
        if unknown := set(np.unique(mode).tolist()) - _MODE_VALUES:
            raise ValueError(f"unknown operating mode(s) {sorted(unknown)}")

        position_mode = ((mode == OperatingMode.POSITION) | (mode == OperatingMode.EXTENDED_POSITION)
                         | (mode == OperatingMode.CURRENT_BASED_POSITION))
        goal = np.where(mode == OperatingMode.POSITION,
                        np.clip(values["goal_position"], spec.position_limit_min_rad, spec.position_limit_max_rad),
                        np.clip(values["goal_position"], -_EXTENDED_LIMIT_RAD, _EXTENDED_LIMIT_RAD))
        current_limit = np.clip(values["current_limit"], 0.0, spec.current_limit_a)
        goal_velocity = np.clip(values["goal_velocity"], -spec.velocity_limit_rad_s, spec.velocity_limit_rad_s)
        goal_current = np.clip(values["goal_current"], -current_limit, current_limit)
        goal_pwm = np.clip(values["goal_pwm"], -1.0, 1.0)
        v_max = np.where(values["profile_velocity"] > 0.0, values["profile_velocity"], np.inf)
        a_max = np.where(values["profile_acceleration"] > 0.0, values["profile_acceleration"], np.inf)

        # A change of mode or a torque-on restarts the profile from the present state, as the firmware does.
        restart = (mode != self._previous_mode) | (torque & ~self._previous_torque) | ~torque
        self.reference_position_rad = np.where(restart, self.position_rad, self.reference_position_rad)
        self.reference_velocity_rad_s = np.where(restart & position_mode, 0.0,
                                                 np.where(restart, self.velocity_rad_s, self.reference_velocity_rad_s))
        self._position_error_integral[restart] = 0.0
        self._velocity_error_integral[restart] = 0.0
        self._previous_mode, self._previous_torque = mode.copy(), torque.copy()

        drive = _Drive.of(mode, torque, position_mode, goal, goal_velocity, goal_current, goal_pwm,
                          current_limit, v_max, a_max, values["load"],
                          _position_d_gain_pwm_s_per_rad(spec, values["position_d_gain"]))
        substeps = max(1, math.ceil(dt_s / self.max_substep_s - 1e-9))
        h = dt_s / substeps
        for _ in range(substeps):
            self._advance_reference(h, drive)
            current = self._current(h, drive)
            self._advance_mechanics(h, current, drive.load)
            self.current_a = current
            if trace is not None:
                trace.append((self.position_rad.copy(), self.velocity_rad_s.copy()))

    # -- profile generator -------------------------------------------------------------------------
    def _advance_reference(self, h, drive: _Drive):
        """One step of the firmware's trapezoidal profile toward the goal position (or goal velocity).

        The reference accelerates at a_max up to v_max and brakes at a_max so as to stop on the goal;
        with an unlimited velocity and acceleration it jumps to the goal.
        """
        if drive.all_jump_to_goal:
            # Every motor in a position mode with an unlimited profile: the general update below then
            # puts the reference on the goal at rest, in every case.
            self.reference_position_rad = drive.goal.copy()
            self.reference_velocity_rad_s = np.zeros(self.n)
            return
        p, v = self.reference_position_rad, self.reference_velocity_rad_s
        goal, a = drive.goal, drive.acceleration
        distance = goal - p
        # Largest next speed from which the reference can still stop on the goal at a (trapezoidal
        # position update): v'^2 + a h v' <= 2 a (|d| - v h / 2).
        along = np.abs(distance) - 0.5 * np.sign(distance) * v * h
        braking = 0.5 * (-a * h + np.sqrt((a * h) ** 2 + 8.0 * a * np.maximum(along, 0.0)))
        speed = np.minimum(drive.v_max, np.where(drive.limited_a, braking, np.inf))
        wanted = np.where(distance == 0.0, 0.0, np.sign(distance) * np.where(distance == 0.0, 0.0, speed))
        wanted = np.where(drive.position_mode, wanted, np.where(drive.velocity_mode, drive.goal_velocity, v))
        v_new = np.where(drive.limited_a, v + np.clip(wanted - v, -a * h, a * h), wanted)
        jump = ~np.isfinite(v_new)
        p_new = np.where(jump, goal, p + 0.5 * (v + np.where(jump, 0.0, v_new)) * h)
        arrived = drive.position_mode & (jump | (np.sign(goal - p_new) != np.sign(distance))
                                         | (np.abs(goal - p_new) < 1e-12))
        self.reference_position_rad = np.where(arrived, goal, np.where(drive.position_mode, p_new, self.position_rad))
        self.reference_velocity_rad_s = np.where(arrived | jump, 0.0, v_new)

    # -- controller and motor electrics ---------------------------------------------------------------
    def _current(self, h, drive: _Drive):
        omega = self.velocity_rad_s
        position_error = self.reference_position_rad - self.position_rad
        velocity_error = self.reference_velocity_rad_s - omega
        position_output = (self._kpp * position_error + drive.kpd * velocity_error
                           + self._kpi * self._position_error_integral)
        # The PWM the firmware applies: the position loop's output (modes 3, 4), the velocity loop's
        # (1), Goal PWM (16), none in the current-controlled modes (0, 5). Loops no motor runs in are
        # not evaluated.
        pwm = np.where(drive.pwm_from_position, position_output, 0.0)
        if drive.any_velocity:
            velocity_output = self._kvp * velocity_error + self._kvi * self._velocity_error_integral
            pwm = np.where(drive.velocity_mode, velocity_output, pwm)
        if drive.any_pwm:
            pwm = np.where(drive.pwm_mode, drive.goal_pwm, pwm)
        saturated_pwm = np.clip(pwm, -1.0, 1.0)
        current = (saturated_pwm * self._v - self._kt * omega) / self._r
        if drive.any_current_controlled:
            # Current-controlled modes: the wanted current, then what the supply can drive at this speed,
            # then Current Limit.
            stall_current = self._v / self._r
            wanted = np.where(drive.current_mode, drive.goal_current,
                              np.clip(position_output * stall_current, -drive.goal_current_magnitude,
                                      drive.goal_current_magnitude))
            band_high = (self._v - self._kt * omega) / self._r
            band_low = (-self._v - self._kt * omega) / self._r
            current_controlled = np.clip(np.clip(wanted, band_low, band_high), -drive.current_limit, drive.current_limit)
            current = np.where(drive.current_controlled, current_controlled, current)
        if not drive.all_torque:
            current = np.where(drive.torque, current, 0.0)
        # Integrators run only while torque is on and the output is not saturated (anti-windup).
        unsaturated = drive.torque & (np.abs(pwm) < 1.0)
        if drive.any_position:
            self._position_error_integral += np.where(unsaturated & drive.position_mode, position_error * h, 0.0)
        if drive.any_velocity:
            self._velocity_error_integral += np.where(unsaturated & drive.velocity_mode, velocity_error * h, 0.0)
        return current

    # -- mechanics ----------------------------------------------------------------------------------
    def _advance_mechanics(self, h, current, load):
        omega = self.velocity_rad_s
        drive = self._kt * current - load - self._viscous * omega
        coulomb = self._coulomb
        moving = np.abs(omega) > 1e-9
        sticking = ~moving & (np.abs(drive) <= coulomb)
        friction = np.where(moving, coulomb * np.sign(omega), coulomb * np.sign(drive))
        omega_new = omega + h * (drive - friction) / self._inertia
        # Dry friction stops the shaft; it never reverses it.
        crossed = moving & (np.sign(omega_new) != np.sign(omega))
        omega_new = np.where(sticking | crossed, 0.0, omega_new)
        self.position_rad = self.position_rad + 0.5 * (omega + omega_new) * h
        self.velocity_rad_s = omega_new
