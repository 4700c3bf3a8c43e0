"""The eye on a moving head: paper 001's coupled eye–head rigid bodies (eqs 2–7), no rclpy.

State (paper 001 eq. 7): ``x = {ᵂRₑ, ᵂRₕ, ᵉω_{w,e}, ʰω_{w,h}}`` — the eye and the head in the
world (the torso, REP-103, gravity along −z), each with its angular velocity **relative to the
world** in its own frame. The eye's Euler equation holds only in an inertial frame, which is
why it is written in the world and not in the rotating head:

- ``ᵂṘₑ = ᵂRₑ ωₑ^``,  ``ᵂṘₕ = ᵂRₕ ωₕ^``                         (paper 001 eqs 3, 4)
- ``Iₑ ω̇ₑ = τ_int − ωₑ × Iₑ ωₑ``                                 (paper 001 eq. 5)
- ``Iₕ ω̇ₕ = τ_applied + τ_neck − R τ_int − ωₕ × Iₕ ωₕ``           (paper 001 eq. 6)

with ``R = ᵂRₕᵀ ᵂRₑ`` the eye in the head (what the rest of the stack calls the orientation) and
``ω_rel = ωₑ − Rᵀ ωₕ`` the eye's velocity relative to the head (eye frame). ``τ_int`` is the
torque the head exerts on the eye through the cables and the rollers: paper 003 eqs 2–5,
``τ_int = Σ −t g(R) − D ω_rel − K_orb log R`` (:class:`~eye_plant_sim.dynamics.EyeModel`; the
cables' head points and the motors are fixed in the head, so lengths depend on ``R`` only, and the
rollers are fixed in the head, so they damp ``ω_rel``). The cables are massless and the eye's
centre is the head's centre of rotation, so the eye acts back on the head with exactly
``−R τ_int`` (head frame): equal and opposite, and the internal torques leave the pair's angular
momentum unchanged (a test holds it). The neck is a spring and a damper to the fixed torso:
``τ_neck = −J_r(φ)⁻ᵀ K φ − Dₙ ωₕ`` with ``φ = log ᵂRₕ``, the torque of the potential ``½ φᵀKφ``
(for the isotropic part, ``−kφ``), so the undamped pair conserves energy (a test holds it).
Paper 001's eq. 25 for the local kinematics is garbled in our copy (``−ω_h^◇ η_e``); at an
equilibrium (ω̄ = 0) eqs 18, 23–24 give ``η̇ = δω`` for each body, which :func:`linearize_coupled` uses.

**Fixed head** (``head=None``): ``ᵂRₕ = I`` and ``ωₕ = 0`` always, and every equation above reduces
to :mod:`eye_plant_sim.dynamics` exactly (a test holds :func:`coupled_step` with a fixed head to
:func:`~eye_plant_sim.dynamics.step`). The plant's default path does not use this module at all.

:func:`coupled_step` is RKMK4 on SO(3)×SO(3) (:func:`eye_plant_sim.so3.rkmk4_step` on both bodies at
once, as :func:`eye_plant_sim.dynamics.step` on one). :class:`HeadedPlant` adds the six
XM430s (:class:`~eye_plant_sim.motor.MotorBank`, loaded by the tensions, as
:class:`~eye_plant_sim.experiments.CoupledPlant`). The experiments of paper 001 Figs 5–7 are
:func:`head_step_response` and :func:`eye_step_head_motion`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from eye_description.description import MotorSpec
from eye_description.head import HeadSpec

from . import so3
from .dynamics import EyeModel, SingleEyeStepper
from .linearize import LinearModel, torque_jacobians
from .motor import MotorBank, OperatingMode
from .equilibrium import StaticEquilibrium
from .statics import orientation_from_angles, solve_equilibrium

#: Paper 001 Fig. 7: "the head ... actually moves around 0.0007 degrees" when only the eye is driven.
THESIS_HEAD_MOTION_FROM_EYE_DEG = 0.0007
#: The band a step response counts as settled in, fraction of its final change (the usual 2 %).
SETTLING_BAND = 0.02


@dataclass(frozen=True)
class HeadModel:
    """The head and neck (paper 001 §II.B), SI, head frame; see the module doc."""

    inertia: np.ndarray               # (3, 3)
    inertia_inverse: np.ndarray       # (3, 3)
    neck_stiffness: np.ndarray        # (3, 3), symmetric positive semi-definite
    neck_damping_n_m_s: float
    max_torque_n_m: float

    @classmethod
    def from_spec(cls, spec: HeadSpec, **overrides) -> "HeadModel":
        """The model of ``spec``; ``overrides`` replace fields (e.g. ``neck_damping_n_m_s=0.0``)."""
        fields = dict(inertia=np.array(spec.inertia_kg_m2), inertia_inverse=np.linalg.inv(spec.inertia_kg_m2),
                      neck_stiffness=np.array(spec.neck_stiffness_n_m_per_rad),
                      neck_damping_n_m_s=spec.neck_damping_n_m_s, max_torque_n_m=spec.max_torque_n_m)
        fields.update(overrides)
        if "inertia" in overrides and "inertia_inverse" not in overrides:
            fields["inertia_inverse"] = np.linalg.inv(fields["inertia"])
        return cls(**fields)

    def neck_torque(self, head_world: np.ndarray, head_omega: np.ndarray) -> np.ndarray:
        """``−J_r(φ)⁻ᵀ K φ − Dₙ ωₕ`` (head frame, N·m), ``φ = log ᵂRₕ``: the neck's spring and damper."""
        phi = so3.log(head_world)
        spring = self.neck_stiffness @ phi
        return -(so3.right_jacobian_inverse(phi).T @ spring) - self.neck_damping_n_m_s * head_omega

    def potential_energy(self, head_world: np.ndarray) -> float:
        phi = so3.log(head_world)
        return 0.5 * float(phi @ self.neck_stiffness @ phi)

    def clamp_torque(self, torque: np.ndarray) -> tuple[np.ndarray, bool]:
        """The applied torque with its magnitude limited to :attr:`max_torque_n_m` (direction kept), and
        whether it was clamped."""
        torque = np.asarray(torque, dtype=float)
        magnitude = float(np.linalg.norm(torque))
        if magnitude <= self.max_torque_n_m:
            return torque, False
        return torque * (self.max_torque_n_m / magnitude), True


