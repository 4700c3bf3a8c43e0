"""Typed, validated reading of the description YAML, with provenance.

Every leaf quantity in the description files is written as a mapping::

    radius: {value: 0.04, unit: m, source: "paper 003 §II: the eyeball is 8 cm across"}

``value`` is a number or a list of numbers, ``unit`` is checked against the
unit the reader expects (SI, angles in rad), and ``source`` says where the
number comes from: a paper and its table or equation, or how it was derived.
A missing, NaN, out-of-range or mistyped field raises :class:`DescriptionError`
naming the field's dotted path; nothing falls back to a default silently.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import yaml


class DescriptionError(ValueError):
    """A description field is missing, malformed, out of range or inconsistent.

    ``field_path`` is the dotted path of the offending field, e.g.
    ``"cables.stiffness_n_per_m"``.
    """

    def __init__(self, field_path: str, problem: str):
        super().__init__(f"{field_path}: {problem}")
        self.field_path = field_path
        self.problem = problem


@dataclass(frozen=True)
class Provenance:
    """Where one quantity comes from: its unit and its source text."""

    unit: str
    source: str


@dataclass
class Fields:
    """A view of one YAML mapping that reads typed fields and records provenance.

    ``path`` is the dotted path of this mapping inside its file; ``provenance``
    is shared by every sub-view of one file, keyed by full dotted path.
    """

    data: Mapping[str, Any]
    path: str = ""
    provenance: dict[str, Provenance] = field(default_factory=dict)

    @classmethod
    def from_file(cls, file_path: str | Path, root: str = "") -> "Fields":
        """Read a YAML file whose top level is a mapping."""
        file_path = Path(file_path)
        try:
            data = yaml.safe_load(file_path.read_text(encoding="utf-8"))
        except (OSError, yaml.YAMLError) as error:
            raise DescriptionError(root or str(file_path), f"cannot read {file_path}: {error}") from error
        if not isinstance(data, Mapping):
            raise DescriptionError(root or str(file_path), "the file's top level must be a mapping")
        return cls(data, root)

    def _child_path(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def _raw(self, key: str) -> Any:
        if key not in self.data:
            raise DescriptionError(self._child_path(key), "missing")
        return self.data[key]

    def has(self, key: str) -> bool:
        """True when ``key`` is present in this mapping."""
        return key in self.data

    def sub(self, key: str) -> "Fields":
        """The nested mapping at ``key``."""
        raw = self._raw(key)
        if not isinstance(raw, Mapping):
            raise DescriptionError(self._child_path(key), "must be a mapping")
        return Fields(raw, self._child_path(key), self.provenance)

    def keys(self) -> list[str]:
        """The keys of this mapping, in file order."""
        return list(self.data.keys())

    def text(self, key: str, choices: Sequence[str] | None = None) -> str:
        """A plain string field, optionally restricted to ``choices``."""
        raw = self._raw(key)
        if not isinstance(raw, str) or not raw:
            raise DescriptionError(self._child_path(key), "must be a non-empty string")
        if choices is not None and raw not in choices:
            raise DescriptionError(self._child_path(key), f"must be one of {list(choices)}, got {raw!r}")
        return raw

    def _quantity_value(self, key: str, unit: str) -> Any:
        path = self._child_path(key)
        raw = self._raw(key)
        if not isinstance(raw, Mapping):
            raise DescriptionError(path, "must be a mapping {value, unit, source}")
        for required in ("value", "unit", "source"):
            if required not in raw:
                raise DescriptionError(f"{path}.{required}", "missing")
        if raw["unit"] != unit:
            raise DescriptionError(f"{path}.unit", f"expected {unit!r}, got {raw['unit']!r}")
        source = raw["source"]
        if not isinstance(source, str) or not source.strip():
            raise DescriptionError(f"{path}.source", "must say where the value comes from")
        self.provenance[path] = Provenance(unit, source.strip())
        return raw["value"]

    def number(self, key: str, unit: str, low: float = -math.inf, high: float = math.inf,
               *, low_inclusive: bool = True) -> float:
        """A finite scalar quantity in ``unit`` within [low, high] (or (low, high])."""
        path = self._child_path(key)
        value = self._quantity_value(key, unit)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise DescriptionError(f"{path}.value", f"must be a number, got {value!r}")
        value = float(value)
        _check_range(f"{path}.value", np.array([value]), low, high, low_inclusive)
        return value

    def array(self, key: str, unit: str, shape: tuple[int, ...], low: float = -math.inf,
              high: float = math.inf, *, low_inclusive: bool = True) -> np.ndarray:
        """A finite numeric array quantity of exactly ``shape`` (use -1 for any length)."""
        path = self._child_path(key)
        value = self._quantity_value(key, unit)
        try:
            array = np.asarray(value, dtype=float)
        except (TypeError, ValueError) as error:
            raise DescriptionError(f"{path}.value", f"must be numeric: {error}") from error
        if array.ndim != len(shape) or any(want not in (-1, got) for want, got in zip(shape, array.shape)):
            raise DescriptionError(f"{path}.value", f"must have shape {shape}, got {array.shape}")
        _check_range(f"{path}.value", array, low, high, low_inclusive)
        array.setflags(write=False)
        return array

    def uncertain_array(self, key: str, unit: str, shape: tuple[int, ...], low: float = -math.inf,
                        high: float = math.inf, *, low_inclusive: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """An :meth:`array` quantity with a standard ``uncertainty`` (same unit and shape, finite, ≥ 0).

        The leaf is ``{value, unit, uncertainty, source}`` (the calibration overlay's format).
        """
        path = self._child_path(key)
        value = self.array(key, unit, shape, low, high, low_inclusive=low_inclusive)
        raw = self.data[key]
        if "uncertainty" not in raw:
            raise DescriptionError(f"{path}.uncertainty", "missing (every calibrated value states its uncertainty)")
        try:
            uncertainty = np.asarray(raw["uncertainty"], dtype=float)
        except (TypeError, ValueError) as error:
            raise DescriptionError(f"{path}.uncertainty", f"must be numeric: {error}") from error
        if uncertainty.shape != value.shape:
            raise DescriptionError(f"{path}.uncertainty", f"must have the value's shape {value.shape}, "
                                   f"got {uncertainty.shape}")
        _check_range(f"{path}.uncertainty", uncertainty, 0.0, math.inf, True)
        uncertainty.setflags(write=False)
        return value, uncertainty


def _check_range(path: str, values: np.ndarray, low: float, high: float, low_inclusive: bool) -> None:
    if not np.all(np.isfinite(values)):
        raise DescriptionError(path, "must be finite (no NaN or inf)")
    below = values < low if low_inclusive else values <= low
    if np.any(below) or np.any(values > high):
        bracket = "[" if low_inclusive else "("
        raise DescriptionError(path, f"must lie in {bracket}{low}, {high}], got {values.tolist()}")
