"""The eye's orientation fused from its gyroscope and the vision estimate: an error-state Kalman filter on SO(3).

Paper 003 §VII measured the eye with an IMU inside the eyeball and took absolute orientation from
vision with markers, because "the IMU presents some drift". :class:`OrientationFilter` combines the
two: the gyroscope carries the orientation between camera frames at the IMU's rate (400 Hz) and the
filter estimates its bias; each vision orientation (30 Hz, delayed by the camera and the estimator)
corrects it at the time its image was taken.

**State** (nominal): ``R`` = ``R_head_eye`` (the eye in the head, what the rest of the stack calls the
orientation), the eye gyroscope's bias ``b_e`` (rad/s), its scale-factor and misalignment matrix ``E``
(the gyro reads ``(I + E) ω + b``, so ``ω ≈ (I − E)(ω_m − b)`` to first order; 9 numbers, the data
sheet's sensitivity tolerance and cross-axis sensitivity as their prior sigmas) and, with
``head_gyro=True``, the head gyroscope's bias ``b_h``. **Error state** ``δx = (δθ, δb_e, δE[, δb_h])``
(15 or 18) with ``R_true = R exp(δθ^)`` (δθ in the eye frame, the convention of :mod:`eye_plant_sim.so3`).
``E`` is estimated because it is what the gyro gets wrong in a saccade: 1 % of a 15° saccade is 0.15°,
three times the fixation target, and constant for a unit, so learnt from the saccades vision sees.

**Prediction** over ``Δt`` between two IMU samples with the mean of their rates (the trapezoid rule:
a sample is the rate at its stamp, as a rate gyro's and :mod:`eye_plant_sim.imu`'s are; taking the
newer sample alone for the whole interval puts the estimate half a sample ahead, 0.3° at a saccade's
260 °/s). The eye gyro measures the eye's velocity relative to the world, so
the eye's velocity in the world is ``ω_e = (I − E) x`` with ``x = ω_m − b_e``, its velocity in the head
``u = ω_e − Rᵀ(ω_h − b_h)`` (without the head gyro the head is taken as fixed to the world: ``u = ω_e``),
and ``R ← R exp(u Δt)``. Linearised, ``δθ̇ = −ω_e^ δθ − δb_e − W(x) δE + Rᵀ δb_h − n_e + Rᵀ n_h`` with
``W(x) δE = δE x``, discretised as ``Φ_θθ = exp(−ω_e Δt)``, ``Φ_θb_e = −I Δt``, ``Φ_θE = −W(x) Δt``,
``Φ_θb_h = Rᵀ Δt``. Process noise per step:

- the gyros' white noise, ``N² Δt`` per axis (an integrating sensor's angle random walk ``N √t``);
- the head gyro's scale and misalignment errors, not estimated: a rate error ``σ_s |ω_h|`` per axis,
  constant over a movement, modelled as noise correlated over ``scale_error_correlation_s`` (variance
  ``σ_s² |ω_h|² Δt T_c``: over one interval ``T_c`` the ``(σ_s |ω_h| T_c)²`` a constant error adds);
- the biases as random walks of density ``√(2 σ_b² / τ + K²)`` (the data sheet's Gauss–Markov bias
  instability σ_b of correlation time τ seen as a random walk over the filter's horizon, plus the rate
  random walk K); ``E`` is constant.

**Correction** with a vision orientation ``R_v``: the residual ``r = log(Rᵀ R_v)`` (eye frame), ``H = [I 0]``,
measurement covariance ``σ_v² I``, the Joseph-form update, then ``R ← R exp(δθ^)``, ``b ← b + δb``. A
residual beyond the ``chi2(3)`` gate ``gate_mahalanobis`` is rejected as an outlier and counted; after
``reset_after_outliers`` consecutive outliers the filter re-initialises on vision (the gyro estimate
has left, not the camera).

**Delayed vision** (the 30 Hz frames arrive tens of ms after their exposure): the filter keeps a history
of ``history_s`` of its inputs and states. A vision orientation stamped ``t`` is inserted at ``t`` (between
the two IMU samples around it: the interval is split, each part integrated with the later sample's
rates) and the filter re-runs from there to the newest IMU sample, re-applying any later vision in
stamp order; so a late or out-of-order measurement is applied at the time its image was taken and
never out of order. One stamped before the history, or one duplicating a stamp, is dropped and
counted. One stamped after the newest IMU sample waits until the IMU reaches it.

Until the first vision orientation the filter has no orientation (:meth:`OrientationFilter.add_imu`
returns None); it starts at that orientation with the vision covariance and each bias at the data
sheet's zero-rate offset.

**Without a gyro** (no IMU on the robot yet, or its driver stopped): :class:`GyroOrVision` wraps the
filter and, while no gyro sample has come within ``imu_timeout_s`` of a vision orientation's stamp,
gives that vision orientation itself as the estimate (at vision's rate and delay, with the vision
covariance ``σ_v² I``), so a consumer of the fused orientation keeps an honest one. When the gyro comes
back after such a gap, the filter restarts (nothing is integrated across the gap) and is fused again
from the next vision orientation. No rclpy here; ``orientation_fusion_node`` is the ROS shell.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field

import numpy as np

from eye_description.head import ImuSpec
from eye_plant_sim import so3

#: The vision orientation's 1-sigma error per axis assumed by default (rad): the marker estimator's
#: worst per-axis error over ±30° with the fixed centre is 0.013° (README, measured), taken ×2 for the
#: real camera's unmodelled blur and calibration error (a chosen value).
DEFAULT_VISION_SIGMA_RAD = math.radians(0.025)
#: 99.99 % point of chi2 with 3 degrees of freedom: the vision residual's outlier gate.
CHI2_3_9999 = 21.108


@dataclass(frozen=True)
class FusionNoise:
    """What the filter assumes of its sensors (1 sigma, SI); see the module doc for where each enters."""

    gyro_noise_density_rad_s_rt_hz: float
    gyro_bias_drift_rad_s_rt_s: float
    gyro_initial_bias_rad_s: float
    gyro_scale_factor: float
    gyro_cross_axis: float
    scale_error_correlation_s: float
    vision_sigma_rad: float

    @property
    def gyro_scale_error(self) -> float:
        """Per axis, the RMS of one row of ``E`` (one scale factor and two cross-axis terms)."""
        return math.sqrt(self.gyro_scale_factor ** 2 + 2.0 * self.gyro_cross_axis ** 2)

    @classmethod
    def from_imu_spec(cls, spec: ImuSpec, vision_sigma_rad: float = DEFAULT_VISION_SIGMA_RAD,
                      scale_error_correlation_s: float = 1.0 / 30.0) -> "FusionNoise":
        """The data sheet's figures (:class:`~eye_description.head.ImuSpec`); the correlation of the head
        gyro's scale error defaults to one 30 Hz camera period, the longest the gyro runs alone."""
        drift = math.sqrt(2.0 * spec.gyro_bias_instability_rad_s ** 2 / spec.gyro_bias_correlation_time_s
                          + spec.gyro_bias_random_walk_rad_s_rt_s ** 2)
        return cls(spec.gyro_noise_density_rad_s_rt_hz, drift, spec.gyro_zero_rate_offset_rad_s,
                   spec.gyro_scale_factor_error, spec.gyro_cross_axis, scale_error_correlation_s, vision_sigma_rad)