@dataclass(frozen=True)
class EyeHeadState:
    """Paper 001 eq. 7: the eye and the head in the world, and their world-relative body velocities."""

    eye_world: np.ndarray     # ᵂRₑ (3, 3)
    head_world: np.ndarray    # ᵂRₕ (3, 3)
    eye_omega: np.ndarray     # ᵉω_{w,e} (3,), rad/s
    head_omega: np.ndarray    # ʰω_{w,h} (3,), rad/s

    @classmethod
    def at_rest(cls, eye_in_head: np.ndarray, head_world: np.ndarray | None = None) -> "EyeHeadState":
        head = np.eye(3) if head_world is None else np.asarray(head_world, dtype=float)
        return cls(head @ np.asarray(eye_in_head, dtype=float), head, np.zeros(3), np.zeros(3))

    @property
    def eye_in_head(self) -> np.ndarray:
        """``R = ᵂRₕᵀ ᵂRₑ``: the eye frame in the head frame (the stack's eye orientation)."""
        return self.head_world.T @ self.eye_world

    @property
    def relative_omega(self) -> np.ndarray:
        """``ωₑ − Rᵀ ωₕ``: the eye's angular velocity relative to the head, eye frame, rad/s."""
        return self.eye_omega - self.eye_in_head.T @ self.head_omega


