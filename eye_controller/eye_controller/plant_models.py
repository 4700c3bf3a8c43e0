"""What the planner needs from the plant, taken from ``eye_plant_sim`` (no rclpy; nothing re-derived).

- **Exact equilibria**: :func:`eye_plant_sim.statics.solve_equilibrium` (closest-to-pretension
  tensions, every cable ≥ the minimum, motors within limits, stiffness positive definite).
- **Linear models**: :func:`eye_plant_sim.linearize.linearize` with the XM430 position servos as
  states (``ξ = [η, δω, δu, δu̇]``, input the goal positions), so the plan accounts for the servo
  lag (about 25 ms at the default position P gain) as well as the eye's dynamics.
- **The command that holds an equilibrium**: the servo's static balance in that linear model,
  ``gain·(u_cmd − u) = r_s·t``, gives the goal position ``u_cmd = u + r_s t / gain`` that keeps the
  loaded spindle at the statics angle ``u`` (about 3 mrad above it at 3 N). This is the planner's
  ``u_des`` (paper 001 eq. 40), exact up to the servo's dry friction.
- **Hardware limits**: the XM430 position limits, its no-load speed and the cables' minimum tension.
- **A tension floor for targets**: the planner's equilibria are solved with every cable at least
  ``equilibrium_margin_n`` above the description's minimum tension (a model with a raised
  ``min_tension_n`` handed to the same statics). An equilibrium with cables exactly at the
  minimum is exact but fragile: the servo's dry friction or a transient overshoot slackens a
  cable there, and with a cable slack the nonlinear eye can settle elsewhere (seen at 11° off
  in the batch before this floor). Slack is still counted against the true minimum.
- **Margins where the model is uncertain** (``uncertainty_z`` > 0): a resting equilibrium must also
  keep its cables taut and the eye stiff for every robot within ``z`` standard deviations of the
  model's stated uncertainty (:mod:`eye_controller.robustness`); others are refused as
  ``outside_workspace`` with the reason. In flight, the plan keeps the tensions of
  :attr:`PlantModels.dynamic_corner` above its floor as well as the model's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from eye_controller.optimal_control import CommandLimits
from eye_controller.robustness import UncertaintyScreen, dynamic_corner
from eye_description.description import EyeDescription
from eye_plant_sim.dynamics import EyeModel
from eye_plant_sim.linearize import linearize
from eye_plant_sim.motor import position_gain_pwm_per_rad
from eye_plant_sim.equilibrium import StaticEquilibrium
from eye_plant_sim.statics import solve_equilibrium

#: Equilibria kept by :meth:`PlantModels.equilibrium` (the same orientation is asked for more than once:
#: when a batch draws a target and when it plans to it, at a path's ends), oldest dropped first.
EQUILIBRIUM_CACHE_SIZE = 4096


@dataclass(frozen=True)
class HeldEquilibrium:
    """An exact equilibrium (or why there is none), with the servo goal positions that hold it.

    ``spindle_rad`` are the statics' spindle angles; ``command`` the goal positions that keep the
    loaded spindles there (module doc).
    """

    feasible: bool
    reason: str
    rotation: Rotation
    spindle_rad: np.ndarray       # (6,) statics spindle angles
    command: np.ndarray           # (6,) goal positions that hold them under load
    tensions_n: np.ndarray        # (6,)
    static: StaticEquilibrium     # the plant's own result

    @property
    def extra_state(self) -> np.ndarray:
        """The servo states at rest: spindle angles and zero spindle speeds."""
        return np.concatenate([self.spindle_rad, np.zeros_like(self.spindle_rad)])


@dataclass(frozen=True)
class OperatingPoint:
    """The continuous linear model at an equilibrium, in the plant's local coordinates."""

    a: np.ndarray
    b: np.ndarray
    tension_state: np.ndarray
    tension_input: np.ndarray
    command: np.ndarray
    tensions_n: np.ndarray
    extra_state: np.ndarray


#: The default tension floor of the planner's resting equilibria above the minimum tension, N.
EQUILIBRIUM_MARGIN_N = 0.5