@dataclass(frozen=True)
class FusedOrientation:
    """The filter's estimate at one IMU sample."""

    stamp_s: float
    rotation: np.ndarray          # R_head_eye (3, 3)
    covariance_eye: np.ndarray    # of δθ, eye frame (3, 3), rad²
    eye_gyro_bias: np.ndarray     # rad/s, eye IMU frame
    eye_gyro_errors: np.ndarray   # E (3, 3): scale factors on the diagonal, misalignment off it
    relative_omega: np.ndarray    # the eye's velocity in the head, bias-corrected, eye frame, rad/s

    @property
    def covariance_head(self) -> np.ndarray:
        """The orientation covariance about the head frame's axes (what ROS messages carry), rad²."""
        return self.rotation @ self.covariance_eye @ self.rotation.T


@dataclass
class FusionCounters:
    """Inputs taken and refused, per reason."""

    imu_samples: int = 0
    vision_applied: int = 0
    vision_outliers: int = 0
    resets: int = 0
    replayed_steps: int = 0
    imu_rejected: dict = field(default_factory=lambda: {"non_finite": 0, "time_backwards": 0})
    vision_dropped: dict = field(default_factory=lambda: {"non_finite": 0, "too_old": 0, "duplicate": 0,
                                                          "pending_overflow": 0})


