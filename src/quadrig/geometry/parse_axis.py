"""Signed axis names (``"+y"``, ``"-x"``) as unit vectors."""

from __future__ import annotations

import re

import numpy as np

__all__ = ["parse_axis"]

_AXIS_RE = re.compile(r"^([+-]?)([xyz])$")


def parse_axis(axis, label: str = "axis") -> np.ndarray | None:
    """A signed axis name as a unit vector.

    Parameters
    ----------
    axis : str or None, one of ``x``, ``+y``, ``-Z``, … (case and spaces ignored).
    label : str, the argument's name in error messages.

    Returns
    -------
    (3,) float64 unit vector, or None when ``axis`` is None.

    Raises
    ------
    TypeError when ``axis`` is not a string; ValueError naming ``label`` when the
    text is not one of ±x, ±y, ±z.
    """
    if axis is None:
        return None
    if not isinstance(axis, str):
        raise TypeError(f"{label}: expected an axis name like '+y' or '-x', got {type(axis).__name__} {axis!r}")
    m = _AXIS_RE.match(axis.strip().lower())
    if m is None:
        raise ValueError(f"{label}: expected one of +x, -x, +y, -y, +z, -z, got {axis!r}")
    v = np.zeros(3)
    v["xyz".index(m.group(2))] = -1.0 if m.group(1) == "-" else 1.0
    return v
