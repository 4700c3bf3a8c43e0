"""A calibration run's data, as the graph records it, and the settled postures and transients found in it.

:class:`Recording` holds the raw streams a bag of the calibration holds (SI, one clock):

- the driver's ``eye/motor_states``: Present Position (rad, whole pulses) and Present Current
  (A, whole 2.69 mA units) of the six motors, each bus cycle;
- the vision node's free-pose marker estimates: the eye orientation it reports (``eye/vision/
  orientation``) and the camera's centre in the panel frame (``eye/vision/panel_pose``);
- the goal positions sent (``eye/motor_trajectory`` knots), for the record.

:func:`extract` finds in it what the fit uses, from the data alone (so a bag recorded by hand
works as well as one driven by the procedure):

- a **settled posture** is a stretch in which no encoder moves by more than ``still_pulses`` for
  at least ``settle_s + window_s + end_trim_s``; its window is the ``window_s`` before the last
  ``end_trim_s``, and must hold at least ``min_frames`` vision frames that agree within
  ``max_spread_rad``; positions, currents and the vision are averaged over that window. The
  stretch's end is left out because the next move has begun there: the current answers the goal
  at once, while the encoder sees the spindle move only once the servo's lag (27 ms at full
  speed) has built up ``still_pulses``. Without the trim, the last three samples of a 0.2 s
  window read currents up to 5 N off, which biased the co-contracted holds' tensions by 0.1 N. Each spindle's **approach**, the sign of its last motion before it stopped
  (the last encoder sample at least ``approach_pulses`` away), says which way its dry friction
  holds the load (:mod:`eye_calibration.sensors`);
- a **transient** is the motion from the end of one settled posture to ``transient_s`` into the
  next one (at most ``max_transient_s`` in all, so a posture left out does not join two moves):
  the encoder samples that drive it and the vision frames that see it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation


@dataclass
class Recording:
    """Raw streams of a calibration run (module doc); times in s on one clock."""

    motor_times_s: np.ndarray          # (N,)
    spindle_rad: np.ndarray              # (N, 6)
    current_a: np.ndarray              # (N, 6)
    vision_times_s: np.ndarray         # (F,)
    vision_rotations: np.ndarray       # (F, 3, 3) eye in head, as reported
    camera_in_panel_m: np.ndarray      # (F, 3)
    command_times_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    commands_rad: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))
    joint_names: tuple[str, ...] = ("MR", "LR", "SR", "IR", "SO", "IO")

    def save(self, path) -> None:
        """Write the streams to a numpy ``.npz`` file (:meth:`load` reads it back)."""
        np.savez_compressed(path, **{name: np.asarray(getattr(self, name)) for name in self.__dataclass_fields__})

    @classmethod
    def load(cls, path) -> "Recording":
        with np.load(path) as data:
            fields = {name: data[name] for name in cls.__dataclass_fields__}
        fields["joint_names"] = tuple(str(name) for name in fields["joint_names"])
        return cls(**fields)

    @property
    def robot_time_s(self) -> float:
        """The span of the run, s: how long the robot was busy."""
        times = np.concatenate([self.motor_times_s, self.vision_times_s])
        return float(times.max() - times.min()) if times.size else 0.0


@dataclass(frozen=True)
class SettledPosture:
    """One held posture, averaged over its settled window."""

    window_s: tuple[float, float]
    spindle_rad: np.ndarray              # (6,)
    current_a: np.ndarray              # (6,)
    vision_rotation: np.ndarray        # (3, 3)
    camera_in_panel_m: np.ndarray      # (3,)
    frames: int
    approach: np.ndarray               # (6,) sign of each spindle's last motion before it stopped (0: unknown)


@dataclass(frozen=True)
class Transient:
    """The motion into a settled posture: encoder samples and vision frames from ``start_s``."""

    previous: int                      # index of the settled posture it starts from
    target: int                        # index of the posture it settles into
    start_s: float
    motor_times_s: np.ndarray          # (K,) from the start
    spindle_rad: np.ndarray              # (K, 6)
    vision_times_s: np.ndarray         # (M,) from the start
    vision_rotations: np.ndarray       # (M, 3, 3)


@dataclass(frozen=True)
class ExtractionConfig:
    """Thresholds of :func:`extract` (s, encoder pulses, rad)."""

    still_pulses: float = 1.5
    settle_s: float = 0.25
    window_s: float = 0.2
    end_trim_s: float = 0.05
    min_frames: int = 3
    max_spread_rad: float = np.radians(0.05)
    transient_s: float = 0.35
    lead_s: float = 0.02
    max_transient_s: float = 1.0
    approach_pulses: float = 2.0


def _still_stretches(times: np.ndarray, positions: np.ndarray, tolerance: float) -> list[tuple[int, int]]:
    """Index ranges [a, b] in which no column moves more than ``tolerance`` from its value at a."""
    stretches, start = [], 0
    for index in range(1, len(times) + 1):
        if index == len(times) or np.max(np.abs(positions[index] - positions[start])) > tolerance:
            stretches.append((start, index - 1))
            start = index
    return stretches


def _approach(positions: np.ndarray, distance: float) -> np.ndarray:
    """Per column, the sign of the last move of at least ``distance`` that ended at ``positions[-1]`` (0: none)."""
    signs = np.zeros(positions.shape[1])
    for m in range(positions.shape[1]):
        away = np.flatnonzero(np.abs(positions[:, m] - positions[-1, m]) >= distance)
        if away.size:
            signs[m] = np.sign(positions[-1, m] - positions[away[-1], m])
    return signs


def extract(recording: Recording, rad_per_pulse: float, config: ExtractionConfig = ExtractionConfig()):
    """The settled postures and the transients between them (module doc)."""
    times, positions = recording.motor_times_s, recording.spindle_rad
    postures: list[SettledPosture] = []
    stretch_starts: list[float] = []
    for a, b in _still_stretches(times, positions, config.still_pulses * rad_per_pulse):
        if times[b] - times[a] < config.settle_s + config.window_s + config.end_trim_s:
            continue
        high = times[b] - config.end_trim_s
        low = high - config.window_s
        frames = (recording.vision_times_s >= low) & (recording.vision_times_s <= high)
        if np.count_nonzero(frames) < config.min_frames:
            continue
        rotations = Rotation.from_matrix(recording.vision_rotations[frames])
        mean = rotations.mean()
        if np.max((mean.inv() * rotations).magnitude()) > config.max_spread_rad:
            continue
        samples = (times >= low) & (times <= high)
        postures.append(SettledPosture((float(low), float(high)), positions[samples].mean(axis=0),
                                       recording.current_a[samples].mean(axis=0), mean.as_matrix(),
                                       recording.camera_in_panel_m[frames].mean(axis=0), int(np.count_nonzero(frames)),
                                       _approach(positions[:a + 1], config.approach_pulses * rad_per_pulse)))
        stretch_starts.append(float(times[a]))
    transients = []
    for index in range(1, len(postures)):
        start = postures[index - 1].window_s[1] - config.lead_s
        end = min(stretch_starts[index] + config.transient_s, postures[index].window_s[1])
        if end - start > config.max_transient_s:
            continue
        motor = (times >= start) & (times <= end)
        vision = (recording.vision_times_s > start) & (recording.vision_times_s <= end)
        if np.count_nonzero(vision) < 2:
            continue
        transients.append(Transient(index - 1, index, start, times[motor] - start, positions[motor],
                                    recording.vision_times_s[vision] - start, recording.vision_rotations[vision]))
    return postures, transients