@dataclass(frozen=True)
class EyeHeadModel:
    """The coupled bodies: the eye model and the head model (None: the head is fixed to the world)."""

    eye: EyeModel
    head: HeadModel | None = None

    def internal_torque(self, eye_in_head: np.ndarray, relative_omega: np.ndarray, spindle_rad: np.ndarray):
        """``τ_int`` (eye frame, N·m) the head exerts on the eye through cables and rollers, and the tensions."""
        cable, tension = self.eye.cable_torque(eye_in_head, spindle_rad)
        return cable + self.eye.passive_torque(eye_in_head, relative_omega), tension

    def accelerations(self, eye_world, head_world, eye_omega, head_omega, spindle_rad, head_torque=None):
        """``(ω̇ₑ, ω̇ₕ, tensions)`` (paper 001 eqs 5–6); ``head_torque`` is the applied torque, head frame."""
        eye_in_head = head_world.T @ eye_world
        relative = eye_omega - eye_in_head.T @ head_omega
        internal, tension = self.internal_torque(eye_in_head, relative, spindle_rad)
        eye = self.eye
        eye_acceleration = eye.inertia_inverse @ (internal - so3.cross(eye_omega, eye.inertia @ eye_omega))
        if self.head is None:
            return eye_acceleration, np.zeros(3), tension
        head = self.head
        torque = self.head.neck_torque(head_world, head_omega) - eye_in_head @ internal
        if head_torque is not None:
            torque = torque + head_torque
        head_acceleration = head.inertia_inverse @ (torque - so3.cross(head_omega, head.inertia @ head_omega))
        return eye_acceleration, head_acceleration, tension

    def angular_momentum(self, state: EyeHeadState) -> np.ndarray:
        """The pair's angular momentum about the common centre, world frame (N·m·s)."""
        momentum = state.eye_world @ (self.eye.inertia @ state.eye_omega)
        if self.head is not None:
            momentum = momentum + state.head_world @ (self.head.inertia @ state.head_omega)
        return momentum

    def energy(self, state: EyeHeadState, spindle_rad: np.ndarray) -> float:
        """Kinetic energy of both bodies plus the cables' and the neck's elastic energy (J)."""
        energy = float(self.eye.kinetic_energy(state.eye_omega)
                       + self.eye.potential_energy(state.eye_in_head, spindle_rad))
        if self.head is not None:
            energy += 0.5 * float(state.head_omega @ self.head.inertia @ state.head_omega)
            energy += self.head.potential_energy(state.head_world)
        return energy


def coupled_step(model: EyeHeadModel, state: EyeHeadState, spindle_rad: np.ndarray, dt_s: float,
                 head_torque: np.ndarray | None = None) -> tuple[EyeHeadState, np.ndarray]:
    """One RKMK4 step of both bodies, motors and applied head torque held; ``(new state, tensions at the start)``.

    :func:`eye_plant_sim.so3.rkmk4_step` on the pair: the rotations ``[ᵂRₑ, ᵂRₕ]`` (2, 3, 3) with the
    velocities ``[ωₑ, ωₕ]`` (2, 3) as the state. A fixed head has ``ωₕ = ω̇ₕ = 0``, so each stage
    multiplies ``ᵂRₕ`` by the exact identity and it stays where it is.
    """
    def rates(rotations, omegas):
        eye_acc, head_acc, tension = model.accelerations(rotations[0], rotations[1], omegas[0], omegas[1],
                                                         spindle_rad, head_torque)
        return omegas, np.stack([eye_acc, head_acc]), tension

    rotations, omegas, tension = so3.rkmk4_step(np.stack([state.eye_world, state.head_world]),
                                                np.stack([state.eye_omega, state.head_omega]), rates, dt_s)
    return EyeHeadState(rotations[0], rotations[1], omegas[0], omegas[1]), tension


