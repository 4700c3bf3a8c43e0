"""The saccade as a finite-horizon optimal-control QP (paper 001 §III.E, eqs 34–41), and its duration search.

Command parameterisation
------------------------
The six motor commands (spindle angles, rad) are **piecewise linear in time with
knots every** ``h = knot_period_s`` (5 ms by default): ``U_0`` is the command the
motors hold now, ``U_1 … U_N`` are the decision variables, the saccade lasts
``p = N·h``, and after ``U_N`` the command is held. Between knots the command is the
straight line, so

- position limits on the knots hold at every instant (a segment lies between its ends);
- the motor speed limit is exactly ``|U_{j+1} − U_j| ≤ v_max·h`` (the slope is constant);
- the plant is discretised exactly for such inputs by a **first-order hold**
  (:func:`first_order_hold`): ``x_{j+1} = Φ x_j + Γ₀ u_j + Γ₁ u_{j+1}``.

The model is affine and may change from interval to interval
(:class:`AffineModelSequence`), so that it can follow the eye along its path.

The cost (weights in :class:`CostWeights`)
-----------------------------------------
For the ``N`` saccade intervals and a settling tail of ``T`` further intervals
with the command held at ``U_N``:

- accuracy, eq 35: ``J_x = λx·‖y(p) − g‖²``, ``y = E x`` the orientation part (rad);
- duration, eq 36: ``J_p = λp·(1 − 1/(1 + β p))``, ``p`` in s and β in 1/s;
- energy, eqs 37–38: ``J_e = λe·Σ_k ‖Δu_k‖²`` over the paper's uniform steps of
  ``δ = 1 ms``; for a linear segment that is ``λe·(δ/h)·Σ_j ‖U_j − U_{j−1}‖²``
  (= ``λe·δ·∫‖u̇‖²dt``), so the weight does not depend on the knot period;
- equilibrium, eq 39: ``J_eq = λeq·(1/T)·Σ_{m=1..T} ‖y(p + m·h) − y(p)‖²``: the paper's
  ``(x(p) − x(p+1))²`` taken over the subsequent states of the settling window,
  on the orientation (a residual velocity at ``p`` shows up as drift);
- last command, eq 40: ``J_uacc = λuacc·‖U_N − u_des‖²`` with ``u_des`` from the
  exact inverse statics;
- path (not in the paper, optional): ``J_path = λpath·mean_k ‖P⊥ y_k‖²``, the distance of
  the orientation from the straight path to the goal (``P⊥`` projects across it).

Subject to the linearised tensions ``T_j ≥ T_min + margin`` at every knot
``j = 1 … N+T`` (no slack), ``u_min ≤ U_j ≤ u_max`` and the speed limit. The
paper's only constraint was ``u ≥ 0``.

Duration search
---------------
``J(N) = J_p(N·h) + min_U J_rest(U; N)`` is searched over integer ``N``
(:func:`search_duration`): from a physically grounded guess it brackets the
minimum by expanding steps, then narrows the bracket by golden-section steps on
the integers. Infeasible durations cost +inf. It assumes ``J`` is unimodal
over ``N`` (``J_p`` increases, the QP's optimum decreases with more time);
:func:`scan_durations` is the exhaustive scan the tests compare it with.
"""

from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass, field
from typing import Callable

import numpy as np
from scipy.linalg import expm

from eye_controller.qp import DEFAULT_SOLVER, QPResult, QuadraticProgram, solve

#: The paper's uniform time step for the energy term (eq 37), s.
ENERGY_STEP_S = 1e-3


