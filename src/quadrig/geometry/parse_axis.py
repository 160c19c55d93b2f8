"""Signed axis names (``"+y"``, ``"-x"``) and directions (``"0.1,0.99,0"``) as unit vectors."""

from __future__ import annotations

import re

import numpy as np

__all__ = ["parse_axis"]

_AXIS_RE = re.compile(r"^([+-]?)([xyz])$")


def parse_axis(axis, label: str = "axis") -> np.ndarray | None:
    """A signed axis name, or a direction given as three numbers, as a unit vector.

    Parameters
    ----------
    axis : str or None, one of ``x``, ``+y``, ``-Z``, … (case and spaces ignored), or a
        direction ``"X,Y,Z"`` in the file frame (any length but zero; a scan turned off
        the file's axes).
    label : str, the argument's name in error messages.

    Returns
    -------
    (3,) float64 unit vector, or None when ``axis`` is None.

    Raises
    ------
    TypeError when ``axis`` is not a string; ValueError naming ``label`` when the
    text is neither one of ±x, ±y, ±z nor three finite numbers, not all zero.
    """
    if axis is None:
        return None
    if not isinstance(axis, str):
        raise TypeError(f"{label}: expected an axis name like '+y' or '-x', got {type(axis).__name__} {axis!r}")
    text = axis.strip().lower()
    m = _AXIS_RE.match(text)
    if m is not None:
        v = np.zeros(3)
        v["xyz".index(m.group(2))] = -1.0 if m.group(1) == "-" else 1.0
        return v
    expected = f"{label}: expected one of +x, -x, +y, -y, +z, -z or a direction X,Y,Z, got {axis!r}"
    parts = text.split(",")
    if len(parts) != 3:
        raise ValueError(expected)
    try:
        v = np.array([float(p) for p in parts])
    except ValueError:
        raise ValueError(expected) from None
    if not np.isfinite(v).all() or not np.abs(v).max() > 0:
        raise ValueError(f"{label}: expected a direction of finite non-zero length, got {axis!r}")
    v = v / np.abs(v).max()  # no overflow in the norm of huge components
    return v / np.linalg.norm(v)