class CoupledStepper:
    """The RKMK4 step of :func:`coupled_step` for one eye–head pair, on plain floats and 3×3 arrays.

    The same scheme as :func:`coupled_step` (a test holds them together), for the plant's tick, where
    numpy's per-call overhead dominates. The eye's internal torque ``τ_int`` (cables, damping) is
    :meth:`~eye_plant_sim.dynamics.SingleEyeStepper.torque` at the relative orientation and velocity. Cables through active pulleys fall back to
    :func:`coupled_step`.
    """

    def __init__(self, model: EyeHeadModel):
        self.model = model
        self._eye = SingleEyeStepper(model.eye)
        self._fallback = model.eye.has_active_pulleys
        self._linear_t = np.ascontiguousarray(model.eye._linear.T)
        self._ie = model.eye.inertia.tolist()
        self._ie_inv = model.eye.inertia_inverse.tolist()
        head = model.head
        if head is not None:
            self._ih = head.inertia.tolist()
            self._ih_inv = head.inertia_inverse.tolist()
            self._k = head.neck_stiffness.tolist()
            self._dn = head.neck_damping_n_m_s

    def step(self, state: EyeHeadState, spindle_rad, dt_s: float, head_torque=None) -> EyeHeadState:
        """One step from ``state``, spindles at ``spindle_rad`` and the applied head torque held."""
        if self._fallback:
            return coupled_step(self.model, state, np.asarray(spindle_rad, dtype=float), dt_s, head_torque)[0]
        offset = self._eye._offset(spindle_rad)
        torque = (0.0, 0.0, 0.0) if head_torque is None else tuple(float(v) for v in head_torque)
        re, rh = state.eye_world, state.head_world
        we, wh = state.eye_omega.tolist(), state.head_omega.tolist()
        free = self.model.head is not None
        h2 = 0.5 * dt_s

        def stage(te, th, oe, oh):
            stage_eye = re @ so3.exp_floats(*te) if te is not None else re
            stage_head = (rh @ so3.exp_floats(*th) if th is not None else rh) if free else rh
            return self._accelerations(stage_eye, stage_head, oe, oh, offset, torque)

        ae1, ah1 = stage(None, None, we, wh)
        oe2, oh2 = _axpy(we, h2, ae1), _axpy(wh, h2, ah1)
        te2, th2 = _scale(h2, we), _scale(h2, wh)
        ke2, kh2 = so3.right_jacobian_inverse_apply_floats(*te2, *oe2), so3.right_jacobian_inverse_apply_floats(*th2, *oh2)
        ae2, ah2 = stage(te2, th2, oe2, oh2)
        oe3, oh3 = _axpy(we, h2, ae2), _axpy(wh, h2, ah2)
        te3, th3 = _scale(h2, ke2), _scale(h2, kh2)
        ke3, kh3 = so3.right_jacobian_inverse_apply_floats(*te3, *oe3), so3.right_jacobian_inverse_apply_floats(*th3, *oh3)
        ae3, ah3 = stage(te3, th3, oe3, oh3)
        oe4, oh4 = _axpy(we, dt_s, ae3), _axpy(wh, dt_s, ah3)
        te4, th4 = _scale(dt_s, ke3), _scale(dt_s, kh3)
        ke4, kh4 = so3.right_jacobian_inverse_apply_floats(*te4, *oe4), so3.right_jacobian_inverse_apply_floats(*th4, *oh4)
        ae4, ah4 = stage(te4, th4, oe4, oh4)
        h6 = dt_s / 6.0
        eye_world = re @ so3.exp_floats(*_rk_sum(h6, we, ke2, ke3, ke4))
        eye_omega = np.array(_rk_sum(h6, ae1, ae2, ae3, ae4)) + state.eye_omega
        if not free:
            return EyeHeadState(eye_world, rh, eye_omega, state.head_omega)
        head_world = rh @ so3.exp_floats(*_rk_sum(h6, wh, kh2, kh3, kh4))
        head_omega = np.array(_rk_sum(h6, ah1, ah2, ah3, ah4)) + state.head_omega
        return EyeHeadState(eye_world, head_world, eye_omega, head_omega)

    def _accelerations(self, eye_world, head_world, oe, oh, offset, torque):
        """``(ω̇ₑ, ω̇ₕ)`` as float triples at one stage (paper 001 eqs 5–6)."""
        relative = head_world.T @ eye_world
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = relative.tolist()
        ox, oy, oz = oh
        # ω_rel = ωₑ − Rᵀ ωₕ (eye frame)
        wx = oe[0] - (r00 * ox + r10 * oy + r20 * oz)
        wy = oe[1] - (r01 * ox + r11 * oy + r21 * oz)
        wz = oe[2] - (r02 * ox + r12 * oy + r22 * oz)
        linear = relative.reshape(9) @ self._linear_t
        (tx, ty, tz), _ = self._eye.torque(linear, wx, wy, wz, offset, relative)
        ie = _matvec(self._ie, oe)
        eye_acceleration = _matvec(self._ie_inv, (tx - (oe[1] * ie[2] - oe[2] * ie[1]),
                                                  ty - (oe[2] * ie[0] - oe[0] * ie[2]),
                                                  tz - (oe[0] * ie[1] - oe[1] * ie[0])))
        if self.model.head is None:
            return eye_acceleration, (0.0, 0.0, 0.0)
        # Head: τ_applied + τ_neck − R τ_int − ωₕ × Iₕ ωₕ, τ_neck = −J_r(φ)⁻ᵀ K φ − Dₙ ωₕ
        phi = so3.log_floats(head_world.tolist())
        spring = _matvec(self._k, phi)
        neck = so3.right_jacobian_inverse_apply_floats(-phi[0], -phi[1], -phi[2], *spring)   # J_r(φ)⁻ᵀ v = J_r(−φ)⁻¹ v
        hx = torque[0] - neck[0] - self._dn * ox - (r00 * tx + r01 * ty + r02 * tz)
        hy = torque[1] - neck[1] - self._dn * oy - (r10 * tx + r11 * ty + r12 * tz)
        hz = torque[2] - neck[2] - self._dn * oz - (r20 * tx + r21 * ty + r22 * tz)
        ih = _matvec(self._ih, oh)
        head_acceleration = _matvec(self._ih_inv, (hx - (oy * ih[2] - oz * ih[1]), hy - (oz * ih[0] - ox * ih[2]),
                                                   hz - (ox * ih[1] - oy * ih[0])))
        return eye_acceleration, head_acceleration


