"""The plant simulation behind the ``plant_sim`` node, without ROS: input checks, fixed-step advance.

:class:`PlantSimulation` holds one eye — the six-cable eye (paper 003) or Nori's two-tendon eye
(paper 000) — and the latest motor positions. :meth:`PlantSimulation.apply_motor_state` checks a
motor-state sample and either accepts it or returns the reason it is dropped (counted per
reason); :meth:`PlantSimulation.advance` integrates up to a time at the physics step.

Between two motor reports the spindles do not stop. The six-cable eye is driven, at each physics
step's midpoint, by the spindle angles interpolated linearly between the reports around it (the
last :data:`REPORT_HISTORY` are kept), and after the newest report by its first-order hold
``θ(t) = θ_k + θ̇_k·(t − t_k)`` with the reported velocity (for at most
:data:`MAX_EXTRAPOLATION_S`, then held). So when the node catches up after a stall, the past is
integrated with the angles the motors had then, not with the newest ones. Held as steps instead
(zero-order hold), a 200 Hz driver's reports shook the eye at every report, and a stall jolted
it: the graph's saccade peaks came out 18 °/s above those of the same commands on the coupled
plant of ``eye-plan batch``, and a 30 ms stall at a saccade's onset slackened the antagonist to
0.44 N where the coupled plant keeps 0.81 N. Without velocities (an empty ``velocity`` field)
nothing is extrapolated.

For the two-tendon eye the motor positions are turned into tendon velocities
``v = r_pulley · Δθ / Δt`` between consecutive samples (paper 000 §VII).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from eye_description.description import EyeDescription
from eye_description.frames import MUSCLES, gaze_angles_from_matrix
from eye_description.head import ImuSpec

from . import so3
from .dynamics import EyeModel, SingleEyeStepper, quaternion_state_derivative
from .head import HeadModel
from .moving_head import MovingHead
from .nori import TwoTendonEye
from .statics import solve_equilibrium

PLANT_MODELS = ("six-cable", "nori-push-pull", "nori-pull-only")
INTEGRATORS = ("rkmk4", "reference")
#: Joint names of the two-tendon eye's motors (motor 1 horizontal tendon, motor 2 vertical).
NORI_MOTORS = ("tendon_1", "tendon_2")
#: The published eye angles: Fick angles (frames.py), named like the URDF's joints.
ANGLE_NAMES = ("eye_horizontal", "eye_vertical", "eye_torsion")
_MAX_CATCH_UP_S = 0.25
#: The longest a report's velocity is carried forward, s: two cycles of a 100 Hz bus loop. A
#: driver that stops reporting leaves the spindles where the hold ends, not running away.
MAX_EXTRAPOLATION_S = 0.02
#: Motor reports kept for the interpolation: 0.64 s at the driver's 200 Hz, beyond the 0.25 s
#: catch-up (at 1 kHz, 0.13 s; older times get the oldest kept report).
REPORT_HISTORY = 128


@dataclass
class InputCounters:
    """Motor-state samples accepted and dropped, per reason."""

    accepted: int = 0
    dropped: dict = field(default_factory=lambda: {"non_finite": 0, "wrong_count": 0, "unknown_names": 0,
                                                    "time_backwards": 0})

    @property
    def dropped_total(self) -> int:
        return sum(self.dropped.values())


class PlantSimulation:
    """One simulated eye advanced at a fixed physics step from motor-position samples."""

    def __init__(self, description: EyeDescription, model: str = "six-cable", cable_path: str = "wrapped",
                 integrator: str = "rkmk4", physics_dt_s: float = 1e-3, start_time_s: float = 0.0):
        if model not in PLANT_MODELS:
            raise ValueError(f"model must be one of {PLANT_MODELS}, got {model!r}")
        if integrator not in INTEGRATORS:
            raise ValueError(f"integrator must be one of {INTEGRATORS}, got {integrator!r}")
        if not (physics_dt_s > 0.0 and math.isfinite(physics_dt_s)):
            raise ValueError(f"physics_dt_s must be positive, got {physics_dt_s}")
        self.model_name, self.integrator, self.physics_dt_s = model, integrator, physics_dt_s
        self.counters = InputCounters()
        self.time_s = start_time_s
        #: Simulated time skipped because the host fell more than 0.25 s behind (the eye is frozen then).
        self.skipped_s = 0.0
        self._last_sample_time_s = -math.inf
        self.spindle_velocity_rad_s = None
        # The kept reports are rows [end − count, end) of buffers twice REPORT_HISTORY long, slid back
        # to the front when full: spindle_at reads them as array views, with no copy per call.
        self._report_times = np.empty(2 * REPORT_HISTORY)
        self._report_positions = np.empty((2 * REPORT_HISTORY, len(MUSCLES)))
        self._report_end = self._report_count = 0
        self.omega = np.zeros(3)
        self._quaternion: np.ndarray | None = None
        #: The eye on a free head and/or with IMUs (:meth:`enable_moving_head`); None: today's plant.
        self.moving_head: MovingHead | None = None
        if model == "six-cable":
            self.joint_names = MUSCLES
            self.eye = EyeModel.from_description(description, path=cable_path)
            rest = solve_equilibrium(self.eye, np.eye(3))
            self.spindle_rad = rest.spindle_rad.copy()
            self.rotation = rest.rotation.copy()
            self.spindle_velocity_rad_s = np.zeros(6)
            self._stepper = SingleEyeStepper(self.eye)
            self.tensions_n = self.eye.tensions(self.rotation, self.spindle_rad)
        else:
            self.joint_names = NORI_MOTORS
            self.eye = TwoTendonEye.from_description(description.nori, model=model.removeprefix("nori-"))
            self.spindle_rad = np.zeros(2)
            self.rotation = np.eye(3)
            self._tendon_velocity = np.zeros(2)
            self.tensions_n = None

    # -- input ------------------------------------------------------------------------------------------
    def apply_motor_state(self, names, positions, stamp_s: float, velocities=()) -> str | None:
        """Accept a motor-state sample, or return why it is dropped (and count it).

        ``positions`` rad and ``velocities`` rad/s (optional: empty means none) per name in ``names``.
        """
        names, positions, velocities = list(names), list(positions), list(velocities)
        reason = None
        if (len(names) != len(self.joint_names) or len(positions) != len(names)
                or len(velocities) not in (0, len(names))):
            reason = ("wrong_count", f"expected {len(self.joint_names)} joints {list(self.joint_names)}, "
                                     f"got {len(names)} names, {len(positions)} positions and "
                                     f"{len(velocities)} velocities")
        elif set(names) != set(self.joint_names):
            reason = ("unknown_names", f"joint names {sorted(set(names) - set(self.joint_names))} are not "
                                       f"{list(self.joint_names)}")
        elif not all(math.isfinite(p) for p in positions + velocities):
            bad = [k for k in range(len(names))
                   if not math.isfinite(positions[k]) or (velocities and not math.isfinite(velocities[k]))]
            detail = ", ".join(f"{names[k]} (position {positions[k]}" + (f", velocity {velocities[k]})" if velocities
                                                                         else ")") for k in bad)
            reason = ("non_finite", f"not finite: {detail}; the driver publishes NaN for a motor that did not answer")
        elif not math.isfinite(stamp_s) or stamp_s < self._last_sample_time_s:
            reason = ("time_backwards", f"stamp {stamp_s:.6f} s is before the previous sample's "
                                        f"{self._last_sample_time_s:.6f} s")
        if reason is not None:
            self.counters.dropped[reason[0]] += 1
            return f"{reason[0]}: {reason[1]}"
        by_name = dict(zip(names, positions))
        new_spindle = np.array([by_name[name] for name in self.joint_names], dtype=float)
        if self.tensions_n is None:
            elapsed = stamp_s - self._last_sample_time_s
            self._tendon_velocity = (self.eye.pulley_radius_m * (new_spindle - self.spindle_rad) / elapsed
                                     if math.isfinite(elapsed) and elapsed > 0.0 else np.zeros(2))
        self.spindle_rad = new_spindle
        if self.spindle_velocity_rad_s is not None:
            by_name = dict(zip(names, velocities)) if velocities else dict.fromkeys(names, 0.0)
            self.spindle_velocity_rad_s = np.array([by_name[name] for name in self.joint_names], dtype=float)
            self._keep_report(stamp_s, new_spindle)
        self._last_sample_time_s = stamp_s
        self.counters.accepted += 1
        return None

    def _keep_report(self, stamp_s: float, positions: np.ndarray) -> None:
        """Append a report to the last :data:`REPORT_HISTORY` kept; a repeated stamp replaces the newest."""
        if self._report_count and self._report_times[self._report_end - 1] == stamp_s:
            self._report_end -= 1
            self._report_count -= 1
        if self._report_end == len(self._report_times):
            keep = REPORT_HISTORY - 1
            self._report_times[:keep] = self._report_times[self._report_end - keep:self._report_end]
            self._report_positions[:keep] = self._report_positions[self._report_end - keep:self._report_end]
            self._report_end, self._report_count = keep, min(self._report_count, keep)
        self._report_times[self._report_end] = stamp_s
        self._report_positions[self._report_end] = positions
        self._report_end += 1
        self._report_count = min(self._report_count + 1, REPORT_HISTORY)

    @property
    def newest_report_s(self) -> float | None:
        """Stamp of the newest motor report kept (six-cable eye), s, or None."""
        return float(self._report_times[self._report_end - 1]) if self._report_count else None

    def spindle_at(self, times_s) -> np.ndarray:
        """The spindle angles (..., motors) at ``times_s`` (s): interpolated between the kept reports,
        the newest one's first-order hold after it, the oldest one's angles before it (module doc)."""
        times = np.asarray(times_s, dtype=float)
        if self.spindle_velocity_rad_s is None or not self._report_count:
            return np.broadcast_to(self.spindle_rad, times.shape + self.spindle_rad.shape)
        kept = slice(self._report_end - self._report_count, self._report_end)
        report_times, positions = self._report_times[kept], self._report_positions[kept]
        ahead = np.clip(times - report_times[-1], 0.0, MAX_EXTRAPOLATION_S)
        angles = self.spindle_rad + ahead[..., None] * self.spindle_velocity_rad_s
        if len(report_times) > 1:
            inside = times < report_times[-1]
            after = np.clip(np.searchsorted(report_times, times, side="right"), 1, len(report_times) - 1)
            span = report_times[after] - report_times[after - 1]
            weight = np.clip((times - report_times[after - 1]) / span, 0.0, 1.0)[..., None]
            between = (1.0 - weight) * positions[after - 1] + weight * positions[after]
            angles = np.where(inside[..., None], between, angles)
        return angles

    # -- dynamics -----------------------------------------------------------------------------------------
    def advance(self, until_s: float) -> int:
        """Integrate up to ``until_s`` in physics steps; returns the step count.

        At most 0.25 s is caught up at once: if the host stalled longer, the rest is skipped (the eye
        holds still through it) and added to :attr:`skipped_s`, rather than stalling the node further.
        """
        if until_s <= self.time_s:
            return 0
        start = max(self.time_s, until_s - _MAX_CATCH_UP_S)
        self.skipped_s += start - self.time_s
        self.time_s = start
        steps = int((until_s - start) / self.physics_dt_s + 1e-9)
        self.step(steps)
        return steps

    def step(self, steps: int) -> None:
        """Integrate exactly ``steps`` physics steps from :attr:`time_s` (the lockstep graph's tick)."""
        start = self.time_s
        if self.tensions_n is None and steps:
            # The two-tendon eye is kinematic and its tendon velocities are constant between motor samples, so
            # one RKMK4 step spans the whole interval: nori.py's 20 steps per 1 s path phase already agree with
            # 200 steps to 1e-12 rad, and an interval here is at most 0.25 s (5 ms at 200 Hz).
            self.rotation = self.eye.run_phase(self.rotation, *self._tendon_velocity, steps * self.physics_dt_s,
                                               steps=1)
        elif self.moving_head is not None:
            self._advance_moving_head(start, steps)
        elif self.integrator == "rkmk4":
            midpoints = start + (np.arange(steps) + 0.5) * self.physics_dt_s
            self.rotation, self.omega = self._stepper.advance(self.rotation, self.omega, self.spindle_at(midpoints),
                                                              self.physics_dt_s, steps)
        elif steps:
            self._advance_reference(start, steps * self.physics_dt_s)
        self.time_s = start + steps * self.physics_dt_s
        self._quaternion = None
        if self.tensions_n is not None:
            self.tensions_n = self.eye.tensions(self.rotation, self.spindle_at(self.time_s))

    # -- the eye on a moving head (eye_plant_sim.moving_head) ------------------------------------------
    def enable_moving_head(self, head: HeadModel | None, imu: ImuSpec | None, imu_seed: int = 0) -> MovingHead:
        """From now on run the six-cable eye on a free head (``head``; None keeps it fixed) and with the
        eye's and the head's IMUs (``imu``; None: none), through :class:`~.moving_head.MovingHead`."""
        if self.tensions_n is None or self.integrator != "rkmk4":
            raise ValueError("a moving head or IMUs need the six-cable eye and the rkmk4 integrator")
        self.moving_head = MovingHead(self.eye, self.rotation, head, imu, imu_seed, self.time_s)
        return self.moving_head

    def _advance_moving_head(self, start: float, steps: int) -> None:
        midpoints = start + (np.arange(steps) + 0.5) * self.physics_dt_s
        self.moving_head.advance(start, self.physics_dt_s, self.spindle_at(midpoints))
        self.rotation, self.omega = self.moving_head.state.eye_in_head, self.moving_head.state.relative_omega

    def _advance_reference(self, start_s: float, duration_s: float) -> None:
        quaternion = Rotation.from_matrix(self.rotation).as_quat()

        def rhs(t, y):
            return quaternion_state_derivative(self.eye, y, self.spindle_at(start_s + t))

        solution = solve_ivp(rhs, (0.0, duration_s), np.concatenate([quaternion, self.omega]), method="DOP853",
                             rtol=1e-10, atol=1e-12)
        y = solution.y[:, -1]
        self.rotation = Rotation.from_quat(y[:4] / np.linalg.norm(y[:4])).as_matrix()
        self.omega = y[4:]

    # -- outputs -----------------------------------------------------------------------------------------
    @property
    def orientation(self) -> Rotation:
        """The eye orientation (eye → head) as a scipy Rotation (what ``EyeCamera.render`` takes)."""
        return Rotation.from_quat(self.quaternion_xyzw)

    @property
    def quaternion_xyzw(self) -> np.ndarray:
        """The eye frame in the head frame, scalar last (geometry_msgs order), ``w >= 0``; once per state."""
        if self._quaternion is None:
            self._quaternion = so3.quaternion_xyzw(self.rotation)
        return self._quaternion

    @property
    def fick_angles_rad(self) -> np.ndarray:
        """(horizontal, vertical, torsion) Fick angles, frames.py signs."""
        return gaze_angles_from_matrix(self.rotation, "fick")