@dataclass(frozen=True)
class CostWeights:
    """Weights of paper 001's total cost (eq 41), SI units (angles in rad, time in s).

    Effects, at the defaults:

    - ``accuracy`` (λx, 1/rad²): pulls the linear model's final orientation onto the
      goal; with ``last_command`` it fixes where the plan ends.
    - ``duration`` (λp) and ``discount`` (β, 1/s): the price of time; a larger λp
      or β gives shorter, faster saccades. With the energy term it sets the
      main sequence: the optimal ``p`` grows with the amplitude.
    - ``energy`` (λe, 1/rad²): the price of motor motion, ``λe·δ·∫‖u̇‖²dt``; larger
      values give longer, smoother saccades.
    - ``equilibrium`` (λeq, 1/rad²): penalises post-saccadic drift in the settling
      window; it makes the plan arrive at rest (the pulse–step shape).
    - ``last_command`` (λuacc, 1/rad²): ties the final command to the exact
      inverse-statics command, which is what makes the nonlinear plant settle on
      the target. Large by default so the held command is the equilibrium's to
      well below 0.01° of eye rotation.
    - ``path`` (λpath, 1/rad², not in the paper): the mean squared distance of the
      predicted orientation from the single-axis path to the goal, over the saccade
      and the settling window. The paper's cost leaves the path free (its trajectories
      left Listing's plane by up to 4.9°); the single-axis path between two Listing
      orientations lies in Listing's plane, and staying near the path also keeps the
      plant near the points where it was linearised. 0 disables it.
    """

    accuracy: float = 1.0e4
    duration: float = 1.0
    discount: float = 4.0
    energy: float = 2.0
    equilibrium: float = 1.0e4
    last_command: float = 1.0e6
    path: float = 1.0e3

    def __post_init__(self):
        for name, value in asdict(self).items():
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"cost weight {name} must be finite and >= 0, got {value!r}")

    def duration_cost(self, duration_s: float) -> float:
        """``J_p = λp·(1 − 1/(1 + β p))`` (paper 001 eq 36)."""
        return self.duration * (1.0 - 1.0 / (1.0 + self.discount * duration_s))


@dataclass(frozen=True)
class CommandLimits:
    """Per-motor position limits (rad), speed limit (rad/s) and per-cable minimum tension (N)."""

    position_min_rad: np.ndarray
    position_max_rad: np.ndarray
    speed_max_rad_s: np.ndarray
    tension_min_n: np.ndarray
    tension_margin_n: float = 0.0

    def __post_init__(self):
        for name in ("position_min_rad", "position_max_rad", "speed_max_rad_s", "tension_min_n"):
            value = np.atleast_1d(np.asarray(getattr(self, name), dtype=float))
            if not np.all(np.isfinite(value)):
                raise ValueError(f"limit {name} must be finite, got {value}")
            object.__setattr__(self, name, value)
        if np.any(self.position_min_rad >= self.position_max_rad):
            raise ValueError("position_min_rad must be below position_max_rad for every motor")
        if np.any(self.speed_max_rad_s <= 0.0):
            raise ValueError("speed_max_rad_s must be positive")

    def command_violation(self, times_s: np.ndarray, commands: np.ndarray) -> float:
        """Largest excess (rad, or rad/s for speed) of a timed command sequence over the limits; 0 if within."""
        commands = np.asarray(commands, dtype=float)
        excess = [np.max(self.position_min_rad - commands, initial=0.0),
                  np.max(commands - self.position_max_rad, initial=0.0)]
        if len(commands) > 1:
            speed = np.abs(np.diff(commands, axis=0)) / np.diff(np.asarray(times_s, dtype=float))[:, None]
            excess.append(np.max(speed - self.speed_max_rad_s, initial=0.0))
        return float(max(excess))