def _matvec(m, v):
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = m
    x, y, z = v
    return (m00 * x + m01 * y + m02 * z, m10 * x + m11 * y + m12 * z, m20 * x + m21 * y + m22 * z)


def _axpy(a, h, b):
    return (a[0] + h * b[0], a[1] + h * b[1], a[2] + h * b[2])


def _scale(h, v):
    return (h * v[0], h * v[1], h * v[2])


def _rk_sum(h6, k1, k2, k3, k4):
    """``h/6 (k1 + 2 k2 + 2 k3 + k4)`` on float triples."""
    return tuple(h6 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]) for i in range(3))


# -- linearization (paper 001 eqs 7–33 for the coupled state) --------------------------------------------

COUPLED_STATES = tuple(f"{name}_{axis}" for name in ("eta_e", "eta_h", "domega_e", "domega_h") for axis in "xyz")


def linearize_coupled(model: EyeHeadModel, equilibrium: StaticEquilibrium) -> LinearModel:
    """``ξ̇ = A ξ + B [δu, δτₕ]`` about the eye's ``equilibrium`` with the head at its neck's rest.

    ``ξ = [ηₑ, ηₕ, δωₑ, δωₕ]`` (paper 001 eq. 21), ``ᵂRₑ = R̄ exp(ηₑ^)``, ``ᵂRₕ = exp(ηₕ^)``; at the
    equilibrium (eq. 8: τ_eye = τ_head = 0, ω̄ = 0) the eye in the head is ``R̄ exp((ηₑ − R̄ᵀηₕ)^)`` to
    first order, its relative velocity ``δωₑ − R̄ᵀ δωₕ``. With ``K_τ = ∂τ/∂η`` and ``G = ∂τ/∂u``
    (:func:`~eye_plant_sim.linearize.torque_jacobians`) and the eye's damping D (the gyroscopic terms
    are quadratic and drop out):

    - ``Iₑ δω̇ₑ = K_τ (ηₑ − R̄ᵀηₕ) − D (δωₑ − R̄ᵀδωₕ) + G δu``
    - ``Iₕ δω̇ₕ = −R̄ [that same torque] − K ηₕ − Dₙ δωₕ + δτₕ``

    Inputs are the six spindle angles then the three applied head torques (head frame).
    """
    if model.head is None:
        raise ValueError("linearize_coupled needs a free head; with a fixed head use linearize()")
    if not equilibrium.feasible and equilibrium.reason and not equilibrium.reason.startswith("unstable"):
        raise ValueError(f"cannot linearise about an infeasible orientation: {equilibrium.reason}")
    eye, head = model.eye, model.head
    r_bar, tensions = equilibrium.rotation, equilibrium.tensions_n
    k_tau, g_u, (d_t_d_eta, d_t_d_u) = torque_jacobians(eye, r_bar, tensions)
    damping = eye.damping_n_m_s * np.eye(3)
    # The internal torque's sensitivities to ξ (eye frame) and to δu.
    internal_state = np.hstack([k_tau, -k_tau @ r_bar.T, -damping, damping @ r_bar.T])
    n = eye.n_cables
    a = np.zeros((12, 12))
    a[0:3, 6:9] = np.eye(3)
    a[3:6, 9:12] = np.eye(3)
    a[6:9] = eye.inertia_inverse @ internal_state
    head_rows = -r_bar @ internal_state
    head_rows[:, 3:6] -= head.neck_stiffness
    head_rows[:, 9:12] -= head.neck_damping_n_m_s * np.eye(3)
    a[9:12] = head.inertia_inverse @ head_rows
    b = np.zeros((12, n + 3))
    b[6:9, :n] = eye.inertia_inverse @ g_u
    b[9:12, :n] = -head.inertia_inverse @ r_bar @ g_u
    b[9:12, n:] = head.inertia_inverse
    tension_state = np.hstack([d_t_d_eta, -d_t_d_eta @ r_bar.T, np.zeros((n, 6))])
    tension_input = np.hstack([d_t_d_u, np.zeros((n, 3))])
    inputs = tuple(f"u_{m}" for m in eye.muscles) + ("tau_head_x", "tau_head_y", "tau_head_z")
    return LinearModel(a, b, tension_state, tension_input, COUPLED_STATES, inputs, r_bar, tensions,
                       equilibrium.spindle_rad)