@dataclass
class _State:
    rotation: np.ndarray
    eye_bias: np.ndarray
    gyro_errors: np.ndarray
    head_bias: np.ndarray
    covariance: np.ndarray
    outliers_in_a_row: int = 0


@dataclass
class _Entry:
    """One input in the history and the state after it (None before the filter has started)."""

    stamp_s: float
    eye_gyro: np.ndarray | None = None        # an IMU sample: the rates at its stamp
    head_gyro: np.ndarray | None = None
    interval: tuple | None = None             # the (eye, head) rates integrated over the interval ending here
    vision: np.ndarray | None = None          # a vision orientation R_head_eye
    state: _State | None = None
    outcome: str | None = None                # of a vision entry: "applied", "outlier" or "reset"


class OrientationFilter:
    """Error-state Kalman filter on SO(3) for ``R_head_eye`` from the eye gyro and vision (module doc)."""

    def __init__(self, noise: FusionNoise, head_gyro: bool = False, history_s: float = 0.5,
                 gate_mahalanobis: float = CHI2_3_9999, reset_after_outliers: int = 5, max_pending: int = 8):
        if history_s <= 0.0:
            raise ValueError(f"history_s must be positive, got {history_s}")
        self.noise = noise
        self.head_gyro = head_gyro
        self.history_s = history_s
        self.gate_mahalanobis = gate_mahalanobis
        self.reset_after_outliers = reset_after_outliers
        self.max_pending = max_pending
        self.dimension = 18 if head_gyro else 15
        self.counters = FusionCounters()
        self._history: list[_Entry] = []
        self._pending: list[_Entry] = []
        self._last_sample: tuple | None = None
        self._no_head = np.zeros(3)
        # The prediction's fixed structure (its Jacobian's sparsity, the process noise's pattern).
        self._transition = np.eye(self.dimension)
        self._bias_rows, self._bias_columns = np.arange(3), np.arange(3, 6)
        self._scale_rows = np.repeat(np.arange(3), 3)
        self._scale_columns = np.arange(6, 15)

    # -- inputs -------------------------------------------------------------------------------------------
    def add_imu(self, stamp_s: float, eye_gyro, head_gyro=None) -> FusedOrientation | None:
        """Take one eye-gyro sample (rad/s, eye IMU frame; with ``head_gyro`` the head's over the same
        interval) stamped at the end of its interval; return the estimate at ``stamp_s`` (None before the
        first vision orientation). Raises ValueError for a non-finite sample or a stamp not after the last
        (counted)."""
        eye = np.asarray(eye_gyro, dtype=float).reshape(3)
        head = self._no_head if head_gyro is None else np.asarray(head_gyro, dtype=float).reshape(3)
        if not math.isfinite(stamp_s + float(eye.sum()) + float(head.sum())):
            self.counters.imu_rejected["non_finite"] += 1
            raise ValueError(f"IMU sample with a non-finite value (stamp {stamp_s}, gyro {eye.tolist()})")
        if self._history and stamp_s <= self._history[-1].stamp_s:
            self.counters.imu_rejected["time_backwards"] += 1
            raise ValueError(f"IMU stamp {stamp_s:.6f} s is not after the previous {self._history[-1].stamp_s:.6f} s")
        if self.head_gyro and head_gyro is None:
            raise ValueError("this filter takes the head gyro too (head_gyro=True)")
        self.counters.imu_samples += 1
        before = self._last_sample or (eye, head)
        entry = _Entry(stamp_s, eye_gyro=eye, head_gyro=head,
                       interval=(0.5 * (before[0] + eye), 0.5 * (before[1] + head)))
        self._last_sample = (eye, head)
        previous = self._history[-1] if self._history else None
        self._history.append(entry)
        if previous is not None and previous.state is not None:
            entry.state = self._predicted(previous.state, *entry.interval, stamp_s - previous.stamp_s)
        ready = [p for p in self._pending if p.stamp_s <= stamp_s]
        if ready:
            self._pending = [p for p in self._pending if p.stamp_s > stamp_s]
            first = min(self._insert(p) for p in ready)
            self._replay(first)
        self._trim()
        return self._estimate(entry)

    def add_vision(self, stamp_s: float, rotation) -> str | None:
        """Take a vision orientation ``R_head_eye`` (3×3) of the image taken at ``stamp_s``; return None when
        taken, or the reason it is dropped (counted)."""
        matrix = np.asarray(rotation, dtype=float).reshape(3, 3)
        if not (math.isfinite(stamp_s) and np.all(np.isfinite(matrix))):
            return self._drop("non_finite", "vision orientation with a non-finite value")
        entry = _Entry(stamp_s, vision=matrix)
        if not self._history or stamp_s > self._history[-1].stamp_s:
            if any(p.stamp_s == stamp_s for p in self._pending):
                return self._drop("duplicate", f"a vision orientation stamped {stamp_s:.6f} s is already waiting")
            if len(self._pending) >= self.max_pending:
                return self._drop("pending_overflow", f"{self.max_pending} vision orientations already wait "
                                                      "for IMU samples to reach their stamps")
            self._pending.append(entry)
            return None
        if stamp_s < self._history[0].stamp_s:
            return self._drop("too_old", f"stamp {stamp_s:.6f} s is before the filter's history "
                                         f"(from {self._history[0].stamp_s:.6f} s, {self.history_s} s)")
        if any(e.vision is not None and e.stamp_s == stamp_s for e in self._history):
            return self._drop("duplicate", f"a vision orientation stamped {stamp_s:.6f} s was already applied")
        self._replay(self._insert(entry))
        return None

    @property
    def latest(self) -> FusedOrientation | None:
        """The estimate at the newest IMU sample."""
        for entry in reversed(self._history):
            if entry.eye_gyro is not None:
                return self._estimate(entry)
        return None

    def restart(self) -> None:
        """Forget the history, the waiting vision and the last sample (the counters stay): the next vision
        orientation starts the filter again."""
        self._history, self._pending, self._last_sample = [], [], None

    # -- the filter ----------------------------------------------------------------------------------------
    def _drop(self, reason: str, text: str) -> str:
        self.counters.vision_dropped[reason] += 1
        return f"{reason}: {text}"

    def _initial_state(self, rotation: np.ndarray) -> _State:
        n = self.noise
        errors = np.full((3, 3), n.gyro_cross_axis ** 2)
        errors[np.diag_indices(3)] = n.gyro_scale_factor ** 2
        variances = np.concatenate([[n.vision_sigma_rad ** 2] * 3, [n.gyro_initial_bias_rad_s ** 2] * 3,
                                    errors.ravel(), [n.gyro_initial_bias_rad_s ** 2] * (self.dimension - 15)])
        return _State(rotation.copy(), np.zeros(3), np.zeros((3, 3)), np.zeros(3), np.diag(variances))

    def _predicted(self, state: _State, eye_gyro: np.ndarray, head_gyro: np.ndarray, dt: float) -> _State:
        """The state after ``dt`` of the interval's rates. Called once per IMU sample and again for each sample a
        late vision orientation re-runs (``_replay``), so the 3-vector algebra is on plain floats: numpy's
        per-call overhead, not arithmetic, is what a step costs."""
        n = self.noise
        cx, cy, cz = (eye_gyro - state.eye_bias).tolist()
        (e00, e01, e02), (e10, e11, e12), (e20, e21, e22) = state.gyro_errors.tolist()
        ex = cx - (e00 * cx + e01 * cy + e02 * cz)
        ey = cy - (e10 * cx + e11 * cy + e12 * cz)
        ez = cz - (e20 * cx + e21 * cy + e22 * cz)
        rx, ry, rz = ex, ey, ez                  # the eye's rate in the head
        transition = self._transition           # identity outside the rows of δθ, rewritten here
        transition[0:3, 0:3] = so3.exp_floats(-dt * ex, -dt * ey, -dt * ez)
        transition[self._bias_rows, self._bias_columns] = -dt
        transition[self._scale_rows, self._scale_columns] = [-dt * cx, -dt * cy, -dt * cz] * 3
        angle_noise = n.gyro_noise_density_rad_s_rt_hz ** 2
        if self.head_gyro:
            transpose = state.rotation.T
            head_rate = head_gyro - state.head_bias
            hx, hy, hz = (transpose @ head_rate).tolist()
            rx, ry, rz = ex - hx, ey - hy, ez - hz
            transition[0:3, 15:18] = dt * transpose
            angle_noise += (n.gyro_noise_density_rad_s_rt_hz ** 2
                            + n.gyro_scale_error ** 2 * float(head_rate @ head_rate) * n.scale_error_correlation_s)
        covariance = transition @ state.covariance @ transition.T
        diagonal = covariance.reshape(-1)[::self.dimension + 1]   # a view
        diagonal[0:3] += angle_noise * dt
        diagonal[3:6] += n.gyro_bias_drift_rad_s_rt_s ** 2 * dt
        diagonal[15:] += n.gyro_bias_drift_rad_s_rt_s ** 2 * dt
        (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = state.rotation.tolist()
        (b00, b01, b02), (b10, b11, b12), (b20, b21, b22) = so3.exp_floats(dt * rx, dt * ry, dt * rz)
        rotation = np.array([[a00 * b00 + a01 * b10 + a02 * b20, a00 * b01 + a01 * b11 + a02 * b21,
                              a00 * b02 + a01 * b12 + a02 * b22],
                             [a10 * b00 + a11 * b10 + a12 * b20, a10 * b01 + a11 * b11 + a12 * b21,
                              a10 * b02 + a11 * b12 + a12 * b22],
                             [a20 * b00 + a21 * b10 + a22 * b20, a20 * b01 + a21 * b11 + a22 * b21,
                              a20 * b02 + a21 * b12 + a22 * b22]])
        return _State(rotation, state.eye_bias, state.gyro_errors, state.head_bias, covariance,
                      state.outliers_in_a_row)

    def _corrected(self, state: _State, measured: np.ndarray) -> tuple[_State, bool]:
        residual = np.array(so3.log_floats(state.rotation.T @ measured))
        p = state.covariance
        innovation = p[0:3, 0:3] + self.noise.vision_sigma_rad ** 2 * np.eye(3)
        inverse = np.linalg.inv(innovation)
        if float(residual @ inverse @ residual) > self.gate_mahalanobis:
            return _State(state.rotation, state.eye_bias, state.gyro_errors, state.head_bias, p,
                          state.outliers_in_a_row), False
        gain = p[:, 0:3] @ inverse
        correction = gain @ residual
        keep = np.eye(self.dimension)
        keep[:, 0:3] -= gain
        covariance = keep @ p @ keep.T + self.noise.vision_sigma_rad ** 2 * gain @ gain.T
        head_bias = state.head_bias + correction[15:18] if self.head_gyro else state.head_bias
        return _State(state.rotation @ so3.exp_floats(*correction[0:3]), state.eye_bias + correction[3:6],
                      state.gyro_errors + correction[6:15].reshape(3, 3), head_bias,
                      0.5 * (covariance + covariance.T)), True

    def _insert(self, entry: _Entry) -> int:
        """Put a vision entry into the history in stamp order (after an IMU sample of the same stamp)."""
        stamps = [e.stamp_s for e in self._history]
        index = bisect.bisect_right(stamps, entry.stamp_s)
        self._history.insert(index, entry)
        return index

    def _replay(self, start: int) -> None:
        """Re-run the filter from history index ``start`` to the newest entry."""
        rates = None
        following = [None] * len(self._history)   # the rates of the IMU sample that ends each interval
        for index in range(len(self._history) - 1, -1, -1):
            entry = self._history[index]
            if entry.interval is not None:
                rates = entry.interval
            following[index] = rates
        state = self._history[start - 1].state if start > 0 else None
        for index in range(start, len(self._history)):
            entry = self._history[index]
            if state is not None and index > 0:
                dt = entry.stamp_s - self._history[index - 1].stamp_s
                if dt > 0.0:
                    state = self._predicted(state, *following[index], dt)
                    self.counters.replayed_steps += 1
            if entry.vision is not None:
                state = self._apply_vision(state, entry)
            entry.state = state

    def _apply_vision(self, state: _State | None, entry: _Entry) -> _State:
        """Correct ``state`` with the entry's vision, or start (or restart) on it; count the outcome once
        per measurement, however often a replay re-runs it."""
        if state is None or state.outliers_in_a_row >= self.reset_after_outliers:
            outcome = "applied" if state is None else "reset"
            state = self._initial_state(entry.vision)
        else:
            state, accepted = self._corrected(state, entry.vision)
            outcome = "applied" if accepted else "outlier"
            state.outliers_in_a_row = 0 if accepted else state.outliers_in_a_row + 1
        if outcome != entry.outcome:
            counters = {"applied": "vision_applied", "outlier": "vision_outliers", "reset": "resets"}
            if entry.outcome is not None:
                setattr(self.counters, counters[entry.outcome], getattr(self.counters, counters[entry.outcome]) - 1)
            setattr(self.counters, counters[outcome], getattr(self.counters, counters[outcome]) + 1)
            entry.outcome = outcome
        return state

    def _trim(self) -> None:
        horizon = self._history[-1].stamp_s - self.history_s
        drop = 0
        while drop < len(self._history) - 1 and self._history[drop + 1].stamp_s <= horizon:
            drop += 1
        if drop:
            del self._history[:drop]

    def _estimate(self, entry: _Entry) -> FusedOrientation | None:
        state = entry.state
        if state is None:
            return None
        corrected = entry.eye_gyro - state.eye_bias
        eye_rate = corrected - state.gyro_errors @ corrected
        relative = eye_rate - state.rotation.T @ (entry.head_gyro - state.head_bias) if self.head_gyro else eye_rate
        return FusedOrientation(entry.stamp_s, state.rotation, state.covariance[0:3, 0:3], state.eye_bias,
                                state.gyro_errors, relative)


#: Modes of :class:`GyroOrVision`: no estimate given yet, the filter's, vision's alone.
STARTING, FUSED, VISION_ONLY = "starting", "fused", "vision_only"


class GyroOrVision:
    """The fused orientation while the gyro comes; the vision orientation itself while it does not (module doc).

    The gyro counts as missing for a vision orientation when both its stamp is more than
    ``imu_timeout_s`` after the newest gyro sample's, and it arrived more than ``imu_timeout_s`` after
    that sample did (``arrival_s``, a monotonic clock; None: judged by the stamps alone). The arrival
    keeps a backlog of gyro samples that are still coming (a node busy, a burst of a lockstep tick) from
    passing for a missing gyro. Before any gyro sample both count from the first vision orientation (at
    start the gyro's first samples may come after the first images; those images go to the filter).
    Going vision-only restarts the filter, so no vision of before the gap waits in it; vision-only
    estimates are never stamped before an estimate already given (one that would be is dropped and
    counted, ``out_of_order``).
    """

    def __init__(self, fusion: OrientationFilter, imu_timeout_s: float = 0.1):
        if imu_timeout_s <= 0.0:
            raise ValueError(f"imu_timeout_s must be positive, got {imu_timeout_s}")
        self.filter = fusion
        self.imu_timeout_s = imu_timeout_s
        self.mode = STARTING
        self.vision_forwarded = 0
        self.vision_out_of_order = 0
        self.restarts = 0
        self._newest_imu: tuple[float, float | None] | None = None    # (stamp, arrival) of the newest gyro sample
        self._first_vision: tuple[float, float | None] | None = None
        self._given_s = -math.inf

    def add_imu(self, stamp_s: float, eye_gyro, head_gyro=None, arrival_s: float | None = None
                ) -> FusedOrientation | None:
        """:meth:`OrientationFilter.add_imu`, after a restart when the gyro's stamps jumped by more than the
        timeout (nothing is integrated across the gap)."""
        if self._newest_imu is not None and stamp_s - self._newest_imu[0] > self.imu_timeout_s:
            self.filter.restart()
            self.restarts += 1
        estimate = self.filter.add_imu(stamp_s, eye_gyro, head_gyro)
        self._newest_imu = (stamp_s, arrival_s)
        if estimate is not None:
            self.mode = FUSED
            self._given_s = max(self._given_s, estimate.stamp_s)
        return estimate

    def gyro_missing(self, stamp_s: float, arrival_s: float | None = None) -> bool:
        """Whether the gyro counts as missing for a vision orientation stamped ``stamp_s`` (class doc)."""
        if self._first_vision is None:
            self._first_vision = (stamp_s, arrival_s)
        reference_s, reference_arrival = self._newest_imu or self._first_vision
        late = arrival_s is None or reference_arrival is None or arrival_s - reference_arrival > self.imu_timeout_s
        return stamp_s - reference_s > self.imu_timeout_s and late

    def add_vision(self, stamp_s: float, rotation, arrival_s: float | None = None
                   ) -> tuple[str | None, FusedOrientation | None]:
        """``(why dropped or None, the vision-only estimate or None)``: the vision orientation goes to the
        filter while the gyro comes; without a gyro it is the estimate itself, stamped with its image."""
        if not self.gyro_missing(stamp_s, arrival_s):
            return self.filter.add_vision(stamp_s, rotation), None
        matrix = np.asarray(rotation, dtype=float).reshape(3, 3)
        if not (math.isfinite(stamp_s) and np.all(np.isfinite(matrix))):
            self.filter.counters.vision_dropped["non_finite"] += 1
            return "non_finite: vision orientation with a non-finite value", None
        if stamp_s <= self._given_s:
            self.vision_out_of_order += 1
            return (f"out_of_order: stamp {stamp_s:.6f} s is not after the last estimate given "
                    f"({self._given_s:.6f} s)"), None
        if self.mode != VISION_ONLY:
            self.filter.restart()
        self.mode = VISION_ONLY
        self.vision_forwarded += 1
        self._given_s = stamp_s
        variance = self.filter.noise.vision_sigma_rad ** 2
        return None, FusedOrientation(stamp_s, matrix, variance * np.eye(3), np.full(3, math.nan),
                                      np.full((3, 3), math.nan), np.full(3, math.nan))
