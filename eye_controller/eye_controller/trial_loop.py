"""One saccade trial after another with the loop closed: the planner node's corrective saccades and adaptation (no rclpy).

The node (:mod:`eye_controller.saccade_planner_node`) runs trials one at a time: a **primary**
saccade to each target, and after it has settled, a look at where the eye landed. This module
holds what it decides, on the mechanisms of :mod:`eye_controller.closed_loop`:

1. :meth:`TrialLoop.primary_aim`: a new trial. Its aim is the target itself, or, with adaptation
   on, the adapted aim :meth:`~eye_controller.closed_loop.AimAdaptation.feasible_aim` (through the miss
   prior's learnt posterior, pulled back toward the target until the model holds it without slack). A
   trial still waiting for a landing is given up (``superseded``).
2. :meth:`TrialLoop.landed`: the measured orientation when the saccade has settled (the node
   looks :attr:`LoopSettings.settle_s` after the plan's last command, on message stamps), and
   whether the eye was still then (it turned less than :data:`SETTLED_ANGLE_RAD` over the last
   :data:`SETTLED_WINDOW_S`), and whether the motors still held the saccade's last command (within
   :data:`HELD_TOLERANCE_RAD`: else another node has commanded them since). After the primary: if the miss exceeds the threshold (and is
   plausible, :func:`~eye_controller.closed_loop.plausible`) and correction is on, one
   **corrective** saccade to :func:`~eye_controller.closed_loop.corrective_aim`: the aim the landing
   explains through the model's uncertainty (:class:`~eye_controller.closed_loop.MissPrior`), or part
   of the way there where the model cannot hold it, from the aim the motors hold. After a corrective
   saccade the trial ends: at most one per trial. The same rules as ``eye-plan batch --correct --adapt``.
3. When a trial ends (its last landing, or a corrective saccade that could not be planned,
   :meth:`TrialLoop.corrective_refused`), adaptation, when on, learns from its landings
   (:meth:`~eye_controller.closed_loop.AimAdaptation.learn`): they join the miss prior's posterior, and the
   network moves toward what that posterior leaves unexplained (normalised LMS). A landing that was
   not still or not held, or a miss beyond the plausible (a fault: a slack cable, an eye that escaped), is
   neither corrected nor learnt from.

Every landing's decision is one of :data:`DECISIONS`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

from scipy.spatial.transform import Rotation

from eye_controller.closed_loop import (CORRECTION_THRESHOLD_RAD, PLAUSIBLE_MISS_RAD, AimAdaptation, MissPrior,
                                       corrective_aim, miss_rad, plausible)
from eye_controller.execution import SETTLE_S

#: The eye counts as still at its landing when it turned less than this over :data:`SETTLED_WINDOW_S`, rad: 5 °/s,
#: far below a saccade's speeds. On a robot that is not the model the eye still drifts when its landing is taken
#: (0.08–0.22° over the last 0.1 s at 0.3 s after the plan, and 0.1–0.3° more to its rest, on ``eye-sim perturb
#: --seed 1``): a stricter rule would refuse to correct most of its misses.
SETTLED_ANGLE_RAD = math.radians(0.5)
SETTLED_WINDOW_S = 0.1
#: The motors count as holding a saccade's last command within this, rad: four times the largest steady error of
#: a loaded XM430 in position mode at the planner's equilibria (0.005–0.0065 rad, measured on the nonlinear plant).
HELD_TOLERANCE_RAD = 0.02

#: What a landing leads to: a corrective saccade, or the trial's end and why.
DECISIONS = {
    "corrective": "the miss exceeds the threshold: a corrective saccade to the corrected aim",
    "within_threshold": "the miss is within the threshold",
    "correction_off": "the miss exceeds the threshold, but correction is switched off",
    "outside_workspace": "the corrected aim has no no-slack equilibrium in the model: no corrective saccade",
    "final": "the corrective saccade's landing: at most one per trial",
    "fault": f"a miss beyond {math.degrees(PLAUSIBLE_MISS_RAD):g} deg is a fault, neither corrected nor learnt from",
    "unsettled": "the eye still moved at the landing: neither corrected nor learnt from",
    "not_held": "the motors no longer held the saccade's last command (another node commanded them): neither "
                "corrected nor learnt from",
}


@dataclass(frozen=True)
class LoopSettings:
    """Switches and threshold of the closed loop (module doc); angles in rad, times in s."""

    correct: bool = True
    adapt: bool = True
    threshold_rad: float = CORRECTION_THRESHOLD_RAD
    settle_s: float = SETTLE_S

    def __post_init__(self):
        if not 0.0 <= self.threshold_rad <= PLAUSIBLE_MISS_RAD:
            raise ValueError(f"correction threshold must be in [0, {PLAUSIBLE_MISS_RAD:.4f}] rad, got {self.threshold_rad}")
        if not 0.0 < self.settle_s <= 5.0:
            raise ValueError(f"settle time must be in (0, 5] s, got {self.settle_s}")


@dataclass(frozen=True)
class Aim:
    """A saccade's aim: where the planner plans to, for which trial and target."""

    trial: int
    saccade: str                    # "primary" or "corrective"
    target: Rotation
    aim: Rotation
    #: The angle between aim and target, rad: the adaptation's (primary) or the correction's (corrective).
    correction_rad: float
    #: The fraction of the learnt correction (primary, with adaptation) or of the corrective step kept where the
    #: model holds it (1: all).
    kept_fraction: float = 1.0