def coupled_local_dynamics(model: EyeHeadModel, equilibrium: StaticEquilibrium, xi: np.ndarray,
                           delta_input: np.ndarray) -> np.ndarray:
    """The nonlinear model in the local coordinates of :func:`linearize_coupled` (what it differentiates):
    ``ξ̇ = [J_r(ηₑ)⁻¹ ωₑ, J_r(ηₕ)⁻¹ ωₕ, ω̇ₑ, ω̇ₕ]``; tests compare the two by finite differences."""
    xi, delta_input = np.asarray(xi, dtype=float), np.asarray(delta_input, dtype=float)
    n = model.eye.n_cables
    eye_world = equilibrium.rotation @ so3.exp(xi[0:3])
    head_world = so3.exp(xi[3:6])
    eye_omega, head_omega = xi[6:9], xi[9:12]
    eye_acceleration, head_acceleration, _ = model.accelerations(
        eye_world, head_world, eye_omega, head_omega, equilibrium.spindle_rad + delta_input[:n],
        delta_input[n:])
    return np.concatenate([so3.right_jacobian_inverse_apply(xi[0:3], eye_omega),
                           so3.right_jacobian_inverse_apply(xi[3:6], head_omega),
                           eye_acceleration, head_acceleration])


# -- the plant with its servos, and paper 001's experiments (Figs 5–7) -----------------------------------------

class HeadedPlant:
    """The eye on its head with the six XM430s in the loop (or ideal spindles), stepped together.

    The motors are fixed in the head and see each cable's pull as their load; the eye sees their
    output angles; the head sees the applied torque and the eye's reaction. With ``motor=None`` the
    spindles are at their goal at once (no servo dynamics).
    """

    def __init__(self, model: EyeHeadModel, state: EyeHeadState, motor0_rad: np.ndarray,
                 motor: MotorSpec | None = None):
        self.model = model
        self.motors = None if motor is None else MotorBank(motor, model.eye.n_cables, motor0_rad)
        self.state = state
        self._stepper = CoupledStepper(model)
        self.spindle_rad = np.array(motor0_rad, dtype=float)
        self.tensions_n = model.eye.tensions(state.eye_in_head, self.spindle_rad)

    def step(self, dt_s: float, goal_position_rad: np.ndarray, head_torque: np.ndarray | None = None) -> None:
        """Advance by ``dt_s`` with the motors in position mode toward ``goal_position_rad`` (rad)."""
        if self.motors is None:
            self.spindle_rad = np.asarray(goal_position_rad, dtype=float)
        else:
            self.motors.step(dt_s, mode=OperatingMode.POSITION, torque_enabled=True, goal_position_rad=goal_position_rad,
                             load_torque_nm=self.tensions_n * self.model.eye.spindle_radius_m)
            self.spindle_rad = self.motors.position_rad
        self.state = self._stepper.step(self.state, self.spindle_rad, dt_s, head_torque)
        self.tensions_n = self.model.eye.tensions(self.state.eye_in_head, self.spindle_rad)


def settling_time_s(time_s: np.ndarray, signal: np.ndarray, band: float = SETTLING_BAND) -> float:
    """The time after which ``signal`` stays within ``band`` of its final change around its final value."""
    signal = np.asarray(signal, dtype=float)
    final, start = signal[-1], signal[0]
    outside = np.flatnonzero(np.abs(signal - final) > band * abs(final - start))
    return float(time_s[outside[-1] + 1]) if outside.size else float(time_s[0])


def overshoot_pct(signal: np.ndarray) -> float:
    """Peak beyond the final value, % of the final change (0 for a monotone response)."""
    signal = np.asarray(signal, dtype=float)
    change = signal[-1] - signal[0]
    if change == 0.0:
        return 0.0
    return max(0.0, float(np.max((signal - signal[0]) / change) - 1.0)) * 100.0


