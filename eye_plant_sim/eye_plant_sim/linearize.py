"""Linearization of the six-cable eye on SO(3) at an equilibrium (paper 001 §III.C–D, eqs 9–33).

Local state (paper 001 eqs 10, 12, 14, 21): ``R = R̄ exp(η^)``, ``ω = ω̄ + δω``, ``ξ = [η, δω]``;
input ``δu`` (the six spindle angles). At an equilibrium ω̄ = 0, so eq. 18 gives ``η̇ = δω`` and

    ξ̇ = A ξ + B δu,   A = [[0, I], [I⁻¹ ∂τ/∂η, −I⁻¹ D]],   B = [[0], [I⁻¹ ∂τ/∂u]]

(the gyroscopic term ``ω × Iω`` is quadratic in δω and drops out). The derivatives are exact:

- a taut cable's tension ``t = k (l + r_s u − l0)`` has ``∂t/∂η = k g`` and ``∂t/∂u = k r_s``;
- the torque's ``∂τ/∂η`` is minus the stiffness ``K = Σ k g gᵀ + Σ t (H + ½ [g]×) + K_orb J_r⁻¹``
  of :mod:`eye_plant_sim.equilibrium` (``H`` the exact path-length Hessians; ``½ [g]×`` from g
  being expressed in the perturbed body frame, ``J_r(η)⁻ᵀ ≈ I − ½ η^``). At an equilibrium the
  skew parts cancel and K is symmetric.

The **tension sensitivities** ``δt = T_ξ ξ + T_u δu`` give the controller its no-slack constraints
(``t̄ + δt ≥ t_min``). With ``motor_dynamics=True`` the XM430 position servos become states too
(``ξ = [η, δω, δu, δu̇]``, input the goal positions), linearised from :mod:`eye_plant_sim.motor`
with the position loop unsaturated: ``J ü = Kt (V·Kp (u_cmd − u) − Kt u̇)/R − b u̇ − r_s t``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from eye_description.description import MotorSpec

from . import so3
from .dynamics import EyeModel
from .equilibrium import StaticEquilibrium, stiffness
from .motor import position_gain_pwm_per_rad


def torque_jacobians(model: EyeModel, rotation: np.ndarray, tensions: np.ndarray):
    """Exact ``∂τ/∂η`` (..., 3, 3), ``∂τ/∂u`` (..., 3, 6) and the tension Jacobians ``(∂t/∂η (..., 6, 3),
    ∂t/∂u (..., 6, 6))``, for one orientation (3, 3) or a batch (..., 3, 3) with tensions (..., 6).

    ``∂τ/∂η`` is minus the stiffness of :func:`eye_plant_sim.equilibrium.stiffness` (skew parts
    kept). Cables with positive tension are taut; slack cables contribute nothing.
    """
    rotation = np.asarray(rotation, dtype=float)
    tensions = np.asarray(tensions, dtype=float)
    _, gradient = model.path_lengths(rotation)
    d_tau_d_eta = -stiffness(model, rotation, tensions, symmetric=False, gradient=gradient)
    k = model.stiffness_n_per_m * (tensions > 0.0)
    spring = k * model.spindle_radius_m
    d_tau_d_u = -spring[..., None, :] * np.swapaxes(gradient, -1, -2)
    d_t_d_eta = k[..., :, None] * gradient
    d_t_d_u = spring[..., :, None] * np.eye(tensions.shape[-1])
    return d_tau_d_eta, d_tau_d_u, (d_t_d_eta, d_t_d_u)


@dataclass(frozen=True)
class LinearModel:
    """``ξ̇ = A ξ + B δu`` (continuous) or ``ξ[k+1] = A ξ[k] + B δu[k]`` (``dt_s`` set), with tensions.

    ``tension_state`` (6, nx) and ``tension_input`` (6, nu): ``δt = tension_state ξ + tension_input δu``.
    ``tensions_n`` and ``spindle_rad`` are the equilibrium's.
    """

    A: np.ndarray
    B: np.ndarray
    tension_state: np.ndarray
    tension_input: np.ndarray
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    rotation: np.ndarray
    tensions_n: np.ndarray
    spindle_rad: np.ndarray
    dt_s: float | None = None

    def discretize(self, dt_s: float) -> "LinearModel":
        """Zero-order-hold discretisation at step ``dt_s``: ``exp([[A, B], [0, 0]] dt)``."""
        if self.dt_s is not None:
            raise ValueError("this model is already discrete")
        if not dt_s > 0.0:
            raise ValueError(f"dt_s must be positive, got {dt_s}")
        nx, nu = self.B.shape
        block = np.zeros((nx + nu, nx + nu))
        block[:nx, :nx], block[:nx, nx:] = self.A, self.B
        transition = expm(block * dt_s)
        return LinearModel(transition[:nx, :nx], transition[:nx, nx:], self.tension_state, self.tension_input,
                           self.state_names, self.input_names, self.rotation, self.tensions_n,
                           self.spindle_rad, dt_s)

    def eigenvalues(self) -> np.ndarray:
        return np.linalg.eigvals(self.A)


def linearize(model: EyeModel, equilibrium: StaticEquilibrium, motor_dynamics: bool = False,
              motor: MotorSpec | None = None) -> LinearModel:
    """The linear model about ``equilibrium`` (from :func:`eye_plant_sim.statics.solve_equilibrium`)."""
    if not equilibrium.feasible and equilibrium.reason and not equilibrium.reason.startswith("unstable"):
        raise ValueError(f"cannot linearise about an infeasible orientation: {equilibrium.reason}")
    rotation, tensions = equilibrium.rotation, equilibrium.tensions_n
    d_tau_d_eta, d_tau_d_u, (d_t_d_eta, d_t_d_u) = torque_jacobians(model, rotation, tensions)
    inertia_inverse = model.inertia_inverse
    n = model.n_cables
    eye_a = np.zeros((6, 6))
    eye_a[:3, 3:] = np.eye(3)
    eye_a[3:, :3] = inertia_inverse @ d_tau_d_eta
    eye_a[3:, 3:] = -model.damping_n_m_s * inertia_inverse
    eye_b = np.zeros((6, n))
    eye_b[3:, :] = inertia_inverse @ d_tau_d_u
    eye_states = ("eta_x", "eta_y", "eta_z", "domega_x", "domega_y", "domega_z")
    motor_names = tuple(f"u_{m}" for m in model.muscles)
    tension_state = np.hstack([d_t_d_eta, np.zeros((n, 3))])
    if not motor_dynamics:
        return LinearModel(eye_a, eye_b, tension_state, d_t_d_u, eye_states, motor_names, rotation,
                           tensions, equilibrium.spindle_rad)
    if motor is None:
        raise ValueError("motor_dynamics=True needs the MotorSpec")
    kt, resistance, voltage = motor.torque_constant_n_m_per_a, motor.winding_resistance_ohm, motor.supply_voltage_v
    gain = kt * voltage * position_gain_pwm_per_rad(motor) / resistance          # N·m per rad of error
    motor_damping = kt * kt / resistance + motor.viscous_friction_n_m_s         # N·m·s/rad
    j, r_s = motor.output_inertia_kg_m2, model.spindle_radius_m
    nx = 6 + 2 * n
    a = np.zeros((nx, nx))
    a[:6, :6] = eye_a
    a[:6, 6:6 + n] = eye_b
    a[6:6 + n, 6 + n:] = np.eye(n)
    # J ü = gain (u_cmd − u) − c u̇ − r_s (T_η η + T_u u)
    a[6 + n:, :3] = -(r_s / j) * d_t_d_eta
    a[6 + n:, 6:6 + n] = -(gain / j) * np.eye(n) - (r_s / j) * d_t_d_u
    a[6 + n:, 6 + n:] = -(motor_damping / j) * np.eye(n)
    b = np.zeros((nx, n))
    b[6 + n:, :] = (gain / j) * np.eye(n)
    states = eye_states + motor_names + tuple(f"udot_{m}" for m in model.muscles)
    tension_state_full = np.hstack([tension_state, d_t_d_u, np.zeros((n, n))])
    return LinearModel(a, b, tension_state_full, np.zeros((n, n)), states,
                       tuple(f"u_goal_{m}" for m in model.muscles), rotation, tensions, equilibrium.spindle_rad)


def local_dynamics(model: EyeModel, equilibrium: StaticEquilibrium, xi: np.ndarray, delta_u: np.ndarray) -> np.ndarray:
    """The nonlinear model in the local coordinates: ``ξ̇ = [J_r(η)⁻¹ δω, ω̇]`` at ``R̄ exp(η^)``.

    This is what :func:`linearize` differentiates; tests compare it by finite differences.
    """
    xi = np.asarray(xi, dtype=float)
    rotation = equilibrium.rotation @ so3.exp(xi[:3])
    omega = xi[3:6]
    acceleration, _ = model.angular_acceleration(rotation, omega, equilibrium.spindle_rad + delta_u)
    return np.concatenate([so3.right_jacobian_inverse_apply(xi[:3], omega), acceleration])