class PlantModels:
    """Equilibria and linear models of one eye description (module doc)."""

    def __init__(self, description: EyeDescription, path: str = "wrapped", equilibrium_margin_n: float = EQUILIBRIUM_MARGIN_N,
                 uncertainty_z: float = 0.0):
        if not 0.0 <= equilibrium_margin_n < np.min(description.cables.pretension_n):
            raise ValueError(f"equilibrium_margin_n must be in [0, pretension), got {equilibrium_margin_n}")
        if not 0.0 <= uncertainty_z <= 5.0:
            raise ValueError(f"uncertainty_z must be in [0, 5], got {uncertainty_z}")
        self.description = description
        #: Standard deviations of the model's uncertainty a resting equilibrium must withstand (0: off).
        self.uncertainty_z = float(uncertainty_z)
        self.screen = UncertaintyScreen(description, path) if uncertainty_z > 0 else None
        #: The least damped, heaviest robot within ``uncertainty_z`` (:func:`~eye_controller.robustness.dynamic_corner`),
        #: whose tensions the planner keeps above its floor too; None where the model is taken as certain.
        self.dynamic_corner = dynamic_corner(description, uncertainty_z, path) if uncertainty_z > 0 else None
        self.model = EyeModel.from_description(description, path=path)
        self.equilibrium_margin_n = float(equilibrium_margin_n)
        self._equilibria: dict[tuple[bytes, bool], HeldEquilibrium] = {}
        self._statics_model = EyeModel.from_description(
            description, path=path, min_tension_n=self.model.min_tension_n + self.equilibrium_margin_n)
        motor = description.motor
        self.servo_gain_n_m_per_rad = (motor.torque_constant_n_m_per_a * motor.supply_voltage_v
                                       * position_gain_pwm_per_rad(motor) / motor.winding_resistance_ohm)
        #: Goal-minus-spindle error at which the position loop's PWM saturates (the linear model's validity).
        self.servo_saturation_error_rad = 1.0 / position_gain_pwm_per_rad(motor)
        #: The servo's velocity lag: a ramp is followed this far behind, damping / gain (about 27 ms).
        self.servo_lag_s = ((motor.torque_constant_n_m_per_a ** 2 / motor.winding_resistance_ohm
                             + motor.viscous_friction_n_m_s) / self.servo_gain_n_m_per_rad)
        n = self.model.n_cables
        self.motor_limits = CommandLimits(np.full(n, motor.position_limit_min_rad),
                                          np.full(n, motor.position_limit_max_rad),
                                          np.full(n, motor.no_load_speed_rad_s),
                                          np.full(n, self.model.min_tension_n))

    @property
    def n_motors(self) -> int:
        return self.model.n_cables

    def servo_rows(self, error_fraction: float, speed_fraction: float):
        """Bounds on ``C [x; u]`` per knot: ``|u_goal − u| ≤ f·e_sat`` and ``|u̇| ≤ f·v_no-load``.

        State layout of :meth:`operating_point` in the planner's chart: ``[η, ω, u (6), u̇ (6)]``.
        """
        n = self.n_motors
        states = 6 + 2 * n
        error = np.zeros((n, states + n))
        error[:, 6:6 + n] = -np.eye(n)
        error[:, states:] = np.eye(n)
        speed = np.zeros((n, states + n))
        speed[:, 6 + n:states] = np.eye(n)
        bound = np.concatenate([np.full(n, error_fraction * self.servo_saturation_error_rad),
                                speed_fraction * self.motor_limits.speed_max_rad_s])
        return np.vstack([error, speed]), -bound, bound

    def holding_command(self, spindle_rad: np.ndarray, tensions_n: np.ndarray) -> np.ndarray:
        """Goal positions that hold the spindles at ``spindle_rad`` against ``tensions_n``."""
        return spindle_rad + self.model.spindle_radius_m * tensions_n / self.servo_gain_n_m_per_rad

    def equilibrium(self, rotation: Rotation, check_stability: bool = True) -> HeldEquilibrium:
        """The no-slack equilibrium at ``rotation`` and the goal positions that hold it.

        ``check_stability=False`` skips the stiffness tests of
        :func:`eye_plant_sim.statics.solve_equilibrium` (the tensions are then those closest to
        pretension): for points the eye only passes through, which need no stable rest.
        """
        key = (rotation.as_quat().tobytes(), check_stability)
        if key not in self._equilibria:
            if len(self._equilibria) >= EQUILIBRIUM_CACHE_SIZE:
                self._equilibria.pop(next(iter(self._equilibria)))
            self._equilibria[key] = self._solve_equilibrium(rotation, check_stability)
        return self._equilibria[key]

    def _solve_equilibrium(self, rotation: Rotation, check_stability: bool) -> HeldEquilibrium:
        static = solve_equilibrium(self._statics_model, rotation, check_stability=check_stability)
        if not static.feasible:
            nan = np.full(self.n_motors, np.nan)
            return HeldEquilibrium(False, static.reason, rotation, nan, nan, nan, static)
        command = self.holding_command(static.spindle_rad, static.tensions_n)
        if np.any(command < self.motor_limits.position_min_rad) or np.any(command > self.motor_limits.position_max_rad):
            nan = np.full(self.n_motors, np.nan)
            return HeldEquilibrium(False, "motor limits: the goal position that holds a loaded spindle here is "
                                   "beyond the position limits", rotation, nan, nan, nan, static)
        if self.screen is not None and check_stability:
            # The prior's verdict, or the learnt robot's where landings have shown it (learnt_deviations).
            verdicts = [spread.passes(self.model.min_tension_n, self.uncertainty_z)
                        for spread in self.screen.spreads(static.rotation, static.spindle_rad, static.tensions_n)]
            if not any(safe for safe, _ in verdicts):
                reason = verdicts[0][1] + ("" if len(verdicts) == 1 else f"; learnt robot: {verdicts[1][1]}")
                nan = np.full(self.n_motors, np.nan)
                return HeldEquilibrium(False, reason, rotation, nan, nan, nan, static)
        return HeldEquilibrium(True, "", rotation, static.spindle_rad, command, static.tensions_n, static)

    def learnt_deviations(self, mean: np.ndarray, covariance: np.ndarray) -> None:
        """The robot's deviations from the model as landings have shown them (:meth:`UncertaintyScreen.learnt`): from
        now on the screen, if any, passes an equilibrium that either the prior or that robot's ``N(mean, covariance)``
        holds within ``uncertainty_z`` standard deviations (the cached equilibria are forgotten)."""
        if self.screen is not None:
            self.screen.learnt(mean, covariance)
            self._equilibria.clear()

    def operating_point(self, equilibrium: HeldEquilibrium, model: EyeModel | None = None) -> OperatingPoint:
        """The linear model about ``equilibrium``: the model's own, or ``model``'s (the same statics, e.g.
        :attr:`dynamic_corner`)."""
        linear = linearize(self.model if model is None else model, equilibrium.static, motor_dynamics=True,
                           motor=self.description.motor)
        return OperatingPoint(linear.A, linear.B, linear.tension_state, linear.tension_input, equilibrium.command,
                              equilibrium.tensions_n, equilibrium.extra_state)
