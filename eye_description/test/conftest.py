"""Fixtures of the description's tests."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
import yaml


@pytest.fixture
def modified_yaml(tmp_path: Path) -> Callable[[Path, Callable[[dict], None]], Path]:
    """``modified_yaml(source, change)``: a copy of the YAML file ``source`` in tmp_path, with ``change``
    applied to its parsed contents first (for the loaders' error tests)."""
    def write(source: Path, change: Callable[[dict], None]) -> Path:
        data = yaml.safe_load(Path(source).read_text())
        change(data)
        path = tmp_path / Path(source).name
        path.write_text(yaml.safe_dump(data))
        return path

    return write
