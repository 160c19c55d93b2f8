"""The torso of the estimate (`estimate_targets`): where its constants are measured from.

Canonical frame (+Y up, +Z forward), mesh units. Over each leg pair the belly (the
legs' top) and the back's top bound the trunk; ``body`` is the dict of those
measures (`AutoTargets.body`): "belly_hind", "back_hind", "z_hind", "belly_front",
"back_front", "z_front".
"""

from __future__ import annotations

import numpy as np

from .estimate_legs import _at_height

#: Torso joints measured over the front leg pair (the others over the hind pair).
_FRONT_TORSO = ("shoulder", "neck_base")
#: The leg roots, whose height is measured above the belly in body lengths.
_LEG_ROOTS = ("hip", "shoulder")


def _trunk(body: dict, L: float) -> float:
    """The trunk length: from the hind legs' top to the front legs' (mesh units; the
    body length ``L`` should the legs' order be reversed)."""
    span = body["z_front"] - body["z_hind"]
    return span if span > 0 else L


def _torso_frame(body: dict, name: str, L: float) -> tuple[float, float, float, float]:
    """Where torso joint ``name``'s constants are measured from (`AutoConstants.torso`).

    Returns (height the constant starts from, its unit, z of the leg pair's top, the
    forward unit `_trunk`), mesh units: the belly and the body depth for the pelvis
    and neck base, the floor (0) and the back's height for the tail base, the
    belly and the body length ``L`` for the leg roots.
    """
    side = "front" if name in _FRONT_TORSO else "hind"
    belly, back = body[f"belly_{side}"], body[f"back_{side}"]
    if name == "tail_base":
        base, unit = 0.0, back
    elif name in _LEG_ROOTS:
        base, unit = belly, L
    else:
        base, unit = belly, back - belly
    return base, unit, body[f"z_{side}"], _trunk(body, L)


def _neck_anchor(body: dict) -> np.ndarray:
    """The point at the body's mid-depth above the front legs (canonical): where the
    head–neck centreline's arc for the neck base ends."""
    return np.array([0.0, 0.5 * (body["belly_front"] + body["back_front"]), body["z_front"]])


def _mid_depth(body: dict) -> float:
    """Height of the torso's midline: the mean of both leg pairs' belly and back."""
    return 0.25 * (body["belly_hind"] + body["back_hind"] + body["belly_front"] + body["back_front"])




def _measure_body(S: np.ndarray, legs: dict, L: float, W: float, H: float) -> dict:
    """The trunk's measures ``body`` (see the module docstring) over each leg pair of
    ``legs`` (`_trace_legs`), from the surface samples S (k, 3): the belly is the
    pair's mean top, z its columns' centre there, the back the 98th percentile of the
    samples' height in a band around that z near the midline."""
    body = {}
    for part in ("hind", "front"):
        belly = float(np.mean([legs[f"{part}_{s}"][2] for s in "lr"]))
        z = float(np.mean([_at_height(legs[f"{part}_{s}"][1], belly)[1] for s in "lr"]))
        band = S[(np.abs(S[:, 2] - z) < 0.04 * L) & (np.abs(S[:, 0]) < 0.2 * W)]
        body[f"belly_{part}"] = belly
        body[f"back_{part}"] = float(np.percentile(band[:, 1], 98)) if len(band) else H
        body[f"z_{part}"] = z
    return body


def _spine_frame(pelvis: np.ndarray, neck_base: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """(chord length, unit along, unit perpendicular up) of the spine's chord from
    ``pelvis`` to ``neck_base`` (canonical (3,)), in the midline plane (x = 0)."""
    d = (np.asarray(neck_base) - np.asarray(pelvis)) * [0.0, 1.0, 1.0]
    n = float(np.linalg.norm(d))
    u = d / n if n > 0 else np.array([0.0, 0.0, 1.0])
    return n, u, np.array([0.0, u[2], -u[1]])


def _on_spine(pelvis: np.ndarray, neck_base: np.ndarray, along: float, up: float) -> np.ndarray:
    """The midline point (canonical (3,)) ``along`` of the way from ``pelvis`` to ``neck_base``
    and ``up`` of that chord's length above it (`SPINE_JOINTS`)."""
    n, u, v = _spine_frame(pelvis, neck_base)
    return (np.asarray(pelvis) + n * (along * u + up * v)) * [0.0, 1.0, 1.0]


def _spine_coords(pelvis: np.ndarray, neck_base: np.ndarray, p: np.ndarray) -> tuple[float, float]:
    """The inverse of `_on_spine`: (along, up) of point ``p``."""
    n, u, v = _spine_frame(pelvis, neck_base)
    w = np.asarray(p) - np.asarray(pelvis)
    return float(w @ u) / n, float(w @ v) / n
