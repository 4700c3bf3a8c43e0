"""The command-line tools' output: with ``--json`` exactly one JSON object on stdout, else ``key: value`` lines.

Shared by ``eye-sim``, ``eye-plan`` and ``eye-torsion`` (progress bars go to stderr, and only to a
terminal: tqdm's ``disable=None``).
"""

from __future__ import annotations

import json
import sys


def print_result(result: dict, as_json: bool, max_list_length: int | None = None) -> None:
    """``result`` as one JSON object (``as_json``), or one ``key: value`` line per key.

    ``max_list_length``: in the lines, lists longer than this are left out (the JSON has them all).
    """
    if as_json:
        print(json.dumps(result))
        return
    for key, value in result.items():
        if max_list_length is not None and isinstance(value, list) and len(value) > max_list_length:
            continue
        print(f"{key}: {value}")


def print_error(program: str, error: Exception | str, as_json: bool) -> None:
    """An error: ``{"error": ...}`` on stdout (``as_json``), else ``program: error`` on stderr."""
    if as_json:
        print(json.dumps({"error": str(error)}))
    else:
        print(f"{program}: {error}", file=sys.stderr)