def first_order_hold(a: np.ndarray, b: np.ndarray, period_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact discretisation of ``ẋ = A x + B u`` for an input linear between samples.

    Returns ``(Φ, Γ₀, Γ₁)`` with ``x_{k+1} = Φ x_k + Γ₀ u_k + Γ₁ u_{k+1}``:
    ``Φ = e^{Ah}``, ``Γ₁ = ∫₀ʰ e^{A(h−s)} (s/h) ds B`` and ``Γ₀ = ∫₀ʰ e^{A(h−s)} ds B − Γ₁``,
    from one matrix exponential of ``[[A, B, 0], [0, 0, I/h], [0, 0, 0]]·h`` (Van Loan).
    """
    n, m = b.shape
    augmented = np.zeros((n + 2 * m, n + 2 * m))
    augmented[:n, :n] = a
    augmented[:n, n:n + m] = b
    augmented[n:n + m, n + m:] = np.eye(m) / period_s
    exponential = expm(augmented * period_s)
    phi = exponential[:n, :n]
    zero_order = exponential[:n, n:n + m]
    ramp = exponential[:n, n + m:]
    return phi, zero_order - ramp, ramp


@dataclass(frozen=True)
class AffineModelSequence:
    """A discrete affine model per knot interval ``k = 0 … S−1``, tension outputs per knot ``0 … S``.

    ``x_{k+1} = Φ_k x_k + Γ₀_k u_k + Γ₁_k u_{k+1} + c_k`` and
    ``T_k = Tx_k x_k + Tu_k u_k + t_k`` (N per cable).
    """

    transition: np.ndarray      # (S, n, n)
    input_start: np.ndarray     # (S, n, m)
    input_end: np.ndarray       # (S, n, m)
    offset: np.ndarray          # (S, n)
    tension_state: np.ndarray   # (S+1, c, n)
    tension_input: np.ndarray   # (S+1, c, m)
    tension_offset: np.ndarray  # (S+1, c)

    @property
    def steps(self) -> int:
        return self.transition.shape[0]

    @classmethod
    def time_invariant(cls, phi, gamma0, gamma1, offset, tension_state, tension_input, tension_offset, steps: int):
        """The same model at every step."""
        def repeat(a, count):
            return np.broadcast_to(np.asarray(a, dtype=float), (count, *np.shape(a)))
        return cls(repeat(phi, steps), repeat(gamma0, steps), repeat(gamma1, steps), repeat(offset, steps),
                   repeat(tension_state, steps + 1), repeat(tension_input, steps + 1), repeat(tension_offset, steps + 1))

    def simulate(self, x0: np.ndarray, commands: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """States ``(S+1, n)`` and tensions ``(S+1, c)`` for knot commands ``(S+1, m)``."""
        states = [np.asarray(x0, dtype=float)]
        for k in range(self.steps):
            states.append(self.transition[k] @ states[-1] + self.input_start[k] @ commands[k]
                          + self.input_end[k] @ commands[k + 1] + self.offset[k])
        states = np.array(states)
        tensions = (np.einsum("kcn,kn->kc", self.tension_state, states)
                    + np.einsum("kcm,km->kc", self.tension_input, commands) + self.tension_offset)
        return states, tensions


@dataclass(frozen=True)
class HorizonProblem:
    """Everything but the duration: start, goal, final command, limits, weights and the knot grid."""

    initial_state: np.ndarray       # x_0 (n)
    initial_command: np.ndarray     # U_0 (m)
    goal: np.ndarray                # g, orientation coordinates (3 or len of orientation_map)
    orientation_map: np.ndarray     # E, y = E x
    desired_command: np.ndarray     # u_des (m)
    limits: CommandLimits
    weights: CostWeights = field(default_factory=CostWeights)
    knot_period_s: float = 0.005
    tail_knots: int = 16
    #: Extra linear bounds ``lower ≤ C [x_k; u_k] ≤ upper`` at every knot 1 … N+T (e.g. servo limits).
    output_rows: np.ndarray | None = None     # (r, n + m)
    output_lower: np.ndarray | None = None    # (r,)
    output_upper: np.ndarray | None = None    # (r,)
    #: Unit direction of the straight path to the goal in orientation coordinates (for ``J_path``).
    path_direction: np.ndarray | None = None
    #: Tensions of the start and target equilibria (2, c); with them the margin shrinks near the ends.
    endpoint_tensions_n: np.ndarray | None = None
    margin_ramp_knots: int = 3

    @property
    def inputs(self) -> int:
        return len(self.initial_command)

    def tension_floor(self, knots: int) -> np.ndarray:
        """The planned minimum tension at knots 1 … N+T, (N+T, c), N.

        ``T_min + margin`` in mid-flight. At the two ends the tensions are those of exact
        equilibria, which may sit at ``T_min`` itself at the edge of the workspace, so there
        the margin shrinks to what the endpoint has, ramping back over ``margin_ramp_knots``:
        the exact final command then stays feasible, and the margin still covers the
        linear model's error where the plant is in motion.
        """
        limits = self.limits
        steps = knots + self.tail_knots
        floor = np.tile(limits.tension_min_n + limits.tension_margin_n, (steps, 1))
        if self.endpoint_tensions_n is None or limits.tension_margin_n == 0.0:
            return floor
        excess = np.maximum(np.asarray(self.endpoint_tensions_n) - limits.tension_min_n, 0.0)   # (2, c)
        k = np.arange(1, steps + 1)[:, None]
        ramp = limits.tension_margin_n / max(self.margin_ramp_knots, 1)
        near_start = excess[0] + ramp * k
        near_end = excess[1] + ramp * np.maximum(knots - k, 0)
        margin = np.minimum(limits.tension_margin_n, np.minimum(near_start, near_end))
        return limits.tension_min_n + margin


@dataclass(frozen=True)
class HorizonSolution:
    """The optimum for one duration: knots, predicted states and tensions, cost terms."""

    knots: int
    duration_s: float
    status: str                      # "optimal" | "infeasible" | "failed"
    commands: np.ndarray | None      # (N+T+1, m) knot commands, U_0 … U_N then held
    states: np.ndarray | None        # (N+T+1, n) predicted by the linear model
    tensions: np.ndarray | None      # (N+T+1, c) predicted, N
    costs: dict[str, float]
    qp: QPResult | None = None

    @property
    def total_cost(self) -> float:
        return self.costs.get("total", float("inf"))


def _condense(problem: HorizonProblem, model: AffineModelSequence, knots: int):
    """States ``x_k = X_k z + e_k`` for the knot increments ``z = [U_1 − U_0, …, U_N − U_{N−1}]``.

    The command at knot k is ``U_0 + Σ_{i ≤ min(k, N)} z_i``.
    """
    m = problem.inputs
    n = len(problem.initial_state)
    steps = model.steps
    if steps != knots + problem.tail_knots:
        raise ValueError(f"model has {steps} steps, the horizon needs {knots} + {problem.tail_knots}")
    size = knots * m
    state_maps = np.zeros((steps + 1, n, size))
    state_offsets = np.zeros((steps + 1, n))
    state_offsets[0] = problem.initial_state
    blocks = state_maps.reshape(steps + 1, n, knots, m)
    both = model.input_start + model.input_end
    constant = model.offset + np.einsum("knm,m->kn", both, problem.initial_command)
    transition, input_end = model.transition, model.input_end
    for k in range(steps):
        used = m * min(k + 1, knots)          # x_{k+1} depends only on the increments of knots ≤ k+1
        np.matmul(transition[k], state_maps[k, :, :used], out=state_maps[k + 1, :, :used])
        # Γ₀ and Γ₁ both act on the increments of knots ≤ k; Γ₁ alone on that of knot k+1.
        if k:
            blocks[k + 1, :, :min(k, knots)] += both[k][:, None, :]
        if k < knots:
            blocks[k + 1, :, k] += input_end[k]
        state_offsets[k + 1] = transition[k] @ state_offsets[k] + constant[k]
    return state_maps, state_offsets


@functools.lru_cache(maxsize=256)
def _command_maps(knots: int, m: int, steps: int) -> np.ndarray:
    """``S_k`` (steps+1, m, N·m): the knot command's dependence on the increments (read-only, cached)."""
    count = np.minimum(np.arange(steps + 1), knots)
    used = np.arange(knots)[None, :] < count[:, None]                    # (steps+1, N)
    maps = (used[:, None, :, None] * np.eye(m)[None, :, None, :]).reshape(steps + 1, m, knots * m)
    maps.flags.writeable = False
    return maps


class _KnotOutputs:
    """Linear outputs ``o = C_x x_k + C_u u_k + c`` with bounds at knots 1 … N+T, as functions of ``z``."""

    def __init__(self, problem, model, knots, state_maps, state_offsets, command_maps, tensions_only: bool = False):
        limits, m = problem.limits, problem.inputs
        steps = knots + problem.tail_knots
        n = state_maps.shape[1]
        c = model.tension_state.shape[1]
        on_state, on_input, offset = [model.tension_state[1:]], [model.tension_input[1:]], [model.tension_offset[1:]]
        lower, upper = [problem.tension_floor(knots)], [np.full((steps, c), np.inf)]
        if not tensions_only:
            on_state.append(np.zeros((steps, m, n)))
            on_input.append(np.broadcast_to(np.eye(m), (steps, m, m)))
            offset.append(np.zeros((steps, m)))
            lower.append(np.tile(limits.position_min_rad, (steps, 1)))
            upper.append(np.tile(limits.position_max_rad, (steps, 1)))
            lower[1][knots:], upper[1][knots:] = -np.inf, np.inf     # after U_N the command is U_N itself
        if problem.output_rows is not None and not tensions_only:
            rows = problem.output_rows
            r = rows.shape[0]
            on_state.append(np.broadcast_to(rows[:, :n], (steps, r, n)))
            on_input.append(np.broadcast_to(rows[:, n:], (steps, r, m)))
            offset.append(np.zeros((steps, r)))
            lower.append(np.tile(problem.output_lower, (steps, 1)))
            upper.append(np.tile(problem.output_upper, (steps, 1)))
        self.on_state = np.concatenate(on_state, axis=1)        # (S, R, n)
        self.on_input = np.concatenate(on_input, axis=1)        # (S, R, m)
        self.offset = np.concatenate(offset, axis=1)            # (S, R)
        self.lower = np.concatenate(lower, axis=1)
        self.upper = np.concatenate(upper, axis=1)
        self.state_maps, self.state_offsets = state_maps[1:], state_offsets[1:]
        self.command_maps, self.u0 = command_maps[1:], problem.initial_command

    def excess(self, z: np.ndarray) -> np.ndarray:
        """By how much each output exceeds its bounds at ``z`` (S, R); ≤ 0 where satisfied."""
        states = self.state_maps @ z + self.state_offsets
        commands = self.command_maps @ z + self.u0
        value = (np.einsum("krn,kn->kr", self.on_state, states) + np.einsum("krm,km->kr", self.on_input, commands)
                 + self.offset)
        return np.maximum(self.lower - value, value - self.upper)

    def rows(self, knot: np.ndarray, index: np.ndarray):
        """QP rows ``lower ≤ A z ≤ upper`` for the outputs (knot, index)."""
        on_state, on_input = self.on_state[knot, index], self.on_input[knot, index]
        matrix = (np.einsum("in,ins->is", on_state, self.state_maps[knot])
                  + np.einsum("im,ims->is", on_input, self.command_maps[knot]))
        constant = (np.einsum("in,in->i", on_state, self.state_offsets[knot]) + on_input @ self.u0
                    + self.offset[knot, index])
        return matrix, self.lower[knot, index] - constant, self.upper[knot, index] - constant


#: Output violation accepted as satisfied (N for tensions, rad for positions and servo errors).
_OUTPUT_TOLERANCE = 1e-6


def _solve_with_lazy_outputs(base: QuadraticProgram, outputs: list[_KnotOutputs], solver: str,
                             warm_start: np.ndarray | None, max_rounds: int = 30) -> QPResult:
    """Solve with only the output rows that bind (of every model's ``outputs``): those active at the warm start,
    then every violated one."""
    active = [np.zeros(output.lower.shape, dtype=bool) for output in outputs]
    if warm_start is not None:
        for mask, output in zip(active, outputs):
            mask |= output.excess(warm_start) > -_OUTPUT_TOLERANCE
    iterations, elapsed, guess = 0, 0.0, warm_start
    for _ in range(max_rounds):
        rows = [output.rows(*np.nonzero(mask)) for mask, output in zip(active, outputs)]
        matrix, lower, upper = (np.concatenate(parts) for parts in zip(*rows))
        program = QuadraticProgram(base.hessian, base.gradient, base.lower, base.upper, matrix, lower, upper)
        result = solve(program, solver, guess)
        iterations += result.iterations
        elapsed += result.solve_time_s
        if result.status != "optimal":
            return QPResult(result.status, None, float("inf"), solver, iterations, elapsed, result.detail)
        violated = [~mask & (output.excess(result.x) > _OUTPUT_TOLERANCE) for mask, output in zip(active, outputs)]
        if not any(v.any() for v in violated):
            return QPResult("optimal", result.x, result.objective, solver, iterations, elapsed, result.detail)
        for mask, v in zip(active, violated):
            mask |= v
        guess = result.x
    return QPResult("failed", None, float("inf"), solver, iterations, elapsed,
                    f"outputs still violated after {max_rounds} rounds")


def _cost_blocks(problem: HorizonProblem, knots: int, state_maps: np.ndarray, state_offsets: np.ndarray,
                 command_maps: np.ndarray) -> tuple[dict[str, tuple[np.ndarray, np.ndarray]], float]:
    """The paper's cost terms (paper 001 eqs 35-40, and J_path) as least-squares blocks ``(A, b)`` in the knot
    increments z, each term ``|A z − b|²``; and the scale of the energy block, a scaled identity."""
    weights, h, tail = problem.weights, problem.knot_period_s, problem.tail_knots
    steps = knots + tail
    size = problem.inputs * knots
    orientation = problem.orientation_map

    blocks: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    # J_x (eq 35): final orientation of the saccade on the goal.
    blocks["accuracy"] = (math.sqrt(weights.accuracy) * orientation @ state_maps[knots],
                          math.sqrt(weights.accuracy) * (problem.goal - orientation @ state_offsets[knots]))
    # J_e (eqs 37-38): the knot increments, scaled to the paper's 1 ms steps.
    energy_scale = math.sqrt(weights.energy * ENERGY_STEP_S / h)
    blocks["energy"] = (energy_scale * np.eye(size), np.zeros(size))
    # J_eq (eq 39): drift of the orientation over the settling window after p.
    if tail:
        drift_maps = np.einsum("in,kns->kis", orientation, state_maps[knots + 1:] - state_maps[knots])
        drift_offsets = (state_offsets[knots + 1:] - state_offsets[knots]) @ orientation.T
        scale = math.sqrt(weights.equilibrium / tail)
        blocks["equilibrium"] = (scale * drift_maps.reshape(-1, size), -scale * drift_offsets.reshape(-1))
    # J_path: distance from the straight path to the goal, over knots 1 … N+T (not in the paper).
    if problem.path_direction is not None and weights.path > 0.0:
        across = np.eye(len(problem.path_direction)) - np.outer(problem.path_direction, problem.path_direction)
        projection = across @ orientation
        scale = math.sqrt(weights.path / steps)
        blocks["path"] = (scale * np.matmul(projection, state_maps[1:]).reshape(-1, size),
                          -scale * (state_offsets[1:] @ projection.T).reshape(-1))
    # J_uacc (eq 40): the last command on the exact equilibrium command.
    blocks["last_command"] = (math.sqrt(weights.last_command) * command_maps[knots],
                              math.sqrt(weights.last_command) * (problem.desired_command - problem.initial_command))

    return blocks, energy_scale


def solve_horizon(problem: HorizonProblem, model: AffineModelSequence, knots: int,
                  solver: str = DEFAULT_SOLVER, warm_start: np.ndarray | None = None,
                  scenarios: tuple[AffineModelSequence, ...] = ()) -> HorizonSolution:
    """The optimal knot commands for a saccade of ``knots`` intervals (see module doc).

    The decision variables are the knot increments, so the speed limit is a simple bound;
    the tension, position and output rows are handed to the solver lazily
    (:func:`_solve_with_lazy_outputs`), which returns the optimum of the full problem.
    ``warm_start`` is a previous increment vector. Each of ``scenarios`` (another robot the model's
    uncertainty allows, on the same knots) must keep its predicted tensions above the same floor
    under the same commands: the robust plan of scenario-based MPC. The cost and the reported
    prediction are ``model``'s.
    """
    if knots < 1:
        raise ValueError("a saccade needs at least one knot interval")
    m = problem.inputs
    weights, limits, h = problem.weights, problem.limits, problem.knot_period_s
    size = m * knots
    state_maps, state_offsets = _condense(problem, model, knots)
    command_maps = _command_maps(knots, m, knots + problem.tail_knots)
    u0 = problem.initial_command
    blocks, energy_scale = _cost_blocks(problem, knots, state_maps, state_offsets, command_maps)

    matrix = np.vstack([b[0] for name, b in blocks.items() if name != "energy"])
    target = np.concatenate([b[1] for name, b in blocks.items() if name != "energy"])
    hessian = 2.0 * matrix.T @ matrix
    hessian[np.diag_indices(size)] += 2.0 * energy_scale ** 2        # the energy block is a scaled identity
    gradient = -2.0 * matrix.T @ target

    # Constrained outputs at knots 1 … N+T: tensions (≥ floor), knot positions (knots ≤ N) and the
    # extra output rows. They are evaluated from the predicted states, and only those the optimum
    # violates become QP rows (each round solves a relaxation, so the final optimum is exact).
    outputs = [_KnotOutputs(problem, model, knots, state_maps, state_offsets, command_maps)]
    outputs += [_KnotOutputs(problem, scenario, knots, *_condense(problem, scenario, knots), command_maps,
                             tensions_only=True) for scenario in scenarios]
    step_limit = np.tile(limits.speed_max_rad_s * h, knots)
    base = QuadraticProgram(hessian, gradient, -step_limit, step_limit, np.zeros((0, size)), np.zeros(0), np.zeros(0))
    result = _solve_with_lazy_outputs(base, outputs, solver, warm_start)
    duration = knots * h
    costs = {"duration": weights.duration_cost(duration)}
    if result.status != "optimal":
        costs["total"] = float("inf")
        return HorizonSolution(knots, duration, result.status, None, None, None, costs, result)
    z = result.x
    for name, (a, b) in blocks.items():
        costs[name] = float(np.sum((a @ z - b) ** 2))
    costs["total"] = float(sum(costs.values()))
    commands = u0 + command_maps @ z
    states = state_maps @ z + state_offsets
    tensions = (np.einsum("kcn,kn->kc", model.tension_state, states)
                + np.einsum("kcm,km->kc", model.tension_input, commands) + model.tension_offset)
    return HorizonSolution(knots, duration, "optimal", commands, states, tensions, costs, result)


@dataclass(frozen=True)
class DurationSearch:
    """The outcome of a duration search: the best knot count and every duration evaluated."""

    best_knots: int | None
    costs: dict[int, float]

    @property
    def evaluations(self) -> int:
        return len(self.costs)


def scan_durations(cost: Callable[[int], float], lowest: int, highest: int) -> DurationSearch:
    """Exhaustive scan of ``cost(N)`` for ``N = lowest … highest``; ties go to the shorter duration."""
    costs = {n: cost(n) for n in range(lowest, highest + 1)}
    best = min(costs, key=lambda n: (costs[n], n))
    return DurationSearch(best if math.isfinite(costs[best]) else None, costs)


_INVERSE_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


def search_duration(cost: Callable[[int], float], lowest: int, highest: int, guess: int) -> DurationSearch:
    """Minimise a unimodal ``cost(N)`` (+inf where infeasible, below the feasible durations) over integers.

    Brackets the minimum from ``guess`` by steps of 1, 1, 2, 4, … downhill, then
    golden-section steps on the integers, then compares the last candidates
    exhaustively. From a guess within one knot of the optimum it costs three evaluations.
    """
    costs: dict[int, float] = {}

    def value(n: int) -> float:
        if n not in costs:
            costs[n] = cost(n)
        return costs[n]

    def better(a: int, b: int) -> bool:
        """Strictly better, ties going to the shorter duration."""
        return (value(a), a) < (value(b), b)

    centre = min(max(guess, lowest), highest)
    # Walk up through infeasible durations first (they lie below the feasible ones).
    step = 1
    while not math.isfinite(value(centre)) and centre < highest:
        low_bound = centre
        centre = min(centre + step, highest)
        step *= 2
        lowest = max(lowest, low_bound + 1)
    if not math.isfinite(value(centre)):
        return DurationSearch(None, costs)
    # Bracket: walk downhill by steps 1, 1, 2, 4, …; the minimum lies between the last two moves' ends.
    direction = 1 if centre < highest and better(centre + 1, centre) else -1
    previous, step, moves = centre, 1, 0
    while True:
        candidate = min(max(centre + direction * step, lowest), highest)
        if candidate == centre or not better(candidate, centre):
            break
        previous, centre = centre, candidate
        moves += 1
        step = 1 if moves < 2 else 2 * step
    other = previous if previous != centre else centre - direction
    left, right = max(min(other, candidate), lowest), min(max(other, candidate), highest)
    # Golden-section narrowing; an infeasible probe lies below every feasible duration.
    while right - left > 3:
        probe_a = right - int(round(_INVERSE_GOLDEN * (right - left)))
        probe_b = max(left + int(round(_INVERSE_GOLDEN * (right - left))), probe_a + 1)
        if not math.isfinite(value(probe_a)):
            left = probe_a + 1
        elif better(probe_a, probe_b):
            right = probe_b
        else:
            left = probe_a
    best = min(range(left, right + 1), key=lambda n: (value(n), n))
    return DurationSearch(best if math.isfinite(value(best)) else None, costs)