def lag_s(time_s: np.ndarray, leader: np.ndarray, follower: np.ndarray, max_lag_s: float = 0.1) -> float:
    """The delay τ that best lines up ``follower(t)`` with ``leader(t − τ)`` (least squares over the run).

    Searched on a 0.05 ms grid by linear interpolation of the leader; both signals sampled at ``time_s``.
    """
    lags = np.arange(0.0, max_lag_s, 5e-5)
    residuals = [float(np.sum((follower - np.interp(time_s - lag, time_s, leader, left=leader[0])) ** 2))
                 for lag in lags]
    return float(lags[int(np.argmin(residuals))])


def line_of_sight_yaw(rotations: np.ndarray) -> np.ndarray:
    """Horizontal (Fick) angle of the line of sight of rotations (N, 3, 3), rad: ``atan2(R10, R00)``."""
    return np.arctan2(rotations[:, 1, 0], rotations[:, 0, 0])


@dataclass(frozen=True)
class HeadStepResponse:
    """Paper 001 Figs 5–6: a torque step on the head, the eye's motors held (the eye dragged along).

    Angles in deg (horizontal, frames.py: + left); ``eye_*`` are the eye's own step response (Fig. 4)
    for the comparison of settling times.
    """

    time_s: np.ndarray
    head_deg: np.ndarray            # head yaw in the world
    eye_world_deg: np.ndarray       # the dragged eye's gaze in the world
    eye_in_head_deg: np.ndarray     # the eye in the head
    overshoot_pct: float
    settling_time_ms: float
    eye_lag_ms: float
    dragged_eye_settling_time_ms: float
    max_eye_in_head_deg: float
    eye_settling_time_ms: float
    eye_overshoot_pct: float
    natural_frequency_hz: float
    damping_ratio: float

    def as_dict(self) -> dict:
        keys = ("overshoot_pct", "settling_time_ms", "eye_lag_ms", "dragged_eye_settling_time_ms",
                "max_eye_in_head_deg", "eye_settling_time_ms", "eye_overshoot_pct", "natural_frequency_hz",
                "damping_ratio")
        out = {key: getattr(self, key) for key in keys}
        out["settling_ratio_head_to_eye"] = self.settling_time_ms / self.eye_settling_time_ms
        out["final_head_deg"] = float(self.head_deg[-1])
        return out


