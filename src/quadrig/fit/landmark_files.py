"""Landmark files: ``{"landmarks": {name: [x, y, z]}, "weights": {name: w}}``, file frame.

The format of ``../shared/models/*/*.landmarks.json``; other top-level keys are ignored.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..files.json_file import read_json

__all__ = ["landmarks_from_json", "load_landmarks", "landmark_weights_from_json", "load_landmark_weights"]


def landmarks_from_json(doc, label: str = "landmarks") -> dict[str, np.ndarray]:
    """Parse ``{"landmarks": {name: [x, y, z]}}`` (other top-level keys are ignored).

    Raises
    ------
    ValueError naming the entry that is not a finite 3-vector, or an empty set.
    """
    if not isinstance(doc, dict):
        raise ValueError(f"{label}: expected a JSON object, got {type(doc).__name__}")
    marks = doc.get("landmarks")
    if not isinstance(marks, dict):
        raise ValueError(f"{label}: expected a 'landmarks' object of name → [x, y, z]")
    if not marks:
        raise ValueError(f"{label}: 'landmarks' is empty, expected at least one joint")
    out = {}
    for name, v in marks.items():
        ok = isinstance(v, (list, tuple)) and len(v) == 3 and all(
            isinstance(c, (int, float)) and not isinstance(c, bool) for c in v)
        if not ok or not all(math.isfinite(c) for c in v):
            raise ValueError(f"{label}: landmark {name!r} must be [x, y, z] of finite numbers, got {v!r}")
        out[str(name)] = np.array(v, dtype=np.float64)
    return out


def landmark_weights_from_json(doc, label: str = "landmarks") -> dict[str, float]:
    """The optional ``{"weights": {name: w}}`` of a landmark document ({} without one).

    Raises
    ------
    ValueError for weights that are not finite numbers ≥ 0, or name no landmark.
    """
    marks = landmarks_from_json(doc, label)
    w = doc.get("weights", {})
    if not isinstance(w, dict):
        raise ValueError(f"{label}: expected 'weights' to be an object of name → weight, got {type(w).__name__}")
    out = {}
    for name, v in w.items():
        if name not in marks:
            raise ValueError(f"{label}: weight for {name!r}, which is not among the landmarks {list(marks)}")
        if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v >= 0):
            raise ValueError(f"{label}: weight of {name!r} must be a finite number ≥ 0, got {v!r}")
        out[str(name)] = float(v)
    return out


def load_landmark_weights(path) -> dict[str, float]:
    """Read the optional per-landmark weights of a landmark JSON file (see `landmark_weights_from_json`)."""
    return landmark_weights_from_json(read_json(path, "landmarks file"), f"landmarks file {str(Path(path))!r}")


def load_landmarks(path) -> dict[str, np.ndarray]:
    """Read a landmark JSON file (like ``../shared/models/*/*.landmarks.json``), file frame."""
    return landmarks_from_json(read_json(path, "landmarks file"), f"landmarks file {str(Path(path))!r}")