@dataclass(frozen=True)
class Landing:
    """What one landing measured and decided (module doc)."""

    trial: int
    after: str                      # "primary" or "corrective"
    miss_rad: float
    #: The primary saccade's miss, rad (the same as ``miss_rad`` after a primary).
    primary_miss_rad: float
    settled: bool
    decision: str                   # a key of DECISIONS
    #: The corrective saccade's aim when ``decision == "corrective"``.
    corrective: Aim | None
    adaptation_updated: bool


def still(earlier: Rotation, landed: Rotation) -> bool:
    """Whether the eye turned less than :data:`SETTLED_ANGLE_RAD` from ``earlier`` to ``landed``."""
    return miss_rad(earlier, landed) < SETTLED_ANGLE_RAD


class TrialLoop:
    """The closed loop's trial bookkeeping (module doc).

    ``feasible(aim)``: whether the planner's model holds ``aim`` with every cable taut; ``prior``: the miss its
    uncertainty explains (:meth:`MissPrior.from_models` on the planner's models).
    """

    def __init__(self, feasible: Callable[[Rotation], bool], prior: MissPrior, settings: LoopSettings = LoopSettings(),
                 adaptation: AimAdaptation | None = None):
        self.feasible = feasible
        self.prior = prior
        self.settings = settings
        self.adaptation = adaptation if adaptation is not None else AimAdaptation()
        self.trials = 0
        self.counts = {"corrective_saccades": 0, "partial_correctives": 0, "corrective_refusals": 0, "landings": 0,
                       "faults": 0, "unsettled": 0, "not_held": 0, "superseded": 0}
        #: The saccade in flight whose landing the trial waits for; the primary's miss, rad; the trial's sound
        #: landings (aim, orientation), which adaptation learns from when the trial ends.
        self._awaiting: Aim | None = None
        self._primary_miss_rad = math.nan
        self._landings: list[tuple[Rotation, Rotation]] = []
        self._target: Rotation | None = None

    def configure(self, **changes) -> None:
        """Change :class:`LoopSettings` fields (checked); effective from the next decision."""
        self.settings = replace(self.settings, **changes)

    def new_model(self, prior: MissPrior) -> None:
        """The planner's model changed (a new calibration) between trials: ``prior`` (on the new models) replaces the
        miss prior and the adaptation starts afresh, since both were learnt against the old model; the trial count,
        the counts and the settings go on."""
        if self._awaiting is not None:
            raise RuntimeError("a saccade awaits its landing: change the model between trials")
        self.prior, self.adaptation = prior, AimAdaptation()
        self._landings, self._target, self._primary_miss_rad = [], None, math.nan

    @property
    def awaiting(self) -> Aim | None:
        """The saccade whose landing is awaited, or None."""
        return self._awaiting

    def primary_aim(self, target: Rotation, adaptable: bool = True) -> Aim:
        """Start a trial to ``target`` and return its primary aim (module doc, 1.); ``adaptable`` False: the target
        itself whatever the settings (a target whose torsion the planner chose)."""
        if self._awaiting is not None:
            self.counts["superseded"] += 1
        self.trials += 1
        aim, kept = (self.adaptation.feasible_aim(target, self.feasible, self.prior)
                     if self.settings.adapt and adaptable else (target, 1.0))
        self._awaiting = None
        return Aim(self.trials, "primary", target, aim, miss_rad(target, aim), kept)

    def planned(self, aim: Aim) -> None:
        """The saccade to ``aim`` was planned and sent: its landing is awaited."""
        self._awaiting = aim
        if aim.saccade == "corrective":
            self.counts["corrective_saccades"] += 1
            self.counts["partial_correctives"] += aim.kept_fraction < 1.0

    def landed(self, landed: Rotation, settled: bool, held: bool = True) -> Landing:
        """The awaited saccade's landing at ``landed`` (module doc, 2.–3.); ``held``: the motors still held its
        last command."""
        aim = self._awaiting
        if aim is None:
            raise RuntimeError("no saccade awaits a landing")
        self._awaiting = None
        self.counts["landings"] += 1
        miss = miss_rad(aim.target, landed)
        sound = settled and held and plausible(aim.target, landed)
        if aim.saccade == "primary":
            self._primary_miss_rad, self._landings, self._target = miss, [], aim.target
        if sound:
            self._landings.append((aim.aim, landed))
        if not held:
            decision = "not_held"
            self.counts["not_held"] += 1
        elif not settled:
            decision = "unsettled"
            self.counts["unsettled"] += 1
        elif not sound:
            decision = "fault"
            self.counts["faults"] += 1
        elif aim.saccade == "corrective":
            decision = "final"
        elif miss <= self.settings.threshold_rad:
            decision = "within_threshold"
        elif not self.settings.correct:
            decision = "correction_off"
        else:
            second, kept = corrective_aim(aim.target, aim.aim, landed, self.prior, self.feasible)
            decision = "corrective" if kept > 0.0 else "outside_workspace"
            if decision == "corrective":
                corrective = Aim(aim.trial, "corrective", aim.target, second, miss_rad(aim.target, second), kept)
                return Landing(aim.trial, aim.saccade, miss, self._primary_miss_rad, settled, decision, corrective,
                               False)
            self.counts["corrective_refusals"] += 1
        updated = sound and self._learn()
        return Landing(aim.trial, aim.saccade, miss, self._primary_miss_rad, settled, decision, None, updated)

    def corrective_refused(self) -> bool:
        """The corrective saccade of the last landing could not be planned: the trial ends on that
        landing, which adaptation learns from; returns whether it did."""
        self.counts["corrective_refusals"] += 1
        return self._learn()

    def _learn(self) -> bool:
        if not (self.settings.adapt and self._landings):
            return False
        self.adaptation.learn(self._target, self._landings, self.prior)
        return True