def eye_step(eye: EyeModel, motor: MotorSpec | None, angle_deg: float, duration_s: float,
             dt_s: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """The eye's own step on a fixed head (paper 001 Fig. 4): the motors step from the primary position's
    equilibrium command to that of a horizontal gaze of ``angle_deg``; XM430s in the loop (``motor``)
    or ideal spindles (None). Returns times (s) and the eye's horizontal angle (deg)."""
    start = solve_equilibrium(eye, np.eye(3))
    goal = solve_equilibrium(eye, orientation_from_angles(math.radians(angle_deg), 0.0))
    if not (start.feasible and goal.feasible):
        raise RuntimeError(f"no no-slack equilibrium for the eye step: {start.reason or goal.reason}")
    plant = HeadedPlant(EyeHeadModel(eye, None), EyeHeadState.at_rest(start.rotation), start.spindle_rad,
                        motor)
    steps = int(round(duration_s / dt_s))
    rotations = np.empty((steps + 1, 3, 3))
    rotations[0] = plant.state.eye_in_head
    for index in range(1, steps + 1):
        plant.step(dt_s, goal.spindle_rad)
        rotations[index] = plant.state.eye_in_head
    return np.arange(steps + 1) * dt_s, np.degrees(line_of_sight_yaw(rotations))


def head_step_response(eye: EyeModel, head: HeadModel, motor: MotorSpec | None, angle_deg: float = 20.0,
                       duration_s: float = 4.0, dt_s: float = 1e-3) -> HeadStepResponse:
    """Paper 001 Figs 5–6: the torque that holds the head ``angle_deg`` to the left is applied as a step.

    The eye's motors hold the primary position's equilibrium command (XM430s holding position, or ideal
    spindles with ``motor=None``), so the eye is only dragged. The torque is ``K_zz · angle`` about the
    head's z (yaw). Reports the head's overshoot and 2 % settling time, the dragged eye's lag behind the
    head (:func:`lag_s`, world frame) and its own settling, and the eye's own step of the same angle
    (:func:`eye_step`) for the settling ratio.
    """
    rest = solve_equilibrium(eye, np.eye(3))
    plant = HeadedPlant(EyeHeadModel(eye, head), EyeHeadState.at_rest(rest.rotation), rest.spindle_rad, motor)
    torque = np.array([0.0, 0.0, head.neck_stiffness[2, 2] * math.radians(angle_deg)])
    steps = int(round(duration_s / dt_s))
    head_world, eye_world = np.empty((steps + 1, 3, 3)), np.empty((steps + 1, 3, 3))
    head_world[0], eye_world[0] = plant.state.head_world, plant.state.eye_world
    for index in range(1, steps + 1):
        plant.step(dt_s, rest.spindle_rad, torque)
        head_world[index], eye_world[index] = plant.state.head_world, plant.state.eye_world
    time_s = np.arange(steps + 1) * dt_s
    head_deg, eye_deg = np.degrees(line_of_sight_yaw(head_world)), np.degrees(line_of_sight_yaw(eye_world))
    in_head = np.degrees(line_of_sight_yaw(np.swapaxes(head_world, 1, 2) @ eye_world))
    eye_time, eye_angle = eye_step(eye, motor, angle_deg, duration_s=1.0, dt_s=dt_s)
    k, inertia, damping = head.neck_stiffness[2, 2], head.inertia[2, 2], head.neck_damping_n_m_s
    return HeadStepResponse(
        time_s, head_deg, eye_deg, in_head, overshoot_pct(head_deg), 1e3 * settling_time_s(time_s, head_deg),
        1e3 * lag_s(time_s, head_deg, eye_deg), 1e3 * settling_time_s(time_s, eye_deg),
        float(np.max(np.abs(in_head - in_head[0]))), 1e3 * settling_time_s(eye_time, eye_angle),
        overshoot_pct(eye_angle), math.sqrt(k / inertia) / (2.0 * math.pi), damping / (2.0 * math.sqrt(k * inertia)))


@dataclass(frozen=True)
class EyeStepHeadMotion:
    """Paper 001 Fig. 7: the eye steps, the free head is left alone; how far the head turns (deg)."""

    time_s: np.ndarray
    eye_in_head_deg: np.ndarray
    head_deg: np.ndarray
    eye_step_deg: float
    peak_head_deg: float
    momentum_estimate_deg: float

    def as_dict(self) -> dict:
        return {"eye_step_deg": self.eye_step_deg, "peak_head_deg": self.peak_head_deg,
                "momentum_estimate_deg": self.momentum_estimate_deg,
                "thesis_deg": THESIS_HEAD_MOTION_FROM_EYE_DEG,
                "ratio_to_thesis": self.peak_head_deg / THESIS_HEAD_MOTION_FROM_EYE_DEG}


def eye_step_head_motion(eye: EyeModel, head: HeadModel, motor: MotorSpec | None, angle_deg: float = 20.0,
                         duration_s: float = 1.5, dt_s: float = 1e-3) -> EyeStepHeadMotion:
    """Paper 001 Fig. 7: the eye's motors step to the equilibrium of a ``angle_deg`` horizontal gaze; the
    head, free on its neck, is not driven. Reports the head's peak yaw and the estimate from the pair's
    angular momentum: while the neck has not yet acted (the eye moves in tens of ms, the neck's period is
    ~0.45 s), the head turns back by ``(Iₑ_zz / Iₕ_zz) ×`` the eye's rotation."""
    start = solve_equilibrium(eye, np.eye(3))
    goal = solve_equilibrium(eye, orientation_from_angles(math.radians(angle_deg), 0.0))
    plant = HeadedPlant(EyeHeadModel(eye, head), EyeHeadState.at_rest(start.rotation), start.spindle_rad, motor)
    steps = int(round(duration_s / dt_s))
    head_world, eye_in_head = np.empty((steps + 1, 3, 3)), np.empty((steps + 1, 3, 3))
    head_world[0], eye_in_head[0] = plant.state.head_world, plant.state.eye_in_head
    for index in range(1, steps + 1):
        plant.step(dt_s, goal.spindle_rad)
        head_world[index], eye_in_head[index] = plant.state.head_world, plant.state.eye_in_head
    eye_deg, head_deg = np.degrees(line_of_sight_yaw(eye_in_head)), np.degrees(line_of_sight_yaw(head_world))
    step_deg = float(eye_deg[-1] - eye_deg[0])
    estimate = eye.inertia[2, 2] / head.inertia[2, 2] * abs(step_deg)
    return EyeStepHeadMotion(np.arange(steps + 1) * dt_s, eye_deg, head_deg, step_deg,
                             float(np.max(np.abs(head_deg))), estimate)
